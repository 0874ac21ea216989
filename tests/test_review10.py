"""Review 10: tests for the mutations of scripts/mutate.py's `r10-` entries, in the library modules
with the fewest mutations per line (calib.robot.transforms, four_bar, spatial_closure, gravity,
structure, double_loop, calib.design.criteria and target_selection, calib.use.compensation,
calib.fit.identify and crossvalidation, calib.data.group_journal and the dispatch, describe and
iso9283 commands). Each oracle is outside the code under test: scipy's rotations, numpy's
linear algebra, hand geometry and arithmetic, a separately written forward model, the robot
description TOML read with tomllib, the files a test wrote itself."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

ROBOTS = Path(__file__).resolve().parent.parent / "calib" / "robots"


def _toml(name: str) -> dict[str, Any]:
    return tomllib.loads((ROBOTS / f"{name}.toml").read_text(encoding="utf-8"))


def _rotations(n: int, seed: int) -> Rotation:
    return Rotation.random(n, random_state=seed)


# ------------------------------------------------------------------------ calib.robot.transforms


def _dh_by_hand(theta: float, d: float, a: float, alpha: float, beta: float) -> np.ndarray:
    """Eq. 7, Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta), as a product of scipy's rotations."""

    def rot(axis: str, angle: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler(axis, angle).as_matrix()
        return T

    def trans(v: tuple[float, float, float]) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = v
        return T

    return rot("z", theta) @ trans((0, 0, d)) @ trans((a, 0, 0)) @ rot("x", alpha) @ rot("y", beta)


def test_dh_transforms_are_eq7_as_a_product_of_elementary_transforms():
    """Eq. 7 built from scipy's elementary rotations and hand translations, at angles where sin
    and cos differ; the one-link and the batched forms. Catches the x offset a put along sin,
    the batched d read from a, Rot(y) transposed."""
    from calib.robot.transforms import dh_transforms, dh_transforms_batch

    theta = np.array([0.3, -1.1, 2.5])
    links = [(0.12, 0.7, 0.4, -0.2), (-0.3, 0.25, -1.2, 0.6)]
    for d, a, al, be in links:
        got = dh_transforms(theta, d, a, al, be)
        for i, th in enumerate(theta):
            np.testing.assert_allclose(got[i], _dh_by_hand(th, d, a, al, be), atol=1e-14)
    batch = dh_transforms_batch(np.stack([theta, theta + 0.5]), links)
    for k, (d, a, al, be) in enumerate(links):
        for i, th in enumerate(theta + 0.5 * k):
            np.testing.assert_allclose(batch[k, i], _dh_by_hand(th, d, a, al, be), atol=1e-14)


def test_inverse_transform_undoes_the_transform():
    """numpy's matrix inverse is the oracle. Catches the inverse keeping R for R^T."""
    from calib.robot.transforms import invert_transforms, transform_from_rt

    R = _rotations(4, 1).as_matrix()
    t = np.random.default_rng(1).normal(size=(4, 3))
    T = transform_from_rt(R, t)
    np.testing.assert_allclose(invert_transforms(T), np.linalg.inv(T), atol=1e-13)


def test_log_and_exp_maps_match_scipys_rotation_vectors():
    """scipy's as_rotvec / from_rotvec, at random rotations and at angles pi - 1e-9 and pi
    (where the skew part vanishes; the axis is then known up to its sign). Catches the exp map
    from the full angle, the log map never switching to the quaternion near pi."""
    from calib.robot.transforms import matrix_from_rotvec, rotvec_from_matrix

    r = _rotations(6, 2)
    np.testing.assert_allclose(rotvec_from_matrix(r.as_matrix()), r.as_rotvec(), atol=1e-12)
    np.testing.assert_allclose(matrix_from_rotvec(r.as_rotvec()), r.as_matrix(), atol=1e-13)
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    for angle in (np.pi - 1e-9, np.pi):
        w = rotvec_from_matrix(Rotation.from_rotvec(angle * axis).as_matrix()[None])[0]
        assert np.linalg.norm(w) == pytest.approx(angle, abs=1e-12)
        np.testing.assert_allclose(abs(w @ axis), angle, atol=1e-9)


def _scipy_wxyz(r: Rotation) -> np.ndarray:
    q = r.as_quat()  # (x, y, z, w)
    q = np.concatenate([q[..., 3:], q[..., :3]], axis=-1)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def test_quaternions_match_scipys_with_w_non_negative():
    """scipy's as_quat, reordered to (w, x, y, z) with w >= 0, for random rotations and for
    half-turns about x, y and z (where Shepperd's other candidates are the best conditioned),
    batched and one at a time. Catches the worst-conditioned candidate, the z and x
    candidates' cross-term signs."""
    from calib.robot.transforms import quat_from_matrix

    half_turns = Rotation.from_rotvec(
        np.pi * np.array([[1.0, 0.1, 0.05], [0.1, 1.0, -0.05], [0.05, -0.1, 1.0]]) / 1.006
    )
    for r in (_rotations(8, 3), half_turns):
        want = _scipy_wxyz(r)
        np.testing.assert_allclose(quat_from_matrix(r.as_matrix()), want, atol=1e-12)
        for Ri, qi in zip(r.as_matrix(), want):
            np.testing.assert_allclose(quat_from_matrix(Ri), qi, atol=1e-12)


def test_matrix_from_quat_normalises_and_rotvec_from_quat_is_minimal():
    """scipy is the oracle: a quaternion scaled by 3 gives the same matrix; a quaternion and its
    negative give scipy's rotation vector (angle at most pi). Catches the normalisation
    dropped, the half angle, w < 0 giving an angle beyond pi."""
    from calib.robot.transforms import matrix_from_quat, rotvec_from_quat

    r = _rotations(5, 4)
    q = _scipy_wxyz(r)
    np.testing.assert_allclose(matrix_from_quat(3.0 * q), r.as_matrix(), atol=1e-13)
    np.testing.assert_allclose(rotvec_from_quat(q), r.as_rotvec(), atol=1e-12)
    np.testing.assert_allclose(rotvec_from_quat(-q), r.as_rotvec(), atol=1e-12)


def test_rpy_matches_scipys_extrinsic_xyz():
    """scipy's from_euler("xyz") (extrinsic x, y, z: R = Rz Ry Rx) and as_euler, both ways.
    Catches Rz Ry Rx's R[0, 1] with the wrong sign."""
    from calib.robot.transforms import matrix_from_rpy, rpy_from_matrix

    rpy = np.array([[0.3, -0.7, 2.1], [-2.5, 1.2, -0.4]])
    R = Rotation.from_euler("xyz", rpy).as_matrix()
    np.testing.assert_allclose(matrix_from_rpy(rpy), R, atol=1e-14)
    np.testing.assert_allclose(rpy_from_matrix(R), rpy, atol=1e-12)


def test_nearest_rotation_of_a_reflection_flips_its_smallest_axis():
    """numpy's SVD by hand: the nearest rotation to M (det < 0) is U diag(1, 1, -1) V^T, and no
    rotation is nearer (random rotations checked). Catches the largest axis flipped."""
    from calib.robot.transforms import project_to_rotation

    rng = np.random.default_rng(5)
    U = _rotations(1, 5).as_matrix()[0]
    V = _rotations(1, 6).as_matrix()[0]
    M = U @ np.diag([3.0, 2.0, -0.5]) @ V.T
    u, _, vt = np.linalg.svd(M)
    want = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    got = project_to_rotation(M)
    np.testing.assert_allclose(got, want, atol=1e-12)
    best = np.linalg.norm(got - M)
    for R in Rotation.random(200, random_state=rng.integers(1 << 30)).as_matrix():
        assert np.linalg.norm(R - M) >= best - 1e-12


def test_kabsch_recovers_a_known_rigid_transform():
    """Points moved by a known R, t (scipy's rotation) give back R and t. Catches the
    cross-covariance transposed, the translation c_src - R c_dst."""
    from calib.robot.transforms import kabsch

    rng = np.random.default_rng(7)
    src = rng.normal(size=(12, 3))
    R = Rotation.from_rotvec([0.4, -0.9, 0.3]).as_matrix()
    t = np.array([1.0, -2.0, 0.5])
    T = kabsch(src, src @ R.T + t)
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], t, atol=1e-12)


# ----------------------------------------------------- calib.robot.four_bar and spatial_closure


def test_closure_derivatives_are_finite_differences_of_the_hand_four_bar():
    """tests/handmodel.py's law-of-cosines four-bar (written apart from calib), differentiated
    by central differences, is the oracle of every derivative of a non-parallelogram loop.
    Catches the coupler's d/d phi_c without the -1 of theta = psi3 - phi_c."""
    from calib.robot.four_bar import solve_closure
    from tests.handmodel import planar_passive

    args = {"phi_u": 1.2, "phi_c": 0.3, "a_u": 1.05, "a_c": 0.45, "a_cp": 1.02, "a_l": 0.47}
    _, _, d = solve_closure(
        np.array([args["phi_u"]]), np.array([args["phi_c"]]), args["a_u"], args["a_c"],
        args["a_cp"], args["a_l"], want_derivatives=True,
    )  # fmt: skip
    h = 1e-6
    for key in args:
        up = planar_passive(**{**args, key: args[key] + h})
        down = planar_passive(**{**args, key: args[key] - h})
        fd = (np.array(up) - np.array(down)) / (2 * h)
        np.testing.assert_allclose(d[key][0], fd, atol=1e-7, err_msg=key)


UPPER = (0.004, 1.05, 0.003, -0.002)  # (d, a, alpha, beta) with out-of-plane errors
CRANK = (-0.003, 0.45, 0.002, 0.004)
COUPLER = (0.002, 1.05, -0.003, 0.003)
LEVER = (-0.002, 0.45, 0.004, -0.003)


def _frame4p(phi_c: float, th: tuple[float, float]) -> np.ndarray:
    from tests.handmodel import link

    return link(phi_c, *CRANK) @ link(th[0], *COUPLER) @ link(th[1], *LEVER)


def test_spatial_closure_puts_frame_4p_on_the_joint3_axis_and_its_slide_along_it():
    """tests/handmodel.py's Eq. 7 (not calib's) is the forward model: with the returned passive
    angles, frame 4' lies on the z axis of frame 2 (its x, y components from frame 2's origin
    vanish) and the slide is its z component from frame 2's origin. Catches the slide measured
    from the crank's frame."""
    from calib.robot.four_bar import solve_spatial_closure
    from tests.handmodel import link

    phi_u, phi_c = np.array([1.3, 2.0]), np.array([0.2, 0.5])
    sc = solve_spatial_closure(phi_u, phi_c, UPPER, CRANK, COUPLER, LEVER)
    for i in range(2):
        F2 = link(phi_u[i], *UPPER)
        rel = _frame4p(phi_c[i], (sc.coupler[i], sc.lever[i]))[:3, 3] - F2[:3, 3]
        np.testing.assert_allclose(F2[:3, :2].T @ rel, 0.0, atol=1e-12)
        assert sc.slide[i] == pytest.approx(F2[:3, 2] @ rel, abs=1e-12)
        assert abs(sc.slide[i]) > 1e-4  # the out-of-plane errors make it slide


def test_spatial_closure_refuses_what_newton_does_not_close():
    """With no Newton step (max_iter=0) the planar start leaves frame 4' off the joint-3 axis by
    the out-of-plane errors (28 um here, not 1e-14 m): the closure must say it did not
    converge, not return the planar angles. Catches the convergence check dropped."""
    from calib.errors import SingularConfigurationError
    from calib.robot.four_bar import solve_spatial_closure

    with pytest.raises(SingularConfigurationError, match="did not converge"):
        solve_spatial_closure([1.3], [0.2], UPPER, CRANK, COUPLER, LEVER, max_iter=0)


def test_spatial_passive_angles_close_the_loop_with_the_structures_errors():
    """The Smart H4's structure at joints q with errors on every loop link (theta, beta among
    them): tests/handmodel.py's Eq. 7 of the TOML's links plus those errors, at the joint angles
    q + theta errors, is the forward model; the returned angles put frame 4' on frame 2's z
    axis. Catches the beta errors read from the alpha names, the theta errors dropped."""
    from calib.robot.description import load_robot
    from calib.robot.spatial_closure import spatial_passive_angles
    from calib.robot.structure import parallelogram_structure
    from tests.handmodel import link

    links = {lk["name"]: lk for lk in _toml("smart_h4")["links"]}
    s = parallelogram_structure(load_robot(), base=False, tool=False, closure="spatial")
    e: dict[str, float] = {}
    for k, name in enumerate(("2", "2p", "3p", "4p")):
        e |= {f"d_{name}": 1e-3 * (k - 1.5), f"alpha_{name}": 2e-3 * (-1) ** k}
        e |= {f"beta_{name}": 3e-3 * (1 + k % 2), f"theta_{name}": 4e-3 * (k - 1)}

    def values(name: str) -> tuple[float, float, float, float]:
        lk = links[name]
        return (
            lk.get("d_m", 0.0) + e[f"d_{name}"], lk.get("a_m", 0.0),
            math.radians(lk.get("alpha_deg", 0.0)) + e[f"alpha_{name}"],
            math.radians(lk.get("beta_deg", 0.0)) + e[f"beta_{name}"],
        )  # fmt: skip

    q = np.zeros((2, 6))
    q[:, 1], q[:, 2] = [1.4, 1.9], [0.3, 0.6]  # q2 (upper arm), q2p (crank)
    sc = spatial_passive_angles(s, q, e)
    for i in range(2):
        F2 = link(q[i, 1] + e["theta_2"], *values("2"))
        F4 = (
            link(q[i, 2] + e["theta_2p"], *values("2p"))
            @ link(sc.coupler[i], *values("3p"))
            @ link(sc.lever[i], *values("4p"))
        )
        rel = F4[:3, 3] - F2[:3, 3]
        np.testing.assert_allclose(F2[:3, :2].T @ rel, 0.0, atol=1e-12)


# ----------------------------------------------------------------------- calib.robot.gravity


def test_gravity_selection_projects_out_the_constant_first():
    """By hand: columns 1, x, 2 + 3x, x^2 over 9 points: the constant is a theta offset (never
    kept), 2 + 3x a combination of it and x; kept: x and x^2 (indices 1, 3). Catches the
    Gram-Schmidt started without the constant."""
    from calib.robot.gravity import _select

    x = np.linspace(-1.0, 1.0, 9)
    Y = np.column_stack([np.ones(9), x, 2 + 3 * x, x**2])
    assert _select(Y, 1e-6) == [1, 3]


def test_vertical_joints_get_no_gravity_parameter():
    """The IRB 120's joint 1 is vertical (it turns about the base z, gravity along -z): no
    K{joint 1}_ term, its joint 2 some. With its TOML's link 1 at alpha 180 deg (and link 2 at
    0, as the TOML has it), axes 2 and 3 are vertical too, up to cos(pi)'s rounding
    (Rx(pi) z = (0, -1.2e-16, -1)): gravity exerts no torque about them, so no K2_ or K3_
    term, only the wrist's. Catches the no-torque threshold dropped (rounding-size columns
    kept as parameters)."""
    from calib.robot.description import load_robot, robot_from_dict
    from calib.robot.gravity import serial_gravity_model

    data = _toml("abb_irb120")
    first, second = (lk["name"] for lk in data["links"][:2])
    selected = serial_gravity_model(load_robot("abb_irb120")).selected
    assert not [n for n in selected if n.startswith(f"K{first}_")]
    assert [n for n in selected if n.startswith(f"K{second}_")]
    assert data["links"][1]["alpha_deg"] == 0.0
    data["links"][0]["alpha_deg"] = 180.0
    joints = {n.partition("_")[0] for n in serial_gravity_model(
        robot_from_dict(data, "irb120_flipped.toml")
    ).selected}  # fmt: skip
    assert joints == {"K4", "K5", "K6"}


# --------------------------------------------------------------------- calib.robot.structure


def _link_of(robot_toml: dict[str, Any], variable: str) -> str:
    """The actuated link a joint variable drives (a link's variable defaults to q + its name)."""
    return next(
        lk["name"] for lk in robot_toml["links"]
        if lk["joint"] == "actuated" and lk.get("variable", "q" + lk["name"]) == variable
    )  # fmt: skip


def test_transmission_harmonics_turn_with_h_times_the_joint_maps_angle():
    """The KUKA KR 6's TOML maps q2 with offset_deg 90: its link's h-th transmission terms are
    cos and sin of h (q2 + 90 deg), coefficient h on q2 and phase h x 90 deg. Catches the phase
    not multiplied by h."""
    from calib.robot.description import load_robot
    from calib.robot.structure import serial_structure

    data = _toml("kuka_kr6r900sixx")
    assert data["joint_map"]["q2"] == {"offset_deg": 90.0}
    name = _link_of(data, "q2")
    robot = load_robot("kuka_kr6r900sixx")
    terms = {t.gain: t for t in serial_structure(robot, transmission=2).compliance}
    j = robot.joints.index("q2")
    for h in (1, 2):
        for tag, func in (("c", "cos"), ("s", "sin")):
            t = terms[f"TE{h}{tag}_{name}"]
            assert (t.link, t.func) == (name, func)
            assert t.coeffs[j] == h and sum(abs(c) for c in t.coeffs) == h
            assert t.offset == pytest.approx(h * math.pi / 2, abs=1e-12)


def test_the_parallelograms_transmission_terms_include_the_upper_arm():
    """The Smart H4's TOML: the upper arm ([parallelogram] upper_arm) is driven by its own
    joint, so +TE1 gives it TE1c and TE1s like every other single-joint link. Catches the upper
    arm (off the chain) left out."""
    from calib.robot.description import load_robot
    from calib.robot.structure import parallelogram_structure

    upper = _toml("smart_h4")["parallelogram"]["upper_arm"]
    gains = [t.gain for t in parallelogram_structure(load_robot(), transmission=1).compliance]
    assert {f"TE1c_{upper}", f"TE1s_{upper}"} <= set(gains)


def test_next_axis_direction_is_z_after_rx_alpha_ry_beta():
    """By hand (scipy's rotations): z after Rx(alpha) Ry(beta) against z, for alpha, beta in 0
    and 180 deg. Catches beta ignored."""
    from calib.robot.description import Link
    from calib.robot.structure import _axis_direction

    for al, be in ((0.0, 0.0), (math.pi, 0.0), (0.0, math.pi), (math.pi, math.pi), (0.3, 2.9)):
        z = Rotation.from_euler("XY", [al, be]).as_matrix()[:, 2]
        want = 1.0 if z[2] >= 0 else -1.0
        assert _axis_direction(Link("x", "actuated", alpha=al, beta=be)) == want, (al, be)


def test_weight_carrying_links_are_the_second_and_third_actuated():
    """The IRB 120's TOML: its second and third actuated links (joints 2 and 3) carry the weight;
    serial compliance puts G1 cos on the first, G2 cos and G3 sin on the second. Catches the
    first two actuated links (the waist), G3 as a cosine."""
    from calib.robot.description import load_robot
    from calib.robot.structure import serial_structure, weight_carrying_links

    data = _toml("abb_irb120")
    actuated = [lk["name"] for lk in data["links"] if lk["joint"] == "actuated"]
    robot = load_robot("abb_irb120")
    assert weight_carrying_links(robot) == (actuated[1], actuated[2])
    terms = serial_structure(robot, compliance=True).compliance
    got = [(t.gain, t.link, t.func) for t in terms]
    assert got == [
        ("G1", actuated[1], "cos"), ("G2", actuated[2], "cos"), ("G3", actuated[2], "sin")
    ]  # fmt: skip


def test_the_virtual_joint_carries_the_joint_maps_offsets():
    """The Smart H4's TOML with a joint map offsetting q2 by 10 deg and q2p by -4 deg: the
    serial model's virtual joint angle (docstring of _loop_as_serial, Eq. 3) is pi + crank -
    upper + theta of the forearm, each with its theta and offset: pi - 4 - 10 - 83 deg at zero
    joints. Catches the offsets subtracted the other way."""
    from calib.robot.description import robot_from_dict
    from calib.robot.structure import serial_structure

    data = _toml("smart_h4")
    data["joint_map"] = {"q2": {"offset_deg": 10.0}, "q2p": {"offset_deg": -4.0}}
    robot = robot_from_dict(data, "h4_offsets.toml")
    links = {lk["name"]: lk for lk in data["links"]}
    loop = data["parallelogram"]
    chain = data["robot"]["chain"]
    forearm = chain[chain.index(loop["lever"]) + 1]
    want = math.pi + math.radians(
        links[loop["crank"]].get("theta_deg", 0.0) - 4.0
        - links[loop["upper_arm"]].get("theta_deg", 0.0) - 10.0
        + links[forearm].get("theta_deg", 0.0)
    )  # fmt: skip
    virtual = next(cl for cl in serial_structure(robot).chain if cl.name == forearm)
    assert virtual.link.theta + virtual.offset == pytest.approx(want, abs=1e-12)


def test_parameters_follow_the_description_and_the_base_is_nominal_zero():
    """The Smart H4's TOML lists link 2 (the upper arm) before 2p (the crank): the structure's
    candidates keep that order (the upper arm inserted before the crank, the paper's branch);
    the base offsets' nominal values are 0. Catches the upper arm listed after the crank, a_0
    refused by nominal_value."""
    from calib.robot.description import load_robot
    from calib.robot.structure import parallelogram_structure

    names = [lk["name"] for lk in _toml("smart_h4")["links"]]
    s = parallelogram_structure(load_robot())
    links = [c.rpartition("_")[2] for c in s.candidates if not c.endswith("_0")]
    links = [n for n in dict.fromkeys(links) if n in names]
    assert links == [n for n in names if n in links]
    for k in ("a", "b", "alpha", "beta", "theta", "d"):
        assert s.nominal_value(f"{k}_0") == 0.0


# ------------------------------------------------------------------ calib.robot.double_loop


def test_double_loop_refuses_what_it_cannot_model():
    """The IRB 460 (TOML): a compliance of 2 gains is none of 0, 3 or 4; an error named for no
    parameter is refused, not ignored; with the wrist loop's coupler w 10 % longer than the
    TOML's the levelled plate's angle is no longer linear in the joints, and the 5-row serial
    chain refuses it. The base offsets' nominal values are 0. Catches the gain count
    unchecked, the unknown name ignored, the linearity check that never fires, a_0 refused."""
    from calib.errors import CalibError
    from calib.robot.description import load_robot, robot_from_dict
    from calib.robot.double_loop import (
        double_loop_structure,
        equivalent_serial_structure,
        evaluate_double_loop,
    )

    robot = load_robot("abb_irb460")
    with pytest.raises(CalibError, match="0, 3 or 4"):
        double_loop_structure(robot, compliance=2)
    s = double_loop_structure(robot)
    for k in ("a", "b", "alpha", "beta", "theta", "d"):
        assert s.nominal_value(f"{k}_0") == 0.0
    q = np.radians([[10.0, 20.0, 30.0, 40.0]])
    with pytest.raises(CalibError, match="unknown parameter 'a_9'"):
        evaluate_double_loop(s, q, {"a_9": 1e-3})
    data = _toml("abb_irb460")
    w = next(lk for lk in data["links"] if lk["name"] == "w")
    assert w["joint"] == "passive"
    w["a_m"] *= 1.1
    with pytest.raises(CalibError, match="not linear in the joints"):
        equivalent_serial_structure(robot_from_dict(data, "irb460_long_w.toml"))

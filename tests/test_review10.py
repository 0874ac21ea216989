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


# --------------------------------------------------------------------- calib.design.criteria


def test_facing_is_a_cone_about_the_probes_z_axis_towards_the_tracker():
    """By hand: a probe at the origin with z up, the tracker at 45 deg and at 75 deg from z
    (both 2 m away) and straight below: within 60 deg only the first; with min_height the
    probe's own height decides. Catches the half-angle taken in radians, the line of sight
    reversed."""
    from calib.design.criteria import facing

    T = np.tile(np.eye(4), (3, 1, 1))
    T[2, 2, 3] = 0.5
    for angle, want in ((45.0, True), (75.0, False), (180.0, False)):
        a = math.radians(angle)
        vis = facing((2 * math.sin(a), 0.0, 2 * math.cos(a)))(np.zeros((3, 6)), T)
        assert vis.tolist() == [want] * 3, angle
    vis = facing((0.0, 0.0, 2.0), min_height=0.2)(np.zeros((3, 6)), T)
    assert vis.tolist() == [False, False, True]


def _h4_at_gamma(gammas_deg: list[float]) -> tuple[Any, np.ndarray]:
    from calib.robot.description import load_robot

    robot = load_robot()
    q = np.tile(np.array(robot.home, dtype=float), (len(gammas_deg), 1))
    q[:, 2] = q[:, 1] - np.radians(gammas_deg)  # gamma = q2 - q2p (no joint map on the H4)
    return robot, q


def test_singularity_margin_is_on_the_absolute_sine_and_can_be_overridden():
    """The Smart H4's TOML gives a 10 deg margin. By hand, at gamma 5, -5, -95, 25 and 90 deg:
    |sin gamma| is below sin(10 deg) only at 5 and -5 (|sin(-95 deg)| = 0.996 is far from
    folding, though sin(-95 deg) is negative); with singularity_margin 30 deg, 25 deg as well.
    Catches the sine without its absolute value, the override ignored."""
    from calib.design.criteria import Constraints

    assert _toml("smart_h4")["parallelogram"]["singularity_margin_deg"] == 10.0
    robot, q = _h4_at_gamma([5.0, -5.0, -95.0, 25.0, 90.0])
    bad = Constraints().reasons(robot, q)["singularity margin"]
    assert bad.tolist() == [True, True, False, False, False]
    bad = Constraints(singularity_margin=math.radians(30)).reasons(robot, q)["singularity margin"]
    assert bad.tolist() == [True, True, False, True, False]


def test_a_visibility_mask_of_another_length_is_refused():
    """A one-element mask for three candidates would broadcast: it must be refused. Catches
    the shape check reduced to a dimension check."""
    from calib.design.criteria import Constraints
    from calib.errors import CalibError

    robot, q = _h4_at_gamma([90.0, 80.0, 100.0])
    with pytest.raises(CalibError, match="visibility mask"):
        Constraints(visible=[True]).reasons(robot, q)


def test_candidate_scales_make_the_feasible_information_diagonal_one_per_pose():
    """By definition (the CandidateSet docstring: RMS weighted column norm per pose over the
    feasible candidates), the scaled information of all feasible candidates has n_ok on its
    diagonal. Catches the scales divided by n for sqrt(n)."""
    from calib.design.criteria import candidate_set
    from calib.fit.models import make_model
    from calib.robot.description import load_robot
    from tests.conftest import random_q

    robot = load_robot()
    c = candidate_set(make_model("parallelogram", robot), random_q(robot, 30, 3))
    ok = np.flatnonzero(c.feasible)
    np.testing.assert_allclose(np.diag(c.information(ok)), len(ok), rtol=1e-12)


def test_a_nearly_singular_information_matrix_scores_minus_infinity():
    """By hand: diag(1e-14, 1) has its smallest eigenvalue under 1e-12 of its largest: -inf for
    every criterion; diag(1e-6, 1) scores D = log(1e-6) / 2. Catches the relative singularity
    test dropped."""
    from calib.design.criteria import score_matrix

    W = np.eye(2)
    for crit in ("D", "O1", "O5", "validation"):
        assert score_matrix(crit, np.diag([1e-14, 1.0]), 6, W) == -math.inf
    assert score_matrix("D", np.diag([1e-6, 1.0]), 6, W) == pytest.approx(math.log(1e-6) / 2)


# ------------------------------------------------------------ calib.design.target_selection


@pytest.fixture(scope="module")
def smr_campaign(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, list[str], list[list[str]]]:
    """A simulated IRB 120 campaign of 12 configurations, three SMRs each (the file's rows)."""
    from tests.conftest import simulated_irb120_smrs

    path = tmp_path_factory.mktemp("smrs") / "S.csv"
    header, rows = simulated_irb120_smrs(path, "--poses", "12")
    return path, header, rows


def test_group_configurations_by_first_appearance():
    """By hand: keys a, b, a, c -> configurations 0, 1, 0, 2 with rows (0, 2), (1,), (3,).
    Catches the last configuration's rows dropped."""
    from calib.design.target_selection import group_configurations

    config, members = group_configurations(["a", "b", "a", "c"])
    assert config.tolist() == [0, 1, 0, 2]
    assert [m.tolist() for m in members] == [[0, 2], [1], [3]]


def test_target_candidates_take_each_configurations_joints_and_refuse_gaps(smr_campaign):
    """The file's own rows are the oracle: candidate c's joints are those of the first row of
    pose_id c (every third row: three SMRs each), the file's degrees in radians; the feasible
    candidates' scaled information has n_ok on its diagonal (RMS per configuration); indices
    with a gap (0, 2) are refused. Catches the joints of the first C rows, the scales divided
    by n, the gap accepted."""
    from calib.data.dataset import read_dataset
    from calib.design.target_selection import configuration_candidates, dataset_candidates
    from calib.errors import CalibError
    from calib.fit.models import make_model
    from calib.fit.target_files import rows_from_dataset
    from calib.robot.description import load_robot

    path, header, rows = smr_campaign
    robot = load_robot("abb_irb120")
    model = make_model("serial", robot)
    data = read_dataset(path, robot.joint_columns)
    tc = dataset_candidates(model, data)
    first: dict[str, list[str]] = {}
    for r in rows:
        first.setdefault(r[header.index("pose_id")], r)
    cols = [header.index(f"q{j}_deg") for j in range(1, 7)]
    want = np.radians([[float(r[c]) for c in cols] for r in first.values()])
    np.testing.assert_allclose(tc.candidates.q, want, atol=1e-12)
    cands = tc.candidates
    ok = np.flatnonzero(cands.feasible)
    np.testing.assert_allclose(np.diag(cands.information(ok)), len(ok), rtol=1e-9)
    rows_ = rows_from_dataset(data, 5e-5, 1e-4)
    config = np.repeat(np.arange(12), 3)
    config[config == 1] = 12  # configurations 0, 2..12: no 1
    with pytest.raises(CalibError, match=r"run 0\.\.C-1"):
        configuration_candidates(model, rows_, config)


def test_a_candidates_file_with_per_axis_sigmas_is_a_target_campaign():
    """By the docstring: a target column or any per-row sigma column (sigma_mm, sigma_deg or a
    per-axis sigma_x_mm ...) makes a target campaign; joints and positions alone do not.
    Catches the per-axis sigma columns missed."""
    from calib.design.target_selection import is_target_header

    base = ["pose_id", "q1_deg", "x_mm"]
    assert not is_target_header(base)
    for col in ("target", "sigma_mm", "sigma_deg", "sigma_x_mm", "sigma_y_mm", "sigma_z_mm"):
        assert is_target_header([*base, col]), col


def test_select_from_file_keeps_the_files_joints_and_their_joint_rule_values(
    smr_campaign, tmp_path
):
    """The campaign with configuration 0's q1 written 360 deg beyond its +-165 deg limit (the
    TOML's): q_read is the file's value (read with csv here), q the joint rule's, 360 deg
    less, inside the limit; every other joint the file's. Catches q_read and q exchanged."""
    import csv

    from calib.design.target_selection import select_from_file
    from calib.fit.models import make_model
    from calib.robot.description import load_robot

    _, header, rows = smr_campaign
    assert _toml("abb_irb120")["limits"]["q1"] == [-165.0, 165.0]
    i1, pid = header.index("q1_deg"), header.index("pose_id")
    rows = [list(r) for r in rows]
    moved = [k for k, r in enumerate(rows) if r[pid] == "0"]
    for k in moved:  # inside +-165: 360 deg the other way is beyond it
        q1 = float(rows[k][i1])
        rows[k][i1] = repr(q1 + 360.0 if q1 < 0 else q1 - 360.0)
    path = tmp_path / "S.csv"
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows([header, *rows])
    fs = select_from_file(make_model("serial", load_robot("abb_irb120")), str(path), 8)
    cols = [header.index(f"q{j}_deg") for j in range(1, 7)]
    read = np.radians([[float(r[c]) for c in cols] for r in rows])
    np.testing.assert_allclose(fs.q_read, read, atol=1e-12)
    want = read.copy()
    want[moved, 0] -= np.sign(read[moved, 0]) * 2 * np.pi
    np.testing.assert_allclose(fs.q, want, atol=1e-12)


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


# ------------------------------------------------------------------ calib.use.compensation


def _h4_model() -> Any:
    from calib.fit.models import make_model
    from calib.robot.description import load_robot

    return make_model("parallelogram", load_robot())


def test_seed_waist_turns_towards_the_target_in_the_base_frame():
    """By hand: base_T (tracker from base) turns 90 deg about z and moves by (5, 1, 0); targets
    written here from base-frame positions p as R p + t: the seed's waist angle is
    atan2(p_y, p_x) of those base-frame positions. Catches atan2's arguments exchanged."""
    from calib.use.compensation import seed_joints

    model = _h4_model()
    R = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    base_T = np.eye(4)
    base_T[:3, :3], base_T[:3, 3] = R, [5.0, 1.0, 0.0]
    p_base = np.array([[2.0, 0.5, 0.4], [-1.0, 1.5, 0.3], [0.3, -2.0, 0.2]])
    T = np.tile(np.eye(4), (3, 1, 1))
    T[:, :3, 3] = p_base @ R.T + base_T[:3, 3]
    q = seed_joints(model, T, base_T)
    np.testing.assert_allclose(q[:, 0], np.arctan2(p_base[:, 1], p_base[:, 0]), atol=1e-12)


def test_an_unknown_target_frame_is_refused():
    """A typo in the frame name must be refused, not taken as the base frame. Catches the
    check dropped."""
    from types import SimpleNamespace

    from calib.errors import CalibError
    from calib.use.compensation import targets_in_tracker

    cal = SimpleNamespace(base_T=np.eye(4))
    with pytest.raises(CalibError, match="target frame 'bsae'"):
        targets_in_tracker(cal, np.tile(np.eye(4), (1, 1, 1)), "bsae")  # type: ignore[arg-type]


def test_program_gaps_are_the_unsolved_runs_between_solved_points():
    """By hand: solved 0, 3, 4, 6 of 0..7 -> gaps (1, 2) and (5, 5); neighbours 3, 4 have none,
    the unsolved 7 at the end is no gap. Catches an empty gap between neighbours."""
    from calib.use.compensation import program_gaps

    ok = np.array([1, 0, 0, 1, 1, 0, 1, 0], dtype=bool)
    assert program_gaps(ok) == [(1, 2), (5, 5)]


def test_corrections_are_wrapped_across_180_deg():
    """By hand: q = 3.1 rad against q_nominal = -3.1 rad is a correction of 6.2 - 2 pi rad.
    Catches the difference not wrapped."""
    from calib.use.compensation import Compensation

    z = np.zeros(1)
    c = Compensation(
        np.array([[3.1, 0.2]]), np.array([[-3.1, 0.1]]), np.ones(1, bool), ("",), z, z, z,
        np.zeros(1, bool),
    )  # fmt: skip
    np.testing.assert_allclose(c.corrections, [[6.2 - 2 * np.pi, 0.1]], atol=1e-12)


def _attempt(start: str, reason: str, stalled: bool, beyond: bool, pos: float) -> Any:
    from calib.use.compensation import _Attempt

    return _Attempt(start, reason, stalled, beyond, pos, 0.0)


def test_failure_reasons_say_beyond_reach_and_out_of_reach_only_where_shown():
    """By the docstring: a start that found the target beyond the reach sphere decides, wherever
    it came; every start stalled at one distance is out of reach, but a refused start among
    them (not stalled) leaves it unproven. Catches the beyond-reach attempt heeded only when
    first, 'any stalled' for 'every stalled'."""
    from calib.use.compensation import _failure_reason

    a = _attempt("the nominal solution", "stalled at 2 mm", True, False, 2e-3)
    b = _attempt("a configuration of the pool", "beyond the reach sphere", False, True, 0.1)
    assert _failure_reason([a, b]) == "beyond the reach sphere"
    c = _attempt("the given joints", "outside the joint limits", False, False, 2e-3)
    assert not _failure_reason([a, c]).startswith("out of reach")
    assert _failure_reason([a, a]).startswith("out of reach")


def _solution(q: float, ok: bool, reason: str) -> Any:
    from calib.use.joint_solve import JointSolution

    f = np.zeros(1, bool)
    return JointSolution(
        np.full((1, 6), q), np.array([ok]), np.ones(1), np.ones(1), np.ones(1, int), (reason,),
        f, np.array([not ok]), f,
    )  # fmt: skip


def test_merge_replaces_solved_rows_and_forced_ones():
    """By the docstring: b's row replaces a's where b solved it, or where force says so even
    unsolved (with b's reason). Catches force ignored."""
    from calib.use.compensation import _merge

    a = _solution(1.0, False, "old")
    b = _solution(2.0, False, "new")
    assert _merge(a, b, np.array([0])).reasons == ("old",)
    got = _merge(a, b, np.array([0]), force=np.array([True]))
    assert got.reasons == ("new",) and got.q[0, 0] == 2.0


def test_pool_starts_are_the_nearest_poses_nearest_first():
    """numpy's brute force over the pool's poses (position squared plus 3 - trace(R_t^T R)) is
    the oracle: the returned indices are the RANDOM_SEEDS smallest, in increasing distance.
    (numpy's argpartition happens to return so few already sorted; the explicit sort is what
    the order rests on.)"""
    from types import SimpleNamespace

    from calib.use.compensation import RANDOM_SEEDS, _nearest_in_pool

    model = _h4_model()
    zero = np.zeros(len(model.parameters))
    cal = SimpleNamespace(base_T=np.eye(4), tool_T=np.eye(4))
    T = model.evaluate(np.array([[0.1, -1.5, -3.2, 0.2, 0.3, 0.4]]), zero).poses
    T[:, :3, 3] += [0.05, -0.02, 0.03]
    pool_q, order = _nearest_in_pool(model, zero, cal, T, np.ones(1, bool))  # type: ignore[arg-type]
    P = model.evaluate(pool_q, zero).poses
    d = np.sum((P[:, :3, 3] - T[0, :3, 3]) ** 2, axis=1)
    d += 3.0 - np.einsum("ij,nij->n", T[0, :3, :3], P[:, :3, :3])
    np.testing.assert_allclose(d[order[0]], np.sort(d)[:RANDOM_SEEDS], rtol=1e-9, atol=1e-12)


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


# ---------------------------------------------------------------- calib.fit.crossvalidation


def _joints_data(n_configurations: int, repeat: int = 2) -> Any:
    from types import SimpleNamespace

    q = np.repeat(np.arange(n_configurations, dtype=float)[:, None] * [0.1, 0.2], repeat, axis=0)
    return SimpleNamespace(q=q, extra={}, path="cv.csv")


def test_folds_deal_the_shuffled_configurations_round_robin():
    """numpy's default_rng(seed).permutation is the oracle of the shuffle: the i-th configuration
    of the shuffled order goes to fold i mod k; every row follows its configuration (each
    appears twice); leave-one-out keeps file order. Catches configurations dealt by their
    shuffled number instead of their place."""
    from calib.fit.crossvalidation import assign_folds

    data = _joints_data(7)
    order = np.random.default_rng(5).permutation(7)
    want = np.empty(7, dtype=int)
    want[order] = np.arange(7) % 3
    assert assign_folds(data, 3, seed=5).tolist() == np.repeat(want, 2).tolist()
    assert assign_folds(data, None).tolist() == np.repeat(np.arange(7), 2).tolist()


def test_a_negative_seed_is_refused_even_where_unused():
    """--seed -1 is refused for every fold definition (in order and leave-one-out too), as the
    docstring's CalibError says. Catches the check made only where the seed is used."""
    from calib.errors import CalibError
    from calib.fit.crossvalidation import assign_folds

    data = _joints_data(5)
    for k, in_order in ((None, False), (3, True), (3, False)):
        with pytest.raises(CalibError, match="--seed must be >= 0"):
            assign_folds(data, k, seed=-1, in_order=in_order)


def _errors(mm: list[float]) -> Any:
    from calib.fit.crossvalidation import Errors

    v = np.array(mm)
    return Errors(v, np.zeros(0), {"position_mm": {"mean": float(v.mean()) if v.size else 0.0}})


def test_rejection_effect_is_over_the_folds_that_rejected():
    """By hand: fold 1 rejected rows (held out 1, 3 mm; without rejection 2, 6 mm), fold 2 did
    not (5, 5, 5 mm): 2 rows, 2 mm with and 4 mm without. Catches fold 2's rows counted."""
    from types import SimpleNamespace

    from calib.fit.crossvalidation import rejection_effect

    f1 = SimpleNamespace(held_out=_errors([1, 3]), without_rejection=_errors([2, 6]),
                         held_out_rows=2)  # fmt: skip
    f2 = SimpleNamespace(held_out=_errors([5, 5, 5]), without_rejection=None, held_out_rows=3)
    got = rejection_effect(SimpleNamespace(fitted=[f1, f2]))  # type: ignore[arg-type]
    assert got == {"folds": 1, "rows": 2, "with_mm": 2.0, "without_mm": 4.0}


def test_pooled_statistics_and_ratios_by_hand():
    """By hand: held out 1, 2, 3 and 6 mm (two folds), baseline 4, 4, 8, 8 mm: mean 3, std
    (population) sqrt(3.5), ratio 3 / 6 = 0.5; a failed fold's rows do not count; a fold over a
    zero baseline has no ratio. Catches the std with ddof 1, the ratio inverted, the zero
    baseline divided by."""
    from calib.fit.crossvalidation import CrossValidation, FoldResult

    folds = (
        FoldResult(1, ("a",), 2, 5, held_out=_errors([1, 2]), baseline=_errors([4, 4])),
        FoldResult(2, ("b",), 2, 5, held_out=_errors([3, 6]), baseline=_errors([8, 8])),
        FoldResult(3, ("c",), 4, 3, error="failed"),
    )
    cv = CrossValidation("m", "d.csv", 3, 0, False, False, folds)
    pooled = cv.pooled()
    assert pooled["rows"] == 4
    pos = pooled["held_out"]["position_mm"]
    assert pos["mean"] == pytest.approx(3.0) and pos["std"] == pytest.approx(math.sqrt(3.5))
    assert pooled["ratio"] == pytest.approx(0.5)
    zero = FoldResult(4, ("d",), 1, 5, held_out=_errors([1.0]), baseline=_errors([0.0]))
    assert zero.ratio is None


# ------------------------------------------------------------------- calib.cli.dispatch


def _plugin(action: Any) -> Any:
    """A plugin adding `h4 boom`, whose command runs `action`."""

    def plugin(commands: Any) -> None:
        p = commands.sub.add_parser("boom")
        p.set_defaults(func=lambda args: action())

    return plugin


def test_exit_statuses_by_kind_of_ending(capsys, tmp_path, monkeypatch):
    """interfaces.md: bad input (CalibError, OSError) is one line and status 2, Ctrl-C 130, and
    a command's own status is passed on. Catches the OSError's and CalibError's status 1, the
    interrupt's 1, the command's status dropped."""
    from calib.cli.dispatch import main
    from calib.errors import CalibError

    monkeypatch.chdir(tmp_path)

    def missing() -> None:
        raise FileNotFoundError(2, "No such file or directory", "in.csv")

    def bad() -> None:
        raise CalibError("a bad value")

    def interrupted() -> None:
        raise KeyboardInterrupt

    assert main(["boom"], plugins=[_plugin(missing)]) == 2
    assert capsys.readouterr().err.strip() == "h4: error: in.csv: No such file or directory"
    assert main(["boom"], plugins=[_plugin(bad)]) == 2
    assert "a bad value" in capsys.readouterr().err
    assert main(["boom"], plugins=[_plugin(interrupted)]) == 130
    assert main(["boom"], plugins=[_plugin(lambda: 3)]) == 3


def test_a_plugin_that_cannot_import_is_named_in_the_help():
    """A plugin raising ImportError adds nothing and the epilog names it; with none missing the
    epilog says nothing is missing. Catches the note written the wrong way round."""
    from calib.cli.dispatch import build_parser

    def broken(commands: Any) -> None:
        raise ImportError("No module named 'mujoco'")

    assert "No module named 'mujoco'" in (build_parser([broken]).epilog or "")
    assert "not available" not in (build_parser([]).epilog or "")


# ------------------------------------------------------------------- calib.cli.describe

URDF = Path(__file__).resolve().parent / "data" / "abb_irb120.urdf"


def test_describe_refuses_wrong_argument_counts(capsys, tmp_path):
    """`h4 describe --check` takes a TOML and a URDF and no --out; `h4 describe` one URDF and
    --out: each misuse is refused by its usage line (status 2). Catches --out accepted with
    --check, a second URDF silently ignored."""
    from calib.cli.dispatch import main

    toml = str(ROBOTS / "abb_irb120.toml")
    out = str(tmp_path / "x.toml")
    assert main(["describe", "--check", toml, str(URDF), "--out", out], plugins=[]) == 2
    assert "(and no --out)" in capsys.readouterr().err
    assert main(["describe", str(URDF), str(URDF), "--out", out], plugins=[]) == 2
    assert "h4 describe ROBOT.urdf --out ROBOT.toml" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


def test_described_robot_is_named_after_the_out_files_stem(tmp_path):
    """The written description, read with tomllib: [robot] name is --out's stem ("arm" for
    arm.toml). Catches the name taken with its suffix."""
    from calib.cli.dispatch import main

    assert main(["describe", str(URDF), "--out", str(tmp_path / "arm.toml")], plugins=[]) == 0
    data = tomllib.loads((tmp_path / "arm.toml").read_text(encoding="utf-8"))
    assert data["robot"]["name"] == "arm"


def test_describe_check_reports_the_flange_position_in_mm(capsys, tmp_path):
    """The IRB 120's TOML with the upper arm's a_m 1 mm longer: a pure translation inside the
    chain moves the flange by exactly 1 mm at every joint value (hand geometry), so the
    check says "flange position 1 mm" and refuses it (status 2); the shipped TOML only has its
    flange frame turned (ROS-I's tool0 convention): said, status 0. Catches the position in
    um, the turned flange refused."""
    from calib.cli.dispatch import main

    text = (ROBOTS / "abb_irb120.toml").read_text(encoding="utf-8")
    old = "a_m = 0.270 "
    assert text.count(old) == 1
    (tmp_path / "long.toml").write_text(text.replace(old, "a_m = 0.271 "), encoding="utf-8")
    check = ["describe", "--check", "--poses", "20"]
    assert main([*check, str(tmp_path / "long.toml"), str(URDF)], plugins=[]) == 2
    assert "flange position 1 mm" in capsys.readouterr().out
    assert main([*check, str(ROBOTS / "abb_irb120.toml"), str(URDF)], plugins=[]) == 0
    assert "turned by a constant 180 deg" in capsys.readouterr().out


# ------------------------------------------------------------------- calib.cli.iso9283


def test_iso9283_register_reports_the_misfit_in_mm(capsys, tmp_path):
    """tests/test_iso9283.py's cycles: a 0.1 mm bias and 0.03 mm scatter per axis; registered
    on the cycles themselves (no split), the base absorbs the bias and the misfit left is the
    scatter's: a median of about chi(3)'s median x 0.03 mm = 0.046 mm (scipy.stats), between
    a third and three times that. Catches the misfit printed in metres as millimetres."""
    import re

    import scipy.stats

    from calib.cli.dispatch import main
    from tests.test_iso9283 import _cycles

    data, params = _cycles(tmp_path)
    assert main(["iso9283", str(data), str(params), "--register", "base"], plugins=[]) == 0
    found = re.search(r"median misfit ([0-9.]+) mm", capsys.readouterr().out)
    assert found is not None
    typical = scipy.stats.chi.median(3) * 0.03
    assert typical / 3 < float(found.group(1)) < 3 * typical


# --------------------------------------------------------------- calib.data.group_journal


def test_recovery_removes_a_killed_writes_temporary_and_backup_files(tmp_path):
    """A folder with a temporary and a backup file of PARAMS.json (no journal: the write was
    killed before its renames): both removed, and said; the output itself kept. Catches the
    backups left."""
    from calib.data.group_journal import recover

    (tmp_path / "PARAMS.json").write_text("{}")
    stray = [tmp_path / ".PARAMS.json.x1.tmp", tmp_path / ".PARAMS.json.x2.bak"]
    for p in stray:
        p.write_text("partial")
    notes = recover([tmp_path], ["PARAMS.json"])
    assert not any(p.exists() for p in stray) and (tmp_path / "PARAMS.json").exists()
    assert notes and "removed 2 temporary files" in notes[0]


def test_finishing_a_journal_removes_its_backups_and_an_unreadable_one(tmp_path):
    """A journal listing one rename (its temporary still there) and a backup: the target gets
    the temporary's text, the backup and the journal go. A journal without "renames" is
    unreadable: removed and said, not a crash. Catches the backups kept, the KeyError
    uncaught."""
    import json

    from calib.data.group_journal import recover

    target, tmp, bak = tmp_path / "A.csv", tmp_path / ".A.csv.1.tmp", tmp_path / ".A.csv.1.bak"
    target.write_text("old")
    tmp.write_text("new")
    bak.write_text("old")
    journal = tmp_path / ".h4-group-1.json"
    entry = {"target": str(target), "tmp": str(tmp), "backup": str(bak)}
    journal.write_text(json.dumps({"renames": [entry]}))
    notes = recover([tmp_path], [])
    assert target.read_text() == "new" and not tmp.exists() and not bak.exists()
    assert not journal.exists() and "completed a write" in notes[0]
    journal.write_text(json.dumps({"entries": []}))
    notes = recover([tmp_path], [])
    assert not journal.exists() and "unreadable journal" in notes[0]


# --------------------------------------------------------------------- calib.fit.identify


def test_fit_options_refuse_a_zero_sigma_and_an_unknown_rejection():
    """FitOptions' docstring: a non-positive sigma is refused, either of the two; so is a
    rejection that calib.fit.robust does not know. Catches 'either positive' for 'both', the
    rejection unchecked."""
    from calib.errors import CalibError
    from calib.fit.identify import FitOptions

    for kw in ({"sigma_pos": 0.0}, {"sigma_rot": 0.0}):
        with pytest.raises(CalibError, match="must be positive"):
            FitOptions(**kw)  # type: ignore[arg-type]
    with pytest.raises(CalibError, match="unknown rejection 'nearest'"):
        FitOptions(rejection="nearest")


def test_measurements_count_three_rows_a_point_and_six_a_pose():
    """The Smart H4's 34-parameter model, by hand: 10 points and 2 poses with orientation are
    3 x 10 + 6 x 2 = 42 rows, 8 points and 2 poses 36: enough; 10 points alone 30: too few,
    refused. Positions alone are marked without orientation. Catches positions marked with
    orientation (which would count 60 rows)."""
    from calib.errors import CalibError
    from calib.fit.identify import measurements
    from tests.conftest import random_q

    model = _h4_model()
    assert len(model.parameters) == 34
    q = random_q(model.robot, 12, 0)
    P = np.zeros((12, 3))
    m = measurements(model, q[:12], P)
    assert not m.has_orientation.any()
    rot = np.zeros(12, bool)
    rot[:2] = True
    measurements(model, q, P, np.tile(np.eye(3), (12, 1, 1)), rot)  # 42 rows
    rot10 = np.zeros(10, bool)
    rot10[:2] = True
    measurements(model, q[:10], P[:10], np.tile(np.eye(3), (10, 1, 1)), rot10)  # 36 rows
    with pytest.raises(CalibError, match="30 measurement rows"):
        measurements(model, q[:10], P[:10])


def test_exactly_as_many_rows_as_parameters_are_accepted():
    """By hand: a 30-parameter model (the H4's serial model) from 10 points is 30 rows, the
    fewest that can identify it: accepted; 9 points (27) refused. Catches '<=' for '<'."""
    from calib.errors import CalibError
    from calib.fit.identify import measurements
    from calib.fit.models import make_model
    from calib.robot.description import load_robot
    from tests.conftest import random_q

    model = make_model("serial", load_robot())
    assert len(model.parameters) == 30
    q = random_q(model.robot, 10, 1)
    measurements(model, q, np.zeros((10, 3)))
    with pytest.raises(CalibError, match="27 measurement rows"):
        measurements(model, q[:9], np.zeros((9, 3)))


def test_tool_rotations_are_theta_alpha_beta_of_the_last_two_frames():
    """By the docstring, with a parameter list that has every kind of frames 6 and 7 (the
    model's `parameters` override): theta, alpha and beta of both, in model order. Catches
    beta left out."""
    from calib.fit.identify import tool_rotation_parameters
    from calib.fit.models import make_model
    from calib.robot.description import load_robot

    kinds = ("theta", "d", "a", "alpha", "beta")
    names = tuple(f"{k}_{n}" for n in ("5", "6", "7") for k in kinds)
    model = make_model("serial", load_robot("abb_irb120"), parameters=names)
    want = [f"{k}_{n}" for n in ("6", "7") for k in ("theta", "alpha", "beta")]
    assert tool_rotation_parameters(model) == want


def test_identifiable_subset_tries_the_tool_rotations_last():
    """A made-up Jacobian (numpy's random, full rank) whose theta_6 column is d_7's: the
    greedy tries the tool's rotations last, so d_7 (later in model order) is kept and theta_6
    dropped as a combination of it. Catches the model order used."""
    from calib.fit.identify import identifiable_subset

    model = _h4_model()
    names = model.parameters
    J = np.random.default_rng(3).normal(size=(80, len(names)))
    J[:, names.index("theta_6")] = J[:, names.index("d_7")]
    keep, dropped = identifiable_subset(J, model)
    assert "d_7" in keep and "theta_6" not in keep
    assert dropped == (("theta_6", "a combination of d_7"),)


def test_independent_columns_by_hand():
    """By hand: columns u = e1, v = e2, w = e3 and c = 3 u + 0.5 v over 5 rows, tried in the
    order w, u, c, v: w, u and c are kept, v = 2 c - 6 u dropped, its partners largest share
    first (in unit columns 2 |c| = 6.08 for c, -6 for u); the kept names come back in column
    order; with rank 2 only the first two tried. Catches the partners smallest share first,
    the trial order returned, the rank cap one too many."""
    from calib.fit.identify import independent_columns

    e = np.eye(5)
    u, v, w = e[:, 0], e[:, 1], e[:, 2]
    J = np.column_stack([u, v, w, 3 * u + 0.5 * v])
    names = ("u", "v", "w", "c")
    keep, dropped = independent_columns(J, names, ("w", "u", "c", "v"))
    assert keep == ("u", "w", "c")
    assert dropped == (("v", "a combination of c, u"),)
    keep, dropped = independent_columns(J, names, ("w", "u", "c", "v"), rank=2)
    assert keep == ("u", "w")

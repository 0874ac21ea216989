"""Issue 28: the 4-axis palletizer (ABB IRB 460) with its drive and levelling loops.

The description's `[[loops]]`, the exact double-loop model and its Jacobian (against central
differences), the equivalent 5-row serial chain, the MuJoCo twin (MuJoCo's own kinematics
closing every loop, against calib's model to 1e-9 m), the derived parameter lists (against a
count by hand) and a noise-free recovery of every identifiable parameter through the twin."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from calib.errors import CalibError
from calib.fit.identify import identify
from calib.fit.models import make_model, models_for
from calib.fit.weights import weighted_matrix
from calib.robot.description import ROBOTS_DIR, load_robot, robot_from_dict, robot_to_dict
from calib.robot.double_loop import double_loop_structure, evaluate_double_loop
from calib.robot.double_loop import equivalent_serial_structure as serial_structure
from calib.robot.kinematics import evaluate
from calib.robot.sampling import random_configurations
from calib.robot.transforms import rotvec_from_matrix

NAME = "abb_irb460"


@pytest.fixture(scope="module")
def robot():
    return load_robot(NAME)


@pytest.fixture(scope="module")
def q(robot):
    return random_configurations(robot, 100, np.random.default_rng(11))


def _in_plane_errors(s, rng, size=2e-3):
    """Errors on every candidate the twin can carry exactly: the loops' links only in their
    plane (theta, a), every other link and the base anything; no theta of a passive link."""
    loop = {n for lp in s.loops for n in (lp.upper_arm, lp.crank, lp.coupler, lp.lever)}
    e = {}
    for name in s.candidates:
        kind, _, link = name.rpartition("_")
        if (link in loop and kind not in ("theta", "a")) or (
            link in s.passive_links() and kind == "theta"
        ):
            continue
        e[name] = float(rng.uniform(-size, size))
    return e


def _pose_errors(A, B):
    dp = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    dw = np.linalg.norm(rotvec_from_matrix(A[:, :3, :3] @ np.swapaxes(B[:, :3, :3], 1, 2)), axis=1)
    return dp, dw


# ------------------------------------------------------------------------- the description


def test_description_loads_with_two_levelling_loops(robot):
    assert robot.joints == ("ax1", "ax2", "ax3", "ax4")
    assert [lp.name for lp in robot.extra_loops] == ["level_base", "level_wrist"]
    assert robot.loop.crank == "2p" and robot.link("g").parent == "1"
    again = robot_from_dict(robot_to_dict(robot), "again")
    assert again.extra_loops == robot.extra_loops and again.links == robot.links


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (('lever = "r2"', 'lever = "nope"'), r"\[\[loops\]\] 1 \(level_wrist\) lever: link 'nope'"),
        (('coupler = "r1"', 'coupler = "g"'), r"\[\[loops\]\] 0 \(level_base\) coupler: .*passive"),
        (('parent = "t"\n', ""), r"\[\[loops\]\] 1 \(level_wrist\) upper_arm: .*give it a parent"),
        (('name = "level_base"', 'name = "level_base"\nlevers = 2'), r"levers: unknown key"),
        (('coupler = "w"', 'coupler = "3p"'), r"coupler: link '3p' is closed by another loop"),
    ],
)
def test_bad_loops_are_one_line_errors_naming_the_key(tmp_path, edit, match):
    text = (ROBOTS_DIR / f"{NAME}.toml").read_text()
    assert edit[0] in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(CalibError, match=match) as exc:
        load_robot(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_a_passive_link_no_loop_closes_is_refused(tmp_path):
    text = (ROBOTS_DIR / f"{NAME}.toml").read_text()
    start = text.index('[[loops]]\nname = "level_wrist"')
    end = text.index("[tool_frame]")
    path = tmp_path / "one_loop.toml"
    path.write_text(text[:start] + text[end:])
    with pytest.raises(CalibError, match=r"\[\[links\]\] 'w': a passive link no loop closes"):
        load_robot(Path(path))


# ------------------------------------------------------------------------- the kinematics


def test_nominal_flange_stays_horizontal_and_turns_with_axes_1_and_4(robot, q):
    """The levelling loops at work: the flange's z axis is straight down at every
    configuration, and its heading is ax1 + ax4 (a hand oracle of the mechanism)."""
    ev = evaluate_double_loop(double_loop_structure(robot, tool=False), q)
    z = ev.poses[:, :3, 2]
    np.testing.assert_allclose(z, np.tile([0.0, 0.0, -1.0], (len(q), 1)), atol=1e-12)
    # axis 4 turns about z pointing down: about the world's vertical by -ax4
    x = ev.poses[:, :3, 0]
    heading = np.arctan2(x[:, 1], x[:, 0]) - (q[:, 0] - q[:, 3])
    spread = (heading - heading[0] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(spread).max() < 1e-12


def test_wrist_plate_angle_is_the_forearm_turned_back(robot, q):
    """Nominal parallelograms: the plate's angle relative to the forearm is -35 deg - ax3."""
    ev = evaluate_double_loop(double_loop_structure(robot), q)
    np.testing.assert_allclose(ev.passive["w"], math.radians(-35.0) - q[:, 2], atol=1e-12)


def test_jacobian_is_the_derivative_of_the_model(robot):
    """Every candidate's column (base, the path, the links off it through the closures, the
    gains) against central differences at random errors: to 1e-6 of the column's size."""
    s = double_loop_structure(robot, compliance=4)
    q = random_configurations(robot, 8, np.random.default_rng(3))
    rng = np.random.default_rng(4)
    e = {n: float(rng.uniform(-2e-3, 2e-3)) for n in s.candidates}
    J = evaluate_double_loop(s, q, e, jacobian=s.candidates).jacobian
    h = 1e-6
    for j, name in enumerate(s.candidates):
        ep, em = dict(e), dict(e)
        ep[name] += h
        em[name] -= h
        Tp = evaluate_double_loop(s, q, ep).poses
        Tm = evaluate_double_loop(s, q, em).poses
        dw = rotvec_from_matrix(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
        fd = np.concatenate([dw, (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)], axis=1)
        scale = max(np.abs(fd).max(), 1e-3)
        assert np.abs(fd - J[:, :, j]).max() < 1e-6 * scale, name


def test_equivalent_serial_chain_is_the_nominal_robot_and_misses_loop_errors(robot, q):
    """The 5-row chain (the lower arm, ax3 - ax2, the coupled row -ax3, the housing, ax4)
    equals the double loop at nominal; with the loops' lengths off it cannot follow (the
    passive angles are no longer linear in the joints)."""
    ser = serial_structure(robot)
    coupled = next(cl for cl in ser.chain if cl.name == "w")
    assert coupled.coeffs == (0.0, 0.0, -1.0, 0.0)
    dl = double_loop_structure(robot)
    dp, dw = _pose_errors(evaluate(ser, q).poses, evaluate_double_loop(dl, q).poses)
    assert dp.max() < 1e-12 and dw.max() < 1e-12
    e = {"a_3p": 2e-3, "a_r1": -2e-3, "a_r2": 2e-3}
    lin = evaluate_double_loop(dl, q, e).passive["w"]
    A = np.column_stack([q, np.ones(len(q))])
    res = lin - A @ np.linalg.lstsq(A, lin, rcond=None)[0]
    assert np.abs(res).max() > 1e-5  # rad: no linear joint map reproduces it


# ------------------------------------------------------------------------- the twin


@pytest.fixture(scope="module")
def twin_and_errors(robot):
    from testbed.double_loop_model import build_double_loop_twin

    s = double_loop_structure(robot)
    errors = _in_plane_errors(s, np.random.default_rng(5))
    return build_double_loop_twin(robot, errors), errors


def test_twin_probe_equals_calib_without_gravity(robot, q, twin_and_errors):
    """MuJoCo's kinematics closing all three loops (connect equalities) puts the probe where
    calib's double-loop model does, to 1e-9 m and 1e-9 rad, over 100 random configurations;
    the errors are large enough that a wrong mapping could not pass."""
    from testbed.double_loop_model import closed_poses

    twin, errors = twin_and_errors
    P, residual = closed_poses(twin, q)
    assert residual.max() < 1e-13
    s = double_loop_structure(robot)
    dp, dw = _pose_errors(P, evaluate_double_loop(s, q, errors, tool_T=twin.tool_T).poses)
    assert dp.max() < 1e-9 and dw.max() < 1e-9
    dp0, _ = _pose_errors(P, evaluate_double_loop(s, q, tool_T=twin.tool_T).poses)
    assert dp0.min() > 1e-4
    assert len(twin.model.eq_data) == 3  # one equality per loop


# ------------------------------------------------------------------------- the models

# By hand, per group, with the reason (docs/palletizers.md): what 4 axes identify.
HAND_DOUBLE_LOOP = {
    # Eq. 21: theta_0 and d_0 fold into link 1
    "base": ["a_0", "b_0", "alpha_0", "beta_0"],
    "link 1": ["theta_1", "d_1", "a_1", "alpha_1"],
    # the drive loop as the Smart H4's Table II: the crank's four (beta for d: parallel axes),
    # the coupler's three (no theta: passive), the lever none (its length is the crank's
    # through B = da_4p - da_2p, its tilts the forearm's), the upper arm in the plane only
    "drive loop": [
        "theta_2p",
        "a_2p",
        "alpha_2p",
        "beta_2p",
        "a_3p",
        "alpha_3p",
        "beta_3p",
        "theta_2",
        "a_2",
    ],
    # the forearm: theta_3 turns what theta_2p turns (the parallelogram passes a crank offset
    # to the forearm), d_3 slides along parallel axes (d_h's)
    "forearm": ["a_3", "alpha_3", "beta_3"],
    # level_base: one length of each pair A = da_r1 - da_2, B = da_t - da_g (a_t is -a_g); its
    # bracket's angle turns the levelled plate by a constant, theta_h's
    "level_base": ["a_g", "a_r1"],
    # the levelled wrist plate: no theta (passive), its length and its two tilts
    "wrist plate": ["a_w", "alpha_w", "beta_w"],
    # level_wrist: a_r2 (B = da_r2 - da_3); a_ta is -a_w plus a constant shift of the plate in
    # the arm plane (link 1's a and d): the plate keeps its direction; theta_ta is theta_h's
    "level_wrist": ["a_r2"],
    # the housing: the plate's constant angle and its offset along the parallel axes
    "housing": ["theta_h", "d_h"],
    # axis 4: its line's position and tilt; its theta and d are the tool's and link 1's
    "axis 4": ["a_4", "alpha_4"],
    "tool": ["theta_5", "d_5"],
}
HAND_SERIAL = {
    "base": ["a_0", "b_0", "alpha_0", "beta_0"],
    "link 1": ["theta_1", "d_1", "a_1", "alpha_1"],
    "lower arm": ["theta_2", "a_2", "alpha_2", "beta_2"],
    "virtual forearm": ["theta_3", "a_3", "alpha_3", "beta_3"],
    # the coupled row: its offset and tilts; its length is a constant in-plane shift
    "coupled plate": ["theta_w", "alpha_w", "beta_w"],
    "housing": ["d_h"],  # theta_h is theta_w's
    "axis 4": ["a_4", "alpha_4"],
    "tool": ["theta_5", "d_5"],
}


@pytest.mark.parametrize(
    ("model", "hand", "count"),
    [("parallelogram", HAND_DOUBLE_LOOP, 32), ("serial", HAND_SERIAL, 24)],
)
def test_derived_parameters_are_the_count_by_hand(robot, model, hand, count):
    """The list derived from the Jacobian is the list by hand, and it has the full rank of
    every candidate (an SVD at other configurations: complete and minimal)."""
    names = [n for group in hand.values() for n in group]
    assert len(names) == count
    assert set(make_model(model, robot).parameters) == set(names)
    qq = random_configurations(robot, 150, np.random.default_rng(9))
    s = double_loop_structure(robot) if model == "parallelogram" else serial_structure(robot)
    ev = (
        evaluate_double_loop(s, qq, jacobian=s.candidates)
        if model == "parallelogram"
        else evaluate(s, qq, jacobian=s.candidates)
    )
    J = weighted_matrix(ev.jacobian)
    J = J[:, np.linalg.norm(J, axis=0) > 0]
    sv = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
    assert np.sum(sv > 1e-9 * sv[0]) == count
    sub = weighted_matrix(evaluate_double_loop(s, qq, jacobian=tuple(names)).jacobian
                          if model == "parallelogram" else
                          evaluate(s, qq, jacobian=tuple(names)).jacobian)  # fmt: skip
    sv = np.linalg.svd(sub / np.linalg.norm(sub, axis=0), compute_uv=False)
    assert sv[-1] > 1e-4 * sv[0]


@pytest.mark.parametrize(
    ("name", "relation"),
    [
        ("a_t", {"a_g": -1.0}),
        ("a_4p", {"a_2p": -1.0}),
        ("theta_3", {"theta_2p": 1.0}),
        ("d_4", {"d_1": -1.0}),
        (
            "a_ta",
            {"a_w": -1.0, "a_1": math.cos(math.radians(35)), "d_1": math.sin(math.radians(35))},
        ),
    ],
)
def test_what_the_levelled_flange_hides(robot, name, relation):
    """The merges of the hand count, written out: each dropped parameter's column is the
    stated combination of kept ones (a_ta: the plate keeps its direction at -35 deg, so a
    longer triangle arm is a shorter plate plus a constant shift in the arm plane)."""
    s = double_loop_structure(robot)
    qq = random_configurations(robot, 40, np.random.default_rng(2))
    cols = (name, *relation)
    J = evaluate_double_loop(s, qq, jacobian=cols).jacobian.reshape(-1, len(cols))
    combo = sum(c * J[:, 1 + k] for k, c in enumerate(relation.values()))
    assert np.abs(J[:, 0] - combo).max() < 1e-12 * max(1.0, np.abs(J[:, 0]).max())


def test_models_and_their_gains(robot):
    assert models_for(robot) == (
        "serial", "parallelogram", "serial+compliance", "parallelogram+compliance",
        "parallelogram+gravity",
    )  # fmt: skip
    assert make_model("4", robot).parameters[-3:] == ("G1", "G2", "G3")
    assert make_model("5", robot).parameters[-4:] == ("G1", "G2", "G3", "G4")
    with pytest.raises(CalibError, match="not built for a robot with"):
        make_model("parallelogram+transmission", robot)


def test_noise_free_recovery_of_every_identifiable_parameter(robot, twin_and_errors):
    """Measurements from the twin (MuJoCo closing the loops), errors on every parameter of the
    double-loop model the twin carries exactly (all but the loops' tilts): the fit recovers
    each to 1e-6 of its size; the tilts, from calib's model as the truth, too."""
    from testbed.double_loop_model import build_double_loop_twin, closed_poses

    model = make_model("parallelogram", robot)
    rng = np.random.default_rng(21)
    loop = {n for lp in model.structure.loops for n in (lp.upper_arm, lp.crank, lp.coupler,
                                                        lp.lever)}  # fmt: skip
    exact = {}
    for name in model.parameters:
        kind, _, link = name.rpartition("_")
        if link in loop and kind not in ("theta", "a"):
            continue
        exact[name] = float(rng.choice([-1, 1]) * rng.uniform(1e-3, 3e-3))
    twin = build_double_loop_twin(robot, exact)
    qq = random_configurations(robot, 40, np.random.default_rng(22))
    P, _ = closed_poses(twin, qq)
    cal = identify(model, qq, P[:, :3, 3], P[:, :3, :3], base_T=np.eye(4), tool_T=twin.tool_T,
                   robust=False)  # fmt: skip
    got = dict(zip(model.parameters, cal.x))
    for name, value in exact.items():
        assert abs(got[name] - value) < 1e-6 * abs(value), name
    others = [n for n in model.parameters if n not in exact]
    assert len(others) == 8 and all(abs(got[n]) < 1e-9 for n in others)
    # the loops' tilts too, with calib's own model as the truth (the twin's hinges cannot
    # carry a tilted loop: its connects would be over-constrained)
    full = {**exact, **{n: 2e-3 for n in others}}
    Q = evaluate_double_loop(model.structure, qq, full, tool_T=twin.tool_T).poses
    cal = identify(model, qq, Q[:, :3, 3], Q[:, :3, :3], base_T=np.eye(4), tool_T=twin.tool_T,
                   robust=False)  # fmt: skip
    got = dict(zip(model.parameters, cal.x))
    for name, value in full.items():
        assert abs(got[name] - value) < 1e-6 * abs(value), name


def test_twin_statics_and_the_gravity_form(robot):
    """The twin's statics (KKT Newton, MuJoCo's gravity forces): without gravity it is the
    closed kinematics; with it the springs deflect, the loops stay closed, and the deflections
    are what the gravity form says (G1 cos + G4 sin of the upper arm's angle, G2 cos + G3 sin
    of the crank's: the weight's potential separates, docs/palletizers.md) to 1 %."""
    from calib.robot.sampling import chain_angle
    from testbed.double_loop_model import build_double_loop_twin, closed_poses, static_poses

    qq = random_configurations(robot, 30, np.random.default_rng(31))
    flat = build_double_loop_twin(robot, {}, gravity=False)
    S, d = static_poses(flat, qq)
    assert np.abs(d).max() == 0.0
    assert np.abs(S - closed_poses(flat, qq)[0]).max() < 1e-12
    heavy = build_double_loop_twin(robot, {}, gravity=True)
    S, d = static_poses(heavy, qq)
    assert np.abs(d).max() > 1e-4  # rad: gravity is felt
    for k, link in enumerate((robot.loop.upper_arm, robot.loop.crank)):
        psi = chain_angle(robot, link, qq)
        B = np.c_[np.cos(psi), np.sin(psi)]
        res = d[:, k] - B @ np.linalg.lstsq(B, d[:, k], rcond=None)[0]
        assert np.abs(res).max() < 0.01 * np.abs(d[:, k]).max()


def test_registration_of_a_level_flange(robot):
    """With the flange kept level the tool's height is the base's: the registration's
    translations are singular. It puts the probe as near the flange as the data allow (the
    true offset's horizontal part, its height 0: not the solver's metres), and a noise-free
    nominal robot behind a tracker fits to 1e-9 m from there (the split is exact where the
    loops have no errors; docs/palletizers.md says why a probe offset is given otherwise)."""
    from calib.fit.rigid import register
    from testbed.model import default_tool_T
    from tests.conftest import tracker_frame

    model = make_model("parallelogram", robot)
    qq = random_configurations(robot, 40, np.random.default_rng(41))
    P = (
        tracker_frame(np.random.default_rng(42))
        @ evaluate_double_loop(model.structure, qq, tool_T=default_tool_T()).poses
    )
    flange = evaluate_double_loop(model.structure, qq).poses
    _, T = register(flange, P[:, :3, 3], P[:, :3, :3], np.ones(len(qq), bool))
    assert abs(T[2, 3]) < 1e-9  # a rough start (rotation averages to 1e-5): GN refines it
    assert np.abs(T[:2, 3] - [0.1, 0.0]).max() < 3e-3
    cal = identify(model, qq, P[:, :3, 3], P[:, :3, :3], robust=False)
    assert np.abs(cal.predict(qq)[:, :3, 3] - P[:, :3, 3]).max() < 1e-9


def test_position_only_leaves_the_tool_tilts(robot):
    """One reflector instead of a 6-DoF probe: the fit leaves the three parameters that only
    turn the probe about its own point at nominal (the tool's two tilts alpha_4, theta_5 and
    d_5, which with them turns into a rotation about the probe), and still predicts held-out
    positions of a noise-free robot to 1e-9 m."""
    from testbed.model import default_tool_T

    model = make_model("parallelogram", robot)
    qq = random_configurations(robot, 60, np.random.default_rng(51))
    e = {"a_r1": 1e-3, "a_3p": -1e-3, "theta_2": 5e-4, "a_4": 5e-4}
    P = evaluate_double_loop(model.structure, qq, e, tool_T=default_tool_T()).poses
    cal = identify(model, qq[:40], P[:40, :3, 3], tool_T=default_tool_T(), robust=False)
    assert sorted(n for n, _ in cal.dropped) == ["alpha_4", "d_5", "theta_5"]
    assert np.abs(cal.predict(qq[40:])[:, :3, 3] - P[40:, :3, 3]).max() < 1e-9

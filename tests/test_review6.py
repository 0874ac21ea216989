"""Review 6: tests written against the mutations of review 6 (scripts/mutate.py, its block), in
the modules no mutation had named: the testbed's static equilibrium (its refusals, its
deflection, the joined thermal solves), the gym environment's action map (the line of sight, the
warp's density, its refusals), the provenance of a result (git commit, dirty, versions), the
MJCF twin (its stated difference, its deflection size, its refusals, the mass frames), the
random calibration configurations, and the experiments' small pieces (Table IV's and Table
III's columns, the compliance form's units, the sessions' split and ratios).

Each oracle is outside the code under test: MuJoCo's own qpos, qfrc_bias, site positions and
model fields, git itself, the libraries' `__version__`, a rotation and a 4x4 product written
here, numpy's least squares, numbers typed by hand.

One real bug, fixed: the action map took a loop robot's loop angle as q_upper - q_crank (plus
the theta offsets), but the IRB 4400's joint map drives its crank hinge with q2 + q3; there
action_of_q did not invert q_of_action (q3 off by up to 87 deg), so a greedy policy's chosen
configuration was not what the environment then measured.
"""

from __future__ import annotations

import math
import subprocess
from dataclasses import fields, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from calib.errors import CalibError
from calib.robot.description import load_robot
from testbed.parameters import TestbedError


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def h4():
    return load_robot("smart_h4")


@pytest.fixture(scope="module")
def irb120():
    return load_robot("abb_irb120")


@pytest.fixture(scope="module")
def h4_true(h4):
    """The nominal Smart H4 of the testbed, gravity on (its own physics)."""
    from testbed.model_build import build_true_robot

    return build_true_robot(h4)


@pytest.fixture(scope="module")
def h4_solver(h4_true):
    from testbed.equilibrium import EquilibriumSolver

    return EquilibriumSolver(h4_true)


def _valid_q(robot) -> np.ndarray:
    from calib.robot.sampling import random_configurations

    return random_configurations(robot, 4, np.random.default_rng(0))


# --- testbed/equilibrium.py ---------------------------------------------------------------------


def test_a_joint_above_its_upper_limit_is_refused_in_degrees(h4_true, h4):
    """q1 1e-6 rad above its upper limit (170 deg): refused naming the pose, the joint and its
    value in degrees (170.0001); exactly at the limit it is accepted. Catches a check of the
    lower limits only and a message that prints radians labelled deg."""
    from testbed.equilibrium import check_configurations

    q = _valid_q(h4)
    q[2, 0] = h4.upper[0]
    check_configurations(h4_true, q)  # at the limit: within
    q[2, 0] = h4.upper[0] + 1e-6
    with pytest.raises(TestbedError) as exc:
        check_configurations(h4_true, q)
    msg = str(exc.value)
    assert "pose 2" in msg and "q1" in msg
    assert f"{math.degrees(h4.upper[0] + 1e-6):.4f} deg is outside" in msg


def test_a_loop_angle_inside_the_singularity_margin_says_so(h4_true, h4):
    """The loop angle q2 - q2p at 175 deg (5 deg from the singularity at 180, inside the
    10 deg margin; q2 and q2p within their own limits): refused as within the singularity
    margin, not merely outside the loop-angle limits. Catches a margin (radians already)
    converted again through math.radians (then 1e-3 deg, and only the limits fire)."""
    from testbed.equilibrium import check_configurations

    q = _valid_q(h4)[:1].copy()
    iu, ic = h4.joint_index("q2"), h4.joint_index("q2p")
    q[0, iu] = math.radians(-40.0)
    q[0, ic] = q[0, iu] - math.radians(175.0)  # theta offsets of links 2, 2p are 0
    assert h4.lower[ic] <= q[0, ic] <= h4.upper[ic]
    with pytest.raises(TestbedError, match=r"175\.0000 deg is within the singularity margin"):
        check_configurations(h4_true, q)


def test_deflection_is_actual_minus_commanded_hinge_angle(h4_solver, h4):
    """Equilibrium.deflection against MuJoCo's own qpos: joint_2's and joint_2p's value at the
    equilibrium minus the commanded q2, q2p (the H4's joint map is the identity). Catches
    commanded minus actual."""
    m = h4_solver.model
    q = _valid_q(h4)
    eq = h4_solver.solve(q)
    for col, (joint, var) in enumerate((("joint_2", "q2"), ("joint_2p", "q2p"))):
        adr = int(m.jnt_qposadr[m.joint(joint).id])
        want = eq.qpos[:, adr] - q[:, h4.joint_index(var)]
        np.testing.assert_allclose(eq.deflection[:, col], want, rtol=0, atol=1e-15)
    assert np.all(np.abs(eq.deflection) > 1e-6)  # gravity on: the springs do deflect


@pytest.fixture(scope="module")
def h4_flex_solver(h4):
    """The H4 with a compliant waist (joint 1, 5e6 Nm/rad) and a bending upper arm (the field
    preset's EI): extra unknowns below both ends of the loop and below the pin alone."""
    from testbed.effects import Effects
    from testbed.effects_field import FIELD, upper_arm_and_forearm
    from testbed.equilibrium import EquilibriumSolver
    from testbed.model import Physics
    from testbed.model_build import build_true_robot

    upper, _ = upper_arm_and_forearm(h4)
    ei = FIELD["upper_arm_EI"]
    fx = Effects(compliance=(("1", 5e6),), bending=((upper, float(ei[0]), float(ei[1])),))
    return EquilibriumSolver(build_true_robot(h4, physics=Physics(effects=fx)))


@pytest.mark.parametrize("flex", [False, True], ids=["rigid links", "waist and upper arm flex"])
def test_the_equilibrium_balances_gravity_springs_and_the_closure_in_mujoco(
    flex, h4_solver, h4_flex_solver, h4
):
    """The static equilibrium checked on MuJoCo alone, at two poses: the loop closed (frame 4'
    on the pin, site positions from mj_kinematics) and the unknowns' forces (MuJoCo's
    qfrc_bias from mj_forward, each joint's jnt_stiffness about its reference: the commanded
    q2, q2p, q1 for the springs and the compliant waist, 0 for the bending hinges) in the span
    of the closure's Jacobian, taken here by central differences of the two sites: some
    closure force balances them (least-squares residual below 1e-4 Nm against forces of kNm).
    Catches a sign error in a column of the solver's closure Jacobian, the pin's or a bending
    hinge's (its Newton then balances a wrong force and still 'converges')."""
    import mujoco

    solver = h4_flex_solver if flex else h4_solver
    m = solver.model
    d = mujoco.MjData(m)
    q = _valid_q(h4)[:2]
    eq = solver.solve(q)
    free = ["joint_2", "joint_2p", "joint_3p", "joint_4p", "pin_slide"]
    extra = [m.joint(j).name for j in range(m.njnt) if m.joint(j).name.startswith("bend_")]
    free += ["joint_1", *extra] if flex else []
    assert len(extra) == (2 if flex else 0)
    adr = [int(m.jnt_qposadr[m.joint(n).id]) for n in free]
    dof = [int(m.jnt_dofadr[m.joint(n).id]) for n in free]
    K = np.array([m.jnt_stiffness[m.joint(n).id] for n in free])
    pin, f4p = m.site("pin_site").id, m.site("frame_4p_site").id

    def closure(qpos: np.ndarray) -> np.ndarray:
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        return d.site_xpos[f4p] - d.site_xpos[pin]

    for i in range(len(q)):
        assert np.linalg.norm(closure(eq.qpos[i])) < 1e-12
        J = np.empty((3, len(free)))
        for k, a in enumerate(adr):
            e = np.zeros(m.nq)
            e[a] = 1e-6
            J[:, k] = (closure(eq.qpos[i] + e) - closure(eq.qpos[i] - e)) / 2e-6
        d.qpos[:] = eq.qpos[i]
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        x = eq.qpos[i, adr]
        ref = np.zeros(len(free))  # the bending hinges' rest angle
        ref[:5] = [q[i, 1], q[i, 2], x[2], x[3], x[4]]  # passive joints: no spring
        if flex:
            ref[5] = q[i, 0]
        f = -d.qfrc_bias[dof] - K * (x - ref)
        lam = np.linalg.lstsq(J.T, -f, rcond=None)[0]
        assert np.abs(f).max() > 100.0  # gravity loads the springs: a real balance
        assert np.abs(f + J.T @ lam).max() < 1e-4


def test_unconverged_refusal_counts_the_other_poses():
    """Poses 1 and 4 fail: the message names pose 1 and '1 more poses too'; one failure alone
    says nothing more. Catches the first pose counted again among the others."""
    from testbed.equilibrium import _refuse_unconverged

    with pytest.raises(TestbedError) as exc:
        _refuse_unconverged(np.array([False, True, False, False, True]), 30, lambda i: f"r{i}")
    assert "at pose 1 after 30 iterations (r1); 1 more poses too" in str(exc.value)
    with pytest.raises(TestbedError) as exc:
        _refuse_unconverged(np.array([False, False, True]), 7, lambda i: "x")
    assert "more" not in str(exc.value)
    _refuse_unconverged(np.zeros(3, bool), 7, lambda i: "x")  # nothing bad: no error


def test_concatenated_equilibria_keep_their_rows_and_the_most_iterations():
    """Two partial solves (rows 0, 2 in 3 steps; row 1 in 9): the joined result has each part's
    rows at its indices and 9 iterations (the slowest part). Catches the first part's count."""
    from testbed.equilibrium import Equilibrium, concatenate

    def part(rows: list[int], it: int) -> Equilibrium:
        n = len(rows)
        kw = {f.name: np.full((n, 2), float(rows[0])) for f in fields(Equilibrium)}
        kw["q"] = np.array(rows, float)[:, None] * np.ones((n, 6))
        kw.update(iterations=it, actuated_bias=None, offsets=None)
        return Equilibrium(**kw)

    out = concatenate(3, [(np.array([0, 2]), part([0, 2], 3)), (np.array([1]), part([1], 9))])
    assert out.iterations == 9
    assert out.q[:, 0].tolist() == [0.0, 1.0, 2.0]
    assert out.actuated_bias is None


# --- testbed/actions.py -------------------------------------------------------------------------

TRACKER = np.array([3.0, -1.0, 1.2])


@pytest.fixture(scope="module")
def action_map(h4):
    from calib.fit.models import make_model
    from testbed.actions import ActionMap
    from testbed.model import default_tool_T

    return ActionMap(
        h4, make_model("parallelogram", h4), default_tool_T(), TRACKER, facing_deg=60.0,
        min_height=0.3,
    )  # fmt: skip


def test_line_of_sight_turns_the_probe_about_the_base_z_axis(action_map):
    """_seen against a rotation written here: the probe at p facing d, turned by rel about the
    base z axis (p' = Rz(rel) p, d' = Rz(rel) d), is seen when d' is within 60 deg of the
    line to the tracker and p's height is above 0.3 m. Catches the tracker turned by Rz(rel)
    instead of Rz(-rel) (the seen sector mirrored), 60 taken as radians, the height read from y."""
    rng = np.random.default_rng(3)
    n, g = 40, 9
    p = rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 0.6], (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rel = rng.uniform(-math.pi, math.pi, (n, g))
    want = np.zeros((n, g), bool)
    for i in range(n):
        for k in range(g):
            R = _rz(rel[i, k])
            los = TRACKER - R @ p[i]
            cosang = (R @ d[i]) @ los / np.linalg.norm(los)
            want[i, k] = cosang > 0.5 and p[i, 2] > 0.3
    got = action_map._seen(p, d, rel)
    assert 0.1 < want.mean() < 0.9  # both outcomes occur
    assert (got == want).all()


def test_warped_cdf_has_density_1_only_where_both_ends_are_seen(action_map):
    """Cells of grid 0..4 with ends seen T T F F T: densities 1, f, f, f (f the floor, 0.02):
    CDF [0, 1, 1 + f, 1 + 2f, 1 + 3f] / (1 + 3f). Catches a cell counted as seen when one end
    is."""
    f = action_map.floor
    ok = np.array([[True, True, False, False, True]])
    got = action_map._cdf(ok, np.arange(5.0))
    want = np.array([0.0, 1.0, 1 + f, 1 + 2 * f, 1 + 3 * f]) / (1 + 3 * f)
    np.testing.assert_allclose(got[0], want, rtol=0, atol=1e-15)


def test_action_map_refuses_a_zero_floor_and_a_wrong_width(action_map):
    """floor = 0 would leave the unseen angles no action (and a CDF of 0/0 where nothing is
    seen): refused; so are 5 values for the H4's 6 joints, in one line naming the shape.
    Catches a floor check that lets 0 through and a shape check that looks at ndim only."""
    with pytest.raises(CalibError, match="floor must be in"):
        replace(action_map, floor=0.0)
    for call in (action_map.q_of_action, action_map.action_of_q):
        with pytest.raises(CalibError, match=r"expected \(N, 6\) values"):
            call(np.zeros((2, 5)))


def test_an_action_beyond_the_box_is_clipped_to_it(action_map, h4):
    """An action of +3 (outside Box [-1, 1]) commands what +1 does; -3 what -1 does; all within
    the joint limits. Catches the clip dropped from q_of_action."""
    a = np.array([[3.0] * 6, [-3.0] * 6, [1.0] * 6, [-1.0] * 6])
    q = action_map.q_of_action(a)
    np.testing.assert_array_equal(q[0], q[2])
    np.testing.assert_array_equal(q[1], q[3])
    assert np.all(q >= h4.lower - 1e-12) and np.all(q <= h4.upper + 1e-12)


@pytest.fixture(scope="module")
def irb4400_map():
    from calib.fit.models import make_model
    from testbed.actions import ActionMap
    from testbed.model import default_tool_T

    robot = load_robot("abb_irb4400l")
    return ActionMap(robot, make_model("parallelogram", robot), default_tool_T(), TRACKER)


def _loop_angle_by_hand(robot, q: np.ndarray) -> np.ndarray:
    """The upper arm's chain angle minus the crank's, from the description's joint map
    (the IRB 4400's crank hinge is q2 + q3)."""
    chain = {}
    for name in (robot.loop.upper_arm, robot.loop.crank):
        lk = robot.link(name)
        coeffs, offset = robot.drive(lk.variable)
        chain[name] = q @ np.asarray(coeffs) + offset + lk.theta
    return chain[robot.loop.upper_arm] - chain[robot.loop.crank]


@pytest.mark.parametrize("which", ["smart_h4", "abb_irb4400l"])
def test_the_crank_action_spans_the_loop_angles_the_limits_allow(which, action_map, irb4400_map):
    """The crank's action -1 and +1 at the ends of the loop angles some upper-arm angle
    allows, by hand: the H4 (crank q2p, gamma = q2 - q2p): [max(55, -150 + 100), min(125,
    -30 + 250)] = [55, 125] deg; the IRB 4400 (crank hinge q2 + q3 with theta offsets -90 and
    -180 deg, gamma = 90 deg - q3): [max(20, 90 - 65), min(160, 90 + 60)] = [25, 150] deg.
    Catches the range taken from the crank's lower limit twice and a joint map's coupling
    ignored."""
    amap = action_map if which == "smart_h4" else irb4400_map
    robot = amap.robot
    ends = {"smart_h4": (55.0, 125.0), "abb_irb4400l": (25.0, 150.0)}[which]
    ic = robot.joint_index(robot.link(robot.loop.crank).variable)
    a = np.zeros((2, 6))
    a[:, ic] = [-1.0, 1.0]
    gamma = np.degrees(_loop_angle_by_hand(robot, amap.q_of_action(a)))
    np.testing.assert_allclose(gamma, ends, rtol=0, atol=1e-6)


def test_the_irb4400_action_map_inverts_and_keeps_the_loop_in_its_limits(irb4400_map):
    """The IRB 4400, whose q3 is the crank relative to the upper arm: random actions land
    within the joint limits and the loop angle (by hand from its joint map) within its
    limits; action_of_q inverts q_of_action, and q_of_action(action_of_q(q)) is q for a
    configuration within the limits (a greedy policy's choice is what the robot then measures).
    Catches the map's loop angle taken as q2 - q3 (the crank's coupling ignored: review 6's
    real bug, q3 off by up to 90 deg)."""
    from calib.robot.sampling import random_configurations

    amap, robot = irb4400_map, irb4400_map.robot
    a = np.random.default_rng(4).uniform(-1, 1, (40, 6))
    q = amap.q_of_action(a)
    assert np.all(q >= robot.lower - 1e-12) and np.all(q <= robot.upper + 1e-12)
    gamma = _loop_angle_by_hand(robot, q)
    glo, ghi = robot.gamma_limits
    assert np.all(gamma > glo) and np.all(gamma < ghi)
    np.testing.assert_allclose(amap.action_of_q(q), a, rtol=0, atol=1e-9)
    q0 = random_configurations(robot, 20, np.random.default_rng(5))
    np.testing.assert_allclose(amap.q_of_action(amap.action_of_q(q0)), q0, rtol=0, atol=1e-9)


# --- calib/provenance.py ------------------------------------------------------------------------


def _git(root: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-C", str(root), "-c", "user.name=t", "-c", "user.email=t@t", *args],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip


def test_git_commit_is_head_and_dirty_only_for_changed_tracked_files(tmp_path):
    """A repository of its own: no commit yet -> None; after one commit -> git's own HEAD;
    an untracked file keeps it clean; a changed tracked file -> HEAD-dirty. Catches -dirty
    inverted, untracked files counted, and a failed rev-parse (no commit) taken as a commit."""
    from calib.provenance import git_commit

    _git(tmp_path, "init", "-q")
    assert git_commit(tmp_path) is None  # no commit yet
    (tmp_path / "a.txt").write_text("1\n")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-q", "-m", "one")
    head = _git(tmp_path, "rev-parse", "HEAD")
    assert git_commit(tmp_path) == head
    (tmp_path / "scratch.txt").write_text("untracked\n")
    assert git_commit(tmp_path) == head
    (tmp_path / "a.txt").write_text("2\n")
    assert git_commit(tmp_path) == head + "-dirty"
    assert git_commit(tmp_path / "not-a-checkout") is None


def test_versions_are_the_imported_libraries_own():
    """versions() against each library's own __version__ (numpy, scipy, MuJoCo): a run's
    config.json says which MuJoCo simulated it. Catches a library dropped from the list."""
    import mujoco
    import scipy

    from calib.provenance import versions

    v = versions()
    assert v["numpy"] == np.__version__ and v["scipy"] == scipy.__version__
    assert v["mujoco"] == mujoco.__version__


# --- testbed/export_mjcf.py ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def irb120_cal(irb120):
    """A rigid IRB 120 calibration: every parameter off nominal by up to 1 mm / 1 mrad, the
    tracker metres away, a probe on a bracket (as tests/test_export.py's)."""
    from calib.fit.calibration import Calibration
    from calib.fit.models import make_model
    from tests.conftest import probe_frame, tracker_frame

    model = make_model("serial", irb120)
    rng = np.random.default_rng(0)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    cov = np.diag(rng.uniform(1e-10, 1e-8, len(x)))
    return Calibration(
        model, x, cov, tracker_frame(rng), probe_frame(rng), 3, True, (), 5e-5, 1.7e-4, 1.0, 50
    )


def test_twin_difference_is_the_largest_over_the_configurations(irb120_cal):
    """The twin turned by delta = 1 mrad more at joint 1 (a rotation about the base z axis):
    its probe is off by the chord 2 r sin(delta / 2), r the probe's distance from that axis,
    and turned by delta, at every configuration. twin_difference must give the largest chord
    over its n configurations (the header says 'at most') and delta. Catches the mean."""
    from calib.robot.sampling import random_configurations
    from testbed.export_mjcf import twin_difference, twin_for

    twin = twin_for(irb120_cal)
    assert twin.kind == "rigid" and twin.errors == {}
    delta, n = 1e-3, 12
    turned = replace(twin, errors={"theta_1": delta})
    pos, rot, got_n = twin_difference(irb120_cal, n=n, twin=turned)
    q = random_configurations(irb120_cal.model.robot, n, np.random.default_rng(0))
    p = np.linalg.solve(twin.base, irb120_cal.predict(q)[:, :, 3].T).T  # probe in the base
    chord = 2 * np.hypot(p[:, 0], p[:, 1]) * math.sin(delta / 2)
    assert chord.max() > 1.2 * chord.mean()  # the largest is not the mean
    assert got_n == n
    assert pos == pytest.approx(chord.max(), rel=1e-6)
    assert rot == pytest.approx(delta, rel=1e-6)


def test_a_rigid_twin_has_no_deflection_size(irb120_cal):
    """A rigid model has no deflection term: the header's deflection size is 0 (the
    prediction with the deflection terms zeroed is the prediction). Catches the geometry
    zeroed instead of the deflection terms (millimetres then)."""
    from testbed.export_mjcf import deflection_size

    assert deflection_size(irb120_cal, n=5) == 0.0


def test_a_twin_called_scene_xml_is_refused_and_nothing_written(irb120_cal, tmp_path):
    """--out scene.xml: the scene would replace the twin. Refused in one line naming the file,
    and the folder stays empty. Catches the check dropped."""
    from testbed.export_mjcf import write_mjcf

    out = tmp_path / "scene.xml"
    with pytest.raises(CalibError, match=r"cannot be called scene\.xml") as exc:
        write_mjcf(irb120_cal, out)
    assert str(out) in str(exc.value) and "\n" not in str(exc.value)
    assert list(tmp_path.iterdir()) == []


def test_a_frame_sits_in_its_body_as_a_product_written_here(h4):
    """Frame 2p in body link_2p, with theta and d errors of its own: Rz(theta + e_theta)
    Tz(d) Tx(a) Rx(alpha) Ry(beta), a product written here. Catches the d error read as the
    angle offset."""
    from testbed.export_mjcf import _frame_in_body

    lk = h4.link("2p")
    errors = {"theta_2p": 0.003, "d_2p": 0.02, "a_2p": 0.5}  # a_2p is no offset: unused
    c, s = math.cos(lk.theta + 0.003), math.sin(lk.theta + 0.003)
    ca, sa = math.cos(lk.alpha), math.sin(lk.alpha)
    cb, sb = math.cos(lk.beta), math.sin(lk.beta)
    Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    Tz = np.eye(4)
    Tz[2, 3] = lk.d
    Tx = np.eye(4)
    Tx[0, 3] = lk.a
    Rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1]])
    Ry = np.array([[cb, 0, sb, 0], [0, 1, 0, 0], [-sb, 0, cb, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(
        _frame_in_body(h4, errors, "2p"), Rz @ Tz @ Tx @ Rx @ Ry, rtol=0, atol=1e-15
    )


def test_a_compliance_twin_for_a_negative_g1_is_refused(h4):
    """G1 < 0 deflects the upper arm against gravity: no positive stiffness gives it. Refused
    in one line naming G1. Catches the refusal that no longer fires."""
    from testbed.export_mjcf import compliance_physics
    from testbed.model import default_tool_T

    gains = {"G1": -2e-4, "G2": 1e-4, "G3": 0.0}
    with pytest.raises(CalibError, match=r"G1 = -0\.0002 rad deflects the upper arm against"):
        compliance_physics(h4, {}, gains, default_tool_T())


# --- testbed/workspace.py -----------------------------------------------------------------------


def test_random_configurations_keep_their_margins_height_and_facing(h4, h4_true):
    """sample_configurations' promises checked on MuJoCo's own probe site (the nominal H4,
    gravity off: the kinematics alone): every joint 2 deg inside its limits (the crank, drawn
    from the loop angle, too), the loop angle 5 deg inside its limits, the probe above 0.3 m
    and facing the tracker within 60 deg. Catches the margin added outside the limits, the
    crank's upper limit unchecked, the height read from y and 60 taken as radians."""
    from testbed.equilibrium import EquilibriumSolver
    from testbed.model import physics_for
    from testbed.model_build import build_true_robot
    from testbed.workspace import sample_configurations

    tracker = np.array([2.5, 1.0, 0.8])
    q = sample_configurations(h4, 60, np.random.default_rng(5), tracker, h4_true.tool_T)
    m = math.radians(2.0)
    assert np.all(q >= h4.lower + m) and np.all(q <= h4.upper - m)
    gamma = q[:, h4.joint_index("q2")] - q[:, h4.joint_index("q2p")]  # theta offsets 0
    glo, ghi = h4.gamma_limits
    assert np.all(gamma >= glo + math.radians(5.0)) and np.all(gamma <= ghi - math.radians(5.0))
    rigid = build_true_robot(h4, physics=physics_for(h4, gravity=False), tool_T=h4_true.tool_T)
    T = EquilibriumSolver(rigid).solve(q).probe_T
    assert np.all(T[:, 2, 3] > 0.3)
    los = tracker - T[:, :3, 3]
    cosang = np.einsum("ni,ni->n", T[:, :3, 2], los) / np.linalg.norm(los, axis=1)
    assert np.all(cosang > 0.5)
    # the crank drawn from the loop angle passes its upper limit (q2p near -100 deg) only with
    # q2 near its own upper limit and the loop angle small, where the probe is low: a larger
    # sample, the height filter off, reaches there
    q = sample_configurations(h4, 1000, np.random.default_rng(6), min_height=-10.0)
    assert np.all(q >= h4.lower + m) and np.all(q <= h4.upper - m)


# --- testbed/experiments/ -----------------------------------------------------------------------


def test_campaign_fits_weight_by_the_trackers_noise_in_si():
    """0.05 mm and 0.01 deg -> 5e-5 m and 1.745e-4 rad; a noise-free tracker -> 1e-6 both (no
    division by zero). Catches the degrees kept as radians."""
    from testbed.experiments.campaign import _sigmas

    def camp(mm: float, deg: float) -> SimpleNamespace:
        return SimpleNamespace(
            sim=SimpleNamespace(tracker=SimpleNamespace(noise_mm=mm, noise_deg=deg))
        )

    sp, sr = _sigmas(camp(0.05, 0.01))
    assert sp == pytest.approx(5e-5, rel=1e-12) and sr == pytest.approx(1.7453292519943e-4)
    assert _sigmas(camp(0.0, 0.0)) == (1e-6, 1e-6)


def _result(name: str, true_mm: float, floor_mm: float | None):
    from testbed.experiments.campaign import ModelResult

    floor = None if floor_mm is None else {"position_mm": {"mean": floor_mm}}
    return ModelResult(name, None, {}, {}, {"position_mm": {"mean": true_mm}}, floor)


def test_ratio_to_floor_and_compliance_beats_rigid_by_hand():
    """0.30 mm on a 0.10 mm floor is 3x its floor; nominal (no floor) has no ratio. Serial+
    compliance 0.5 mm against serial 1.0 mm beats it; parallelogram+compliance 0.4 against
    0.2 does not. Catches floor / error and the comparison reversed."""
    from testbed.experiments.campaign import compliance_beats_rigid, ratio_to_floor

    res = {
        "nominal": _result("nominal", 5.0, None),
        "serial": _result("serial", 1.0, 0.5),
        "serial+compliance": _result("serial+compliance", 0.5, 0.25),
        "parallelogram": _result("parallelogram", 0.3, 0.1),
        "parallelogram+compliance": _result("parallelogram+compliance", 0.4, 0.1),
    }
    r = ratio_to_floor(res)
    assert set(r) == set(res) - {"nominal"}
    assert r["parallelogram"] == pytest.approx(3.0) and r["parallelogram+compliance"] == 4.0
    assert compliance_beats_rigid(res) == {"serial": True, "parallelogram": False}


def test_compliance_bases_are_of_the_chain_angles(irb120):
    """The IRB 120's compliance form (a plain arm): cos of the shoulder's chain angle
    q2 + theta_2 (theta_2 = -90 deg in its description), cos and sin of the forearm's
    q2 + q3 + theta_2 + theta_3. Catches the bases of the joint variables alone."""
    from calib.robot.sampling import random_configurations
    from testbed.experiments.campaign import compliance_bases

    q = random_configurations(irb120, 7, np.random.default_rng(1))
    th2 = q[:, 1] + irb120.link("2").theta
    phi = th2 + q[:, 2] + irb120.link("3").theta
    assert irb120.link("2").theta == pytest.approx(-math.pi / 2)
    b1, b23 = compliance_bases(irb120, q)
    np.testing.assert_allclose(b1[:, 0], np.cos(th2), rtol=0, atol=1e-14)
    np.testing.assert_allclose(b23, np.c_[np.cos(phi), np.sin(phi)], rtol=0, atol=1e-14)


def test_compliance_form_fit_in_microradians_and_newton_metres(h4, h4_true):
    """Made-up deflections of the H4's joints 2 and 2': 100 urad cos(q2) plus a 30 urad part
    outside the form (sin q5), and 200 cos(q2p) - 100 sin(q2p) urad within it. Rms and
    residual rms [urad] from numpy's own least squares, torques through MuJoCo's
    jnt_stiffness. Catches urad scaled as mrad."""
    from calib.robot.sampling import random_configurations
    from testbed.experiments.campaign import compliance_form_fit

    q = random_configurations(h4, 50, np.random.default_rng(2))
    q2, q2p, q5 = q[:, 1], q[:, 2], q[:, 4]
    d = np.c_[1e-4 * np.cos(q2) + 3e-5 * np.sin(q5), 2e-4 * np.cos(q2p) - 1e-4 * np.sin(q2p)]
    camp = SimpleNamespace(
        q=q, sim=SimpleNamespace(equilibrium=SimpleNamespace(deflection=d), true=h4_true)
    )
    got = compliance_form_fit(camp)
    m = h4_true.model
    k2 = float(m.jnt_stiffness[m.joint("joint_2").id])
    res2 = d[:, 0] - np.cos(q2) * np.linalg.lstsq(np.cos(q2)[:, None], d[:, 0], rcond=None)[0]
    assert got["joint_2_rms_urad"] == pytest.approx(1e6 * np.sqrt(np.mean(d[:, 0] ** 2)))
    assert got["joint_2_residual_rms_urad"] == pytest.approx(1e6 * np.sqrt(np.mean(res2**2)))
    assert 5 < got["joint_2_residual_rms_urad"] < 30
    assert got["joint_2_torque_max_Nm"] == pytest.approx(np.abs(d[:, 0]).max() * k2)
    assert got["joint_2p_rms_urad"] == pytest.approx(1e6 * np.sqrt(np.mean(d[:, 1] ** 2)))
    assert got["joint_2p_residual_rms_urad"] < 1e-6


def test_table4_row_is_p_roll_pitch_yaw_and_table5_units():
    """Table IV's columns in the order of its header (mean, std of p, roll, pitch, yaw), and
    Table V's units: lengths a, d in mm, angles theta, alpha, beta in degrees. Catches pitch
    and yaw swapped and beta scaled as a length."""
    from testbed.experiments.table4 import _fmt_row, _table5_unit, table4_row

    stats = {
        "position_mm": {"mean": 1.0, "std": 2.0},
        "rpy_deg": {
            k: {"mean": m, "std": m + 1} for k, m in (("roll", 3.0), ("pitch", 5.0), ("yaw", 7.0))
        },
    }
    assert table4_row(stats) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    assert _fmt_row([1, 2, 3, 4]) == "1.00 | 2.00 | 3.000 | 4.000"
    assert _table5_unit("a_3p") == (1e3, "mm") and _table5_unit("d_3") == (1e3, "mm")
    for name in ("theta_2", "alpha_3p", "beta_2"):
        assert _table5_unit(name) == (math.degrees(1.0), "deg")


def test_table3_rows_are_in_millimetres_and_identified_minus_paper():
    """Table III's rows of a calibration of a_2 = 2e-4 m, d_3 = -3e-3 m with variances 4e-8,
    9e-8 m^2: identified 0.2 and -3.0 mm, std 0.2 and 0.3 mm, difference identified minus the
    paper's (-1.0 and -2.0024 mm). Catches the difference reversed and the std in metres."""
    from testbed import paper
    from testbed.experiments.paper_sim import _table3_rows

    names = ["a_2", "d_3"]
    cal = SimpleNamespace(
        parameters={"a_2": 2e-4, "d_3": -3e-3}, cov=np.diag([4e-8, 9e-8]),
        model=SimpleNamespace(parameters=names),
    )  # fmt: skip
    rows = {r["parameter"]: r for r in _table3_rows(cal)}
    assert paper.TABLE3_IDENTIFIED["a_2"] == -1.0 and paper.TABLE3_IDENTIFIED["d_3"] == -2.0024
    assert rows["a_2"]["identified"] == pytest.approx(0.2)
    assert rows["a_2"]["difference"] == pytest.approx(0.2 - -1.0)
    assert rows["d_3"]["difference"] == pytest.approx(-3.0 - -2.0024)
    assert rows["a_2"]["std"] == pytest.approx(0.2) and rows["d_3"]["std"] == pytest.approx(0.3)


def test_sessions_fit_the_calibration_rows_and_divide_later_by_own():
    """A session of 6 poses, rows 1 and 4 validation: the calibration dataset is rows 0, 2, 3,
    5, the validation one rows 1, 4 with their noise-free poses. Over two seeds: later / own
    of the true position error's means (0.5 / 0.2 = 2.5) and later / nominal's later (0.125).
    Catches the two datasets swapped and own / later."""
    from testbed.experiments.sessions import _datasets, _over_seeds

    n = 6
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.arange(n)
    true = poses.copy()
    true[:, 1, 3] = 10 + np.arange(n)
    split = ["calibration", "validation", "calibration", "calibration", "validation", "calibration"]
    sim = SimpleNamespace(
        q=np.arange(n, dtype=float)[:, None] * np.ones((n, 6)), split=split,
        measurement=SimpleNamespace(poses=poses, true=true),
    )  # fmt: skip
    cal, val, val_true = _datasets(sim)
    assert cal.q[:, 0].tolist() == [0, 2, 3, 5] and cal.positions[:, 0].tolist() == [0, 2, 3, 5]
    assert val.q[:, 0].tolist() == [1, 4] and val_true[:, 1, 3].tolist() == [11, 14]

    def fig(own: float, later: float) -> dict:
        return {
            "own": {"position_mm_true": own},
            "later": {"position_mm_true": later},
        }

    per_seed = [
        {"nominal": fig(1.0, 3.0), "serial": fig(0.1, 0.4)},
        {"nominal": fig(2.0, 5.0), "serial": fig(0.3, 0.6)},
    ]
    s = _over_seeds(per_seed, ("serial",))
    assert s["serial"]["later_over_own"] == pytest.approx(2.5)
    assert s["serial"]["later_over_nominal_later"] == pytest.approx(0.125)
    assert s["serial"]["later"]["position_mm_true"] == {"mean": 0.5, "min": 0.4, "max": 0.6}


# --- calib/robot/spatial_closure.py -------------------------------------------------------------


def test_the_spatial_closure_turns_the_deflected_joints_as_mujoco_closes_the_loop(h4):
    """Model 4's spatial closure with compliance gains G1-G3 and the realistic preset's
    out-of-plane loop errors (theta_2, theta_2p left out so that the compliance form's angle
    is q2, q2p alone): the coupler and lever angles and the slide are MuJoCo's, where the twin
    (gravity off) has its hinges 2 and 2' turned by the deflections written here, G1 cos q2 and
    G2 cos q2p + G3 sin q2p. Catches the closure solved at the undeflected angles (0.3 deg and
    2 um off)."""
    from calib.fit.models import make_model
    from calib.robot.sampling import random_configurations
    from calib.robot.spatial_closure import spatial_passive_angles
    from testbed.equilibrium import EquilibriumSolver
    from testbed.model import Physics
    from testbed.model_build import build_true_robot
    from testbed.parameters import error_preset

    structure = make_model("parallelogram+compliance", h4).structure
    preset = error_preset(h4, "realistic", 5)
    geo = {k: v for k, v in preset.items() if k not in ("theta_2", "theta_2p")}
    gains = {"G1": 5e-3, "G2": -4e-3, "G3": 3e-3}
    q = random_configurations(h4, 6, np.random.default_rng(3))
    sc = spatial_passive_angles(structure, q, {**geo, **gains})
    turn = np.zeros_like(q)
    turn[:, 1] = gains["G1"] * np.cos(q[:, 1])
    turn[:, 2] = gains["G2"] * np.cos(q[:, 2]) + gains["G3"] * np.sin(q[:, 2])
    true = build_true_robot(h4, geo, Physics(gravity=False))
    eq = EquilibriumSolver(true).solve(q, offsets=turn)
    np.testing.assert_allclose(sc.coupler, eq.passive[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sc.lever, eq.passive[:, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sc.slide, eq.slide, rtol=0, atol=1e-12)
    assert np.abs(eq.slide).min() > 1e-4  # out-of-plane errors: the pin does slide

"""What compensation must refuse before a joint file goes to a real robot (a configuration
where the position Jacobian is singular, one outside the loop-angle limits), what it must
solve instead of refusing (a singular wrist: position exact, orientation residual reported),
and the joint Jacobian its Newton steps use, against central differences of a separately
written forward model."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq, least_squares

from calib.robot.transforms import rotvec_from_matrix
from calib.use.compensation import compensate
from calib.use.joint_solve import joint_jacobian
from tests.conftest import kinematic_truth as _truth
from tests.handmodel import HandRobot, forward


def _hand_jacobian(hand: HandRobot, q: np.ndarray, errors: dict, serial: bool, base_T, tool_T,
                   h: float = 1e-6) -> np.ndarray:  # fmt: skip
    """d pose / d q (N, 6, 6), rows [rotation; position], by central differences of
    tests/handmodel.py."""
    J = np.empty((q.shape[0], 6, q.shape[1]))
    for j in range(q.shape[1]):
        qp, qm = q.copy(), q.copy()
        qp[:, j] += h
        qm[:, j] -= h
        Tp = forward(hand, qp, errors, serial=serial, base_T=base_T, tool_T=tool_T)
        Tm = forward(hand, qm, errors, serial=serial, base_T=base_T, tool_T=tool_T)
        J[:, :3, j] = rotvec_from_matrix(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
        J[:, 3:, j] = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
    return J


@pytest.mark.parametrize("name", ["parallelogram+compliance", "serial+compliance"])
def test_joint_jacobian_is_the_derivative_of_the_forward_model(robot, name):
    """The joint Jacobian compensation's Newton uses, with its compliance deflections (gains of
    1e-3 rad), against central differences of tests/handmodel.py's probe pose. Catches a
    Jacobian without the deflection's derivative (its columns for q2 and q2' then off by about
    1e-3 of themselves: Newton still converges, slower, so no end-to-end test notices) and
    one that misses the closure's passive-angle sensitivities."""
    cal = _truth(robot, name, seed=1)
    hand = HandRobot.load()
    q = hand.configurations(12, 4)
    errors = cal.parameters
    _, J = joint_jacobian(cal.model, q, cal.x, cal.base_T, cal.tool_T)
    fd = _hand_jacobian(hand, q, errors, name.startswith("serial"), cal.base_T, cal.tool_T)
    # central differences with h = 1e-6 on poses of a few metres: truncation ~h^2 = 1e-12,
    # rounding ~1e-16 * 5 m / 1e-6 = 5e-10; columns are ~1 (rad/rad, m/rad)
    assert np.abs(J - fd).max() < 5e-8
    # the deflection's derivative is well above that: G ~ 1e-3 times a column of ~1
    fd0 = _hand_jacobian(
        hand, q, {k: v for k, v in errors.items() if not k.startswith("G")},
        name.startswith("serial"), cal.base_T, cal.tool_T,
    )  # fmt: skip
    assert np.abs(fd - fd0).max() > 1e-5


def test_joint_jacobian_of_the_gravity_model(robot):
    """Model 5's deflections depend on the whole arm's configuration (the wrist too): the joint
    Jacobian against central differences of the calibration's own prediction, which has no
    other oracle here (tests/handmodel.py has no gravity regressor). Catches a Jacobian
    without the deflections' derivative for every joint, not only q2 and q2'."""
    cal = _truth(robot, "parallelogram+gravity", seed=2)
    q = HandRobot.load().configurations(12, 5)
    _, J = joint_jacobian(cal.model, q, cal.x, cal.base_T, cal.tool_T)
    h = 1e-6
    for j in range(6):
        qp, qm = q.copy(), q.copy()
        qp[:, j] += h
        qm[:, j] -= h
        Tp, Tm = cal.predict(qp), cal.predict(qm)
        dr = rotvec_from_matrix(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
        dp = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        assert np.abs(J[:, :3, j] - dr).max() < 5e-8, j
        assert np.abs(J[:, 3:, j] - dp).max() < 5e-8, j


def test_a_refusal_at_a_displaced_copy_drops_its_own_pose(robot, monkeypatch):
    """The deflections' derivatives are taken on the 2 x 6 displaced copies of q in one batch;
    a closure refused in one of them must drop the pose it was displaced from, and only that
    one. The refusal is staged (no configuration within 1e-6 rad of the loop's margin passes
    `_loop_ok`): joint_deflections refuses any row within 2e-6 rad of pose 3's joints, at its
    row of the batch, as the closure would. Catches the batch's row taken for the pose (the
    solve then drops another pose, or indexes past the end)."""
    from calib.errors import SingularConfigurationError
    from calib.use import joint_solve

    cal = _truth(robot, "parallelogram+gravity", seed=2)
    q = HandRobot.load().configurations(5, 5)
    real = joint_solve.joint_deflections

    def refusing(s, qq, errors):
        near = np.flatnonzero(np.abs(qq - q[3]).max(axis=1) < 2e-6)
        if near.size:
            raise SingularConfigurationError.at_pose(int(near[-1]), "staged refusal")
        return real(s, qq, errors)

    monkeypatch.setattr(joint_solve, "joint_deflections", refusing)
    poses, J, good = joint_solve._evaluate_rows(cal.model, q, cal.x, cal.base_T, cal.tool_T)
    assert good.tolist() == [True, True, True, False, True]
    monkeypatch.setattr(joint_solve, "joint_deflections", real)
    _, J4 = joint_jacobian(cal.model, q[good], cal.x, cal.base_T, cal.tool_T)
    assert poses.shape == (4, 4, 4) and np.array_equal(J, J4)


def test_a_trial_refused_only_at_its_displaced_copies_is_still_taken(robot, monkeypatch):
    """A trial step's Jacobian is evaluated with it (so an accepted step's next iteration does
    not evaluate again), but which trials are taken is what their poses alone decide. Staged:
    joint_deflections (the deflection derivatives' displaced copies) refuses every copy not
    within 1e-5 rad of a start, so each start's Jacobian is evaluated and no trial's is. The
    first step must still be taken (the same joints, to the bit, as an unstaged solve of one
    iteration), and the next iteration must refuse the pose (its Jacobian cannot be evaluated)
    rather than reuse the start's. Catches a trial refused because its Jacobian was (a
    stalled pose, no step) and an accepted step whose start's poses and Jacobian are kept."""
    from calib.errors import SingularConfigurationError
    from calib.use import joint_solve

    cal = _truth(robot, "parallelogram+gravity", seed=2)
    q = HandRobot.load().configurations(4, 6)
    targets = cal.predict(q)
    q0 = q + 0.01
    args = (cal.model, cal.x, targets, q0)
    frames = {"base_T": cal.base_T, "tool_T": cal.tool_T}
    one = joint_solve.solve_joints(*args, **frames, max_iterations=1)
    real = joint_solve.joint_deflections

    def refusing(s, qq, errors):
        far = np.min(np.abs(qq[:, None, :] - q0[None]).max(axis=2), axis=1) > 1e-5
        if far.any():
            raise SingularConfigurationError.at_pose(int(np.flatnonzero(far)[0]), "staged")
        return real(s, qq, errors)

    monkeypatch.setattr(joint_solve, "joint_deflections", refusing)
    got = joint_solve.solve_joints(*args, **frames)
    assert got.iterations.tolist() == [1, 1, 1, 1]
    assert np.array_equal(got.q, one.q) and not np.array_equal(got.q, q0)
    assert not got.ok.any() and not got.stalled.any()
    assert all("parallelogram singularity" in why for why in got.reasons), got.reasons


def _det_jacobian(hand: HandRobot, q: np.ndarray) -> float:
    return float(np.linalg.det(_hand_jacobian(hand, q[None], {}, False, np.eye(4), np.eye(4))[0]))


def _singular_configuration(hand: HandRobot) -> np.ndarray:
    """A configuration inside every limit where the arm is singular: the joint Jacobian of
    tests/handmodel.py (6 x 6) has a zero determinant. Found by a sign change of the
    determinant along q5 and Brent's method (to 1e-12 rad), not by calib."""
    lo, hi = hand.limits
    for q in hand.configurations(40, 12):
        grid = np.radians(np.linspace(-115.0, 115.0, 47))
        dets = []
        for v in grid:
            qq = q.copy()
            qq[4] = v
            dets.append(_det_jacobian(hand, qq))
        for k in range(len(grid) - 1):
            if dets[k] * dets[k + 1] < 0:

                def f(v: float, q: np.ndarray = q) -> float:
                    qq = q.copy()
                    qq[4] = v
                    return _det_jacobian(hand, qq)

                qs = q.copy()
                qs[4] = brentq(f, grid[k], grid[k + 1], xtol=1e-12)
                if np.all((qs > lo + 0.05) & (qs < hi - 0.05)):
                    return qs
    raise AssertionError("no singular configuration found")


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] between rotation stacks from the chord |Ra - Rb|_F = 2 sqrt(2)
    sin(angle / 2) (not calib's log map)."""
    chord = np.linalg.norm(Ra - Rb, axis=(1, 2)) / (2.0 * math.sqrt(2.0))
    return 2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))


def test_a_target_at_a_singular_wrist_is_solved_near_the_nominal_joints(robot):
    """A target the nominal arm reaches only at a configuration where the 6 x 6 joint
    Jacobian has rank 5 (a wrist singularity, found along q5 by the hand model), beside two
    ordinary ones: compensate solves all three (issue 11), every position within 1e-6 mm of
    the target on tests/handmodel.py's forward model of the truth, the ordinary orientations
    exact, the singular one's residual reported as the hand model's own and no worse (by 1%)
    than scipy's least_squares on the hand model finds from the nominal joints (position
    weighted 1e4), and the joints within 1 deg of the nominal ones. The bound: the truth's
    errors of 1e-3 (rad, m) need corrections of about 0.1 deg (measured up to 0.16 here); a
    solve that chases the orientation the singular wrist cannot give swings q4/q6 by the
    lost rotation over a singular value near zero, degrees and more (a wrist flip: 180).
    Catches a solver that refuses or gives up at the singularity, a residual reported from
    the wrong iterate or the wrong model, and an undamped solve that wanders off."""
    from scipy.optimize import least_squares

    hand = HandRobot.load()
    qs = _singular_configuration(hand)
    cal = _truth(robot)
    q = np.vstack([hand.configurations(2, 13), qs[None]])
    zero = np.zeros(len(cal.x))
    targets = cal.model.evaluate(q, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses
    res = compensate(cal, targets, q)
    assert res.ok.all(), res.reasons
    reached = forward(hand, res.q, cal.parameters, base_T=cal.base_T, tool_T=cal.tool_T)
    assert np.abs(reached[:, :3, 3] - targets[:, :3, 3]).max() < 1e-9  # m: 1e-6 mm
    err = _angle(reached[:, :3, :3], targets[:, :3, :3])
    np.testing.assert_allclose(res.orientation_error, err, rtol=0, atol=1e-9)
    assert err[:2].max() < 1e-9
    assert res.orientation_limited.tolist() == [False, False, True]
    assert np.degrees(np.abs(res.corrections)).max() < 1.0

    def residual(qq: np.ndarray) -> np.ndarray:
        T = forward(hand, qq[None], cal.parameters, base_T=cal.base_T, tool_T=cal.tool_T)[0]
        dR = (T[:3, :3] - targets[2, :3, :3]).ravel() / 2.0
        return np.concatenate([1e4 * (T[:3, 3] - targets[2, :3, 3]), dR])

    best = least_squares(residual, q[2], xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    T = forward(hand, best[None], cal.parameters, base_T=cal.base_T, tool_T=cal.tool_T)
    assert err[2] <= 1.01 * _angle(T[:, :3, :3], targets[2:, :3, :3])[0]


def _position_jacobian(hand: HandRobot, q: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """d flange position / d q (3, n) of tests/handmodel.py by fourth-order central
    differences (truncation ~h^4 = 1e-12, rounding ~1e-16 * 4 m / 1e-3 = 4e-13)."""
    E = np.eye(len(q)) * h
    P = forward(hand, np.vstack([q + 2 * E, q + E, q - E, q - 2 * E]))[:, :3, 3]
    a, b, c, d = np.split(P, 4)
    return ((-a + 8 * b - 8 * c + d) / (12 * h)).T


def _position_singular_configuration(hand: HandRobot) -> np.ndarray:
    """A configuration inside every limit where the flange's position Jacobian (3 x 6) of
    tests/handmodel.py has rank 2, not by calib: scipy's least_squares on (q, n) with
    J(q)^T n = 0, |n| = 1 (n: the direction the flange cannot move in), q2, q2' and q5
    kept 0.5 deg inside their limits, from the wrist folded back into the arm's plane
    (q4 = 180 deg, q5 = 0) with upper arm and crank near their lower limits. The singular
    set (q4 = 180, q5 = 0, the loop angle a function of q2) enters the limits only in that
    corner, and for the other tests' probe bracket (10-20 cm off the flange axis) not at
    all: there the smallest singular value stays above 0.7% of the largest (a grid and
    scipy searches), so no such test can use that bracket."""
    lo, hi = hand.limits
    margin = math.radians(0.5)
    q0 = np.radians([0.0, -147.5, -249.0, 180.0, 0.0, 0.0])
    n0 = np.linalg.svd(_position_jacobian(hand, q0))[0][:, -1]
    free = np.array([True, False, False, True, False, True])  # full turns: wrapped after
    qlo = np.where(free, -np.inf, lo + margin)
    qhi = np.where(free, np.inf, hi - margin)

    def residual(z: np.ndarray) -> np.ndarray:
        J = _position_jacobian(hand, z[:6])
        return np.concatenate([J.T @ z[6:], [z[6:] @ z[6:] - 1.0]])

    z = least_squares(
        residual, np.concatenate([q0, n0]), bounds=(np.r_[qlo, [-2.0] * 3], np.r_[qhi, [2.0] * 3]),
        xtol=1e-15, ftol=1e-15, gtol=1e-15,
    ).x  # fmt: skip
    q = np.where(z[:6] > hi, z[:6] - 2 * math.pi, z[:6])
    q = np.where(q < lo, q + 2 * math.pi, q)
    s = np.linalg.svd(_position_jacobian(hand, q), compute_uv=False)
    assert s[-1] < 1e-10 * s[0], s
    glo, ghi = hand.gamma_limits
    assert np.all((q >= lo) & (q <= hi)) and glo < q[1] - q[2] < ghi, np.degrees(q)
    return q


def test_a_target_where_the_position_jacobian_is_singular_is_refused(robot):
    """A flange target (tool frame identity) the nominal arm reaches only where the position
    Jacobian has rank 2 (found by the hand model), position-only and with its orientation,
    beside two ordinary targets: compensate refuses both singular ones, naming "at a
    singular configuration", and solves the others. Catches the condition-number refusal
    disabled (MAX_CONDITION = 1e300, issue 12 item 3): joints where a micrometre of target
    needs radians of joint motion would go to the robot. (Not merely "singular
    configuration": an out-of-reach reason says "near a singular configuration".)"""
    hand = HandRobot.load()
    qs = _position_singular_configuration(hand)
    cal = replace(_truth(robot), tool_T=np.eye(4))
    q = np.vstack([hand.configurations(2, 13), qs[None], qs[None]])
    zero = np.zeros(len(cal.x))
    targets = cal.model.evaluate(q, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses
    res = compensate(cal, targets, q, has_orientation=[True, True, False, True])
    assert res.ok[:2].all(), res.reasons
    # the singular ones: refused from the nominal solution, naming the singularity; another
    # start may solve them elsewhere, but never with joints where the position Jacobian (by
    # the hand model's finite differences) is that ill-conditioned
    for i in (2, 3):
        if not res.ok[i]:
            assert "at a singular configuration" in res.reasons[i], res.reasons[i]
        else:  # the calibrated model reaches it elsewhere, well-conditioned
            assert _hand_condition(hand, cal, res.q[i]) < 1e7
    # the nominal model started at the singular configuration itself, on its own pose there:
    # converged at once, and refused
    from calib.use.joint_solve import solve_joints

    own = targets[2:3]
    for rot in (True, False):
        sol = solve_joints(cal.model, zero, own, qs[None], base_T=cal.base_T,
                           tool_T=cal.tool_T, has_orientation=[rot])  # fmt: skip
        assert not sol.ok[0] and "at a singular configuration" in sol.reasons[0], sol.reasons
    reached = forward(hand, res.q[res.ok], cal.parameters, base_T=cal.base_T, tool_T=cal.tool_T)
    assert np.abs(reached[:, :3, 3] - targets[res.ok, :3, 3]).max() < 1e-9


def _hand_condition(hand, cal, q, h=1e-6):
    """Condition number of the hand model's 3 x 6 position Jacobian at q, central differences."""
    J = np.empty((3, q.size))
    for j in range(q.size):
        qp, qm = q.copy(), q.copy()
        qp[j] += h
        qm[j] -= h
        fp = forward(hand, qp[None], cal.parameters, base_T=cal.base_T, tool_T=cal.tool_T)
        fm = forward(hand, qm[None], cal.parameters, base_T=cal.base_T, tool_T=cal.tool_T)
        J[:, j] = (fp[0, :3, 3] - fm[0, :3, 3]) / (2 * h)
    s = np.linalg.svd(J, compute_uv=False)
    return s[0] / s[-1]


def test_joints_outside_the_loop_angle_limits_are_refused(robot):
    """Targets at q2 - q2' = 140 deg and -> 50 deg: every joint inside its own limits, the loop
    far from folding flat (the singularity margin is 10 deg), but outside the loop's [55, 125]
    deg. compensate refuses them by that limit and solves an ordinary target. Catches the
    loop-angle limit check disabled, which would write those joints to JOINTS.csv."""
    cal = _truth(robot)
    hand = HandRobot.load()
    q = np.vstack([hand.configurations(1, 14)] * 3)
    q[1, 1], q[1, 2] = math.radians(-60.0), math.radians(-200.0)  # gamma = 140 deg
    q[2, 1], q[2, 2] = math.radians(-120.0), math.radians(-170.0)  # gamma = 50 deg
    lo, hi = hand.limits
    assert np.all((q >= lo) & (q <= hi))
    glo, ghi = hand.gamma_limits
    gamma = q[:, 1] - q[:, 2]
    assert gamma[0] > glo and gamma[0] < ghi and gamma[1] > ghi and gamma[2] < glo
    zero = np.zeros(len(cal.x))
    targets = cal.model.evaluate(q, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses
    res = compensate(cal, targets, q)
    assert res.ok[0], res.reasons
    # refused near the nominal joints by that limit; where another start solves one, its
    # loop angle (written out here) is inside the limits
    for i in (1, 2):
        if not res.ok[i]:
            assert "loop-angle limits" in res.reasons[i], res.reasons[i]
        else:
            assert res.start[i] != "the nominal solution"
    g = res.q[res.ok, 1] - res.q[res.ok, 2]
    assert np.all((g >= glo) & (g <= ghi)), np.degrees(g)


def test_a_target_stalled_beyond_a_joint_limit_names_the_joint(robot):
    """A nominal-program target the calibrated model cannot reach: its nearest point needs q2
    beyond its lower limit (-150 deg). scipy's least_squares from the same joints (no limits)
    stalls at the same distance with q2 there; compensate names it "stalled", and says where it
    stopped, so the user is not left to guess. Catches the hint dropped, or taken of the
    joints before the search (inside the limits, where the program's own joints are)."""
    from calib.fit.calibration import Calibration
    from calib.fit.models import make_model
    from calib.fit.rigid import pose_residuals
    from calib.robot.sampling import random_configurations
    from calib.robot.transforms import matrix_from_rotvec, transform_from_rt

    model = make_model("parallelogram+compliance", robot)
    rng = np.random.default_rng(0)  # benchmarks/bench_compensate.py's scenario: its target 155
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    base_T = transform_from_rt(matrix_from_rotvec([0.1, -0.2, 2.0]), [3.0, 1.5, -0.4])
    tool_T = transform_from_rt(matrix_from_rotvec([0.0, 0.3, 0.0]), [0.1, 0.0, 0.15])
    cal = Calibration(model, x, np.zeros((len(x), len(x))), base_T, tool_T, 0, True, (),
                      5e-5, 1.7e-4, 1.0, 0)  # fmt: skip
    q = random_configurations(robot, 1000, rng)[155]
    target = model.evaluate(q[None], np.zeros(len(x)), base_T=base_T, tool_T=tool_T).poses

    def residual(qq: np.ndarray) -> np.ndarray:
        p = model.evaluate(qq[None], x, base_T=base_T, tool_T=tool_T).poses
        return pose_residuals(p, target[:, :3, 3], target[:, :3, :3])[0]

    ref = least_squares(residual, q, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.linalg.norm(ref.fun[3:]) > 1e-4  # unreachable: 0.34 mm
    assert math.degrees(ref.x[1]) < -150.5  # q2 beyond its lower limit there
    res = compensate(cal, target, q[None])
    assert not res.ok[0]
    reason = res.reasons[0]
    mm = re.search(r"not solved: stalled at ([\d.]+) mm", reason)
    assert mm is not None, reason
    assert float(mm.group(1)) == pytest.approx(np.linalg.norm(ref.fun[3:]) * 1e3, rel=1e-3)
    m = re.search(r"where it stopped, outside the joint limits: q2 = (-?[\d.]+) deg", reason)
    assert m is not None, reason
    assert float(m.group(1)) == pytest.approx(math.degrees(ref.x[1]), abs=0.01)

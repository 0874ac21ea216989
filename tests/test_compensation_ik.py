"""Compensation's inverse kinematics at and near singular configurations, along programs, and
for another payload (`calib.use.compensation`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.errors import CalibError
from calib.fit.identify import identify
from calib.robot.kinematics import joint_deflections
from calib.use.compensation import compensate, largest_jump, program_gaps
from calib.use.payload import Payload, with_payload
from tests.conftest import kinematic_truth as _truth
from tests.conftest import random_q


def _nominal_poses(cal, q):
    """What a program taught on the nominal model asks for at joints q."""
    zero = np.zeros(len(cal.x))
    return cal.model.evaluate(q, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses


def _angle(Ra, Rb):
    """Rotation angle [rad] between rotation stacks: |Ra - Rb|_F = 2 sqrt(2) sin(angle / 2)
    (not calib's log map; exact for small angles, where the trace's arccos is not)."""
    chord = np.linalg.norm(Ra - Rb, axis=(1, 2)) / (2.0 * math.sqrt(2.0))
    return 2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))


def _smallest_singular_value(cal, q, h=1e-6):
    """(N,) smallest singular value of the truth's 6 x 6 joint Jacobian by central
    differences of its forward kinematics (rotation rows x 1 m), independent of the solver's
    Jacobian."""
    n, nj = q.shape
    J = np.empty((n, 6, nj))
    for j in range(nj):
        qp, qm = q.copy(), q.copy()
        qp[:, j] += h
        qm[:, j] -= h
        Tp, Tm = cal.predict(qp), cal.predict(qm)
        dR = Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)
        w = np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0],
                      dR[:, 1, 0] - dR[:, 0, 1]], axis=1) / 2.0  # fmt: skip
        J[:, :3, j] = w / (2 * h)
        J[:, 3:, j] = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
    return np.linalg.svd(J, compute_uv=False)[:, -1]


@pytest.fixture(scope="module")
def singular_case(robot):
    """Noise-free calibration of Model 4 on its kinematic truth, and 1,000 nominal-program
    targets 3 deg inside the joint and loop limits, 100 of them with |q5| < 10 deg, the home
    pose and three more with q5 = 0 among them."""
    from testbed.workspace import sample_configurations

    truth = _truth(robot)
    q_cal = random_q(robot, 90, 1)
    P = truth.predict(q_cal)
    cal = identify(truth.model, q_cal, P[:, :3, 3], P[:, :3, :3], robust=False)
    rng = np.random.default_rng(7)
    q = sample_configurations(robot, 1000, rng, limit_margin_deg=3.0, gamma_margin_deg=3.0,
                              wrist_margin_deg=0.0, min_height=-10.0)  # fmt: skip
    i5 = robot.joint_index("q5")
    q[:100, i5] = rng.uniform(-math.radians(10), math.radians(10), 100)
    q[0] = robot.home
    q[1:4, i5] = 0.0
    targets = _nominal_poses(cal, q)  # taught with the registered frames, at zero error
    return truth, cal, q, targets, compensate(cal, targets, q)


def test_noise_free_calibration_recovers_the_truth(singular_case, robot):
    """The premise of the next tests: a noise-free fit predicts as the truth does (its base
    and tool frames split the base errors differently, so the values differ)."""
    truth, cal, *_ = singular_case
    q = random_q(robot, 200, 11)
    assert np.abs(cal.predict(q) - truth.predict(q)).max() < 1e-10


def test_every_target_is_solved_with_the_position_exact(singular_case):
    """The issue's failure: home and |q5| < 10 deg reported out of reach. Catches a solver
    that gives up where the orientation is singular although the position is not."""
    truth, _, _, targets, res = singular_case
    assert res.ok.all(), res.skipped[:3]
    reached = truth.predict(res.q)
    assert np.abs(reached[:, :3, 3] - targets[:, :3, 3]).max() < 1e-9  # m: 1e-6 mm
    # joints inside the limits they were drawn in
    assert np.all(res.q >= truth.model.robot.lower) and np.all(res.q <= truth.model.robot.upper)


def test_orientation_exact_where_the_wrist_is_well_conditioned(singular_case):
    """Orientation within 1e-6 deg wherever |q5| >= 2 deg and the truth's Jacobian is not
    near singular (its smallest singular value, by finite differences, at least 0.05); the
    H4's wrist is not spherical (d_5 between the alpha = -60 and +60 joints), so its singular
    set passes through q5 = 0 only near home and elsewhere at other q5. Catches damping that
    leaks into well-conditioned targets, and a hard-coded q5 test."""
    truth, _, q, targets, res = singular_case
    reached = truth.predict(res.q)
    err = _angle(reached[:, :3, :3], targets[:, :3, :3])
    s = _smallest_singular_value(truth, q)
    q5 = np.abs(q[:, truth.model.robot.joint_index("q5")])
    well = (q5 >= math.radians(2.0)) & (s >= 0.05)
    assert well.sum() > 800
    assert np.degrees(err[well]).max() < 1e-6
    # orientation is only ever given up where the truth is near singular
    assert s[res.orientation_limited].max() < 0.05


def test_reported_orientation_residual_is_what_the_truth_leaves(singular_case):
    """The reported residual is the truth's at the returned joints (everywhere, home and the
    other q5 = 0 targets included); where the orientation is limited the joints stay near the
    nominal ones; and at q5 = 0 no solution near them does better by more than 10%: scipy's
    least_squares on the truth (position weighted 1e4 over orientation, from the nominal
    joints) finds no smaller orientation residual. Catches a report taken from the wrong
    iterate, a damped solve that stops short of the orientation it can reach, and one that
    wanders off (a wrist flip)."""
    from scipy.optimize import least_squares

    truth, _, q, targets, res = singular_case
    err = _angle(truth.predict(res.q)[:, :3, :3], targets[:, :3, :3])
    np.testing.assert_allclose(res.orientation_error, err, rtol=0, atol=1e-9)
    lim = np.flatnonzero(res.orientation_limited)
    assert res.orientation_limited[0]  # home: the truth cannot reach it near the nominal
    assert 0 < lim.size < 100
    assert np.degrees(np.abs(res.corrections[lim]).max()) < 5.0
    for i in np.intersect1d(lim, np.arange(4)):  # the q5 = 0 targets it could not reach

        def residual(qq, i=i):
            T = truth.predict(qq[None, :])[0]
            dR = T[:3, :3] - targets[i, :3, :3]
            return np.concatenate([1e4 * (T[:3, 3] - targets[i, :3, 3]), dR.ravel() / 2.0])

        best = least_squares(residual, q[i], xtol=1e-15, ftol=1e-15, gtol=1e-15).x
        other = _angle(truth.predict(best[None, :])[:, :3, :3], targets[i : i + 1, :3, :3])
        assert err[i] <= 1.1 * other[0], (i, err[i], other[0])


def _programs(robot):
    """A straight line in joint space through the wrist singularity at home (q5 from -10 to
    +10 deg, the other joints moving too) and a joint-1 sweep of 300 deg with q5 = 0."""
    t = np.linspace(0.0, 1.0, 500)[:, None]
    home = np.array(robot.home)
    a = home + np.radians([-20, 10, -10, -30, -10, -40])
    b = home + np.radians([20, -10, 15, 30, 10, 40])
    sweep = np.tile(home + np.radians([0, 5, -5, 0, 0, 0]), (500, 1))
    sweep[:, 0] = np.radians(np.linspace(-150, 150, 500))
    return {"line": a + t * (b - a), "sweep": sweep}


def _jump(q):
    """Largest joint move between neighbours, wrapped, written out here."""
    d = np.diff(q, axis=0)
    return np.abs((d + np.pi) % (2 * np.pi) - np.pi).max()


@pytest.mark.parametrize("name", ["line", "sweep"])
def test_programs_through_the_singularity_stay_smooth(robot, name):
    """500 points: every point solved, the position exact, no wrist flip (each joint within
    5 deg of the nominal program, q5 on the nominal's side wherever that is 1 deg from 0), the
    largest jump below 5x the nominal program's. Catches per-point solving near the
    singularity (the exact solution swings q4/q6 by degrees between neighbours: about 15x the
    nominal jump on the line) and a wrist flip."""
    cal = _truth(robot)
    qp = _programs(robot)[name]
    targets = _nominal_poses(cal, qp)
    res = compensate(cal, targets, qp, program=True)
    assert res.ok.all(), res.skipped[:3]
    assert np.abs(cal.predict(res.q)[:, :3, 3] - targets[:, :3, 3]).max() < 1e-9
    assert np.degrees(np.abs(res.q - qp).max()) < 5.0
    i5 = robot.joint_index("q5")
    side = np.abs(qp[:, i5]) > math.radians(1.0)
    assert np.all(np.sign(res.q[side, i5]) == np.sign(qp[side, i5]))
    assert _jump(res.q) < 5 * _jump(qp)
    assert largest_jump(res.q, res.ok) == pytest.approx(_jump(res.q))


def test_a_joint_free_program_continues_from_point_to_point(robot):
    """The sweep without its joints: each point seeded from the previous solution, so the
    configuration carries along (no flip, jumps as the nominal program's). Catches seeding
    every point on its own (the nearest pool configuration differs from point to point)."""
    cal = _truth(robot)
    qp = _programs(robot)["sweep"][::5]
    res = compensate(cal, _nominal_poses(cal, qp), program=True)
    assert res.ok.all(), res.skipped[:3]
    assert _jump(res.q_nominal) < 1.5 * _jump(qp)
    assert _jump(res.q) < 5 * _jump(qp)


def test_a_program_with_an_unreachable_stretch_is_solved_on_both_sides(robot):
    """Points 20-29 of 60 are 5 m away: they are named, both sides solved, the gap is one.
    Catches a continuation that stops at the first failure."""
    cal = _truth(robot)
    qp = _programs(robot)["sweep"][::8][:60]
    targets = _nominal_poses(cal, qp)
    targets[20:30, :3, 3] += [5.0, 0.0, 0.0]
    for q_start in (qp, None):
        res = compensate(cal, targets, q_start, program=True)
        assert res.ok.tolist() == [True] * 20 + [False] * 10 + [True] * 30
        assert program_gaps(res.ok) == [(20, 29)]
        assert res.reasons[20].startswith("target 20: out of reach: "), res.reasons[20]


def test_wrapped_corrections(robot):
    """A nominal q6 at 179.99 deg that compensation moves past 180 is wrapped into the limits
    (-179.99...), and its correction is reported as the small move it is, not 360 deg."""
    cal = _truth(robot)
    q = random_q(robot, 40, 3)
    i6 = robot.joint_index("q6")
    q[:20, i6] = math.radians(179.99)
    q[20:, i6] = math.radians(-179.99)
    q[:, robot.joint_index("q5")] = math.radians(40.0)
    res = compensate(cal, _nominal_poses(cal, q), q)
    assert res.ok.all()
    raw = np.abs(res.q - res.q_nominal).max(axis=1)
    crossed = raw > math.radians(300)  # these rows crossed +-180
    assert crossed.sum() >= 5
    assert np.degrees(np.abs(res.corrections[crossed]).max()) < 1.0


def test_payload_change_follows_the_hand_computed_torque(robot):
    """With the parallelogram the forearm translates with the upper arm, so a payload change
    dm at the probe changes joint 2's torque by dm g a_2 cos(q2): its deflection by that over
    the stiffness, for Model 5 exactly and for Model 4 (its cos(q2) term G1) too. Catches a
    wrong frame, sign of the mass change, or stiffness."""
    q = random_q(robot, 200, 3)
    k = {"2": 1.5e6, "2p": 2.0e6}
    expect = 55.0 * 9.81 * robot.link("2").a / k["2"] * np.cos(q[:, robot.joint_index("q2")])
    for name in ("parallelogram+gravity", "parallelogram+compliance"):
        cal = _truth(robot, name)
        new, left = with_payload(cal, Payload(60.0, (0.01, 0.0, 0.02)), Payload(5.0), k)
        s = cal.model.structure
        d0 = joint_deflections(s, q, cal.model.errors(cal.x))["2"]
        d1 = joint_deflections(s, q, cal.model.errors(new.x))["2"]
        it = cal.model.parameters.index("theta_2")
        change = d1 - d0 + new.x[it] - cal.x[it]
        assert np.abs(np.abs(change) - np.abs(expect)).max() < 1e-12, name
        assert np.all(np.sign(change) == np.sign(change[0] * expect / expect[0]))
        assert (left == 0.0) == (name == "parallelogram+gravity")


def test_payload_needs_a_gravity_model_and_the_stiffness(robot):
    for name, k, match in (
        ("parallelogram", {"2": 1e6, "2p": 1e6}, "no gravity-aware joint deflections"),
        ("parallelogram+gravity", {"2": 1e6}, "stiffness of joint link '2p'"),
    ):
        with pytest.raises(CalibError, match=match):
            with_payload(_truth(robot, name), Payload(60.0), Payload(5.0), k)


def test_experiment_payload_case_reaches_the_floor_only_when_payload_aware():
    """The compensation experiment's payload case on the testbed (MuJoCo statics with a 60 kg
    tool, the calibration with the 5 kg probe): Model 5 compensated for the 60 kg is within
    1.5x its noise-only floor, compensated as if it still carried 5 kg it is far worse.
    Catches a payload change with the wrong sign, frame or stiffness (the aware case then
    misses by about as much as the naive one)."""
    from testbed.experiments.compensation import run

    res, _ = run(0, n_targets=60)
    ms = res["payload"]["must_show"]
    assert ms["within 1.5x the floor"], ms
    assert (
        ms["model 5 mean position error, naive [mm]"]
        > 10 * ms["model 5 mean position error, payload-aware [mm]"]
    )
    m4 = res["payload"]["parallelogram+compliance"]
    assert m4["aware"]["position_mm"]["mean"] < m4["naive"]["position_mm"]["mean"]


def test_a_stalled_target_stops_early_and_the_others_converge(robot):
    """A target 10 m away is refused at once as beyond the reach sphere (out of reach, shown:
    no iteration), one 1 m beyond the arm's workspace but inside that loose sphere stops after
    STALL_ITERATIONS without progress instead of running all 50 iterations (the issue:
    stalled targets took most of the time) and is called stalled, not out of reach (a local
    minimum proves nothing); neither holds back the reachable ones."""
    from calib.use.joint_solve import reach_radius, solve_joints

    cal = _truth(robot)
    q = random_q(robot, 5, 8)
    q[:, robot.joint_index("q5")] = math.radians(45.0)
    targets = cal.predict(q)
    centre, radius = reach_radius(cal.model, cal.x, cal.base_T, cal.tool_T)
    out = targets[2, :3, 3] - centre
    targets[2, :3, 3] = centre + out / np.linalg.norm(out) * 10.0
    targets[3, :3, 3] += (targets[3, :3, 3] - centre) / np.linalg.norm(out) * 1.0
    sol = solve_joints(cal.model, cal.x, targets, q + 0.01, base_T=cal.base_T,
                       tool_T=cal.tool_T, max_iterations=50)  # fmt: skip
    assert sol.ok.tolist() == [True, True, False, False, True]
    assert sol.iterations[2] == 0
    assert sol.reasons[2] == (
        f"out of reach: 10000.0 mm from the base, beyond the model's reach sphere of "
        f"{radius * 1e3:.1f} mm"
    )
    assert sol.iterations[3] <= 30
    assert sol.reasons[3].startswith("stalled at "), sol.reasons[3]
    assert sol.stalled.tolist() == [False, False, False, True, False]

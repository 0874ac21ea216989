"""Compensation's starts and exactness (issue 23, issue 25 items 4-6): the last-resort seed
`seed_joints` under a rotated base, the documented exactness of the position (POSITION_TOL),
and the reasons a target is not solved."""

from __future__ import annotations

import math

import numpy as np

from calib.use.compensation import compensate, seed_joints
from calib.use.joint_solve import POSITION_TOL, solve_joints
from tests.conftest import kinematic_truth as _truth
from tests.conftest import random_q, rz


def test_seed_joints_turns_the_waist_to_the_target_in_the_base_frame(robot):
    """A base turned 90 deg about z and tilted (then 2 m away): a target at the measurement
    frame's point B p_b (p_b in the base frame, written by hand) gets the waist angle
    atan2(p_b y, p_b x), the other joints at home. Catches the base rotation used
    untransposed (issue 25, item 5): the seed would point the arm 180 deg wrong here."""
    cal = _truth(robot)
    R = rz(math.radians(90.0)) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, math.cos(0.3), -math.sin(0.3)], [0.0, math.sin(0.3), math.cos(0.3)]]
    )
    base_T = np.eye(4)
    base_T[:3, :3], base_T[:3, 3] = R, [2.0, -1.0, 0.5]
    p_base = np.array([[1.2, 0.4, 0.8], [-0.5, 1.0, 0.2], [0.3, -1.1, 1.5]])
    targets = np.tile(np.eye(4), (3, 1, 1))
    targets[:, :3, 3] = p_base @ R.T + base_T[:3, 3]  # measurement frame: R p + t
    q = seed_joints(cal.model, targets, base_T)
    i1 = robot.joint_index(robot.joints[0])
    np.testing.assert_allclose(q[:, i1], np.arctan2(p_base[:, 1], p_base[:, 0]), atol=1e-12)
    others = [j for j in range(len(robot.joints)) if j != i1]
    np.testing.assert_allclose(q[:, others], np.tile(np.array(robot.home)[others], (3, 1)))


def test_the_position_is_exact_to_position_tol(robot):
    """The documented exactness (docs/compensation.md: the position within POSITION_TOL =
    1e-10 m = 1e-7 mm of the target, in the calibrated model) on 400 targets taken 2 mm and
    0.05 deg from the poses at their joints (so the solve has to move), checked by the
    model's own forward kinematics at the returned joints. Catches POSITION_TOL loosened to
    1e-7 m (issue 25, item 6): the solve would stop 1000x short of the documented figure."""
    cal = _truth(robot)
    q = random_q(robot, 400, 21)
    q[:, robot.joint_index("q5")] = np.where(q[:, 4] >= 0, 1, -1) * np.maximum(
        np.abs(q[:, 4]), math.radians(15)
    )
    rng = np.random.default_rng(4)
    targets = cal.predict(q)
    targets[:, :3, 3] += rng.normal(scale=2e-3 / math.sqrt(3), size=(400, 3))
    sol = solve_joints(cal.model, cal.x, targets, q, base_T=cal.base_T, tool_T=cal.tool_T)
    ok = sol.ok
    assert ok.sum() > 350
    err = np.linalg.norm(cal.predict(sol.q[ok])[:, :3, 3] - targets[ok, :3, 3], axis=1)
    assert POSITION_TOL == 1e-10
    assert err.max() < 1e-10, err.max()


def test_a_stalled_target_is_not_called_out_of_reach_unless_every_start_agrees(robot):
    """A target moved to 5.2 m from the base, beyond the arm's workspace (4.5 m) but inside
    the loose reach sphere (5.9 m: the loop's links count too): the starts stall at
    different distances, full pose or position only, so it is "not solved: stalled at ...",
    never called out of reach; the others are solved. Then the rule itself on attempts
    written here: the same distance from every start (two or more) is out of reach, shown;
    one start, or distances that differ, or a refusal among them, is not."""
    from calib.use.compensation import _Attempt, _failure_reason

    cal = _truth(robot)
    q = random_q(robot, 3, 2)
    targets = cal.predict(q)
    centre = cal.base_T[:3, 3]
    out = targets[1, :3, 3] - centre
    targets[1, :3, 3] = centre + out / np.linalg.norm(out) * 5.2
    for position_only in (False, True):
        res = compensate(cal, targets, q, position_only=position_only)
        assert res.ok.tolist() == [True, False, True], res.reasons
        assert res.reasons[1].startswith("target 1: not solved: stalled at "), res.reasons[1]
        assert "out of reach" not in res.reasons[1]

    def stall(start, mm, deg=0.0):
        return _Attempt(start, f"stalled at {mm} mm", True, False, mm * 1e-3, math.radians(deg))

    pool = "a configuration of the pool"
    same = [stall("the nominal solution", 12.5, 1.0), stall(pool, 12.5, 1.0),
            stall(pool, 12.5 * (1 + 1e-4), 1.0)]  # fmt: skip
    assert _failure_reason(same) == (
        "out of reach: every one of 3 starts (the nominal solution, a configuration of the "
        "pool) stalls at 12.5 mm, 1 deg from the target"
    )
    assert _failure_reason(same[:1]) == "not solved: stalled at 12.5 mm (from the nominal solution)"
    differ = [same[0], stall(pool, 14.0, 1.0)]
    assert _failure_reason(differ).startswith("not solved: stalled at 12.5 mm (from the nominal ")
    limits = _Attempt("the nominal solution", "outside the joint limits: q2 = -151 deg", False,
                      False, 0.0, 0.0)  # fmt: skip
    assert _failure_reason([limits, *same[1:]]).startswith("outside the joint limits: q2")

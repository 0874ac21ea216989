"""Backlash of a joint that does not move between two poses: it keeps the side its last move
left it on (testbed.effects.approach_directions), computed here by hand from the sequence of
commands, and the testbed's statics put the joint there."""

from __future__ import annotations

import numpy as np

from testbed import effects as fx
from testbed.effects_field import field_effects
from testbed.effects_statics import solve_equilibrium
from testbed.model import Physics
from testbed.model_build import build_true_robot
from testbed.parameters import error_preset
from testbed.workspace import sample_configurations


def test_a_joint_that_does_not_move_keeps_its_last_approach():
    """Four poses from home: joint 1 up, still, down, still; joint 2 still from home, then
    down, still, up. By hand: joint 1 +1, +1, -1, -1; joint 2 +1 (no move yet: +1 at the
    start), -1, -1, +1. Catches a joint that did not move given no side (0: mid-band)."""
    from calib.robot.description import load_robot

    robot = load_robot()
    home = np.asarray(robot.home, dtype=float)
    q = np.tile(home, (4, 1))
    q[:, 0] = home[0] + np.array([0.2, 0.2, -0.1, -0.1])
    q[:, 1] = home[1] + np.array([0.0, -0.1, -0.1, 0.05])
    s = fx.approach_directions(robot, q)
    assert s[:, 0].tolist() == [1.0, 1.0, -1.0, -1.0]
    assert s[:, 1].tolist() == [1.0, -1.0, -1.0, 1.0]
    assert np.all(s[:, 2:] == 1.0)


def test_backlash_of_a_still_base_joint_sits_behind_its_last_move(robot):
    """The testbed with backlash alone: configuration A, A again, B (joint 1 lower), B again.
    Joint 1 carries no gravity torque, so its output sits b / 2 behind its approach: -b/2
    after the move up to A, still -b/2 at A's repeat, +b/2 after the move down to B and at
    its repeat. Catches the repeats measured mid-band."""
    eff = field_effects(robot, np.random.default_rng(0)).only("backlash")
    true = build_true_robot(robot, error_preset(robot, "realistic", 5), Physics(effects=eff))
    a, b_ = sample_configurations(robot, 2, np.random.default_rng(8))
    home = np.asarray(robot.home, dtype=float)
    a[0], b_[0] = home[0] + 0.3, home[0] - 0.2
    q = np.array([a, a, b_, b_])
    eq = solve_equilibrium(true, q)
    band = dict(eff.backlash)["1"]
    got = eq.qpos[:, true.qposadr("joint_1")] - q[:, 0]
    np.testing.assert_allclose(got, 0.5 * band * np.array([-1, -1, 1, 1]), atol=1e-15)

"""Backlash of a joint that does not move between two poses: it keeps the side its last move
left it on (testbed.effects.approach_directions), computed here by hand from the sequence of
commands, and the testbed's statics put the joint there; the first pose's side is that of the
move from home, and backlash and the transmission error add up."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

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


def test_the_first_pose_is_approached_from_home(robot):
    """The campaign starts at robot.home: a first pose with joint 1 below home was reached by
    a move down (-1), one with joint 1 above by a move up (+1), by hand; and the testbed puts
    joint 1 (no gravity torque) b / 2 behind that move. Catches a first pose taken as reached
    without a move (+1 whatever the move from home)."""
    eff = field_effects(robot, np.random.default_rng(0)).only("backlash")
    true = build_true_robot(robot, error_preset(robot, "realistic", 5), Physics(effects=eff))
    band = dict(eff.backlash)["1"]
    home = np.asarray(robot.home, dtype=float)
    (a,) = sample_configurations(robot, 1, np.random.default_rng(8))
    for move in (-0.2, 0.2):
        a[0] = home[0] + move
        q = a[None, :].copy()
        assert fx.approach_directions(robot, q)[0, 0] == np.sign(move)
        got = solve_equilibrium(true, q).qpos[0, true.qposadr("joint_1")] - a[0]
        assert got == pytest.approx(-0.5 * band * np.sign(move), abs=1e-15)


def test_backlash_and_transmission_error_add_up(robot):
    """Both on (as in the field preset): joint 1 (vertical axis, no gravity torque, identity
    joint map) sits at its command plus A1 cos(q + phi1) + A2 cos(2 q + phi2), written out
    here, plus b / 2 behind its approach (by hand from the commands). Catches the second
    solve (the one at the loads) taking the backlash offsets alone."""
    field = field_effects(robot, np.random.default_rng(0))
    eff = dataclasses.replace(field.only("transmission"), backlash=field.backlash)
    true = build_true_robot(robot, error_preset(robot, "realistic", 5), Physics(effects=eff))
    q = sample_configurations(robot, 6, np.random.default_rng(3))
    _, a1, p1, a2, p2 = next(t for t in eff.transmission if t[0] == "1")
    band = dict(eff.backlash)["1"]
    prev = np.vstack([np.asarray(robot.home, dtype=float)[None, :], q[:-1]])
    behind = -0.5 * band * np.sign(q[:, 0] - prev[:, 0])
    expected = a1 * np.cos(q[:, 0] + p1) + a2 * np.cos(2 * q[:, 0] + p2) + behind
    got = solve_equilibrium(true, q).qpos[:, true.qposadr("joint_1")] - q[:, 0]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)

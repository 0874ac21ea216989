"""The gymnasium environment and its action map on robots other than the Smart H4 (issue 13):
a plain 6-axis arm (the ABB IRB 120) and an inline 7-axis arm."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest

import testbed  # noqa: F401  (registers H4Calibration-v0)
from calib.errors import CalibError
from calib.fit.models import ModelNotApplicableError, make_model
from calib.robot.description import load_robot, robot_from_dict
from testbed.env import ENV_ID, GreedyPolicy, H4CalibrationEnv, default_model, run_episode
from testbed.model import physics_for
from tests.conftest import seven_joint_arm


def test_default_model_is_the_one_that_applies() -> None:
    """The default criterion/fit model follows the robot: Model 5 with a loop, the plain
    arm's serial+compliance without (catches the H4's parallelogram+gravity as the default
    for every robot, which a plain arm refuses)."""
    assert default_model(load_robot()) == "parallelogram+gravity"
    assert default_model(load_robot("abb_irb4400l")) == "parallelogram+gravity"
    arm = load_robot("abb_irb120")
    assert default_model(arm) == "serial+compliance"
    with pytest.raises(ModelNotApplicableError):
        H4CalibrationEnv(robot=arm, model="parallelogram")


def test_irb120_episode_measures_and_lowers_the_validation_error() -> None:
    """gym.make(..., robot=IRB 120): spaces sized by its joints and its default model's
    parameters (P from calib.fit.models, not the env), the greedy policy measures nearly every
    step, each commanded q is within the IRB 120's limits, and the validation error of the
    fit falls as measurements accumulate. Catches an env that still builds the H4 (its limits,
    its loop constraints) or a fit that does not improve with data."""
    robot = load_robot("abb_irb120")
    env = gymnasium.make(ENV_ID, robot=robot, budget=24, max_episode_steps=24)
    e: H4CalibrationEnv = env.unwrapped  # type: ignore[assignment]
    P = len(make_model("serial+compliance", robot).parameters)
    assert e.model.name == "serial+compliance" and e.n_parameters == P
    assert env.action_space.shape == (len(robot.joints),)
    assert env.observation_space.shape == (len(robot.joints) + 9 + P,)
    steps = run_episode(env, GreedyPolicy(60, 0), seed=3)
    assert len(steps) == 24 and steps[-1]["robot_seed"] == e.robot_seed
    assert e.true.robot.name == "abb_irb120"  # the MuJoCo twin of the IRB 120
    assert e.true.physics == physics_for(robot)  # with its own masses, not the H4's
    q = np.array([s["q"] for s in steps])
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    assert sum(s["measured"] for s in steps) >= 20
    errs = [s["validation_error_mm"] for s in steps if math.isfinite(s["validation_error_mm"])]
    assert len(errs) >= 10
    assert errs[-1] < 0.5 * errs[0], errs
    assert errs[-1] < 0.1  # mm: a calibrated IRB 120 (its nominal error is about 0.9 mm)


def test_irb120_action_map_is_a_bijection_onto_measurable_configurations() -> None:
    """Random actions on the IRB 120 land within its limits, mostly where the tracker sees
    the probe, and action_of_q inverts q_of_action. Catches a map that indexes the H4's loop
    joints (q2p does not exist here) or warps the wrong joint."""
    env = H4CalibrationEnv(robot=load_robot("abb_irb120"), budget=2, n_validation=10)
    env.reset(seed=0)
    a = np.random.default_rng(1).uniform(-1, 1, (300, 6))
    q = env.q_of_action(a)
    lo, hi = env.robot.lower, env.robot.upper
    assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
    np.testing.assert_allclose(env.action_of_q(q), a, atol=1e-5)
    ok = np.mean([r == "" for r in env.refusal(q)])
    assert ok > 0.7, ok
    # the warp puts more of the shoulder's and base's actions where the probe is seen than a
    # linear map of the same actions does
    linear = lo + 0.5 * (a + 1.0) * (hi - lo)
    assert ok > np.mean([r == "" for r in env.refusal(linear)]) + 0.1


def test_a_seven_joint_arm_gets_seven_action_and_joint_coordinates() -> None:
    """A 7-axis arm: Box(7) actions, 7 + 9 + P observations, (7,) q in info, and an action of
    6 values refused with a one-line error. Catches a hard-coded 6 joints in the env."""
    robot = seven_joint_arm()
    env = H4CalibrationEnv(robot=robot, budget=3, n_validation=10)
    P = len(make_model("serial+compliance", robot).parameters)
    assert env.action_space.shape == (7,)
    assert env.observation_space.shape == (7 + 9 + P,)
    obs, info = env.reset(seed=0)
    assert obs.shape == (7 + 9 + P,) and info["q"].shape == (7,)
    a = np.random.default_rng(0).uniform(-1, 1, (20, 7))
    np.testing.assert_allclose(env.action_of_q(env.q_of_action(a)), a, atol=1e-5)
    obs, _, _, _, info = env.step(GreedyPolicy(40, 0)(env))
    assert info["q"].shape == (7,) and env.observation_space.contains(obs)
    with pytest.raises(CalibError, match="expected an action of 7 values"):
        env.step(np.zeros(6))


def test_the_base_warp_follows_the_joint_maps_sign() -> None:
    """The IRB 120 with its axis 1 counted the other way (`q1 = {sign = -1}`: the same arm, the
    controller's q1 the negative angle): random actions measure as often as on the original
    (the same tracker: same seed), because the base warp turns the probe by sign x (phi - q1).
    Catches a warp that assumes a positive base joint (the seen sector then lands mirrored
    about each configuration's own base angle)."""
    import tomllib

    from calib.robot.description import ROBOTS_DIR

    data = tomllib.loads((ROBOTS_DIR / "abb_irb120.toml").read_text())
    data["joint_map"] = {"q1": {"sign": -1.0}}
    flipped = robot_from_dict(data, str(ROBOTS_DIR / "abb_irb120.toml"))
    a = np.random.default_rng(2).uniform(-1, 1, (300, 6))
    share = []
    for robot in (load_robot("abb_irb120"), flipped):
        env = H4CalibrationEnv(robot=robot, budget=2, n_validation=10)
        env.reset(seed=4)
        share.append(np.mean([r == "" for r in env.refusal(env.q_of_action(a))]))
    assert share[0] > 0.7 and share[1] > share[0] - 0.05, share

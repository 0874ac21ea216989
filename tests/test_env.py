"""Issue 5: the gymnasium environment H4Calibration-v0 (testbed.env)."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import testbed  # noqa: F401  (registers H4Calibration-v0)
from calib.errors import CalibError
from testbed.env import GreedyPolicy, H4CalibrationEnv, run_episode


def test_make_and_check_env() -> None:
    env = gymnasium.make("H4Calibration-v0", budget=8)
    assert isinstance(env.unwrapped, H4CalibrationEnv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    ours = [w for w in caught if "testbed" in str(w.filename)]
    assert not ours, [str(w.message) for w in ours]
    P = len(env.unwrapped.model.parameters)
    assert env.observation_space.shape == (15 + P,)
    assert env.action_space.shape == (6,)


def _episode(seed: int) -> list[tuple]:
    env = gymnasium.make("H4Calibration-v0", budget=12)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out: list[tuple] = [(obs.tobytes(),)]
    policy = GreedyPolicy(60, seed)
    for k in range(12):
        a = policy(env) if k % 2 else env.action_space.sample()
        obs, r, term, trunc, info = env.step(a)
        v = info["validation_error_mm"]
        out.append((obs.tobytes(), r, term, trunc, info["reason"], info["n_measured"], v))
    return out


def test_same_seed_same_episode() -> None:
    a, b = _episode(5), _episode(5)
    assert a == b
    assert a[-1][2] is True  # terminated after the budget
    assert _episode(6)[1:] != a[1:]  # another seed, another campaign


def test_penalty_and_no_measurement_for_bad_configurations() -> None:
    env = H4CalibrationEnv(budget=3, penalty=2.5)
    env.reset(seed=0)
    # loop angle q2 - q2p far outside its limits (crank at its lower limit, upper arm at upper)
    q = env.robot.lower.copy()
    q[env.robot.joint_index("q2")] = env.robot.lower[env.robot.joint_index("q2")]
    q[env.robot.joint_index("q2p")] = env.robot.upper[env.robot.joint_index("q2p")]
    reason = env.refusal(q[None])[0]
    assert reason
    obs, r, term, _, info = env.step(env.action_of_q(q))
    assert r == -2.5 and not info["measured"] and info["measurement"] is None
    assert info["reason"] == reason and info["n_measured"] == 0 and not term
    # a configuration the greedy policy picks is measured, with a positive reward
    obs, r, term, _, info = env.step(GreedyPolicy(50, 0)(env))
    assert info["measured"] and r > 0 and info["n_measured"] == 1
    assert info["measurement"]["position"].shape == (3,)
    assert info["measurement"]["rotation"].shape == (3, 3)
    assert obs[14] == 1.0 and env.observation_space.contains(obs)


def test_greedy_episode_lowers_the_validation_error() -> None:
    env = gymnasium.make("H4Calibration-v0", budget=24, validate_every=4)
    steps = run_episode(env, GreedyPolicy(100, 1), options={"robot_seed": 2})
    errs = [s["validation_error_mm"] for s in steps if s["validation_error_mm"] is not None]
    assert len(errs) >= 3 and errs[-1] < errs[0]
    assert steps[-1]["robot_seed"] == 2
    # Model 4 cannot go below its model error on the testbed (0.11 mm against the truth with
    # 90 configurations, README Table IV); 24 greedy ones leave some noise on top (measured
    # 0.145 mm, from 0.40 mm after the first 4 measurements that identify the model)
    assert 0.08 < errs[-1] < 0.3 and errs[-1] < 0.5 * errs[0]
    assert math.isfinite(sum(s["reward"] for s in steps))


def test_bad_arguments() -> None:
    with pytest.raises(CalibError, match="unknown criterion 'X'"):
        H4CalibrationEnv(criterion="X")
    with pytest.raises(CalibError, match="budget must be a positive integer"):
        H4CalibrationEnv(budget=0)
    with pytest.raises(CalibError, match="unknown model"):
        H4CalibrationEnv(model="model-9")
    env = H4CalibrationEnv()
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(6, dtype=np.float32))


def test_k_to_reach_interpolates_and_needs_to_stay_below() -> None:
    from testbed.experiments.pose_selection import k_to_reach

    assert k_to_reach([10, 20, 30], [3.0, 1.0, 0.5], 2.0) == 15.0
    assert k_to_reach([10, 20, 30], [1.0, 3.0, 0.5], 2.0) == pytest.approx(24.0)
    assert k_to_reach([10, 20, 30], [3.0, 3.0, 2.5], 2.0) is None


@pytest.mark.slow
def test_pose_selection_experiment_small_run(tmp_path) -> None:
    import json

    from rerun.chunk import RrdReader

    from testbed.experiments import run_experiment

    out = run_experiment(
        "pose-selection",
        seed=0,
        out=tmp_path / "run",
        quick=True,
        robots=1,
        repeats=1,
        pool=300,
        greedy_candidates=60,
        fit_models="parallelogram+compliance",
    )
    res = json.loads((out / "results.json").read_text())
    curves = res["curves_mm"]["parallelogram+compliance"]
    assert set(curves) == {"random", "optimised", "greedy_env"}
    assert len(curves["optimised"]) == len(res["k"])
    # noise only, the optimised sets beat random ones at every K
    exp = res["expected_noise_only_mm"]
    assert all(o < r for o, r in zip(exp["optimised"], exp["random"]))
    assert "random_90_mm" in res["configurations_to_match_random_90"]["parallelogram+compliance"]
    # the design bound: below every selection from the pool, and a gap certificate
    assert all(
        b <= o <= r for b, o, r in zip(res["noise_only_bound_mm"], exp["optimised"], exp["random"])
    )
    bound = res["design_bound"]
    assert bound["per_robot"][0]["gap"] < 1e-3
    assert 0 < bound["min_configurations"] <= bound["optimised_configurations"]
    paths = {c.entity_path for c in RrdReader(str(out / "recording.rrd")).stream().to_chunks()}
    assert "/curves/parallelogram_compliance/optimised" in paths
    assert "/configurations/robot_0/optimised/probe" in paths
    assert "90 random configurations" in (out / "summary.md").read_text()

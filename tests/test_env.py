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
    assert a[-1][3] is True and a[-1][2] is False  # truncated (not terminated) at the budget
    assert _episode(6)[1:] != a[1:]  # another seed, another campaign


def test_penalty_and_no_measurement_for_bad_configurations() -> None:
    env = H4CalibrationEnv(budget=3, penalty=2.5)
    env.reset(seed=0)
    # loop angle q2 - q2p far outside its limits (crank at its lower limit, upper arm at upper)
    q = env.robot.lower.copy()
    q[env.robot.joint_index("q2")] = env.robot.lower[env.robot.joint_index("q2")]
    q[env.robot.joint_index("q2p")] = env.robot.upper[env.robot.joint_index("q2p")]
    assert "loop-angle limits" in env.refusal(q[None])[0]
    # no action reaches it: its action commands the nearest configuration within the loop
    assert "loop-angle" not in env.refusal(env.q_of_action(env.action_of_q(q))[None])[0]
    # an action whose probe would not face the tracker (the small share of the base joint's
    # range the map keeps for them) is refused with the penalty and measures nothing
    actions = np.random.default_rng(0).uniform(-1, 1, (300, 6)).astype(np.float32)
    reasons = env.refusal(env.q_of_action(actions))
    bad = next(i for i, r in enumerate(reasons) if r)
    obs, r, term, trunc, info = env.step(actions[bad])
    assert r == -2.5 and not info["measured"]
    assert not info["measurement"]["position"].any()  # zeros: no measurement
    assert info["reason"] == reasons[bad] and info["n_measured"] == 0 and not (term or trunc)
    # a configuration the greedy policy picks is measured, with a positive reward
    obs, r, term, _, info = env.step(GreedyPolicy(50, 0)(env))
    assert info["measured"] and r > 0 and info["n_measured"] == 1
    assert info["measurement"]["position"].shape == (3,)
    assert info["measurement"]["rotation"].shape == (3, 3)
    assert obs[14] == 1.0 and env.observation_space.contains(obs)


def test_greedy_episode_lowers_the_validation_error() -> None:
    # Model 4 and the D criterion explicitly: the thresholds below are Model 4's (the
    # environment's defaults moved to the validation criterion of Model 5)
    env = gymnasium.make(
        "H4Calibration-v0",
        budget=24,
        validate_every=4,
        criterion="D",
        model="parallelogram+compliance",
    )
    steps = run_episode(env, GreedyPolicy(100, 1), options={"robot_seed": 2})
    errs = [s["validation_error_mm"] for s in steps if math.isfinite(s["validation_error_mm"])]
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


def test_vector_envs_run_with_fixed_info_types() -> None:
    """Issue 16: gymnasium's vector environments stack each info key; they crashed when one copy
    measured and another did not (None against a dict). Catches an info key whose type or shape
    depends on what happened, and an episode end given as termination instead of truncation."""
    for mode in ("sync", "async"):
        envs = gymnasium.make_vec(
            "H4Calibration-v0", num_envs=2, vectorization_mode=mode, validate_every=10
        )
        try:
            envs.reset(seed=3)
            envs.action_space.seed(3)
            seen_mixed = truncations = 0
            for _ in range(70):
                _, _, term, trunc, info = envs.step(envs.action_space.sample())
                assert not term.any()
                truncations += int(trunc.sum())
                seen_mixed += int(info["measured"][0] != info["measured"][1])
                assert info["measurement"]["position"].shape == (2, 3)
                assert info["validation_error_mm"].dtype == np.float64
            assert truncations == 4  # 30-step episodes (max_episode_steps), two copies
            assert seen_mixed > 0
        finally:
            envs.close()


def test_random_actions_mostly_measure() -> None:
    """Issue 16: a random action used to be refused 9 times in 10 (loop-angle limits, probe
    facing away). Catches a map that leaves the loop angle free, forgets the facing warp of the
    base joint or the height and facing warp of the upper arm (each alone drops the measured
    share below 80%), or that is not a bijection on the feasible configurations."""
    env = H4CalibrationEnv()
    shares = []
    for seed in range(3):
        env.reset(seed=seed)
        a = np.random.default_rng(seed).uniform(-1, 1, (300, 6))
        q = env.q_of_action(a)
        # the oracle: the environment's own refusal on the nominal model and tracker
        reasons = env.refusal(q)
        assert not any("loop-angle" in r or "singularity" in r for r in reasons)
        shares.append(np.mean([r == "" for r in reasons]))
        np.testing.assert_allclose(env.action_of_q(q), a, atol=1e-6)
        assert np.all(q >= env.robot.lower - 1e-12) and np.all(q <= env.robot.upper + 1e-12)
    assert min(shares) >= 0.85, shares
    env.reset(seed=0)
    env.action_space.seed(0)
    steps = [env.step(env.action_space.sample())[4]["measured"] for _ in range(30)]
    assert np.mean(steps) >= 0.8


def test_greedy_policy_beats_random_at_30_measurements() -> None:
    """Issue 16: over 10 seeded robots, the greedy policy's validation error after 30
    measurements is lower than a random policy's on at least 8 and by 10% on the mean. Catches
    expected rewards that do not rank candidates (a sign, a stale information matrix, the
    policy commanding another configuration than the one it scored)."""

    def error_at_30(seed: int, greedy: bool) -> float:
        env = gymnasium.make(
            "H4Calibration-v0", budget=60, max_episode_steps=60, validate_every=30, n_validation=40
        )
        env.reset(seed=seed)
        env.action_space.seed(seed)
        policy = GreedyPolicy(60, seed)
        while True:
            a = policy(env) if greedy else env.action_space.sample()
            _, _, _, trunc, info = env.step(a)
            if info["n_measured"] == 30:
                return float(info["validation_error_mm"])
            assert not trunc, "30 measurements within 60 steps"

    g = np.array([error_at_30(s, True) for s in range(10)])
    r = np.array([error_at_30(s, False) for s in range(10)])
    assert np.all(np.isfinite(g)) and np.all(np.isfinite(r))
    assert np.sum(g < r) >= 8, (g, r)
    assert g.mean() < 0.9 * r.mean(), (g.mean(), r.mean())


def test_validation_fit_starts_from_the_previous_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 16: each validation fit starts from the previous fit. Catches a warm start that is
    not passed to identify (x0, base and tool frames of the previous fit), and one that changes
    the answer: the last error equals a cold fit's on the same measurements."""
    import testbed.env as env_module
    from calib.fit.evaluation import pose_error_stats
    from calib.fit.identify import identify

    calls: list[tuple[dict, object]] = []

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        out = identify(*args, **kwargs)  # raises as identify does; then nothing is recorded
        calls.append((kwargs, out))
        return out

    monkeypatch.setattr(env_module, "identify", spy)
    env = H4CalibrationEnv(budget=14, n_validation=20)
    env.reset(seed=1)
    policy = GreedyPolicy(40, 1)
    for _ in range(14):
        env.step(policy(env))
    assert len(calls) >= 4 and calls[0][0]["x0"] is None
    for (kw, _), (_, prev) in zip(calls[1:], calls[:-1]):
        assert kw["x0"] is prev.x and kw["base_T"] is prev.base_T and kw["tool_T"] is prev.tool_T
    cold = identify(
        env.fit_model,
        np.array(env.q_measured),
        np.array(env.positions),
        np.array(env.rotations),
        sigma_pos=env.sigma_pos,
        sigma_rot=env.sigma_rot,
    )
    V = env.validation_true
    e = pose_error_stats(cold.predict(env.validation_q), V[:, :3, 3], V[:, :3, :3])
    # the same fit up to the solver's step criterion (it stops once the remaining step moves
    # every parameter by less than 0.1 % of its std: warm and cold starts end within that)
    assert env.validation_error_mm == pytest.approx(e["position_mm"]["mean"], rel=1e-3)


def test_observation_joints_and_expected_rewards_mean_what_they_say() -> None:
    """After each measured step, the observation's first n values are the measured joints
    mapped linearly onto [-1, 1] (lower limit -1, upper +1, computed here from the robot's
    limits), and the reward `expected_rewards` announced for the action is the reward the
    step then pays (the score's gain, the module docstring), to rounding. Catches joints
    scaled to [0, 1] and an expected reward that is the new score rather than its gain."""
    env = H4CalibrationEnv(budget=6)
    env.reset(seed=3)
    policy = GreedyPolicy(40, 3)
    lo, hi = env.robot.lower, env.robot.upper
    n = env.n_joints
    seen_negative = False
    for _ in range(4):
        a = policy(env)
        expected = float(env.expected_rewards(a[None])[0])
        score_before = env.score
        obs, r, _, _, info = env.step(a)
        assert info["measured"], info["reason"]
        assert r == pytest.approx(expected, rel=1e-6, abs=1e-9)
        assert r == pytest.approx(info["score"] - score_before, rel=1e-9, abs=1e-12)
        want = 2.0 * (info["q"] - lo) / (hi - lo) - 1.0
        np.testing.assert_allclose(obs[:n], np.clip(want, -1, 1), atol=1e-6)
        seen_negative |= bool((want < -0.05).any())
    assert seen_negative  # some joint in the lower half of its range: [0, 1] would differ

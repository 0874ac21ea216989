"""`H4Calibration-v0`: a gymnasium environment in which an agent chooses where to measure.

One episode is one calibration campaign on a fresh seeded true robot (the MuJoCo testbed with
the `realistic` error preset, gravity and joint compliance) and a laser tracker placed at
random in front of it. Each step the agent commands one configuration; the environment checks
it, solves the statics, and the tracker measures the probe (0.05 mm, 0.01 deg noise).

- Action: Box [-1, 1]^6, mapped linearly to the joint limits (q = lo + (a + 1) / 2 (hi - lo)).
- Observation (float32, fixed size 15 + P for a model of P parameters): the commanded
  configuration in [-1, 1] (6); the last measurement: probe position in the tracker frame
  [m] (3) and rotation vector [rad] (3); budget used, fraction of steps that measured, last
  step measured (3, in [0, 1]); log10 of the eigenvalues (= singular values) of the scaled
  information matrix of the measurements so far, largest first (P; `calib.selection`
  scaling, with its tiny ridge so an empty campaign reads log10(RIDGE)).
- Reward: the gain in the criterion's score (`calib.selection`, log form: D is (1/P) log det)
  of the information matrix; a configuration that is singular (loop angle outside its limits
  or within the singularity margin), invisible (probe not facing the tracker within
  `facing_deg`, or below `min_height`) or whose statics do not converge gives `-penalty` and
  no measurement. Every step counts towards the budget.
- Episode: terminates after `budget` steps.
- info: `q` (commanded, rad), `measured` (bool), `reason` (why not, or ""), `measurement`
  (`{"position": (3,) m, "rotation": (3, 3)}` in the tracker frame, or None), `n_measured`,
  `score` (criterion score, ridge included), `validation_error_mm`: mean position error on
  `n_validation` held-out configurations against the noise-free truth of the model `fit_model`
  fitted on the measurements so far (None while they cannot identify it; computed every
  `validate_every` measurements and at the end), `robot_seed`.

Determinism: `reset(seed=s)` draws the robot seed from the episode's generator, so the same
seed and actions give the same episode; `reset(options={"robot_seed": r})` picks the robot,
tracker and validation set directly (the same robot and tracker as `h4 simulate --seed r`).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from calib.description import Robot, load_robot
from calib.errors import CalibError
from calib.evaluation import pose_error_stats
from calib.identify import identify
from calib.models import make_model
from calib.selection import (
    RIDGE,
    CandidateSet,
    Constraints,
    candidate_set,
    check_criterion,
    facing,
    score_matrix,
)
from calib.transforms import rotvec_from_matrix
from testbed.equilibrium import EquilibriumSolver
from testbed.model import Physics, TrueRobot, build_true_robot, default_tool_T
from testbed.parameters import TestbedError, error_preset
from testbed.tracker import Tracker, place_tracker
from testbed.workspace import sample_configurations

ENV_ID = "H4Calibration-v0"
LOG_EIG_RANGE = (-9.0, 9.0)
POSITION_RANGE = 20.0  # [m] bound of the measured position in the observation


class H4CalibrationEnv(gym.Env[np.ndarray, np.ndarray]):
    """Choose calibration configurations one at a time (module docstring)."""

    metadata = {"render_modes": []}  # noqa: RUF012  (gymnasium declares it so)

    def __init__(
        self,
        budget: int = 30,
        criterion: str = "D",
        model: str = "parallelogram+compliance",
        fit_model: str | None = None,
        penalty: float = 1.0,
        n_validation: int = 60,
        validate_every: int = 1,
        preset: str = "realistic",
        physics: Physics | None = None,
        noise_mm: float = 0.05,
        noise_deg: float = 0.01,
        facing_deg: float = 60.0,
        min_height: float = 0.3,
        robot: Robot | None = None,
        tool_T: np.ndarray | None = None,
    ) -> None:
        if not isinstance(budget, (int, np.integer)) or budget < 1:
            raise CalibError(f"budget must be a positive integer, got {budget!r}")
        if n_validation < 1:
            raise CalibError(f"n_validation must be at least 1, got {n_validation!r}")
        if validate_every < 1:
            raise CalibError(f"validate_every must be at least 1, got {validate_every!r}")
        if not (math.isfinite(penalty) and penalty >= 0):
            raise CalibError(f"penalty must be a number >= 0, got {penalty!r}")
        self.robot = robot or load_robot()
        self.budget = int(budget)
        self.criterion = check_criterion(criterion)
        self.model = make_model(model, self.robot)
        self.fit_model = make_model(fit_model or model, self.robot)
        self.penalty = float(penalty)
        self.n_validation = int(n_validation)
        self.validate_every = int(validate_every)
        self.preset = preset
        self.physics = physics or Physics()
        self.noise_mm, self.noise_deg = float(noise_mm), float(noise_deg)
        self.sigma_pos = max(noise_mm * 1e-3, 1e-6)
        self.sigma_rot = max(math.radians(noise_deg), 1e-6)
        self.facing_deg, self.min_height = float(facing_deg), float(min_height)
        self.tool_T = default_tool_T() if tool_T is None else np.asarray(tool_T, float)
        self.lower, self.upper = self.robot.lower.copy(), self.robot.upper.copy()
        P = len(self.model.parameters)
        self.n_parameters = P
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
        lo = np.concatenate(
            [
                -np.ones(6),
                -POSITION_RANGE * np.ones(3),
                -math.pi * np.ones(3),
                np.zeros(3),
                LOG_EIG_RANGE[0] * np.ones(P),
            ]
        )
        hi = np.concatenate(
            [
                np.ones(6),
                POSITION_RANGE * np.ones(3),
                math.pi * np.ones(3),
                np.ones(3),
                LOG_EIG_RANGE[1] * np.ones(P),
            ]
        )
        self.observation_space = gym.spaces.Box(
            lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32
        )
        self._started = False

    # -- campaign ------------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "robot_seed" in options:
            robot_seed = int(options["robot_seed"])
        else:
            robot_seed = int(self.np_random.integers(0, 2**31 - 1))
        self.robot_seed = robot_seed
        rng_err, rng_tracker, rng_q, rng_noise = np.random.default_rng(robot_seed).spawn(4)
        errors = error_preset(self.robot, self.preset, rng_err)
        self.true: TrueRobot = build_true_robot(self.robot, errors, self.physics, self.tool_T)
        self.tracker: Tracker = place_tracker(
            rng_tracker, noise_mm=self.noise_mm, noise_deg=self.noise_deg
        )
        self._rng_noise = rng_noise
        self._solver = EquilibriumSolver(self.true)
        self.validation_q = sample_configurations(
            self.robot, self.n_validation, rng_q, self.tracker.position, self.tool_T
        )
        eq = EquilibriumSolver(self.true).solve(self.validation_q)
        self.validation_true = self.tracker.base_T @ eq.probe_T
        # the scaling and the validation weight of calib.selection, from the validation set
        self.reference: CandidateSet = candidate_set(
            self.model,
            self.validation_q,
            tool_T=self.tool_T,
            sigma_pos=self.sigma_pos,
            sigma_rot=self.sigma_rot,
        )
        self.constraints = Constraints(
            visible=facing(self.tracker.position, self.facing_deg, self.min_height)
        )
        P = self.n_parameters
        self.M = RIDGE * np.eye(P)
        self.rows = 0
        self.q_measured: list[np.ndarray] = []
        self.positions: list[np.ndarray] = []
        self.rotations: list[np.ndarray] = []
        self.steps = 0
        self.last_q = np.zeros(6)
        self.last_measurement = np.zeros(6)
        self.last_ok = False
        self.validation_error_mm = math.nan
        self.score = self._score(self.M, 0)
        self._started = True
        return self._observation(), self._info(None, "", None)

    @property
    def tracker_position(self) -> np.ndarray:
        """Where the tracker stands, in the robot's base frame [m] (the user knows this)."""
        return self.tracker.position

    def q_of_action(self, action: np.ndarray) -> np.ndarray:
        """Joint values (..., 6) [rad] of actions (..., 6) in [-1, 1] (clipped)."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        return self.lower + 0.5 * (a + 1.0) * (self.upper - self.lower)

    def action_of_q(self, q: np.ndarray) -> np.ndarray:
        """The action (..., 6) that commands joint values q (..., 6) [rad]."""
        a = 2.0 * (np.asarray(q, float) - self.lower) / (self.upper - self.lower) - 1.0
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def refusal(self, q: np.ndarray) -> list[str]:
        """For configurations q (N, 6): why each would be refused ("" if it would not), from the
        nominal kinematics and the tracker position (what the user knows)."""
        q = np.atleast_2d(q)
        loop = Constraints().reasons(self.robot, q)
        closable = ~(loop["loop-angle limits"] | loop["singularity margin"])
        probe = np.tile(np.eye(4), (q.shape[0], 1, 1))
        if closable.any():
            x0 = np.zeros(self.n_parameters)
            probe[closable] = self.model.evaluate(q[closable], x0, tool_T=self.tool_T).poses
        reasons = self.constraints.reasons(self.robot, q, probe)
        reasons["not visible"] &= closable
        out = []
        for i in range(q.shape[0]):
            why = [k for k, v in reasons.items() if v[i]]
            out.append(", ".join(why))
        return out

    def expected_rewards(self, actions: np.ndarray) -> np.ndarray:
        """The reward each action (N, 6) would earn if its statics converge (a one-step look-
        ahead on the information matrix; -penalty where the configuration would be refused)."""
        q = self.q_of_action(np.atleast_2d(actions))
        ok = np.array([r == "" for r in self.refusal(q)])
        out = np.full(q.shape[0], -self.penalty)
        if ok.any():
            B = self.reference.blocks_at(q[ok])
            M = self.M[None] + np.einsum("nrp,nrq->npq", B, B)
            out[ok] = [self._score(m, self.rows + B.shape[1]) - self.score for m in M]
        return out

    def _score(self, M: np.ndarray, rows: int) -> float:
        W = self.reference.validation_weight
        return score_matrix(self.criterion, M, max(rows, 1), W, singular_rtol=0.0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        q = self.q_of_action(np.asarray(action, dtype=float).reshape(6))
        self.steps += 1
        self.last_q = q
        reason = self.refusal(q[None])[0]
        meas: dict[str, Any] | None = None
        if not reason:
            try:
                eq = self._solver.solve(q[None])
            except TestbedError:
                reason = "statics did not converge"
        if reason:
            reward = -self.penalty
            self.last_ok = False
        else:
            m = self.tracker.measure(eq.probe_T, self._rng_noise)
            T = m.poses[0]
            meas = {"position": T[:3, 3].copy(), "rotation": T[:3, :3].copy()}
            self.q_measured.append(q)
            self.positions.append(T[:3, 3])
            self.rotations.append(T[:3, :3])
            B = self.reference.blocks_at(q[None])[0]
            self.M = self.M + B.T @ B
            self.rows += B.shape[0]
            new = self._score(self.M, self.rows)
            reward = new - self.score
            self.score = new
            self.last_ok = True
            self.last_measurement = np.concatenate([T[:3, 3], rotvec_from_matrix(T[:3, :3])])
        terminated = self.steps >= self.budget
        n = len(self.q_measured)
        if meas is not None and (n % self.validate_every == 0 or terminated):
            self.validation_error_mm = self._validation_error()
        elif terminated and n and math.isnan(self.validation_error_mm):
            self.validation_error_mm = self._validation_error()
        return self._observation(), float(reward), terminated, False, self._info(q, reason, meas)

    def _validation_error(self) -> float:
        n = len(self.q_measured)
        if n * 6 < len(self.fit_model.parameters):
            return math.nan
        try:
            cal = identify(
                self.fit_model,
                np.array(self.q_measured),
                np.array(self.positions),
                np.array(self.rotations),
                sigma_pos=self.sigma_pos,
                sigma_rot=self.sigma_rot,
            )
        except CalibError:
            return math.nan
        V = self.validation_true
        stats = pose_error_stats(cal.predict(self.validation_q), V[:, :3, 3], V[:, :3, :3])
        return float(stats["position_mm"]["mean"])

    def _observation(self) -> np.ndarray:
        ev = np.linalg.eigvalsh(self.M)[::-1]
        logev = np.clip(np.log10(np.maximum(ev, 1e-300)), *LOG_EIG_RANGE)
        pos = np.clip(self.last_measurement[:3], -POSITION_RANGE, POSITION_RANGE)
        rv = np.clip(self.last_measurement[3:], -math.pi, math.pi)
        n = len(self.q_measured)
        progress = [
            self.steps / self.budget,
            n / self.steps if self.steps else 0.0,
            1.0 if self.last_ok else 0.0,
        ]
        obs = np.concatenate(
            [self.action_of_q(self.last_q) if self.steps else np.zeros(6), pos, rv, progress, logev]
        )
        return obs.astype(np.float32)

    def _info(
        self, q: np.ndarray | None, reason: str, meas: dict[str, Any] | None
    ) -> dict[str, Any]:
        return {
            "q": None if q is None else q.copy(),
            "measured": meas is not None,
            "reason": reason,
            "measurement": meas,
            "n_measured": len(self.q_measured),
            "score": self.score,
            "validation_error_mm": (
                None if math.isnan(self.validation_error_mm) else self.validation_error_mm
            ),
            "robot_seed": self.robot_seed,
        }


class GreedyPolicy:
    """The one-step greedy policy: each step, draw `n_candidates` configurations from the
    workspace in front of the tracker (`testbed.workspace.sample_configurations`) and take the
    one with the highest expected reward (`H4CalibrationEnv.expected_rewards`)."""

    def __init__(self, n_candidates: int = 300, seed: int = 0) -> None:
        self.n_candidates = n_candidates
        self.rng = np.random.default_rng(seed)

    def __call__(self, env: gym.Env) -> np.ndarray:
        e: H4CalibrationEnv = env.unwrapped  # type: ignore[assignment]
        q = sample_configurations(
            e.robot, self.n_candidates, self.rng, e.tracker_position, e.tool_T
        )
        actions = e.action_of_q(q)
        return actions[int(np.argmax(e.expected_rewards(actions)))]


def run_episode(
    env: gym.Env, policy: Any, seed: int | None = None, options: dict[str, Any] | None = None
) -> list[dict[str, Any]]:
    """Run one episode with policy(env) -> action; returns each step's info and reward."""
    env.reset(seed=seed, options=options)
    out = []
    while True:
        _, reward, terminated, truncated, info = env.step(policy(env))
        out.append({**info, "reward": reward})
        if terminated or truncated:
            return out

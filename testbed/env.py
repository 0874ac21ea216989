"""`H4Calibration-v0`: a gymnasium environment in which an agent chooses where to measure.

One episode is one calibration campaign on a fresh seeded true robot (the MuJoCo testbed with
the `realistic` error preset, gravity and joint compliance) and a laser tracker placed at
random in front of it. Each step the agent commands one configuration; the environment checks
it, solves the statics, and the tracker measures the probe (0.05 mm, 0.01 deg noise).

The robot is any description (`robot=load_robot("abb_irb120")`; default the Smart H4): n below
is its number of joints, and nothing here knows a joint by name or index.

Action: Box [-1, 1]^n, one coordinate per joint, mapped onto the configurations that can be
measured (`testbed.actions.ActionMap`): a loop's angle limits are built into the
parameterisation (the crank's coordinate is the loop angle within its limits), and the
shoulder's (the upper arm's) and the base joint's coordinates are warped so that most of
their range puts the probe above `min_height` and facing the tracker; every configuration
within the limits stays reachable. `q_of_action` / `action_of_q` convert. A random policy
gets a measurement on about 90% of its steps (the H4).

Observation: float32, shape (n + 9 + P,) for n joints and a criterion model of P parameters
(the Smart H4: 6 + 9 + P; the indices below for n = 6):

| index     | meaning                                                           | unit       |
|-----------|-------------------------------------------------------------------|------------|
| 0-(n-1)   | last commanded joint values, normalised linearly to the joint     | 1, [-1, 1] |
|           | limits: 2 (q - lower) / (upper - lower) - 1 (0 before a step)     |            |
| 6-8       | last measurement: probe position, tracker frame (0 before one)    | m, +-20    |
| 9-11      | last measurement: probe rotation vector, tracker frame            | rad, +-pi  |
| 12        | budget used: steps / budget                                       | 1, [0, 1]  |
| 13        | fraction of the steps so far that measured                        | 1, [0, 1]  |
| 14        | the last step measured (1) or was refused (0)                     | 1, {0, 1}  |
| 15-(14+P) | log10 of the eigenvalues of the scaled information matrix of the  | 1, [-9, 9] |
|           | measurements so far, largest first (`calib.design.selection`      | (log10)    |
|           | scaling, its ridge included: an empty campaign reads log10(RIDGE) |            |
|           | = -8)                                                             |            |

Defaults: criterion `validation`, and for both the criterion and the fit the richest model
that applies to the robot (`default_model`): Model 5 (`parallelogram+gravity`) where there is a
loop, else the plain arm's `serial+compliance` (Model 3; a serial gravity model where
`calib.fit.models` has one). The testbed's robot sags under gravity, which Model 5 describes; with
Model 4 its model error (about 0.11 mm on the H4) hides what a choice of configurations gains,
and with `D` the greedy policy chose sets no better than random ones on the validation
error.

Reward: the gain in the criterion's score (`calib.design.selection`, log form: D is (1/P) log det)
of the information matrix; a configuration that is singular (loop angle outside its limits or
within the singularity margin), invisible (probe not facing the tracker within `facing_deg`,
or below `min_height`) or whose statics do not converge gives `-penalty` and no measurement.

Episode: `budget` steps, every one counts; the episode then ends by truncation (a time limit,
not a terminal state). Registered with max_episode_steps=30, the default budget: for a longer
campaign pass both, `gymnasium.make(ENV_ID, budget=50, max_episode_steps=50)`.

info (the same keys and types at every step and at reset, so that gymnasium's vector
environments can stack them, and no NaN, so that equal episodes compare equal): `q` (n,)
commanded [rad] (zeros at reset), `measured` bool, `reason` str (why not measured, or ""),
`measurement` {"position": (3,) [m], "rotation": (3, 3)} in the tracker frame (zeros when not
measured), `n_measured` int, `score` float (criterion score, ridge included),
`validation_error_mm` float: mean position error on `n_validation` held-out configurations
against the noise-free truth of the model `fit_model` fitted on the measurements so far (inf
while they cannot identify it; computed every `validate_every` measurements and at the end,
each fit starting from the previous one), `robot_seed` int.

Determinism: `reset(seed=s)` draws the robot seed from the episode's generator, so the same
seed and actions give the same episode; `reset(options={"robot_seed": r})` picks the robot,
tracker and validation set directly (the same robot and tracker as `h4 simulate --seed r`).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from calib.blas import single_blas_thread
from calib.design.criteria import (
    RIDGE,
    CandidateSet,
    Constraints,
    candidate_set,
    check_criterion,
    facing,
    score_additions,
    score_matrix,
)
from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.fit.evaluation import pose_error_stats
from calib.fit.identify import identify
from calib.fit.models import make_model, models_for
from calib.robot.description import Robot, load_robot
from calib.robot.transforms import rotvec_from_matrix
from testbed.actions import ActionMap
from testbed.double_loop_model import DoubleLoopSolver, DoubleLoopTwin, build_double_loop_twin
from testbed.equilibrium import EquilibriumSolver
from testbed.model import Physics, TrueRobot, default_tool_T, physics_for
from testbed.model_build import build_true_robot
from testbed.parameters import TestbedError, error_preset
from testbed.tracker import Tracker, place_tracker
from testbed.workspace import sample_configurations

ENV_ID = "H4Calibration-v0"
DEFAULT_BUDGET = 30  # also the registered max_episode_steps
LOG_EIG_RANGE = (-9.0, 9.0)
POSITION_RANGE = 20.0  # [m] bound of the measured position in the observation
# The default criterion and fit model: the first of these that applies to the robot
# (not serial+gravity: its 60 parameters need more configurations than an episode's budget).
DEFAULT_MODELS = ("parallelogram+gravity", "serial+compliance")


def default_model(robot: Robot) -> str:
    """The richest model of DEFAULT_MODELS that applies to `robot` (`calib.fit.models.models_for`):
    the loop's gravity model where there is a loop, else the plain arm's."""
    applicable = models_for(robot)
    for name in DEFAULT_MODELS:
        if name in applicable:
            return name
    raise CalibError(
        f"{robot.path}: robot {robot.name}: none of {', '.join(DEFAULT_MODELS)} applies "
        f"(its models: {', '.join(applicable)}); pass model="
    )


class H4CalibrationEnv(gym.Env[np.ndarray, np.ndarray]):
    """Choose calibration configurations one at a time (module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012  (gymnasium declares it so)

    def __init__(
        self,
        budget: int = DEFAULT_BUDGET,
        criterion: str = "validation",
        model: str | None = None,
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
        model = model or default_model(self.robot)
        self.model = make_model(model, self.robot)
        self.fit_model = make_model(fit_model or model, self.robot)
        self.penalty = float(penalty)
        self.n_validation = int(n_validation)
        self.validate_every = int(validate_every)
        self.preset = preset
        self.physics = physics or physics_for(self.robot)
        self.noise_mm, self.noise_deg = float(noise_mm), float(noise_deg)
        self.sigma_pos = max(noise_mm * 1e-3, 1e-6)
        self.sigma_rot = max(math.radians(noise_deg), 1e-6)
        self.facing_deg, self.min_height = float(facing_deg), float(min_height)
        self.tool_T = default_tool_T() if tool_T is None else np.asarray(tool_T, float)
        self.lower, self.upper = self.robot.lower.copy(), self.robot.upper.copy()
        P = len(self.model.parameters)
        self.n_parameters = P
        n = self.n_joints = len(self.robot.joints)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
        lo = np.concatenate(
            [
                -np.ones(n),
                -POSITION_RANGE * np.ones(3),
                -math.pi * np.ones(3),
                np.zeros(3),
                LOG_EIG_RANGE[0] * np.ones(P),
            ]
        )
        hi = np.concatenate(
            [
                np.ones(n),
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

    @single_blas_thread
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
        self.true: TrueRobot | DoubleLoopTwin
        self._solver: EquilibriumSolver | DoubleLoopSolver
        if self.robot.extra_loops:  # its own twin: every loop closed, its statics
            self.true = build_double_loop_twin(self.robot, errors, gravity=True,
                                               tool_T=self.tool_T)  # fmt: skip
            self._solver = DoubleLoopSolver(self.true)
        else:
            self.true = build_true_robot(self.robot, errors, self.physics, self.tool_T)
            self._solver = EquilibriumSolver(self.true)
        self.tracker: Tracker = place_tracker(
            rng_tracker, noise_mm=self.noise_mm, noise_deg=self.noise_deg
        )
        self._rng_noise = rng_noise
        self.validation_q = sample_configurations(
            self.robot, self.n_validation, rng_q, self.tracker.position, self.tool_T
        )
        eq = self._solver.solve(self.validation_q)
        self.validation_true = self.tracker.base_T @ eq.probe_T
        # the scaling and the validation weight of calib.design.selection, from the validation set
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
        self.action_map = ActionMap(
            self.robot,
            self.model,
            self.tool_T,
            self.tracker.position,
            self.facing_deg,
            self.min_height,
        )
        self._fit: Calibration | None = None
        P = self.n_parameters
        self.M = RIDGE * np.eye(P)
        self.rows = 0
        self.q_measured: list[np.ndarray] = []
        self.positions: list[np.ndarray] = []
        self.rotations: list[np.ndarray] = []
        self.steps = 0
        self.last_q = np.zeros(self.n_joints)
        self.last_measurement = np.zeros(6)
        self.last_ok = False
        self.validation_error_mm = math.inf
        self.score = self._score(self.M, 0)
        self._started = True
        return self._observation(), self._info(np.zeros(self.n_joints), "", None)

    @property
    def tracker_position(self) -> np.ndarray:
        """Where the tracker stands, in the robot's base frame [m] (the user knows this)."""
        return self.tracker.position

    def q_of_action(self, action: np.ndarray) -> np.ndarray:
        """Joint values (n,) or (N, n) [rad] of actions (n,) or (N, n) in [-1, 1] (clipped),
        through this episode's `action_map` (module docstring)."""
        self._need_reset()
        a = np.asarray(action, dtype=float)
        q = self.action_map.q_of_action(a.reshape(-1, self.n_joints))
        return q.reshape(a.shape)

    def action_of_q(self, q: np.ndarray) -> np.ndarray:
        """The actions (n,) or (N, n), float32, that command joint values q [rad] (the nearest
        reachable configuration's where q is beyond the joint or loop-angle limits)."""
        self._need_reset()
        qa = np.asarray(q, dtype=float)
        a = self.action_map.action_of_q(qa.reshape(-1, self.n_joints))
        return a.reshape(qa.shape).astype(np.float32)

    def _need_reset(self) -> None:
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")

    @single_blas_thread
    def refusal(self, q: np.ndarray) -> list[str]:
        """For configurations q (N, n): why each would be refused ("" if it would not), from the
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

    @single_blas_thread
    def expected_rewards(self, actions: np.ndarray) -> np.ndarray:
        """The reward each action (N, n) would earn if its statics converge (a one-step look-
        ahead on the information matrix; -penalty where the configuration would be refused)."""
        return self.expected_rewards_at(self.q_of_action(np.atleast_2d(actions)))

    @single_blas_thread
    def expected_rewards_at(self, q: np.ndarray) -> np.ndarray:
        """`expected_rewards` of configurations q (N, n) [rad] commanded directly."""
        self._need_reset()
        q = np.atleast_2d(np.asarray(q, dtype=float))
        ok = np.array([r == "" for r in self.refusal(q)])
        out = np.full(q.shape[0], -self.penalty)
        if ok.any():
            B = self.reference.blocks_at(q[ok])
            W = self.reference.validation_weight
            out[ok] = score_additions(self.criterion, self.M, self.rows, W, B) - self.score
        return out

    def _score(self, M: np.ndarray, rows: int) -> float:
        W = self.reference.validation_weight
        return score_matrix(self.criterion, M, max(rows, 1), W, singular_rtol=0.0)

    @single_blas_thread
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._need_reset()
        a = np.asarray(action, dtype=float)
        if a.size != self.n_joints:
            raise CalibError(
                f"{ENV_ID}: robot {self.robot.name}: expected an action of {self.n_joints} "
                f"values (one per joint), got shape {a.shape}"
            )
        q = self.q_of_action(a.reshape(self.n_joints))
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
        truncated = self.steps >= self.budget
        n = len(self.q_measured)
        if meas is not None and (n % self.validate_every == 0 or truncated):
            self.validation_error_mm = self._validation_error()
        elif truncated and n and math.isinf(self.validation_error_mm):
            self.validation_error_mm = self._validation_error()
        return self._observation(), float(reward), False, truncated, self._info(q, reason, meas)

    def _validation_error(self) -> float:
        """Fit `fit_model` on the measurements so far, starting from the previous fit when
        there is one (its parameters, base and tool frames), and return its mean validation
        position error [mm]; inf when the measurements cannot identify the model."""
        n = len(self.q_measured)
        if n * 6 < len(self.fit_model.parameters):
            return math.inf
        cal = None
        if self._fit is not None:
            try:
                cal = self._identify(self._fit)
            except CalibError:
                cal = None
        if cal is None:
            try:
                cal = self._identify(None)
            except CalibError:
                return math.inf
        self._fit = cal
        V = self.validation_true
        stats = pose_error_stats(cal.predict(self.validation_q), V[:, :3, 3], V[:, :3, :3])
        return float(stats["position_mm"]["mean"])

    def _identify(self, start: Calibration | None) -> Calibration:
        """fit_model on the measurements so far, from `start`'s parameters and frames."""
        return identify(
            self.fit_model,
            np.array(self.q_measured),
            np.array(self.positions),
            np.array(self.rotations),
            sigma_pos=self.sigma_pos,
            sigma_rot=self.sigma_rot,
            x0=None if start is None else start.x,
            base_T=None if start is None else start.base_T,
            # a level flange (a [[loops]] robot) needs the probe offset given (docs/palletizers.md)
            tool_T=(self.tool_T if self.robot.extra_loops else None) if start is None
            else start.tool_T,
        )  # fmt: skip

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
        q_norm = 2.0 * (self.last_q - self.lower) / (self.upper - self.lower) - 1.0
        obs = np.concatenate(
            [
                np.clip(q_norm, -1.0, 1.0) if self.steps else np.zeros(self.n_joints),
                pos,
                rv,
                progress,
                logev,
            ]
        )
        return obs.astype(np.float32)

    def _info(self, q: np.ndarray, reason: str, meas: dict[str, Any] | None) -> dict[str, Any]:
        """The step's info, with the same keys and types whatever happened (module docstring)."""
        measured = meas is not None
        if meas is None:
            meas = {"position": np.zeros(3), "rotation": np.zeros((3, 3))}
        return {
            "q": np.array(q, dtype=float),
            "measured": measured,
            "reason": str(reason),
            "measurement": meas,
            "n_measured": len(self.q_measured),
            "score": float(self.score),
            "validation_error_mm": float(self.validation_error_mm),
            "robot_seed": int(self.robot_seed),
        }


class GreedyPolicy:
    """The one-step greedy policy: each step, draw `n_candidates` configurations from the
    workspace in front of the tracker (`testbed.workspace.sample_configurations`) and take the
    one with the highest expected reward (`H4CalibrationEnv.expected_rewards`)."""

    def __init__(self, n_candidates: int = 300, seed: int = 0) -> None:
        self.n_candidates = n_candidates
        self.rng = np.random.default_rng(seed)

    @single_blas_thread
    def __call__(self, env: gym.Env) -> np.ndarray:
        e = env.unwrapped
        assert isinstance(e, H4CalibrationEnv)
        q = sample_configurations(
            e.robot, self.n_candidates, self.rng, e.tracker_position, e.tool_T
        )
        return e.action_of_q(q[int(np.argmax(e.expected_rewards_at(q)))])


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

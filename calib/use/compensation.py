"""Compensation: the joint commands that a calibrated model says reach desired probe poses.

Inverse kinematics on the model's exact forward kinematics: the passive angles from the exact
four-bar closure at every step, the compliance (or gravity) deflections of the joints
included, so the solution is exact to the model to far below a micrometre. The joint Jacobian
is the model's own joint-angle columns (the `theta_*` parameter columns of
`calib.robot.kinematics.evaluate`, which already pass through the closure) times d(joint
angle)/d(command): 1 plus the derivative of the deflection, by central differences.

`solve_joints`: Levenberg-Marquardt on the pose residuals, all targets at once (no Python loop
per target in the steps), in named stages (`_Solve.start`, `_evaluate_stage`,
`_progress_stage`, `_lm_stage`, `_conclude`); a target whose error stops dropping is
"stalled" (nothing proven). Where no exact solution lies near the nominal one (at or near a
singular configuration: the joint Jacobian's smallest singular value s below WRIST_BAND,
whichever joints make it, nothing here names a joint) the solve is damped: it minimises the
orientation residual plus mu(s) times the squared distance from the nominal solution, then
the position is polished exact. So the position is reached exactly everywhere the arm is not
singular, the orientation exactly where the wrist is well conditioned, and near a singular
wrist as closely as staying near the nominal solution allows, with the residual reported
(`Compensation.orientation_limited`).

`compensate` first solves the nominal model (the same structure and base/tool frames at zero
error: what the uncalibrated controller commands, the "nominal solution"), then the
calibrated model from one start after another (`_multi_start_stage`): the nominal solution
(`_near_solve`: compensation moves the joints by milliradians, so it converges in a few
steps and keeps the nominal configuration), the given joints, the previous program point,
then nearby configurations of a seeded pool on other branches (`_pool_starts`). A nominal
solve that fails does not skip the target. Without a nominal program the nominal solve
starts from the configurations of the seeded pool whose poses are nearest the target, then
from home with the waist turned to it; an ordered program (`program=True`, only when asked)
continues from each point's solution to the next, and its calibrated solve is damped
throughout so that it stays as smooth as the nominal program through a singular
configuration. A position-only target keeps the probe orientation of the nominal solution.

Targets that cannot be solved are named and skipped (`_failure_reason`): out of reach only
where shown (beyond the reach sphere, `reach_radius`; or every start stalled at the same
distance), else "not solved: stalled at X mm from the target" or the refusal: at or near the
parallelogram singularity, at a singular configuration of the arm (the position Jacobian's
condition number), outside the joint or loop-angle limits. docs/compensation.md has more.

`with_payload` turns a calibration of the gravity-aware models (Model 5, and Model 4 as far as
its cosine terms express it) into the parameters for another payload.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from calib.blas import one_blas_thread
from calib.errors import CalibError, SingularConfigurationError
from calib.fit.identify import Calibration, pose_residuals
from calib.fit.models import Model
from calib.fit.plausibility import representatives
from calib.robot.gravity import GravityModel, gravity_model, parameters_from_bodies
from calib.robot.kinematics import Evaluation, evaluate, joint_deflections
from calib.robot.sampling import random_configurations

POSITION_TOL = 1e-10  # [m]  Newton stops below this and ORIENTATION_TOL
ORIENTATION_TOL = 1e-10  # [rad]
STEP_TOL = 1e-11  # [rad]  ... or when the step is below this (a damped orientation settled)
MAX_CONDITION = 1e7  # position Jacobian (3 x n_joints, m/rad): beyond this, singular
NEAR_SINGULAR = 300.0  # an out-of-reach pose with a worse condition number is said to be near one
MAX_STEP = 0.3  # [rad]  largest joint move of one Newton step
LM_RETRIES = 12  # damping increases per iteration before a target's step is given up
LM_LAMBDA = 1e-6  # the starting damping (relative to the diagonal of J^T J) ...
LM_LAMBDA_MIN, LM_LAMBDA_MAX = 1e-12, 1e12  # ... and its range
LM_SHRINK = 1.0 / 3.0  # the most a good step (gain ratio near 1) divides it by (Nielsen)
LM_GROW = 5.0  # a rejected step multiplies it by LM_GROW nu, nu doubling (Nielsen: nu)
POSITION_WEIGHT = 1e3  # damped solve: 1 um of position weighs as 1 mrad of orientation
WRIST_BAND = 1e-2  # the joint Jacobian's smallest singular value below which it is damped
POLISH_ITERATIONS = 4
POLISH_FROM = 1e-4  # [m]  a damped solve this near the position is polished
STALL_ITERATIONS = 8  # a target whose error has not dropped by 10% in this many iterations stops
STALL_GAIN = 0.9  # (a slow descent along a valley near a singular wrist still goes on)
PROGRAM_DAMPING = 0.1  # sqrt(mu) at a singular configuration: damped solve, and programs
MAX_CORRECTION = 0.5  # [rad]  an exact solution further from the nominal one is not taken


@dataclass(frozen=True)
class JointSolution:
    """Inverse kinematics of N target poses.

    q: (N, n_joints) joints [rad] (the start for poses that failed); ok: (N,) solved;
    position_error [m] and orientation_error [rad]: (N,) what the model leaves at q (nan where
    it could not be evaluated); iterations: (N,); reasons: why each failed pose failed ("" if
    ok); orientation_limited: (N,) solved with an orientation residual above ORIENTATION_TOL
    (at or near a singular wrist: as close as the wrist allows near the anchor); stalled:
    (N,) not solved because the error stopped dropping (a local minimum or a slow descent:
    nothing proven), rather than refused (limits, singular, out of the reach sphere);
    beyond_reach: (N,) the target lies beyond the model's reach sphere (out of reach, shown).
    """

    q: np.ndarray
    ok: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    iterations: np.ndarray
    reasons: tuple[str, ...]
    orientation_limited: np.ndarray
    stalled: np.ndarray
    beyond_reach: np.ndarray


@dataclass(frozen=True)
class Compensation:
    """Compensated joints for N targets: the calibrated solution `q`, the nominal one it started
    from `q_nominal` (both (N, n_joints) [rad]), `ok` (N,) and the reason for each skipped
    target (labelled as given), the calibrated model's residual at q (orientation nan for a
    position-only solve), and `orientation_limited` (N,): solved, the position exactly, the
    orientation only as closely as the wrist allows (its residual in orientation_error);
    `start` (N,): the start the calibrated solve succeeded from ("the nominal solution", "the
    given joints", "the previous program point", "a configuration of the pool"; "" where
    none did); `nominal_ok` (N,): the nominal model reaches the target (elsewhere q_nominal
    is the given joints, or the nominal search's best)."""

    q: np.ndarray
    q_nominal: np.ndarray
    ok: np.ndarray
    reasons: tuple[str, ...]
    position_error: np.ndarray
    orientation_error: np.ndarray
    iterations: np.ndarray
    orientation_limited: np.ndarray
    start: tuple[str, ...] = ()
    nominal_ok: np.ndarray | None = None
    # +residual: (N,) targets whose solution is too far from every calibration configuration
    # for the learned correction (reduced there; `zeroed`: none at all)
    outside: np.ndarray | None = None
    zeroed: np.ndarray | None = None

    @property
    def skipped(self) -> list[tuple[int, str]]:
        return [(i, r) for i, r in enumerate(self.reasons) if r]

    @property
    def corrections(self) -> np.ndarray:
        """(N, n_joints) q - q_nominal [rad], wrapped to (-pi, pi]."""
        return wrap_angle(self.q - self.q_nominal)


def joint_jacobian(
    model: Model,
    q: np.ndarray,
    x: np.ndarray,
    base_T: np.ndarray,
    tool_T: np.ndarray,
    h: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """Probe poses (N, 4, 4) and d pose / d q (N, 6, n_joints) [rows: rotation; position]."""
    s = model.structure
    links = [cl for cl in s.all_links() if cl.source == "actuated"]
    names = tuple(s.keys[cl.name]["theta"] for cl in links)
    ev = _eval(model, q, x, base_T, tool_T, names)
    assert ev.jacobian is not None
    C = np.array([cl.coeffs for cl in links], dtype=float)  # (L, J)
    dC = np.broadcast_to(C, (q.shape[0],) + C.shape).copy()  # (N, L, J)
    errors = model.errors(x)
    if s.compliance or s.gravity is not None:
        for j in range(q.shape[1]):
            qp, qm = q.copy(), q.copy()
            qp[:, j] += h
            qm[:, j] -= h
            dp, dm = joint_deflections(s, qp, errors), joint_deflections(s, qm, errors)
            for li, cl in enumerate(links):
                if cl.name in dp:
                    dC[:, li, j] += (dp[cl.name] - dm[cl.name]) / (2 * h)
    return ev.poses, np.einsum("nrl,nlj->nrj", ev.jacobian, dC)


def _eval(
    model: Model,
    q: np.ndarray,
    x: np.ndarray,
    base_T: np.ndarray,
    tool_T: np.ndarray,
    jacobian: tuple[str, ...] | None = None,
) -> Evaluation:
    """evaluate() of the model's structure at parameter values x (in model order)."""
    return evaluate(
        model.structure, q, model.errors(x), base_T=base_T, tool_T=tool_T, jacobian=jacobian
    )


def _loop_ok(model: Model, q: np.ndarray) -> np.ndarray:
    """(N,) False where the commanded loop angle is within the singularity margin (+1 deg)."""
    robot = model.robot
    p = robot.loop
    iu = robot.joint_index(robot.link(p.upper_arm).variable or "")
    ic = robot.joint_index(robot.link(p.crank).variable or "")
    gamma = q[:, iu] - q[:, ic]
    return np.abs(np.sin(gamma)) > math.sin(p.singularity_margin + math.radians(1.0))


def _evaluate_rows(
    model: Model, q: np.ndarray, x: np.ndarray, base_T: np.ndarray, tool_T: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """joint_jacobian at the rows that can be evaluated: poses, J, and which rows (N,) bool;
    a row the closure refuses is left out (and the others evaluated)."""
    good = _loop_ok(model, q) if model.structure.closure is not None else np.ones(len(q), bool)
    while True:
        idx = np.flatnonzero(good)
        if idx.size == 0:
            return np.empty((0, 4, 4)), np.empty((0, 6, q.shape[1])), good
        try:
            poses, J = joint_jacobian(model, q[idx], x, base_T, tool_T)
            return poses, J, good
        except SingularConfigurationError as exc:
            m = re.match(r"pose (\d+)", str(exc))
            if m is None:  # pragma: no cover - every closure error names its pose
                raise
            good[idx[int(m.group(1))]] = False


def solve_joints(
    model: Model,
    x: npt.ArrayLike,
    targets: npt.ArrayLike,
    q0: npt.ArrayLike,
    *,
    base_T: np.ndarray | None = None,
    tool_T: np.ndarray | None = None,
    has_orientation: npt.ArrayLike | None = None,
    anchor: npt.ArrayLike | None = None,
    damping: float = 0.0,
    max_iterations: int = 50,
    check_limits: bool = True,
    within_limits: bool = False,
) -> JointSolution:
    """Joints at which `model` with parameters x puts the probe at `targets` (N, 4, 4), in the
    measurement frame, starting from q0 (N, n_joints) [rad]. has_orientation (N,): rows whose
    orientation is a target (default all); the others solve the position only (the least
    joint motion, so the solution stays near q0).

    Levenberg-Marquardt, all targets at once, on the residuals [orientation (rad x 1 m);
    position (m)], in named stages: `_Solve.start` (the problem, and targets beyond the
    model's reach sphere refused: out of reach, shown), then per iteration `_evaluate_stage`
    (poses and Jacobians; a configuration the loop closure refuses is named),
    `_progress_stage` (converged, or stalled: the merit has not dropped by STALL_GAIN in
    STALL_ITERATIONS iterations) and `_lm_stage` (a damped step per target, the damping
    adapted by the gain ratio), then `_polish_position` (damped solves) and `_conclude`
    (reasons, the singular and limit refusals).

    With damping > 0 (anchor (N, n_joints) then given) the position rows are weighted by
    POSITION_WEIGHT and the objective adds mu |q - anchor|^2 (wrapped), mu from the Jacobian
    at q0 (`_mu`, fixed for the solve: zero where the Jacobian is well conditioned, up to
    damping^2 at a singular configuration), then a few least-norm Newton steps on the position
    alone: the position exact wherever the arm is not singular, the orientation exact wherever
    the Jacobian's smallest singular value is above WRIST_BAND and, nearer a singular
    configuration, as close as staying near the anchor allows. The Jacobian's singular values
    decide, so no joint is named. A target stops when converged (both errors below
    POSITION_TOL / ORIENTATION_TOL, or, damped, its step below STEP_TOL) or stalled; a stalled
    target is reported as "stalled at X mm from the target", not as out of reach (a local
    minimum proves nothing: `compensate` tries other starts). within_limits: every step is
    brought inside the joint limits (a search from a seed)."""
    st = _Solve.start(model, x, targets, q0, base_T, tool_T, has_orientation, anchor, damping,
                      within_limits)  # fmt: skip
    for it in range(max_iterations + 1):
        idx, r, J = _evaluate_stage(st)
        if idx.size == 0:
            break
        keep = _progress_stage(st, idx, r, J, it)
        if it == max_iterations or not keep.any():
            break
        _lm_stage(st, idx[keep], r[keep], J[keep], first=it == 0)
    if st.damped:  # a damped minimum, settled or slow: its position exact
        near = np.flatnonzero(st.pos_err < POLISH_FROM)
        _polish_position(model, st.x, st.base_T, st.tool_T, st.T, st.q, near, st.pos_err,
                         st.rot_err, st.has_rot)  # fmt: skip
        st.done[near] = st.pos_err[near] < POSITION_TOL
    return _conclude(st, check_limits)


@dataclass
class _Solve:
    """One `solve_joints` call: the problem (model, x, targets T, frames, which rows have an
    orientation, the anchor, the residual weights w) and the iterates, updated in place by the
    stages: q, reasons, active / done / stalled rows, errors, the Jacobian's condition number,
    the LM damping lam and its growth nu, the progress mark (best, best_at), the last step."""

    model: Model
    x: np.ndarray
    T: np.ndarray
    base_T: np.ndarray
    tool_T: np.ndarray
    has_rot: np.ndarray
    ref: np.ndarray
    damping: float
    within_limits: bool
    w: np.ndarray
    q: np.ndarray
    reasons: list[str]
    active: np.ndarray
    done: np.ndarray
    stalled: np.ndarray
    iterations: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    cond: np.ndarray
    lam: np.ndarray
    nu: np.ndarray
    best: np.ndarray
    best_at: np.ndarray
    last_step: np.ndarray
    mu_of: np.ndarray
    beyond: np.ndarray

    @property
    def damped(self) -> bool:
        return self.damping > 0.0

    @classmethod
    def start(
        cls, model: Model, x: npt.ArrayLike, targets: npt.ArrayLike, q0: npt.ArrayLike,
        base_T: np.ndarray | None, tool_T: np.ndarray | None,
        has_orientation: npt.ArrayLike | None, anchor: npt.ArrayLike | None, damping: float,
        within_limits: bool,
    ) -> _Solve:  # fmt: skip
        """The problem and the first iterate; rows beyond the reach sphere are refused."""
        q = np.array(q0, dtype=float, copy=True)
        n = q.shape[0]
        base = np.eye(4) if base_T is None else np.asarray(base_T, float)
        tool = np.eye(4) if tool_T is None else np.asarray(tool_T, float)
        has_rot = np.ones(n, bool) if has_orientation is None else np.asarray(has_orientation, bool)
        ref = q.copy() if anchor is None else np.asarray(anchor, dtype=float)
        pw = POSITION_WEIGHT if damping > 0.0 else 1.0
        w = np.concatenate([np.where(has_rot, 1.0, 0.0)[:, None] * np.ones((n, 3)),
                            np.full((n, 3), pw)], axis=1)  # fmt: skip
        st = cls(
            model, np.asarray(x, dtype=float), np.asarray(targets, dtype=float), base, tool,
            has_rot, ref, damping, within_limits, w, q, [""] * n, np.ones(n, bool),
            np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, int), np.full(n, np.nan),
            np.full(n, np.nan), np.full(n, np.nan), np.full(n, LM_LAMBDA), np.full(n, 2.0),
            np.full(n, np.inf), np.zeros(n, int), np.full(n, np.inf), np.zeros(n),
            np.zeros(n, bool),
        )  # fmt: skip
        _refuse_beyond_reach(st)
        return st

    def residual(self, rows: np.ndarray, poses: np.ndarray) -> np.ndarray:
        return pose_residuals(poses, self.T[rows, :3, 3], self.T[rows, :3, :3]) * self.w[rows]

    def merit(self, rows: np.ndarray, r: np.ndarray, q: np.ndarray, mu: np.ndarray) -> np.ndarray:
        off = wrap_angle(q - self.ref[rows])
        return np.sum(r**2, axis=1) + mu * np.sum(off**2, axis=1)


def reach_radius(
    model: Model, x: npt.ArrayLike, base_T: np.ndarray, tool_T: np.ndarray
) -> tuple[np.ndarray, float]:
    """The model's reach sphere in the measurement frame: its centre (3,) [m] (the base frame's
    origin) and a radius [m] no probe position can exceed: the sum of the distances between
    consecutive frames of the chain and from the last to the probe. Each is fixed by the
    link's parameters (a revolute joint turns a frame about its own origin's axis, a
    deflection only changes angles), so the bound holds at every joint value; it is
    evaluated at home and checked at a second configuration."""
    x = np.asarray(x, dtype=float)
    robot = model.robot
    home = np.array(robot.home, dtype=float)
    q = np.vstack([home, 0.5 * (np.asarray(robot.lower) + np.asarray(robot.upper))])
    ev = _eval(model, q, x, base_T, tool_T)
    names = ["0"] + [cl.name for cl in model.structure.chain]
    origins = np.stack([ev.frames[k][:, :3, 3] for k in names] + [ev.poses[:, :3, 3]], axis=1)
    lengths = np.linalg.norm(np.diff(origins, axis=1), axis=2)  # (2, L)
    return origins[0, 0], float(np.max(np.sum(lengths, axis=1)))


_REACH_CACHE: dict[tuple[int, bytes], tuple[Model, np.ndarray, float]] = {}


def _cached_reach(model: Model, x: np.ndarray, base_T: np.ndarray, tool_T: np.ndarray
                  ) -> tuple[np.ndarray, float]:  # fmt: skip
    """reach_radius, kept for the last few (model, x, frames): every solve of a compensation
    asks it of the same ones."""
    key = (id(model), x.tobytes() + base_T.tobytes() + tool_T.tobytes())
    hit = _REACH_CACHE.get(key)
    if hit is None or hit[0] is not model:
        if len(_REACH_CACHE) > 16:
            _REACH_CACHE.clear()
        hit = (model, *reach_radius(model, x, base_T, tool_T))
        _REACH_CACHE[key] = hit
    return hit[1], hit[2]


def _refuse_beyond_reach(st: _Solve) -> None:
    """Rows whose target position lies beyond the reach sphere: out of reach, shown."""
    centre, radius = _cached_reach(st.model, st.x, st.base_T, st.tool_T)
    dist = np.linalg.norm(st.T[:, :3, 3] - centre, axis=1)
    for i in np.flatnonzero(dist > radius * (1 + 1e-9)):
        st.reasons[i] = (
            f"out of reach: {dist[i] * 1e3:.1f} mm from the base, beyond the model's reach "
            f"sphere of {radius * 1e3:.1f} mm"
        )
        st.active[i] = False
        st.beyond[i] = True
        st.pos_err[i] = dist[i] - radius


def _evaluate_stage(st: _Solve) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses and Jacobians of the active rows: (rows, weighted residuals, J); a row the loop
    closure refuses is named and stops. The errors and condition numbers are updated."""
    idx = np.flatnonzero(st.active)
    if idx.size == 0:
        return idx, np.empty((0, 6)), np.empty((0, 6, st.q.shape[1]))
    poses, J, good = _evaluate_rows(st.model, st.q[idx], st.x, st.base_T, st.tool_T)
    for i in idx[~good]:
        st.reasons[i] = "at or too near the parallelogram singularity (the loop folds flat)"
        st.active[i] = False
    idx = idx[good]
    r = st.residual(idx, poses)
    st.pos_err[idx] = np.linalg.norm(r[:, 3:], axis=1) / st.w[idx, 3]
    st.rot_err[idx] = np.linalg.norm(r[:, :3], axis=1)
    st.cond[idx] = _condition(J)
    return idx, r, J


def _progress_stage(
    st: _Solve, idx: np.ndarray, r: np.ndarray, J: np.ndarray, it: int
) -> np.ndarray:
    """Which of the rows idx go on: not converged and not stalled (the others stop)."""
    pos, rot, last = st.pos_err[idx], st.rot_err[idx], st.last_step[idx]
    progress = pos + np.minimum(rot, last)
    conv = (pos < POSITION_TOL) & ((rot < ORIENTATION_TOL) | (st.damped & (last < STEP_TOL)))
    if st.damped:  # the damped minimum: its step settles, the position is polished after
        conv |= last < STEP_TOL
    improved = progress < STALL_GAIN * st.best[idx]
    st.best_at[idx[improved]] = it
    st.best[idx[improved]] = progress[improved]
    # stalled: no progress for STALL_ITERATIONS, or no step at all was accepted in the last
    # iteration (LM_RETRIES damping increases: a local minimum of the merit)
    stalled = ~conv & ((it - st.best_at[idx] >= STALL_ITERATIONS) | (last == 0.0))
    st.done[idx[conv]] = True
    st.stalled[idx[stalled]] = True
    st.active[idx[conv | stalled]] = False
    return ~(conv | stalled)


def _lm_stage(st: _Solve, idx: np.ndarray, r: np.ndarray, J: np.ndarray, first: bool) -> None:
    """One Levenberg-Marquardt step for each row idx, in place: (H + lam D) dq = g with D the
    diagonal of H (Marquardt's scaling), the step capped at MAX_STEP, accepted where the
    merit drops; lam follows the gain ratio rho of the actual to the predicted drop
    (Nielsen: lam x max(1/3, 1 - (2 rho - 1)^3) on success, x nu, nu doubling, on failure),
    retried up to LM_RETRIES times within the iteration."""
    nj = st.q.shape[1]
    eye = np.eye(nj)
    st.iterations[idx] += 1
    Jw = J * st.w[idx, :, None]
    if first and st.damped:  # the weight from the start (the anchor): one objective
        st.mu_of[idx] = _mu(J, st.has_rot[idx], st.damping)
    mu = st.mu_of[idx]
    off = wrap_angle(st.q[idx] - st.ref[idx])
    H = np.einsum("nri,nrj->nij", Jw, Jw) + mu[:, None, None] * eye
    g = np.einsum("nri,nr->ni", Jw, r) - mu[:, None] * off
    cost = st.merit(idx, r, st.q[idx], mu)
    diag = np.einsum("nii->ni", H) + 1e-12
    pending = np.arange(idx.size)
    step = np.zeros(idx.size)
    lo, hi = st.model.robot.lower, st.model.robot.upper
    for _ in range(LM_RETRIES):
        rows = idx[pending]
        lam = st.lam[rows]
        A = H[pending] + (lam[:, None] * diag[pending])[:, :, None] * eye
        dq = np.linalg.solve(A, g[pending][..., None])[..., 0]
        size = np.max(np.abs(dq), axis=1)
        scale = 1.0 / np.maximum(1.0, size / MAX_STEP)
        dq *= scale[:, None]
        # the drop the linear model predicts for the (capped) step: 2 dq.g - dq.H dq
        predicted = 2.0 * np.einsum("ni,ni->n", dq, g[pending]) - np.einsum(
            "ni,nij,nj->n", dq, H[pending], dq
        )
        trial = st.q[rows] + dq
        if st.within_limits:
            trial = np.clip(_wrap_into_limits(st.model, trial), lo, hi)
        tp, _, tg = _evaluate_rows_poses(st.model, trial, st.x, st.base_T, st.tool_T)
        new = np.full(rows.size, np.inf)
        if tp.shape[0]:
            new[tg] = st.merit(rows[tg], st.residual(rows[tg], tp), trial[tg], mu[pending][tg])
        drop = cost[pending] - new
        better = new <= cost[pending] * (1 + 1e-12) + 1e-30
        rho = np.where(predicted > 0, drop / np.maximum(predicted, 1e-300), 0.0)
        acc = rows[better]
        st.q[acc] = trial[better]
        step[pending[better]] = size[better] * scale[better]
        shrink = np.maximum(LM_SHRINK, 1.0 - (2.0 * np.clip(rho[better], 0.0, 1.0) - 1.0) ** 3)
        st.lam[acc] = np.maximum(st.lam[acc] * shrink, LM_LAMBDA_MIN)
        st.nu[acc] = 2.0
        bad = rows[~better]
        st.lam[bad] = np.minimum(st.lam[bad] * LM_GROW * st.nu[bad], LM_LAMBDA_MAX)
        st.nu[bad] *= 2.0
        pending = pending[~better]
        if pending.size == 0:
            break
    st.last_step[idx] = step  # 0 where no step was accepted: the minimum (or stuck)


def _conclude(st: _Solve, check_limits: bool) -> JointSolution:
    """The solution: each row that did not converge named (stalled, with its distance), the
    converged ones refused at a singular configuration or outside the limits."""
    reasons, pos_err, rot_err, cond = st.reasons, st.pos_err, st.rot_err, st.cond
    ok = st.done & (pos_err < POSITION_TOL)
    stalled = ~ok & (np.array(reasons) == "")
    for i in np.flatnonzero(stalled):
        reasons[i] = (
            f"stalled at {pos_err[i] * 1e3:.4g} mm"
            + (f", {math.degrees(rot_err[i]):.4g} deg" if st.has_rot[i] else "")
            + " from the target"
            + (
                f" (near a singular configuration: position Jacobian condition number "
                f"{cond[i]:.3g})"
                if cond[i] > NEAR_SINGULAR
                else ""
            )
        )
    for i in np.flatnonzero(ok):
        if cond[i] > MAX_CONDITION:
            reasons[i] = (
                f"at a singular configuration (position Jacobian condition number {cond[i]:.2g})"
            )
            ok[i] = False
    q = st.q
    if check_limits:
        q = _wrap_into_limits(st.model, q)
        for i in np.flatnonzero(ok):
            why = _outside_limits(st.model, q[i])
            if why:
                reasons[i] = why
                ok[i] = False
    limited = ok & st.has_rot & (rot_err >= ORIENTATION_TOL)
    return JointSolution(
        q, ok, pos_err, rot_err, st.iterations, tuple(reasons), limited, stalled,
        st.beyond.copy(),
    )  # fmt: skip


def _mu(J: np.ndarray, has_rot: np.ndarray, damping: float) -> np.ndarray:
    """(N,) weight of the distance from the anchor: damping^2 (1 - s / WRIST_BAND)^2 where the
    smallest singular value s of the joint Jacobian (N, 6, n) (rotation rows x 1 m) is below
    WRIST_BAND, else 0 (position-only rows: 0). A scalar of the whole Jacobian, so it knows
    no joint: whatever joints make a configuration singular, it is damped there."""
    s = np.linalg.svd(J, compute_uv=False)[:, -1]
    return np.where(has_rot, damping**2 * np.maximum(0.0, 1.0 - s / WRIST_BAND) ** 2, 0.0)


def _polish_position(
    model: Model, x: np.ndarray, base_T: np.ndarray, tool_T: np.ndarray, T: np.ndarray,
    q: np.ndarray, idx: np.ndarray, pos_err: np.ndarray, rot_err: np.ndarray,
    has_rot: np.ndarray,
) -> None:  # fmt: skip
    """Least-norm Newton steps on the position alone at the rows idx, in place: the damped
    minimum leaves the position micrometres off, these reach it (the orientation moves by as
    little)."""
    for _ in range(POLISH_ITERATIONS):
        if idx.size == 0:
            return
        poses, J, good = _evaluate_rows(model, q[idx], x, base_T, tool_T)
        idx = idx[good]  # poses and J are of the good rows only
        r = pose_residuals(poses, T[idx, :3, 3], T[idx, :3, :3])
        pos_err[idx] = np.linalg.norm(r[:, 3:], axis=1)
        rot_err[idx] = np.where(has_rot[idx], np.linalg.norm(r[:, :3], axis=1), 0.0)
        far = pos_err[idx] >= POSITION_TOL * 1e-2
        idx, J, r = idx[far], J[far], r[far]
        if idx.size:
            q[idx] += np.einsum("nij,nj->ni", np.linalg.pinv(J[:, 3:, :]), r[:, 3:])


def _condition(J: np.ndarray, has_rot: np.ndarray | None = None) -> np.ndarray:
    """(N,) condition number of the joint Jacobian (N, 6, n_joints): of its position rows, or
    with has_rot (N,) of all six rows where it is true (rotation rows x 1 m)."""
    rows = np.zeros(J.shape[0], bool) if has_rot is None else np.asarray(has_rot, bool)
    out = np.empty(J.shape[0])
    for mask, sel in ((rows, slice(None)), (~rows, slice(3, 6))):
        if np.any(mask):
            s = np.linalg.svd(J[mask][:, sel, :], compute_uv=False)
            out[mask] = s[:, 0] / np.maximum(s[:, -1], 1e-300)
    return out


def _evaluate_rows_poses(
    model: Model, q: np.ndarray, x: np.ndarray, base_T: np.ndarray, tool_T: np.ndarray
) -> tuple[np.ndarray, None, np.ndarray]:
    """Poses at the rows that can be evaluated and which rows (N,) bool (no Jacobian)."""
    good = _loop_ok(model, q) if model.structure.closure is not None else np.ones(len(q), bool)
    while True:
        idx = np.flatnonzero(good)
        if idx.size == 0:
            return np.empty((0, 4, 4)), None, good
        try:
            return _eval(model, q[idx], x, base_T, tool_T).poses, None, good
        except SingularConfigurationError as exc:
            m = re.match(r"pose (\d+)", str(exc))
            if m is None:  # pragma: no cover
                raise
            good[idx[int(m.group(1))]] = False


def _wrap_into_limits(model: Model, q: np.ndarray) -> np.ndarray:
    """Revolute joints moved by whole turns where that brings them inside their limits: the
    joint rule every command uses (calib.fit.plausibility.representatives)."""
    return representatives(model.robot, q)[0]


def _outside_limits(model: Model, q: np.ndarray) -> str:
    robot = model.robot
    for j, name in enumerate(robot.joints):
        lo, hi = robot.limits[j]
        if not lo - 1e-9 <= q[j] <= hi + 1e-9:
            return (
                f"outside the joint limits: {name} = {math.degrees(q[j]):.3f} deg "
                f"(limits {math.degrees(lo):g} to {math.degrees(hi):g})"
            )
    p = robot.parallelogram
    if p is None:  # a plain serial arm has no loop angle
        return ""
    iu = robot.joint_index(robot.link(p.upper_arm).variable or "")
    ic = robot.joint_index(robot.link(p.crank).variable or "")
    gamma = q[iu] - q[ic]
    glo, ghi = robot.gamma_limits
    if not glo - 1e-9 <= gamma <= ghi + 1e-9:
        return (
            f"outside the loop-angle limits: q_upper - q_crank = {math.degrees(gamma):.3f} deg "
            f"(limits {math.degrees(glo):g} to {math.degrees(ghi):g})"
        )
    return ""


RANDOM_SEEDS = 12  # workspace seeds tried for targets the home seed does not solve
POOL_SIZE = 4096  # configurations the workspace seeds are chosen from (nearest first)
POOL_SEED = 0
POOL_STARTS = 6  # pool configurations a target the other starts miss is tried from
POOL_ITERATIONS = 15  # a pool start converges in fewer (its pose is near the target's) or not
SAME_DISTANCE = 1e-3  # relative: starts that all stall this close together show out of reach
PROGRAM_BLOCK = 8  # a joint-free program: points solved at once from the last solution
PROGRAM_JUMP = 0.5  # [rad]  a larger move between neighbours is not taken as continuation


def seed_joints(model: Model, targets: np.ndarray, base_T: np.ndarray) -> np.ndarray:
    """Start joints (N, n_joints) when no nominal program is given: the robot's home with the
    waist turned towards the target (the target position in the robot base frame)."""
    robot = model.robot
    home = np.array(robot.home, dtype=float)
    inv = np.linalg.inv(base_T)
    p = targets[:, :3, 3] @ inv[:3, :3].T + inv[:3, 3]
    q = np.tile(home, (targets.shape[0], 1))
    i1 = robot.joint_index(robot.joints[0])
    q[:, i1] = np.arctan2(p[:, 1], p[:, 0])
    return q


def wrap_angle(a: npt.ArrayLike) -> np.ndarray:
    """Angles [rad] wrapped to (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def largest_jump(q: np.ndarray, ok: np.ndarray) -> float:
    """Largest joint move [rad] between consecutive solved points (wrapped to (-pi, pi]); 0 for
    fewer than two. A gap (unsolved points) joins the points either side of it."""
    k = np.flatnonzero(ok)
    if k.size < 2:
        return 0.0
    return float(np.max(np.abs(wrap_angle(np.diff(q[k], axis=0)))))


def program_gaps(ok: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of each run of unsolved points that has solved points on both
    sides: a configuration the program cannot pass through."""
    k = np.flatnonzero(ok)
    if k.size < 2:
        return []
    return [(int(a + 1), int(b - 1)) for a, b in itertools.pairwise(k.tolist()) if b - a > 1]


def compensate(
    calibration: Calibration,
    targets: npt.ArrayLike,
    q_start: npt.ArrayLike | None = None,
    *,
    has_orientation: npt.ArrayLike | None = None,
    labels: list[str] | None = None,
    max_iterations: int = 50,
    program: bool = False,
    position_only: bool = False,
) -> Compensation:
    """Compensated joints for target probe poses (N, 4, 4) in the measurement frame.

    q_start (N, n_joints) [rad]: the nominal program's joints, the seed of the nominal solve
    (default: `_seeded_nominal`, the nearest configurations of a seeded pool, then
    `seed_joints`). has_orientation (N,): targets that carry an orientation (default all); a
    position-only target keeps the orientation of the nominal solution (without q_start: the
    seed's, moved as little as the position needs). labels: how reasons name each target
    (default "target i").

    program: the targets are an ordered sequence; without q_start each point's nominal solve
    starts from the previous point's solution (`_program_nominal`), so the configuration
    carries along and the wrist does not flip between neighbours; and the calibrated solve is
    damped near singular configurations throughout (PROGRAM_DAMPING), so that the compensated
    program stays as smooth as the nominal one through them. The calibrated solve starts from
    the nominal solution and keeps its configuration (shoulder, elbow, wrist).

    position_only: solve the positions only (for a calibration without orientation data).
    A calibration that left orientation parameters at nominal (`Calibration.dropped`) refuses
    orientation targets unless position_only is given: its orientations are not calibrated.
    """
    with one_blas_thread():  # thin batched products: threads gain nothing, spin on a busy host
        return _compensate(
            calibration, targets, q_start, has_orientation, labels, max_iterations, program,
            position_only,
        )  # fmt: skip


def _compensate(
    cal: Calibration,
    targets: npt.ArrayLike,
    q_start: npt.ArrayLike | None,
    has_orientation: npt.ArrayLike | None,
    labels: list[str] | None,
    max_iterations: int,
    program: bool,
    position_only: bool,
) -> Compensation:
    """The stages: the inputs checked, the nominal solution (`_nominal_stage`), the targets
    of the calibrated solve (`_calibrated_targets`), the multi-start calibrated solve
    (`_multi_start_stage`) and the reasons of what is left (`_failure_reason`)."""
    T = np.asarray(targets, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise CalibError(f"targets must have shape (N, 4, 4), got {T.shape}")
    n = T.shape[0]
    model = cal.model
    nj = len(model.robot.joints)
    has_rot = np.ones(n, bool) if has_orientation is None else np.asarray(has_orientation, bool)
    name = (lambda i: labels[i]) if labels is not None else (lambda i: f"target {i}")
    _check_orientation_calibrated(cal, has_rot, position_only, name)
    q0 = None if q_start is None else np.asarray(q_start, dtype=float)
    if q0 is not None and q0.shape != (n, nj):
        raise CalibError(f"q_start must have shape ({n}, {nj}), got {q0.shape}")
    nominal = _nominal_stage(cal, T, q0, has_rot, program, max_iterations)
    Tc = _calibrated_targets(cal, T, nominal.q, has_rot)
    sol, start, attempts = _multi_start_stage(
        cal, Tc, nominal, q0, not position_only, program, max_iterations
    )
    outside = zeroed = None
    if cal.correction is not None and cal.correction.active:
        sol, outside, zeroed = _corrected_solve(
            cal, Tc, sol, not position_only, program, max_iterations
        )
    reasons = tuple(
        "" if sol.ok[i] else f"{name(i)}: {_failure_reason(attempts[i])}" for i in range(n)
    )
    q_nominal = nominal.q.copy()
    if q0 is not None:  # where the nominal model does not reach the target: the given joints
        q_nominal[~nominal.ok] = q0[~nominal.ok]
    rot = np.full(n, np.nan) if position_only else sol.orientation_error
    limited = sol.orientation_limited & has_rot & (not position_only)
    return Compensation(
        sol.q, q_nominal, sol.ok, reasons, sol.position_error, rot, sol.iterations, limited,
        start, nominal.ok.copy(), outside, zeroed,
    )  # fmt: skip


CORRECTION_ROUNDS = 3  # re-solves with the targets moved by the correction at the solution


def _corrected_solve(
    cal: Calibration,
    T: np.ndarray,
    sol: JointSolution,
    orientation: bool,
    program: bool,
    max_iterations: int,
) -> tuple[JointSolution, np.ndarray, np.ndarray]:
    """The calibrated solve with the residual correction: the corrected model puts the probe
    at exp(dtheta) R, p + dp, so the model alone must reach the target moved back by the
    correction at the solution; the correction changes little with the joints, so a few
    re-solves near the solution found without it settle it (each replaces that solution,
    solved or not). Also which targets are outside the correction's support (reduced there)
    and where it is zero."""
    from calib.fit.residual import apply

    assert cal.correction is not None
    rows = np.flatnonzero(sol.ok)
    has_rot = np.full(rows.size, orientation)
    for _ in range(CORRECTION_ROUNDS if rows.size else 0):
        moved = apply(T[rows], -cal.correction.predict(sol.q[rows]).f)  # first order
        s = _near_solve(cal.model, cal.x, cal, moved, sol.q[rows], has_rot, program, max_iterations)
        sol = _merge(sol, s, rows, force=np.ones(rows.size, dtype=bool))
    p = cal.correction.predict(sol.q)
    return sol, p.outside, p.zeroed


def _nominal_stage(
    cal: Calibration, T: np.ndarray, q0: np.ndarray | None, has_rot: np.ndarray, program: bool,
    max_iterations: int,
) -> JointSolution:  # fmt: skip
    """The nominal model's solution (what the uncalibrated controller commands): near the given
    joints (`_near_solve`), or searched (`_program_nominal`, `_seeded_nominal`). Where it
    fails the calibrated solve still starts from the given joints and the other starts."""
    model = cal.model
    zero = np.zeros(len(cal.x))
    if q0 is not None:
        return _near_solve(model, zero, cal, T, q0, has_rot, False, max_iterations)
    if program:
        return _program_nominal(model, zero, cal, T, has_rot, max_iterations)
    return _seeded_nominal(model, zero, cal, T, has_rot, max_iterations)


def _calibrated_targets(
    cal: Calibration, T: np.ndarray, q_nominal: np.ndarray, has_rot: np.ndarray
) -> np.ndarray:
    """The targets of the calibrated solve: position-only targets keep the orientation of the
    nominal solution (its best iterate where it did not converge)."""
    Tc = T.copy()
    k = np.flatnonzero(~has_rot)
    if k.size:
        zero = np.zeros(len(cal.x))
        q = q_nominal[k]
        good = _loop_ok(cal.model, q) if cal.model.structure.closure is not None else None
        if good is not None:
            k, q = k[good], q[good]
        if k.size:
            Tc[k, :3, :3] = _eval(cal.model, q, zero, cal.base_T, cal.tool_T).poses[:, :3, :3]
    return Tc


@dataclass(frozen=True)
class _Attempt:
    """One start's outcome for one target: where it started from, why it failed, whether it
    stalled (rather than being refused), beyond the reach sphere, and what it left."""

    start: str
    reason: str
    stalled: bool
    beyond_reach: bool
    position_error: float
    orientation_error: float


def _multi_start_stage(
    cal: Calibration, T: np.ndarray, nominal: JointSolution, q0: np.ndarray | None,
    orientation: bool, program: bool, max_iterations: int,
) -> tuple[JointSolution, tuple[str, ...], list[list[_Attempt]]]:  # fmt: skip
    """The calibrated model's joints for targets T, from one start after another until each
    target is solved: the nominal solution (near it, `_near_solve`), the given joints, the
    previous program point's solution (a program), then the POOL configurations whose poses
    are nearest the target (the other inverse-kinematics branches: other shoulder, elbow and
    wrist configurations), inside the joint limits. Returns the solution, which start solved
    each target ("" where none did), and each target's failed attempts."""
    n = T.shape[0]
    m = cal.model
    has_rot = np.full(n, orientation)
    every = np.arange(n)
    sol = _near_solve(m, cal.x, cal, T, nominal.q, has_rot, program, max_iterations)
    start = ["the nominal solution" if ok else "" for ok in sol.ok]
    attempts: list[list[_Attempt]] = [[] for _ in range(n)]
    _record(attempts, every, sol, "the nominal solution")

    def open_rows() -> np.ndarray:
        return np.flatnonzero(~sol.ok & ~_beyond(attempts))

    def run(label: str, rows: np.ndarray, q: np.ndarray, near: bool) -> None:
        nonlocal sol
        if rows.size == 0:
            return
        if near:
            s = _near_solve(m, cal.x, cal, T[rows], q, has_rot[rows], program, max_iterations)
        else:
            s = solve_joints(m, cal.x, T[rows], q, base_T=cal.base_T, tool_T=cal.tool_T,
                             has_orientation=has_rot[rows], max_iterations=max_iterations,
                             within_limits=True)  # fmt: skip
        _record(attempts, rows, s, label)
        sol = _merge(sol, s, rows)
        for k, i in enumerate(rows):
            if s.ok[k]:
                start[i] = label

    if q0 is not None:
        rows = open_rows()
        rows = rows[np.max(np.abs(wrap_angle(q0[rows] - nominal.q[rows])), axis=1) > 1e-9]
        run("the given joints", rows, q0[rows], True)
    if program:
        rows = open_rows()
        rows = rows[(rows > 0) & sol.ok[np.maximum(rows - 1, 0)]]
        run("the previous program point", rows, sol.q[rows - 1], True)
    rows = open_rows()
    if rows.size:
        sol = _pool_starts(cal, T, has_rot, rows, sol, start, attempts, max_iterations)
    return sol, tuple(start), attempts


def _pool_starts(
    cal: Calibration, T: np.ndarray, has_rot: np.ndarray, rows: np.ndarray, sol: JointSolution,
    start: list[str], attempts: list[list[_Attempt]], max_iterations: int,
) -> JointSolution:  # fmt: skip
    """The rows' solves from the pool configurations whose poses are nearest their targets,
    other branches only (a configuration within MAX_CORRECTION of the failed solution on
    every joint would end where it did), up to POOL_STARTS each, all in one batch; the
    nearest start that solves a row is kept, in `start` too; the failures in `attempts`."""
    m = cal.model
    pool_q, order = _nearest_in_pool(m, cal.x, cal, T[rows], has_rot[rows])
    near = np.max(np.abs(wrap_angle(pool_q[order] - sol.q[rows][:, None, :])), axis=2)
    other = near > MAX_CORRECTION
    keep = other & (np.cumsum(other, axis=1) <= POOL_STARTS)
    j, k = np.nonzero(keep)  # row-major: each row's starts nearest first
    if j.size == 0:
        return sol
    rep = rows[j]
    s = solve_joints(m, cal.x, T[rep], pool_q[order[j, k]], base_T=cal.base_T,
                     tool_T=cal.tool_T, has_orientation=has_rot[rep],
                     max_iterations=min(max_iterations, POOL_ITERATIONS),
                     within_limits=True)  # fmt: skip
    label = "a configuration of the pool"
    first = {}
    for t in range(j.size):
        if s.ok[t] and int(j[t]) not in first:
            first[int(j[t])] = t
    for r in range(rows.size):
        if r not in first:
            mine = np.flatnonzero(j == r)
            _record(attempts, rows[j[mine]], _take(s, mine), label)
    if not first:
        return sol
    picked = np.array(sorted(first))
    sol = _merge(sol, _take(s, np.array([first[r] for r in picked])), rows[picked])
    for r in picked:
        start[rows[r]] = label
    return sol


def _take(s: JointSolution, rows: np.ndarray | slice) -> JointSolution:
    """The rows of a solution."""
    return JointSolution(
        s.q[rows], s.ok[rows], s.position_error[rows], s.orientation_error[rows],
        s.iterations[rows], tuple(np.array(s.reasons, dtype=object)[rows]),
        s.orientation_limited[rows], s.stalled[rows], s.beyond_reach[rows],
    )  # fmt: skip


def _record(attempts: list[list[_Attempt]], rows: np.ndarray, s: JointSolution, label: str) -> None:
    for k, i in enumerate(rows):
        if not s.ok[k]:
            attempts[i].append(
                _Attempt(label, s.reasons[k], bool(s.stalled[k]), bool(s.beyond_reach[k]),
                         float(s.position_error[k]), float(s.orientation_error[k]))
            )  # fmt: skip


def _beyond(attempts: list[list[_Attempt]]) -> np.ndarray:
    return np.array([any(a.beyond_reach for a in att) for att in attempts], dtype=bool)


def _failure_reason(attempts: list[_Attempt]) -> str:
    """Why a target is not solved, from its failed attempts: out of reach only where shown
    (beyond the reach sphere; or every start, two or more, stalled at the same distance,
    within SAME_DISTANCE), otherwise the first start's reason ("not solved: stalled at X mm
    from the target, from the nominal solution" or a refusal), with how the others ended."""
    beyond = [a for a in attempts if a.beyond_reach]
    if beyond:
        return beyond[0].reason
    first = attempts[0]
    others = attempts[1:]
    pos = np.array([a.position_error for a in attempts])
    rot = np.nan_to_num(np.array([a.orientation_error for a in attempts]))
    same = (
        len(attempts) >= 2
        and all(a.stalled for a in attempts)
        and bool(
            np.ptp(pos) <= SAME_DISTANCE * np.max(pos) + 1e-9
            and np.ptp(rot) <= SAME_DISTANCE * np.max(rot) + 1e-9
        )
    )
    starts = ", ".join(dict.fromkeys(a.start for a in attempts))
    if same:
        deg = f", {math.degrees(rot.min()):.4g} deg" if rot.max() > 0 else ""
        return (
            f"out of reach: every one of {len(attempts)} starts ({starts}) stalls at "
            f"{pos.min() * 1e3:.4g} mm{deg} from the target"
        )
    head = f"not solved: {first.reason}" if first.stalled else first.reason
    head += f" (from {first.start}"
    if not others:
        return head + ")"
    stalls = [a.position_error for a in others if a.stalled]
    tail = f"; {len(others)} other starts did not solve it either"
    if stalls:
        tail += f", the closest stalling at {min(stalls) * 1e3:.4g} mm"
    return head + tail + ")"


def _near_solve(
    m: Model, x: np.ndarray, cal: Calibration, T: np.ndarray, q_anchor: np.ndarray,
    has_rot: np.ndarray, program: bool, max_iterations: int,
) -> JointSolution:  # fmt: skip
    """The model's joints (parameters x, cal's frames) for targets T near q_anchor, anchored
    to it. A point list: first exactly (no damping), kept where that converges with the
    orientation reached and no joint further than MAX_CORRECTION from the anchor; the others
    (near a singular wrist, where the exact solution is far or does not exist nearby) and a
    whole program: with the orientation damped by PROGRAM_DAMPING, which keeps the solution
    near the anchor and continuous along a path, the position exact and the orientation
    residual reported."""
    n = T.shape[0]

    def solve(rows: np.ndarray, damping: float) -> JointSolution:
        return solve_joints(
            m, x, T[rows], q_anchor[rows], base_T=cal.base_T, tool_T=cal.tool_T,
            has_orientation=has_rot[rows], anchor=q_anchor[rows], damping=damping,
            max_iterations=max_iterations,
        )  # fmt: skip

    every = np.arange(n)
    if program:
        return solve(every, PROGRAM_DAMPING)
    sol = solve(every, 0.0)
    far = np.max(np.abs(wrap_angle(sol.q - q_anchor)), axis=1) > MAX_CORRECTION
    again = np.flatnonzero((~sol.ok & ~sol.beyond_reach) | sol.orientation_limited | far)
    if again.size == 0:
        return sol
    damped = solve(again, PROGRAM_DAMPING)
    return _merge(sol, damped, again, force=far[again])


def _check_orientation_calibrated(
    cal: Calibration, has_rot: np.ndarray, position_only: bool, name: Callable[[int], str]
) -> None:
    """CalibError when a calibration that left parameters at nominal for want of orientation
    data (`dropped`) is asked for an orientation target without position_only."""
    if not cal.dropped or position_only or not np.any(has_rot):
        return
    i = int(np.flatnonzero(has_rot)[0])
    left = ", ".join(n for n, _ in cal.dropped)
    raise CalibError(
        f"{name(i)}: an orientation target, but the calibration is position-only ({left} left "
        "at nominal, its orientations are not calibrated): give position-only targets or "
        "solve the positions only (--position-only)"
    )


def _seeded_nominal(
    model: Model, zero: np.ndarray, cal: Calibration, T: np.ndarray, has_rot: np.ndarray,
    max_iterations: int,
) -> JointSolution:  # fmt: skip
    """The nominal solution of targets without joints, searched inside the joint limits from
    the RANDOM_SEEDS configurations of a seeded pool whose poses are nearest the target
    (`_nearest_in_pool`), nearest first, then from `seed_joints`; the first solution kept."""
    nj = len(model.robot.joints)
    pool_q, order = _nearest_in_pool(model, zero, cal, T, has_rot)
    seeds = [pool_q[order[:, k]] for k in range(order.shape[1])]
    seeds.append(seed_joints(model, T, cal.base_T))
    nominal = solve_joints(
        model, zero, T, seeds[0], base_T=cal.base_T, tool_T=cal.tool_T,
        has_orientation=has_rot, max_iterations=max_iterations, within_limits=True,
    )  # fmt: skip
    for q1 in seeds[1:]:
        rows = np.flatnonzero(~nominal.ok)
        if rows.size == 0:
            break
        retry = solve_joints(
            model, zero, T[rows], q1[rows].reshape(-1, nj), base_T=cal.base_T,
            tool_T=cal.tool_T, has_orientation=has_rot[rows], max_iterations=max_iterations,
            within_limits=True,
        )  # fmt: skip
        nominal = _merge(nominal, retry, rows)
    return nominal


def _nearest_in_pool(
    model: Model, zero: np.ndarray, cal: Calibration, T: np.ndarray, has_rot: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A seeded pool of POOL_SIZE configurations inside the limits (POOL_SEED: the same
    targets give the same joints) and, per target, the indices (N, RANDOM_SEEDS) of the pool
    configurations whose nominal probe poses are nearest it (squared: position [m^2] plus
    3 - trace(R_target^T R), about the rotation angle [rad^2] x 1 m^2; the position alone for
    position-only targets)."""
    pool_q = random_configurations(model.robot, POOL_SIZE, np.random.default_rng(POOL_SEED))
    ok = _loop_ok(model, pool_q) if model.structure.closure is not None else None
    if ok is not None:
        pool_q = pool_q[ok]
    P = _eval(model, pool_q, zero, cal.base_T, cal.tool_T).poses
    a, b = T[:, :3, 3], P[:, :3, 3]  # squared distances by one product (N x M)
    dist = np.sum(a**2, axis=1)[:, None] + np.sum(b**2, axis=1)[None, :] - 2.0 * (a @ b.T)
    rot = np.flatnonzero(has_rot)  # |R_t - R_p|_F^2 / 2 = 3 - trace(R_t^T R_p) ~ angle^2
    dist[rot] += 3.0 - T[rot, :3, :3].reshape(-1, 9) @ P[:, :3, :3].reshape(-1, 9).T
    k = min(RANDOM_SEEDS, pool_q.shape[0])
    order = np.argpartition(dist, k - 1, axis=1)[:, :k]
    near = np.take_along_axis(dist, order, axis=1)
    order = np.take_along_axis(order, np.argsort(near, axis=1), axis=1)
    return pool_q, order


def _program_nominal(
    model: Model, zero: np.ndarray, cal: Calibration, T: np.ndarray, has_rot: np.ndarray,
    max_iterations: int,
) -> JointSolution:  # fmt: skip
    """The nominal solution of an ordered program without joints, by continuation: the first
    point (and the first after a gap) as `_seeded_nominal`, then blocks of PROGRAM_BLOCK
    points at once, each started from the last accepted solution; a block is accepted up to
    its first point that fails or moves more than PROGRAM_JUMP from its neighbour."""
    n = T.shape[0]
    nj = len(model.robot.joints)
    q = np.zeros((n, nj))
    ok = np.zeros(n, bool)
    pe, oe = np.full(n, np.nan), np.full(n, np.nan)
    its = np.zeros(n, int)
    stalled = np.zeros(n, bool)
    beyond = np.zeros(n, bool)
    reasons = [""] * n
    prev: np.ndarray | None = None
    i = 0
    while i < n:
        if prev is None:
            first = _seeded_nominal(model, zero, cal, T[i : i + 1], has_rot[i : i + 1],
                                    max_iterations)  # fmt: skip
            _put(first, 0, i, q, ok, pe, oe, its, stalled, beyond, reasons)
            prev = first.q[0] if first.ok[0] else None
            i += 1
            continue
        stop = min(n, i + PROGRAM_BLOCK)
        block = solve_joints(
            model, zero, T[i:stop], np.tile(prev, (stop - i, 1)), base_T=cal.base_T,
            tool_T=cal.tool_T, has_orientation=has_rot[i:stop], max_iterations=max_iterations,
        )  # fmt: skip
        chain = np.vstack([prev, block.q])
        jumps = np.max(np.abs(wrap_angle(np.diff(chain, axis=0))), axis=1)
        good = block.ok & (jumps <= PROGRAM_JUMP)
        take = int(np.argmin(good)) if not good.all() else good.size
        for k in range(take):
            _put(block, k, i + k, q, ok, pe, oe, its, stalled, beyond, reasons)
        if take:
            prev = block.q[take - 1]
            i += take
            continue
        # the next point does not continue from the last: the block's points on their own
        alone = _seeded_nominal(model, zero, cal, T[i:stop], has_rot[i:stop], max_iterations)
        if block.ok[0] and not alone.ok[0]:
            alone = _merge(alone, block, np.array([0]))  # the jump, since nothing else solves
        _put(alone, 0, i, q, ok, pe, oe, its, stalled, beyond, reasons)
        if alone.ok[0]:
            prev = alone.q[0]
            i += 1
            continue
        # a stretch nothing reaches: named, and the program goes on after it
        k = 1
        while k < stop - i and not alone.ok[k] and not block.ok[k]:
            _put(alone, k, i + k, q, ok, pe, oe, its, stalled, beyond, reasons)
            k += 1
        i += k
    return JointSolution(q, ok, pe, oe, its, tuple(reasons), np.zeros(n, bool), stalled, beyond)


def _put(
    s: JointSolution, k: int, i: int, q: np.ndarray, ok: np.ndarray, pe: np.ndarray,
    oe: np.ndarray, its: np.ndarray, stalled: np.ndarray, beyond: np.ndarray,
    reasons: list[str],
) -> None:  # fmt: skip
    """Row k of s into row i of the arrays."""
    beyond[i] = s.beyond_reach[k]
    q[i], ok[i], pe[i], oe[i], its[i], stalled[i] = (
        s.q[k],
        s.ok[k],
        s.position_error[k],
        s.orientation_error[k],
        s.iterations[k],
        s.stalled[k],
    )
    reasons[i] = s.reasons[k]


def _merge(
    a: JointSolution, b: JointSolution, idx: np.ndarray, force: np.ndarray | None = None
) -> JointSolution:
    """a with the rows idx replaced by b's where b solved them (and where force (len(idx),)
    says so, solved or not: with b's reason)."""
    q, ok = a.q.copy(), a.ok.copy()
    pe, oe, it = a.position_error.copy(), a.orientation_error.copy(), a.iterations.copy()
    lim, stalled, beyond = a.orientation_limited.copy(), a.stalled.copy(), a.beyond_reach.copy()
    reasons = list(a.reasons)
    for k, i in enumerate(idx):
        if b.ok[k] or (force is not None and force[k]):
            q[i], ok[i], pe[i], oe[i] = b.q[k], b.ok[k], b.position_error[k], b.orientation_error[k]
            it[i], lim[i], stalled[i] = b.iterations[k], b.orientation_limited[k], b.stalled[k]
            beyond[i] = b.beyond_reach[k]
            reasons[i] = b.reasons[k]
    return JointSolution(q, ok, pe, oe, it, tuple(reasons), lim, stalled, beyond)


@dataclass(frozen=True)
class Payload:
    """A payload at the probe: mass [kg] and centre of mass (3,) [m] in the probe frame."""

    mass_kg: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def to_dict(self) -> dict[str, object]:
        """PARAMS.json's `payload`: {"mass_kg", "com_m"} (the centre in the probe frame)."""
        return {"mass_kg": self.mass_kg, "com_m": list(self.com)}


def recorded_payload(calibration: Calibration, where: str = "PARAMS.json") -> Payload | None:
    """The payload a calibration records its robot carried while measured (PARAMS.json's
    `payload`), or None where it does not say (files older than the key: unknown, not zero)."""
    entry = calibration.extra.get("payload")
    if entry is None:
        return None
    ok = isinstance(entry, dict) and _finite(entry.get("mass_kg")) and entry["mass_kg"] >= 0
    com = entry.get("com_m", [0.0, 0.0, 0.0]) if isinstance(entry, dict) else None
    if not (ok and isinstance(com, list) and len(com) == 3 and all(map(_finite, com))):
        raise CalibError(
            f'{where}: payload must be {{"mass_kg": M >= 0, "com_m": [x, y, z]}}, got {entry!r}'
        )
    return Payload(float(entry["mass_kg"]), (float(com[0]), float(com[1]), float(com[2])))


def _finite(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


PAYLOAD_FIT_POSES = 400  # configurations Model 4's gains are fitted over (`with_payload`)


def payload_joints(model: Model) -> tuple[str, ...]:
    """The joint links whose stiffness a payload change of `model` needs (the gravity model's
    joints), in name order. CalibError for a model without gravity-aware joint deflections."""
    s = model.structure
    serial = isinstance(s.gravity, GravityModel) and s.gravity.kind == "serial"
    if not serial and (s.closure is None or (s.gravity is None and not s.compliance)):
        raise CalibError(
            f"model {model.name}: no gravity-aware joint deflections, so no payload to change "
            "(a payload needs parallelogram+compliance (4), parallelogram+gravity (5) or "
            "serial+gravity (6))"
        )
    gm = s.gravity if isinstance(s.gravity, GravityModel) else gravity_model(model.robot)
    if serial:  # every joint gravity turns (not a vertical joint 1)
        return tuple(sorted(gm.joints))
    return tuple(sorted({c.joint for c in gm.columns}))


def with_payload(
    calibration: Calibration,
    payload: Payload,
    calibrated_with: Payload,
    stiffness: Mapping[str, float],
) -> tuple[Calibration, float]:
    """The calibration's parameters for a robot carrying `payload` instead of the payload it
    carried during calibration (`calibrated_with`), and the part of the change the model
    cannot express (RMS over the workspace [rad], 0 for Model 5).

    The payload rides on the last body frame of the gravity model (`calib.robot.gravity`: the
    flange), at tool_T @ com; its change of mass and first moment changes the candidate
    columns by g (dm, d mu) / k_j (stiffness: joint link -> [Nm/rad], for the loop's two
    joints; serial+gravity: every joint gravity turns, `payload_joints`). Model 5 and
    serial+gravity (gravity structures) take them through `GravityModel.reduce` exactly;
    Model 4 (the paper's cosine terms) gets the least-squares fit of its gains and of the
    joints' constant offsets to the deflection change over seeded configurations ("where it
    applies": the rest is returned). Other models have no gravity deflection: CalibError."""
    cal = calibration
    model = cal.model
    robot = model.robot
    s = model.structure
    for p, what in ((payload, "payload"), (calibrated_with, "calibration payload")):
        if not (math.isfinite(p.mass_kg) and p.mass_kg >= 0 and all(map(math.isfinite, p.com))):
            raise CalibError(f"{what}: mass {p.mass_kg!r} kg at {p.com!r} m is not a payload")
    joints = payload_joints(model)
    gm = s.gravity if isinstance(s.gravity, GravityModel) else gravity_model(robot)
    missing = [j for j in joints if not (stiffness.get(j, 0.0) > 0)]
    if missing:
        raise CalibError(
            f"a payload change needs the stiffness of joint link {missing[0]!r} [Nm/rad] "
            f"(links {', '.join(joints)})"
        )
    frame = gm.frames[-1]
    R, t = cal.tool_T[:3, :3], cal.tool_T[:3, 3]
    bodies = {
        frame: [
            (payload.mass_kg, R @ np.asarray(payload.com) + t),
            (-calibrated_with.mass_kg, R @ np.asarray(calibrated_with.com) + t),
        ]
    }
    # a joint gravity does not turn (a plain arm's vertical joint 1) has no terms to change
    k = {c.joint: stiffness.get(c.joint, 0.0) or 1.0 for c in gm.columns}
    values = parameters_from_bodies(gm, bodies, k)
    if s.gravity is not None:
        delta, left = gm.reduce(values), 0.0
    else:
        delta, left = _compliance_fit(model, gm, values)
    index = {n: i for i, n in enumerate(model.parameters)}
    x = cal.x.copy()
    for name, v in delta.items():
        if name in index:
            x[index[name]] += v
        elif abs(v) > 1e-12:  # a constant deflection the model cannot take: say how much
            left = max(left, abs(v))
    return replace(cal, x=x), left


def _compliance_fit(
    model: Model, gm: GravityModel, values: Mapping[str, float]
) -> tuple[dict[str, float], float]:
    """Model 4's gain and theta offset changes that best match the gravity model's deflection
    change `values` (candidate columns) over PAYLOAD_FIT_POSES seeded configurations, and the
    RMS [rad] of what they leave."""
    q = random_configurations(model.robot, PAYLOAD_FIT_POSES, np.random.default_rng(POOL_SEED))
    Y = gm.basis(q)
    p = np.array([values.get(c.name, 0.0) for c in gm.columns])
    out: dict[str, float] = {}
    left = 0.0
    for link in dict.fromkeys(gm.links):
        cols = [k for k, c in enumerate(gm.columns) if c.joint == link]
        change = Y[:, cols] @ p[cols]
        terms = [t for t in model.structure.compliance if t.link == link]
        A = np.column_stack(
            [np.ones(len(q))]
            + [
                (np.cos if t.func == "cos" else np.sin)(q @ np.asarray(t.coeffs) + t.offset)
                for t in terms
            ]
        )
        coef, *_ = np.linalg.lstsq(A, change, rcond=None)
        out[f"theta_{link}"] = float(coef[0])
        out.update({t.gain: float(c) for t, c in zip(terms, coef[1:])})
        left = max(left, float(np.sqrt(np.mean((change - A @ coef) ** 2))))
    return out, left

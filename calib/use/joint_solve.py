"""The inverse kinematics of a calibrated model: `solve_joints` (Newton, then Levenberg-Marquardt
with the deflection derivative, polished; its stages `_evaluate_stage`, `_progress_stage`,
`_lm_stage`, `_conclude`), the reach radius and the refusals of poses beyond it, the joint
limits. Split from calib.use.compensation (issue 27, phase 2), whose `compensate` chooses the
starts (seeds, workspace pool, programs) and calls `solve_joints` from each.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from calib.errors import SingularConfigurationError
from calib.fit.models import Model
from calib.fit.plausibility import representatives
from calib.fit.rigid import pose_residuals
from calib.robot.kinematics import Evaluation, evaluate, joint_deflections
from calib.robot.sampling import gamma_of
from calib.robot.structure import ChainLink, Structure

_R = TypeVar("_R")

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
        _add_deflection_derivatives(s, q, errors, links, h, dC)
    return ev.poses, np.einsum("nrl,nlj->nrj", ev.jacobian, dC)


def _add_deflection_derivatives(
    s: Structure,
    q: np.ndarray,
    errors: dict[str, float],
    links: list[ChainLink],
    h: float,
    dC: np.ndarray,
) -> None:
    """dC (N, L, J) += d (deflection of each link) / d q_j by central differences of step h:
    the 2 J displaced copies of q in one batch (one evaluation of the gravity regressor, not
    2 J: a compensation's joint solve takes most of its time here), each row's deflections
    being its own. A closure refused at a displaced copy is named as its pose in q."""
    n, nj = q.shape
    shifted = np.repeat(q[None], 2 * nj, axis=0)  # (2J, N, J): +h on joint j, then -h
    for j in range(nj):
        shifted[2 * j, :, j] += h
        shifted[2 * j + 1, :, j] -= h
    try:
        d = joint_deflections(s, shifted.reshape(-1, nj), errors)
    except SingularConfigurationError as exc:
        if exc.pose is None:  # pragma: no cover - every closure error names its pose
            raise
        raise exc.shifted(-(exc.pose - exc.pose % n)) from None
    for li, cl in enumerate(links):
        if cl.name in d:
            dd = np.asarray(d[cl.name]).reshape(2 * nj, n)
            dC[:, li, :] += ((dd[0::2] - dd[1::2]) / (2 * h)).T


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
    gamma = gamma_of(robot, q)  # through the joint map: not a difference of two joints
    return np.abs(np.sin(gamma)) > math.sin(robot.loop.singularity_margin + math.radians(1.0))


def _evaluate_rows(
    model: Model, q: np.ndarray, x: np.ndarray, base_T: np.ndarray, tool_T: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """joint_jacobian at the rows that can be evaluated: poses, J, and which rows (N,) bool;
    a row the closure refuses is left out (and the others evaluated)."""
    got, good = _at_rows_that_close(
        model, q, lambda qq: joint_jacobian(model, qq, x, base_T, tool_T)
    )
    if got is None:
        return np.empty((0, 4, 4)), np.empty((0, 6, q.shape[1])), good
    return got[0], got[1], good


def _at_rows_that_close(
    model: Model, q: np.ndarray, run: Callable[[np.ndarray], _R]
) -> tuple[_R | None, np.ndarray]:
    """run(q[rows]) on the rows (N,) bool that can be evaluated, and those rows: the loop's
    margin first, then each row the closure refuses (its error names the pose) left out and
    the others run again. None where no row is left."""
    good = _loop_ok(model, q) if model.structure.closure is not None else np.ones(len(q), bool)
    while True:
        idx = np.flatnonzero(good)
        if idx.size == 0:
            return None, good
        try:
            return run(q[idx]), good
        except SingularConfigurationError as exc:
            if exc.pose is None:  # pragma: no cover - every closure error names its pose
                raise
            good[idx[exc.pose]] = False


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
    the LM damping lam and its growth nu, the progress mark (best, best_at), the last step;
    held (N,) rows whose poses and Jacobian at q are known (held_poses, held_J: an accepted
    trial's, evaluated with it, or this iteration's), so `_evaluate_stage` does not repeat them."""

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
    held: np.ndarray
    held_poses: np.ndarray
    held_J: np.ndarray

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
            np.zeros(n, bool), np.zeros(n, bool), np.empty((n, 4, 4)),
            np.empty((n, 6, q.shape[1])),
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
    fresh = ~st.held[idx]
    good = np.ones(idx.size, bool)
    if fresh.any():
        rows = idx[fresh]
        poses, J, good[fresh] = _evaluate_rows(st.model, st.q[rows], st.x, st.base_T, st.tool_T)
        _hold(st, rows[good[fresh]], poses, J)
    for i in idx[~good]:
        st.reasons[i] = "at or too near the parallelogram singularity (the loop folds flat)"
        st.active[i] = False
    idx = idx[good]
    poses, J = st.held_poses[idx], st.held_J[idx]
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
        tp, tJ, tg, has_J = _evaluate_trial(st.model, trial, st.x, st.base_T, st.tool_T)
        new = np.full(rows.size, np.inf)
        if tg.any():
            new[tg] = st.merit(rows[tg], st.residual(rows[tg], tp[tg]), trial[tg], mu[pending][tg])
        drop = cost[pending] - new
        better = new <= cost[pending] * (1 + 1e-12) + 1e-30
        rho = np.where(predicted > 0, drop / np.maximum(predicted, 1e-300), 0.0)
        acc = rows[better]
        st.q[acc] = trial[better]
        st.held[acc] = False
        took = better & has_J
        _hold(st, rows[took], tp[took], tJ[took])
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
        for i in np.flatnonzero(stalled):  # the nearest the search came needs a joint beyond
            why = _outside_limits(st.model, q[i])
            if why:
                reasons[i] += f"; where it stopped, {why}"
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


def _hold(st: _Solve, rows: np.ndarray, poses: np.ndarray, J: np.ndarray) -> None:
    """The poses and Jacobian at q of rows, kept for the next `_evaluate_stage`."""
    st.held[rows] = True
    st.held_poses[rows] = poses
    st.held_J[rows] = J


def _evaluate_trial(
    model: Model, q: np.ndarray, x: np.ndarray, base_T: np.ndarray, tool_T: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A trial step's poses (N, 4, 4) at the rows good (N,) bool, and with them its Jacobian
    (N, 6, n_joints) at the rows has_J (N,) bool: `joint_jacobian` first, so an accepted
    step's next iteration does not evaluate again; a row it refuses (the closure at one of
    the deflection derivative's displaced copies, or at the trial itself) gets its poses
    alone (`_evaluate_rows_poses`), so that which trials are evaluated is what the poses
    alone decide. Rows outside good are garbage."""
    n = q.shape[0]
    poses, J = np.empty((n, 4, 4)), np.empty((n, 6, q.shape[1]))
    p, j, has_J = _evaluate_rows(model, q, x, base_T, tool_T)
    poses[has_J], J[has_J] = p, j
    good = has_J.copy()
    rest = np.flatnonzero(~has_J)
    if rest.size:
        p, _, g = _evaluate_rows_poses(model, q[rest], x, base_T, tool_T)
        poses[rest[g]] = p
        good[rest[g]] = True
    return poses, J, good, has_J


def _evaluate_rows_poses(
    model: Model, q: np.ndarray, x: np.ndarray, base_T: np.ndarray, tool_T: np.ndarray
) -> tuple[np.ndarray, None, np.ndarray]:
    """Poses at the rows that can be evaluated and which rows (N,) bool (no Jacobian)."""
    got, good = _at_rows_that_close(model, q, lambda qq: _eval(model, qq, x, base_T, tool_T).poses)
    return (np.empty((0, 4, 4)) if got is None else got), None, good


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
    # the loop angle through the joint map (a palletizer's is 90 deg + ax2 - ax3), as the
    # description's [limits] gamma and the sampling define it
    gamma = float(gamma_of(robot, q)[0])
    glo, ghi = robot.gamma_limits
    if not glo - 1e-9 <= gamma <= ghi + 1e-9:
        return (
            f"outside the loop-angle limits: the loop angle {p.upper_arm} - {p.crank} = "
            f"{math.degrees(gamma):.3f} deg "
            f"(limits {math.degrees(glo):g} to {math.degrees(ghi):g})"
        )
    return ""


def wrap_angle(a: npt.ArrayLike) -> np.ndarray:
    """Angles [rad] wrapped to (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def orientation_from_nominal(
    model: Model,
    x: np.ndarray,
    base_T: np.ndarray,
    tool_T: np.ndarray,
    q: np.ndarray,
    q_nominal: np.ndarray,
) -> np.ndarray:
    """(N,) rad: the angle of the rotation between the probe orientation of the model at
    parameters x, joints q (N, n_joints), and the nominal model's (x = 0) at the nominal
    solution q_nominal: how far a target without orientation, whose solve keeps the nominal
    solution's orientation, was kept from it (the turns the axes cannot hold) or, solved for
    its position alone, moved. nan at a row either model cannot evaluate (a folded loop)."""
    from calib.robot.transforms import rotvec_from_matrix

    out = np.full(len(q), np.nan)
    a, _, good_a = _evaluate_rows_poses(model, q, x, base_T, tool_T)
    b, _, good_b = _evaluate_rows_poses(model, q_nominal, np.zeros(len(x)), base_T, tool_T)
    both = good_a & good_b
    Ra = a[both[good_a]][:, :3, :3]
    Rb = b[both[good_b]][:, :3, :3]
    out[both] = np.linalg.norm(rotvec_from_matrix(np.swapaxes(Rb, 1, 2) @ Ra), axis=1)
    return out

"""Compensation: the joint commands that a calibrated model says reach desired probe poses.

Inverse kinematics by damped Newton (Levenberg-Marquardt per pose) on the model's exact forward
kinematics: the passive angles from the exact four-bar closure at every step, the compliance
(or gravity) deflections of the joints included, so the solution is exact to the model to far
below a micrometre. The joint Jacobian is the model's own joint-angle columns (the `theta_*`
parameter columns of `calib.kinematics.evaluate`, which already pass through the closure) times
d(joint angle)/d(command): 1 plus the derivative of the deflection, by central differences.

`compensate` first solves the nominal model (the same structure and base/tool frames at zero
error: what the uncalibrated controller commands, the "nominal solution"), then starts the
calibrated solve from it; compensation moves the joints by milliradians, so Newton converges in
a few steps. Without a nominal program the nominal solve starts from home with the waist turned
to the target, then from the other wrist configurations, then from seeded samples of the
workspace, keeping the first that converges. A position-only target keeps the probe orientation
of the nominal solution, which needs a seed (the nominal program's joints) because positions
alone leave the orientation free.

Poses that cannot be solved are named and skipped, the others are solved: out of reach (Newton
stalls away from the target), at or near the parallelogram singularity, at a singular
configuration of the arm (the joint Jacobian's condition number), outside the joint or
loop-angle limits.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib.errors import CalibError, SingularConfigurationError
from calib.identify import Calibration, pose_residuals
from calib.kinematics import Evaluation, evaluate, joint_deflections
from calib.models import Model
from calib.sampling import random_configurations

POSITION_TOL = 1e-10  # [m]  Newton stops below this and ORIENTATION_TOL
ORIENTATION_TOL = 1e-10  # [rad]
MAX_CONDITION = 1e7  # joint Jacobian (rotation rows x 1 m): beyond this, singular
NEAR_SINGULAR = 300.0  # an out-of-reach pose with a worse condition number is said to be near one


@dataclass(frozen=True)
class JointSolution:
    """Inverse kinematics of N target poses.

    q: (N, n_joints) joints [rad] (the start for poses that failed); ok: (N,) solved;
    position_error [m] and orientation_error [rad]: (N,) what the model leaves at q (nan where
    it could not be evaluated); iterations: (N,); reasons: why each failed pose failed ("" if ok).
    """

    q: np.ndarray
    ok: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    iterations: np.ndarray
    reasons: tuple[str, ...]


@dataclass(frozen=True)
class Compensation:
    """Compensated joints for N targets: the calibrated solution `q`, the nominal one it started
    from `q_nominal` (both (N, n_joints) [rad]), `ok` (N,) and the reason for each skipped
    target (labelled as given), and the calibrated model's residual at q."""

    q: np.ndarray
    q_nominal: np.ndarray
    ok: np.ndarray
    reasons: tuple[str, ...]
    position_error: np.ndarray
    orientation_error: np.ndarray
    iterations: np.ndarray

    @property
    def skipped(self) -> list[tuple[int, str]]:
        return [(i, r) for i, r in enumerate(self.reasons) if r]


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
    p = robot.parallelogram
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
    max_iterations: int = 50,
    check_limits: bool = True,
) -> JointSolution:
    """Joints at which `model` with parameters x puts the probe at `targets` (N, 4, 4), in the
    measurement frame, starting from q0 (N, n_joints) [rad]. has_orientation (N,): rows whose
    orientation is a target (default all); the others solve the position only (the step of
    least joint motion, so the solution stays near q0).

    Levenberg-Marquardt per pose on residuals [rotation (rad x 1 m); position (m)]; converged
    when both are below POSITION_TOL / ORIENTATION_TOL."""
    x = np.asarray(x, dtype=float)
    T = np.asarray(targets, dtype=float)
    q = np.array(q0, dtype=float, copy=True)
    n, nj = q.shape
    base_T = np.eye(4) if base_T is None else np.asarray(base_T, float)
    tool_T = np.eye(4) if tool_T is None else np.asarray(tool_T, float)
    has_rot = np.ones(n, bool) if has_orientation is None else np.asarray(has_orientation, bool)
    w = np.where(has_rot[:, None], 1.0, 0.0) * np.ones((n, 3))
    row_w = np.concatenate([w, np.ones((n, 3))], axis=1)  # (N, 6)
    reasons = [""] * n
    active = np.ones(n, bool)
    done = np.zeros(n, bool)
    iterations = np.zeros(n, int)
    lam = np.full(n, 1e-9)
    pos_err = np.full(n, np.nan)
    rot_err = np.full(n, np.nan)
    cond = np.full(n, np.nan)

    def residual_of(idx: np.ndarray, poses: np.ndarray) -> np.ndarray:
        return pose_residuals(poses, T[idx, :3, 3], T[idx, :3, :3]) * row_w[idx]

    for it in range(max_iterations + 1):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        poses, J, good = _evaluate_rows(model, q[idx], x, base_T, tool_T)
        for i in idx[~good]:
            reasons[i] = "at or too near the parallelogram singularity (the loop folds flat)"
            active[i] = False
        idx = idx[good]
        if idx.size == 0:
            break
        r = residual_of(idx, poses)
        pos_err[idx] = np.linalg.norm(r[:, 3:], axis=1)
        rot_err[idx] = np.where(has_rot[idx], np.linalg.norm(r[:, :3], axis=1), 0.0)
        Jw = J * row_w[idx, :, None]
        conv = (pos_err[idx] < POSITION_TOL) & (rot_err[idx] < ORIENTATION_TOL)
        if np.any(conv):
            c = idx[conv]
            cond[c] = _condition(Jw[conv], has_rot[c])
            done[c] = True
            active[c] = False
        if it == max_iterations:
            break
        keep = ~conv
        idx, r, Jw = idx[keep], r[keep], Jw[keep]
        if idx.size == 0:
            break
        iterations[idx] += 1
        # LM step per pose, accepted when the error drops, else more damping
        JtJ = np.einsum("nri,nrj->nij", Jw, Jw)
        g = np.einsum("nri,nr->ni", Jw, r)
        cost = np.sum(r**2, axis=1)
        pending = np.ones(idx.size, bool)
        for _ in range(30):
            k = np.flatnonzero(pending)
            if k.size == 0:
                break
            D = lam[idx[k], None, None] * (
                np.eye(nj) * (1.0 + np.einsum("nii->ni", JtJ[k])[:, None, :])
            )
            dq = np.linalg.solve(JtJ[k] + D, g[k][..., None])[..., 0]
            scale = np.maximum(1.0, np.max(np.abs(dq), axis=1) / 0.3)  # at most 0.3 rad a step
            trial = q[idx[k]] + dq / scale[:, None]
            tp, _, tg = _evaluate_rows_poses(model, trial, x, base_T, tool_T)
            new_cost = np.full(k.size, np.inf)
            if tp.shape[0]:
                new_cost[tg] = np.sum(residual_of(idx[k][tg], tp) ** 2, axis=1)
            better = new_cost < cost[k] * (1 + 1e-12) + 1e-30
            acc = k[better]
            q[idx[acc]] = trial[better]
            lam[idx[acc]] = np.maximum(lam[idx[acc]] / 10.0, 1e-12)
            pending[acc] = False
            rej = k[~better]
            lam[idx[rej]] *= 10.0
        stuck_mask = pending | (lam[idx] > 1e8)
        stuck = idx[stuck_mask]
        if stuck.size:
            cond[stuck] = _condition(Jw[stuck_mask], has_rot[stuck])
        for i in stuck:
            active[i] = False  # the error no longer drops: out of reach
    for i in np.flatnonzero(active | (~done & (np.array(reasons) == ""))):
        reasons[i] = (
            f"out of reach: the model gets no closer than {pos_err[i] * 1e3:.4g} mm"
            + (f", {math.degrees(rot_err[i]):.4g} deg" if has_rot[i] else "")
            + (
                f" (near a singular configuration: joint Jacobian condition number {cond[i]:.3g})"
                if cond[i] > NEAR_SINGULAR
                else ""
            )
        )
    ok = done.copy()
    for i in np.flatnonzero(done):
        if cond[i] > MAX_CONDITION:
            reasons[i] = (
                f"at a singular configuration (joint Jacobian condition number {cond[i]:.2g})"
            )
            ok[i] = False
    if check_limits:
        q = _wrap_into_limits(model, q)
        for i in np.flatnonzero(ok):
            why = _outside_limits(model, q[i])
            if why:
                reasons[i] = why
                ok[i] = False
    return JointSolution(q, ok, pos_err, rot_err, iterations, tuple(reasons))


def _condition(Jw: np.ndarray, has_rot: np.ndarray) -> np.ndarray:
    """(N,) condition number of the joint Jacobian on the rows that are solved for: all six
    with an orientation target, the three position rows without."""
    out = np.empty(Jw.shape[0])
    for mask, rows in ((has_rot, slice(None)), (~has_rot, slice(3, 6))):
        if np.any(mask):
            s = np.linalg.svd(Jw[mask][:, rows, :], compute_uv=False)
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
    """Revolute joints moved by a full turn where that brings them inside their limits."""
    q = q.copy()
    lo, hi = model.robot.lower, model.robot.upper
    for turn in (2 * math.pi, -2 * math.pi):
        moved = q + turn
        better = ((q < lo) | (q > hi)) & (moved >= lo) & (moved <= hi)
        q[better] = moved[better]
    return q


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


RANDOM_SEEDS = 12  # workspace seeds tried for targets the home seeds do not solve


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


def compensate(
    calibration: Calibration,
    targets: npt.ArrayLike,
    q_start: npt.ArrayLike | None = None,
    *,
    has_orientation: npt.ArrayLike | None = None,
    labels: list[str] | None = None,
    max_iterations: int = 50,
) -> Compensation:
    """Compensated joints for target probe poses (N, 4, 4) in the measurement frame.

    q_start (N, n_joints) [rad]: the nominal program's joints, the seed of the nominal solve
    (default: `seed_joints`, several seeds tried). has_orientation (N,): targets that carry an
    orientation (default all); a position-only target needs q_start and keeps the nominal
    solution's orientation. labels: how reasons name each target (default "target i").
    """
    T = np.asarray(targets, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise CalibError(f"targets must have shape (N, 4, 4), got {T.shape}")
    n = T.shape[0]
    cal = calibration
    model = cal.model
    nj = len(model.robot.joints)
    has_rot = np.ones(n, bool) if has_orientation is None else np.asarray(has_orientation, bool)
    name = (lambda i: labels[i]) if labels is not None else (lambda i: f"target {i}")
    zero = np.zeros(len(cal.x))
    if q_start is None:
        if not np.all(has_rot):
            i = int(np.flatnonzero(~has_rot)[0])
            raise CalibError(
                f"{name(i)}: a position-only target needs the nominal program's joints "
                "(the *_deg columns) to fix the probe orientation"
            )
        q0 = seed_joints(model, T, cal.base_T)
        nominal = solve_joints(
            model, zero, T, q0, base_T=cal.base_T, tool_T=cal.tool_T,
            max_iterations=max_iterations,
        )  # fmt: skip
        # more seeds for the ones that failed: the other wrist configurations
        for dq5 in (math.radians(60), -math.radians(60)):
            again = np.flatnonzero(~nominal.ok)
            if again.size == 0:
                break
            q1 = q0[again].copy()
            i5 = min(4, nj - 1)
            q1[:, i5] = dq5
            retry = solve_joints(
                model, zero, T[again], q1, base_T=cal.base_T, tool_T=cal.tool_T,
                max_iterations=max_iterations,
            )  # fmt: skip
            nominal = _merge(nominal, retry, again)
        # then seeds spread over the workspace (seeded: the same targets give the same joints),
        # the waist still towards the target; the first that converges is kept
        rng = np.random.default_rng(0)
        for _ in range(RANDOM_SEEDS):
            again = np.flatnonzero(~nominal.ok)
            if again.size == 0:
                break
            q1 = random_configurations(model.robot, again.size, rng)
            q1[:, 0] = q0[again, 0]
            retry = solve_joints(
                model, zero, T[again], q1, base_T=cal.base_T, tool_T=cal.tool_T,
                max_iterations=max_iterations,
            )  # fmt: skip
            nominal = _merge(nominal, retry, again)
    else:
        q0 = np.asarray(q_start, dtype=float)
        if q0.shape != (n, nj):
            raise CalibError(f"q_start must have shape ({n}, {nj}), got {q0.shape}")
        nominal = solve_joints(
            model, zero, T, q0, base_T=cal.base_T, tool_T=cal.tool_T,
            has_orientation=has_rot, max_iterations=max_iterations,
        )  # fmt: skip
    Tc = T.copy()
    ok_nom = nominal.ok
    if not np.all(has_rot) and np.any(ok_nom):
        # position-only targets keep the orientation of the nominal solution
        k = np.flatnonzero(ok_nom & ~has_rot)
        if k.size:
            Tc[k, :3, :3] = _eval(model, nominal.q[k], zero, cal.base_T, cal.tool_T).poses[
                :, :3, :3
            ]
    reasons = [
        f"{name(i)}: nominal solution: {r}" if r else "" for i, r in enumerate(nominal.reasons)
    ]
    q = nominal.q.copy()
    pos = np.full(n, np.nan)
    rot = np.full(n, np.nan)
    its = np.zeros(n, int)
    idx = np.flatnonzero(ok_nom)
    ok = np.zeros(n, bool)
    if idx.size:
        sol = solve_joints(
            model, cal.x, Tc[idx], nominal.q[idx], base_T=cal.base_T, tool_T=cal.tool_T,
            max_iterations=max_iterations,
        )  # fmt: skip
        q[idx] = sol.q
        ok[idx] = sol.ok
        pos[idx], rot[idx], its[idx] = sol.position_error, sol.orientation_error, sol.iterations
        for j, row in enumerate(idx.tolist()):
            if sol.reasons[j]:
                reasons[row] = f"{name(row)}: {sol.reasons[j]}"
    return Compensation(q, nominal.q, ok, tuple(reasons), pos, rot, its)


def _merge(a: JointSolution, b: JointSolution, idx: np.ndarray) -> JointSolution:
    """a with the rows idx replaced by b's where b solved them."""
    q, ok = a.q.copy(), a.ok.copy()
    pe, oe, it = a.position_error.copy(), a.orientation_error.copy(), a.iterations.copy()
    reasons = list(a.reasons)
    for k, i in enumerate(idx):
        if b.ok[k]:
            q[i], ok[i], pe[i], oe[i] = b.q[k], True, b.position_error[k], b.orientation_error[k]
            it[i] = b.iterations[k]
            reasons[i] = ""
    return JointSolution(q, ok, pe, oe, it, tuple(reasons))

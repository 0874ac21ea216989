"""Compensation: the joint commands that a calibrated model says reach desired probe poses.

Inverse kinematics on the model's exact forward kinematics: the passive angles from the exact
four-bar closure at every step, the compliance (or gravity) deflections of the joints
included, so the solution is exact to the model to far below a micrometre. The joint Jacobian
is the model's own joint-angle columns (the `theta_*` parameter columns of
`calib.robot.kinematics.evaluate`, which already pass through the closure) times d(joint
angle)/d(command): 1 plus the derivative of the deflection, by central differences.

`solve_joints` (calib.use.joint_solve): Levenberg-Marquardt on the pose residuals, all
targets at once (no Python loop per target in the steps), in named stages
(`_Solve.start`, `_evaluate_stage`,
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

`with_payload` (calib.use.payload) turns a calibration of the gravity-aware models (Model 5,
and Model 4 as far as its cosine terms express it) into the parameters for another payload.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib.blas import one_blas_thread
from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.fit.models import Model
from calib.robot.sampling import random_configurations
from calib.use.frames import FRAMES
from calib.use.joint_solve import (
    MAX_CORRECTION,
    PROGRAM_DAMPING,
    JointSolution,
    _eval,
    _loop_ok,
    solve_joints,
    wrap_angle,
)

# moved to calib.use.joint_solve (issue 27, phase 2), importable from here for one release
from calib.use.joint_solve import joint_jacobian as joint_jacobian
from calib.use.joint_solve import reach_radius as reach_radius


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


def targets_in_tracker(cal: Calibration, targets: npt.ArrayLike, frame: str) -> np.ndarray:
    """Target probe poses (N, 4, 4) given in `frame`, in the measurement (tracker) frame that
    `compensate` takes: "tracker" as they are; "base" the frame the calibrated model is written
    in, PARAMS.json's base_T (tracker from base): base_T times each pose, its position and its
    orientation. Identified base-link deviations are part of the calibrated robot, not of it."""
    T = np.asarray(targets, dtype=float)
    if frame not in FRAMES:
        raise CalibError(f"target frame {frame!r}: not one of {', '.join(FRAMES)}")
    return T.copy() if frame == "tracker" else cal.base_T @ T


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

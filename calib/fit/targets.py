"""Several targets per configuration and per-row uncertainty (issue 14).

A tracker without a 6-DoF probe measures two to four reflectors (SMRs) on a nest at the flange
in every configuration. Each measurement row then names its `target`; each target sits at its
own offset `o_t` in the probe frame, identified with the robot:

    p_row = base_T @ F(q_row, x) @ tool_T @ [o_target; 1]

with F the model's chain. The offsets and the probe frame share six degrees of freedom (move
the frame, move every offset back), so the probe frame is fixed by the targets (the gauge):

- a 6-DoF probe among the targets (rows with an orientation): the probe frame is its frame
  (offset 0, its orientation measured); the other targets have three free translations;
- SMRs only: the nest frame, origin at the first target (names sorted), x axis towards the
  second, the third in its xy plane (y towards it). So o_1 = 0, o_2 = (x, 0, 0),
  o_3 = (x, y, 0), every further target three free translations. The testbed's nest
  (`h4 simulate --targets N`) is defined the same way, so orientations compare with its truth.

With fewer targets than fix the frame (one SMR; two), the orientation parameters no target
observes are dropped and named as for position-only data. The base and tool start from a
registration of the points alone (`register_targets`): Kabsch of the nominal flange
positions for the base rotation, linear least squares for the base translation and every
target's offset in the flange frame, alternated; no quaternion is needed anywhere.

Per-row uncertainty: `sigma` (N, 6) [rotation rad; position m], one standard deviation per
row and axis; it weights the fit and scales the outlier scores.

The rows, the gauge and the first guesses are calib.fit.target_rows, the files' target columns
and findings calib.fit.target_files; this module is the stacked problem and its fit.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from calib.blas import one_blas_thread
from calib.errors import CalibError, IdentifiabilityError, SingularConfigurationError
from calib.fit.calibration import Calibration, TargetOffset
from calib.fit.gauss_newton import (
    Iteration,
    Normals,
    covariance,
    dense_normals,
    final_normals,
    iterate,
)
from calib.fit.identifiability import analyse_matrix
from calib.fit.identify import (
    FitOptions,
    independent_columns,
    tool_rotation_parameters,
)
from calib.fit.models import Model
from calib.fit.prior import data_poorly_determined, make_prior, prior_report
from calib.fit.rigid import pose_residuals
from calib.fit.robust import (
    ALPHA,
    RobustReport,
    blunder_scores,
    neighbour_scores,
    reject_iteratively,
)
from calib.fit.target_files import SIGMA_AXES as SIGMA_AXES
from calib.fit.target_files import SIGMA_COLUMN as SIGMA_COLUMN
from calib.fit.target_files import SIGMA_ROT_COLUMN as SIGMA_ROT_COLUMN
from calib.fit.target_files import TARGET_COLUMN as TARGET_COLUMN
from calib.fit.target_files import Finding as Finding
from calib.fit.target_files import configuration_keys as configuration_keys
from calib.fit.target_files import has_target_columns as has_target_columns
from calib.fit.target_files import rows_from_dataset
from calib.fit.target_files import target_findings as target_findings

# moved to calib.fit.target_rows and calib.fit.target_files (issue 27, phase 2), importable
# from here for one release
from calib.fit.target_rows import NEST_FIXED as NEST_FIXED
from calib.fit.target_rows import Gauge, Rows, choose_gauge, register_targets, tool_from_offsets
from calib.fit.target_rows import make_rows as make_rows
from calib.fit.target_rows import orientation_targets as orientation_targets
from calib.robot.transforms import (
    matrix_from_rotvec,
    project_to_rotation,
    skew,
    transform_from_rt,
)


def _target_poses(
    poses: np.ndarray, J: np.ndarray | None, o: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Per-row target poses probe @ Tran(o_row), the model's Jacobian moved to the target
    point (v + w x R o) and d p / d o = R (N, 3, 3)."""
    R = poses[:, :3, :3]
    ro = np.einsum("nij,nj->ni", R, o)
    out = poses.copy()
    out[:, :3, 3] += ro
    if J is None:
        return out, None, None
    Jt = J.copy()
    Jt[:, 3:, :] += np.cross(J[:, :3, :], ro[:, :, None], axis=1)
    return out, Jt, R


@dataclass
class _Problem:
    """The stacked least squares (a calib.fit.gauss_newton.Problem): model parameters, then the
    free offset components, then the free rotation components of the 6-DoF probes that have a
    frame of their own (each R_t = exp(d_t) R0_t in the probe frame, d_t the parameters); each
    row weighted by its own sigma."""

    model: Model
    rows: Rows
    base_T: np.ndarray
    tool_T: np.ndarray
    free: np.ndarray  # (T, 3) bool
    o_fixed: np.ndarray  # (T, 3): the offsets' values where not free
    turn: np.ndarray  # (T, 3) bool: free rotation components
    R0: np.ndarray  # (T, 3, 3): each target's rotation in the probe frame at d = 0

    @property
    def names(self) -> tuple[str, ...]:
        return (
            tuple(self.model.parameters)
            + tuple(f"{self.rows.names[t]}_{'xyz'[c]}" for t, c in zip(*np.nonzero(self.free)))
            + tuple(f"{self.rows.names[t]}_r{'xyz'[c]}" for t, c in zip(*np.nonzero(self.turn)))
        )

    def start(self) -> np.ndarray:
        """x at the nominal model, the offsets' starting values and d = 0."""
        nm, nt = len(self.model.parameters), int(self.turn.sum())
        return np.concatenate([np.zeros(nm), self.o_fixed[self.free], np.zeros(nt)])

    @functools.cached_property
    def weights(self) -> np.ndarray:
        """(N, 6) 1 / sigma per row and axis, 0 for the rotation of a row without one."""
        return _weights(self.rows)

    @property
    def n_rows(self) -> int:
        """Measurement rows (weights not zero)."""
        return int(np.count_nonzero(self.weights))

    @property
    def floor(self) -> float:
        """A cost at rounding level of the measured coordinates: nothing left to fit."""
        coordinate = max(1.0, float(np.abs(self.rows.positions).max()))
        w = float(self.weights[:, 3:].max())
        return 0.5 * self.n_rows * (64 * np.finfo(float).eps * coordinate * w) ** 2

    @property
    def has_orientation(self) -> np.ndarray:
        return self.rows.has_orientation

    def offsets(self, x: np.ndarray) -> np.ndarray:
        o = self.o_fixed.copy()
        nm = len(self.model.parameters)
        o[self.free] = x[nm : nm + int(self.free.sum())]
        return o

    def turns(self, x: np.ndarray) -> np.ndarray:
        """(T, 3) the rotation parameters d_t (0 where not free)."""
        d = np.zeros(self.turn.shape)
        d[self.turn] = x[len(x) - int(self.turn.sum()) :]
        return d

    def rotations(self, x: np.ndarray) -> np.ndarray:
        """(T, 3, 3) each target's rotation in the probe frame."""
        return matrix_from_rotvec(self.turns(x)) @ self.R0

    def evaluate(self, x: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray, Any]:
        """Residuals (N, 6), the weighted ones and the Jacobian of the predictions (N, 6, P')
        or None; a singular configuration named by its row's label."""
        try:
            r, J = self._evaluate(x, jac)
        except SingularConfigurationError as exc:
            if exc.pose is not None and 0 <= exc.pose < len(self.rows.labels):
                raise exc.named(self.rows.labels[exc.pose]) from None
            raise
        return r, r * self.weights, J

    def _evaluate(self, x: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        nm = len(self.model.parameters)
        ev = self.model.evaluate(
            self.rows.q, x[:nm], base_T=self.base_T, tool_T=self.tool_T, jacobian=jac
        )
        o = self.offsets(x)[self.rows.target]
        poses, Jm, R = _target_poses(ev.poses, ev.jacobian, o)
        turned = np.asarray(self.turn.any(axis=1), dtype=bool)[self.rows.target]
        if turned.any():
            poses[turned, :3, :3] = (
                poses[turned, :3, :3] @ self.rotations(x)[self.rows.target[turned]]
            )
        r = pose_residuals(poses, self.rows.positions, self.rows.rotations)
        if not jac:
            return r, None
        assert Jm is not None and R is not None
        n = len(self.rows)
        J = np.zeros((n, 6, len(x)))
        J[:, :, :nm] = Jm
        col = nm
        for t, c in zip(*np.nonzero(self.free)):
            sel = self.rows.target == t
            J[sel, 3:, col] = R[sel, :, c]
            col += 1
        # R_probe exp(d) R0 = exp(R_probe J_l(d) dd) (...): the spatial rate of d
        Jl = R @ left_jacobian(self.turns(x))[self.rows.target]
        for t, c in zip(*np.nonzero(self.turn)):
            sel = self.rows.target == t
            J[sel, :3, col] = Jl[sel, :, c]
            col += 1
        return r, J

    def normals(self, J: np.ndarray) -> Normals:
        return dense_normals(J, self.weights)


def left_jacobian(d: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the left Jacobian of SO(3) at rotation vectors d (..., 3): the spatial
    angular velocity of exp(d) is left_jacobian(d) @ d_dot."""
    th = np.linalg.norm(d, axis=-1)[..., None, None]
    S = skew(d)
    small = th < 1e-6
    safe = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(safe)) / safe**2)
    b = np.where(small, 1 / 6 - th**2 / 120, (safe - np.sin(safe)) / safe**3)
    return np.eye(3) + a * S + b * (S @ S)


def _weights(rows: Rows) -> np.ndarray:
    w = 1.0 / rows.sigma
    w[~rows.has_orientation, :3] = 0.0
    return w


def _order(model: Model, names: tuple[str, ...]) -> list[str]:
    """Greedy order for dropping: everything but the tool's rotations, then those."""
    rot = set(tool_rotation_parameters(model))
    return [n for n in names if n not in rot] + [n for n in names if n in rot]


@dataclass
class _Fit:
    """One Levenberg-Marquardt fit: the problem (reduced by what was dropped), the solution x,
    its covariance and a-posteriori variance factor, the history, whether it converged, the
    dropped parameters with their reasons, the residuals (N, 6) of the problem's rows."""

    problem: _Problem
    x: np.ndarray
    cov: np.ndarray
    variance_factor: float
    history: tuple[Iteration, ...]
    converged: bool
    dropped: dict[str, str]
    residuals: np.ndarray
    prior: dict[str, Any] = field(default_factory=dict)  # calib.fit.prior.prior_report
    stopped: str = ""  # why the iteration stopped (calib.fit.gauss_newton.Solution.reason)
    poor: list[dict[str, Any]] = field(default_factory=list)  # the data's poorly determined


def _fit(problem: _Problem, x: np.ndarray, options: FitOptions, drop: bool) -> _Fit:
    """Levenberg-Marquardt on the stacked problem (calib.fit.gauss_newton, column-scaled) from x;
    parameters the rows cannot identify are dropped (`drop`) or refused."""
    start = problem.evaluate(x, True)
    problem, x, start, dropped = _identifiable(problem, x, start, drop)
    normals = problem.normals(start[2])
    robot = problem.model.robot
    prior = make_prior(robot, problem.names) if options.prior else None
    solution = iterate(problem, x, start, normals, options.max_iterations, options.tolerance, prior)
    final = final_normals(problem, solution)
    cov, variance_factor = covariance(final, solution.cost, problem.n_rows, prior)
    report = prior_report(robot, problem.names, solution.x, prior, final, cov, variance_factor)
    return _Fit(
        problem, solution.x, cov, variance_factor, solution.history, solution.converged,
        dropped, solution.r, report, solution.reason,
        data_poorly_determined(final, variance_factor, problem.names),
    )  # fmt: skip


def _identifiable(
    problem: _Problem, x: np.ndarray, start: tuple[np.ndarray, np.ndarray, Any], drop: bool
) -> tuple[_Problem, np.ndarray, tuple[np.ndarray, np.ndarray, Any], dict[str, str]]:
    """The parameters and offset components the rows identify (the SVD analysis): all, or
    with `drop` the independent ones (the tool's rotations last), the others returned with
    their reasons; else IdentifiabilityError."""
    r, rw, J = start
    Jw = (J * problem.weights[:, :, None]).reshape(-1, J.shape[-1])
    names = problem.names
    ident = analyse_matrix(Jw, names, rows=problem.n_rows)
    if ident.full_rank:
        return problem, x, start, {}
    if not drop:
        raise IdentifiabilityError(
            f"model {problem.model.name}: the measurements identify only {ident.rank} of "
            f"{len(names)} parameters ({ident.describe()})"
        )
    kept, reasons = independent_columns(Jw, names, _order(problem.model, names), ident.rank)
    problem, sel = _keep(problem, kept)
    return problem, x[sel], (r, rw, J[:, :, sel]), dict(reasons)


def _keep(problem: _Problem, kept: tuple[str, ...]) -> tuple[_Problem, list[int]]:
    """The problem reduced to the parameters `kept` and their columns in the full one."""
    names = problem.names
    nm, no = len(problem.model.parameters), int(problem.free.sum())
    keep_m = [n for n in problem.model.parameters if n in kept]
    free, turn = problem.free.copy(), problem.turn.copy()
    for mask, first in ((free, nm), (turn, nm + no)):
        for k, (t, c) in enumerate(zip(*np.nonzero(mask))):
            if names[first + k] not in kept:
                mask[t, c] = False
    sel = [i for i, n in enumerate(names) if n in kept]
    model = Model(problem.model.name, problem.model.structure, tuple(keep_m))
    return replace(problem, model=model, free=free, turn=turn), sel


def identify_targets(
    model: Model,
    rows: Rows,
    *,
    base_T: np.ndarray | None = None,
    tool_T: np.ndarray | None = None,
    max_iterations: int = 50,
    tolerance: float = 1e-10,
    robust: bool = True,
    alpha: float = ALPHA,
    drop_unidentifiable: bool | None = None,
    max_rounds: int = 20,
) -> Calibration:
    """Identify `model` and every target's offset from measurement rows (`Rows`): the gauge,
    registration and weighting of the module docstring. robust: iterative rejection of
    outlying rows (calib.fit.robust) on scores scaled by each row's own sigma. The keywords are
    those of calib.fit.identify.FitOptions (`fit_rows` takes one directly)."""
    options = FitOptions(
        base_T=base_T, tool_T=tool_T, max_iterations=max_iterations, tolerance=tolerance,
        robust=robust, alpha=alpha, drop_unidentifiable=drop_unidentifiable,
        max_rounds=max_rounds,
    )  # fmt: skip
    return fit_rows(model, rows, options)


def fit_rows(model: Model, rows: Rows, options: FitOptions) -> Calibration:
    """identify_targets with FitOptions (their sigma_pos, sigma_rot and chunk do not apply:
    each row has its own sigma). Raises CalibError for a starting x0, which it does not take
    (`options.start`, a calib.fit.warm_start.Start, starts it elsewhere)."""
    if options.x0 is not None:
        raise CalibError("x0 does not apply to a fit of targets (it starts at the nominal robot)")
    with one_blas_thread():
        return _identify_targets(model, rows, options)


def restricted(problem: _Problem, kept: tuple[str, ...]) -> _Problem:
    """The problem with only the parameters and offset components `kept`."""
    return _keep(problem, kept)[0]


def _start(
    model: Model,
    rows: Rows,
    base_T: np.ndarray | None,
    tool_T: np.ndarray | None,
    tool_position: np.ndarray | None = None,
) -> _Problem:
    """The registration and gauge: a problem at the nominal parameters (tool_position: the
    probe frame's known origin in the flange frame, FitOptions.tool_position: the gauge's
    frame, the first 6-DoF probe's or the first SMR's, is moved there)."""
    x0 = np.zeros(len(model.parameters))
    try:
        flange = model.evaluate(rows.q, x0).poses
    except SingularConfigurationError as exc:
        if exc.pose is not None and 0 <= exc.pose < len(rows.labels):
            raise exc.named(rows.labels[exc.pose]) from None
        raise
    known = None
    if tool_T is not None:
        tool_position = np.asarray(tool_T, dtype=float)[:3, 3]
    if tool_position is not None and model.structure.tool:
        six = orientation_targets(rows)  # the gauge's frame: the first 6-DoF probe, or smr 0
        known = (six[0] if six else 0, np.asarray(tool_position, dtype=float).reshape(3))
    B, u = register_targets(flange, rows, known=known)
    gauge = choose_gauge(rows, u)
    R_probe = None
    if gauge.kind == "probe":
        sel = rows.target == gauge.frame[0]
        sel &= rows.has_orientation
        # R_M = R_B R_F R_T: the tool rotation as the average of R_F^T R_B^T R_M
        R_probe = project_to_rotation(
            np.einsum("nji,jk,nkl->il", flange[sel, :3, :3], B[:3, :3].T, rows.rotations[sel])
        )
    T, o = tool_from_offsets(u, gauge, R_probe)
    if not model.structure.tool:  # no tool parameters: the offsets carry the whole tool
        gauge = Gauge(gauge.kind, gauge.frame, np.ones_like(gauge.free), gauge.turns)
        if gauge.kind == "probe":
            gauge.free[gauge.frame[0]] = False
        T = transform_from_rt(np.eye(3) if R_probe is None else R_probe, np.zeros(3))
        o = u
    if not model.structure.base:  # measured in the robot's base frame
        B = np.eye(4)
    if base_T is not None:
        B = np.asarray(base_T, float)
    if tool_T is not None:
        T = np.asarray(tool_T, float)
    R0 = np.tile(np.eye(3), (len(rows.names), 1, 1))
    for t in np.flatnonzero(gauge.turns):
        # R_M = R_B R_F R_T R_t: each further probe's rotation as the average of its rows'
        sel = (rows.target == t) & rows.has_orientation
        R_FT = np.einsum("nij,jk->nik", flange[sel, :3, :3], T[:3, :3])
        R0[t] = project_to_rotation(
            np.einsum("nji,jk,nkl->il", R_FT, B[:3, :3].T, rows.rotations[sel])
        )
    turn = np.repeat(gauge.turns[:, None], 3, axis=1)
    return _Problem(model, rows, B, T, gauge.free, o, turn, R0)


def _identify_targets(model: Model, rows: Rows, options: FitOptions) -> Calibration:
    """The stages: registration and gauge (`_start`), the fit, the outlier rejection, the
    result."""
    n_meas = 3 * len(rows) + 3 * int(rows.has_orientation.sum())
    problem = _start(model, rows, options.base_T, options.tool_T, options.tool_position)
    x = problem.start()
    dropped: dict[str, str] = {}
    if options.start is not None:  # from another fit's solution (calib.fit.warm_start)
        from calib.fit.warm_start import warm_problem

        problem, x, dropped = warm_problem(problem, options.start, restricted)
        options = replace(options, start=None)
    n_par = len(problem.names)
    if n_meas < n_par:
        raise CalibError(
            f"{len(rows)} rows give {n_meas} measurement rows, fewer than the {n_par} "
            f"parameters of model {model.name} and the target offsets"
        )
    drop = (
        not bool(np.all(rows.has_orientation))
        if options.drop_unidentifiable is None
        else options.drop_unidentifiable
    )
    fit = _fit(problem, x, options, drop)
    fit.dropped = {**dropped, **fit.dropped}
    report = None
    if options.robust:
        fit, report = _reject_outliers(fit, rows, options, drop)
    return _calibration(fit, report, rows)


def _reject_outliers(
    fit: _Fit, rows: Rows, options: FitOptions, drop: bool
) -> tuple[_Fit, RobustReport]:
    """Iterative rejection (calib.fit.robust.reject_iteratively) on scores scaled by each row's
    sigma: refit without the rows above the threshold until the rejected set is stable. The
    last fit (its residuals those of every row) and the report."""
    W = _weights(rows)
    k = np.where(rows.has_orientation, 6, 3)

    def score(f: _Fit) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        problem = replace(f.problem, rows=rows)
        r = problem.evaluate(f.x, False)[0]
        if options.rejection != "neighbours":
            return r, np.sum((r * W) ** 2, axis=1), k
        nm = len(problem.model.parameters)
        probe = problem.model.evaluate(
            rows.q, f.x[:nm], base_T=problem.base_T, tool_T=problem.tool_T
        ).poses
        lever = np.einsum("nij,nj->ni", probe[:, :3, :3], problem.offsets(f.x)[rows.target])
        near, _ = neighbour_scores(rows.q, r, W, lever)
        return r, blunder_scores(near, np.sum((r * W) ** 2, axis=1), k, options.alpha), k

    def refit(f: _Fit, kept: np.ndarray) -> _Fit:
        new = _fit(replace(f.problem, rows=rows.subset(kept)), f.x, options, drop)
        new.dropped = {**f.dropped, **new.dropped}
        return new

    done = reject_iteratively(
        fit, score, refit, options.alpha, options.max_rounds, "rows",
        "the sigma columns / --noise-mm",
    )  # fmt: skip
    done.fit.residuals = done.residuals
    return done.fit, done.report(options.alpha, lambda i: rows.labels[i])


def _calibration(fit: _Fit, report: RobustReport | None, rows: Rows) -> Calibration:
    """The Calibration of a fit: the model's parameters and covariance (a-posteriori variance
    factor), the frames, every target's offset and std."""
    problem, x, history, cov = fit.problem, fit.x, fit.history, fit.cov
    nm, no = len(problem.model.parameters), int(problem.free.sum())
    o = problem.offsets(x)
    std = np.zeros_like(o)
    std[problem.free] = np.sqrt(np.diag(cov)[nm : nm + no])
    rstd = np.zeros_like(o)
    rstd[problem.turn] = np.sqrt(np.diag(cov)[nm + no :])
    R = problem.rotations(x)
    turned = np.asarray(problem.turn.any(axis=1), dtype=bool)
    targets = tuple(
        TargetOffset(
            name=nmx, offset=o[t], std=std[t],
            orientation=bool(np.any(rows.has_orientation[rows.target == t])),
            rotation=R[t] if turned[t] else None,
            rotation_std=rstd[t] if turned[t] else None,
        )
        for t, nmx in enumerate(rows.names)
    )  # fmt: skip
    sig_pos = float(np.median(rows.sigma[:, 3:]))
    sig_rot = float(np.median(rows.sigma[:, :3]))
    extra: dict[str, Any] = {
        "prior": fit.prior,
        "stopped": fit.stopped,
        "poorly_determined": fit.poor,
    }
    return Calibration(
        model=problem.model,
        x=x[:nm],
        cov=cov[:nm, :nm],
        base_T=problem.base_T,
        tool_T=problem.tool_T,
        iterations=len(history) - 1,
        converged=fit.converged,
        history=tuple(history),
        sigma_pos=sig_pos,
        sigma_rot=sig_rot,
        variance_factor=fit.variance_factor,
        n_poses=len(problem.rows),
        extra=extra,
        dropped=tuple(fit.dropped.items()),
        robust=report,
        residuals=fit.residuals,
        targets=targets,
    )


def identify_rows_dataset(model: Model, data: Any, options: FitOptions) -> Calibration:
    """fit_rows on a dataset, its rows without sigma columns weighted by the options'
    sigma_pos and sigma_rot (calib.fit.fit_dataset names its rejected rows)."""
    rows = rows_from_dataset(data, options.sigma_pos, options.sigma_rot)
    return fit_rows(model, rows, options)


@dataclass(frozen=True)
class FitJacobian:
    """The fit's linear problem at the start (nominal robot, registered frames and offsets):
    `names` the parameters (the model's, then the free target offsets'), `jacobian` (N, 6, P)
    of every row's predicted target pose [rotation; position], `weights` (N, 6) (1 / sigma; 0
    for the orientation rows of a row without one), and, as the fit decides, the parameters it
    `keeps` and those it drops with the reason (`dropped`)."""

    names: tuple[str, ...]
    jacobian: np.ndarray
    weights: np.ndarray
    keeps: tuple[str, ...]
    dropped: dict[str, str]

    @property
    def weighted(self) -> np.ndarray:
        """(N, 6, P) the Jacobian divided by each row's sigma."""
        return self.jacobian * self.weights[:, :, None]


def fit_jacobian(model: Model, rows: Rows, drop: bool | None = None) -> FitJacobian:
    """The fit's Jacobian of `rows` and the parameters it identifies. drop: drop what the rows
    cannot identify (default: when some row has no orientation, as identify_targets); else an
    IdentifiabilityError names what is missing."""
    names, J, W, Jw = _nominal_jacobian(model, rows)
    ident = analyse_matrix(Jw, names, rows=Jw.shape[0])
    kept, dropped = names, {}
    if not ident.full_rank:
        if not (not bool(np.all(rows.has_orientation)) if drop is None else drop):
            raise IdentifiabilityError(
                f"model {model.name}: the measurements identify only {ident.rank} of "
                f"{len(names)} parameters ({ident.describe()})"
            )
        kept, reasons = independent_columns(Jw, names, _order(model, names), ident.rank)
        dropped = dict(reasons)
    return FitJacobian(names, J, W, tuple(n for n in names if n in kept), dropped)


def analyse_rows(model: Model, rows: Rows) -> tuple[tuple[str, ...], Any]:
    """The parameters (the model's and the free target offsets') and their identifiability
    (calib.fit.identifiability.Identifiability) at the nominal robot and registered frames."""
    names, _, _, Jw = _nominal_jacobian(model, rows)
    return names, analyse_matrix(Jw, names, rows=Jw.shape[0])


def _nominal_jacobian(model: Model, rows: Rows):
    """The parameters' names, the Jacobian (N, 6, P) at the nominal robot and registered
    frames, the rows' weights (N, 6), and the weighted Jacobian's nonzero rows (M, P)."""
    problem = _start(model, rows, None, None)
    J = problem.evaluate(problem.start(), True)[2]
    assert J is not None
    W = _weights(rows)
    Jw = (J * W[:, :, None]).reshape(-1, J.shape[-1])
    return problem.names, J, W, Jw[np.any(Jw != 0, axis=1)]


def registered_nominal_rows(model: Model, rows: Rows, options: FitOptions) -> Calibration:
    """The nominal robot where fit_rows starts: every parameter at nominal, the base, the
    probe frame and every target's offset (and a further 6-DoF probe's rotation) as `_start`
    registers them on `rows` (`register_targets` and the gauge). A Calibration, so that it
    predicts like a fitted one (a baseline for held-out errors); zero covariance, variance
    factor NaN (nothing was fitted)."""
    problem = _start(model, rows, options.base_T, options.tool_T, options.tool_position)
    x = problem.start()
    nm = len(model.parameters)
    o, R = problem.offsets(x), problem.rotations(x)
    turned = np.asarray(problem.turn.any(axis=1), dtype=bool)
    targets = tuple(
        TargetOffset(
            name=name, offset=o[t], std=np.zeros(3),
            orientation=bool(np.any(rows.has_orientation[rows.target == t])),
            rotation=R[t] if turned[t] else None,
            rotation_std=np.zeros(3) if turned[t] else None,
        )
        for t, name in enumerate(rows.names)
    )  # fmt: skip
    return Calibration(
        model=model, x=x[:nm], cov=np.zeros((nm, nm)), base_T=problem.base_T,
        tool_T=problem.tool_T, iterations=0, converged=True, history=(),
        sigma_pos=float(np.median(rows.sigma[:, 3:])),
        sigma_rot=float(np.median(rows.sigma[:, :3])),
        variance_factor=math.nan, n_poses=len(rows), targets=targets,
    )  # fmt: skip

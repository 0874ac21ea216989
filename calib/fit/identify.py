"""Identification (Fig. 4): Gauss-Newton with Levenberg-Marquardt damping on the exact model.

Each iteration computes the passive angles from the exact closure and the analytic Jacobian at
the current parameters, weighs position and orientation rows by their measurement standard
deviations, and solves the column-scaled normal equations. A step that does not lower the cost
is retried with damping. The base and tool frames start from a rigid registration of the
measurements against the nominal robot, so a tracker metres away and turned any way needs no
hand-made guess; the base and tool parameters are then small corrections to those frames.

`identify` builds its `FitOptions` and `Measurements` once and runs the stages: `_set_up`
(`_frames`, the registration; `_pose_problem`, the weights), `_identifiable` (which parameters
the poses identify), `calib.fit.gauss_newton.iterate` (the one iteration, which calib.fit.targets
drives too), `calib.fit.gauss_newton.covariance`, then `_reject_outliers` around it.

The result, `Calibration`, and its PARAMS.json form are calib.fit.calibration; the rigid
registration (`register`, `pose_residuals`) is calib.fit.rigid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt

from calib.blas import one_blas_thread
from calib.errors import CalibError, IdentifiabilityError, SingularConfigurationError
from calib.fit.calibration import Calibration

# moved to calib.fit.calibration and calib.fit.rigid (issue 27, phase 2), importable from here
# for one release
from calib.fit.calibration import TargetOffset as TargetOffset
from calib.fit.calibration import load_calibration as load_calibration
from calib.fit.gauss_newton import (
    Normals,
    Prior,
    Solution,
    covariance,
    dense_normals,
    final_normals,
    iterate,
    scaled,
)
from calib.fit.identifiability import (
    SIGMA_POS,
    SIGMA_ROT,
    analyse_matrix,
    clearly_full_rank,
    weighted_matrix,
)
from calib.fit.models import Model
from calib.fit.normal_equations import (
    CHUNK_POSES,
    ChunkedNormals,
    Linearization,
    TermsCache,
    chunked_registration,
)
from calib.fit.prior import data_poorly_determined, make_prior, prior_report
from calib.fit.rigid import RegistrationSums, fit_residuals, pose_residuals, register
from calib.fit.robust import (
    ALPHA,
    REJECTIONS,
    blunder_scores,
    neighbour_scores,
    pose_scores,
    reject_iteratively,
)
from calib.robot import chain_batch
from calib.robot.kinematics import JointTerms, joint_terms, reframe


def _check_inputs(
    model: Model, q: np.ndarray, positions: np.ndarray, rotations: np.ndarray, has_rot: np.ndarray
) -> None:
    nj = len(model.robot.joints)
    n = q.shape[0] if q.ndim == 2 else -1
    if q.ndim != 2 or q.shape[1] != nj:
        raise CalibError(f"joints must have shape (N, {nj}), got {q.shape}")
    if positions.shape != (n, 3):
        raise CalibError(f"positions must have shape ({n}, 3), got {positions.shape}")
    if rotations.shape != (n, 3, 3):
        raise CalibError(f"rotations must have shape ({n}, 3, 3), got {rotations.shape}")
    if has_rot.shape != (n,):
        raise CalibError(f"has_orientation must have shape ({n},), got {has_rot.shape}")
    for what, arr in (("joints", q), ("positions", positions), ("rotations", rotations)):
        if np.isfinite(arr).all():
            continue
        bad = np.flatnonzero(~np.all(np.isfinite(arr.reshape(n, -1)), axis=1))
        raise CalibError(f"pose {bad[0]}: {what} contain NaN or inf")
    rows = 3 * n + 3 * int(np.sum(has_rot))
    if rows < len(model.parameters):
        raise CalibError(
            f"{n} poses give {rows} measurement rows, fewer than the {len(model.parameters)} "
            f"parameters of model {model.name}"
        )


@dataclass(frozen=True, eq=False)
class FitOptions:
    """How a fit runs: one object, built once, for identify(), its refits without the rejected
    poses, calib.fit.targets and calib.fit.fit_dataset (each keyword of identify() is a field).

    sigma_pos [m], sigma_rot [rad]: the measurement standard deviations (the weights and the
    outlier scores; calib.fit.targets takes them per row from its Rows instead).
    base_T / tool_T: fixed frames to start from (None: registered from the data when the model
    has base or tool parameters, identity otherwise); x0: the starting parameters (None:
    nominal).
    max_iterations, tolerance: Gauss-Newton stops when a step would lower the cost by less
    than `tolerance` of it (calib.fit.gauss_newton).
    robust, alpha, max_rounds: outlier rejection (calib.fit.robust) with upper-tail probability
    alpha, at most max_rounds refits; rejection: what a row's score measures (calib.fit.robust
    REJECTIONS: "neighbours", its disagreement with the rows near it; "misfit", its residual).
    tool_position: the probe frame's origin in the flange frame (3,) [m] from the adapter's
    drawing, for the registration where tool_T is not given: where the measurements leave
    the tool's translation undetermined, it takes that part from here (the rest, and the
    rotation, registered). A robot whose loops keep its flange level (a palletizer) needs it:
    there the probe's height along the flange's axis is the base's height at first order
    (docs/palletizers.md); elsewhere it changes nothing.
    drop_unidentifiable: leave parameters the data cannot identify at nominal (None: only when
    some pose has no orientation) instead of raising IdentifiabilityError.
    chunk: more poses than this are fitted by chunks (calib.fit.normal_equations).
    prior: a MAP fit, the chain's link deviations under the description's prior (calib.fit.prior);
    off in the library (the paper's plain least squares, which its reproductions check), on
    in `h4 calibrate` and `h4 crossvalidate` (`--prior none` turns it off there).
    start: a warm start (calib.fit.warm_start.Start: parameters by name, frames, the
    parameters left out from the start), in place of x0, base_T and tool_T.
    Raises CalibError for a non-positive sigma or chunk."""

    sigma_pos: float = SIGMA_POS
    sigma_rot: float = SIGMA_ROT
    base_T: np.ndarray | None = None
    tool_T: np.ndarray | None = None
    x0: npt.ArrayLike | None = None
    max_iterations: int = 50
    tolerance: float = 1e-10
    robust: bool = True
    alpha: float = ALPHA
    max_rounds: int = 20
    rejection: str = "neighbours"
    drop_unidentifiable: bool | None = None
    chunk: int = CHUNK_POSES
    prior: bool = False
    tool_position: np.ndarray | None = None
    start: Any = None

    def __post_init__(self) -> None:
        if not (self.sigma_pos > 0 and self.sigma_rot > 0):
            raise CalibError("sigma_pos and sigma_rot must be positive")
        if self.chunk < 1:
            raise CalibError(f"chunk must be at least 1 pose, got {self.chunk}")
        if self.rejection not in REJECTIONS:
            raise CalibError(
                f"unknown rejection {self.rejection!r} (rejections: {', '.join(REJECTIONS)})"
            )


@dataclass(frozen=True)
class Measurements:
    """What identify() fits: joints q (N, n) [rad], measured positions (N, 3) [m] and
    rotations (N, 3, 3) in the tracker frame (I where a pose has none), has_orientation (N,),
    labels: how messages name each pose (None: "pose i")."""

    q: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    has_orientation: np.ndarray
    labels: tuple[str, ...] | None = None

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def label(self, i: int) -> str:
        return self.labels[i] if self.labels is not None else f"pose {i}"

    def subset(self, idx: np.ndarray) -> Measurements:
        return Measurements(
            self.q[idx],
            self.positions[idx],
            self.rotations[idx],
            self.has_orientation[idx],
            None if self.labels is None else tuple(self.labels[i] for i in idx),
        )


def measurements(
    model: Model,
    q: npt.ArrayLike,
    positions: npt.ArrayLike,
    rotations: npt.ArrayLike | None = None,
    has_orientation: npt.ArrayLike | None = None,
    labels: Sequence[str] | None = None,
) -> Measurements:
    """identify()'s arrays as Measurements, checked against the model (CalibError: a shape, a
    NaN naming its pose, fewer measurement rows than parameters)."""
    q = np.asarray(q, dtype=float)
    P = np.asarray(positions, dtype=float)
    n = q.shape[0] if q.ndim >= 1 else 0
    R = np.tile(np.eye(3), (max(n, 0), 1, 1)) if rotations is None else np.asarray(rotations, float)
    has_rot = (
        np.full(n, rotations is not None)
        if has_orientation is None
        else np.asarray(has_orientation, dtype=bool)
    )
    _check_inputs(model, q, P, R, has_rot)
    return Measurements(q, P, R, has_rot, None if labels is None else tuple(labels))


def identify(
    model: Model,
    q: npt.ArrayLike,
    positions: npt.ArrayLike,
    rotations: npt.ArrayLike | None = None,
    *,
    has_orientation: npt.ArrayLike | None = None,
    sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
    base_T: np.ndarray | None = None,
    tool_T: np.ndarray | None = None,
    x0: npt.ArrayLike | None = None,
    max_iterations: int = 50,
    tolerance: float = 1e-10,
    labels: list[str] | None = None,
    robust: bool = True,
    alpha: float = ALPHA,
    drop_unidentifiable: bool | None = None,
    chunk: int = CHUNK_POSES,
) -> Calibration:
    """Identify `model` from measured probe poses.

    q: (N, 6) commanded joints [rad]; positions: (N, 3) [m] and rotations: (N, 3, 3) measured
    in the tracker frame; has_orientation: (N,) which rows carry a rotation (default: all if
    rotations are given). labels: how to name each pose in error messages (default "pose i").
    The other keywords are the fields of `FitOptions` (`fit` takes one directly).

    Converged when a Gauss-Newton step would lower the cost by less than `tolerance` of it;
    after a step that gained less than CHORD_FRACTION of the cost, that is judged with the
    previous point's Jacobian (a chord test, calib.fit.gauss_newton), and the final Jacobian is not
    computed.

    robust: reject outlying poses (`calib.fit.robust`: chi2 scores from sigma_pos / sigma_rot,
    upper-tail probability `alpha`), refitting until the rejected set is stable; the result's
    `robust` lists them. Costs nothing measurable when no pose is rejected.
    drop_unidentifiable: when the poses do not identify every parameter, leave the dependent
    ones at nominal (the result's `dropped` says which and why) instead of raising
    IdentifiabilityError; default: only when some pose has no orientation (positions alone
    never identify the tool orientation). The parameters kept are chosen in model order, the
    tool's rotations (theta/alpha/beta of the last two frames) last, each kept if it is
    independent of those kept before it.

    chunk: more poses than this are fitted `chunk` at a time (calib.fit.normal_equations): the
    normal equations are summed over chunks and only the inputs and residuals are kept, so
    the memory does not grow with the Jacobian (16 KiB per pose) but with the inputs.

    The fit runs with one BLAS thread: its matrices are thin (6N x P, P < 60), where threads
    gain little, and on a busy machine their spinning made a 90-pose fit up to 10x slower.
    """
    options = FitOptions(
        sigma_pos=sigma_pos, sigma_rot=sigma_rot, base_T=base_T, tool_T=tool_T, x0=x0,
        max_iterations=max_iterations, tolerance=tolerance, robust=robust, alpha=alpha,
        drop_unidentifiable=drop_unidentifiable, chunk=chunk,
    )  # fmt: skip
    data = measurements(model, q, positions, rotations, has_orientation, labels)
    return fit(model, data, options)


def fit(model: Model, data: Measurements, options: FitOptions) -> Calibration:
    """identify() on Measurements with FitOptions: the fit, then the outlier rejection (each
    refit from the last fit). With `options.start` from there (calib.fit.warm_start). The
    compiled kernels are loaded first for a large campaign (calib.robot.chain_batch)."""
    chain_batch.use_kernels_for(len(data))
    dropped: tuple[tuple[str, str], ...] = ()
    if options.start is not None:
        from calib.fit.warm_start import applied

        model, options, dropped = applied(model, options)
        if options.base_T is None or options.tool_T is None:  # registered as from nominal
            nominal = registered_nominal(model, data, options)
            options = replace(options, base_T=nominal.base_T, tool_T=nominal.tool_T)
    with one_blas_thread():
        cal = _identify(model, data, options)
        if dropped:
            cal = replace(cal, dropped=tuple({**dict(dropped), **dict(cal.dropped)}.items()))
        if options.robust:
            cal = _reject_outliers(cal, data, options)
        return cal


# --- the fit's stages -------------------------------------------------------------------------


def _identify(model: Model, data: Measurements, options: FitOptions) -> Calibration:
    """identify() without outlier rejection, with whatever BLAS threading is in force: set-up
    (registration, weights, the first Jacobian), the identifiable parameters, Gauss-Newton,
    the result with its covariance."""
    problem, x, start = _set_up(model, data, options)
    problem, x, start, normals, dropped = _identifiable(
        problem, x, start, options.drop_unidentifiable
    )
    prior = make_prior(model.robot, problem.model.parameters) if options.prior else None
    solution = iterate(problem, x, start, normals, options.max_iterations, options.tolerance, prior)
    return _calibration(problem, solution, dropped, prior)


def _calibration(
    problem: _PoseProblem,
    solution: Solution,
    dropped: tuple[tuple[str, str], ...],
    prior: Prior | None = None,
) -> Calibration:
    """The result: the solution, its covariance (calib.fit.gauss_newton.covariance, with the
    prior), the frames, the weights' sigma, the dropped parameters, the residuals of the poses
    fitted, what the prior held (calib.fit.prior) and why the iteration stopped."""
    normals = final_normals(problem, solution)
    cov, variance_factor = covariance(normals, solution.cost, problem.rows, prior)
    names = problem.model.parameters
    report = prior_report(problem.model.robot, names, solution.x, prior, normals, cov,
                          variance_factor)  # fmt: skip
    return Calibration(
        model=problem.model,
        x=solution.x,
        cov=cov,
        base_T=problem.base_T,
        tool_T=problem.tool_T,
        iterations=solution.steps,
        converged=solution.converged,
        history=solution.history,
        sigma_pos=problem.sigma[0],
        sigma_rot=problem.sigma[1],
        variance_factor=variance_factor,
        n_poses=len(problem.data),
        dropped=dropped,
        residuals=solution.r,
        extra={
            "prior": report,
            "stopped": solution.reason,
            "poorly_determined": data_poorly_determined(normals, variance_factor, names),
        },
    )


# the Jacobian at a point: (N, 6, P), or by chunks its normal equations
_Jacobian: TypeAlias = "np.ndarray | Linearization"
# a point of the fit: residuals (N, 6), weighted residuals, the Jacobian (None: not taken)
_Point: TypeAlias = "tuple[np.ndarray, np.ndarray, _Jacobian | None]"


@dataclass(frozen=True)
class _PoseProblem:
    """identify's least squares (a calib.fit.gauss_newton.Problem): the model's parameters against
    the measured probe poses in the frames base_T, tool_T, each row weighted by row_w (N, 6)
    (0 where nothing was measured). With `chunks` the Jacobian is its normal equations summed
    over chunks of poses (a Linearization), else the whole (N, 6, P)."""

    model: Model
    data: Measurements
    base_T: np.ndarray
    tool_T: np.ndarray
    row_w: np.ndarray
    sigma: tuple[float, float]  # (position [m], orientation [rad])
    rows: int  # measurement rows
    floor: float  # a cost at rounding level of the measured coordinates
    chunks: ChunkedNormals | None
    terms: JointTerms | None = None  # the joints' share of every evaluation (not by chunks)

    @property
    def has_orientation(self) -> np.ndarray:
        return self.data.has_orientation

    @property
    def n_rows(self) -> int:
        return self.rows

    def evaluate(self, x: np.ndarray, jac: bool) -> _Point:
        if self.chunks is not None:
            if not jac:
                r, rw = self.chunks.residual(self.model, x)
                return r, rw, None
            r, lin = self.chunks.linearize(self.model, x)
            return r, lin.rw, lin
        d = self.data
        ev = self.model.evaluate(
            d.q, x, base_T=self.base_T, tool_T=self.tool_T, jacobian=jac, terms=self.terms
        )
        r = fit_residuals(ev.poses, d.positions, d.rotations)
        return r, r * self.row_w, ev.jacobian

    def normals(self, J: _Jacobian) -> Normals:
        if isinstance(J, Linearization):
            assert self.chunks is not None
            chunks = self.chunks
            return scaled(J.N.copy(), lambda rw: chunks.gradient(J, rw))
        return dense_normals(J, self.row_w)

    def weighted(self, J: _Jacobian) -> np.ndarray:
        """The weighted Jacobian (rows, P) for the identifiability analysis, or by chunks a
        factor R of it (R^T R = Jw^T Jw) with the same singular values."""
        if isinstance(J, Linearization):
            assert self.chunks is not None
            return self.chunks.factor(J)
        return weighted_matrix(J, self.sigma[0], self.sigma[1], self.has_orientation)


def _set_up(
    model: Model, data: Measurements, options: FitOptions
) -> tuple[_PoseProblem, np.ndarray, _Point]:
    """The problem and its starting point: x0 (default nominal), the frames (`_frames`), the
    residuals and Jacobian there. By chunks: the registration from sums of each chunk's poses
    (calib.fit.rigid.RegistrationSums; no pass where nothing is registered), whose joint
    terms every pass takes; else one evaluation serves the registration and the first step,
    with the joints' share of the evaluations computed once (`joint_terms`)."""
    x = np.zeros(len(model.parameters)) if options.x0 is None else np.array(options.x0, float)
    if len(data) > options.chunk:
        by_chunk: TermsCache = {}
        try:
            base_T, tool_T = _frames_by_chunks(model, data, options, x, by_chunk)
            problem = _pose_problem(model, data, options, base_T, tool_T, None)
            assert problem.chunks is not None
            problem.chunks.adopt_terms(model, by_chunk)
            return problem, x, problem.evaluate(x, True)
        except SingularConfigurationError as exc:
            raise _relabel(exc, data.label) from None
    terms = joint_terms(model.structure, data.q)
    try:
        start = model.evaluate(data.q, x, jacobian=True, terms=terms)
    except SingularConfigurationError as exc:
        raise _relabel(exc, data.label) from None
    base_T, tool_T = _frames(model, data, options, start.poses)
    problem = _pose_problem(model, data, options, base_T, tool_T, terms)
    assert start.jacobian is not None
    poses, J = reframe(start.poses, start.jacobian, base_T, tool_T)
    r = fit_residuals(poses, data.positions, data.rotations)
    return problem, x, (r, r * problem.row_w, J)


def _registers(model: Model, options: FitOptions) -> bool:
    """Whether `_frames` registers (a frame not given, and base parameters)."""
    return (options.base_T is None or options.tool_T is None) and bool(model.structure.base)


def _frames_by_chunks(
    model: Model, data: Measurements, options: FitOptions, x: np.ndarray,
    terms: TermsCache | None = None,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """`_frames` from the registration's sums of the poses at x, `options.chunk` at a time
    (their joint terms kept in `terms`; no pass where nothing is registered)."""
    d = data
    sums = (
        chunked_registration(model, x, d.q, d.positions, d.rotations, d.has_orientation,
                             options.chunk, terms)
        if _registers(model, options) else None
    )  # fmt: skip
    return _frames(model, data, options, sums)


def _frames(
    model: Model, data: Measurements, options: FitOptions,
    flange: np.ndarray | RegistrationSums | None,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The base and tool frames to fit in: the options' where given, else a registration of
    the measurements against the flange poses (N, 4, 4), or from their sums, when the model
    has base parameters (identity otherwise), the tool identity when it has no tool
    parameters."""
    base_T, tool_T = options.base_T, options.tool_T
    if base_T is None or tool_T is None:
        if _registers(model, options):
            known = _known_tool_position(model, options)
            if isinstance(flange, RegistrationSums):
                B, T = flange.register(tool_position=known)
            else:
                assert flange is not None  # (poses, or sums, wherever `_registers`)
                B, T = register(flange, data.positions, data.rotations, data.has_orientation,
                                tool_position=known)  # fmt: skip
        else:
            B, T = np.eye(4), np.eye(4)
        if not model.structure.tool:
            T = np.eye(4)
        base_T = B if base_T is None else base_T
        tool_T = T if tool_T is None else tool_T
    return np.asarray(base_T, dtype=float), np.asarray(tool_T, dtype=float)


def _known_tool_position(model: Model, options: FitOptions) -> np.ndarray | None:
    """What the registration takes the tool's undetermined translation from: a given tool_T's,
    else FitOptions.tool_position (None without tool parameters: the tool is the flange)."""
    if not model.structure.tool:
        return None
    if options.tool_T is not None:
        return np.asarray(options.tool_T, dtype=float)[:3, 3]
    return options.tool_position


def _pose_problem(
    model: Model,
    data: Measurements,
    options: FitOptions,
    base_T: np.ndarray,
    tool_T: np.ndarray,
    terms: JointTerms | None,
) -> _PoseProblem:
    """The weights (1 / sigma per row, 0 for the rotation of a pose without one), the number
    of measurement rows, the rounding floor of the cost, the chunks (when there are no joint
    terms: more poses than a chunk)."""
    n = len(data)
    sigma_pos, sigma_rot = options.sigma_pos, options.sigma_rot
    w = np.array([1 / sigma_rot] * 3 + [1 / sigma_pos] * 3)
    row_w = np.tile(w, (n, 1))
    row_w[~data.has_orientation, :3] = 0.0
    rows = 3 * n + 3 * int(np.sum(data.has_orientation))
    # residuals at rounding level of the measured coordinates: nothing left to fit
    coordinate = max(1.0, float(np.abs(data.positions).max()))
    floor = 0.5 * rows * (64 * np.finfo(float).eps * coordinate / sigma_pos) ** 2
    d = data
    chunks = (
        ChunkedNormals(d.q, d.positions, d.rotations, row_w, base_T, tool_T, options.chunk,
                       fit_residuals)
        if terms is None else None
    )  # fmt: skip
    return _PoseProblem(
        model, data, base_T, tool_T, row_w, (sigma_pos, sigma_rot), rows, floor, chunks, terms
    )


def _identifiable(
    problem: _PoseProblem, x: np.ndarray, start: _Point, drop: bool | None
) -> tuple[_PoseProblem, np.ndarray, _Point, Normals, tuple[tuple[str, str], ...]]:
    """The parameters the poses identify, and the normal equations at the start. All of them
    when the scaled normal matrix is clearly well conditioned or the SVD analysis finds full
    rank; else with `drop` (default: when some pose has no orientation) the independent ones
    of `identifiable_subset`, the others left at nominal and returned with their reasons;
    else IdentifiabilityError."""
    r, rw, J = start
    assert J is not None
    normals = problem.normals(J)
    if clearly_full_rank(normals.A, normals.chol):
        return problem, x, start, normals, ()
    model = problem.model
    Jw = problem.weighted(J)
    ident = analyse_matrix(Jw, model.parameters, rows=problem.rows)
    if ident.full_rank:
        return problem, x, start, normals, ()
    if drop is None:  # positions alone never identify the tool's orientation
        drop = not bool(np.all(problem.has_orientation))
    if not drop:
        raise IdentifiabilityError(
            f"model {model.name}: the pose set identifies only {ident.rank} of "
            f"{len(model.parameters)} parameters ({ident.describe()})"
        )
    kept, dropped = identifiable_subset(Jw, model, ident.rank)
    sel = [model.parameters.index(n) for n in kept]
    problem = replace(problem, model=Model(model.name, model.structure, kept))
    J = J.restrict(sel) if isinstance(J, Linearization) else J[:, :, sel]
    normals = problem.normals(J)
    if not clearly_full_rank(normals.A, normals.chol):
        check = analyse_matrix(problem.weighted(J), kept, rows=problem.rows)
        if not check.full_rank:  # pragma: no cover - the subset is independent by design
            raise IdentifiabilityError(
                f"model {model.name}: no identifiable subset found ({check.describe()})"
            )
    return problem, x[sel], (r, rw, J), normals, dropped


# --- outlier rejection ------------------------------------------------------------------------


def _reject_outliers(cal: Calibration, data: Measurements, options: FitOptions) -> Calibration:
    """Iterative rejection (calib.fit.robust.reject_iteratively) around a first fit `cal` of all
    poses, on their chi2 scores by the fit's sigma_pos and sigma_rot; each refit starts from
    the last fit's frames and parameters, and the parameters any fit dropped stay named."""

    w = np.tile([1 / options.sigma_rot] * 3 + [1 / options.sigma_pos] * 3, (len(data), 1))
    w[~data.has_orientation, :3] = 0.0

    def score(c: Calibration) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        assert c.residuals is not None
        s2, k = pose_scores(c.residuals, data.has_orientation, c.sigma_pos, c.sigma_rot)
        if options.rejection == "neighbours":
            near, _ = neighbour_scores(data.q, c.residuals, w, np.zeros((len(data), 3)))
            s2 = blunder_scores(near, s2, k, options.alpha)
        return c.residuals, s2, k

    def refit(c: Calibration, kept: np.ndarray) -> Calibration:
        start = replace(options, base_T=c.base_T, tool_T=c.tool_T, x0=c.x)
        new = _identify(c.model, data.subset(kept), start)
        dropped = {**dict(c.dropped), **dict(new.dropped)}
        residuals = _residuals_at(new, data, options.chunk)  # of every pose
        return replace(new, dropped=tuple(dropped.items()), residuals=residuals)

    done = reject_iteratively(cal, score, refit, options.alpha, options.max_rounds)
    return replace(done.fit, robust=done.report(options.alpha, data.label))


def _residuals_at(cal: Calibration, data: Measurements, chunk: int) -> np.ndarray:
    """(N, 6) residuals of every pose at the calibration, `chunk` poses at a time."""
    out = np.empty((len(data), 6))
    for start in range(0, len(data), chunk):
        sl = slice(start, start + chunk)
        out[sl] = pose_residuals(cal.predict(data.q[sl]), data.positions[sl], data.rotations[sl])
    return out


def tool_rotation_parameters(model: Model) -> list[str]:
    """The tool's rotations: theta, alpha, beta of the last chain frame and of the tool frame
    (what positions of one point cannot identify), in model order."""
    s = model.structure
    last = s.chain[-1].name
    tool_links = {last, s.chain[-2].name} if s.tool else {last}
    return [
        n for n in model.parameters if n.rpartition("_")[0] in ("theta", "alpha", "beta")
        and n.rpartition("_")[2] in tool_links
    ]  # fmt: skip


def identifiable_subset(
    Jw: np.ndarray, model: Model, rank: int | None = None, rtol: float = 1e-6
) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...]]:
    """The parameters of `model` that a weighted Jacobian Jw (rows, P) identifies, and the
    others with the reason each is dropped.

    Greedy in model order with the tool's rotations (theta, alpha, beta of the last chain frame
    and of the tool frame) last: a parameter is kept when its unit column keeps a part of norm
    above `rtol` outside the span of those kept before it. `rank`, when known, caps the count.
    """
    names = model.parameters
    rotational = tool_rotation_parameters(model)
    order = [n for n in names if n not in rotational] + rotational
    return independent_columns(Jw, names, order, rank, rtol)


def independent_columns(
    Jw: np.ndarray,
    names: Sequence[str],
    order: Sequence[str],
    rank: int | None = None,
    rtol: float = 1e-6,
) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...]]:
    """identifiable_subset's greedy on columns `names` of Jw, tried in `order`."""
    names = tuple(names)
    cols = {n: Jw[:, names.index(n)] for n in names}
    scale = max(float(np.linalg.norm(c)) for c in cols.values()) or 1.0
    basis: list[np.ndarray] = []
    kept: list[str] = []
    reasons: dict[str, str] = {}
    for n in order:
        c = cols[n]
        norm = float(np.linalg.norm(c))
        if norm <= 1e-9 * scale:
            reasons[n] = "no effect on these measurements"
            continue
        u = c / norm
        for _ in range(2):  # Gram-Schmidt, twice for orthogonality
            for b in basis:
                u = u - (b @ u) * b
        rest = float(np.linalg.norm(u))
        if rest > rtol and (rank is None or len(kept) < rank):
            basis.append(u / rest)
            kept.append(n)
            continue
        K = np.stack([cols[m] / np.linalg.norm(cols[m]) for m in kept], axis=1)
        coef = np.linalg.lstsq(K, c / norm, rcond=None)[0]
        partners = [kept[i] for i in np.argsort(-np.abs(coef)) if abs(coef[i]) > 1e-3][:4]
        reasons[n] = "a combination of " + ", ".join(partners) if partners else "dependent"
    keep = tuple(n for n in names if n in kept)
    return keep, tuple((n, reasons[n]) for n in names if n in reasons)


def _relabel(exc: SingularConfigurationError, label: Any) -> SingularConfigurationError:
    """The error with its pose named by label(pose) (the file's row), where it names one."""
    if exc.pose is None:
        return exc
    try:
        return exc.named(label(exc.pose))
    except (ValueError, IndexError):
        return exc


def registered_nominal(model: Model, data: Measurements, options: FitOptions) -> Calibration:
    """The nominal robot where fit() starts: every parameter at nominal, the base and tool
    frames as `_frames` registers them on `data` (`register`, by chunks from the sums, or the
    options' frames). A
    Calibration, so that it predicts like a fitted one (a baseline for held-out errors);
    its covariance is zero and its variance factor NaN (nothing was fitted)."""
    x = np.zeros(len(model.parameters))
    try:
        base_T, tool_T = (
            _frames_by_chunks(model, data, options, x) if len(data) > options.chunk
            else _frames(model, data, options, model.evaluate(data.q, x).poses)
        )  # fmt: skip
    except SingularConfigurationError as exc:
        raise _relabel(exc, data.label) from None
    return Calibration(
        model=model, x=x, cov=np.zeros((x.size, x.size)), base_T=base_T, tool_T=tool_T,
        iterations=0, converged=True, history=(), sigma_pos=options.sigma_pos,
        sigma_rot=options.sigma_rot, variance_factor=math.nan, n_poses=len(data),
    )  # fmt: skip

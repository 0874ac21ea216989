"""The one Gauss-Newton iteration with Levenberg-Marquardt damping of every fit.

`calib.fit.identify` (one probe, the whole Jacobian or its normal equations by chunks) and
`calib.fit.targets` (several targets, their offsets stacked after the model's parameters) each
state their least squares as a `Problem`: weighted residuals and a Jacobian at a parameter
vector, and the column-scaled normal equations of that Jacobian. `iterate` drives any of them:

- the step solves the scaled normal equations (through their Cholesky factor); a step that
  does not lower the cost is retried with damping (x10 each time, /10 after a success);
- converged when a step is predicted to gain less than `tolerance` of the cost, at rounding
  level, or the residuals are at rounding level of the measured coordinates (`floor`);
- after a step that gained less than CHORD_FRACTION of the cost, the next point's Jacobian is
  not computed: the previous one with the new residual predicts what another step would gain
  (a chord test), and only when that is something is the Jacobian taken there after all.

`covariance` is the parameters' covariance at the solution with the a-posteriori variance
factor (chi2 over the degrees of freedom).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.linalg import lapack

from calib.errors import SingularConfigurationError

CHORD_FRACTION = 0.1  # steps gaining less than this fraction of the cost end with the chord test
MAX_DAMPING = 1e8  # beyond this no step lowers the cost: the fit stops where it is


@dataclass(frozen=True)
class Iteration:
    """One Gauss-Newton iteration: cost (half the weighted sum of squares) before the step,
    RMS position [m] and orientation [rad] residuals, damping used, scaled step norm."""

    iteration: int
    cost: float
    rms_position: float
    rms_orientation: float
    mean_position: float
    damping: float
    step: float


@dataclass(frozen=True)
class Normals:
    """Column-scaled normal equations at a point: A = D^-1 Jw^T Jw D^-1 with D the column
    norms `norms` of the weighted Jacobian Jw, A's lower Cholesky factor (None when A is not
    positive definite), and the gradient rw -> Jw^T rw of weighted residuals (unscaled)."""

    A: np.ndarray
    norms: np.ndarray
    chol: np.ndarray | None
    gradient: Callable[[np.ndarray], np.ndarray]


class Problem(Protocol):
    """A weighted least squares the iteration can drive: `floor`, a cost at rounding level of
    the measured coordinates; `has_orientation` (N,), which of the N residual rows (N, 6)
    [rotation; position] carry a rotation (for the progress shown in the history)."""

    @property
    def floor(self) -> float: ...

    @property
    def has_orientation(self) -> np.ndarray: ...

    def evaluate(self, x: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray, Any]:
        """Residuals r (N, 6) at x, the weighted ones rw, and (jac) the Jacobian in whatever
        form `normals` takes, else None. Raises SingularConfigurationError."""
        ...

    def normals(self, J: Any) -> Normals: ...


def dense_normals(J: np.ndarray, row_w: np.ndarray) -> Normals:
    """The scaled normal equations of a whole Jacobian J (N, 6, P) with row weights (N, 6)."""
    Jw = J.reshape(-1, J.shape[-1]) * row_w.reshape(-1, 1)
    A = Jw.T @ Jw

    def gradient(rw: np.ndarray) -> np.ndarray:
        return Jw.T @ rw.reshape(-1)

    return scaled(A, gradient)


def scaled(A: np.ndarray, gradient: Callable[[np.ndarray], np.ndarray]) -> Normals:
    """Normals from an unscaled normal matrix A (scaled in place) and its gradient."""
    norms = np.sqrt(np.diag(A)).copy()
    norms[norms == 0] = 1.0
    A /= np.outer(norms, norms)
    return Normals(A, norms, _cholesky(A), gradient)


@dataclass(frozen=True)
class Solution:
    """Where `iterate` ended: x, its residuals r (N, 6) and weighted rw, the cost there; J:
    the Jacobian at x (None when the chord test ended the fit, or the last step was taken
    without one); `normals`: the last normal equations built (at x, or after the chord test
    at the point before); the accepted steps and the history."""

    x: np.ndarray
    r: np.ndarray
    rw: np.ndarray
    cost: float
    J: Any
    normals: Normals
    converged: bool
    steps: int
    history: tuple[Iteration, ...]


@dataclass(frozen=True)
class _Trial:
    """A step that lowered the cost: the scaled step, the new point's residuals, weighted
    residuals, Jacobian (None: not taken) and cost."""

    step: np.ndarray
    r: np.ndarray
    rw: np.ndarray
    J: Any
    cost: float


def iterate(
    problem: Problem,
    x: np.ndarray,
    start: tuple[np.ndarray, np.ndarray, Any],
    normals: Normals,
    max_iterations: int,
    tolerance: float,
) -> Solution:
    """Gauss-Newton / Levenberg-Marquardt from x, whose residuals, weighted residuals and
    Jacobian are `start` and normal equations `normals` (module docstring)."""
    r, rw, J = start
    cost = 0.5 * float(np.sum(rw**2))
    progress = _Progress(problem.has_orientation)
    floor = problem.floor

    def gains_nothing(predicted: float, cost: float) -> bool:
        return bool(predicted <= tolerance * cost or predicted <= 1e-30 or cost <= floor)

    damping, steps, converged = 0.0, 0, False
    while steps < max_iterations:
        if steps and J is not None:
            normals = problem.normals(J)
        g = normals.gradient(rw) / normals.norms
        if J is None:  # the chord test: the previous point's Jacobian, the residual here
            step = _solve(normals.A, normals.chol, g)
            if gains_nothing(_predicted_gain(normals.A, step, g), cost):
                converged = True
                progress.record(steps, cost, r, damping, 0.0)
                break
            J = problem.evaluate(x, True)[2]
            continue  # the loop's head builds the normal equations at x
        trial, damping, converged = _damped_step(
            problem, x, normals, g, cost, damping, gains_nothing
        )
        if trial is None:
            progress.record(steps, cost, r, damping, 0.0)
            break
        progress.record(steps, cost, r, damping, float(np.linalg.norm(trial.step)))
        steps += 1
        x = x + trial.step / normals.norms
        r, J, rw, cost = trial.r, trial.J, trial.rw, trial.cost
        damping = damping / 10.0 if damping > 1e-6 else 0.0
    else:
        progress.record(steps, cost, r, damping, 0.0)
    return Solution(x, r, rw, cost, J, normals, converged, steps, tuple(progress.history))


def _damped_step(
    problem: Problem,
    x: np.ndarray,
    normals: Normals,
    g: np.ndarray,
    cost: float,
    damping: float,
    gains_nothing: Callable[[float, float], bool],
) -> tuple[_Trial | None, float, bool]:
    """The step from x, damped more until it lowers the cost: the trial (None when no step
    gains anything, or none lowers the cost up to MAX_DAMPING), the damping, converged."""
    A = normals.A
    while damping <= MAX_DAMPING:
        step = (
            _solve(A + damping * np.diag(np.diag(A)), None, g)
            if damping
            else _solve(A, normals.chol, g)
        )
        predicted = _predicted_gain(A, step, g)
        if gains_nothing(predicted, cost):
            return None, damping, True
        # A step that gains a large part of the cost moves far enough that the next one needs
        # a Jacobian there; after a smaller one, the chord test may end the fit with the
        # residual alone.
        want_jac = predicted > CHORD_FRACTION * cost
        try:
            r, rw, J = problem.evaluate(x + step / normals.norms, want_jac)
            cost_new = 0.5 * float(np.sum(rw**2))
        except SingularConfigurationError:
            cost_new = math.inf
        if cost_new <= cost:
            return _Trial(step, r, rw, J, cost_new), damping, False
        damping = max(1e-6, damping * 10.0)
    return None, damping, False


def _predicted_gain(A: np.ndarray, step: np.ndarray, g: np.ndarray) -> float:
    """The cost's decrease the linear model predicts for a scaled step."""
    return float(step @ g - 0.5 * step @ (A @ step))


class _Progress:
    """The history of an iteration: cost and residual statistics per step."""

    def __init__(self, has_orientation: np.ndarray) -> None:
        self.has_rot = has_orientation
        self.all_rot = bool(has_orientation.all())
        self.n_rot = int(np.sum(has_orientation))
        self.history: list[Iteration] = []

    def record(self, k: int, cost: float, r: np.ndarray, damping: float, step: float) -> None:
        n = r.shape[0]
        rp = r[:, 3:]
        pos2 = np.einsum("ij,ij->i", rp, rp)
        rr = r[:, :3] if self.all_rot else r[self.has_rot, :3]
        self.history.append(
            Iteration(
                iteration=k,
                cost=cost,
                rms_position=math.sqrt(float(pos2.sum()) / n),
                rms_orientation=math.sqrt(float(np.vdot(rr, rr)) / self.n_rot)
                if self.n_rot
                else 0.0,
                mean_position=float(np.sqrt(pos2).sum()) / n,
                damping=damping,
                step=step,
            )
        )


def final_normals(problem: Problem, solution: Solution) -> Normals:
    """The normal equations for the covariance at the solution. After the chord test they are
    the previous point's: they differ from the ones here by the Jacobian's change over a step
    too small to gain anything, which no statistic resolves. Without convergence the last ones
    were built before the last step: they are built anew at x."""
    if solution.converged:
        return solution.normals
    J = solution.J if solution.J is not None else problem.evaluate(solution.x, True)[2]
    return problem.normals(J)


def covariance(normals: Normals, cost: float, rows: int) -> tuple[np.ndarray, float]:
    """The parameters' covariance (P, P) and the a-posteriori variance factor chi2 / (rows -
    P) (chi2 = 2 cost), from the scaled normal equations."""
    A, chol, norms = normals.A, normals.chol, normals.norms
    dof = max(rows - len(norms), 1)
    variance_factor = 2.0 * cost / dof
    cov = variance_factor * _inverse(A, chol) / np.outer(norms, norms)
    return cov, variance_factor


def _cholesky(A: np.ndarray) -> np.ndarray | None:
    """The lower Cholesky factor of a symmetric matrix (LAPACK, no checks: it is called per
    iteration on a small matrix), None when it is not positive definite."""
    c, info = lapack.dpotrf(A, lower=1, clean=0)
    return c if info == 0 else None


def _solve(A: np.ndarray, chol: np.ndarray | None, b: np.ndarray) -> np.ndarray:
    """A^-1 b, through A's Cholesky factor when there is one; least squares for a singular A."""
    if chol is not None:
        x, info = lapack.dpotrs(chol, b, lower=1)
        if info == 0:
            return x
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=None)[0]


def _inverse(A: np.ndarray, chol: np.ndarray | None) -> np.ndarray:
    """A^-1 for a symmetric A, through its Cholesky factor when there is one; the
    pseudo-inverse of a singular A (no finite std in some direction)."""
    if chol is not None:
        inv, info = lapack.dpotrs(chol, np.eye(A.shape[0]), lower=1)  # faster than dpotri
        if info == 0:
            return 0.5 * (inv + inv.T)
    try:
        return np.linalg.inv(A)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(A)

"""The one Levenberg-Marquardt iteration of every fit, on the exact model's Jacobian.

`calib.fit.identify` (one probe, the whole Jacobian or its normal equations by chunks) and
`calib.fit.targets` (several targets, their offsets stacked after the model's parameters) each
state their least squares as a `Problem`: weighted residuals and a Jacobian at a parameter
vector, and the column-scaled normal equations of that Jacobian. `iterate` drives any of them,
optionally with a Gaussian `Prior` on the parameters (a MAP fit: calib.fit.prior says which
parameters get one and how wide). Its stages:

- `_system`: the column-scaled normal equations with the prior's precision on the diagonal
  and its pull in the gradient;
- `_stopping`: converged when the undamped (Gauss-Newton) step would gain less than
  `tolerance` of the cost, at rounding level, or the residuals are at rounding level of the
  measured coordinates (`floor`); or when that step moves every parameter by less than
  STEP_FRACTION of its standard deviation (a long, flat valley: the remaining steps would
  wander along directions the data do not determine);
- `_damped_step`: Levenberg-Marquardt in trust-region form (Nielsen's update): the velocity
  solves (A + mu diag(A)) v = g; the gain ratio rho (actual over predicted decrease) sets the
  next damping (mu * max(1/3, 1 - (2 rho - 1)^3) after a success, mu * nu, nu doubling,
  after a failure), so a good model of the cost lets the steps grow to full Gauss-Newton
  steps and a poor one shrinks them at once. The step is v plus half the geodesic
  acceleration (`_acceleration`, Transtrum & Sethna 2012): along a long curved valley (a
  narrow campaign) straight Gauss-Newton steps gain ~0.1% of the cost each and crept for
  hundreds of iterations; bent, they reach its end in a dozen;
- after a step that gained less than CHORD_FRACTION of the cost, the next point's Jacobian is
  not computed: the previous one with the new residual judges convergence (a chord test),
  and only when that fails is the Jacobian taken there after all.

`covariance` is the parameters' covariance at the solution with the a-posteriori variance
factor (chi2 over the degrees of freedom), the prior's information added when there is one.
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
INITIAL_DAMPING = 1e-6  # mu at the start, relative to the (scaled) diagonal
# the least damping (relative to the scaled diagonal, which is 1): at rounding level of it,
# so that the steps become Gauss-Newton steps even in the weakest direction of a narrow
# campaign (the scaled normal matrix's smallest eigenvalues are ~1e-12 there: a floor of
# 1e-12 halved every step in that direction, 32-40 iterations instead of 17-19 on
# tests/test_narrow_valley.py), yet above zero, where the update could no longer grow it
MIN_DAMPING = 1e-16
# converged when the Gauss-Newton step moves every parameter by less than this fraction of
# its standard deviation
STEP_FRACTION = 0.001
# the geodesic acceleration: its finite-difference step (of the velocity), and the largest
# ratio of its norm to the velocity's for a step to be tried
ACCELERATION_STEP = 0.1
ACCELERATION_RATIO = 0.75


@dataclass(frozen=True)
class Iteration:
    """One iteration: cost (half the weighted sum of squares, plus the prior's term) before
    the step, RMS position [m] and orientation [rad] residuals, damping mu used, scaled step
    norm, gain ratio of the accepted step (actual over predicted decrease; 0 when none)."""

    iteration: int
    cost: float
    rms_position: float
    rms_orientation: float
    mean_position: float
    damping: float
    step: float
    gain_ratio: float = 0.0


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
    [rotation; position] carry a rotation (for the progress shown in the history); `n_rows`,
    the measurement rows (for the degrees of freedom of the step criterion)."""

    @property
    def floor(self) -> float: ...

    @property
    def has_orientation(self) -> np.ndarray: ...

    @property
    def n_rows(self) -> int: ...

    def evaluate(self, x: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray, Any]:
        """Residuals r (N, 6) at x, the weighted ones rw, and (jac) the Jacobian in whatever
        form `normals` takes, else None. Raises SingularConfigurationError."""
        ...

    def normals(self, J: Any) -> Normals: ...


@dataclass(frozen=True)
class Prior:
    """A Gaussian prior on the parameters x (deviations from nominal): x_k ~ N(0, 1 /
    precision_k); precision 0 where a parameter has none. The fit minimises the data's cost
    plus 0.5 sum(precision x^2)."""

    precision: np.ndarray

    def cost(self, x: np.ndarray) -> float:
        return 0.5 * float(np.sum(self.precision * x**2))

    def select(self, idx: Any) -> Prior:
        return Prior(self.precision[idx])

    @property
    def active(self) -> bool:
        return bool(np.any(self.precision > 0))


def no_prior(n: int) -> Prior:
    return Prior(np.zeros(n))


def dense_normals(J: np.ndarray, row_w: np.ndarray) -> Normals:
    """The scaled normal equations of a whole Jacobian J (N, 6, P) with row weights (N, 6).
    A Jacobian kept parameter-major (`calib.robot.kinematics` writes it so: J's transpose is
    contiguous) is read as the (P, 6 N) matrix it is, without a copy (`weighted_rows`)."""
    Jwt = weighted_rows(J, row_w)
    if Jwt is not None:
        A = Jwt @ Jwt.T

        def gradient_t(rw: np.ndarray) -> np.ndarray:
            return Jwt @ rw.T.reshape(-1)

        return scaled(A, gradient_t)
    Jw = J.reshape(-1, J.shape[-1]) * row_w.reshape(-1, 1)
    A = Jw.T @ Jw

    def gradient(rw: np.ndarray) -> np.ndarray:
        return Jw.T @ rw.reshape(-1)

    return scaled(A, gradient)


def weighted_rows(J: np.ndarray, row_w: np.ndarray) -> np.ndarray | None:
    """The weighted Jacobian transposed, (P, 6 N) with column r * N + i the row r of pose i,
    when J (N, 6, P) is the transposed view of a contiguous (P, 6, N) array; None otherwise."""
    Jt = J.transpose(2, 1, 0)
    if not Jt.flags.c_contiguous:
        return None
    return (Jt * row_w.T).reshape(Jt.shape[0], -1)


def scaled(A: np.ndarray, gradient: Callable[[np.ndarray], np.ndarray]) -> Normals:
    """Normals from an unscaled normal matrix A (scaled in place) and its gradient."""
    norms = np.sqrt(np.diag(A)).copy()
    norms[norms == 0] = 1.0
    A /= np.outer(norms, norms)
    return Normals(A, norms, _cholesky(A), gradient)


@dataclass(frozen=True)
class Solution:
    """Where `iterate` ended: x, its residuals r (N, 6) and weighted rw, the data's cost there
    (without the prior's term, `prior_cost`); J: the Jacobian at x (None when the chord test
    ended the fit, or the last step was taken without one); `normals`: the last normal
    equations of the data built (at x, or after the chord test at the point before); the
    accepted steps, the history, and why it stopped (`reason`: "gain", "step", "floor",
    "damping", "iterations")."""

    x: np.ndarray
    r: np.ndarray
    rw: np.ndarray
    cost: float
    J: Any
    normals: Normals
    converged: bool
    steps: int
    history: tuple[Iteration, ...]
    prior_cost: float = 0.0
    reason: str = "gain"


@dataclass(frozen=True)
class _System:
    """The scaled system at a point: A with the prior (scaled), its Cholesky factor, the
    scaled gradient g (descent direction), the column norms, the data's scaled normal
    matrix and scaled gradient rw -> Jw^T rw / norms (for the geodesic acceleration)."""

    A: np.ndarray
    chol: np.ndarray | None
    g: np.ndarray
    norms: np.ndarray
    data_A: np.ndarray
    gradient: Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class _Trial:
    """A step that lowered the cost: the scaled step, the new point's residuals, weighted
    residuals, Jacobian (None: not taken), data cost, prior cost, gain ratio."""

    step: np.ndarray
    r: np.ndarray
    rw: np.ndarray
    J: Any
    cost: float
    prior_cost: float
    rho: float


def _system(normals: Normals, rw: np.ndarray, x: np.ndarray, prior: Prior) -> _System:
    """The damped step's system: the data's scaled normal equations plus the prior's
    precision (scaled by the column norms), the gradient with the prior's pull to 0."""
    norms = normals.norms

    def gradient(rw: np.ndarray) -> np.ndarray:
        return normals.gradient(rw) / norms

    g = gradient(rw)
    if not prior.active:
        return _System(normals.A, normals.chol, g, norms, normals.A, gradient)
    A = normals.A + np.diag(prior.precision / norms**2)
    g = g - prior.precision * x / norms
    return _System(A, _cholesky(A), g, norms, normals.A, gradient)


class _Stop:
    """The convergence tests at a point (module docstring): the Gauss-Newton step's predicted
    gain against the cost, and the step against each parameter's standard deviation (from the
    system's inverse and the variance factor of the data's cost over `dof`)."""

    def __init__(self, tolerance: float, floor: float, dof: int) -> None:
        self.tolerance, self.floor, self.dof = tolerance, floor, max(dof, 1)

    def gains_nothing(self, predicted: float, cost: float, data_cost: float) -> bool:
        return bool(
            predicted <= self.tolerance * cost or predicted <= 1e-30 or data_cost <= self.floor
        )

    def reason(self, system: _System, cost: float, data_cost: float) -> str | None:
        """Why the fit has converged here (None: it has not)."""
        step = _solve(system.A, system.chol, system.g)
        predicted = _predicted_gain(system.A, step, system.g)
        if data_cost <= self.floor:
            return "floor"
        if self.gains_nothing(predicted, cost, data_cost):
            return "gain"
        variance_factor = 2.0 * data_cost / self.dof
        std = np.sqrt(variance_factor * np.clip(np.diag(_inverse(system.A, system.chol)), 0, None))
        if np.all(np.abs(step) <= STEP_FRACTION * std):  # both scaled by the column norms
            return "step"
        return None


def iterate(
    problem: Problem,
    x: np.ndarray,
    start: tuple[np.ndarray, np.ndarray, Any],
    normals: Normals,
    max_iterations: int,
    tolerance: float,
    prior: Prior | None = None,
) -> Solution:
    """Levenberg-Marquardt from x, whose residuals, weighted residuals and Jacobian are
    `start` and normal equations `normals` (module docstring), with `prior` (None: none)."""
    r, rw, J = start
    prior = prior if prior is not None else no_prior(len(x))
    data_cost = 0.5 * float(np.sum(rw**2))
    prior_cost = prior.cost(x)
    progress = _Progress(problem.has_orientation)
    stop = _Stop(tolerance, problem.floor, problem.n_rows - len(x))
    mu, steps, reason = INITIAL_DAMPING, 0, None
    while steps < max_iterations:
        if steps and J is not None:
            normals = problem.normals(J)
        system = _system(normals, rw, x, prior)
        cost = data_cost + prior_cost
        reason = stop.reason(system, cost, data_cost)
        if reason is not None:
            progress.record(steps, cost, r, mu, 0.0)
            break
        if J is None:  # the chord test failed: the Jacobian here after all
            J = problem.evaluate(x, True)[2]
            continue  # the loop's head builds the normal equations at x
        trial, mu = _damped_step(problem, x, system, prior, cost, mu, rw)
        if trial is None:
            reason = "damping"
            progress.record(steps, cost, r, mu, 0.0)
            break
        progress.record(steps, cost, r, mu, float(np.linalg.norm(trial.step)), trial.rho)
        steps += 1
        x = x + trial.step / system.norms
        r, J, rw, data_cost, prior_cost = trial.r, trial.J, trial.rw, trial.cost, trial.prior_cost
    else:
        reason = "iterations"
        progress.record(steps, data_cost + prior_cost, r, mu, 0.0)
    return Solution(
        x, r, rw, data_cost, J, normals, reason in ("gain", "step", "floor"), steps,
        tuple(progress.history), prior_cost, reason,
    )  # fmt: skip


def _damped_step(
    problem: Problem,
    x: np.ndarray,
    system: _System,
    prior: Prior,
    cost: float,
    mu: float,
    rw: np.ndarray,
) -> tuple[_Trial | None, float]:
    """The step from x, damped by mu (relative to the diagonal) and retried with more
    damping until it lowers the cost: the trial (None when none does up to MAX_DAMPING) and
    the damping for the next iteration from the gain ratio (Nielsen's update). Each step is
    the damped Gauss-Newton velocity v plus half the geodesic acceleration (`_acceleration`);
    v alone where the acceleration is more than ACCELERATION_RATIO of v (then no more than
    rounding: near the solution, where v is small, or beyond what the model can bend)."""
    A, g = system.A, system.g
    diagonal = np.diag(np.diag(A))
    nu = 2.0
    while mu <= MAX_DAMPING:
        damped = A + mu * diagonal
        v = _solve(damped, None, g)
        predicted = _predicted_gain(A, v, g)
        if predicted <= 1e-30 * max(cost, 1e-300):  # damped to nothing
            return None, mu
        a = _acceleration(problem, x, system, damped, v, rw)
        if a is not None and np.linalg.norm(a) <= ACCELERATION_RATIO * np.linalg.norm(v):
            v_step = v + 0.5 * a
        else:
            v_step = v
        trial = _try(problem, x, system, prior, v_step, cost, predicted)
        if trial is not None and trial.rho > 0.0:
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * trial.rho - 1.0) ** 3)
            return trial, max(mu, MIN_DAMPING)
        mu *= nu
        nu *= 2.0
    return None, mu


def _try(
    problem: Problem,
    x: np.ndarray,
    system: _System,
    prior: Prior,
    step: np.ndarray,
    cost: float,
    predicted: float,
) -> _Trial | None:
    """The point x + step (scaled), its costs and gain ratio; None at a singular
    configuration. A step gaining a large part of the cost moves far enough that the next
    one needs a Jacobian there; after a smaller one the chord test may end the fit."""
    x_new = x + step / system.norms
    try:
        r, rw, J = problem.evaluate(x_new, predicted > CHORD_FRACTION * cost)
    except SingularConfigurationError:
        return None
    data_cost = 0.5 * float(np.sum(rw**2))
    prior_cost = prior.cost(x_new)
    rho = (cost - data_cost - prior_cost) / predicted
    return _Trial(step, r, rw, J, data_cost, prior_cost, rho)


def _acceleration(
    problem: Problem,
    x: np.ndarray,
    system: _System,
    damped: np.ndarray,
    v: np.ndarray,
    rw: np.ndarray,
) -> np.ndarray | None:
    """The geodesic acceleration (Transtrum & Sethna 2012) of the scaled step v: the
    residuals' second directional derivative along v by a finite difference of step h,
    f_vv = (2 / h) ((f(x + h v) - f(x)) / h - J v), f = -rw, projected as the step is:
    a = -(A + mu D)^-1 J^T f_vv (scaled). It bends the step along a curved valley, where
    Gauss-Newton's straight steps gain a little each. None at a singular configuration."""
    h = ACCELERATION_STEP
    try:
        rw_h = problem.evaluate(x + h * v / system.norms, False)[1]
    except SingularConfigurationError:
        return None
    gradient = system.gradient
    jt_fvv = (2.0 / h) * ((gradient(rw) - gradient(rw_h)) / h - system.data_A @ v)
    return -_solve(damped, None, jt_fvv)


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

    def record(
        self, k: int, cost: float, r: np.ndarray, damping: float, step: float, rho: float = 0.0
    ) -> None:
        n = r.shape[0]
        rp = r[:, 3:]
        pos2 = np.einsum("ij,ij->i", rp, rp)
        # contiguous (np.vdot of the strided (N, 3) view took 5x its copy: 0.05 us per pose of
        # a 100,000-pose fit; the same sum bit for bit)
        rr = np.ascontiguousarray(r[:, :3]) if self.all_rot else r[self.has_rot, :3]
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
                gain_ratio=rho,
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


def covariance(
    normals: Normals, cost: float, rows: int, prior: Prior | None = None
) -> tuple[np.ndarray, float]:
    """The parameters' covariance (P, P) and the a-posteriori variance factor chi2 / (rows -
    P) (chi2 = 2 cost, the data's), from the scaled normal equations. With a prior, the
    posterior covariance: (Jw^T Jw / vf + precision)^-1, i.e. vf (Jw^T Jw + vf precision)^-1."""
    A, chol, norms = normals.A, normals.chol, normals.norms
    dof = max(rows - len(norms), 1)
    variance_factor = 2.0 * cost / dof
    if prior is not None and prior.active:
        A = A + np.diag(variance_factor * prior.precision / norms**2)
        chol = _cholesky(A)
    cov = variance_factor * _inverse(A, chol) / np.outer(norms, norms)
    return cov, variance_factor


def data_covariance(normals: Normals, variance_factor: float) -> np.ndarray:
    """The covariance the data alone give (no prior): vf (Jw^T Jw)^-1, the pseudo-inverse
    where they do not determine a direction."""
    return (
        variance_factor * _inverse(normals.A, normals.chol) / np.outer(normals.norms, normals.norms)
    )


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


SMALL_STEP = 1e-6  # [rad, m] small_least_squares' central differences' step
SMALL_ITERATIONS = 50
# [rad, m] a Gauss-Newton step this small is taken without the cost's test, and ends the fit:
# the cost's rounding (about 1e-12 of it with a tracker metres away) decides whether it lowers
# the cost, so the test rejected it and damped steps dithered for four more iterations (h4
# check on 100,000 rows: 171 residual evaluations, 75 now), ending where the rounding left them
SMALL_FINAL = 1e-9


def small_least_squares(residual: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """The least squares of residual(x) from x near its minimum, for a handful of parameters
    (`calib.fit.rigid.refine`'s 12 frame corrections): Gauss-Newton steps on a
    central-difference Jacobian, damped (Levenberg) only where a step would raise the cost,
    until a step moves no parameter by more than 1e-13 (rad, m) or no step lowers the cost;
    a Gauss-Newton step of at most SMALL_FINAL is the last, taken as it is. Not scipy's
    least_squares: its import was a seventh of `h4 check`'s start-up (issue 29)."""
    r = residual(x)
    cost = float(r @ r)
    for _ in range(SMALL_ITERATIONS):
        J = np.empty((r.size, x.size))
        for k in range(x.size):
            dx = np.zeros_like(x)
            dx[k] = SMALL_STEP
            J[:, k] = (residual(x + dx) - residual(x - dx)) / (2 * SMALL_STEP)
        A, g = J.T @ J, J.T @ r
        step = np.linalg.lstsq(A, -g, rcond=None)[0]
        if np.max(np.abs(step)) <= SMALL_FINAL:
            return x + step
        damping = 0.0
        while True:
            if damping:
                step = np.linalg.lstsq(A + damping * np.diag(np.diag(A)), -g, rcond=None)[0]
            r_new = residual(x + step)
            cost_new = float(r_new @ r_new)
            if cost_new <= cost or damping > 1e6:
                break
            damping = max(10.0 * damping, 1e-6)
        if cost_new > cost:  # no step lowers the cost: the minimum, to rounding
            return x
        x, r, cost = x + step, r_new, cost_new
        if np.max(np.abs(step)) <= 1e-13:
            return x
    return x

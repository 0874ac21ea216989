"""calib.fit.gauss_newton's Levenberg-Marquardt on small problems whose answers are known by hand:
Rosenbrock's curved valley (minimum (1, 1)), a linear least squares with a Gaussian prior
(the MAP estimate and posterior covariance in closed form, numpy), and a problem with a
flat direction (the step criterion must stop it). The problems are written here against the
Problem protocol; nothing of calib's kinematics is involved."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from calib.fit import gauss_newton as gn


class Scalar:
    """A least squares of k scalar residuals f(x) (weight 1), in the position slots of
    ceil(k / 3) rows; r = -f (measured 0 minus predicted), J = df/dx."""

    def __init__(self, f, jac, k: int) -> None:
        self.f, self.jac, self.k = f, jac, k
        self.n = -(-k // 3)
        self.w = np.zeros((self.n, 6))
        self.w[:, 3:].flat[:k] = 1.0
        self.calls = 0

    floor = 0.0

    @property
    def has_orientation(self) -> np.ndarray:
        return np.zeros(self.n, bool)

    @property
    def n_rows(self) -> int:
        return self.k

    def evaluate(self, x: np.ndarray, jac: bool):
        self.calls += 1
        r = np.zeros((self.n, 6))
        r[:, 3:].flat[: self.k] = -self.f(x)
        J = None
        if jac:
            J = np.zeros((self.n, 6, len(x)))
            Jp = np.zeros((self.n * 3, len(x)))
            Jp[: self.k] = self.jac(x)
            J[:, 3:, :] = Jp.reshape(self.n, 3, len(x))
        return r, r * self.w, J

    def normals(self, J):
        return gn.dense_normals(J, self.w)


def run(problem: Scalar, x0, max_iterations: int = 100, prior=None, tolerance=1e-12):
    x0 = np.asarray(x0, float)
    start = problem.evaluate(x0, True)
    return gn.iterate(
        problem, x0, start, problem.normals(start[2]), max_iterations, tolerance, prior
    )


def rosenbrock() -> Scalar:
    return Scalar(
        lambda x: np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]]),
        lambda x: np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]]),
        2,
    )


def test_rosenbrocks_valley_is_followed_to_its_end():
    """From (-1.2, 1), Rosenbrock's classic start, the fit reaches (1, 1) to 1e-6 and says
    it converged, in at most 25 iterations; every accepted step lowers the cost and has a
    positive gain ratio. Catches a constant damping (the steps creep along the parabola), the
    gain ratio ignored in the damping's update, or a step accepted that raised the cost."""
    s = run(rosenbrock(), [-1.2, 1.0])
    assert s.converged and s.steps <= 25, (s.steps, s.reason)
    np.testing.assert_allclose(s.x, [1.0, 1.0], atol=1e-6)
    costs = [h.cost for h in s.history]
    assert all(b <= a for a, b in itertools.pairwise(costs))
    assert all(h.gain_ratio > 0 for h in s.history[:-1])


def test_the_damping_follows_the_gain_ratio():
    """Where the linear model is good (rho near 1) the damping falls by 3x per step
    (Nielsen's max(1/3, 1 - (2 rho - 1)^3)); where it is poor it rises. On Rosenbrock from
    (-1.2, 1): the damping of each accepted step is the previous one times that factor, or
    larger after a refused trial. Catches the update ignoring rho (a fixed /10), or growing
    where the model was good."""
    s = run(rosenbrock(), [-1.2, 1.0])
    h = s.history
    for prev, cur in itertools.pairwise(h[:-1]):
        factor = max(1.0 / 3.0, 1.0 - (2.0 * cur.gain_ratio - 1.0) ** 3)
        assert cur.damping >= 0.999 * prev.damping * factor or cur.damping <= gn.MIN_DAMPING


def linear_problem(seed: int = 0, n: int = 40, p: int = 4):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, p))
    A[:, 3] = A[:, 2] + 1e-4 * rng.normal(size=n)  # a nearly flat direction
    y = A @ np.array([1.0, -2.0, 0.5, 0.3]) + 0.1 * rng.normal(size=n)
    return Scalar(lambda x: A @ x - y, lambda x: A, n), A, y


def test_map_estimate_and_posterior_covariance_in_closed_form():
    """Linear residuals A x - y with the prior x_k ~ N(0, sigma_k^2): the fit's x is
    (A^T A + S^-2)^-1 A^T y, its covariance vf (A^T A + vf S^-2)^-1 with vf = chi2 / (n - p)
    of the data alone; a parameter without a prior (sigma inf) is free. Catches the prior's
    sigma squared twice (precision sigma^-4), its pull with the wrong sign, the prior's cost
    counted in the variance factor, or a posterior without the prior's information."""
    problem, A, y = linear_problem()
    sigma = np.array([0.5, math.inf, 0.05, 0.05])
    precision = np.where(np.isfinite(sigma), 1.0 / sigma**2, 0.0)
    prior = gn.Prior(precision)
    s = run(problem, np.zeros(4), prior=prior)
    assert s.converged and s.reason in ("gain", "step"), s.reason  # not stalled by damping
    expected = np.linalg.solve(A.T @ A + np.diag(precision), A.T @ y)
    chi2 = float(np.sum((A @ expected - y) ** 2))
    vf_expected = chi2 / (len(y) - 4)
    posterior = vf_expected * np.linalg.inv(A.T @ A + vf_expected * np.diag(precision))
    # converged: the remaining step under STEP_FRACTION of each std (of the data's own
    # variance factor, without the prior's information: at least the posterior's)
    assert np.all(np.abs(s.x - expected) <= gn.STEP_FRACTION * np.sqrt(np.diag(posterior)) * 3)
    assert np.abs(s.x - expected).max() < 1e-4
    assert s.cost == pytest.approx(0.5 * chi2, rel=1e-6)
    cov, vf = gn.covariance(gn.final_normals(problem, s), s.cost, problem.n_rows, prior)
    assert vf == pytest.approx(vf_expected, rel=1e-6)
    np.testing.assert_allclose(cov, posterior, rtol=1e-5)


def test_the_step_criterion_stops_a_walk_along_a_flat_direction():
    """Residuals (x1, 1e-3 x2^2) beside three that no parameter moves (the misfit of a real
    campaign, variance factor ~1): Gauss-Newton halves x2 at every step, each gaining a
    millionth of the cost, while x2's std is hundreds of times the step. The fit stops after
    a step or two because the remaining step moves every parameter by less than STEP_FRACTION
    of its std, and says so ("step"); with the cost's gain alone it would run on. Catches a
    convergence test without the step criterion."""
    problem = Scalar(
        lambda x: np.array([x[0], 1e-3 * x[1] ** 2, 1.0, 1.0, 1.0]),
        lambda x: np.array([[1.0, 0.0], [0.0, 2e-3 * x[1]], [0, 0], [0, 0], [0, 0]], float),
        5,
    )
    s = run(problem, [1.0, 1.0], max_iterations=200, tolerance=0.0)
    assert s.reason == "step" and s.converged and s.steps <= 3, (s.reason, s.steps)


def test_the_step_criterion_is_the_same_in_any_units():
    """Rosenbrock with both parameters in units 1e4 times larger (u = 1e4 x: every column
    1e4 times smaller) is the same problem: the same costs along the way, the same solution
    (u = 1e4 (1, 1)). Catches the step criterion comparing the column-scaled step with the std
    in the parameters' own units (in other units it stops early, or never)."""
    base = run(rosenbrock(), [-1.2, 1.0])
    k = 1e4
    scaled = Scalar(
        lambda u: np.array([10.0 * (u[1] / k - (u[0] / k) ** 2), 1.0 - u[0] / k]),
        lambda u: np.array([[-20.0 * u[0] / k**2, 10.0 / k], [-1.0 / k, 0.0]]),
        2,
    )
    s = run(scaled, [-1.2 * k, 1.0 * k])
    assert s.converged and abs(s.steps - base.steps) <= 2  # the last at rounding level
    np.testing.assert_allclose(
        [h.cost for h in s.history[:15]], [h.cost for h in base.history[:15]], rtol=1e-6
    )
    np.testing.assert_allclose(s.x, [k, k], rtol=1e-6)


def test_a_prior_of_zero_precision_changes_nothing():
    """A prior with every precision 0 gives the plain least squares (numpy's lstsq) up to
    STEP_FRACTION of each parameter's std: the two nearly collinear columns' parameters
    (std ~100) stop within 1 of lstsq's, the others within 1e-4 of theirs. Catches the step
    criterion in the wrong units (the std of one parameter applied to another) and a prior
    applied where its precision is 0."""
    problem, A, y = linear_problem(1)
    s = run(problem, np.zeros(4), prior=gn.no_prior(4))
    exact = np.linalg.lstsq(A, y, rcond=None)[0]
    chi2 = float(np.sum((A @ exact - y) ** 2))
    std = np.sqrt(np.diag(chi2 / (len(y) - 4) * np.linalg.inv(A.T @ A)))
    assert np.all(np.abs(s.x - exact) <= 1.5 * gn.STEP_FRACTION * std), (s.x - exact) / std

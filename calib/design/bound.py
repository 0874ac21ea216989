"""The optimal approximate design (`design_bound`): the best any choice of the candidates could
score, as weights over them (multiplicative updates, then a barrier Newton), the bound an exact
selection is compared against. Split from calib.design.selection (issue 27, phase 2).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

from calib.blas import single_blas_thread
from calib.design.criteria import CandidateSet, check_criterion
from calib.errors import CalibError

# ---------------------------------------------------------------------------------------------
# Optimal approximate design: a lower bound on the `validation` criterion of every selection


@dataclass(frozen=True)
class DesignBound:
    """The optimal approximate design of a candidate pool for the `validation` criterion and
    the bound it certifies for every selection from the pool (`design_bound`).

    Variances are in the units of the weight W: [mm^2] from `design_bound` (the square of the
    `validation` criterion). weights: (N,) design weights over the candidates (0 where
    infeasible), sum 1. value: phi(weights) = trace(W M(weights)^-1), the variance of the
    design per configuration (K configurations spread by these weights: value / K); at least
    phi*, the optimum. lower_bound: certified phi* >= lower_bound = value^2 / max_sensitivity.
    max_sensitivity: max_i d_i(weights), d_i = trace(W M^-1 M_i M^-1) (equivalence theorem:
    max_i d_i = phi exactly at the optimum). gap: 1 - lower_bound / value, the relative
    certificate. iterations: multiplicative + Newton iterations. support: indices of the
    candidates with weight >= 1e-6.
    """

    weights: np.ndarray
    value: float
    lower_bound: float
    max_sensitivity: float
    gap: float
    iterations: int
    support: np.ndarray

    def variance_bound(self, k: float) -> float:
        """The least variance any k configurations from the pool can have: lower_bound / k."""
        return self.lower_bound / k

    def rms_bound(self, k: float) -> float:
        """The least `validation` criterion value (sqrt of the variance) of k configurations."""
        return math.sqrt(self.variance_bound(k))

    def min_configurations(self, target_variance: float) -> float:
        """The fewest configurations any selection from the pool needs for a variance of at
        most target_variance (for a target RMS error e, pass e**2): lower_bound / target, a
        real number (round up for a count)."""
        if not (math.isfinite(target_variance) and target_variance > 0):
            raise CalibError(f"target variance must be a positive number, got {target_variance!r}")
        return self.lower_bound / target_variance


_DESIGN_PRUNE = 1e-6  # multiplicative phase: drop candidates below this fraction of the top weight
_DESIGN_KEEP = 3e-2  # Newton phase: start from the candidates above this fraction of it


def _design_stats(
    blocks: np.ndarray, W: np.ndarray, w: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """phi(w) = trace(W M^-1), d_i = trace(W M^-1 M_i M^-1) (n,), M^-1 and G = M^-1 W M^-1,
    M = sum_i w_i B_i^T B_i. Raises LinAlgError when M is not positive definite."""
    n, r, P = blocks.shape
    Bf = blocks.reshape(n * r, P)
    M = Bf.T @ (Bf * np.repeat(w, r)[:, None])
    Mi = scipy.linalg.cho_solve(scipy.linalg.cho_factor(M, lower=True), np.eye(P))
    Mi = 0.5 * (Mi + Mi.T)
    G = Mi @ W @ Mi
    phi = float(np.sum(W * Mi))
    d = np.sum((Bf @ G) * Bf, axis=1).reshape(n, r).sum(axis=1)
    return phi, d, Mi, G


def _barrier_newton(
    blocks: np.ndarray, W: np.ndarray, w0: np.ndarray, mu_final: float, max_steps: int
) -> tuple[np.ndarray, int]:
    """Minimise phi(w) on the simplex over a few candidates (s, r, P): Newton's method on
    phi(w) / phi(w0) - mu sum_i log w_i with sum(w) = 1, mu from 1e-3 / s down to mu_final by
    factors of 10 (the barrier leaves a relative gap of at most s mu). Returns the weights
    (all > 0) and the Newton steps taken."""
    s, r, P = blocks.shape
    Bf = blocks.reshape(s * r, P)
    w = np.maximum(w0, 1e-3 / s)
    w /= w.sum()
    Wn = W / _design_stats(blocks, W, w)[0]

    def barrier(v: np.ndarray, mu: float) -> float:
        try:
            return _design_stats(blocks, Wn, v)[0] - mu * float(np.sum(np.log(v)))
        except np.linalg.LinAlgError:
            return math.inf

    mu = max(1e-3 / s, mu_final)
    steps = 0
    while steps < max_steps:
        for _ in range(50):
            if steps >= max_steps:
                break
            steps += 1
            phi, d, Mi, G = _design_stats(blocks, Wn, w)
            # Hessian: d2 phi / dw_i dw_j = 2 trace(G M_i M^-1 M_j), blockwise from the stacks
            H = 2.0 * ((Bf @ G @ Bf.T) * (Bf @ Mi @ Bf.T)).reshape(s, r, s, r).sum(axis=(1, 3))
            g = -d - mu / w
            cho = scipy.linalg.cho_factor(H + np.diag(mu / w**2), lower=True)
            a, b = scipy.linalg.cho_solve(cho, g), scipy.linalg.cho_solve(cho, np.ones(s))
            p = b * (a.sum() / b.sum()) - a  # the Newton step that keeps sum(w) = 1
            decrement = -float(g @ p)
            if decrement < 1e-12:
                break
            neg = p < 0
            t = min(1.0, 0.99 * float(np.min(-w[neg] / p[neg]))) if neg.any() else 1.0
            f0 = phi - mu * float(np.sum(np.log(w)))
            while t > 1e-12 and barrier(w + t * p, mu) > f0 - 0.25 * t * decrement:
                t *= 0.5
            if t <= 1e-12:
                break
            w = np.maximum(w + t * p, 1e-300)
            w /= w.sum()
        if mu <= mu_final:
            break
        mu = max(mu / 10.0, mu_final)
    return w, steps


@single_blas_thread
def design_bound_matrix(
    blocks: npt.ArrayLike,
    W: npt.ArrayLike,
    *,
    tolerance: float = 1e-4,
    multiplicative: int = 200,
    max_rounds: int = 30,
    add: int = 50,
) -> DesignBound:
    """The L-optimal approximate design over candidate blocks (N, r, P), M_i = B_i^T B_i, for
    the weight W (P, P): weights w >= 0, sum 1, minimising phi(w) = trace(W M(w)^-1), M(w) =
    sum_i w_i M_i, until the certified relative gap is at most `tolerance`. Variances come
    out in the units of W. See `design_bound` for what it bounds and why.

    Algorithm: the multiplicative algorithm (w_i <- w_i d_i / phi; Silvey, Titterington and
    Torsney 1978) finds the support, then Newton's method with a log barrier on the simplex
    restricted to it, adding the candidates the certificate finds violated (d_i > phi, column
    generation) until the gap is small. Raises CalibError when the candidates do not identify
    every parameter (sum of M_i singular), or for a weight that is not positive semidefinite.
    """
    B = np.asarray(blocks, dtype=float)
    Wm = np.asarray(W, dtype=float)
    if B.ndim != 3 or Wm.shape != (B.shape[2], B.shape[2]):
        raise CalibError(
            f"design bound: expected blocks (N, r, P) and a (P, P) weight, got {B.shape} "
            f"and {Wm.shape}"
        )
    N, P = B.shape[0], B.shape[2]
    if not (np.all(np.isfinite(B)) and np.all(np.isfinite(Wm))):
        raise CalibError("design bound: the candidate blocks or the weight are not finite")
    if not (0 < tolerance < 1):
        raise CalibError(f"design bound: tolerance must be in (0, 1), got {tolerance!r}")
    Wm = 0.5 * (Wm + Wm.T)
    ev = np.linalg.eigvalsh(np.einsum("nrp,nrq->pq", B, B)) if N else np.zeros(P)
    if N == 0 or ev[0] <= 1e-12 * max(ev[-1], 1e-300):
        rank = int(np.sum(ev > 1e-12 * max(ev[-1], 1e-300)))
        raise CalibError(
            f"design bound: the {N} candidates do not identify every parameter (their "
            f"information has rank {rank} of {P}): no design on them has a finite variance"
        )
    evw = np.linalg.eigvalsh(Wm)
    if evw[0] < -1e-10 * max(abs(evw[-1]), 1e-300):
        raise CalibError("design bound: the weight W is not positive semidefinite")
    w = np.full(N, 1.0 / N)
    phi, d, _, _ = _design_stats(B, Wm, w)
    if phi <= 0:
        return DesignBound(w, 0.0, 0.0, 0.0, 0.0, 0, np.arange(N))
    iterations = 0
    # Multiplicative phase, on a working set that drops the candidates whose weight has
    # vanished (the certificate below brings back any it wrongly dropped).
    active, wa = np.arange(N), w.copy()
    for it in range(multiplicative):
        if it % 20 == 19:
            keep = wa >= _DESIGN_PRUNE * wa.max()
            active, wa = active[keep], wa[keep] / wa[keep].sum()
        pa, da, _, _ = _design_stats(B[active], Wm, wa)
        if da.max() - pa <= 0.1 * tolerance * da.max():
            break
        wa = wa * (da / pa)
        wa /= wa.sum()
        iterations += 1
    w = np.zeros(N)
    w[active] = wa
    phi, d, _, _ = _design_stats(B, Wm, w)
    # Newton phase on the support, growing it by the violated candidates.
    order = np.argsort(-w)
    S = np.flatnonzero(w >= _DESIGN_KEEP * w.max())
    while np.linalg.matrix_rank(B[S].reshape(-1, P)) < P:
        S = np.union1d(S, order[: 2 * S.size])
    for _ in range(max_rounds):
        if d.max() - phi <= tolerance * d.max():
            break
        top = np.argsort(-d)[:add]
        S = np.union1d(S, top[d[top] > phi])
        wS, steps = _barrier_newton(B[S], Wm, w[S], 0.1 * tolerance / S.size, 500)
        iterations += steps
        w = np.zeros(N)
        w[S] = wS
        phi, d, _, _ = _design_stats(B, Wm, w)
    dmax = float(d.max())
    lower = phi * phi / dmax  # = phi (1 - (dmax - phi) / dmax) >= 2 phi - dmax
    return DesignBound(
        weights=w,
        value=phi,
        lower_bound=lower,
        max_sensitivity=dmax,
        gap=1.0 - lower / phi,
        iterations=iterations,
        support=np.flatnonzero(w >= 1e-6),
    )


@single_blas_thread
def design_bound(
    cands: CandidateSet,
    criterion: str = "validation",
    *,
    tolerance: float = 1e-4,
) -> DesignBound:
    """The optimal approximate design of the feasible candidates for the `validation`
    criterion, and the certified lower bound it gives on the expected noise-only validation
    variance [mm^2] (the criterion squared) of ANY selection from the candidates.

    What it is. An approximate (continuous) design puts weights w_i >= 0, sum 1, on the
    feasible candidates; its information is M(w) = sum_i w_i M_i (M_i = A_i^T A_i, the scaled
    block of candidate i) and its variance phi(w) = 1e6 trace(W M(w)^-1) [mm^2], W the
    candidate set's `validation_weight`. phi is convex in w; the optimum phi* is computed to
    a certified relative `tolerance` (`design_bound_matrix`).

    Why it is a bound. K configurations S from the pool (repeats allowed) have information
    sum_S M_i = K M(w_S), w_S the design with weight 1/K on each, so their variance is
    phi(w_S) / K >= phi* / K: no selection of K configurations, by any method, has a
    `validation` criterion below sqrt(phi* / K), and matching a variance V needs
    K >= phi* / V (`DesignBound.min_configurations`). The computed design w certifies phi*
    from below: for any design v and any matrix X, with W = C C^T,
    trace(C^T M(v)^-1 C) >= 2 trace(X^T C) - trace(X^T M(v) X) >= 2 trace(X^T C) -
    max_i trace(X^T M_i X); X = t M(w)^-1 C, best t, gives phi(v) >= phi(w)^2 / max_i d_i(w),
    d_i(w) = trace(W M(w)^-1 M_i M(w)^-1) = -dphi/dw_i. This is at least the linear
    (Frank-Wolfe) bound phi(w) + min_i <grad phi, e_i - w> = 2 phi(w) - max_i d_i(w), and
    both equal phi* exactly when max_i d_i = phi (the equivalence theorem, Kiefer and
    Wolfowitz 1960 for D-optimality; for linear criteria Fedorov 1972, Theory of Optimal
    Experiments, ch. 2; Pukelsheim 1993, Optimal Design of Experiments, ch. 7 and 9).

    The bound holds for this pool, this model's scaled Jacobian, these measurement sigmas and
    this validation weight; model error is not in it. Raises CalibError for a criterion other
    than `validation`, and when the feasible candidates do not identify the model.
    """
    check_criterion(criterion)
    if criterion != "validation":
        raise CalibError(
            f"design bound: only the `validation` criterion is supported, got {criterion!r}"
        )
    feasible = np.flatnonzero(cands.feasible)
    if feasible.size < cands.min_configurations:
        raise CalibError(
            f"design bound: {feasible.size} feasible candidates cannot identify the "
            f"{len(cands.parameters)} parameters of model {cands.model.name}"
        )
    b = design_bound_matrix(
        cands.blocks[feasible], 1e6 * cands.validation_weight, tolerance=tolerance
    )
    w = np.zeros(cands.q.shape[0])
    w[feasible] = b.weights
    return dataclasses.replace(b, weights=w, support=feasible[b.support])

"""Outlier rejection for identification: which measured poses the tracker got wrong.

A pose's score is its squared residual in units of the measurement standard deviations, s2 = sum
over its rows of (r / sigma)^2, with k = 6 rows for a pose with orientation and 3 without; for a
correct model and Gaussian noise of the stated std it follows chi2(k) (a little less, by the
fraction of rows the fit absorbs). A pose is rejected when s2 exceeds the chi2(k) quantile of
`alpha` (1e-12 by default: 8.3 sigma for k = 6, 7.7 sigma for k = 3) times the robust variance
factor `v`: the median of s2 / median(chi2(k)) over the kept poses, corrected for the fitted
degrees of freedom, and never below 1. So the scale comes from the measurement std, and only
grows when the model leaves more than noise (a serial model on a real arm), where a std-based
threshold would reject good poses for the model's own error. The threshold is that high because
model error is heavy-tailed over the poses: at 1e-4 (5.3 sigma) the paper's Model 4 lost 4 and
Model 1 14 of 90 good testbed rows, and Model 4 predicted worse; tracker blunders worth
rejecting are mm-sized, tens of sigma (tests/test_robust.py).

Iterative rejection, not an M-estimator: fit, score every pose, reject the ones above the
threshold, refit from there, until the rejected set no longer changes (poses may come back).
A clean pose set costs one score computation on the residuals the fit already has. The loop is
`reject_iteratively`, shared by calib.fit.identify (poses, scored by one sigma_pos / sigma_rot) and
calib.fit.targets (rows, scored by each row's own sigma): each passes its scoring and its refit.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np
import scipy.special

from calib.errors import CalibError

ALPHA = 1e-12
# what a row's score measures: "neighbours", its disagreement with the rows near it in joint
# space and the other targets of its configuration (`neighbour_scores`); "misfit", its
# residual alone (the model fits it worse than the rest: a sweep's end too)
REJECTIONS = ("neighbours", "misfit")


@dataclass(frozen=True)
class Rejection:
    """A pose the robust fit rejected. index: 0-based in the data given to identify();
    label: how messages name it (e.g. "row 12 (pose_id 10)"); row: the line in its file and
    pose_id, when known; position_mm / orientation_deg: its residual at the final fit
    (orientation None without one); score: sqrt(s2 / threshold), > 1 for a rejected pose."""

    index: int
    label: str
    position_mm: float
    orientation_deg: float | None
    score: float
    row: int | None = None
    pose_id: str | None = None

    def to_dict(self) -> dict[str, object]:
        return {
            "index": self.index,
            "row": self.row,
            "pose_id": self.pose_id,
            "label": self.label,
            "position_residual_mm": self.position_mm,
            "orientation_residual_deg": self.orientation_deg,
            "score": self.score,
        }


@dataclass(frozen=True)
class RobustReport:
    """What the rejection did: method, alpha, the variance factor v and the per-k thresholds
    (on s2), the number of refits, the rejected poses."""

    alpha: float
    variance_factor: float
    thresholds: dict[int, float]
    rounds: int
    rejected: tuple[Rejection, ...]
    stable: bool = True  # False: the rejected set still changed when the refits ran out

    def to_dict(self) -> dict[str, object]:
        return {
            "method": "iterative rejection on chi2 pose scores (calib.fit.robust)",
            "alpha": self.alpha,
            "variance_factor": self.variance_factor,
            "threshold_sigma": {
                str(k): math.sqrt(t * self.variance_factor) for k, t in self.thresholds.items()
            },
            "rounds": self.rounds,
            "stable": self.stable,
            "rejected": [r.to_dict() for r in self.rejected],
        }


def pose_scores(
    residuals: np.ndarray, has_orientation: np.ndarray, sigma_pos: float, sigma_rot: float
) -> tuple[np.ndarray, np.ndarray]:
    """Scores s2 (N,) of residuals (N, 6) [rotation; position] and their row counts k (N,)."""
    rp, rr = residuals[:, 3:], residuals[:, :3]
    pos = np.einsum("ij,ij->i", rp, rp) / sigma_pos**2
    rot = np.einsum("ij,ij->i", rr, rr) / sigma_rot**2
    s2 = pos + np.where(has_orientation, rot, 0.0)
    k = np.where(has_orientation, 6, 3)
    return s2, k


def neighbour_scores(
    q: np.ndarray, residuals: np.ndarray, weights: np.ndarray, lever: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Scores s2 (N,) and row counts k (N,) of how much each row disagrees with its
    neighbours: calib.fit.residual_scores.neighbour_scores on the residuals (N, 6) [rotation;
    position] weighted by `weights` (N, 6) (1 / sigma, 0 where not measured), lever (N, 3) [m] each
    target's offset from the probe. A smooth misfit (the model's own error growing along a
    sweep) is predicted by the rows around it, or uncertain at a sweep's end; a blunder among
    close neighbours, or one target of a configuration off its rigid fellows, is not. Where no
    smooth part helps (the regression chooses none), the scores are the residuals' own."""
    from calib.blas import one_blas_thread
    from calib.fit.residual import Rows
    from calib.fit.residual_scores import neighbour_scores as scores

    with one_blas_thread():
        s2, k, _ = scores(Rows(q, residuals, weights, lever))
    return s2, k


def blunder_scores(
    s2_neighbours: np.ndarray, s2_misfit: np.ndarray, k: np.ndarray, alpha: float = ALPHA
) -> np.ndarray:
    """Scores (N,) on which `outliers` rejects a row only when both its neighbour score and
    its misfit score exceed their thresholds (each chi2(k) quantile of alpha times its own
    robust variance factor over all rows): a blunder is far from its neighbours and from the
    model; a misfit the neighbours share (or, at a sweep's end, cannot judge) is kept, and so
    is a row that only breaks a trend while the model fits it as well as the rest. The
    result is the smaller of the two ratios to the threshold, times chi2(k)'s quantile (so
    `outliers` finds a variance factor of 1 and rejects the rows whose ratio exceeds 1)."""
    k = np.asarray(k, dtype=int)
    q = np.array([chi2_quantile(int(kk), alpha) for kk in k])
    med = np.array([chi2_quantile(int(kk), 0.5) for kk in k])

    def ratio(s2: np.ndarray, floor: float) -> np.ndarray:
        v = max(floor, _median(s2 / med)) if s2.size else 1.0
        return s2 / (q * v)

    # the neighbour scores are in units of the regression's own scale, which blunders inflate
    # (a third of the rows 3 mm off): their median sets it, below 1 too
    return np.minimum(ratio(s2_neighbours, 1e-12), ratio(s2_misfit, 1.0)) * q


@functools.lru_cache(maxsize=64)
def chi2_quantile(k: int, upper_tail: float) -> float:
    """x with P(chi2(k) > x) = upper_tail."""
    return float(scipy.special.chdtri(k, upper_tail))


def _median(z: np.ndarray) -> float:
    """np.median of a 1-D array, without its overhead (a partition)."""
    m = z.size // 2
    if z.size % 2:
        return float(np.partition(z, m)[m])
    part = np.partition(z, (m - 1, m))
    return 0.5 * float(part[m - 1] + part[m])


def outliers(
    s2: np.ndarray,
    k: np.ndarray,
    keep: np.ndarray,
    n_parameters: int,
    alpha: float = ALPHA,
) -> tuple[np.ndarray, float, dict[int, float]]:
    """Which poses exceed the threshold (N,) bool, the variance factor v, the thresholds by k.

    keep: the poses of the current fit, whose scores set v (the others are scored but do not
    set the scale)."""
    k = np.asarray(k, dtype=int)
    ks = sorted(set(k.tolist()))
    thr = {kk: chi2_quantile(kk, alpha) for kk in ks}
    med_of = np.zeros(ks[-1] + 1 if ks else 1)  # by row count, for indexing with k
    thr_of = np.zeros_like(med_of)
    for kk in ks:
        med_of[kk], thr_of[kk] = chi2_quantile(kk, 0.5), thr[kk]
    kk_keep = k[keep]
    rows = float(np.sum(kk_keep))
    dof = max(rows - n_parameters, 1.0) / rows if rows else 1.0
    z = s2[keep] / med_of[kk_keep] / dof
    v = max(1.0, _median(z)) if z.size else 1.0
    return s2 > thr_of[k] * v, v, thr


class Fitted(Protocol):
    """What the rejection loop needs of a fit: its parameter vector."""

    @property
    def x(self) -> np.ndarray: ...


F = TypeVar("F", bound=Fitted)


@dataclass(frozen=True)
class Rounds(Generic[F]):
    """The end of `reject_iteratively`: the last fit, the residuals (N, 6) of every row at it
    with their scores s2 (N,) and row counts k (N,), which rows it left out (N,) bool, the
    variance factor and thresholds of the last scoring, the refits run, and whether the
    rejected set was stable."""

    fit: F
    residuals: np.ndarray
    s2: np.ndarray
    k: np.ndarray
    rejected: np.ndarray
    variance_factor: float
    thresholds: dict[int, float]
    rounds: int
    stable: bool

    def report(self, alpha: float, label: Callable[[int], str]) -> RobustReport:
        """The RobustReport, each rejected row named by `label(index)`."""
        v, thr, r, k = self.variance_factor, self.thresholds, self.residuals, self.k
        rejected = tuple(
            Rejection(
                index=int(i),
                label=label(int(i)),
                position_mm=float(np.linalg.norm(r[i, 3:]) * 1e3),
                orientation_deg=float(np.linalg.norm(r[i, :3]) * math.degrees(1.0))
                if k[i] == 6
                else None,
                score=float(math.sqrt(self.s2[i] / (thr[int(k[i])] * v))),
            )
            for i in np.flatnonzero(self.rejected)
        )
        return RobustReport(alpha, v, thr, self.rounds, rejected, self.stable)


def reject_iteratively(
    fit: F,
    score: Callable[[F], tuple[np.ndarray, np.ndarray, np.ndarray]],
    refit: Callable[[F, np.ndarray], F],
    alpha: float,
    max_rounds: int,
    what: str = "poses",
    check: str = "sigma_pos / sigma_rot",
) -> Rounds[F]:
    """Iterative rejection around a first `fit` of all N rows (or poses): score every row at
    the current fit (`score(fit)` -> residuals (N, 6), s2 (N,), k (N,) rows each), refit
    without those above the threshold (`refit(fit, kept indices)`, from that fit), until the
    rejected set is stable or `max_rounds` refits ran. When the sets repeat (a row's score
    crossing the threshold back and forth as it leaves and rejoins the fit), the rows any set
    of the cycle kept are kept, and that fit is the last. CalibError when a refit would have
    fewer than twice as many measurement rows as parameters (`what` names the rows, `check`
    what to check, in its message)."""
    r, s2, k = score(fit)
    keep = np.ones(len(s2), dtype=bool)
    seen = [keep]
    rounds = 0
    while True:
        out, v, thr = outliers(s2, k, keep, len(fit.x), alpha)
        stable = bool(np.array_equal(~out, keep))
        if stable or rounds >= max_rounds:
            break
        cycle = [i for i, s in enumerate(seen) if np.array_equal(s, ~out)]
        if cycle:  # the sets repeat: keep every row some set of the cycle kept, and settle
            keep = np.logical_or.reduce(seen[cycle[0] :])
            rounds += 1
            fit = refit(fit, np.flatnonzero(keep))
            r, s2, k = score(fit)
            out, v, thr = outliers(s2, k, keep, len(fit.x), alpha)
            stable = True
            break
        if int(np.sum(k[~out])) < 2 * len(fit.x):  # no longer a fit; say so, keep the data
            raise CalibError(
                f"outlier rejection would leave {int(np.sum(~out))} of {len(s2)} {what} for "
                f"{len(fit.x)} parameters: the model does not fit the data (try without "
                f"outlier rejection, or check {check})"
            )
        keep = ~out
        seen.append(keep)
        rounds += 1
        fit = refit(fit, np.flatnonzero(keep))
        r, s2, k = score(fit)
    return Rounds(fit, r, s2, k, ~keep, v, thr, rounds, stable)

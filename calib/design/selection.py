"""Which configurations to measure: optimal design on the scaled identification Jacobian.

From a candidate set of configurations (N, 6), choose K that maximise an observability
criterion of a model's identification Jacobian, by a greedy pass and a DETMAX exchange
(Mitchell 1974: excursions that add d points and remove d, d = 1, 2, ... until one improves).

Scaling. Each pose's block of the Jacobian (rows [rotation; position], N x 6 x P) is divided by
the measurement standard deviations (`calib.fit.identifiability.weighted_matrix`), and each column
by a fixed parameter scale: its RMS norm per pose over the feasible candidates. The information
matrix M = sum_i A_i^T A_i of a set is then dimensionless, ~ K on its diagonal, and the same
scaling applies to every set, so criteria compare sets of any size.

Criteria (`CRITERIA`; the score is what the search maximises, larger is better):

| name         | value                                                        | score           |
|--------------|--------------------------------------------------------------|-----------------|
| `D`          | (1/P) log det M (D-optimality)                               | value           |
| `O1`         | Borm-Menq O1 as `calib.fit.identifiability.analyse` computes | log O1          |
| `O5`         | noise amplification index sigma_min^2 / sigma_max (Nahvi)    | log O5          |
| `validation` | expected RMS position error [mm] on the validation poses     | -log value      |

`validation` is the error the measurement noise alone leaves in the predicted probe positions
over the validation configurations (default: the feasible candidates, i.e. the workspace the
user works in): sqrt(mean_v trace(Jp_v M^-1 Jp_v^T)), from the parameter covariance M^-1.
It does not see model error (unmodelled effects); the testbed does.

While a set does not identify every parameter (K small, greedy start) the search adds a tiny
ridge (RIDGE x identity) to M and uses D, which is the only criterion whose gain is informative
there; reported values and `score` never include the ridge (a rank-deficient set scores -inf).

Constraints (`Constraints`): joint limits (optionally shrunk by a margin), the loop-angle limits
and the singularity margin of the robot description, and tracker visibility given as a mask or
a callable `(q (N, 6), probe poses (N, 4, 4) in the base frame) -> (N,) bool`; `facing` builds
the usual one (probe z axis within an angle of the line of sight to the tracker).

The candidates, constraints and criteria are calib.design.criteria, the optimal approximate
design (`design_bound`) calib.design.bound; this module is the greedy and exchange search.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from calib.blas import single_blas_thread
from calib.design.bound import DesignBound as DesignBound
from calib.design.bound import design_bound as design_bound
from calib.design.bound import design_bound_matrix as design_bound_matrix

# moved to calib.design.criteria and calib.design.bound (issue 27, phase 2), importable from here
# for one release
from calib.design.criteria import CRITERIA as CRITERIA
from calib.design.criteria import (
    RIDGE,
    CandidateSet,
    Constraints,
    _scores_after,
    candidate_set,
    check_criterion,
    score,
    score_matrix,
    value_from_score,
)
from calib.design.criteria import criterion_value as criterion_value
from calib.design.criteria import facing as facing
from calib.design.criteria import score_additions as score_additions
from calib.errors import CalibError
from calib.fit.identifiability import SIGMA_POS, SIGMA_ROT
from calib.fit.models import Model

# ---------------------------------------------------------------------------------------------
# Greedy + DETMAX exchange


@dataclass(frozen=True)
class Selection:
    """K chosen configurations.

    indices: (K,) into the candidate set, in the order chosen (fixed ones first); q: (K, 6)
    [rad]; criterion; value: in the criterion's units; score: its log form (larger is
    better); greedy_score: after the greedy pass; exchanges: accepted DETMAX excursions;
    history: the score after the greedy pass and after each accepted excursion;
    evaluations: candidate evaluations spent; n_candidates, n_feasible.
    """

    indices: np.ndarray
    q: np.ndarray
    criterion: str
    value: float
    score: float
    greedy_score: float
    exchanges: int
    history: tuple[float, ...]
    evaluations: int
    n_candidates: int
    n_feasible: int
    refused: dict[str, int] = field(default_factory=dict)


class _Design:
    """A set of chosen candidates with its information matrix (ridge included)."""

    def __init__(self, cands: CandidateSet, criterion: str, chosen: list[int]) -> None:
        self.c = cands
        self.criterion = criterion
        self.P = len(cands.parameters)
        self.chosen = list(chosen)
        self.evaluations = 0
        self._recompute()

    def copy(self) -> _Design:
        """An independent copy (the chosen list, its matrix and the evaluations so far)."""
        other = copy.copy(self)
        other.chosen = list(self.chosen)
        return other

    def _recompute(self) -> None:
        self.M = RIDGE * np.eye(self.P) + self.c.information(self.chosen)
        self.identified = bool(
            len(self.chosen) >= self.c.min_configurations
            and np.linalg.eigvalsh(self.M)[0] > 1e3 * RIDGE
        )

    def _active(self) -> str:
        return self.criterion if self.identified else "D"

    def score(self) -> float:
        return score_matrix(
            self._active(), self.M, self.c.n_rows(self.chosen), self.c.validation_weight
        )

    def add_best(self, available: np.ndarray) -> int:
        pool = np.flatnonzero(available)
        s = _scores_after(
            self._active(),
            self.M,
            self.c.n_rows(self.chosen),
            self.c.validation_weight,
            self.c.blocks[pool],
            +1.0,
            self.c.counts_of(pool),
        )
        self.evaluations += pool.size
        i = int(pool[int(np.argmax(s))])
        self.chosen.append(i)
        self._recompute()
        return i

    def remove_worst(self, removable: Sequence[int]) -> int:
        pos = np.asarray(removable, dtype=int)
        idx = np.asarray(self.chosen, dtype=int)[pos]
        s = _scores_after(
            self._active(),
            self.M,
            self.c.n_rows(self.chosen),
            self.c.validation_weight,
            self.c.blocks[idx],
            -1.0,
            self.c.counts_of(idx),
        )
        self.evaluations += pos.size
        k = int(pos[int(np.argmax(s))])
        out = self.chosen.pop(k)
        self._recompute()
        return out


@single_blas_thread
def select(
    cands: CandidateSet,
    k: int,
    criterion: str = "D",
    *,
    fixed: npt.ArrayLike | None = None,
    max_depth: int = 3,
    max_excursions: int = 500,
    tolerance: float = 1e-9,
) -> Selection:
    """Choose k configurations of `cands` that maximise `criterion`.

    fixed: indices already measured (kept, never exchanged; they count towards k). A greedy
    pass adds the best candidate one at a time; DETMAX then tries excursions of depth d =
    1..max_depth (add the d best, remove the d least useful) and keeps one that raises the
    score by more than `tolerance` (relative), until none does or max_excursions is reached.
    Each configuration is chosen at most once.
    """
    return select_each(
        cands,
        [k],
        criterion,
        fixed=fixed,
        max_depth=max_depth,
        max_excursions=max_excursions,
        tolerance=tolerance,
    )[0]


@single_blas_thread
def select_each(
    cands: CandidateSet,
    ks: Sequence[int],
    criterion: str = "D",
    *,
    fixed: npt.ArrayLike | None = None,
    max_depth: int = 3,
    max_excursions: int = 500,
    tolerance: float = 1e-9,
) -> list[Selection]:
    """`select` for each k of ks, in the order given: the same selections as calling `select`
    once per k, with one greedy pass for all of them (the greedy set of k configurations is
    the first k of the greedy set of any larger k; DETMAX then starts from each)."""
    check_criterion(criterion)
    ks = [_check_k(cands, k) for k in ks]
    fixed_idx = _check_fixed(cands, fixed, min(ks, default=0))
    design = _Design(cands, criterion, fixed_idx)
    available = cands.feasible.copy()
    available[fixed_idx] = False
    out: dict[int, Selection] = {}
    for k in sorted(set(ks)):
        while len(design.chosen) < k:
            available[design.add_best(available)] = False
        out[k] = _exchange(design.copy(), k, len(fixed_idx), max_depth, max_excursions, tolerance)
    return [out[k] for k in ks]


def _check_k(cands: CandidateSet, k: object) -> int:
    """k as an int, or a CalibError when it cannot be chosen from cands."""
    if not isinstance(k, (int, np.integer)) or isinstance(k, bool):
        raise CalibError(f"number of configurations must be an integer, got {k!r}")
    k = int(k)
    n_feasible = int(cands.feasible.sum())
    if k < cands.min_configurations:
        P = len(cands.parameters)
        raise CalibError(
            f"{k} configurations give {'at most ' if cands.row_counts is not None else ''}"
            f"{k * cands.rows} residuals (3 per position, 3 per orientation) for the {P} "
            f"parameters of model "
            f"{cands.model.name}: choose at least {cands.min_configurations}"
        )
    if k > n_feasible:
        total = cands.q.shape[0]
        extra = f" of {total}" if n_feasible < total else ""
        raise CalibError(
            f"cannot choose {k} configurations from {n_feasible}{extra} feasible candidates"
        )
    return k


def _check_fixed(cands: CandidateSet, fixed: npt.ArrayLike | None, k: int) -> list[int]:
    """The fixed indices as a list, or a CalibError naming the bad one."""
    fixed_idx = [] if fixed is None else [int(i) for i in np.asarray(fixed, dtype=int).ravel()]
    if len(set(fixed_idx)) != len(fixed_idx):
        raise CalibError("fixed configurations: an index is listed twice")
    for i in fixed_idx:
        if not 0 <= i < cands.q.shape[0]:
            raise CalibError(f"fixed configuration {i} is not a candidate index")
    if len(fixed_idx) > k:
        raise CalibError(f"{len(fixed_idx)} fixed configurations are more than k = {k}")
    return fixed_idx


def _exchange(
    design: _Design, k: int, nf: int, max_depth: int, max_excursions: int, tolerance: float
) -> Selection:
    """DETMAX from the greedy set of k in `design` (its first nf entries fixed)."""
    cands, criterion = design.c, design.criterion
    available = cands.feasible.copy()
    available[design.chosen] = False
    best = design.score()
    greedy_score = best
    history = [best]
    exchanges = 0
    excursions = 0
    depth = 1
    while depth <= max_depth and excursions < max_excursions and len(design.chosen) > nf:
        excursions += 1
        before = list(design.chosen)
        avail = available.copy()
        for _ in range(depth):
            if not avail.any():
                break
            avail[design.add_best(avail)] = False
        for _ in range(len(design.chosen) - k):
            design.remove_worst(range(nf, len(design.chosen)))
        new = design.score()
        if new > best + tolerance * max(abs(best), 1.0) and set(design.chosen) != set(before):
            best = new
            history.append(new)
            exchanges += 1
            available = cands.feasible.copy()
            available[design.chosen] = False
            depth = 1
        else:
            design.chosen = before
            design._recompute()
            depth += 1
    idx = np.asarray(design.chosen, dtype=int)
    final = score(cands, idx, criterion)
    return Selection(
        indices=idx,
        q=cands.q[idx],
        criterion=criterion,
        value=value_from_score(criterion, final),
        score=final,
        greedy_score=greedy_score,
        exchanges=exchanges,
        history=tuple(history),
        evaluations=design.evaluations,
        n_candidates=int(cands.q.shape[0]),
        n_feasible=int(cands.feasible.sum()),
        refused=dict(cands.refused),
    )


@single_blas_thread
def select_configurations(
    model: Model,
    candidates: npt.ArrayLike,
    k: int,
    criterion: str = "D",
    *,
    constraints: Constraints | None = None,
    tool_T: np.ndarray | None = None,
    sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
    orientation: bool = True,
    validation_q: npt.ArrayLike | None = None,
    fixed: npt.ArrayLike | None = None,
    max_depth: int = 3,
) -> Selection:
    """`candidate_set` then `select`: k of the candidate configurations (N, 6) [rad]."""
    check_criterion(criterion)
    cands = candidate_set(
        model,
        candidates,
        constraints=constraints,
        tool_T=tool_T,
        sigma_pos=sigma_pos,
        sigma_rot=sigma_rot,
        orientation=orientation,
        validation_q=validation_q,
    )
    return select(cands, k, criterion, fixed=fixed, max_depth=max_depth)

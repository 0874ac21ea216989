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
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import scipy.linalg

from calib.blas import single_blas_thread
from calib.errors import CalibError, IdentifiabilityError
from calib.fit.identifiability import SIGMA_POS, SIGMA_ROT, analyse_matrix
from calib.fit.models import Model
from calib.robot.description import Robot
from calib.robot.sampling import gamma_of

CRITERIA = ("D", "O1", "O5", "validation")
RIDGE = 1e-8  # of the scaled information matrix, whose diagonal is ~1 per pose

Visibility = Callable[[np.ndarray, np.ndarray], np.ndarray]


def check_criterion(name: str) -> str:
    """The criterion name, or a CalibError listing the valid ones."""
    if name not in CRITERIA:
        raise CalibError(f"unknown criterion {name!r} (criteria: {', '.join(CRITERIA)})")
    return name


# ---------------------------------------------------------------------------------------------
# Constraints on candidates


def facing(
    tracker_position: npt.ArrayLike, max_angle_deg: float = 60.0, min_height: float | None = None
) -> Visibility:
    """Visibility: the probe's z axis within max_angle_deg of the line of sight to a tracker at
    tracker_position (base frame) [m]; with min_height, the probe at least that high [m]."""
    target = np.asarray(tracker_position, dtype=float).reshape(3)
    cos_max = math.cos(math.radians(max_angle_deg))

    def visible(q: np.ndarray, probe_T: np.ndarray) -> np.ndarray:
        los = target[None, :] - probe_T[:, :3, 3]
        los /= np.maximum(np.linalg.norm(los, axis=1, keepdims=True), 1e-12)
        ok = np.einsum("ni,ni->n", probe_T[:, :3, 2], los) > cos_max
        if min_height is not None:
            ok &= probe_T[:, 2, 3] > min_height
        return np.asarray(ok)

    return visible


@dataclass(frozen=True)
class Constraints:
    """What a candidate configuration must satisfy to be measured.

    limit_margin: shrink the joint limits by this much [rad]; gamma_margin: shrink the loop-angle
    limits [rad]; the singularity margin (|sin gamma| >= sin margin) is the description's unless
    singularity_margin is given [rad]; visible: (N,) bool mask over the candidates, or a
    callable (q, probe_T) -> (N,) bool on the nominal probe poses in the base frame.
    """

    limit_margin: float = 0.0
    gamma_margin: float = 0.0
    singularity_margin: float | None = None
    visible: npt.ArrayLike | Visibility | None = None

    def reasons(
        self, robot: Robot, q: np.ndarray, probe_T: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """(N,) bool per reason a candidate is refused: `joint limits`, `loop-angle limits`,
        `singularity margin`, `not visible` (only the ones that apply)."""
        lo = robot.lower + self.limit_margin
        hi = robot.upper - self.limit_margin
        out = {"joint limits": np.any((q < lo - 1e-12) | (q > hi + 1e-12), axis=1)}
        # a plain arm has no loop angle and no loop singularity: nothing refused for them
        out["loop-angle limits"] = out["singularity margin"] = np.zeros(len(q), dtype=bool)
        if robot.parallelogram is not None:
            g = gamma_of(robot, q)
            glo, ghi = robot.gamma_limits
            out["loop-angle limits"] = (g < glo + self.gamma_margin - 1e-12) | (
                g > ghi - self.gamma_margin + 1e-12
            )
            margin = (
                robot.parallelogram.singularity_margin
                if self.singularity_margin is None
                else self.singularity_margin
            )
            out["singularity margin"] = np.abs(np.sin(g)) < math.sin(margin)
        if self.visible is not None:
            if callable(self.visible):
                if probe_T is None:
                    raise CalibError("a visibility callable needs the probe poses")
                vis = np.asarray(self.visible(q, probe_T), dtype=bool)
            else:
                vis = np.asarray(self.visible, dtype=bool)
            if vis.shape != (q.shape[0],):
                raise CalibError(
                    f"visibility mask: expected shape ({q.shape[0]},), got {vis.shape}"
                )
            out["not visible"] = ~vis
        return out

    def mask(self, robot: Robot, q: np.ndarray, probe_T: np.ndarray | None = None) -> np.ndarray:
        """(N,) True where a candidate satisfies every constraint."""
        bad = np.zeros(q.shape[0], dtype=bool)
        for r in self.reasons(robot, q, probe_T).values():
            bad |= r
        return ~bad


# ---------------------------------------------------------------------------------------------
# Candidate set: scaled Jacobian blocks


@dataclass(frozen=True)
class CandidateSet:
    """The scaled Jacobian blocks of candidate configurations for one model.

    q: (N, 6) [rad]; blocks: (N, r, P) weighted and column-scaled Jacobian, r = 6 (rotation and
    position rows) or 3 (position only); scale: (P,) column scales (RMS weighted column norm per
    pose over the feasible candidates); feasible: (N,) bool; refused: reason -> count;
    validation_weight: (P, P) mean over the validation poses of Jp^T Jp [m^2], in scaled
    coordinates (Jp = position rows, unweighted, divided by scale).
    """

    model: Model
    q: np.ndarray
    blocks: np.ndarray
    scale: np.ndarray
    feasible: np.ndarray
    refused: dict[str, int]
    validation_weight: np.ndarray
    sigma_pos: float
    sigma_rot: float
    orientation: bool
    tool_T: np.ndarray | None = None
    base_T: np.ndarray | None = None
    x: np.ndarray | None = None
    # a campaign of several targets (calib.design.target_selection): the parameters (the model's and
    # the target offsets' the fit identifies) and each configuration's measurement rows (its
    # block's other rows are zero); None: the model's parameters, `rows` rows everywhere
    names: tuple[str, ...] | None = None
    row_counts: np.ndarray | None = None

    @property
    def parameters(self) -> tuple[str, ...]:
        return self.model.parameters if self.names is None else self.names

    @property
    def rows(self) -> int:
        """Measurement rows per configuration (6 or 3; with row_counts, the most of any)."""
        return int(self.blocks.shape[1])

    def n_rows(self, indices: npt.ArrayLike) -> int:
        """Measurement rows of the candidates `indices` together."""
        idx = np.asarray(indices, dtype=int)
        if self.row_counts is None:
            return int(idx.size * self.rows)
        return int(self.row_counts[idx].sum())

    def counts_of(self, indices: npt.ArrayLike) -> np.ndarray:
        """Measurement rows of each of the candidates `indices`."""
        idx = np.asarray(indices, dtype=int)
        return np.full(idx.size, self.rows) if self.row_counts is None else self.row_counts[idx]

    @property
    def min_configurations(self) -> int:
        """The fewest configurations whose rows can identify every parameter."""
        if self.row_counts is None:
            return math.ceil(len(self.parameters) / self.rows)
        most = np.cumsum(np.sort(self.row_counts[self.feasible])[::-1])
        enough = np.flatnonzero(most >= len(self.parameters))
        return int(enough[0]) + 1 if enough.size else int(self.feasible.sum()) + 1

    def blocks_at(self, q: npt.ArrayLike) -> np.ndarray:
        """Scaled Jacobian blocks (N, r, P) at other configurations q (N, 6), same scaling."""
        if self.names is not None:
            raise CalibError(
                "blocks at new configurations: a target campaign's blocks need its rows "
                "(calib.design.target_selection)"
            )
        J = _jacobian(self.model, np.atleast_2d(np.asarray(q, float)), self.x, self.tool_T)
        return _weighted_blocks(J, self.sigma_pos, self.sigma_rot, self.orientation) / self.scale

    def information(self, indices: npt.ArrayLike) -> np.ndarray:
        """Scaled information matrix (P, P) of candidates `indices` (no ridge)."""
        B = self.blocks[np.asarray(indices, dtype=int)]
        return np.einsum("nrp,nrq->pq", B, B)


def _jacobian(
    model: Model, q: np.ndarray, x: np.ndarray | None, tool_T: np.ndarray | None
) -> np.ndarray:
    x0 = np.zeros(len(model.parameters)) if x is None else x
    ev = model.evaluate(q, x0, tool_T=tool_T, jacobian=True)
    assert ev.jacobian is not None
    return ev.jacobian


def _weighted_blocks(
    J: np.ndarray, sigma_pos: float, sigma_rot: float, orientation: bool
) -> np.ndarray:
    w = np.array([1 / sigma_rot] * 3 + [1 / sigma_pos] * 3)
    Jw = J * w[None, :, None]
    return Jw if orientation else Jw[:, 3:, :]


def _check_q(robot: Robot, q: npt.ArrayLike, what: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.size == 0:
        raise CalibError(f"{what}: the candidate set is empty")
    if q.ndim != 2 or q.shape[1] != len(robot.joints):
        raise CalibError(f"{what}: expected shape (N, {len(robot.joints)}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        i = int(np.flatnonzero(~np.isfinite(q).all(axis=1))[0])
        raise CalibError(f"{what}: configuration {i} has a joint value that is not finite")
    return q


@single_blas_thread
def candidate_set(
    model: Model,
    q: npt.ArrayLike,
    *,
    constraints: Constraints | None = None,
    tool_T: np.ndarray | None = None,
    x: npt.ArrayLike | None = None,
    sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
    orientation: bool = True,
    validation_q: npt.ArrayLike | None = None,
) -> CandidateSet:
    """Scaled Jacobian blocks of `model` at candidate configurations q (N, 6) [rad].

    constraints: which candidates may be chosen (default: the robot's joint limits, loop-angle
    limits and singularity margin). tool_T: flange-from-probe (4x4) [m] of the probe to measure;
    x: parameter values to linearise at (default nominal, 0). orientation: whether the tracker
    measures orientation too (6 rows per pose) or position only (3). validation_q: where the
    `validation` criterion predicts the error (default: the feasible candidates).

    Raises CalibError for an empty set, too few feasible candidates to identify the model, and
    IdentifiabilityError when even all feasible candidates together leave parameters
    unidentifiable (naming them).
    """
    robot = model.robot
    q = _check_q(robot, q, "candidates")
    xv = None if x is None else np.asarray(x, dtype=float)
    constraints = constraints or Constraints()
    for name, v in (("sigma_pos", sigma_pos), ("sigma_rot", sigma_rot)):
        if not (math.isfinite(v) and v > 0):
            raise CalibError(f"{name} must be a positive number, got {v!r}")
    # Configurations at or beyond the loop's limits have no kinematics: refuse them first.
    loop = dataclasses.replace(constraints, visible=None).reasons(robot, q)
    closable = ~(loop["loop-angle limits"] | loop["singularity margin"])
    J = np.zeros((q.shape[0], 6, len(model.parameters)))
    probe_T = np.tile(np.eye(4), (q.shape[0], 1, 1))
    if closable.any():
        x0 = np.zeros(len(model.parameters)) if xv is None else xv
        ev = model.evaluate(q[closable], x0, tool_T=tool_T, jacobian=True)
        assert ev.jacobian is not None
        J[closable], probe_T[closable] = ev.jacobian, ev.poses
    reasons = constraints.reasons(robot, q, probe_T)
    if "not visible" in reasons:
        reasons["not visible"] &= closable
    feasible = ~np.any(np.stack(list(reasons.values())), axis=0)
    refused = {k: int(v.sum()) for k, v in reasons.items() if v.any()}
    Bw = _weighted_blocks(J, sigma_pos, sigma_rot, orientation)
    r, P = Bw.shape[1], Bw.shape[2]
    n_ok = int(feasible.sum())
    need = math.ceil(P / r)
    if n_ok < need:
        why = ", ".join(
            f"{v} outside {k}" if k != "not visible" else f"{v} not visible"
            for k, v in refused.items()
        )
        raise CalibError(
            f"candidates: only {n_ok} of {q.shape[0]} configurations are feasible"
            + (f" ({why})" if why else "")
            + f"; model {model.name} needs at least {need} to identify {P} parameters"
        )
    Bf = Bw[feasible].reshape(-1, P)
    check = analyse_matrix(Bf, model.parameters)
    if not check.full_rank:
        raise IdentifiabilityError(
            f"candidates: the {n_ok} feasible configurations do not identify every parameter "
            f"of model {model.name} (rank {check.rank} of {P}): {check.describe()}"
        )
    scale = np.linalg.norm(Bf, axis=0) / math.sqrt(n_ok)
    if validation_q is None:
        Jv = J[feasible]
    else:
        Jv = _jacobian(
            model, _check_q(robot, validation_q, "validation configurations"), xv, tool_T
        )
    Jp = Jv[:, 3:, :] / scale
    W = np.einsum("nrp,nrq->pq", Jp, Jp) / Jp.shape[0]
    return CandidateSet(
        model=model,
        q=q,
        blocks=Bw / scale,
        scale=scale,
        feasible=feasible,
        refused=refused,
        validation_weight=W,
        sigma_pos=sigma_pos,
        sigma_rot=sigma_rot,
        orientation=orientation,
        tool_T=None if tool_T is None else np.asarray(tool_T, float),
        x=xv,
    )


# ---------------------------------------------------------------------------------------------
# Criteria on an information matrix


def _logdet(M: np.ndarray) -> float:
    sign, ld = np.linalg.slogdet(M)
    return float(ld) if sign > 0 else -math.inf


def score_matrix(
    criterion: str, M: np.ndarray, rows: int, W: np.ndarray, singular_rtol: float = 1e-12
) -> float:
    """The score (log form, larger is better) of a scaled information matrix M (P, P) from
    `rows` measurement rows; W: validation weight (P, P). -inf when M is singular (smallest
    eigenvalue at most singular_rtol times the largest; pass 0 for a matrix with a ridge)."""
    P = M.shape[0]
    ev = np.linalg.eigvalsh(M)
    if ev[0] <= singular_rtol * max(ev[-1], 1e-300) or ev[0] <= 0:
        return -math.inf
    ld = float(np.sum(np.log(ev)))
    if criterion == "D":
        return ld / P
    if criterion == "O1":
        return (ld - float(np.sum(np.log(np.diag(M))))) / (2 * P) - 0.5 * math.log(rows)
    if criterion == "O5":
        return float(math.log(ev[0]) - 0.5 * math.log(ev[-1]))
    t = float(np.trace(np.linalg.solve(M, W)))
    return -0.5 * math.log(t * 1e6)  # -log(RMS mm)


def value_from_score(criterion: str, score: float) -> float:
    """The criterion's value in its own units (table in the module docstring)."""
    if criterion == "D":
        return score
    if criterion == "validation":
        return math.exp(-score) if score > -math.inf else math.inf
    return math.exp(score) if score > -math.inf else 0.0


@single_blas_thread
def score(cands: CandidateSet, indices: npt.ArrayLike, criterion: str = "D") -> float:
    """Score of the candidates `indices` (no ridge): larger is better, -inf if rank deficient."""
    check_criterion(criterion)
    idx = np.asarray(indices, dtype=int)
    return score_matrix(
        criterion, cands.information(idx), cands.n_rows(idx), cands.validation_weight
    )


def criterion_value(cands: CandidateSet, indices: npt.ArrayLike, criterion: str = "D") -> float:
    """The criterion of the candidates `indices` in its own units (module docstring)."""
    return value_from_score(criterion, score(cands, indices, criterion))


def score_additions(
    criterion: str, M: np.ndarray, rows: int, W: np.ndarray, blocks: np.ndarray
) -> np.ndarray:
    """The score (as `score_matrix` with singular_rtol=0) of M + B_i^T B_i for every block B_i
    of blocks (n, r, P), all at once: the one-step look-ahead of adding each candidate to a
    positive definite information matrix M (P, P) from `rows` rows; W: validation weight."""
    return _scores_after(criterion, M, rows, W, np.asarray(blocks, dtype=float), +1.0)


def _scores_after(
    criterion: str,
    M: np.ndarray,
    rows: int,
    W: np.ndarray,
    B: np.ndarray,
    sign: float,
    counts: np.ndarray | None = None,
) -> np.ndarray:
    """Scores of M + sign * B_i^T B_i for each block B_i of B (n, r, P), batched.

    Rank-r updates through M's Cholesky factor L (M = L L^T), every candidate in one matrix
    product V_i = B_i L^-T (r, P): det(M + s B_i^T B_i) = det(M) det(G_i), G_i = I + s V_i V_i^T
    (the matrix determinant lemma), and (Woodbury) trace(W (M + s B_i^T B_i)^-1) =
    trace(C) - s trace(G_i^-1 V_i C V_i^T), C = L^-1 W L^-T; only r x r matrices per
    candidate. counts: each block's measurement rows (default r; only O1 uses them)."""
    n, r, P = B.shape
    if n == 0:
        return np.empty(0)
    rows2 = rows + int(sign) * (np.full(n, r) if counts is None else np.asarray(counts))
    if criterion == "O5":
        Ms = M[None] + sign * np.einsum("nrp,nrq->npq", B, B)
        ev = np.linalg.eigvalsh(Ms)
        lo = np.maximum(ev[:, 0], 1e-300)
        return np.where(ev[:, 0] > 0, np.log(lo) - 0.5 * np.log(ev[:, -1]), -np.inf)
    L = scipy.linalg.cholesky(M, lower=True, check_finite=False)
    Li = scipy.linalg.solve_triangular(L, np.eye(P), lower=True, check_finite=False)
    V = (B.reshape(n * r, P) @ Li.T).reshape(n, r, P)  # row j of V_i: L^-1 (row j of B_i)
    G = np.eye(r)[None] + sign * np.matmul(V, np.swapaxes(V, 1, 2))
    if criterion == "validation":
        C = Li @ W @ Li.T  # L^-1 W L^-T
        H = np.matmul((V.reshape(n * r, P) @ C).reshape(n, r, P), np.swapaxes(V, 1, 2))
        dt = np.trace(np.linalg.solve(G, H), axis1=1, axis2=2)
        t = np.maximum(float(np.trace(C)) - sign * dt, 1e-300)
        scores = -0.5 * np.log(t * 1e6)
        if sign > 0:  # G = I + V V^T is positive definite: M + B_i^T B_i is
            return scores
        return np.where(np.linalg.slogdet(G)[0] > 0, scores, -np.inf)
    sgn, ld = np.linalg.slogdet(G)
    ld0 = 2.0 * float(np.sum(np.log(np.diag(L))))
    ldM = np.where(sgn > 0, ld0 + ld, -np.inf)
    if criterion == "D":
        return ldM / P
    diag = np.diag(M)[None, :] + sign * np.einsum("nrp,nrp->np", B, B)  # O1
    logdiag = np.sum(np.log(np.maximum(diag, 1e-300)), axis=1)
    return (ldM - logdiag) / (2 * P) - 0.5 * np.log(np.maximum(rows2, 1))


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

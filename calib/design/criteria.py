"""Candidate poses and the criteria a choice of them is judged by: the `CandidateSet` (each
candidate's weighted Jacobian block, the constraints it meets, the tracker's line of sight) and
the D, O1, O5 and validation scores (`score`, `criterion_value`, `score_additions`). Split from
calib.design.selection (issue 27, phase 2), which chooses by them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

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

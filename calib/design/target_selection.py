"""Pose selection for a campaign of several targets (issue 14): configurations, not rows.

In a campaign of reflectors (calib.fit.targets) one configuration is measured as the rows of every
target seen there. Choosing where to measure means choosing configurations, each bringing all
of its rows, so a candidate's information block is its rows' Jacobian stacked: the position
rows of each SMR seen there (three each), the pose rows of a 6-DoF probe (six), each row
divided by its own sigma, with the parameters as the fit has them (the model's and the free
target offsets', less what the pool cannot identify and the fit would drop).

The pool is a target dataset (a simulated or earlier campaign): its points register the base,
the tool and the offsets (calib.fit.target_rows.register_targets), which a joints-only
candidate list cannot. Blocks of configurations with fewer targets are padded with zero rows
(which add no information); `CandidateSet.row_counts` holds each configuration's real row count.
The result is
a calib.design.criteria.CandidateSet, so `select`, the criteria and `design_bound` apply unchanged;
the `validation` criterion is the expected RMS error of the targets' predicted positions over
the feasible configurations' rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib.blas import single_blas_thread
from calib.data.dataset import Dataset, read_dataset
from calib.design.criteria import CandidateSet, Constraints, check_criterion
from calib.design.selection import Selection, select
from calib.errors import CalibError
from calib.fit.identifiability import SIGMA_POS, SIGMA_ROT
from calib.fit.models import Model
from calib.fit.target_files import (
    SIGMA_AXES,
    SIGMA_COLUMN,
    SIGMA_ROT_COLUMN,
    TARGET_COLUMN,
    configuration_keys,
    rows_from_dataset,
)
from calib.fit.target_rows import Rows
from calib.fit.targets import fit_jacobian


@dataclass(frozen=True)
class TargetCandidates:
    """A target dataset as selection candidates: `candidates` (one per configuration, in the
    order of first appearance), `members` each configuration's row indices into the dataset,
    `dropped` the parameters the pool cannot identify (name -> reason), as the fit drops them."""

    candidates: CandidateSet
    members: tuple[np.ndarray, ...]
    dropped: dict[str, str]

    def rows_of(self, selection: Selection) -> list[tuple[int, int]]:
        """(rank, dataset row) for every row of the chosen configurations, in selection order."""
        return [(rank, int(i)) for rank, c in enumerate(selection.indices) for i in self.members[c]]


def group_configurations(keys: list[str]) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Each row's configuration index (in order of first appearance) and each configuration's
    rows."""
    first: dict[str, int] = {}
    config = np.array([first.setdefault(k, len(first)) for k in keys], dtype=int)
    return config, tuple(np.flatnonzero(config == c) for c in range(len(first)))


@single_blas_thread
def configuration_candidates(
    model: Model,
    rows: Rows,
    config: npt.ArrayLike,
    *,
    constraints: Constraints | None = None,
) -> TargetCandidates:
    """Candidates of a target campaign: `rows` (calib.fit.target_rows.Rows) and each row's
    configuration index `config` (N,) (0..C-1; rows of one configuration share their joints).
    constraints: which configurations may be chosen (joint limits, loop-angle limits,
    singularity margin;
    a `visible` mask is over the configurations; a target out of sight is simply absent).

    Raises CalibError when the feasible configurations are too few, IdentifiabilityError when
    they leave a parameter the fit would not drop unidentified."""
    cfg = np.asarray(config, dtype=int)
    if cfg.shape != (len(rows),) or len(rows) == 0:
        raise CalibError(
            f"configurations: expected one index per row ({len(rows)}), got {cfg.shape}"
        )
    C = int(cfg.max()) + 1
    members = tuple(np.flatnonzero(cfg == c) for c in range(C))
    if any(m.size == 0 for m in members):
        raise CalibError("configurations: indices must run 0..C-1, each with a row")
    q = rows.q[[m[0] for m in members]]
    reasons = (constraints or Constraints()).reasons(model.robot, q)
    feasible = ~np.any(np.stack(list(reasons.values())), axis=0)
    refused = {k: int(v.sum()) for k, v in reasons.items() if v.any()}
    ok_rows = np.flatnonzero(feasible[cfg])
    if ok_rows.size == 0:
        raise CalibError(f"candidates: none of the {C} configurations is feasible")
    fj = fit_jacobian(model, rows.subset(ok_rows))
    keep = [fj.names.index(n) for n in fj.keeps]
    Jw = fj.weighted[:, :, keep]
    P = len(keep)
    # each row's measured components: position always, orientation where the row has one
    measured = fj.weights != 0
    counts = np.zeros(C, dtype=int)
    for i, c in enumerate(cfg[ok_rows]):
        counts[c] += int(measured[i].sum())
    r = int(counts.max())
    blocks = np.zeros((C, r, P))
    fill = np.zeros(C, dtype=int)
    for i, c in enumerate(cfg[ok_rows]):
        comp = Jw[i][measured[i]]
        blocks[c, fill[c] : fill[c] + comp.shape[0]] = comp
        fill[c] += comp.shape[0]
    n_ok = int(feasible.sum())
    scale = np.linalg.norm(blocks[feasible].reshape(-1, P), axis=0) / math.sqrt(n_ok)
    scale[scale == 0] = 1.0
    Jp = fj.jacobian[:, 3:, :][:, :, keep] / scale  # every feasible row's position, unweighted
    W = np.einsum("nrp,nrq->pq", Jp, Jp) / Jp.shape[0]
    cands = CandidateSet(
        model=model,
        q=q,
        blocks=blocks / scale,
        scale=scale,
        feasible=feasible,
        refused=refused,
        validation_weight=W,
        sigma_pos=float(np.median(rows.sigma[:, 3:])),
        sigma_rot=float(np.median(rows.sigma[:, :3])),
        orientation=bool(rows.has_orientation.any()),
        names=fj.keeps,
        row_counts=counts,
    )
    if int(counts[feasible].sum()) < P:
        raise CalibError(
            f"candidates: the {n_ok} feasible configurations give {int(counts[feasible].sum())} "
            f"residuals (3 per point) for the {P} parameters of model {model.name} and the offsets"
        )
    return TargetCandidates(cands, members, fj.dropped)


def dataset_candidates(
    model: Model,
    data: Dataset,
    *,
    constraints: Constraints | None = None,
    sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
) -> TargetCandidates:
    """`configuration_candidates` of a target dataset: its rows (target and sigma columns;
    sigma_pos / sigma_rot [m, rad] where it has none) grouped into configurations by
    calib.fit.target_files.configuration_keys."""
    rows = rows_from_dataset(data, sigma_pos, sigma_rot)
    config, _ = group_configurations(configuration_keys(data))
    return configuration_candidates(model, rows, config, constraints=constraints)


@single_blas_thread
def select_target_configurations(
    model: Model,
    data: Dataset,
    k: int,
    criterion: str = "D",
    *,
    constraints: Constraints | None = None,
    sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
    fixed: npt.ArrayLike | None = None,
    max_depth: int = 3,
) -> tuple[Selection, TargetCandidates]:
    """k configurations of a target dataset (`dataset_candidates` then
    calib.design.selection.select); the selection's indices are configurations,
    `TargetCandidates.rows_of` their rows."""
    check_criterion(criterion)
    tc = dataset_candidates(
        model, data, constraints=constraints, sigma_pos=sigma_pos, sigma_rot=sigma_rot
    )
    return select(tc.candidates, k, criterion, fixed=fixed, max_depth=max_depth), tc


def is_target_header(header: list[str]) -> bool:
    """Whether a candidates file is a target campaign (a target or per-row sigma column)."""
    return bool({TARGET_COLUMN, SIGMA_COLUMN, SIGMA_ROT_COLUMN, *SIGMA_AXES} & set(header))


@dataclass(frozen=True)
class FileSelection:
    """`select_from_file`'s answer: the selection (indices are configurations), `rows` (rank,
    row) for every row of the chosen configurations (row: 0-based among the file's data rows),
    `q_read` (N, n) the file's joints [rad] and `q` the same by the joint rule (inside the
    limits)."""

    selection: Selection
    rows: list[tuple[int, int]]
    q_read: np.ndarray
    q: np.ndarray


def select_from_file(
    model: Model, path: str, k: int, criterion: str = "D", units: str | None = None
) -> FileSelection:
    """`select_target_configurations` on a target dataset CSV, its joints by the joint rule."""
    from dataclasses import replace

    from calib.fit.plausibility import joints_into_limits

    data = read_dataset(path, model.robot.joint_columns, units)
    q = joints_into_limits(model.robot, data.q, path, data.rows)
    sel, tc = select_target_configurations(model, replace(data, q=q), k, criterion)
    return FileSelection(sel, tc.rows_of(sel), data.q, q)

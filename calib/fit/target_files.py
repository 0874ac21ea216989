"""Measurement files with target columns: which columns they are (`TARGET_COLUMN`, the sigma
columns), the findings about them (`target_findings`), the configurations' keys and
`rows_from_dataset`. Split from calib.fit.targets (issue 27, phase 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from calib.errors import CalibError
from calib.fit.target_rows import Rows, make_rows

# --- datasets: the `target` and sigma columns -------------------------------------------------

TARGET_COLUMN = "target"
SIGMA_COLUMN = "sigma_mm"
SIGMA_AXES = ("sigma_x_mm", "sigma_y_mm", "sigma_z_mm")
SIGMA_ROT_COLUMN = "sigma_deg"


@dataclass(frozen=True)
class Finding:
    """One thing wrong with a dataset: the file's line (None: the whole file), the column
    (None: the row), the message. `fatal`: the file cannot be used as it is."""

    row: int | None
    column: str | None
    message: str
    fatal: bool = True

    def line(self, path: str) -> str:
        where = [path]
        if self.row is not None:
            where.append(f"row {self.row}" + (f", column {self.column}" if self.column else ""))
        elif self.column:
            where.append(f"column {self.column}")
        return ": ".join(where) + f": {self.message}"


def has_target_columns(data: Any) -> bool:
    """Whether a dataset needs calib.fit.targets: a target column or per-row sigma columns."""
    cols = set(data.extra)
    return bool({TARGET_COLUMN, SIGMA_COLUMN, SIGMA_ROT_COLUMN, *SIGMA_AXES} & cols)


def configuration_keys(data: Any) -> list[str]:
    """Which configuration each row belongs to: the same joint values and, when the file has
    one, the same pose_id (a pose_id reused for other joints is another configuration, and
    joints read anew for each point leave each point a configuration of its own)."""
    joints = [",".join(repr(float(v)) for v in row) for row in data.q]
    if "pose_id" in data.extra:
        return [f"{p.strip()}|{j}" for p, j in zip(data.extra["pose_id"], joints)]
    return joints


def target_findings(data: Any) -> list[Finding]:
    """Everything wrong with a dataset's target and sigma columns, every row of it."""
    out: list[Finding] = []
    ex = data.extra
    if TARGET_COLUMN in ex:
        seen: dict[tuple[str, str], int] = {}
        keys = configuration_keys(data)
        for i, (t, key) in enumerate(zip(ex[TARGET_COLUMN], keys)):
            name = t.strip()
            if not name:
                out.append(Finding(data.line(i), TARGET_COLUMN, "empty target name"))
                continue
            if (key, name) in seen:
                out.append(
                    Finding(
                        data.line(i), TARGET_COLUMN,
                        f"target {name!r} twice in one configuration (also row "
                        f"{seen[(key, name)]})",
                    )
                )  # fmt: skip
            else:
                seen[(key, name)] = data.line(i)
    axes = [c for c in SIGMA_AXES if c in ex]
    if SIGMA_COLUMN in ex and axes:
        out.append(
            Finding(None, SIGMA_COLUMN, f"both {SIGMA_COLUMN} and {axes[0]}: give one or the other")
        )
    if axes and len(axes) != 3:
        absent = next(c for c in SIGMA_AXES if c not in ex)
        out.append(Finding(None, absent, "per-axis sigma needs sigma_x_mm,sigma_y_mm,sigma_z_mm"))
    for c in [SIGMA_COLUMN, SIGMA_ROT_COLUMN, *axes]:
        if c not in ex:
            continue
        for i, cell in enumerate(ex[c]):
            text = cell.strip()
            if c == SIGMA_ROT_COLUMN and not text and not data.has_orientation[i]:
                continue  # no orientation, no orientation sigma needed
            msg = _sigma_problem(text)
            if msg:
                out.append(Finding(data.line(i), c, msg))
    return out


def _sigma_problem(text: str) -> str | None:
    if not text:
        return "missing sigma (the column is given, so every row needs one)"
    try:
        v = float(text)
    except ValueError:
        return f"not a number: {text!r}"
    if not math.isfinite(v) or v <= 0:
        return f"sigma must be a positive number, got {text}"
    return None


def rows_from_dataset(
    data: Any, sigma_pos: float = 5e-5, sigma_rot: float = math.radians(0.01)
) -> Rows:
    """A dataset (calib.data.dataset.Dataset) as fit rows: its target column (default one target,
    "probe") and sigma columns (default the scalars). Raises CalibError with the first
    finding of `target_findings`."""
    problems = target_findings(data)
    if problems:
        raise CalibError(problems[0].line(data.path))
    ex = data.extra
    n = len(data)
    sigma = np.empty((n, 6))
    sigma[:, :3] = sigma_rot
    sigma[:, 3:] = sigma_pos
    if SIGMA_COLUMN in ex:
        sigma[:, 3:] = 1e-3 * np.array([float(v) for v in ex[SIGMA_COLUMN]])[:, None]
    elif SIGMA_AXES[0] in ex:
        sigma[:, 3:] = 1e-3 * np.array([[float(ex[c][i]) for c in SIGMA_AXES] for i in range(n)])
    if SIGMA_ROT_COLUMN in ex:
        for i, cell in enumerate(ex[SIGMA_ROT_COLUMN]):
            if cell.strip():
                sigma[i, :3] = math.radians(float(cell))
    target = [t.strip() for t in ex[TARGET_COLUMN]] if TARGET_COLUMN in ex else None
    return make_rows(
        data.q,
        data.positions,
        data.rotations,
        has_orientation=data.has_orientation,
        target=target,
        sigma=sigma,
        labels=[data.row_label(i) for i in range(n)],
    )

"""What a campaign covered: the joint ranges it measured and the combinations of parameters it
determines poorly, and the configurations outside those ranges.

A narrow campaign (a grid of +-15 deg around one configuration) calibrates the robot in its
own region; elsewhere the poorly determined combinations (held by the prior, or not at all)
decide the prediction. PARAMS.json's `coverage` records the ranges (per joint column, in
degrees, the robot's `joint_columns`) and the poorly determined parameters (from the data's
own covariance, without the prior); `h4 evaluate` and `h4 compensate` warn, in one line
naming the rows, where a configuration leaves them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from calib.fit.identifiability import poorly_determined_from_covariance

# a joint within this of a covered range's end is inside it [deg]
RANGE_TOLERANCE_DEG = 1e-6
MAX_NAMED_ROWS = 5


def poorly_determined(cov: np.ndarray, names: tuple[str, ...]) -> list[dict[str, Any]]:
    """The parameters of covariance `cov` (the data's own) whose std is more than
    POOR_INFLATION times what they would have alone, with the parameters they move with."""
    return [
        {"parameter": n, "inflation": f, "with": list(w)}
        for n, f, w in poorly_determined_from_covariance(cov, names)
    ]


def covered_ranges(robot: Any, q: np.ndarray) -> dict[str, list[float]]:
    """`{joint column: [lowest, highest]}` in degrees, of joints q (N, n) in radians."""
    q = np.asarray(q, float)
    if q.size == 0:
        return {}
    lo, hi = np.degrees(q.min(axis=0)), np.degrees(q.max(axis=0))
    return {c: [float(a), float(b)] for c, a, b in zip(robot.joint_columns, lo, hi)}


def coverage(robot: Any, q: np.ndarray, poor: list[dict[str, Any]]) -> dict[str, Any]:
    """PARAMS.json's `coverage` entry."""
    return {"joint_ranges_deg": covered_ranges(robot, q), "poorly_determined": poor}


def outside(ranges: dict[str, list[float]], columns: tuple[str, ...], q: np.ndarray) -> np.ndarray:
    """(N,) bool: which configurations q (N, n) [rad] leave a covered range."""
    q = np.degrees(np.asarray(q, float))
    out = np.zeros(len(q), bool)
    for j, c in enumerate(columns):
        if c not in ranges or j >= q.shape[1]:
            continue
        lo, hi = ranges[c]
        out |= (q[:, j] < lo - RANGE_TOLERANCE_DEG) | (q[:, j] > hi + RANGE_TOLERANCE_DEG)
    return out


def outside_warning(
    cal: Any,
    q: np.ndarray,
    labels: Sequence[str] | Callable[[int], str],
    what: str,
    chunk: int | None = None,
) -> str | None:
    """One line naming the rows (labels: a list, or row index -> label) whose joints q leave
    the calibration's covered ranges (None: all inside, or a PARAMS.json without `coverage`).
    `what`: how to name the file; the rows looked at by chunks (rows_per_chunk(chunk))."""
    from calib.data.table import spans

    ranges = (cal.extra.get("coverage") or {}).get("joint_ranges_deg")
    if not ranges:
        return None
    columns = tuple(cal.model.robot.joint_columns)
    found = [
        sl.start + np.flatnonzero(outside(ranges, columns, q[sl])) for sl in spans(len(q), chunk)
    ]
    bad = np.concatenate(found) if found else np.empty(0, int)
    if bad.size == 0:
        return None
    label = labels if callable(labels) else labels.__getitem__
    named = ", ".join(label(int(i)) for i in bad[:MAX_NAMED_ROWS])
    more = f" and {bad.size - MAX_NAMED_ROWS} more" if bad.size > MAX_NAMED_ROWS else ""
    span = "; ".join(f"{c} {lo:.1f}..{hi:.1f}" for c, (lo, hi) in ranges.items())
    return (
        f"{what}: {bad.size} of {len(q)} rows outside the joint ranges the calibration "
        f"covered ({named}{more}): its predictions there are extrapolated (covered, deg: "
        f"{span})"
    )


def coverage_markdown(entry: dict[str, Any]) -> str:
    """The summary's section on the covered ranges (the poorly determined combinations are
    in the summary's parameter section, calib.use.export)."""
    if not entry:
        return ""
    ranges = entry.get("joint_ranges_deg", {})
    lines = [
        "",
        "## What the campaign covered",
        "",
        "Joint ranges measured [deg] (predictions outside them are extrapolated; `h4 evaluate` "
        "and `h4 compensate` warn):",
        "",
        "| joint | lowest | highest | span |",
        "|---|---:|---:|---:|",
    ]
    lines += [f"| {c} | {lo:.2f} | {hi:.2f} | {hi - lo:.2f} |" for c, (lo, hi) in ranges.items()]
    return "\n".join(lines) + "\n"


def checked_coverage(entry: Any, where: str) -> dict[str, Any]:
    """PARAMS.json's `coverage` as read back, its ranges checked: CalibError naming the key
    for anything but {column: [lowest, highest]} of finite numbers."""
    from calib.errors import CalibError

    ranges = entry.get("joint_ranges_deg", {}) if isinstance(entry, dict) else None
    if not isinstance(ranges, dict):
        raise CalibError(f"{where}: coverage.joint_ranges_deg must be an object of ranges")
    for c, r in ranges.items():
        ok = (
            isinstance(r, list)
            and len(r) == 2
            and all(
                isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) for v in r
            )
        )
        if not ok or r[0] > r[1]:
            raise CalibError(
                f"{where}: coverage.joint_ranges_deg.{c} must be [lowest, highest] in degrees, "
                f"got {r!r}"
            )
    return dict(entry)


def not_converged_text(cal: Any) -> str:
    """Why a fit stopped short, and, where the data leave directions nearly flat, which ones
    and what holds them (a narrow campaign's valley, docs/real-campaigns.md)."""
    text = (
        f"not converged: Gauss-Newton stopped after {cal.iterations} iterations without "
        "meeting its tolerance"
    )
    poor = (cal.extra.get("coverage") or {}).get("poorly_determined") or []
    if not poor:
        return text
    worst = ", ".join(p["parameter"] for p in poor[:3])
    text += (
        f"; it still moves along directions the data hardly determine ({len(poor)} poorly "
        f"determined parameters, worst {worst}: the summary lists them)"
    )
    if not (cal.extra.get("prior") or {}).get("enabled", True):
        text += "; the default prior (without --prior none) holds them and converges"
    return text

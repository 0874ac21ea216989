"""Residual statistics of predicted against measured poses, as `h4 evaluate --json` prints them.

The errors are computed a row at a time (`pose_errors`) and the statistics from them
(`error_stats`), so that a big file is evaluated by chunks (`predicted_errors`): what stays is
eight numbers a row, and the statistics are those of the whole file, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from calib.robot.transforms import rotvec_from_matrix, rpy_from_matrix


def _stats(values: np.ndarray, scale: float) -> dict[str, float | None]:
    """mean, std, max of values * scale; None for each when there are no values (e.g. the
    orientation of a position-only dataset), so that JSON carries null, never NaN."""
    if values.size == 0:
        return {"mean": None, "std": None, "max": None}
    v = values * scale
    return {"mean": float(np.mean(v)), "std": float(np.std(v)), "max": float(np.max(v))}


@dataclass(frozen=True)
class PoseErrors:
    """The errors of each row: `position` (N,) [m]; of the rows with an orientation (M of
    them): `angle` (M,) [rad] of R_meas R_pred^T, `rpy` (M, 3) the absolute roll-pitch-yaw
    differences [rad], `error_rpy` (M, 3) the absolute roll, pitch, yaw of R_meas R_pred^T."""

    position: np.ndarray
    angle: np.ndarray
    rpy: np.ndarray
    error_rpy: np.ndarray

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def median_position(self) -> float:
        """The median position error [m] (nan without rows)."""
        return float(np.median(self.position)) if len(self) else math.nan


def pose_errors(
    predicted: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray,
    has_orientation: np.ndarray | None = None,
) -> PoseErrors:
    """The PoseErrors of predicted (N, 4, 4) poses against measured positions (N, 3) [m] and
    rotations (N, 3, 3) (has_orientation: (N,) which rows have one; default all)."""
    n = predicted.shape[0]
    has_rot = np.ones(n, dtype=bool) if has_orientation is None else np.asarray(has_orientation)
    dp = np.linalg.norm(positions - predicted[:, :3, 3], axis=1)
    dR = rotations[has_rot] @ np.swapaxes(predicted[has_rot, :3, :3], -1, -2)
    angle = np.linalg.norm(rotvec_from_matrix(dR), axis=1)
    rpy_m = rpy_from_matrix(rotations[has_rot])
    rpy_p = rpy_from_matrix(predicted[has_rot, :3, :3])
    drpy = np.abs((rpy_m - rpy_p + np.pi) % (2 * np.pi) - np.pi)
    erpy = np.abs(rpy_from_matrix(dR))
    return PoseErrors(dp, angle, drpy.reshape(-1, 3), erpy.reshape(-1, 3))


def concatenate_errors(parts: Sequence[PoseErrors]) -> PoseErrors:
    """The PoseErrors of consecutive chunks of rows, as one."""
    if len(parts) == 1:
        return parts[0]
    return PoseErrors(
        np.concatenate([p.position for p in parts]),
        np.concatenate([p.angle for p in parts]),
        np.concatenate([p.rpy for p in parts]).reshape(-1, 3),
        np.concatenate([p.error_rpy for p in parts]).reshape(-1, 3),
    )


def error_stats(errors: PoseErrors, per_pose: bool = True) -> dict[str, Any]:
    """The statistics of pose_error_stats from the rows' errors (per_pose=False: without
    "per_pose_position_mm", as public_stats leaves them)."""
    deg = math.degrees(1.0)
    dp, drpy, erpy = errors.position, errors.rpy, errors.error_rpy
    stats = {
        "n": len(errors),
        "position_mm": _stats(dp, 1e3),
        "orientation_deg": _stats(errors.angle, deg),
        "rpy_deg": {k: _stats(drpy[:, i], deg) for i, k in enumerate(("roll", "pitch", "yaw"))},
        "error_rpy_deg": {
            k: _stats(erpy[:, i], deg) for i, k in enumerate(("roll", "pitch", "yaw"))
        },
    }
    if per_pose:
        stats["per_pose_position_mm"] = (dp * 1e3).tolist()
    return stats


def pose_error_stats(
    predicted: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray,
    has_orientation: np.ndarray | None = None,
) -> dict[str, Any]:
    """Errors of predicted (N, 4, 4) poses against measured positions (N, 3) [m] and rotations.

    Returns {"n", "position_mm": {mean, std, max}, "orientation_deg": {mean, std, max}} (the
    orientation error is the angle of R_meas R_pred^T), plus "rpy_deg": {"roll"|"pitch"|"yaw":
    {mean, std, max}} of the absolute roll-pitch-yaw differences (Table IV's columns),
    "error_rpy_deg": the same of the roll, pitch, yaw of the error rotation R_meas R_pred^T
    itself (its turns about the measurement frame's x, y, z: unlike the differences of two
    poses' angles, bounded by the orientation error whatever way the probe points), and
    "per_pose_position_mm": the position error of each pose.
    """
    return error_stats(pose_errors(predicted, positions, rotations, has_orientation))


def predicted_errors(
    cal: Any, data: Any, targets: Sequence[str], chunk: int | None = None
) -> PoseErrors:
    """The errors of calibration `cal`'s predictions (`predict_targets`; `targets`: the
    target of each row, empty for a one-probe calibration) of a calib.data.dataset.Dataset's
    rows, a chunk of rows at a time (calib.data.dataset.rows_per_chunk(chunk)): the memory of
    a chunk's kinematics, whatever the number of rows. A SingularConfigurationError names
    its pose as the dataset's row index."""
    from calib.data.table import spans
    from calib.errors import SingularConfigurationError

    has_rot = np.asarray(data.has_orientation, bool)
    m = int(has_rot.sum())
    out = PoseErrors(np.empty(len(data)), np.empty(m), np.empty((m, 3)), np.empty((m, 3)))
    done = 0  # rows with an orientation so far
    for sl in spans(len(data), chunk):
        try:
            predicted = cal.predict_targets(data.q[sl], list(targets[sl]))
        except SingularConfigurationError as exc:
            raise exc.shifted(sl.start) from None
        part = pose_errors(predicted, data.positions[sl], data.rotations[sl], has_rot[sl])
        rot = slice(done, done + len(part.angle))
        out.position[sl], out.angle[rot] = part.position, part.angle
        out.rpy[rot], out.error_rpy[rot] = part.rpy, part.error_rpy
        done = rot.stop
    return out


def public_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """The stats without the per-pose list (for tables and summaries)."""
    return {k: v for k, v in stats.items() if k != "per_pose_position_mm"}

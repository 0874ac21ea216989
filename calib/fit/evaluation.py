"""Residual statistics of predicted against measured poses, as `h4 evaluate --json` prints them."""

from __future__ import annotations

import math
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
    n = predicted.shape[0]
    has_rot = np.ones(n, dtype=bool) if has_orientation is None else np.asarray(has_orientation)
    dp = np.linalg.norm(positions - predicted[:, :3, 3], axis=1)
    dR = rotations[has_rot] @ np.swapaxes(predicted[has_rot, :3, :3], -1, -2)
    angle = np.linalg.norm(rotvec_from_matrix(dR), axis=1)
    rpy_m = rpy_from_matrix(rotations[has_rot])
    rpy_p = rpy_from_matrix(predicted[has_rot, :3, :3])
    drpy = np.abs((rpy_m - rpy_p + np.pi) % (2 * np.pi) - np.pi)
    erpy = np.abs(rpy_from_matrix(dR))
    deg = math.degrees(1.0)
    return {
        "n": int(n),
        "position_mm": _stats(dp, 1e3),
        "orientation_deg": _stats(angle, deg),
        "rpy_deg": {k: _stats(drpy[:, i], deg) for i, k in enumerate(("roll", "pitch", "yaw"))},
        "error_rpy_deg": {
            k: _stats(erpy[:, i], deg) for i, k in enumerate(("roll", "pitch", "yaw"))
        },
        "per_pose_position_mm": (dp * 1e3).tolist(),
    }


def public_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """The stats without the per-pose list (for tables and summaries)."""
    return {k: v for k, v in stats.items() if k != "per_pose_position_mm"}

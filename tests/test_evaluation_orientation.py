"""The orientation error's roll, pitch and yaw (`error_rpy_deg` of `h4 evaluate --json`), against
rotations built here by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.fit.evaluation import pose_error_stats
from tests.conftest import rx, ry, rz


def test_error_rpy_is_the_error_rotation_about_the_measurement_axes():
    """A probe pitched 80 deg whose prediction is off by 0.1 deg about the tracker's x: the
    error's roll is 0.1 deg and its pitch and yaw 0, while the differences of the two poses'
    roll-pitch-yaw angles (`rpy_deg`, Table IV's columns) are several times the whole error
    near pitch 90. Catches the error taken in the probe's frame (R_pred^T R_meas: there the
    0.1 deg lies about another axis) or as the difference of the angles; Table IV's columns
    equal scipy's wrapped angle differences, so a value too large fails as well as one too
    small."""
    delta = math.radians(0.1)
    R_meas = np.stack([rz(math.radians(30)) @ ry(math.radians(80)), ry(math.radians(80))])
    R_pred = rx(delta).T @ R_meas  # R_meas = Rx(delta) R_pred
    predicted = np.tile(np.eye(4), (2, 1, 1))
    predicted[:, :3, :3] = R_pred
    stats = pose_error_stats(predicted, np.zeros((2, 3)), R_meas)
    err = stats["error_rpy_deg"]
    assert err["roll"]["max"] == pytest.approx(0.1, abs=1e-9)
    assert err["pitch"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert err["yaw"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert stats["orientation_deg"]["max"] == pytest.approx(0.1, abs=1e-9)
    # Table IV's columns: the wrapped differences of the two poses' angles, by scipy; both
    # sides (a value too small, the error's own angles, fails as well as one too large)
    d = Rotation.from_matrix(R_meas).as_euler("xyz") - Rotation.from_matrix(R_pred).as_euler("xyz")
    d = np.degrees(np.abs(np.remainder(d + np.pi, 2 * np.pi) - np.pi))
    for i, k in enumerate(("roll", "pitch", "yaw")):
        assert stats["rpy_deg"][k]["max"] == pytest.approx(d[:, i].max(), rel=1e-9)
    assert stats["rpy_deg"]["roll"]["max"] > 2 * stats["orientation_deg"]["max"]
    # and the error's own angles are bounded by the error (they cannot be too large either)
    assert max(err[k]["max"] for k in ("roll", "pitch", "yaw")) <= 0.1 + 1e-9


def test_error_rpy_of_position_only_rows_is_null():
    """Rows without an orientation have no error rotation: null (JSON), never NaN or zero.
    Catches the angles computed over every row, measured or not."""
    predicted = np.tile(np.eye(4), (3, 1, 1))
    stats = pose_error_stats(
        predicted, np.zeros((3, 3)), np.tile(np.eye(3), (3, 1, 1)), np.zeros(3, dtype=bool)
    )
    assert stats["error_rpy_deg"]["roll"] == {"mean": None, "std": None, "max": None}

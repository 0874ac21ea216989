"""Orientation figures at the +-180 deg seam of roll (a tool pointing down), and figures of rows
without an orientation: ISO 9283's APa/RPa and `h4 evaluate`'s Table IV columns, against
numbers computed by hand and angles from scipy (not calib.robot.transforms)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.data.dataset import Dataset
from calib.fit.evaluation import pose_error_stats
from calib.use.iso9283 import POSE_IDS, figures_from_dataset, pose_figures
from tests.conftest import rx, ry, rz


def _pose(roll_deg: float, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rx(math.radians(roll_deg))
    T[:3, 3] = p
    return T


def test_iso9283_orientation_across_the_roll_seam():
    """A tool pointing down: command roll 179.995 deg, attained rolls 179.999, -179.999
    (= 180.001), 179.997, -179.997 deg: by hand the differences are 0.004, 0.006, 0.002,
    0.008 deg, APa = 0.005 deg, S_a = sqrt(0.00002 / 3) deg, RPa = 3 S_a. Catches the
    differences not wrapped (APa near -180 deg, RPa hundreds of degrees)."""
    attained = np.array([_pose(r) for r in (179.999, -179.999, 179.997, -179.997)])
    d = pose_figures(attained, _pose(179.995), "P1").to_dict()
    assert d["APa_deg"] == pytest.approx(0.005, abs=1e-9)
    assert d["RPa_deg"] == pytest.approx(3 * math.sqrt(2e-5 / 3), abs=1e-9)
    for k in ("APb_deg", "APc_deg", "RPb_deg", "RPc_deg"):
        assert d[k] == pytest.approx(0.0, abs=1e-9)


class _Command:
    """A calibration stand-in: every configuration commands the identity pose."""

    def predict(self, q: np.ndarray) -> np.ndarray:
        return np.tile(np.eye(4), (len(q), 1, 1))


def test_iso9283_orientation_only_where_every_cycle_has_one():
    """Two cycles per pose, P2's second cycle measured without an orientation (a reflector,
    its rotation the identity placeholder): P2 has no APa/RPa (None, "-" in the table), every
    other pose has them (0.1 deg roll in each cycle -> APa 0.1 deg). Catches the figures
    computed when *some* row of the pose has an orientation, from the placeholder."""
    q, poses, has_rot, pid, cyc = [], [], [], [], []
    for k, p in enumerate(POSE_IDS):
        for c in (1, 2):
            q.append(np.full(6, 0.1 * k))
            poses.append(_pose(0.1))
            has_rot.append(not (p == "P2" and c == 2))
            pid.append(p)
            cyc.append(str(c))
    P = np.array(poses)
    rot = P[:, :3, :3].copy()
    has = np.array(has_rot)
    rot[~has] = np.eye(3)
    data = Dataset(np.array(q), P[:, :3, 3], rot, has, {"pose_id": pid, "cycle": cyc},
                   np.arange(2, len(q) + 2), "cycles.csv")  # fmt: skip
    figs = figures_from_dataset(data, _Command())  # type: ignore[arg-type]
    assert figs["P2"].AP_abc is None and figs["P2"].RP_abc is None
    assert figs["P2"].to_dict()["APa_deg"] is None
    for p in POSE_IDS:
        if p != "P2":
            assert figs[p].to_dict()["APa_deg"] == pytest.approx(0.1, abs=1e-9)


def _scipy_rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw about the fixed x, y, z axes (R = Rz Ry Rx), by scipy."""
    return Rotation.from_matrix(R).as_euler("xyz")


def test_table_iv_columns_across_the_roll_seam():
    """Measured roll 179.95 deg, predicted -179.95 deg (the same 0.1 deg apart as 0.05 and
    -0.05 deg): Table IV's roll column is 0.1 deg, not 359.9. Catches `rpy_deg` differences
    not wrapped."""
    R_meas = np.stack([rx(math.radians(179.95)), rx(math.radians(0.05))])
    R_pred = np.stack([rx(math.radians(-179.95)), rx(math.radians(-0.05))])
    predicted = np.tile(np.eye(4), (2, 1, 1))
    predicted[:, :3, :3] = R_pred
    stats = pose_error_stats(predicted, np.zeros((2, 3)), R_meas)
    assert stats["rpy_deg"]["roll"]["max"] == pytest.approx(0.1, abs=1e-9)
    assert stats["rpy_deg"]["roll"]["mean"] == pytest.approx(0.1, abs=1e-9)
    assert stats["orientation_deg"]["max"] == pytest.approx(0.1, abs=1e-9)


def test_table_iv_columns_equal_the_wrapped_scipy_angle_differences():
    """Poses all over the sphere (pitch within +-85 deg, where roll-pitch-yaw are unique):
    each column's mean and max is that of |wrap(scipy's angles of the measurement - of the
    prediction)|, both ways out of range: catches a column too large (unwrapped, the angles
    of the error rotation) and too small (the differences halved, another convention)."""
    rng = np.random.default_rng(4)
    angles = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, 40),
            rng.uniform(-1.48, 1.48, 40),
            rng.uniform(-np.pi, np.pi, 40),
        ]
    )
    R_meas = Rotation.from_euler("xyz", angles).as_matrix()
    # each prediction off by up to 2 deg about some axis
    R_pred = Rotation.from_rotvec(rng.normal(scale=0.02, size=(40, 3))).as_matrix() @ R_meas
    predicted = np.tile(np.eye(4), (40, 1, 1))
    predicted[:, :3, :3] = R_pred
    stats = pose_error_stats(predicted, np.zeros((40, 3)), R_meas)
    d = _scipy_rpy(R_meas) - _scipy_rpy(R_pred)
    d = np.degrees(np.abs(np.remainder(d + np.pi, 2 * np.pi) - np.pi))
    for i, k in enumerate(("roll", "pitch", "yaw")):
        assert stats["rpy_deg"][k]["mean"] == pytest.approx(d[:, i].mean(), rel=1e-9)
        assert stats["rpy_deg"][k]["max"] == pytest.approx(d[:, i].max(), rel=1e-9)


def test_rz_ry_rx_are_the_scipy_convention():
    """The hand-written oracles of conftest and scipy's 'xyz' agree (so the tests above
    compare like with like)."""
    a, b, c = 0.3, -0.7, 2.1
    np.testing.assert_allclose(
        Rotation.from_euler("xyz", [a, b, c]).as_matrix(), rz(c) @ ry(b) @ rx(a), atol=1e-15
    )

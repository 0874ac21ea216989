"""The simulated laser tracker and the workspace sampler."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.robot.kinematics import evaluate
from calib.robot.structure import parallelogram_structure
from calib.robot.transforms import invert_transforms, rotvec_from_matrix
from testbed.model import default_tool_T
from testbed.parameters import TestbedError
from testbed.tracker import Tracker, place_tracker
from testbed.workspace import sample_configurations


def test_noise_has_the_requested_spread_and_truth_is_exact():
    rng = np.random.default_rng(0)
    tracker = place_tracker(rng)
    T = np.tile(np.eye(4), (20000, 1, 1))
    T[:, :3, 3] = rng.normal(size=(20000, 3))
    m = tracker.measure(T, rng)
    np.testing.assert_allclose(m.true, tracker.base_T @ T, atol=1e-15)
    dp = m.poses[:, :3, 3] - m.true[:, :3, 3]
    np.testing.assert_allclose(dp.std(axis=0), 0.05e-3, rtol=0.03)
    dw = rotvec_from_matrix(m.poses[:, :3, :3] @ np.swapaxes(m.true[:, :3, :3], 1, 2))
    np.testing.assert_allclose(dw.std(axis=0), math.radians(0.01), rtol=0.03)
    assert not m.outlier.any()


def test_outliers():
    rng = np.random.default_rng(1)
    tracker = Tracker(np.eye(4), noise_mm=0.0, noise_deg=0.0, outlier_fraction=0.1)
    m = tracker.measure(np.tile(np.eye(4), (5000, 1, 1)), rng)
    assert 0.08 < m.outlier.mean() < 0.12
    err = np.linalg.norm(m.poses[:, :3, 3] - m.true[:, :3, 3], axis=1)
    np.testing.assert_allclose(err[m.outlier], 5e-3, rtol=1e-12)
    assert np.all(err[~m.outlier] == 0.0)
    with pytest.raises(TestbedError, match="outlier fraction"):
        Tracker(np.eye(4), outlier_fraction=2.0)


def test_tracker_is_several_metres_away_and_rotated():
    for seed in range(5):
        tracker = place_tracker(np.random.default_rng(seed))
        assert 5.0 <= np.linalg.norm(tracker.position[:2]) <= 6.0
        R = invert_transforms(tracker.base_T)[:3, :3]
        assert np.linalg.norm(rotvec_from_matrix(R)) > 1e-3


def test_sampled_configurations_are_valid_and_face_the_tracker(robot):
    rng = np.random.default_rng(3)
    tracker = place_tracker(rng)
    q = sample_configurations(robot, 300, rng, tracker.position, default_tool_T())
    assert q.shape == (300, 6)
    assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
    gamma = q[:, 1] - q[:, 2]
    assert np.all((gamma > robot.gamma_limits[0]) & (gamma < robot.gamma_limits[1]))
    T = evaluate(parallelogram_structure(robot, base=False), q, tool_T=default_tool_T()).poses
    los = tracker.position - T[:, :3, 3]
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    assert np.all(np.einsum("ni,ni->n", T[:, :3, 2], los) > math.cos(math.radians(60.0)))
    # Spread over the workspace, not stuck in a corner.
    assert np.ptp(q[:, 0]) > math.radians(200) and np.ptp(gamma) > math.radians(50)

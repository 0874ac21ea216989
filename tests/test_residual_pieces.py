"""The pieces of calib.fit.residual by hand: the observation operator of a target's lever
(scipy's rotation of the lever, to first order) and the distance from each calibration
configuration to its nearest other one (chord distances written out)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.fit.residual import _nearest, chord, operators


def test_a_turn_of_the_probe_moves_the_target_by_the_turn_cross_the_lever():
    """A (6, 6) of an SMR 0.1-0.2 m from the probe: f = [dtheta; 0] (a small turn, 1e-6 rad)
    gives the position residual R(dtheta) o - o (scipy), and the rotation rows dtheta; f =
    [0; dp] gives dp. Catches the lever's skew with the wrong sign (lever x dtheta)."""
    lever = np.array([[0.12, -0.05, 0.18], [0.0, 0.2, 0.0]])
    A = operators(lever)
    dtheta = np.array([0.3, -0.7, 0.5]) * 1e-6
    dp = np.array([1e-5, 2e-5, -3e-5])
    for i, o in enumerate(lever):
        moved = Rotation.from_rotvec(dtheta).apply(o) - o
        r = A[i] @ np.concatenate([dtheta, np.zeros(3)])
        np.testing.assert_allclose(r[3:], moved, rtol=1e-5, atol=1e-12)  # second order: 1e-13
        np.testing.assert_allclose(r[:3], dtheta, rtol=0, atol=0)
        np.testing.assert_allclose((A[i] @ np.concatenate([np.zeros(3), dp]))[3:], dp)


def test_each_configurations_nearest_is_another_one():
    """Three configurations of two joints, (0, 0), (0.3, 0), (0, 1): chord distances by hand
    2 sin(0.15) (the first two from each other) and 2 sin(0.5) (the third from the first).
    Catches a configuration counted as its own nearest (distance 0: the leave-one-out's taper
    of a lone configuration never applied)."""
    c = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 1.0]])
    assert chord(c, c)[0, 1] == pytest.approx((2 * math.sin(0.15)) ** 2)
    near = _nearest(c, c, skip_self=True)
    expected = [2 * math.sin(0.15), 2 * math.sin(0.15), 2 * math.sin(0.5)]
    np.testing.assert_allclose(near, expected, rtol=1e-12)
    q = np.array([[0.0, 0.9]])
    assert _nearest(c, q)[0] == pytest.approx(2 * math.sin(0.05))

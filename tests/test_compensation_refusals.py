"""What compensation must refuse before a joint file goes to a real robot (a configuration
where the arm is singular, one outside the loop-angle limits), and the joint Jacobian its
Newton steps use, against central differences of a separately written forward model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from calib.compensation import compensate, joint_jacobian
from calib.identify import Calibration
from calib.models import make_model
from calib.transforms import rotvec_from_matrix
from tests.conftest import probe_frame, tracker_frame
from tests.handmodel import HandRobot, forward


def _truth(robot, name: str = "parallelogram+compliance", seed: int = 0) -> Calibration:
    """A kinematic truth: the model with +-1e-3 on every parameter (compliance gains of
    Model 4's size, 1e-3 rad), a tracker 3-5 m away, a probe bracket."""
    model = make_model(name, robot)
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    return Calibration(
        model, x, np.zeros((len(x), len(x))), tracker_frame(rng), probe_frame(rng),
        0, True, (), 5e-5, 1.7e-4, 1.0, 0,
    )  # fmt: skip


def _hand_jacobian(hand: HandRobot, q: np.ndarray, errors: dict, serial: bool, base_T, tool_T,
                   h: float = 1e-6) -> np.ndarray:  # fmt: skip
    """d pose / d q (N, 6, 6), rows [rotation; position], by central differences of
    tests/handmodel.py."""
    J = np.empty((q.shape[0], 6, q.shape[1]))
    for j in range(q.shape[1]):
        qp, qm = q.copy(), q.copy()
        qp[:, j] += h
        qm[:, j] -= h
        Tp = forward(hand, qp, errors, serial=serial, base_T=base_T, tool_T=tool_T)
        Tm = forward(hand, qm, errors, serial=serial, base_T=base_T, tool_T=tool_T)
        J[:, :3, j] = rotvec_from_matrix(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
        J[:, 3:, j] = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
    return J


@pytest.mark.parametrize("name", ["parallelogram+compliance", "serial+compliance"])
def test_joint_jacobian_is_the_derivative_of_the_forward_model(robot, name):
    """The joint Jacobian compensation's Newton uses, with its compliance deflections (gains of
    1e-3 rad), against central differences of tests/handmodel.py's probe pose. Catches a
    Jacobian without the deflection's derivative (its columns for q2 and q2' then off by about
    1e-3 of themselves: Newton still converges, slower, so no end-to-end test notices) and
    one that misses the closure's passive-angle sensitivities."""
    cal = _truth(robot, name, seed=1)
    hand = HandRobot.load()
    q = hand.configurations(12, 4)
    errors = cal.parameters
    _, J = joint_jacobian(cal.model, q, cal.x, cal.base_T, cal.tool_T)
    fd = _hand_jacobian(hand, q, errors, name.startswith("serial"), cal.base_T, cal.tool_T)
    # central differences with h = 1e-6 on poses of a few metres: truncation ~h^2 = 1e-12,
    # rounding ~1e-16 * 5 m / 1e-6 = 5e-10; columns are ~1 (rad/rad, m/rad)
    assert np.abs(J - fd).max() < 5e-8
    # the deflection's derivative is well above that: G ~ 1e-3 times a column of ~1
    fd0 = _hand_jacobian(
        hand, q, {k: v for k, v in errors.items() if not k.startswith("G")},
        name.startswith("serial"), cal.base_T, cal.tool_T,
    )  # fmt: skip
    assert np.abs(fd - fd0).max() > 1e-5


def test_joint_jacobian_of_the_gravity_model(robot):
    """Model 5's deflections depend on the whole arm's configuration (the wrist too): the joint
    Jacobian against central differences of the calibration's own prediction, which has no
    other oracle here (tests/handmodel.py has no gravity regressor). Catches a Jacobian
    without the deflections' derivative for every joint, not only q2 and q2'."""
    cal = _truth(robot, "parallelogram+gravity", seed=2)
    q = HandRobot.load().configurations(12, 5)
    _, J = joint_jacobian(cal.model, q, cal.x, cal.base_T, cal.tool_T)
    h = 1e-6
    for j in range(6):
        qp, qm = q.copy(), q.copy()
        qp[:, j] += h
        qm[:, j] -= h
        Tp, Tm = cal.predict(qp), cal.predict(qm)
        dr = rotvec_from_matrix(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
        dp = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        assert np.abs(J[:, :3, j] - dr).max() < 5e-8, j
        assert np.abs(J[:, 3:, j] - dp).max() < 5e-8, j


def _det_jacobian(hand: HandRobot, q: np.ndarray) -> float:
    return float(np.linalg.det(_hand_jacobian(hand, q[None], {}, False, np.eye(4), np.eye(4))[0]))


def _singular_configuration(hand: HandRobot) -> np.ndarray:
    """A configuration inside every limit where the arm is singular: the joint Jacobian of
    tests/handmodel.py (6 x 6) has a zero determinant. Found by a sign change of the
    determinant along q5 and Brent's method (to 1e-12 rad), not by calib."""
    lo, hi = hand.limits
    for q in hand.configurations(40, 12):
        grid = np.radians(np.linspace(-115.0, 115.0, 47))
        dets = []
        for v in grid:
            qq = q.copy()
            qq[4] = v
            dets.append(_det_jacobian(hand, qq))
        for k in range(len(grid) - 1):
            if dets[k] * dets[k + 1] < 0:

                def f(v: float, q: np.ndarray = q) -> float:
                    qq = q.copy()
                    qq[4] = v
                    return _det_jacobian(hand, qq)

                qs = q.copy()
                qs[4] = brentq(f, grid[k], grid[k + 1], xtol=1e-12)
                if np.all((qs > lo + 0.05) & (qs < hi - 0.05)):
                    return qs
    raise AssertionError("no singular configuration found")


def test_a_target_at_a_singular_configuration_is_refused(robot):
    """A target the nominal arm reaches only at a singular configuration (joint Jacobian of
    rank 5), beside two ordinary ones: compensate refuses it, naming the singularity, and
    solves the others. Catches the condition-number refusal disabled (joints at a singular
    configuration would go to the robot, where a millimetre of model change moves them by
    radians)."""
    hand = HandRobot.load()
    qs = _singular_configuration(hand)
    cal = _truth(robot)
    q = np.vstack([hand.configurations(2, 13), qs[None]])
    zero = np.zeros(len(cal.x))
    targets = cal.model.evaluate(q, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses
    res = compensate(cal, targets, q)
    assert res.ok.tolist() == [True, True, False], res.reasons
    assert "singular configuration" in res.reasons[2], res.reasons[2]


def test_joints_outside_the_loop_angle_limits_are_refused(robot):
    """Targets at q2 - q2' = 140 deg and -> 50 deg: every joint inside its own limits, the loop
    far from folding flat (the singularity margin is 10 deg), but outside the loop's [55, 125]
    deg. compensate refuses them by that limit and solves an ordinary target. Catches the
    loop-angle limit check disabled, which would write those joints to JOINTS.csv."""
    cal = _truth(robot)
    hand = HandRobot.load()
    q = np.vstack([hand.configurations(1, 14)] * 3)
    q[1, 1], q[1, 2] = math.radians(-60.0), math.radians(-200.0)  # gamma = 140 deg
    q[2, 1], q[2, 2] = math.radians(-120.0), math.radians(-170.0)  # gamma = 50 deg
    lo, hi = hand.limits
    assert np.all((q >= lo) & (q <= hi))
    glo, ghi = hand.gamma_limits
    gamma = q[:, 1] - q[:, 2]
    assert gamma[0] > glo and gamma[0] < ghi and gamma[1] > ghi and gamma[2] < glo
    zero = np.zeros(len(cal.x))
    targets = cal.model.evaluate(q, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses
    res = compensate(cal, targets, q)
    assert res.ok.tolist() == [True, False, False], res.reasons
    for i in (1, 2):
        assert "loop-angle limits" in res.reasons[i], res.reasons[i]

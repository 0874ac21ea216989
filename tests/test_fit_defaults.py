"""The fit's defaults on oracles from outside calib's fit: the default tolerance reaches the
least-squares minimum that scipy's own solver finds, and the std of a position-only fit is the
spread of its estimates over repeated campaigns (Monte Carlo), not a formula shared with the
6-DoF path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calib.data.dataset import Dataset
from calib.fit.fit_dataset import identify_dataset
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.kinematics import evaluate
from calib.robot.transforms import matrix_from_rotvec
from tests.conftest import probe_frame, random_q, tracker_frame
from tests.handmodel import HandRobot, forward


def _cost(poses: np.ndarray, P: np.ndarray, R: np.ndarray, sp: float, sr: float) -> float:
    """Half the weighted sum of squares of predicted poses against measured ones, written
    here: positions [m] / sp, the rotation vector of R_meas R_pred^T (scipy) / sr."""
    rp = (poses[:, :3, 3] - P) / sp
    dR = R @ np.swapaxes(poses[:, :3, :3], 1, 2)
    rr = Rotation.from_matrix(dR).as_rotvec() / sr
    return 0.5 * float(np.sum(rp**2) + np.sum(rr**2))


def _model_error(robot, n: int, seed: int, q_seed: int):
    """Model 2 fitted to exact data of a robot with joint compliance (Model 4's truth, gains
    of 5 mrad) at n configurations: the residual does not vanish, so Gauss-Newton converges
    linearly at the end and the tolerance decides where it stops; the start's base frame is
    1 rad off."""
    truth = make_model("parallelogram+compliance", robot)
    model = make_model("parallelogram", robot)
    rng = np.random.default_rng(seed)
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in truth.structure.candidates}
    errors.update({"G1": 5e-3, "G2": -5e-3, "G3": 4e-3})
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = random_q(robot, n, q_seed)
    meas = evaluate(truth.structure, q, errors, base_T=base_T, tool_T=tool_T).poses
    off = np.eye(4)
    off[:3, :3] = matrix_from_rotvec([1.0, -0.5, 1.0 / 3.0])
    return model, q, meas, base_T @ off, tool_T


@pytest.fixture(scope="module")
def model_error_campaign(robot):
    """_model_error at 40 configurations."""
    return _model_error(robot, 40, 0, 5)


def _scipy_minimum(model, q, meas, cal, max_nfev: int = 200) -> float:
    """scipy's least_squares (trust region, tolerances at rounding) from the fit's result,
    over the model's parameters and both frames (a rotation vector and a shift each, applied
    on the fit's frames): the lowest cost it finds."""
    P, R = meas[:, :3, 3], meas[:, :3, :3]
    sp, sr = cal.sigma_pos, cal.sigma_rot
    n = len(cal.x)

    def frame(F: np.ndarray, v: np.ndarray) -> np.ndarray:
        D = np.eye(4)
        D[:3, :3] = Rotation.from_rotvec(v[:3]).as_matrix()
        D[:3, 3] = v[3:]
        return F @ D

    def residual(v: np.ndarray) -> np.ndarray:
        flange = model.evaluate(q, v[:n]).poses
        poses = frame(cal.base_T, v[n : n + 6]) @ flange @ frame(cal.tool_T, v[n + 6 :])
        rp = (poses[:, :3, 3] - P) / sp
        rr = Rotation.from_matrix(R @ np.swapaxes(poses[:, :3, :3], 1, 2)).as_rotvec() / sr
        return np.concatenate([rp.ravel(), rr.ravel()])

    v0 = np.concatenate([cal.x, np.zeros(12)])
    sol = least_squares(residual, v0, method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15,
                        gtol=1e-15, max_nfev=max_nfev)  # fmt: skip
    return min(0.5 * float(sol.fun @ sol.fun), 0.5 * float(residual(v0) @ residual(v0)))


REACHED = 2e-9  # relative cost above scipy's minimum; 3.5e-10 measured (2026-12-23)


@pytest.mark.slow
def test_the_default_tolerance_reaches_the_minimum(model_error_campaign):
    """identify() and identify_dataset() with their default tolerance stop where scipy finds
    no lower cost: within REACHED of it. The solver also stops once the remaining step moves
    every parameter by less than 0.1 % of its std (calib.fit.gauss_newton.STEP_FRACTION), a
    statistically empty remainder: here 3.5e-10 of the cost. Catches a default gain
    tolerance loosened to 1e-2 (0.7 % above the minimum) and a step criterion loosened
    tenfold or more."""
    model, q, meas, base0, tool0 = model_error_campaign
    P, R = meas[:, :3, 3], meas[:, :3, :3]
    cal = identify(model, q, P, R, base_T=base0, tool_T=tool0, robust=False)
    assert cal.converged
    mine = _cost(cal.predict(q), P, R, cal.sigma_pos, cal.sigma_rot)
    assert mine == pytest.approx(cal.history[-1].cost, rel=1e-6)  # the same objective
    best = _scipy_minimum(model, q, meas, cal)
    assert mine <= best * (1 + REACHED), (mine, best)
    data = Dataset(q, P, R, np.ones(len(q), dtype=bool))
    viad = identify_dataset(model, data, base_T=base0, tool_T=tool0, robust=False)
    assert _cost(viad.predict(q), P, R, viad.sigma_pos, viad.sigma_rot) <= best * (1 + REACHED)


# relative cost above scipy's minimum at 200 configurations; 1.5e-12 and 5.9e-12 measured
# (2026-12-23), 5.8e-7 and 1.5e-7 with the tolerance at 1e-6
REACHED_200 = 1e-10


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "q_seed"), [(4, 9), (0, 5)])
def test_the_default_tolerance_reaches_the_minimum_of_a_200_pose_campaign(robot, seed, q_seed):
    """The default tolerance still decides where a campaign of ordinary size stops. The gain
    criterion stops once the Gauss-Newton step's predicted gain is below `tolerance` of the
    cost, that is once the remaining step's Mahalanobis length (in the parameters' stds) is
    below sqrt(tolerance * dof): at 200 poses (1200 rows) 0.035 std for 1e-6 but 3.5e-4 for
    1e-10, and the step criterion (every parameter within 0.1 % of its std) does not fire
    first. So identify() and identify_dataset() (FitOptions) at their default stop within
    REACHED_200 of scipy's minimum, where a default of 1e-6 stopped 1.5e-7 and 5.8e-7 above
    it on these two campaigns (at 40 poses, test_the_default_tolerance_reaches_the_minimum,
    the step criterion decides and 1e-6 goes unseen). scipy starts at the fit's result, so
    ten evaluations reach its minimum (the same digits as two hundred)."""
    model, q, meas, base0, tool0 = _model_error(robot, 200, seed, q_seed)
    P, R = meas[:, :3, 3], meas[:, :3, :3]
    cal = identify(model, q, P, R, base_T=base0, tool_T=tool0, robust=False)
    assert cal.converged
    best = _scipy_minimum(model, q, meas, cal, max_nfev=10)
    mine = _cost(cal.predict(q), P, R, cal.sigma_pos, cal.sigma_rot)
    assert mine <= best * (1 + REACHED_200), (mine - best) / best
    data = Dataset(q, P, R, np.ones(len(q), dtype=bool))
    viad = identify_dataset(model, data, base_T=base0, tool_T=tool0, robust=False)
    theirs = _cost(viad.predict(q), P, R, viad.sigma_pos, viad.sigma_rot)
    assert theirs <= best * (1 + REACHED_200), (theirs - best) / best


N_POSES = 20  # 60 position rows
N_CAMPAIGNS = 40
NOISE_RATIO = 2.0


@pytest.mark.slow
def test_position_only_std_is_the_spread_of_the_estimates(robot):
    """Model 2 fitted to N_CAMPAIGNS position-only campaigns of one truth (tests/handmodel.py)
    at 20 configurations, noise twice the stated sigma, frames given: the reported std is the
    scatter of the estimates (mean ratio 0.85-1.15) and the variance factor estimates
    NOISE_RATIO^2. Catches a position-only fit that counts six rows per pose in the degrees
    of freedom (std and variance factor 1.5-2 times too small here) or weighs positions by
    another sigma; the 6-DoF Monte Carlo (test_reported_std) cannot see either."""
    rng = np.random.default_rng(23)
    model = make_model("parallelogram", robot)
    errors = {n: rng.uniform(-1e-3, 1e-3) for n in model.parameters}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    hand = HandRobot.load()
    q = hand.configurations(N_POSES, 7)
    true = forward(hand, q, errors, base_T=base_T, tool_T=tool_T)
    sp = 0.05e-3
    fits = []
    for _ in range(N_CAMPAIGNS):
        P = true[:, :3, 3] + rng.normal(scale=NOISE_RATIO * sp, size=(N_POSES, 3))
        fits.append(identify(model, q, P, None, sigma_pos=sp, base_T=base_T, tool_T=tool_T,
                             robust=False))  # fmt: skip
    names = fits[0].model.parameters
    assert all(f.model.parameters == names for f in fits)
    X = np.array([f.x for f in fits])
    spread = X.std(axis=0, ddof=1)
    reported = np.array([[f.std[n] for n in names] for f in fits]).mean(axis=0)
    ratio = spread / reported
    # a sample std of 40 scatters by 1/sqrt(78) = 11 % per parameter, the mean over the
    # parameters (correlated) by less
    assert 0.85 < float(np.mean(ratio)) < 1.15, ratio
    dof = 3 * N_POSES - len(names)
    vf = np.array([f.variance_factor for f in fits])
    # chi2 over dof: relative std sqrt(2 / dof) per fit, over 40 fits / sqrt(40)
    assert vf.mean() == pytest.approx(NOISE_RATIO**2, rel=3 * math.sqrt(2 / dof / N_CAMPAIGNS))

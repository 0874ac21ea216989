"""FitOptions, built once, reach every stage and both fit paths; the one Gauss-Newton loop
(calib.fit.gauss_newton) solves the same least squares whichever problem object drives it.

Oracles: a kinematic truth of calib's own model (exact or noisy data), the refit of the clean
poses alone, and the other fit path on the same data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.data.dataset import Dataset
from calib.errors import CalibError
from calib.fit.fit_dataset import identify_dataset
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.fit.target_rows import make_rows
from calib.fit.targets import identify_targets
from calib.robot.kinematics import evaluate
from calib.robot.transforms import matrix_from_rotvec
from tests.conftest import probe_frame, random_q, tracker_frame


def _noisy(robot, name="parallelogram", n=90, seed=0, sigma_pos=0.05e-3):
    model = make_model(name, robot)
    rng = np.random.default_rng(seed)
    s = model.structure
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in s.candidates if not k.startswith("G")}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = random_q(robot, n, 30 + seed)
    true = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    P = true[:, :3, 3] + rng.normal(scale=sigma_pos, size=(n, 3))
    R = matrix_from_rotvec(rng.normal(scale=math.radians(0.01), size=(n, 3))) @ true[:, :3, :3]
    return model, q, P, R


def test_outlier_refits_keep_the_callers_sigma(robot):
    """The refits without the rejected poses weigh the rows with the caller's sigma_pos: the
    robust fit equals a plain fit of the clean poses with that sigma. Catches refits built from
    default options (the tracker's 0.05 mm) instead of the caller's, which moves the estimate by
    a good part of its std (position rows weighted 16x more against the orientation rows)."""
    sigma = 0.2e-3
    model, q, P, R = _noisy(robot, sigma_pos=sigma)
    bad = np.array([7, 40])
    corrupted = P.copy()
    corrupted[bad] += np.array([[0.03, 0.0, 0.0], [0.0, -0.02, 0.01]])
    robust = identify(model, q, corrupted, R, sigma_pos=sigma)
    assert robust.robust is not None and robust.robust.rounds >= 1
    assert [r.index for r in robust.robust.rejected] == bad.tolist()
    keep = np.setdiff1d(np.arange(len(q)), bad)
    clean = identify(model, q[keep], P[keep], R[keep], sigma_pos=sigma, robust=False)
    assert robust.sigma_pos == sigma
    # the parameters are deviations in each fit's own frames: compare what they predict
    qv = random_q(robot, 30, 77)
    std = np.sqrt(np.trace(clean.predicted_position_cov(qv), axis1=1, axis2=2))
    moved = np.linalg.norm(robust.predict(qv)[:, :3, 3] - clean.predict(qv)[:, :3, 3], axis=1)
    assert np.all(moved <= 1e-3 * std)


def test_identify_dataset_passes_every_option_to_either_path(robot):
    """identify_dataset's keywords reach identify's stages (max_iterations=0: the nominal
    robot in the registered frames, no step) and calib.fit.targets' (its rows without sigma
    columns weighted by sigma_pos / sigma_rot, so the reported sigma is the caller's). Catches
    a keyword dropped on the way to either path, or the targets path weighting by its own
    defaults; and x0, which the targets fit does not take, is refused, not ignored."""
    model, q, P, R = _noisy(robot, n=40)
    one = Dataset(q, P, R, np.ones(len(q), bool))
    start = identify_dataset(model, one, max_iterations=0, robust=False)
    assert start.iterations == 0 and np.all(start.x == 0.0)
    assert start.to_dict()["iterations"] == 0
    targets = Dataset(q, P, R, np.ones(len(q), bool), extra={"target": ["probe"] * len(q)})
    cal = identify_dataset(model, targets, sigma_pos=0.1e-3, sigma_rot=math.radians(0.02))
    assert cal.sigma_pos == pytest.approx(0.1e-3) and cal.sigma_rot == pytest.approx(
        math.radians(0.02)
    )
    with pytest.raises(CalibError, match="x0 does not apply"):
        identify_dataset(model, targets, x0=np.zeros(len(model.parameters)))


@pytest.mark.parametrize("orientation", [True, False])
def test_one_probe_fits_the_same_through_either_problem(robot, orientation):
    """One probe measured at every pose is the same least squares for calib.fit.identify's pose
    problem and calib.fit.targets' stacked one (no free offset with a 6-DoF probe; with positions
    only, the probe point's offset is the tool's translation): the same prediction, variance
    factor and std, from different registrations. Catches a weighting, a Jacobian column or a
    covariance scaling wrong in one of the two problems the one loop drives."""
    model, q, P, R = _noisy(robot, seed=3)
    rot = R if orientation else None
    whole = identify(model, q, P, rot, robust=False)
    rows = make_rows(q, P, rot)
    stacked = identify_targets(model, rows, robust=False)
    assert whole.converged and stacked.converged
    assert stacked.variance_factor == pytest.approx(whole.variance_factor, rel=1e-6)
    qv = random_q(robot, 30, 99)
    pw = whole.predict(qv)[:, :3, 3]
    ps = stacked.predict_targets(qv, ["probe"] * len(qv))[:, :3, 3]
    assert np.abs(pw - ps).max() < 1e-9
    if orientation:  # the same parameters: their std agree
        assert whole.model.parameters == stacked.model.parameters
        np.testing.assert_allclose(
            np.sqrt(np.diag(stacked.cov)), np.sqrt(np.diag(whole.cov)), rtol=1e-4
        )


def test_a_start_far_off_is_damped_and_never_raises_the_cost(robot):
    """From a base frame given 1 rad off, full Gauss-Newton steps overshoot: the one loop
    must damp them (Levenberg-Marquardt), take only steps that lower the cost, and still reach
    the truth of noise-free data. Catches a step accepted although it raised the cost (the
    history's cost goes up), or a loop that never damps (no damping in the history)."""
    model = make_model("parallelogram", robot)
    rng = np.random.default_rng(0)
    s = model.structure
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in s.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q, qv = random_q(robot, 60, 5), random_q(robot, 30, 6)
    meas = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    held = evaluate(s, qv, errors, base_T=base_T, tool_T=tool_T).poses
    off = np.eye(4)
    off[:3, :3] = matrix_from_rotvec([1.0, -0.5, 1.0 / 3.0])
    cal = identify(
        model, q, meas[:, :3, 3], meas[:, :3, :3], base_T=base_T @ off, tool_T=tool_T,
        robust=False,
    )  # fmt: skip
    costs = np.array([h.cost for h in cal.history])
    assert cal.converged
    assert max(h.damping for h in cal.history) > 0.0
    assert np.all(np.diff(costs) <= 0.0), costs
    err = np.linalg.norm(cal.predict(qv)[:, :3, 3] - held[:, :3, 3], axis=1)
    assert err.max() * 1e3 <= 1e-4

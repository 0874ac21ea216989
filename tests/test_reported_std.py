"""The standard deviations users read (PARAMS.json's `std`, the summary's std column) against
the spread of the estimates over repeated campaigns: the oracle is the Monte Carlo scatter,
not the covariance formula. The existing covariance tests divide the variance factor back
out, so they cannot see it go missing."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.transforms import matrix_from_rotvec
from calib.use.export import summary_markdown
from tests.conftest import probe_frame, tracker_frame
from tests.handmodel import HandRobot, forward

N_POSES = 12  # 72 rows for 34 parameters: the degrees of freedom (38) are far from the rows
N_CAMPAIGNS = 60
NOISE_RATIO = 2.0  # the true tracker noise over the sigmas the user states


@pytest.fixture(scope="module")
def campaigns(robot):
    """Model 2 fitted to N_CAMPAIGNS noisy measurements of one truth (tests/handmodel.py) at
    the same configurations; the noise is NOISE_RATIO times the stated sigmas, as when a user
    states the tracker's datasheet value and the set-up is worse."""
    rng = np.random.default_rng(17)
    model = make_model("parallelogram", robot)
    errors = {n: rng.uniform(-1e-3, 1e-3) for n in model.parameters}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    hand = HandRobot.load()
    q = hand.configurations(N_POSES, 2)
    true = forward(hand, q, errors, base_T=base_T, tool_T=tool_T)
    sp, sr = 0.05e-3, math.radians(0.01)
    fits = []
    for _ in range(N_CAMPAIGNS):
        P = true[:, :3, 3] + rng.normal(scale=NOISE_RATIO * sp, size=(N_POSES, 3))
        dR = matrix_from_rotvec(rng.normal(scale=NOISE_RATIO * sr, size=(N_POSES, 3)))
        # robust=False: with understated sigmas the outlier test would reject good rows, and
        # the question here is the covariance alone. The base and probe frames are given: a
        # registration from each campaign's data would move the frame the parameters are
        # deviations in, which the covariance (conditional on those frames) does not describe.
        fits.append(identify(model, q, P, dR @ true[:, :3, :3], sigma_pos=sp, sigma_rot=sr,
                             base_T=base_T, tool_T=tool_T, robust=False))  # fmt: skip
    return model, fits


def test_reported_std_is_the_spread_of_the_estimates(campaigns):
    """Catches the covariance without the a-posteriori variance factor (the std would come
    out NOISE_RATIO = 2 times too small) and a variance factor over the rows instead of the
    degrees of freedom (sqrt(72 / 38) = 1.38 times too small), both of which PARAMS.json and
    summary.md would print."""
    model, fits = campaigns
    X = np.array([c.x for c in fits])
    spread = X.std(axis=0, ddof=1)
    reported = np.array([[c.std[n] for n in model.parameters] for c in fits]).mean(axis=0)
    ratio = spread / reported
    # each sample std of 60 scatters by 1/sqrt(2 * 59) = 9%; the mean over 34 parameters
    # (correlated) by less: 0.9-1.1 excludes 1/1.38 and 1/2 by far
    assert 0.9 < float(np.mean(ratio)) < 1.1, ratio
    assert 0.7 < ratio.min() and ratio.max() < 1.35, ratio
    # the variance factor estimates NOISE_RATIO^2 = 4: chi2 over 38 dof has a relative std
    # of sqrt(2 / 38) = 23% per fit, 3% over 60 fits
    vf = np.array([c.variance_factor for c in fits])
    assert 3.6 < vf.mean() < 4.4, vf.mean()


def test_params_json_and_summary_print_that_std(campaigns):
    """What users read: PARAMS.json's `std` and the summary table's std column (mm, degrees)
    are the spread of the estimates, not the a-priori covariance. Catches a std written from
    another matrix, in other units, or as a variance."""
    model, fits = campaigns
    X = np.array([c.x for c in fits])
    spread = dict(zip(model.parameters, X.std(axis=0, ddof=1)))
    cal = fits[0]
    data = json.loads(cal.to_json())
    summary = summary_markdown(cal)
    for name in ("a_2p", "alpha_3p", "d_4", "theta_7"):
        assert 0.65 < data["std"][name] / spread[name] < 1.5, name  # one fit's std: +-25%
        row = re.search(rf"^\| `{name}` \|[^|]*\|[^|]*\| ([0-9.]+) \| (mm|deg) \|$", summary, re.M)
        assert row is not None, name
        scale = 1e3 if row.group(2) == "mm" else math.degrees(1.0)
        assert float(row.group(1)) == pytest.approx(data["std"][name] * scale, abs=1e-4)


def test_std_does_not_depend_on_the_stated_sigmas(robot):
    """The a-posteriori std is invariant to a common scale of the stated sigmas (the variance
    factor absorbs it), so a user who states 0.5 mm instead of 0.05 mm gets the same std.
    Catches the variance factor going missing (the std would scale 10x)."""
    rng = np.random.default_rng(3)
    model = make_model("parallelogram+compliance", robot)
    hand = HandRobot.load()
    errors = {n: rng.uniform(-1e-3, 1e-3) for n in model.parameters}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = hand.configurations(40, 9)
    true = forward(hand, q, errors, base_T=base_T, tool_T=tool_T)
    P = true[:, :3, 3] + rng.normal(scale=0.05e-3, size=(40, 3))
    R = matrix_from_rotvec(rng.normal(scale=math.radians(0.01), size=(40, 3))) @ true[:, :3, :3]
    a = identify(model, q, P, R, sigma_pos=0.05e-3, sigma_rot=math.radians(0.01))
    b = identify(model, q, P, R, sigma_pos=0.5e-3, sigma_rot=math.radians(0.1))
    # the two fits stop at their own convergence test, rounding apart: 4e-13 before the
    # chain's cosines were turned by the theta errors (issue 29), 1.1e-12 after (d_3, whose
    # std is 1.9e-4: 6e-9 of it); a weighting of another ratio moves x by far more
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-11)
    for name in model.parameters:
        assert b.std[name] == pytest.approx(a.std[name], rel=1e-6), name
    assert b.variance_factor == pytest.approx(a.variance_factor / 100, rel=1e-6)

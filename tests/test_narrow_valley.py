"""The narrow campaign's curved valley without noise (issue 31, docs/real-campaigns.md "Why
the wrist pattern creeps"): the q4 = q5 wrist pattern of tests/narrow.py on an IRB 120 whose
reflector positions are the serial model's own at small, seeded deviations (no noise, no
effects: the least squares has an exact zero-residual solution near nominal, so the answer
is known). Plain least squares (no prior) must follow the valley to that solution in a
handful of iterations: it does in 17-19 (six seeds of the deviations), and took 32-40 with
the damping's old floor (1e-12 of the scaled diagonal, the size of the valley's weakest
eigenvalues) and more than 50 without the geodesic acceleration. With noise of 0.01 mm the
same fit's optimum moves about one standard deviation along the valley, tens of millimetres
and degrees away, and neither h4 nor the reference fit reaches it in 25 iterations
(docs/real-campaigns.md): that part is documented, not tested.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from calib.fit.identify import FitOptions
from calib.fit.models import make_model
from calib.fit.target_rows import make_rows
from calib.fit.targets import fit_rows
from calib.robot.description import load_robot
from calib.robot.transforms import matrix_from_rotvec
from tests.narrow import ROBOT, wrist_pattern_grid

# the centre of the testbed's seed-0 narrow campaign [deg] (tests/narrow.py, pattern=True)
CENTRE_DEG = (146.9196, -85.1893, 46.8607, -110.2581, 28.7784, -253.2420)
SIGMA = 1e-5  # [m], the campaigns' 0.01 mm


@pytest.fixture(scope="module")
def exact_pattern_fit():
    """The plain fit of four fifths of the configurations (one cross-validation fold's
    training rows), reflector positions from the model at seeded deviations of the testbed's
    `realistic` sizes (0.3 mm, 0.02 deg), a tracker frame 5 m away, a reflector 60 mm off
    the flange."""
    robot = load_robot(ROBOT)
    model = make_model("serial", robot)
    q = wrist_pattern_grid(np.radians(CENTRE_DEG))
    rng = np.random.default_rng(31)
    angle = np.array([n.startswith(("theta", "alpha", "beta")) for n in model.parameters])
    x_true = rng.normal(size=len(angle)) * np.where(angle, math.radians(0.02), 0.3e-3)
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = matrix_from_rotvec(np.array([0.1, -0.2, 1.9])), [2.7, 4.6, -0.9]
    T = base @ model.evaluate(q, x_true).poses
    positions = np.einsum("nij,j->ni", T[:, :3, :3], [0.012, -0.021, 0.060]) + T[:, :3, 3]
    keep = np.arange(len(q)) % 5 != 1
    rows = make_rows(q[keep], positions[keep], target=["smr1"] * int(keep.sum()),
                     sigma_pos=SIGMA)  # fmt: skip
    return fit_rows(model, rows, FitOptions(sigma_pos=SIGMA, robust=False, prior=False))


def test_the_wrist_patterns_curved_valley_is_followed_to_its_exact_solution(exact_pattern_fit):
    """Without noise the plain fit reaches its zero-residual solution (the residuals at
    rounding level: `floor`) in at most 25 iterations, every accepted step lowering the
    cost. Catches a damping floor at the size of the weakest eigenvalues (each step then
    closes only half the gap in that direction: 40 iterations), the geodesic acceleration
    switched off (straight damped steps creep along the bend: beyond 50), a constant
    damping, or a step criterion that stops short of the solution."""
    cal = exact_pattern_fit
    assert cal.converged and cal.extra["stopped"] == "floor", (cal.iterations, cal.extra)
    assert cal.iterations <= 25, cal.iterations
    rms = math.sqrt(float(np.mean(np.sum(cal.residuals[:, 3:] ** 2, axis=1))))
    assert rms < 1e-9, rms
    costs = [h.cost for h in cal.history]
    assert all(b <= a for a, b in itertools.pairwise(costs))

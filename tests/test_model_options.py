"""Issue 17: the model options `+transmission` (harmonic errors of each joint with its own
angle) and `+joints` (Model 5's gravity deflections at every actuated joint): exact Jacobian
columns, identifiability, and the terms' meaning against separately written formulas."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import CalibError
from calib.fit.identifiability import weighted_matrix
from calib.fit.models import canonical_name, make_model
from calib.robot.gravity import gravity_model
from calib.robot.sampling import random_configurations

OPTION_MODELS = (
    "parallelogram+transmission",
    "parallelogram+compliance+transmission",
    "parallelogram+gravity+joints",
    "parallelogram+gravity+joints+transmission",
    "serial+transmission",
)


@pytest.fixture(scope="module")
def q(robot):
    return random_configurations(robot, 40, np.random.default_rng(11))


@pytest.mark.parametrize("name", OPTION_MODELS)
def test_option_jacobian_columns_match_central_differences(robot, q, name):
    """Catches a wrong harmonic coefficient in a term's Jacobian (h missing from d/dangle), a
    term on the wrong link, or a wrist gravity column through the wrong joint: every column
    of the exact Jacobian (position and rotation rows) against central differences, away from
    zero parameters."""
    m = make_model(name, robot)
    x = np.random.default_rng(3).normal(0.0, 2e-4, len(m.parameters))
    J = m.evaluate(q, x, jacobian=True).jacobian
    h = 1e-6
    for k in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        Pp, Pm = m.evaluate(q, xp).poses, m.evaluate(q, xm).poses
        dp = (Pp[:, :3, 3] - Pm[:, :3, 3]) / (2 * h)
        dR = (Pp[:, :3, :3] - Pm[:, :3, :3]) / (2 * h) @ np.swapaxes(Pp[:, :3, :3], 1, 2)
        w = np.stack([dR[:, 2, 1], dR[:, 0, 2], dR[:, 1, 0]], axis=1)
        scale = max(1.0, float(np.abs(J[:, :, k]).max()))
        assert np.abs(dp - J[:, 3:, k]).max() < 1e-6 * scale, m.parameters[k]
        assert np.abs(w - J[:, :3, k]).max() < 1e-6 * scale, m.parameters[k]


def test_transmission_term_is_a_shift_of_its_joint(robot, q):
    """Catches a term evaluated at the wrong angle or harmonic: TE2s_4 = a in the model equals
    the plain model at q4 + a sin(2 q4), and TE1c_1 = b the plain model at q1 + b cos(q1)
    (written out here; the H4's joint map is the identity)."""
    m = make_model("parallelogram+transmission", robot)
    plain = make_model("parallelogram", robot)
    x = np.zeros(len(m.parameters))
    a, b = 3e-3, -2e-3
    x[m.parameters.index("TE2s_4")] = a
    x[m.parameters.index("TE1c_1")] = b
    shifted = q.copy()
    shifted[:, 3] += a * np.sin(2 * q[:, 3])
    shifted[:, 0] += b * np.cos(q[:, 0])
    got = m.evaluate(q, x).poses
    want = plain.evaluate(shifted, np.zeros(len(plain.parameters))).poses
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("name", OPTION_MODELS)
def test_option_models_are_identifiable(robot, q, name):
    """Catches a dependent parameter kept (a first harmonic of joint 2 beside Model 5's
    K2_mx_2, both cos q2): the weighted, scaled Jacobian of every option model has full column
    rank on 40 random configurations, and Model 5's first harmonics of the loop joints are
    left out of its transmission terms."""
    m = make_model(name, robot)
    J = weighted_matrix(m.evaluate(q, np.zeros(len(m.parameters)), jacobian=True).jacobian)
    J = J / np.linalg.norm(J, axis=0)
    s = np.linalg.svd(J, compute_uv=False)
    assert s[-1] / s[0] > 1e-8, name
    if name.startswith("parallelogram+gravity") and "transmission" in name:
        for dep in ("TE1c_2", "TE1s_2", "TE1c_2p", "TE1s_2p"):
            assert dep not in m.parameters


def test_joints_option_adds_the_wrist_and_not_joint_1(robot):
    """Catches joint 1 (vertical, no gravity torque) getting rounding-noise parameters, or the
    wrist joints missing: `+joints` keeps Model 5's 10 parameters and adds parameters of
    joints 4, 5 and 6 only; its loop columns are Model 5's."""
    g5, gj = gravity_model(robot), gravity_model(robot, True)
    assert gj.selected[: len(g5.selected)] == g5.selected
    extra = {n.split("_")[0] for n in gj.selected[len(g5.selected) :]}
    assert extra == {"K4", "K5", "K6"}


def test_option_names(robot):
    """Catches an alias or an option order that names the same model twice, and an option
    accepted where it means nothing."""
    assert canonical_name("5+transmission+joints") == "parallelogram+gravity+joints+transmission"
    assert canonical_name("2+transmission") == "parallelogram+transmission"
    with pytest.raises(CalibError, match="joints needs parallelogram\\+gravity"):
        canonical_name("4+joints")
    with pytest.raises(CalibError, match="unknown or repeated option 'wind'"):
        canonical_name("4+wind")

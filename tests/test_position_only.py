"""Position-only and mixed datasets: the parameters positions cannot identify are dropped and
named; the others are recovered on a known kinematic truth."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import IdentifiabilityError
from calib.fit.calibration import calibration_from_dict
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.kinematics import evaluate
from tests.conftest import probe_frame, random_q, tracker_frame

TOOL_ROTATIONS = {"theta_6", "alpha_6", "theta_7"}


def _truth(robot, name, seed, n=90):
    """Errors on the model's own (complete, minimal) parameters only, so that identified values
    can be compared with them one by one; the tool's rotations are left at 0 because positions
    cannot see them."""
    model = make_model(name, robot)
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    x[[model.parameters.index(p) for p in TOOL_ROTATIONS]] = 0.0
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q, qv = random_q(robot, n, 10 + seed), random_q(robot, n, 20 + seed)
    meas = model.evaluate(q, x, base_T=base_T, tool_T=tool_T).poses
    held = model.evaluate(qv, x, base_T=base_T, tool_T=tool_T).poses
    return model, dict(zip(model.parameters, x)), base_T, tool_T, q, meas, qv, held


@pytest.mark.parametrize(("name", "seed"), [("parallelogram", 0), ("parallelogram+compliance", 1)])
def test_position_only_recovers_the_position_identifiable_parameters(robot, name, seed):
    model, truth, base_T, tool_T, q, meas, qv, held = _truth(robot, name, seed)
    cal = identify(model, q, meas[:, :3, 3], None, base_T=base_T, tool_T=tool_T)
    assert cal.converged
    assert dict(cal.dropped).keys() == TOOL_ROTATIONS
    assert all(reason.startswith("a combination of ") for _, reason in cal.dropped)
    assert cal.model.parameters == tuple(p for p in model.parameters if p not in TOOL_ROTATIONS)
    for p, value in cal.parameters.items():
        assert abs(value - truth[p]) < 1e-9, (p, value, truth[p])
    err = np.linalg.norm(cal.predict(qv)[:, :3, 3] - held[:, :3, 3], axis=1)
    assert err.max() < 1e-9


def test_position_only_with_registered_frames_predicts_positions(robot):
    """From a tracker metres away and turned any way (registration without orientation)."""
    model, _, _, _, q, meas, qv, held = _truth(robot, "parallelogram+compliance", 2)
    cal = identify(model, q, meas[:, :3, 3], None)
    assert set(dict(cal.dropped)) == TOOL_ROTATIONS
    err = np.linalg.norm(cal.predict(qv)[:, :3, 3] - held[:, :3, 3], axis=1)
    assert err.max() < 1e-9


def test_mixed_dataset_identifies_everything(robot):
    """A quarter of the rows with orientation is enough for the tool orientation."""
    model, _, _, _, q, meas, qv, held = _truth(robot, "parallelogram", 3)
    has_rot = np.arange(len(q)) % 4 == 0
    R = np.where(has_rot[:, None, None], meas[:, :3, :3], np.eye(3))
    cal = identify(model, q, meas[:, :3, 3], R, has_orientation=has_rot)
    assert cal.dropped == () and cal.model.parameters == model.parameters
    np.testing.assert_allclose(cal.predict(qv), held, atol=1e-9)


def test_full_orientation_deficient_pose_set_still_raises(robot):
    model = make_model("parallelogram", robot)
    q = random_q(robot, 60, seed=5)
    q[:, 0] = 0.3
    truth = evaluate(model.structure, q).poses
    with pytest.raises(IdentifiabilityError, match=r"identifies only \d+ of 34"):
        identify(model, q, truth[:, :3, 3], truth[:, :3, :3])


def test_dropped_parameters_are_in_params_json_and_read_back(robot):
    model, _, _, _, q, meas, qv, _ = _truth(robot, "parallelogram", 4, n=60)
    cal = identify(model, q, meas[:, :3, 3], None)
    data = cal.to_dict()
    assert set(data["dropped"]) == TOOL_ROTATIONS and not set(data["parameters"]) & TOOL_ROTATIONS
    back = calibration_from_dict(data)
    assert back.dropped == cal.dropped
    np.testing.assert_array_equal(back.predict(qv), cal.predict(qv))

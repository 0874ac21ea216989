"""The calibrated robot description `h4 calibrate` writes (PARAMS.robot.toml), for every model:
read back by tests/handmodel.py (tomllib and plain 4x4 products, not calib's loader), the new
description at zero error with the frames and gains of its [calibration] table predicts what
the calibration predicts."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from calib.fit.models import make_model, models_for
from calib.robot.description import load_robot
from calib.use.export import calibrated_robot_toml, load_calibrated_robot
from tests.conftest import kinematic_truth as _truth
from tests.handmodel import HandRobot, forward


@pytest.mark.parametrize("name", models_for(load_robot()))  # the H4's (serial+gravity:
# tests/test_serial_gravity.py)
def test_exported_description_predicts_like_the_calibration(robot, tmp_path, name):
    """Catches an identified value that export drops or puts on the wrong link (Model 1's
    theta_2, which the serial virtual joint also carries, folded into link 2 but not into the
    forearm: with these deviations of up to 1e-3 the exported robot predicts 1 mm off; the CLI
    only prints that mismatch), for every model including the
    plain serial one that the other round-trip test leaves out."""
    cal = _truth(robot, name, seed=2)
    text, diff = calibrated_robot_toml(cal, "PARAMS.json")
    q = HandRobot.load().configurations(40, 6)
    want = cal.predict(q)
    c = tomllib.loads(text)["calibration"]
    if name != "parallelogram+gravity":  # tests/handmodel.py has no gravity regressor
        got = forward(
            HandRobot.from_text(text), q, c["deviations"], serial=name.startswith("serial"),
            base_T=np.array(c["base_T"]), tool_T=np.array(c["tool_T"]),
        )  # fmt: skip
        # the values are written with repr (exact doubles): only rounding in the products
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    path = tmp_path / "PARAMS.robot.toml"
    path.write_text(text)
    assert load_robot(path).name == robot.name  # an ordinary description
    back = load_calibrated_robot(path).predict(q)
    if name == "parallelogram+gravity":
        # Model 5's regressor comes from the description's nominal kinematics, which the
        # export changes by the identified deviations (1e-3 here): the deflections change by
        # about 1e-3 of themselves (calib/robot/gravity.py), micrometres at the probe. The summary
        # prints that mismatch; it must be the one the writer measured, to a factor 2.
        mismatch = np.abs(back - want)[:, :3, 3].max()
        assert mismatch < 3e-5 and 0.5 < mismatch / diff < 2.0, (mismatch, diff)
    else:
        np.testing.assert_allclose(back, want, rtol=0, atol=1e-12)
        assert diff < 1e-12  # what the writer checked agrees
    # and the deviations are large enough that a lost one shows
    nominal = (
        make_model(name, robot)
        .evaluate(q, np.zeros(len(cal.x)), base_T=cal.base_T, tool_T=cal.tool_T)
        .poses
    )
    assert np.abs(nominal - want)[:, :3, 3].max() > 1e-3

"""Errors carry their data: the pose of a singular configuration is an attribute, so that a
file's row can be named without parsing the message back."""

import numpy as np
import pytest

from calib.errors import SingularConfigurationError
from calib.fit.models import make_model
from calib.robot.description import load_robot
from calib.robot.sampling import crank_for_gamma


def test_a_folded_loop_names_its_pose_as_data():
    """The third of four configurations has its parallelogram folded flat: the error's `pose`
    is 2 and `named` / `shifted` rename it without parsing. Catches a raise site that builds
    the message by hand without the pose (the callers that name the file's row would then
    fall back to 'pose 2' or lose the row)."""
    robot = load_robot("smart_h4")
    q = np.tile(np.array(robot.home), (4, 1))
    crank_for_gamma(robot, q[2:3], 0.0)
    model = make_model("parallelogram", robot)
    with pytest.raises(SingularConfigurationError) as info:
        model.evaluate(q, np.zeros(len(model.parameters)))
    exc = info.value
    assert exc.pose == 2
    assert str(exc) == f"pose 2: {exc.detail}" and "folding flat" in exc.detail
    assert str(exc.named("DATA.csv: row 4")) == f"DATA.csv: row 4: {exc.detail}"
    moved = exc.shifted(2048)
    assert moved.pose == 2050 and str(moved).startswith("pose 2050: ")

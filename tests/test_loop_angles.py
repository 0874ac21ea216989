"""The loop's passive angles of the compiled pass taken only when read (issue 29): the kernel
writes the coupler's and the lever's cosines and sines, and `calib.robot.fused._loop_angles`
takes their atan2 on the first read of `Evaluation.passive`. The two atan2 were a sixth of
a pass of poses, and a fit never reads the angles. The oracle of the angles is the numpy
path (`calib.robot.four_bar`'s closure, from its own acos and atan2)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot import kernels_pose
from calib.robot.description import load_robot
from calib.robot.sampling import random_configurations


@pytest.fixture
def atan2_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The poses each call of `kernels_pose.passive_angles` takes the angles of."""
    calls: list[int] = []
    angles = kernels_pose.passive_angles

    def counted(trig: np.ndarray, out: np.ndarray) -> None:
        calls.append(trig.shape[1])
        angles(trig, out)

    monkeypatch.setattr(kernels_pose, "passive_angles", counted)
    return calls


def test_the_angles_read_are_the_numpy_paths_taken_once(robot, monkeypatch, atan2_calls):
    """The compiled pass's passive angles equal the numpy path's to 1e-13 rad, in (-pi, pi],
    at poses all round the loop, with errors on every length; read twice they are taken once.
    Catches the cosines and sines written in each other's rows (an angle of pi/2 - psi), an
    atan2 of (cos, sin), and angles taken anew at every read."""
    from calib.robot import chain_batch

    model = make_model("parallelogram+compliance", robot)
    q = random_configurations(robot, 300, np.random.default_rng(11))
    x = np.random.default_rng(12).uniform(-2e-3, 2e-3, len(model.parameters))
    monkeypatch.setattr(chain_batch, "compiled", lambda: False)
    want = dict(model.evaluate(q, x).passive)
    monkeypatch.setattr(chain_batch, "compiled", lambda: True)
    ev = model.evaluate(q, x, jacobian=True)
    assert atan2_calls == []  # none taken before a read
    assert set(ev.passive) == set(want) == {"3p", "4p"}
    for name, angle in want.items():
        got = ev.passive[name]
        assert np.all(np.abs(got) <= math.pi)
        wrapped = (got - angle + math.pi) % (2 * math.pi) - math.pi
        assert float(np.abs(wrapped).max()) < 1e-13, name
    assert ev.passive["3p"] is ev.passive["3p"]
    assert atan2_calls == [300]
    with pytest.raises(KeyError):
        ev.passive["2"]


def test_a_fit_never_takes_the_angles(robot, compiled_path, atan2_calls):
    """A chunked fit on the compiled pass (its registration, linearizations, residual and
    gradient passes) takes no passive angle: catches angles taken by the kernel or by
    `fused.run` at every evaluation, the cost this change takes out of every pass."""
    model = make_model("parallelogram+compliance", robot)
    rng = np.random.default_rng(13)
    q = random_configurations(robot, 150, rng)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    meas = model.evaluate(q, x).poses
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3], chunk=64, robust=False)
    assert cal.converged
    assert atan2_calls == []


def test_a_chain_without_a_loop_has_no_passive_angles(compiled_path, atan2_calls):
    """A serial arm's compiled evaluation: no passive angle, none taken."""
    robot = load_robot(Path(__file__).resolve().parents[1] / "calib" / "robots" / "ur10e.toml")
    model = make_model("serial", robot)
    q = random_configurations(robot, 20, np.random.default_rng(14))
    ev = model.evaluate(q, np.zeros(len(model.parameters)))
    assert len(ev.passive) == 0 and dict(ev.passive) == {}
    assert atan2_calls == []

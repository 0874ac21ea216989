"""The registration's last Gauss-Newton step (`calib.fit.registration._final_step`): near the
minimum the cost's rounding, about 1e-12 of it with positions metres from the tracker, decides
whether a step of 1e-11 m lowers it, so Gauss-Newton with step halving stopped at a point the
rounding's draw chose. On another CPU (this machine's AVX-512 BLAS) `h4 evaluate --register`'s
median misfit on tests/data/chunked/moved50.csv moved by 8e-7 of itself from what the golden
file holds. The oracle is the problem's own optimality: the gradient J^T r (central
differences, the registration's own residuals) at the frames returned, and the frames of
measurements moved by one unit in the last place."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.data.dataset import read_dataset
from calib.fit import registration
from calib.fit.calibration import load_calibration

HERE = Path(__file__).parent / "data" / "chunked"


@pytest.fixture(scope="module")
def moved():
    cal = load_calibration(str(HERE / "PARAMS.json"))
    return cal, read_dataset(HERE / "moved50.csv", cal.model.robot.joint_columns)


def _register(cal, data, positions):
    return registration.register_frames(
        cal, data.q, positions, data.rotations, data.has_orientation, ("base", "tool")
    )


def _pose(reg) -> np.ndarray:
    return np.concatenate([reg.calibration.base_T[:3].ravel(), reg.calibration.tool_T[:3].ravel()])


def test_registered_frames_do_not_depend_on_the_roundings_draw(moved):
    """Half the measured coordinates moved up by one unit in the last place (five draws): the
    registered base and tool frames move by less than 2e-13 (m, and rotation matrix entries),
    their median misfit by less than 2e-13 m. Without the final step they moved by up to
    1.4e-11 and 1e-12 (measured). Catches a final step dropped, one taken only when the
    halving fails (not after a step that gained nothing) and one whose bound lets no step
    through."""
    cal, data = moved
    base = _register(cal, data, data.positions)
    rng = np.random.default_rng(0)
    for _ in range(5):
        positions = data.positions.copy()
        up = rng.random(positions.shape) < 0.5
        positions[up] = np.nextafter(positions[up], np.inf)
        other = _register(cal, data, positions)
        assert float(np.abs(_pose(other) - _pose(base)).max()) < 2e-13
        assert abs(other.misfit_after - base.misfit_after) < 2e-13


def test_the_final_step_ends_where_the_gradient_vanishes(moved, monkeypatch):
    """At the registered frames the cost's gradient J^T r (the registration's own residuals,
    its own central differences) is at the rounding level of its terms: under 1e-9 of
    |J|^T |r| for every frame component, where the iteration without the final step left it
    at 1e-7. Catches a final step of the wrong sign (twice as far on the other side)."""
    cal, data = moved
    seen = []
    gauss_newton = registration._gauss_newton

    def kept(problem, x):
        got = gauss_newton(problem, x)
        seen.append((problem, got[0]))
        return got

    monkeypatch.setattr(registration, "_gauss_newton", kept)
    _register(cal, data, data.positions)
    problem, x = seen[-1]
    r = problem.residuals(x)
    J = problem.jacobian(x)
    scale = np.abs(J).T @ np.abs(r)
    assert np.all(np.abs(J.T @ r) <= 1e-9 * scale)
    # and without the final step, the point the halving left: the gradient well above it
    monkeypatch.setattr(registration, "FINAL_STEP", 0.0)
    seen.clear()
    _register(cal, data, data.positions)
    problem, x0 = seen[-1]
    r0 = problem.residuals(x0)
    assert np.abs(problem.jacobian(x0).T @ r0).max() > 1e-8 * scale.max()

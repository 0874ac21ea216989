"""`calib.fit.rigid.refine`, the best base and tool frames of the nominal baseline (`h4
check`'s nominal misfit, crossvalidate's baseline): the weighted least squares of the poses'
residuals with the robot held at its flange poses. The oracle is scipy's least_squares on a
residual written here from 4 x 4 matrices and scipy's rotations (not calib's), on a campaign
made here: flange poses about a metre across, the tracker 5 m away (where the cost's rounding
is about 1e-12 of it), measured through known frames with noise."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
from scipy.spatial.transform import Rotation

from calib.fit import gauss_newton, rigid

SIGMA = (5e-5, 1.7e-4)  # [m, rad]


def _frame(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


@pytest.fixture(scope="module")
def campaign():
    """Flange poses (N, 4, 4), measured positions and rotations through the true frames with
    noise, which rows carry an orientation, and a rough start (the true frames moved)."""
    rng = np.random.default_rng(5)
    n = 400
    flange = np.tile(np.eye(4), (n, 1, 1))
    flange[:, :3, :3] = Rotation.random(n, random_state=6).as_matrix()
    flange[:, :3, 3] = rng.uniform(-0.8, 0.8, (n, 3)) + [0.5, 0.0, 1.0]
    base = _frame([0.1, -0.3, 2.2], [2.4, -4.9, -1.4])
    tool = _frame([0.0, 1.5, 0.1], [0.1, 0.0, 0.15])
    true = base @ flange @ tool
    positions = true[:, :3, 3] + rng.normal(0, SIGMA[0], (n, 3))
    noise = Rotation.from_rotvec(rng.normal(0, SIGMA[1], (n, 3))).as_matrix()
    rotations = noise @ true[:, :3, :3]
    has = rng.random(n) < 0.7
    start = (_frame([0.1003, -0.2995, 2.2004], [2.401, -4.902, -1.397]),
             _frame([0.0004, 1.4997, 0.1002], [0.099, 0.002, 0.151]))  # fmt: skip
    return flange, positions, rotations, has, start


def _residual_here(flange, positions, rotations, has):
    """The weighted residuals of frames given as 12 numbers (base rotation vector and
    translation, tool's), from 4 x 4 products and scipy's rotations."""

    def residual(z: np.ndarray) -> np.ndarray:
        pred = _frame(z[:3], z[3:6]) @ flange @ _frame(z[6:9], z[9:])
        dp = (positions - pred[:, :3, 3]) / SIGMA[0]
        err = Rotation.from_matrix(rotations[has]) * Rotation.from_matrix(pred[has, :3, :3]).inv()
        return np.concatenate([dp.ravel(), (err.as_rotvec() / SIGMA[1]).ravel()])

    return residual


def _as_numbers(base: np.ndarray, tool: np.ndarray) -> np.ndarray:
    r = Rotation.from_matrix
    return np.concatenate(
        [r(base[:3, :3]).as_rotvec(), base[:3, 3], r(tool[:3, :3]).as_rotvec(), tool[:3, 3]]
    )


def test_refined_frames_are_scipys_least_squares(campaign):
    """refine from a rough start reaches scipy's least squares of the same residuals (its own
    formula) to 1e-10 (m, rad): catches a residual whose orientation is the predicted times
    the measured (not the measured times the predicted's inverse), the tool's rotation
    applied on the wrong side, and rows without orientation counted with one."""
    flange, positions, rotations, has, start = campaign
    base, tool = rigid.refine(flange, positions, rotations, has, start, SIGMA)
    residual = _residual_here(flange, positions, rotations, has)
    want = scipy.optimize.least_squares(
        residual, _as_numbers(*start), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15
    ).x
    got = _as_numbers(base, tool)
    assert float(np.abs(got - want).max()) < 1e-10
    assert np.sum(residual(got) ** 2) <= np.sum(residual(want) ** 2) * (1 + 1e-12)


def test_refine_takes_the_last_rounding_level_step_and_stops(campaign, monkeypatch):
    """Where the Gauss-Newton step is at rounding level, `small_least_squares` takes it and
    stops: refine needs at most 3 iterations of 25 residual evaluations here (it took 7, its
    damped steps dithering at the cost's rounding), and half the measured coordinates moved
    by one unit in the last place move the frames by under 1e-12. Catches the final step
    dropped (the dithering back) and one taken at any size (the damping's test skipped)."""
    flange, positions, rotations, has, start = campaign
    calls = [0]
    small = gauss_newton.small_least_squares

    def counted(residual, x):
        def r(z):
            calls[0] += 1
            return residual(z)

        return small(r, x)

    monkeypatch.setattr(gauss_newton, "small_least_squares", counted)
    base, tool = rigid.refine(flange, positions, rotations, has, start, SIGMA)
    assert calls[0] <= 3 * 25 + 1
    rng = np.random.default_rng(7)
    for _ in range(3):
        moved = positions.copy()
        up = rng.random(moved.shape) < 0.5
        moved[up] = np.nextafter(moved[up], np.inf)
        b2, t2 = rigid.refine(flange, moved, rotations, has, start, SIGMA)
        assert float(np.abs(_as_numbers(b2, t2) - _as_numbers(base, tool)).max()) < 1e-12


def test_refine_runs_on_one_blas_thread(campaign, monkeypatch):
    """refine's products are thin (3 columns, a row per measurement): two BLAS threads took
    `h4 check` on 100,000 rows from 8 s to 12-19 s on a loaded 2-core machine. Each residual
    evaluation runs with every BLAS library at one thread."""
    from calib import blas

    flange, positions, rotations, has, start = campaign
    libs = blas._blas_libraries()
    if not libs or max(lib.get_num_threads() for lib in libs) == 1:
        for lib in libs:
            lib.set_num_threads(2)  # (restored below) so that the limit has something to do
    seen: list[int] = []
    small = gauss_newton.small_least_squares

    def watched(residual, x):
        def r(z):
            seen.append(max(lib.get_num_threads() for lib in libs))
            return residual(z)

        return small(r, x)

    monkeypatch.setattr(gauss_newton, "small_least_squares", watched)
    before = [lib.get_num_threads() for lib in libs]
    try:
        rigid.refine(flange, positions, rotations, has, start, SIGMA)
    finally:
        for lib, k in zip(libs, before, strict=True):
            lib.set_num_threads(k)
    assert seen and set(seen) == {1}
    assert [lib.get_num_threads() for lib in libs] == before

"""The chunked fit's registration from sums folded in chunk by chunk (issue 29, branch regsum:
calib.fit.rigid.RegistrationSums). Oracles: the frames of a registration written here with
scipy (least squares of the rotations over rotation vectors, the translations from the
stacked 3n x 6 system, positions alone the full least squares), and the whole-array
`register` that the small fits, h4 evaluate --register's golden outputs and main's chunked fit
use, at 1e-12."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from calib.fit import identify as identify_module
from calib.fit.identify import FitOptions, identify, measurements, registered_nominal
from calib.fit.models import make_model
from calib.fit.rigid import RegistrationSums, register
from calib.robot.description import load_robot
from calib.robot.double_loop import double_loop_structure, evaluate_double_loop
from calib.robot.kinematics import evaluate
from calib.robot.sampling import random_configurations
from calib.robot.transforms import matrix_from_rotvec, transform_from_rt
from tests.test_fast_path import FIT_RTOL

N = 203  # poses; chunks of 50 leave a short last one (3 poses)
CHUNK = 50
BASE = transform_from_rt(matrix_from_rotvec([0.3, -1.2, 2.1]), [2.5, -1.0, 0.7])  # 2.8 m away
TOOL = transform_from_rt(matrix_from_rotvec([0.2, 0.4, -0.1]), [0.08, -0.03, 0.2])


@pytest.fixture(scope="module")
def campaign(robot):
    """Flange poses of the Smart H4, measurements through BASE and TOOL with 0.05 mm and
    0.2 mrad of noise: (flange, positions, rotations)."""
    model = make_model("parallelogram+compliance", robot)
    q = random_configurations(robot, N, np.random.default_rng(5))
    flange = evaluate(model.structure, q).poses
    meas = BASE @ flange @ TOOL
    rng = np.random.default_rng(6)
    P = meas[:, :3, 3] + rng.normal(scale=5e-5, size=(N, 3))
    R = matrix_from_rotvec(rng.normal(scale=2e-4, size=(N, 3))) @ meas[:, :3, :3]
    return flange, P, R


def _summed(flange, P, R=None, has=None, chunk=CHUNK) -> RegistrationSums:
    sums = RegistrationSums()
    for a in range(0, len(P), chunk):
        sl = slice(a, a + chunk)
        sums.add(flange[sl], P[sl], None if R is None else R[sl], None if has is None else has[sl])
    return sums


def _oracle_rotations(flange, R, has):
    """argmin over R_B, R_T of sum ||R_B RF_i R_T - RM_i||^2 over the oriented poses."""
    RF, RM = flange[has, :3, :3], R[has]

    def res(v):
        return (matrix_from_rotvec(v[:3]) @ RF @ matrix_from_rotvec(v[3:]) - RM).ravel()

    start = np.concatenate([_rotvec(BASE[:3, :3]), _rotvec(TOOL[:3, :3])]) + 0.01
    v = least_squares(res, start, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    return matrix_from_rotvec(v[:3]), matrix_from_rotvec(v[3:])


def _rotvec(R):
    from calib.robot.transforms import rotvec_from_matrix

    return rotvec_from_matrix(R)


def _oracle_translations(flange, P, R_B):
    """t_B, t_T from the stacked rows [I, R_B RF_i] [t_B; t_T] = p_i - R_B pF_i."""
    n = len(P)
    A = np.zeros((3 * n, 6))
    A[:, :3] = np.tile(np.eye(3), (n, 1))
    A[:, 3:] = (R_B @ flange[:, :3, :3]).reshape(3 * n, 3)
    b = (P - flange[:, :3, 3] @ R_B.T).reshape(-1)
    sol = np.linalg.lstsq(A, b, rcond=None)[0]
    return sol[:3], sol[3:]


@pytest.mark.parametrize("measured", ["all", "some"])
def test_sums_find_the_oracles_frames_with_rotations(campaign, measured):
    """Noisy poses with every or two thirds of the rotations (the others carry a wrong
    rotation, which must never be summed), summed in chunks of 50 (the last of 3 poses): the
    frames of scipy's rotation least squares and the stacked translations, and main's
    whole-array `register` at 1e-12. Catches a chunk's sums skipped or counted twice, the
    unoriented rows' rotations summed, a centring term of the translations missing."""
    flange, P, R = campaign
    has = np.ones(N, bool)
    R = R.copy()
    if measured == "some":
        has[::3] = False
        R[~has] = matrix_from_rotvec([0.0, 0.0, 1.0])  # not the pose's: must be ignored
    B, T = _summed(flange, P, R, has).register(tolerance=1e-13)
    R_B, R_T = _oracle_rotations(flange, R, has)
    t_B, t_T = _oracle_translations(flange, P, R_B)
    np.testing.assert_allclose(B[:3, :3], R_B, rtol=0, atol=1e-11)
    np.testing.assert_allclose(T[:3, :3], R_T, rtol=0, atol=1e-11)
    np.testing.assert_allclose(B[:3, 3], t_B, rtol=0, atol=1e-10)
    np.testing.assert_allclose(T[:3, 3], t_T, rtol=0, atol=1e-10)
    assert np.abs(B - BASE).max() < 1e-3  # and near the truth (noise)
    whole = register(flange, P, R, has)  # the default tolerance: the same iterations
    got = _summed(flange, P, R, has).register()
    for g, w in zip(got, whole):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)


def test_sums_find_the_oracles_frames_from_positions_alone(campaign):
    """Positions only: alternating Kabsch and the translations converge to the least squares
    of |R_B (pF_i + RF_i t_T) + t_B - p_i| over the base and the probe offset (scipy here);
    and main's `register` at 1e-12. Catches Kabsch's cross-covariance from the sums taken
    transposed or uncentred (its mean term dropped), the probe offset's term of it dropped."""
    flange, P, _ = campaign
    RF, pF = flange[:, :3, :3], flange[:, :3, 3]

    def res(v):
        R_B = matrix_from_rotvec(v[:3])
        return ((pF + RF @ v[6:]) @ R_B.T + v[3:6] - P).ravel()

    start = np.concatenate([_rotvec(BASE[:3, :3]), BASE[:3, 3], TOOL[:3, 3]]) + 0.01
    v = least_squares(res, start, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    B, T = _summed(flange, P).register(iterations=500, tolerance=1e-14)
    np.testing.assert_allclose(B[:3, :3], matrix_from_rotvec(v[:3]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(B[:3, 3], v[3:6], rtol=0, atol=1e-8)
    np.testing.assert_allclose(T[:3, 3], v[6:], rtol=0, atol=1e-8)
    assert np.array_equal(T[:3, :3], np.eye(3))
    whole = register(flange, P)
    for g, w in zip(_summed(flange, P).register(), whole):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)


@pytest.mark.parametrize("chunk", [1, 7, N])
def test_sums_do_not_depend_on_the_chunks(campaign, chunk):
    """One pose at a time, 7 (not dividing 203) and all at once: the same frames to 1e-12,
    with and without rotations, the tracker 30 m further off (the sums are taken about the
    first chunk's mean position)."""
    flange, P, R = campaign
    far = P + [30.0, -20.0, 10.0]
    has = np.arange(N) % 4 != 0
    for rot, h in ((R, has), (None, None)):
        whole = register(flange, far, rot, h)
        for g, w in zip(_summed(flange, far, rot, h, chunk).register(), whole):
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-11)


def test_sums_split_a_level_flanges_height_as_register_does():
    """A palletizer's level flange leaves the probe's height to the base: the sums take the
    same null-space split as `register`, the probe at the known tool position's height (or
    the flange's without one), with rotations and from positions alone."""
    robot = load_robot("abb_irb460")
    s = double_loop_structure(robot)
    qq = random_configurations(robot, 90, np.random.default_rng(3))
    flange = evaluate_double_loop(s, qq).poses
    meas = BASE @ flange @ TOOL
    P = meas[:, :3, 3]
    known = np.array([0.08, -0.03, 0.2])
    for rot, has in ((meas[:, :3, :3], np.ones(90, bool)), (None, None)):
        for tool_position in (known, None):
            got = _summed(flange, P, rot, has, 40).register(tool_position=tool_position)
            whole = register(flange, P, rot, has, tool_position=tool_position)
            for g, w in zip(got, whole):
                np.testing.assert_allclose(g, w, rtol=0, atol=1e-9)
            height = 0.0 if tool_position is None else 0.2
            assert abs(got[1][2, 3] - height) < 1e-9


def test_a_chunked_fit_registers_from_the_sums(robot, monkeypatch):
    """A fit by chunks (some poses without a rotation) never calls the whole-array
    `register`, and its parameters are the unchunked fit's within test_fast_path's FIT_RTOL
    of the largest, its frames to 1e-12: catches the chunked fit starting from other frames
    (the base and tool parameters would take up the difference)."""
    model = make_model("parallelogram", robot)
    q = random_configurations(robot, 150, np.random.default_rng(8))
    true = evaluate(model.structure, q, {"a_2": 1e-3, "d_1": -5e-4}).poses
    meas = BASE @ true @ TOOL
    rng = np.random.default_rng(9)
    P = meas[:, :3, 3] + rng.normal(scale=5e-5, size=(150, 3))
    has = np.arange(150) % 5 != 0
    whole = identify(model, q, P, meas[:, :3, :3], has_orientation=has, robust=False)

    def refused(*args, **kwargs):
        raise AssertionError("register called on the whole poses")

    monkeypatch.setattr(identify_module, "register", refused)
    chunked = identify(model, q, P, meas[:, :3, :3], has_orientation=has, robust=False, chunk=37)
    assert chunked.iterations == whole.iterations
    assert np.abs(chunked.x - whole.x).max() <= FIT_RTOL * np.abs(whole.x).max()
    np.testing.assert_allclose(chunked.base_T, whole.base_T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(chunked.tool_T, whole.tool_T, rtol=0, atol=1e-12)
    data = measurements(model, q, P, meas[:, :3, :3], has)
    nominal = registered_nominal(model, data, FitOptions(chunk=37))  # the warm start's frames
    np.testing.assert_allclose(nominal.base_T, whole.base_T, rtol=0, atol=1e-12)


def test_given_frames_take_no_registration_pass(robot, monkeypatch):
    """With both frames given a chunked fit evaluates no poses for a registration (the
    linearizations compute the chunks' joint terms): the unchunked fit in those frames."""
    model = make_model("parallelogram", robot)
    q = random_configurations(robot, 120, np.random.default_rng(10))
    meas = BASE @ evaluate(model.structure, q, {"a_2": 1e-3}).poses @ TOOL
    P, R = meas[:, :3, 3], meas[:, :3, :3]
    want = identify(model, q, P, R, base_T=BASE, tool_T=TOOL, robust=False)

    def refused(*args, **kwargs):
        raise AssertionError("a registration pass with both frames given")

    monkeypatch.setattr(identify_module, "chunked_registration", refused)
    got = identify(model, q, P, R, base_T=BASE, tool_T=TOOL, robust=False, chunk=50)
    assert np.abs(got.x - want.x).max() <= FIT_RTOL * np.abs(want.x).max()
    assert got.iterations == want.iterations and np.array_equal(got.base_T, BASE)

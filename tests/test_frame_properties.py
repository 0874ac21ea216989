"""Property-based tests (hypothesis) of the angle and frame utilities every command relies on:
angle wrapping (ISO 9283, the four-bar), the orientation differences of `h4 evaluate` and
ISO 9283 at any orientation, quaternion / rotation-vector / roll-pitch-yaw round trips near
their seams, registration under any tracker placement, and the joint rule's representatives.
Oracles: scipy.spatial.transform (not calib.robot.transforms), arithmetic modulo a turn, and exact
data made here. Modest example counts and no deadline: the machine is shared."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from calib.fit.evaluation import pose_error_stats
from calib.fit.models import make_model
from calib.fit.plausibility import LIMIT_TOLERANCE, TURN, representatives
from calib.fit.rigid import register
from calib.robot import four_bar
from calib.robot.description import load_robot
from calib.robot.transforms import (
    matrix_from_quat,
    matrix_from_rotvec,
    matrix_from_rpy,
    quat_from_matrix,
    rotvec_from_matrix,
    rpy_from_matrix,
    transform_from_rt,
)
from calib.use import iso9283
from tests.conftest import random_q

# derandomize: the same examples on every run (a CI failure reproduces), no example database
SETTINGS = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)

angles = st.floats(-50.0, 50.0, allow_nan=False)  # [rad]: several turns either way
small = st.floats(-0.17, 0.17, allow_nan=False)  # [rad]: within 10 deg
unit = st.floats(-1.0, 1.0, allow_nan=False)
# angles anywhere, and often within 0.3 rad of the +-pi seam, where wrapping matters
seam_angles = st.one_of(
    angles,
    st.floats(math.pi - 0.3, math.pi + 0.3, allow_nan=False),
    st.floats(-math.pi - 0.3, -math.pi + 0.3, allow_nan=False),
)


@st.composite
def rotations(draw, near_pi: bool = False) -> np.ndarray:
    """A rotation matrix from an axis and an angle (any angle, or within 0.14 rad of pi,
    where the rotation vector's skew part vanishes and calib switches method)."""
    axis = np.array([draw(unit), draw(unit), draw(unit)])
    assume(np.linalg.norm(axis) > 0.1)
    axis /= np.linalg.norm(axis)
    lo = math.pi - 0.14 if near_pi else 0.0
    angle = draw(st.floats(lo, math.pi, allow_nan=False))
    return Rotation.from_rotvec(axis * angle).as_matrix()


# --- wrapping -----------------------------------------------------------------------------------


@SETTINGS
@given(a=seam_angles)
def test_wraps_land_in_one_turn_and_differ_by_whole_turns(a):
    """Both wraps give a value in [-pi, pi] that differs from the input by a whole number of
    turns, and leave angles already inside alone."""
    for wrap in (iso9283._wrap, four_bar._wrap):
        w = float(wrap(np.array([a]))[0])
        assert -math.pi - 1e-12 <= w <= math.pi + 1e-12
        turns = (a - w) / TURN
        assert abs(turns - round(turns)) < 1e-9
        if -math.pi < a < math.pi:
            assert w == pytest.approx(a, abs=1e-12)
    # ISO 9283's differences are documented in (-pi, pi]: +180 deg stays +180
    w = float(iso9283._wrap(np.array([a]))[0])
    assert -math.pi < w <= math.pi
    assert float(iso9283._wrap(np.array([math.pi]))[0]) == math.pi


# --- orientation differences -----------------------------------------------------------------


@SETTINGS
@given(R=rotations(), w=st.tuples(small, small, small))
def test_orientation_error_is_scipys_angle_whatever_the_orientation(R, w):
    """The orientation error of `h4 evaluate` is the angle of R_meas R_pred^T (scipy's
    magnitude), and the error's roll/pitch/yaw are bounded by it, at any orientation."""
    dR = Rotation.from_rotvec(w).as_matrix()
    predicted = np.eye(4)[None].copy()
    predicted[0, :3, :3] = R
    stats = pose_error_stats(predicted, np.zeros((1, 3)), (dR @ R)[None])
    angle = math.degrees(np.linalg.norm(w))
    assert stats["orientation_deg"]["max"] == pytest.approx(angle, abs=1e-7)
    for k in ("roll", "pitch", "yaw"):
        assert stats["error_rpy_deg"][k]["max"] <= angle + 1e-7


@SETTINGS
@given(roll=seam_angles, pitch=st.floats(-1.4, 1.4), yaw=seam_angles, d=small)
def test_table_iv_roll_column_is_the_roll_change_at_any_roll(roll, pitch, yaw, d):
    """A prediction whose roll differs from the measurement's by d (pitch and yaw equal):
    the roll column is |d| wherever the roll is, the +-180 deg seam included."""
    R_meas = Rotation.from_euler("xyz", [roll + d, pitch, yaw]).as_matrix()
    R_pred = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()
    predicted = np.eye(4)[None].copy()
    predicted[0, :3, :3] = R_pred
    stats = pose_error_stats(predicted, np.zeros((1, 3)), R_meas[None])
    assert stats["rpy_deg"]["roll"]["max"] == pytest.approx(abs(math.degrees(d)), abs=1e-6)


@SETTINGS
@given(roll=seam_angles, d=st.lists(small, min_size=2, max_size=6))
def test_iso9283_apa_is_the_mean_roll_change_at_any_roll(roll, d):
    """Cycles whose rolls differ from the command's by d_j: APa = mean(d), RPa = 3 S(d),
    wherever the command's roll is (the seam included)."""
    command = np.eye(4)
    command[:3, :3] = Rotation.from_euler("x", roll).as_matrix()
    attained = np.tile(np.eye(4), (len(d), 1, 1))
    attained[:, :3, :3] = Rotation.from_euler("x", (roll + np.array(d))[:, None]).as_matrix()
    f = iso9283.pose_figures(attained, command)
    assert f.AP_abc is not None and f.RP_abc is not None
    assert f.AP_abc[0] == pytest.approx(np.mean(d), abs=1e-9)
    assert f.RP_abc[0] == pytest.approx(3 * np.std(d, ddof=1), abs=1e-9)


# --- round trips --------------------------------------------------------------------------------


def test_one_matrix_quaternion_is_the_batch_one_bit_for_bit():
    """quat_from_matrix of one (3, 3) matrix (Python floats) against the batched code on the
    same matrices, each of Shepperd's four candidates chosen (turns near 0, and by pi about x,
    y, z, where the largest diagonal term is the w, x, y or z one), and scipy's quaternion
    (up to sign). Catches a term of one branch mistyped, which the round trip on random
    turns may not reach, and a sign convention that differs between the two paths."""
    rng = np.random.default_rng(3)
    turns = [rng.normal(scale=0.3, size=3)]
    for axis in np.eye(3):
        turns += [axis * (math.pi - 0.2) + rng.normal(scale=0.05, size=3) for _ in range(4)]
    R = matrix_from_rotvec(np.array(turns * 3) * np.repeat([[1.0], [1.0], [-1.0]], 13, axis=0))
    batch = quat_from_matrix(R)
    assert {int(np.argmax(np.abs(q))) for q in batch} == {0, 1, 2, 3}
    for Ri, qb in zip(R, batch):
        one = quat_from_matrix(Ri)
        assert np.array_equal(one, qb)
        xyzw = Rotation.from_matrix(Ri).as_quat()
        assert (
            np.abs(one - np.r_[xyzw[3], xyzw[:3]]).max() < 1e-12
            or np.abs(one + np.r_[xyzw[3], xyzw[:3]]).max() < 1e-12
        )


@SETTINGS
@given(R=st.one_of(rotations(), rotations(near_pi=True)))
def test_quaternion_and_rotation_vector_round_trips(R):
    """Matrix -> quaternion -> matrix and matrix -> rotation vector -> matrix return the
    matrix, near pi too; the quaternion is unit with w >= 0 and +-scipy's; the rotation
    vector is scipy's up to the sign flip at exactly pi."""
    q = quat_from_matrix(R)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12) and q[0] >= 0
    np.testing.assert_allclose(matrix_from_quat(q), R, atol=1e-12)
    xyzw = Rotation.from_matrix(R).as_quat()
    s = np.r_[xyzw[3], xyzw[:3]]
    assert min(np.abs(q - s).max(), np.abs(q + s).max()) < 1e-9
    w = rotvec_from_matrix(R)
    np.testing.assert_allclose(matrix_from_rotvec(w), R, atol=1e-9)
    assert np.linalg.norm(w) <= math.pi + 1e-9
    ws = Rotation.from_matrix(R).as_rotvec()
    if np.linalg.norm(ws) < math.pi - 1e-6:
        np.testing.assert_allclose(w, ws, atol=1e-8)


@SETTINGS
@given(roll=angles, pitch=st.floats(-1.55, 1.55), yaw=angles)
def test_rpy_round_trip_is_scipys_xyz(roll, pitch, yaw):
    """rpy -> matrix is scipy's extrinsic 'xyz'; matrix -> rpy returns the angles modulo a
    turn (pitch within +-89 deg, where they are unique)."""
    R = matrix_from_rpy([roll, pitch, yaw])
    np.testing.assert_allclose(
        R, Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix(), atol=1e-12
    )
    back = rpy_from_matrix(R)
    d = np.remainder(back - [roll, pitch, yaw] + math.pi, TURN) - math.pi
    assert np.abs(d).max() < 1e-6


# --- registration under any tracker placement -------------------------------------------------


@pytest.fixture(scope="module")
def irb120_flange():
    robot = load_robot("abb_irb120")
    model = make_model("serial", robot)
    q = random_q(robot, 12, 9)
    return model.evaluate(q, np.zeros(len(model.parameters))).poses


@SETTINGS
@given(
    RB=rotations(),
    RT=rotations(),
    tB=st.tuples(*[st.floats(-10.0, 10.0)] * 3),
    tT=st.tuples(*[st.floats(-0.3, 0.3)] * 3),
    orientation=st.booleans(),
)
def test_registration_recovers_any_tracker_placement(irb120_flange, RB, RT, tB, tT, orientation):
    """Exact measurements of the nominal robot through any base frame (any rotation, up to 10
    m away) and any probe: the registered frames reproduce every measured position (and
    orientation, when measured) to register()'s tolerance. Positions only, the tool's
    rotation is unobservable and left at I; its offset is still found."""
    B, T = transform_from_rt(RB, np.array(tB)), transform_from_rt(RT, np.array(tT))
    poses = B @ irb120_flange @ T
    n = len(poses)
    has = np.full(n, orientation)
    B_hat, T_hat = register(irb120_flange, poses[:, :3, 3], poses[:, :3, :3], has)
    pred = B_hat @ irb120_flange @ T_hat
    assert np.abs(pred[:, :3, 3] - poses[:, :3, 3]).max() < 1e-4
    if orientation:
        assert np.abs(pred[:, :3, :3] - poses[:, :3, :3]).max() < 1e-4


# --- the joint rule's representatives ----------------------------------------------------------


@pytest.fixture(scope="module", params=["smart_h4", "ur10e"])
def rule_robot(request):
    return load_robot(request.param)


@SETTINGS
@given(data=st.data())
def test_representatives_are_the_nearest_turn_inside(rule_robot, data):
    """For joints inside the limits, any number of whole turns added: each value comes back
    inside its limits, a whole number of turns from what was given, with no fewer turns
    possible; values given inside are returned bit for bit; a value with no representative
    inside is refused (ok False) and left as it was."""
    robot = rule_robot
    lo, hi = robot.lower, robot.upper
    J = len(lo)
    frac = np.array(data.draw(st.lists(st.floats(0.0, 1.0), min_size=J, max_size=J)))
    k = np.array(data.draw(st.lists(st.integers(-3, 3), min_size=J, max_size=J)))
    inside = lo + frac * (hi - lo)
    given_q = inside + k * TURN
    out, ok = representatives(robot, given_q[None])
    out, ok = out[0], ok[0]
    assert ok.all()
    assert np.all(out >= lo - LIMIT_TOLERANCE) and np.all(out <= hi + LIMIT_TOLERANCE)
    turns = (out - given_q) / TURN
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)
    for j in range(J):
        fewer = given_q[j] + np.sign(turns[j]) * (abs(round(turns[j])) - 1) * TURN
        if round(turns[j]) != 0:
            assert not lo[j] - LIMIT_TOLERANCE <= fewer <= hi[j] + LIMIT_TOLERANCE
    was_inside = (given_q >= lo) & (given_q <= hi)
    assert np.array_equal(out[was_inside], given_q[was_inside])
    # a joint whose limits span less than a turn: a value in the gap has no representative
    spans = hi - lo
    j = int(np.argmin(spans))
    if spans[j] < TURN - 1e-3:
        gap = hi[j] + data.draw(st.floats(1e-3, 1.0)) * (TURN - spans[j] - 1e-6)
        q = inside.copy()
        q[j] = gap
        o2, ok2 = representatives(robot, q[None])
        assert not ok2[0, j] and o2[0, j] == gap

"""Identification against known truth: Table III, recovery with base and tool, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.errors import CalibError, SingularConfigurationError
from calib.fit.calibration import calibration_from_dict
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.fit.rigid import register
from calib.robot.kinematics import evaluate
from calib.robot.transforms import matrix_from_rotvec
from testbed import paper
from testbed.experiments.paper_sim import table3_fit
from tests.conftest import probe_frame, random_q, tracker_frame

LOOSE = {"a_2p", "alpha_2p", "a_3p", "theta_4"}  # within 0.01 (paper-notes)


@pytest.fixture(scope="module")
def table3():
    return table3_fit(seed=0)


def test_table3_values_match_the_paper(table3):
    cal, _ = table3
    # d_3 absorbs alpha_4p * a_3 on top of the printed group (paper-notes)
    expected = dict(paper.TABLE3_IDENTIFIED)
    expected["d_3"] = paper.TABLE3_IDENTIFIED["d_3"] - paper.TABLE3_INPUT["alpha_4p"] * 0.25
    for name, value in cal.parameters.items():
        tol = 0.01 if name in LOOSE | {"d_3"} else 0.001
        assert abs(value * 1e3 - expected[name]) <= tol, (name, value * 1e3, expected[name])


def test_table3_converges_fast_to_a_tiny_residual(table3):
    cal, info = table3
    assert cal.converged and cal.iterations <= 6
    assert info["nominal_error"]["position_mm"]["mean"] > 5.0  # the errors were large
    assert info["residual"]["position_mm"]["mean"] <= 1e-4


def test_table3_same_values_for_another_pose_set(table3):
    a, _ = table3
    b, _ = table3_fit(seed=7, n_poses=60)
    for name in a.model.parameters:
        assert abs(a.parameters[name] - b.parameters[name]) < 2e-5 * 1e-3 * 1e3, name


def _scenario(robot, model, magnitude, seed, n=90):
    rng = np.random.default_rng(seed)
    s = model.structure
    errors = {
        name: rng.uniform(-magnitude, magnitude)
        for name in s.candidates
        if not name.startswith("G")
    }
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q, qv = random_q(robot, n, 100 + seed), random_q(robot, n, 200 + seed)
    meas = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    held = evaluate(s, qv, errors, base_T=base_T, tool_T=tool_T).poses
    return rng, q, meas, qv, held


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_small_errors_with_base_and_tool_exactly(robot, seed):
    model = make_model("parallelogram", robot)
    _, q, meas, qv, held = _scenario(robot, model, 1e-3, seed)
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    assert cal.converged
    err = np.linalg.norm(cal.predict(qv)[:, :3, 3] - held[:, :3, 3], axis=1)
    assert err.mean() * 1e3 <= 1e-4
    dR = cal.predict(qv)[:, :3, :3] @ np.swapaxes(held[:, :3, :3], 1, 2)
    assert (
        np.degrees(np.arccos(np.clip((np.trace(dR, axis1=1, axis2=2) - 1) / 2, -1, 1))).max() < 1e-5
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paper_size_errors_leave_only_second_order_terms(robot, seed):
    model = make_model("parallelogram+compliance", robot)
    _, q, meas, qv, held = _scenario(robot, model, 4e-3, seed)
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    err = np.linalg.norm(cal.predict(qv)[:, :3, 3] - held[:, :3, 3], axis=1)
    assert err.mean() * 1e3 <= 0.01


def test_held_out_error_with_noise_matches_the_covariance(robot):
    model = make_model("parallelogram", robot)
    observed, predicted = [], []
    for seed in range(10):
        rng, q, meas, qv, held = _scenario(robot, model, 1e-3, seed)
        P = meas[:, :3, 3] + rng.normal(scale=0.05e-3, size=(len(q), 3))
        R = (
            matrix_from_rotvec(rng.normal(scale=math.radians(0.01), size=(len(q), 3)))
            @ meas[:, :3, :3]
        )
        cal = identify(model, q, P, R)
        err = np.linalg.norm(cal.predict(qv)[:, :3, 3] - held[:, :3, 3], axis=1)
        observed.append(np.mean(err**2))
        # the a-priori covariance (the noise level is known here)
        C = cal.predicted_position_cov(qv) / cal.variance_factor
        predicted.append(np.mean(np.trace(C, axis1=1, axis2=2)))
        # chi2 over 540 - 34 = 506 dof, divided by them: std sqrt(2 / dof) = 0.063; 3 std
        assert 0.8 < cal.variance_factor < 1.2
    ratio = math.sqrt(np.mean(observed) / np.mean(predicted))
    assert 0.8 <= ratio <= 1.2, ratio


@pytest.mark.parametrize("fraction", [0.0, 1.0])
def test_chord_test_ends_at_the_gauss_newton_solution(robot, monkeypatch, fraction):
    """Ending with the chord test (the previous Jacobian, the new residual) gives the same fit
    as taking the Jacobian at every point (fraction 0), and so does chord-testing every step
    (fraction 1, which exercises the fall-back to a fresh Jacobian when the test fails)."""
    import calib.fit.gauss_newton as gn

    model = make_model("parallelogram+compliance", robot)
    rng, q, meas, _, _ = _scenario(robot, model, 2e-3, 4)
    P = meas[:, :3, 3] + rng.normal(scale=0.05e-3, size=(len(q), 3))
    R = matrix_from_rotvec(rng.normal(scale=math.radians(0.01), size=(len(q), 3))) @ meas[:, :3, :3]
    default = identify(model, q, P, R)
    monkeypatch.setattr(gn, "CHORD_FRACTION", fraction)
    other = identify(model, q, P, R)
    assert default.converged and other.converged
    assert abs(other.history[-1].cost - default.history[-1].cost) <= 1e-9 * default.history[-1].cost
    # parameters agree to far below their standard deviations, and so do the deviations
    std = np.sqrt(np.diag(default.cov))
    assert np.all(np.abs(other.x - default.x) <= 1e-4 * std)
    assert np.allclose(np.sqrt(np.diag(other.cov)), std, rtol=1e-4)


def test_registration_finds_a_far_turned_tracker(robot):
    rng = np.random.default_rng(3)
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    model = make_model("parallelogram", robot)
    q = random_q(robot, 40, 1)
    flange = evaluate(model.structure, q).poses
    meas = base_T @ flange @ tool_T
    B, T = register(flange, meas[:, :3, 3], meas[:, :3, :3], np.ones(len(q), bool), tolerance=1e-13)
    np.testing.assert_allclose(B, base_T, atol=1e-9)
    np.testing.assert_allclose(T, tool_T, atol=1e-9)


def test_params_round_trip_predicts_the_same(robot):
    model = make_model("serial+compliance", robot)
    _, q, meas, qv, _ = _scenario(robot, model, 1e-3, 4, n=40)
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    import json

    back = calibration_from_dict(json.loads(cal.to_json()))
    np.testing.assert_array_equal(back.predict(qv), cal.predict(qv))
    assert back.model.name == "serial+compliance" and back.parameters == cal.parameters


# --- bad input ---------------------------------------------------------------------------


@pytest.fixture()
def clean(robot):
    model = make_model("parallelogram", robot)
    _, q, meas, _, _ = _scenario(robot, model, 1e-3, 0, n=30)
    return model, q, meas


def test_nan_in_measurements_names_the_pose(clean):
    model, q, meas = clean
    P = meas[:, :3, 3].copy()
    P[7, 1] = np.nan
    with pytest.raises(CalibError, match=r"^pose 7: positions contain NaN or inf$"):
        identify(model, q, P, meas[:, :3, :3])


def test_inf_in_joints_names_the_pose(clean):
    model, q, meas = clean
    q = q.copy()
    q[2, 0] = np.inf
    with pytest.raises(CalibError, match=r"^pose 2: joints contain NaN or inf$"):
        identify(model, q, meas[:, :3, 3], meas[:, :3, :3])


def test_wrong_shapes_are_named(clean):
    model, q, meas = clean
    with pytest.raises(CalibError, match=r"joints must have shape \(N, 6\)"):
        identify(model, q[:, :5], meas[:, :3, 3], meas[:, :3, :3])
    with pytest.raises(CalibError, match=r"positions must have shape \(30, 3\)"):
        identify(model, q, meas[:20, :3, 3], meas[:, :3, :3])


def test_fewer_measurements_than_parameters(clean):
    model, q, meas = clean
    with pytest.raises(CalibError, match="5 poses give 30 measurement rows, fewer than the 34"):
        identify(model, q[:5], meas[:5, :3, 3], meas[:5, :3, :3])


def test_singular_configuration_is_named_with_its_label(clean):
    model, q, meas = clean
    q = q.copy()
    q[4, 2] = q[4, 1] - math.radians(179.0)
    with pytest.raises(SingularConfigurationError, match=r"^row 6 \(pose_id p4\): parallelogram"):
        identify(model, q, meas[:, :3, 3], meas[:, :3, :3],
                 labels=[f"row {i + 2} (pose_id p{i})" for i in range(len(q))])  # fmt: skip


def test_unknown_model_and_parameter_names(robot):
    with pytest.raises(CalibError, match=r"unknown model 'parallelepiped' \(models: serial, "):
        make_model("parallelepiped", robot)
    with pytest.raises(CalibError, match="unknown parameter 'a_8'"):
        make_model("parallelogram", robot, parameters=("a_8",))

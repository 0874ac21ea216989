"""Issue 3, Must show 1 and 2: the testbed's loop against calib's planar and spatial closures,
gravity off, 200 random poses."""

from __future__ import annotations

import numpy as np
import pytest

from calib.robot.kinematics import evaluate
from calib.robot.spatial_closure import spatial_passive_angles
from calib.robot.structure import parallelogram_structure
from calib.robot.transforms import rotvec_from_matrix
from testbed.equilibrium import solve_equilibrium
from testbed.model import Physics
from testbed.model_build import build_true_robot
from testbed.parameters import error_preset, planar_loop_only
from testbed.workspace import sample_configurations

N = 200


@pytest.fixture(scope="module")
def q(robot):
    return sample_configurations(robot, N, np.random.default_rng(11))


def _pose_errors(A, B):
    dp = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    dw = np.linalg.norm(rotvec_from_matrix(A[:, :3, :3] @ np.swapaxes(B[:, :3, :3], 1, 2)), axis=1)
    return dp, dw


@pytest.mark.parametrize("preset", ["paper", "realistic"])
def test_in_plane_loop_errors_match_the_planar_closure(robot, q, preset):
    """Loop links with a, theta errors only, every other parameter any error: MuJoCo's probe
    equals calib's exact model to 1e-9 m and 1e-9 rad; the loop closes below 1e-12 m."""
    errors = planar_loop_only(robot, error_preset(robot, preset, 5))
    assert any(k.startswith(("d_", "alpha_", "beta_")) for k in errors)  # out of the loop
    true = build_true_robot(robot, errors, Physics(gravity=False))
    eq = solve_equilibrium(true, q)
    ev = evaluate(parallelogram_structure(robot), q, errors, tool_T=true.tool_T)
    dp, dw = _pose_errors(eq.probe_T, ev.poses)
    assert dp.max() < 1e-9 and dw.max() < 1e-9
    assert eq.closure_violation.max() < 1e-12
    assert np.abs(eq.slide).max() < 1e-12
    # And the errors are large enough that a wrong mapping could not pass.
    dp0, _ = _pose_errors(
        eq.probe_T, evaluate(parallelogram_structure(robot), q, tool_T=true.tool_T).poses
    )
    assert dp0.min() > 1e-4


@pytest.mark.parametrize(("preset", "lo", "hi"), [("paper", 5e-6, 5e-4), ("realistic", 5e-7, 1e-4)])
def test_planar_closure_is_second_order_and_spatial_closure_is_exact(robot, q, preset, lo, hi):
    """Every error type: the planar closure is off at second order (measured: up to about
    0.05 mm with `paper`, 0.02 mm with `realistic`); calib's spatial closure reproduces the
    testbed to 1e-9 m."""
    errors = error_preset(robot, preset, 5)
    true = build_true_robot(robot, errors, Physics(gravity=False))
    eq = solve_equilibrium(true, q)
    assert eq.closure_violation.max() < 1e-12
    structure = parallelogram_structure(robot)
    planar = evaluate(structure, q, errors, tool_T=true.tool_T).poses
    dp, _ = _pose_errors(eq.probe_T, planar)
    assert lo < dp.max() < hi
    # Second order, not first: with every error halved the planar closure's miss drops by
    # 4 (measured 3.98-4.01; the third-order remainder is about 1% at these sizes). Catches
    # a planar closure off at first order, which the range above would let pass.
    half = {k: v / 2 for k, v in errors.items()}
    true_h = build_true_robot(robot, half, Physics(gravity=False))
    dp_h, _ = _pose_errors(
        solve_equilibrium(true_h, q).probe_T,
        evaluate(structure, q, half, tool_T=true_h.tool_T).poses,
    )
    assert 3.8 < dp.max() / dp_h.max() < 4.2
    sc = spatial_passive_angles(structure, q, errors)
    np.testing.assert_allclose(sc.slide, eq.slide, atol=1e-12)
    spatial = parallelogram_structure(robot, closure="spatial")
    ev = evaluate(spatial, q, errors, tool_T=true.tool_T)
    dp, dw = _pose_errors(eq.probe_T, ev.poses)
    assert dp.max() < 1e-9 and dw.max() < 1e-9


def test_spatial_closure_equals_planar_for_in_plane_errors(robot, q):
    errors = planar_loop_only(robot, error_preset(robot, "paper", 2))
    structure = parallelogram_structure(robot)
    ev = evaluate(structure, q, errors)
    sc = spatial_passive_angles(structure, q, errors)
    np.testing.assert_allclose(sc.coupler, ev.passive["3p"], atol=1e-13)
    np.testing.assert_allclose(sc.lever, ev.passive["4p"], atol=1e-13)
    assert np.abs(sc.slide).max() < 1e-13

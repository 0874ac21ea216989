"""Exact kinematics: the closure against geometry and the paper's Eq. 16-17, the Jacobian
against central finite differences, batching against single calls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.errors import CalibError, SingularConfigurationError
from calib.fit.models import make_model, models_for
from calib.robot.description import load_robot as _load_robot
from calib.robot.four_bar import solve_closure
from calib.robot.kinematics import evaluate
from calib.robot.structure import parallelogram_structure, serial_structure
from calib.robot.transforms import rotvec_from_matrix
from tests.conftest import probe_frame, random_q, tracker_frame

H4_MODELS = models_for(_load_robot())  # serial+gravity is a plain arm's (tested on one below)

STRUCTURES = {
    "parallelogram": lambda r: parallelogram_structure(r, compliance=True),
    "parallelogram-spatial": lambda r: parallelogram_structure(
        r, compliance=True, closure="spatial"
    ),
    "serial": lambda r: serial_structure(r, compliance=True),
}


def finite_difference(structure, q, errors, name, base_T, tool_T, h=1e-6):
    ep, em = dict(errors), dict(errors)
    ep[name] = ep.get(name, 0.0) + h
    em[name] = em.get(name, 0.0) - h
    Pp = evaluate(structure, q, ep, base_T=base_T, tool_T=tool_T).poses
    Pm = evaluate(structure, q, em, base_T=base_T, tool_T=tool_T).poses
    dp = (Pp[:, :3, 3] - Pm[:, :3, 3]) / (2 * h)
    dr = rotvec_from_matrix(Pp[:, :3, :3] @ np.swapaxes(Pm[:, :3, :3], 1, 2)) / (2 * h)
    return np.concatenate([dr, dp], axis=1)


@pytest.mark.parametrize("kind", sorted(STRUCTURES))
def test_jacobian_matches_finite_differences_for_every_candidate(robot, kind):
    rng = np.random.default_rng(11)
    structure = STRUCTURES[kind](robot)
    q = random_q(robot, 50, seed=5)
    errors = {n: rng.uniform(-4e-3, 4e-3) for n in structure.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    ev = evaluate(structure, q, errors, base_T=base_T, tool_T=tool_T, jacobian=structure.candidates)
    assert ev.jacobian is not None
    scale = np.abs(ev.jacobian).max()
    for j, name in enumerate(structure.candidates):
        fd = finite_difference(structure, q, errors, name, base_T, tool_T)
        col = ev.jacobian[:, :, j]
        # relative to the column's own size; columns with no effect must be exactly zero
        ref = max(np.abs(fd).max(), 1e-9 * scale)
        assert np.abs(col - fd).max() <= 1e-6 * ref, name


@pytest.mark.parametrize("name", H4_MODELS)
def test_model_jacobian_is_the_structure_jacobian_in_parameter_order(robot, name):
    model = make_model(name, robot)
    rng = np.random.default_rng(2)
    q = random_q(robot, 50, seed=9)
    x = rng.uniform(-2e-3, 2e-3, len(model.parameters))
    ev = model.evaluate(q, x, jacobian=True)
    full = evaluate(model.structure, q, model.errors(x), jacobian=model.structure.candidates)
    idx = model.structure.index()
    assert ev.jacobian is not None and full.jacobian is not None
    np.testing.assert_array_equal(
        ev.jacobian, full.jacobian[:, :, [idx[p] for p in model.parameters]]
    )


def test_nominal_serial_and_parallelogram_agree(robot):
    q = random_q(robot, 100, seed=1)
    a = evaluate(parallelogram_structure(robot), q).poses
    b = evaluate(serial_structure(robot), q).poses
    assert np.abs(a - b).max() < 1e-12


def test_nominal_passive_angles_are_eq6(robot):
    q = random_q(robot, 100, seed=2)
    ev = evaluate(parallelogram_structure(robot), q)
    g = q[:, 1] - q[:, 2]
    np.testing.assert_allclose(ev.passive["3p"], g, atol=1e-12)
    wrap = (ev.passive["4p"] - (math.pi - g) + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(wrap, 0.0, atol=1e-12)


def test_closure_closes_the_loop_with_in_plane_errors(robot):
    """With errors only in the loop's a and theta, frame 4' ends where frame 2 ends."""
    rng = np.random.default_rng(3)
    s = parallelogram_structure(robot)
    errors = {
        f"{k}_{ln}": rng.uniform(-4e-3, 4e-3)
        for ln in ("2", "2p", "3p", "4p")
        for k in ("a", "theta")
    }
    errors["theta_3p"] = errors["theta_4p"] = 0.0
    q = random_q(robot, 100, seed=4)
    ev = evaluate(s, q, errors)
    gap = np.linalg.norm(ev.frames["4p"][:, :3, 3] - ev.frames["2"][:, :3, 3], axis=1)
    assert gap.max() < 1e-12
    # and the closure moved the passive angles away from the nominal Eq. 6
    assert (
        np.abs(
            ev.passive["3p"] - (q[:, 1] + errors["theta_2"] - q[:, 2] - errors["theta_2p"])
        ).max()
        > 1e-4
    )


def test_closure_derivatives_at_nominal_are_eq16_17(robot):
    rng = np.random.default_rng(4)
    gamma = rng.uniform(math.radians(40), math.radians(150), 20)
    phi_c = rng.uniform(-3, 3, 20)
    a2, a2p = 1.05, 0.45
    _, _, d = solve_closure(phi_c + gamma, phi_c, a2, a2p, a2, a2p, want_derivatives=True)
    m11 = np.cos(gamma) / (a2 * np.sin(gamma))
    m12 = -1 / (a2 * np.sin(gamma))
    m21 = 1 / (a2p * np.sin(gamma)) - m11
    m22 = -np.cos(gamma) / (a2p * np.sin(gamma)) - m12
    # Eq. 16: d theta3' = m11 (da3' - da2) + m12 (da4' - da2'); likewise theta4'
    np.testing.assert_allclose(d["a_cp"][:, 0], m11, rtol=1e-10)
    np.testing.assert_allclose(d["a_u"][:, 0], -m11, rtol=1e-10)
    np.testing.assert_allclose(d["a_l"][:, 0], m12, rtol=1e-10)
    np.testing.assert_allclose(d["a_c"][:, 0], -m12, rtol=1e-10)
    np.testing.assert_allclose(d["a_cp"][:, 1], m21, rtol=1e-10)
    np.testing.assert_allclose(d["a_l"][:, 1], m22, rtol=1e-10)
    # Eq. 13: d theta3' = d theta2 - d theta2', d theta4' = d theta2' - d theta2
    np.testing.assert_allclose(d["phi_u"], np.tile([1.0, -1.0], (20, 1)), atol=1e-12)
    np.testing.assert_allclose(d["phi_c"], np.tile([-1.0, 1.0], (20, 1)), atol=1e-12)


def test_batched_equals_single_calls(robot):
    s = parallelogram_structure(robot, compliance=True)
    rng = np.random.default_rng(5)
    errors = {n: rng.uniform(-1e-3, 1e-3) for n in s.candidates}
    q = random_q(robot, 20, seed=6)
    batch = evaluate(s, q, errors, jacobian=s.candidates)
    for i in range(len(q)):
        one = evaluate(s, q[i : i + 1], errors, jacobian=s.candidates)
        np.testing.assert_allclose(one.poses[0], batch.poses[i], atol=1e-14)
        np.testing.assert_allclose(one.jacobian[0], batch.jacobian[i], atol=1e-12)


def test_singular_configuration_names_the_pose(robot):
    q = random_q(robot, 5, seed=7)
    q[3, 2] = q[3, 1] - math.radians(2.0)  # gamma = 2 deg: nearly folded flat
    with pytest.raises(SingularConfigurationError, match=r"^pose 3: parallelogram within 10.0 deg"):
        evaluate(parallelogram_structure(robot), q)


def test_loop_that_cannot_close_is_refused(robot):
    q = random_q(robot, 3, seed=8)
    with pytest.raises(SingularConfigurationError, match="cannot close"):
        evaluate(parallelogram_structure(robot), q, {"a_3p": 2.0})


def test_unknown_parameter_is_named(robot):
    with pytest.raises(CalibError, match="unknown parameter 'a_9'"):
        evaluate(parallelogram_structure(robot), random_q(robot, 2, 0), {"a_9": 1e-3})


def test_spatial_closure_puts_frame_4p_on_the_joint3_axis(robot):
    """Every error type: frame 4' ends on the z axis of frame 2, and the planar closure
    (which ignores out-of-plane errors) does not."""
    rng = np.random.default_rng(12)
    s = parallelogram_structure(robot, closure="spatial")
    errors = {n: rng.uniform(-4e-3, 4e-3) for n in s.candidates}
    q = random_q(robot, 100, seed=13)
    for kind, limit in (("spatial", 1e-12), ("planar", None)):
        st = parallelogram_structure(robot, closure=kind)
        ev = evaluate(st, q, errors)
        F2, o4 = ev.frames["2"], ev.frames["4p"][:, :3, 3]
        rel = o4 - F2[:, :3, 3]
        off_axis = np.linalg.norm(
            rel - np.einsum("ni,ni->n", rel, F2[:, :3, 2])[:, None] * F2[:, :3, 2], axis=1
        )
        if limit is None:
            assert off_axis.max() > 1e-5
        else:
            assert off_axis.max() < limit


def test_unknown_closure_is_refused(robot):
    with pytest.raises(CalibError, match="unknown closure 'bent'"):
        parallelogram_structure(robot, closure="bent")


def test_batched_dh_transforms_equal_single_links():
    from calib.robot.transforms import dh_transforms, dh_transforms_batch

    rng = np.random.default_rng(0)
    theta = rng.uniform(-3, 3, size=(4, 7))
    consts = [tuple(rng.uniform(-1, 1, 4)) for _ in range(4)]
    batch = dh_transforms_batch(theta, consts)
    for k in range(4):
        np.testing.assert_allclose(batch[k], dh_transforms(theta[k], *consts[k]), atol=1e-15)


def test_rotation_vector_round_trip_from_zero_to_pi():
    """The log map inverts the exponential over the whole range, including the series branch
    near 0 and the quaternion branch near pi, and projections stay rotations."""
    from calib.robot.transforms import matrix_from_rotvec, project_to_rotation

    rng = np.random.default_rng(3)
    axes = rng.normal(size=(7, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([0.0, 1e-13, 1e-9, 1e-3, 1.0, 3.05, math.pi - 1e-7])
    w = axes * angles[:, None]
    back = rotvec_from_matrix(matrix_from_rotvec(w))
    assert np.allclose(back, w, atol=1e-12, rtol=1e-9)
    # a reflection-like input projects to a proper rotation
    M = np.diag([1.0, 1.0, -1.0]) + 1e-3 * rng.normal(size=(3, 3))
    Rp = project_to_rotation(M)
    assert np.allclose(Rp @ Rp.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(Rp) > 0


@pytest.mark.parametrize(
    "robot_name, model_name",
    [("smart_h4", m) for m in H4_MODELS]
    + [("abb_irb120", "serial+compliance"), ("abb_irb120", "serial+gravity")],
)
def test_joint_terms_give_the_evaluation_without_them(robot_name, model_name):
    """The fit computes the joints' share of an evaluation once (`joint_terms`) and passes it
    to every iteration: poses, frames and Jacobian must be the very numbers of an evaluation
    that computes it itself, at errors away from nominal. Catches terms of another order than
    the structure's (compliance factors matched to the wrong gains, a commanded angle under
    another link's name), a gravity basis of other joints, and terms of other joints
    silently used for these. The terms' cosines turned by the theta errors (`trig`) equal the
    cosines of the sums only to rounding: test_scale_fit holds them to 1e-12; here the terms
    go without them, so the rest must match to the last bit."""
    from calib.robot.description import load_robot
    from calib.robot.kinematics import joint_terms

    model = make_model(model_name, load_robot(robot_name))
    rng = np.random.default_rng(3)
    q = random_q(model.robot, 40, seed=11)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    plain = model.evaluate(q, x, base_T=base_T, tool_T=tool_T, jacobian=True)
    terms = joint_terms(model.structure, q)._replace(trig=None)
    fast = model.evaluate(q, x, base_T=base_T, tool_T=tool_T, jacobian=True, terms=terms)
    assert np.array_equal(plain.poses, fast.poses)
    assert plain.jacobian is not None and np.array_equal(plain.jacobian, fast.jacobian)
    assert plain.frames.keys() == fast.frames.keys()
    assert all(np.array_equal(plain.frames[k], fast.frames[k]) for k in plain.frames)
    with pytest.raises(CalibError, match="other joints"):
        model.evaluate(q.copy(), x, terms=terms)

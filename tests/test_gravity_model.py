"""Model 5 (parallelogram+gravity): the gravity regressor against the potential energy, the
Jacobian against finite differences, completeness and minimality, recovery of a known truth,
the MuJoCo testbed, PARAMS.json and `h4 calibrate --model 5`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calib.data.dataset import write_dataset
from calib.fit.calibration import calibration_from_dict
from calib.fit.identifiability import check_complete_minimal
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.gravity import STANDARD_GRAVITY, gravity_model, parameters_from_bodies
from calib.robot.kinematics import evaluate, joint_deflections
from calib.robot.structure import parallelogram_structure
from calib.robot.transforms import matrix_from_rotvec
from tests.conftest import h4_in_process, probe_frame, random_q, tracker_frame
from tests.test_kinematics import finite_difference

K = {"2": 1.5e6, "2p": 1.5e6}  # [Nm/rad] joint stiffnesses of the testbed's order
# A plausible mass distribution, centres of mass in the frame each body rides on (frame L is at
# the far end of link L, x along the link): upper arm rod, crank rod and its counterweight at
# the crank's end, coupler rod, lever rod and the elbow housing, wrist links, payload at the probe.
BODIES = {
    "2": [(150.0, (-0.525, 0.02, 0.0))],
    "2p": [(30.0, (-0.225, 0.0, 0.0)), (150.0, (0.05, 0.0, 0.1))],
    "3p": [(40.0, (-0.525, 0.0, 0.05))],
    "4p": [(20.0, (-0.225, 0.0, 0.0)), (80.0, (0.1, 0.15, -0.1))],
    "4": [(60.0, (0.0, 0.45, -0.3))],
    "5": [(40.0, (0.0, -0.4, 0.3))],
    "6": [(5.0, (0.0, 0.0, -0.1)), (5.0, (0.1, -0.02, 0.15))],
}


@pytest.fixture(scope="module")
def physical(robot):
    """Every gravity candidate's value from BODIES (SI: rad, rad/m)."""
    return parameters_from_bodies(gravity_model(robot), BODIES, K)


def potential(robot, q):
    """Gravity potential [J] of BODIES at joints q from the nominal frames (exact closure)."""
    fr = evaluate(parallelogram_structure(robot, base=False, tool=False), q).frames
    V = np.zeros(len(q))
    for frame, bodies in BODIES.items():
        F = fr[frame]
        for m, r in bodies:
            V += STANDARD_GRAVITY * m * (F[:, 2, 3] + F[:, 2, :3] @ np.asarray(r))
    return V


def test_deflections_are_the_potentials_torques_over_stiffness(robot, physical):
    # truth: delta_j = -(dV/dq_j) / k_j by central differences of the potential, the passive
    # angles following the closure; payload and wrist included
    model = make_model("parallelogram+gravity", robot)
    q = random_q(robot, 50, seed=3)
    got = joint_deflections(model.structure, q, physical)
    h = 1e-5
    for j, link in ((1, "2"), (2, "2p")):
        dq = np.zeros(6)
        dq[j] = h
        dV = (potential(robot, q + dq) - potential(robot, q - dq)) / (2 * h)
        expected = -dV / K[link]
        assert np.abs(expected).max() > 3e-4  # about a milliradian: the testbed's size
        np.testing.assert_allclose(got[link], expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_the_minimal_set_reproduces_every_physical_deflection(robot, physical):
    # the kept columns plus a constant (the theta offset) span every candidate
    g = gravity_model(robot)
    model = make_model("5", robot)
    reduced = g.reduce(physical)
    q = random_q(robot, 200, seed=4)
    full = joint_deflections(model.structure, q, physical)
    only = {n: v for n, v in reduced.items() if not n.startswith("theta_")}
    assert set(only) == set(g.selected) and set(g.selected) <= set(model.parameters)
    small = joint_deflections(model.structure, q, only)
    for link in ("2", "2p"):
        np.testing.assert_allclose(
            small[link] + reduced[f"theta_{link}"], full[link], rtol=0, atol=1e-12
        )


def test_payload_changes_only_the_flange_frames_parameters(robot):
    g = gravity_model(robot)
    heavy = {**BODIES, "6": [*BODIES["6"], (10.0, (0.1, -0.02, 0.15))]}
    a = g.reduce(parameters_from_bodies(g, BODIES, K))
    b = g.reduce(parameters_from_bodies(g, heavy, K))
    changed = {n for n in a if abs(a[n] - b[n]) > 1e-12}
    # 10 kg at (0.1, -0.02, 0.15) in frame 6: at the crank, its x, y moments are frame 6's (the
    # last frame: nothing folds into them); the upper arm carries its weight at the elbow, a
    # mass at frame 2's origin, a2 = 1.05 m along x2 from joint 2: a moment m a2 along x2.
    assert {"K2p_mx_6", "K2p_my_6", "K2_mx_2"} <= changed and "K2_my_2" not in changed
    gk = STANDARD_GRAVITY * 10.0
    assert b["K2p_mx_6"] - a["K2p_mx_6"] == pytest.approx(gk * 0.1 / K["2p"], rel=1e-9)
    assert b["K2p_my_6"] - a["K2p_my_6"] == pytest.approx(gk * -0.02 / K["2p"], rel=1e-9)
    assert b["K2_mx_2"] - a["K2_mx_2"] == pytest.approx(gk * 1.05 / K["2"], rel=1e-9)


@pytest.mark.parametrize("closure", ["planar", "spatial"])
def test_jacobian_matches_finite_differences_for_every_candidate(robot, physical, closure):
    rng = np.random.default_rng(12)
    structure = make_model("5", robot, closure=closure).structure
    q = random_q(robot, 50, seed=6)
    errors = {
        n: physical[n] * rng.uniform(0.5, 1.5) + rng.uniform(-2e-4, 2e-4)
        if n in physical
        else rng.uniform(-4e-3, 4e-3)
        for n in structure.candidates
    }
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    ev = evaluate(structure, q, errors, base_T=base_T, tool_T=tool_T, jacobian=structure.candidates)
    assert ev.jacobian is not None
    scale = np.abs(ev.jacobian).max()
    gravity = set(gravity_model(robot).gains)
    checked = 0
    for j, name in enumerate(structure.candidates):
        fd = finite_difference(structure, q, errors, name, base_T, tool_T)
        col = ev.jacobian[:, :, j]
        ref = max(np.abs(fd).max(), 1e-9 * scale)
        assert np.abs(col - fd).max() <= 1e-6 * ref, name
        checked += name in gravity
    assert checked == 2 * 7 * 4  # two joints x seven body frames x (mx, my, mz, m)


def test_parameter_list_is_complete_and_minimal(robot):
    model = make_model("parallelogram+gravity", robot)
    q = random_q(robot, 120, seed=21)
    c = check_complete_minimal(model.structure, model.parameters, q)
    assert c.minimal and c.complete, c.raising
    assert c.rank == len(model.parameters)
    # the paper's G1-G3 and every other gravity candidate are inside the span
    assert {"G1", "G2", "G3"} <= set(model.structure.candidates) - set(model.parameters)
    gravity = [p for p in model.parameters if p.startswith("K")]
    # joint 2 torque ~ cos, sin of the upper arm's angle (the forearm only translates with it);
    # joint 2': the forearm's angle (2) and each wrist frame turning about its own axis adds
    # its two in-plane moments (frames 4, 5, 6: 6)
    assert sum(p.startswith("K2_") for p in gravity) == 2
    assert sum(p.startswith("K2p_") for p in gravity) == 8


def _truth(robot, physical, seed, n=90):
    rng = np.random.default_rng(seed)
    model = make_model("5", robot)
    s = model.structure
    errors = {n: rng.uniform(-1e-3, 1e-3) for n in s.candidates if n[0] not in "GK"}
    errors.update(physical)  # every physical gravity column, not just the kept ones
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q, qv = random_q(robot, n, 300 + seed), random_q(robot, n, 400 + seed)
    meas = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    held = evaluate(s, qv, errors, base_T=base_T, tool_T=tool_T).poses
    return rng, model, q, meas, qv, held


@pytest.mark.parametrize("seed", [0, 1])
def test_recovers_a_known_truth_without_noise(robot, physical, seed):
    _, model, q, meas, qv, held = _truth(robot, physical, seed)
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    assert cal.converged
    err = np.linalg.norm(cal.predict(qv)[:, :3, 3] - held[:, :3, 3], axis=1)
    # as Model 2 with errors of 1e-3: only second-order terms of the geometry remain
    assert err.mean() * 1e3 <= 1e-4
    expected = gravity_model(robot).reduce(physical)
    size = max(abs(v) for k, v in expected.items() if k.startswith("K"))
    for name, value in cal.parameters.items():
        if name.startswith("K"):
            assert abs(value - expected[name]) <= 1e-3 * size, (name, value, expected[name])


def test_held_out_error_and_parameters_with_noise_match_the_covariance(robot, physical):
    expected = gravity_model(robot).reduce(physical)
    observed, predicted, z = [], [], []
    for seed in range(8):
        rng, model, q, meas, qv, held = _truth(robot, physical, 10 + seed)
        P = meas[:, :3, 3] + rng.normal(scale=0.05e-3, size=(len(q), 3))
        R = (
            matrix_from_rotvec(rng.normal(scale=math.radians(0.01), size=(len(q), 3)))
            @ meas[:, :3, :3]
        )
        cal = identify(model, q, P, R)
        # chi2 over 540 - 44 = 496 dof, divided by them: std sqrt(2 / dof) = 0.063; 3 std
        assert 0.8 < cal.variance_factor < 1.2
        err = np.linalg.norm(cal.predict(qv)[:, :3, 3] - held[:, :3, 3], axis=1)
        observed.append(np.mean(err**2))
        C = cal.predicted_position_cov(qv) / cal.variance_factor  # a-priori: noise known
        predicted.append(np.mean(np.trace(C, axis1=1, axis2=2)))
        std = cal.std
        z += [
            (v - expected[n]) / (std[n] / math.sqrt(cal.variance_factor))
            for n, v in cal.parameters.items()
            if n.startswith("K")
        ]
    ratio = math.sqrt(np.mean(observed) / np.mean(predicted))
    assert 0.8 <= ratio <= 1.2, ratio
    # the gravity parameters' errors in their own standard deviations: unit RMS (80 values)
    assert 0.75 <= math.sqrt(np.mean(np.square(z))) <= 1.25


# --- the MuJoCo testbed -------------------------------------------------------------------


SIGMA = (0.05e-3, math.radians(0.01))  # the tracker's noise [m], [rad]


def _fit(model, q, poses, sigma=SIGMA):
    return identify(
        model, q, poses[:, :3, 3], poses[:, :3, :3], sigma_pos=sigma[0], sigma_rot=sigma[1]
    )


def _mean_error(cal, q, truth):
    return float(np.linalg.norm(cal.predict(q)[:, :3, 3] - truth[:, :3, 3], axis=1).mean())


@pytest.mark.parametrize("seed", [0, 1])
def test_on_the_testbed_model5_beats_model4_and_reaches_the_noise_floor(robot, seed):
    from testbed.simulate import simulate

    sim = simulate(n_poses=180, seed=seed, validation_fraction=0.5)  # default physics, realistic
    q, true, meas = sim.q, sim.measurement.true, sim.measurement.poses
    c, v = np.array(sim.split) == "calibration", np.array(sim.split) == "validation"
    assert c.sum() == 90 and v.sum() == 90
    m4, m5 = make_model("4", robot), make_model("5", robot)
    # noise-free: what is left is model error; Model 4 misses the wrist's moment
    e4 = _mean_error(_fit(m4, q[c], true[c]), q[v], true[v])
    e5 = _mean_error(_fit(m5, q[c], true[c]), q[v], true[v])
    assert e4 > 0.03e-3  # the testbed's gravity is not Model 4's
    assert e5 <= 0.1 * e4 and e5 <= 0.01e-3, (e4, e5)
    # with the tracker's noise
    cal5 = _fit(m5, q[c], meas[c])
    n5 = _mean_error(cal5, q[v], true[v])
    n4 = _mean_error(_fit(m4, q[c], meas[c]), q[v], true[v])
    # the floor: the same fit on the calibration's own predictions plus the very same noise
    pred = cal5.predict(q)
    floor_meas = pred[c].copy()
    floor_meas[:, :3, 3] += meas[c, :3, 3] - true[c, :3, 3]
    floor_meas[:, :3, :3] = meas[c, :3, :3] @ np.swapaxes(true[c, :3, :3], 1, 2) @ pred[c, :3, :3]
    floor = _mean_error(_fit(m5, q[c], floor_meas), q[v], pred[v])
    assert n5 < n4
    assert n5 <= 1.5 * floor, (n5, floor)


# --- files and the command line ------------------------------------------------------------


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, robot, physical):
    rng, _, q, meas, _, _ = _truth(robot, physical, 5, n=60)
    path = tmp_path_factory.mktemp("g5") / "DATA.csv"
    noisy = meas.copy()
    noisy[:, :3, 3] += rng.normal(scale=0.05e-3, size=(60, 3))
    write_dataset(path, q, noisy, {"split": ["calibration"] * 60})
    return path


def test_params_json_round_trips(robot, physical):
    _, model, q, meas, qv, _ = _truth(robot, physical, 3, n=60)
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    back = calibration_from_dict(json.loads(cal.to_json()))
    assert back.model.name == "parallelogram+gravity"
    assert back.parameters == cal.parameters
    np.testing.assert_array_equal(back.predict(qv), cal.predict(qv))


def test_h4_calibrate_model_5(dataset, tmp_path):
    out = tmp_path / "PARAMS.json"
    r = h4_in_process("calibrate", dataset, "--model", "5", "--out", out)
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["model"] == "parallelogram+gravity" and data["converged"]
    assert set(gravity_model(calibration_from_dict(data).model.robot).selected) <= set(
        data["parameters"]
    )

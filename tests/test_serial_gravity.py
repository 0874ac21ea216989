"""serial+gravity (Model 6): a plain arm's joint deflections from the gravity torque of the
masses beyond each joint. Oracles: MuJoCo's own generalized gravity forces (qfrc_bias) on the
testbed twins, with the twins' masses read from MuJoCo's model fields (testbed.export_mjcf.
twin_bodies); the twins' equilibrium (MuJoCo's statics) for exact-data recovery; finite
differences for the Jacobian; the testbed's noise-only floor (testbed.experiments.campaign)."""

from __future__ import annotations

import json
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from calib.errors import CalibError
from calib.fit.calibration import calibration_from_dict
from calib.fit.identifiability import check_complete_minimal
from calib.fit.identify import identify
from calib.fit.models import ModelNotApplicableError, make_model, models_for
from calib.robot.description import load_robot
from calib.robot.gravity import parameters_from_bodies, serial_gravity_model
from calib.robot.kinematics import evaluate, joint_deflections
from tests.conftest import probe_frame, random_q, tracker_frame
from tests.test_kinematics import finite_difference

PLAIN_ARMS = ("abb_irb120", "fanuc_lrmate200id", "kuka_kr6r900sixx")


def _compliant_physics(robot):
    """The twin's own physics plus the `field` preset's joint compliance alone: springs at
    joint 1 and the wrist (FIELD's multiples of the shoulder spring), no other effect."""
    from testbed.effects import Effects
    from testbed.effects_field import field_effects
    from testbed.model import physics_for

    comp = field_effects(robot, np.random.default_rng(0)).compliance
    return replace(physics_for(robot), effects=Effects(compliance=comp))


def _stiffness(physics) -> dict[str, float]:
    return {**dict(physics.spring_stiffness), **dict(physics.effects.compliance)}


@pytest.mark.parametrize("name", PLAIN_ARMS)
def test_torques_are_mujocos_gravity_forces(name):
    """With unit stiffness the model's deflection of every joint is its gravity torque: equal,
    to 1e-9 of the largest, to minus MuJoCo's qfrc_bias (zero velocity: gravity alone) of the
    nominal twin at 20 random configurations, the twin's masses and centres read from MuJoCo's
    model fields. Catches a torque of the wrong sign, a lever measured from another point than
    the joint's axis, the masses before a joint counted in its torque, a moment about the
    wrong axis, the payload left out."""
    from testbed.export_mjcf import twin_bodies
    from testbed.model import joint_values, layout, physics_for
    from testbed.model_build import build_true_robot

    robot = load_robot(name)
    true = build_true_robot(robot, {}, physics_for(robot))
    m = true.model
    gm = serial_gravity_model(robot)
    bodies = twin_bodies(m, robot, {}, gm.frames)
    assert sum(len(b) for b in bodies.values()) >= len(gm.frames)  # every link, and the probe
    values = parameters_from_bodies(gm, bodies, dict.fromkeys(gm.frames, 1.0), g=-m.opt.gravity[2])
    q = random_q(robot, 20, seed=3)
    ours = joint_deflections(make_model("serial+gravity", robot).structure, q, values)
    lay = layout(robot)
    d = mujoco.MjData(m)
    theirs = {jn.removeprefix("joint_"): np.empty(len(q)) for jn in lay.actuated}
    for i, v in enumerate(joint_values(robot, q)):
        for jn, val in zip(lay.actuated, v, strict=True):
            d.qpos[m.jnt_qposadr[m.joint(jn).id]] = val
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        for jn in lay.actuated:
            theirs[jn.removeprefix("joint_")][i] = -d.qfrc_bias[m.jnt_dofadr[m.joint(jn).id]]
    scale = max(np.abs(t).max() for t in theirs.values())
    assert scale > 5.0  # [Nm] the shoulder carries the arm
    for link, tau in theirs.items():
        got = ours.get(link, np.zeros(len(q)))
        np.testing.assert_allclose(got, tau, rtol=0, atol=1e-9 * scale, err_msg=link)


def test_jacobian_matches_finite_differences_for_every_candidate():
    """Every candidate's column (geometry and every gravity column of every joint) against
    central differences of the pose, with the gravity terms at a testbed's size."""
    robot = load_robot("abb_irb120")
    rng = np.random.default_rng(12)
    structure = make_model("serial+gravity", robot).structure
    gm = serial_gravity_model(robot)
    q = random_q(robot, 40, seed=6)
    errors = {
        n: rng.uniform(-2e-4, 2e-4) if n in gm.gains else rng.uniform(-4e-3, 4e-3)
        for n in structure.candidates
    }
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    ev = evaluate(structure, q, errors, base_T=base_T, tool_T=tool_T, jacobian=structure.candidates)
    assert ev.jacobian is not None
    scale = np.abs(ev.jacobian).max()
    checked = 0
    for j, name in enumerate(structure.candidates):
        fd = finite_difference(structure, q, errors, name, base_T, tool_T)
        ref = max(np.abs(fd).max(), 1e-9 * scale)
        assert np.abs(ev.jacobian[:, :, j] - fd).max() <= 1e-6 * ref, name
        checked += name in gm.gains
    assert checked == 6 * 6 * 4  # six joints x six body frames x (mx, my, mz, m)


@pytest.mark.parametrize("name", PLAIN_ARMS)
def test_parameter_list_is_complete_and_minimal(name):
    """30 gravity terms on each 6-axis arm (none at the vertical joint 1; joint j sees two
    moments per frame from j on), the model's whole list complete and minimal; a loop robot
    has no serial+gravity (its statics is Model 5's)."""
    robot = load_robot(name)
    model = make_model("serial+gravity", robot)
    c = check_complete_minimal(model.structure, model.parameters, random_q(robot, 80, seed=2))
    assert c.minimal and c.complete and c.rank == len(model.parameters)
    gravity = [p for p in model.parameters if p.startswith("K")]
    assert len(gravity) == 30 and not any(p.startswith("K1_") for p in gravity)
    counts = [sum(p.startswith(f"K{j}_") for p in gravity) for j in range(2, 7)]
    assert counts == [10, 8, 6, 4, 2]
    assert "serial+gravity" in models_for(robot)
    h4 = load_robot()
    assert "serial+gravity" not in models_for(h4)
    with pytest.raises(ModelNotApplicableError, match="parallelogram\\+gravity"):
        make_model("serial+gravity", h4)
    assert canonical("6") == "serial+gravity"


def canonical(alias: str) -> str:
    from calib.fit.models import canonical_name

    return canonical_name(alias)


def _simulate(name, seed, noise_mm, noise_deg, n=120):
    from testbed.simulate import simulate

    robot = load_robot(name)
    physics = _compliant_physics(robot)
    sim = simulate(
        robot=robot, n_poses=n, seed=seed, physics=physics, noise_mm=noise_mm,
        noise_deg=noise_deg, validation_fraction=0.5,
    )  # fmt: skip
    c = np.array(sim.split) == "calibration"
    return robot, physics, sim, c, ~c


@pytest.mark.slow
@pytest.mark.parametrize("name", PLAIN_ARMS)
def test_recovers_the_twins_statics_from_exact_data(name):
    """Noise-free measurements of the twin with compliant joints (MuJoCo's equilibrium,
    `realistic` geometric errors): serial+gravity predicts 60 held-out configurations to
    below 0.5 um (serial+compliance misses by about 30 um: the wrist's deflections and the
    forearm's moment on joint 2 are not in its form), and its gravity terms are the twin's
    masses over its stiffnesses (read from MuJoCo's fields, reduced to the identified set) to
    0.5 % of the largest (what is left: the regressor at nominal, not true, geometry)."""
    from testbed.export_mjcf import twin_bodies

    robot, physics, sim, c, v = _simulate(name, 4, 0.0, 0.0)
    true = sim.measurement.true
    err = {}
    for m in ("serial+compliance", "serial+gravity"):
        cal = identify(make_model(m, robot), sim.q[c], true[c, :3, 3], true[c, :3, :3],
                       sigma_pos=1e-6, sigma_rot=1e-6)  # fmt: skip
        err[m] = np.linalg.norm(cal.predict(sim.q[v])[:, :3, 3] - true[v, :3, 3], axis=1).mean()
    assert err["serial+gravity"] < 0.5e-6, err
    assert err["serial+compliance"] > 50 * err["serial+gravity"], err
    gm = serial_gravity_model(robot)
    bodies = twin_bodies(sim.true.model, robot, sim.true.errors, gm.frames)
    expected = gm.reduce(parameters_from_bodies(gm, bodies, _stiffness(physics)))
    size = max(abs(expected[n]) for n in gm.selected)
    for n in gm.selected:
        assert abs(cal.parameters[n] - expected[n]) <= 5e-3 * size, (n, cal.parameters[n])


@pytest.mark.slow
@pytest.mark.parametrize("name", PLAIN_ARMS)
def test_reaches_the_noise_floor_on_the_testbed(name):
    """The twin with compliant joints and the tracker's noise (0.05 mm, 0.01 deg), 90 + 90
    configurations (testbed.experiments.campaign): serial+gravity's true held-out error is
    within 1.2x its noise-only floor (FLOOR_DEFINITION), where serial+compliance's is above
    1.25x (measured 1.35-1.9x on seeds 0, 1)."""
    from testbed.experiments.campaign import campaign, ratio_to_floor, study

    robot = load_robot(name)
    camp = campaign(0, _compliant_physics(robot), robot=robot)
    res = study(camp, names=("serial+compliance", "serial+gravity"), robot=robot)
    ratio = ratio_to_floor(res)
    assert ratio["serial+gravity"] <= 1.2, ratio
    assert ratio["serial+compliance"] > 1.25, ratio


def test_payload_change_moves_the_flange_terms_exactly():
    """`with_payload` on a serial+gravity calibration: 2 kg more at the probe changes each
    joint's deflection by exactly the payload's gravity torque over the joint's stiffness
    (computed here from the frames: (o_flange + R com - o_axis) x up . z over k), and nothing
    else of the pose at zero payload change."""
    from calib.use.payload import Payload, payload_joints, with_payload

    robot = load_robot("abb_irb120")
    model = make_model("serial+gravity", robot)
    rng = np.random.default_rng(5)
    q = random_q(robot, 40, seed=8)
    truth = {n: rng.uniform(-1e-4, 1e-4) for n in model.parameters if not n.startswith("K")}
    tool_T = probe_frame(rng)
    meas = evaluate(model.structure, q, truth, tool_T=tool_T).poses
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    assert payload_joints(model) == ("2", "3", "4", "5", "6")
    k = {"2": 7e4, "3": 3.5e4, "4": 2e4, "5": 2e4, "6": 2e4}
    com = (0.01, -0.02, 0.03)
    heavy, left = with_payload(cal, Payload(2.0, com), Payload(0.0), k)
    assert left == 0.0
    same, _ = with_payload(cal, Payload(0.0), Payload(0.0), k)
    np.testing.assert_array_equal(same.x, cal.x)
    qq = random_q(robot, 10, seed=9)
    before = joint_deflections(model.structure, qq, cal.parameters)
    after = joint_deflections(model.structure, qq, heavy.parameters)
    ev = evaluate(model.structure, qq, cal.parameters, tool_T=cal.tool_T)
    fr = ev.frames
    chain = ["0", *(cl.name for cl in model.structure.chain)]
    up = np.array([0.0, 0.0, 1.0])
    at = ev.poses[:, :3, :3] @ np.array(com) + ev.poses[:, :3, 3]  # the payload
    for j in payload_joints(model):
        prev = fr[chain[chain.index(j) - 1]]
        lever = at - prev[:, :3, 3]
        torque = -2.0 * 9.81 * (np.cross(prev[:, :3, 2], lever) @ up)
        theta = heavy.parameters[f"theta_{j}"] - cal.parameters[f"theta_{j}"]
        np.testing.assert_allclose(after[j] - before[j] + theta, torque / k[j], atol=2e-3 *
                                   np.abs(torque / k[j]).max() + 1e-12, err_msg=j)  # fmt: skip


def test_params_json_round_trips_and_mjcf_refuses():
    """PARAMS.json of serial+gravity reads back to the same predictions; the MJCF twin is
    refused in one line that says why (a twin's mass deflects every joint it hangs from in
    the ratio of their stiffnesses), the URDF names the terms it cannot hold."""
    from calib.use.urdf import urdf_text
    from testbed.export_mjcf import twin_for

    robot = load_robot("abb_irb120")
    model = make_model("serial+gravity", robot)
    rng = np.random.default_rng(1)
    q = random_q(robot, 60, seed=3)
    truth = {n: rng.uniform(-1e-4, 1e-4) for n in model.parameters}
    meas = evaluate(model.structure, q, truth).poses
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    back = calibration_from_dict(json.loads(cal.to_json()))
    assert back.model.name == "serial+gravity"
    np.testing.assert_array_equal(back.predict(q), cal.predict(q))
    with pytest.raises(CalibError) as exc:
        twin_for(cal)
    msg = str(exc.value)
    assert "\n" not in msg and "serial+gravity" in msg and "stiffnesses" in msg
    with pytest.raises(CalibError, match="K2_mx_2"):
        urdf_text(cal)


def test_exported_description_and_table_keep_the_gravity_terms(tmp_path):
    """The calibrated description (TOML) of serial+gravity reads back predicting like the
    calibration (its gravity terms and the deflected joints' offsets in [calibration]), and the
    parameter table lists the gravity terms apart from the link values."""
    from calib.use.export import (
        calibrated_robot_toml,
        calibration_from_toml,
        parameter_table_markdown,
    )

    robot = load_robot("kuka_kr6r900sixx")
    model = make_model("serial+gravity", robot)
    rng = np.random.default_rng(7)
    q = random_q(robot, 70, seed=4)
    truth = {n: rng.uniform(-1e-4, 1e-4) for n in model.parameters}
    meas = evaluate(model.structure, q, truth).poses
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    text, diff = calibrated_robot_toml(cal, "PARAMS.json")
    # the regressor is the NOMINAL kinematics' and the read-back nominal is the calibrated
    # geometry: second order, 1e-8 m at these 1e-4 deviations (a dropped term: 1e-5 m and more)
    assert diff < 1e-7
    back = calibration_from_toml(text)
    qq = random_q(robot, 20, seed=5)
    np.testing.assert_allclose(back.predict(qq), cal.predict(qq), atol=1e-7)
    table = parameter_table_markdown(cal)
    assert "K2_mx_2" in table and "K6_my_6" in table


@pytest.mark.slow
def test_compensation_with_serial_gravity_reaches_the_twins_targets():
    """Compensate 15 reachable targets with serial+gravity fitted on noise-free twin data (the
    IRB 120 with compliant joints), then command the twin (MuJoCo's statics) at the
    compensated joints: it lands within 2 um of the targets (0.13 um), where serial+compliance's
    compensation lands 26 um off (its form misses the wrist's and the forearm's torques).
    Catches compensation that ignores the gravity deflections (the inverse of the model)."""
    from calib.use.compensation import compensate
    from testbed.simulate import simulate

    robot, physics, sim, c, v = _simulate("abb_irb120", 6, 0.0, 0.0, n=100)
    true = sim.measurement.true
    targets = true[v][:15]
    miss = {}
    for m in ("serial+compliance", "serial+gravity"):
        cal = identify(make_model(m, robot), sim.q[c], true[c, :3, 3], true[c, :3, :3],
                       sigma_pos=1e-6, sigma_rot=1e-6)  # fmt: skip
        comp = compensate(cal, targets, sim.q[v][:15])
        ok = comp.ok  # a target near the joint limits may be skipped (named in comp.reasons)
        assert ok.sum() >= 12 and comp.position_error[ok].max() < 1e-9
        again = simulate(robot=robot, q=comp.q[ok], seed=6, physics=physics, noise_mm=0.0,
                         noise_deg=0.0, validation_fraction=0.0)  # fmt: skip
        reached = again.measurement.true[:, :3, 3]
        miss[m] = float(np.linalg.norm(reached - targets[ok, :3, 3], axis=1).mean())
    assert miss["serial+gravity"] < 2e-6, miss
    assert miss["serial+compliance"] > 5 * miss["serial+gravity"], miss

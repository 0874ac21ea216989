"""The testbed for every shipped robot: generated files up to date, MuJoCo's probe equal to
calib's exact model with gravity off, springs on the weight-carrying joints, and a noise-free
calibration on the testbed that recovers held-out poses."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.description import load_robot
from calib.robot.kinematics import evaluate
from calib.robot.sampling import random_configurations
from calib.robot.structure import parallelogram_structure, serial_structure
from testbed.equilibrium import EquilibriumSolver
from testbed.model import layout, physics_for
from testbed.model_build import build_true_robot, nominal_xml
from testbed.parameters import error_preset
from tests.conftest import h4_in_process

ROBOTS = ("smart_h4", "abb_irb120", "abb_irb4400l", "fanuc_lrmate200id", "kuka_kr6r900sixx")


def _exact_structure(robot):
    if robot.has_loop:
        return parallelogram_structure(robot, closure="spatial")
    return serial_structure(robot)


def stepped_from_home(robot, steps: int) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The committed mjcf/<robot>/ after checking it is what the builder writes now (and has
    its README): scene.xml compiled, reset to keyframe `home` and stepped `steps` times
    without any MuJoCo warning."""
    lay = layout(robot)
    assert lay.xml.read_text() == nominal_xml(robot), f"run python -m testbed.model {robot.name}"
    assert (lay.folder / "README.md").is_file()
    m = mujoco.MjModel.from_xml_path(str(lay.folder / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    for _ in range(steps):
        mujoco.mj_step(m, d)
    assert [w.number for w in d.warning] == [0] * len(d.warning)
    return m, d


@pytest.mark.parametrize("name", ROBOTS)
def test_generated_files_are_up_to_date_and_compile(name):
    """mjcf/<robot>/<robot>.xml is what the builder writes now, and scene.xml (which includes
    it) compiles and steps without warnings from its home keyframe."""
    _, d = stepped_from_home(load_robot(name), 200)
    assert np.all(np.isfinite(d.qpos))


@pytest.mark.parametrize("name", ROBOTS)
def test_probe_equals_calibs_exact_model_without_gravity(name):
    """With gravity off, MuJoCo's probe (realistic errors on every parameter, the tool on its
    bracket) equals calib's exact model of the same errors to 1e-9 m and 1e-9 rad at 30 random
    configurations: the loop robots through the spatial closure, the plain arm through its
    chain. Catches a joint map the testbed does not apply, a body placed from another link's
    transform, a wrong base-error order."""
    robot = load_robot(name)
    errors = error_preset(robot, "realistic", 3)
    true = build_true_robot(robot, errors, physics_for(robot, gravity=False))
    q = random_configurations(robot, 30, np.random.default_rng(4))
    eq = EquilibriumSolver(true).solve(q)
    ev = evaluate(_exact_structure(robot), q, errors, tool_T=true.tool_T)
    np.testing.assert_allclose(eq.probe_T[:, :3, 3], ev.poses[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(eq.probe_T[:, :3, :3], ev.poses[:, :3, :3], atol=1e-9)


@pytest.mark.parametrize("name", ROBOTS)
def test_springs_sit_on_the_weight_carrying_joints(name):
    """The stiff joints are the loop's upper arm and crank, or the plain arm's axes 2 and 3;
    with gravity on they, and only they, deflect."""
    robot = load_robot(name)
    true = build_true_robot(robot, physics=physics_for(robot))
    m = true.model
    stiff = [m.joint(j).name for j in range(m.njnt) if m.jnt_stiffness[j] > 0]
    assert tuple(stiff) == layout(robot).springs
    expect = ("joint_2", "joint_2p") if robot.has_loop else ("joint_2", "joint_3")
    assert layout(robot).springs == expect
    q = random_configurations(robot, 10, np.random.default_rng(5))
    eq = EquilibriumSolver(true).solve(q)
    assert np.all(np.abs(eq.deflection) > 1e-7)


@pytest.mark.parametrize("name", ROBOTS)
def test_noise_free_calibration_on_the_testbed_recovers_held_out_poses(name):
    """Gravity off, no tracker noise: each robot's rigid model (derived parameter list)
    calibrated on 60 testbed poses (base and tool unknown, registered from the data) predicts
    30 held-out ones to 1e-4 mm. The plain arm carries realistic errors on every parameter
    (its 30 are complete: every other error is an exact reparametrisation); a loop robot
    carries them on its model's 34 only, because the paper's list is complete to first order
    only (theta_3 and theta_2' are the same direction at the nominal parallelogram alone;
    measured: about 2e-4 mm otherwise). Catches a derived list that misses a direction, a
    testbed that does not apply the joint map (the IRB 4400L's crank)."""
    from tests.conftest import tracker_frame

    robot = load_robot(name)
    model = make_model("parallelogram" if robot.has_loop else "serial", robot)
    errors = error_preset(robot, "realistic", 6)
    if robot.has_loop:
        errors = {k: v for k, v in errors.items() if k in model.parameters}
    true = build_true_robot(robot, errors, physics_for(robot, gravity=False))
    q = random_configurations(robot, 90, np.random.default_rng(7))
    eq = EquilibriumSolver(true).solve(q)
    base_T = tracker_frame(np.random.default_rng(8))
    P = base_T @ eq.probe_T
    cal = identify(model, q[:60], P[:60, :3, 3], P[:60, :3, :3], robust=False)
    err = np.linalg.norm(cal.predict(q[60:])[:, :3, 3] - P[60:, :3, 3], axis=1)
    assert err.max() < 1e-7


def _h4(*args: str):
    return h4_in_process(*args)  # the command, not the process: no start-up


def test_simulate_and_calibrate_a_plain_arm_from_the_command_line(tmp_path):
    """`h4 simulate --robot abb_irb120` writes q1_deg..q6_deg; `h4 calibrate --robot
    abb_irb120 --model serial` on it (no gravity, no noise) predicts the validation rows to
    1e-4 mm; PARAMS.json records the robot."""
    import json

    data = tmp_path / "DATA.csv"
    r = _h4("simulate", "--robot", "abb_irb120", "--out", str(data), "--poses", "80",
            "--no-gravity", "--noise-mm", "0", "--noise-deg", "0", "--seed", "2")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert data.read_text().splitlines()[0].split(",")[2:8] == [f"q{i}_deg" for i in range(1, 7)]
    out = tmp_path / "PARAMS.json"
    r = _h4("calibrate", str(data), "--robot", "abb_irb120", "--model", "serial", "--out",
            str(out), "--no-robust")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["robot"] == "abb_irb120"
    r = _h4("evaluate", str(out), str(data), "--split", "validation", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["position_mm"]["max"] < 1e-4
    # the other calibration commands take the robot too
    r = _h4("identifiability", str(data), "--robot", "abb_irb120", "--model", "serial", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["rank"] == 30
    r = _h4("select", str(data), "--robot", "abb_irb120", "--model", "serial", "--k", "35",
            "--out", str(tmp_path / "S.csv"))  # fmt: skip
    assert r.returncode == 0, r.stderr
    targets = tmp_path / "T.csv"
    rows = data.read_text().splitlines()
    header = rows[0].split(",")
    keep = [header.index(c) for c in ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz")]
    targets.write_text("\n".join(",".join(r.split(",")[k] for k in keep) for r in rows[:6]) + "\n")
    r = _h4("compensate", str(out), str(targets), "--out", str(tmp_path / "J.csv"),
            "--robot", "abb_irb120")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "J.csv").read_text().startswith("target_row,q1_deg,q2_deg,q3_deg")


def test_table4_on_a_plain_arm(tmp_path):
    """`h4 run table4 --robot abb_irb120`: the usual run folder with the serial models only,
    the robot named in results.json, and the compliance-aware model beating the rigid one on
    the held-out truth (springs on axes 2 and 3)."""
    import json

    out = tmp_path / "run"
    r = _h4("run", "table4", "--robot", "abb_irb120", "--out", str(out))
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "results.json").read_text())
    assert res["robot"] == "abb_irb120"
    assert res["models"] == ["serial", "serial+compliance"]
    assert set(res["validation_true"]) == {"nominal", "serial", "serial+compliance"}
    assert res["compliance_beats_rigid"] == {"serial": True}
    v = res["validation_true"]
    assert v["serial+compliance"]["position_mm"]["mean"] < v["serial"]["position_mm"]["mean"]
    assert (out / "summary.md").is_file() and (out / "recording.rrd").is_file()

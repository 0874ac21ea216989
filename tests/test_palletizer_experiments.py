"""Issue 28: the experiments on a robot with `[[loops]]` (ABB IRB 460), small and quick.

`testbed.experiments.twins` gives every experiment its campaign and its true robot to
command whatever the robot's loops; a `[[loops]]` robot's is its double-loop twin. Checked
against the twin's own statics (`static_poses`) and the environment's seeded streams; the
compensation experiment on few configurations with the double loop alone."""

from __future__ import annotations

import numpy as np
import pytest

from calib.robot.description import load_robot
from calib.robot.transforms import rotvec_from_matrix
from testbed.double_loop_model import build_double_loop_twin, static_poses

NAME = "abb_irb460"


@pytest.fixture(scope="module")
def robot():
    return load_robot(NAME)


@pytest.fixture(scope="module")
def campaign(robot):
    from testbed.experiments.twins import twin_campaign

    return twin_campaign(robot, 12, 4, noise_mm=0.05, noise_deg=0.01)


def test_a_loops_campaign_is_its_twins_statics(robot, campaign):
    """The true poses are the double-loop twin's statics (gravity on) with the campaign's
    errors, seen from the tracker; reach(q) is the same robot's; the noise is the tracker's."""
    twin = build_double_loop_twin(robot, campaign.errors, gravity=True)
    probe, deflection = static_poses(twin, campaign.q[:4])
    assert np.abs(deflection).max() > 1e-5  # the springs carry the arm's weight
    want = campaign.base_T @ probe
    np.testing.assert_allclose(campaign.true[:4], want, atol=1e-12)
    reached, qpos = campaign.reach(campaign.q[:4])
    np.testing.assert_allclose(reached, want, atol=1e-12)
    assert qpos.shape == (4, twin.model.nq)
    dp = np.linalg.norm(campaign.measured[:, :3, 3] - campaign.true[:, :3, 3], axis=1)
    assert 1e-6 < dp.mean() < 3e-4  # 0.05 mm per axis


def test_the_environment_runs_on_the_twin_of_the_same_robot(robot, campaign):
    """H4CalibrationEnv on a [[loops]] robot: the same seeded true robot as the campaign of
    that seed (pose-selection compares the two), and a measurement is the twin's statics."""
    from testbed.env import H4CalibrationEnv

    env = H4CalibrationEnv(robot=robot, budget=3, n_validation=8, validate_every=10**9)
    env.reset(seed=4, options={"robot_seed": 4})
    assert env.true.errors == campaign.errors
    q = campaign.q[0]
    _, _, _, _, info = env.step(env.action_of_q(q))
    assert info["measured"], info
    twin = build_double_loop_twin(robot, campaign.errors, gravity=True)
    want = env.tracker.base_T @ static_poses(twin, info["q"][None])[0][0]
    assert np.linalg.norm(info["measurement"]["position"] - want[:3, 3]) < 1e-3  # noise only
    R = info["measurement"]["rotation"] @ want[:3, :3].T
    assert np.linalg.norm(rotvec_from_matrix(R[None])[0]) < 1e-3


def test_compensation_experiment_on_the_double_loop(robot, monkeypatch):
    """`h4 run compensation --robot abb_irb460`'s run on 40 calibration poses, the double loop
    alone: every target solved, and the true robot's error after compensation at the model's
    noise-only floor (the nominal program's is millimetres)."""
    from calib.fit import models as calib_models
    from testbed.experiments import compensation

    monkeypatch.setattr(compensation, "N_CALIBRATION", 40)
    monkeypatch.setattr(calib_models, "models_for", lambda r: ["parallelogram+compliance"])
    res, _arrays = compensation.run(0, n_targets=8, robot=robot)
    name = "parallelogram+compliance"
    assert res["skipped"][name] == []
    after = res["errors"][name]["position_mm"]["mean"]
    before = res["errors"]["nominal"]["position_mm"]["mean"]
    floor = res["floor"][name]["position_mm"]["mean"]
    assert before > 1.0
    # at its noise-only floor (1.0x on seed 0; 1.9x if the fit is not given the probe offset)
    assert after < 1.3 * floor, (after, floor)
    assert res["model_residual_at_solution_mm"][name] < 1e-6
    assert "payload" not in res and "twin" in res["physics"]


@pytest.mark.parametrize("experiment", ["unmodelled", "sessions"])
def test_an_experiment_without_loops_refuses_before_any_work(experiment, tmp_path):
    """An experiment that does not take a [[loops]] robot says so in one line naming the
    file, before its first progress line (pose-selection used to simulate first)."""
    from conftest import h4_in_process

    r = h4_in_process("run", experiment, "--robot", NAME, "--out", tmp_path / "run")
    assert r.returncode != 0
    assert f"[{experiment}]" not in r.stdout + r.stderr
    [line] = r.stderr.strip().splitlines()
    assert "[[loops]]" in line and "abb_irb460.toml" in line and "compensation" in line
    assert not (tmp_path / "run").exists()


def test_the_payload_case_commands_the_same_twin_carrying_the_tool(robot, campaign):
    """The compensation experiment's payload case on a `[[loops]]` twin: its second true robot
    is the campaign's twin (same errors) with the 60 kg tool as its probe's mass, where a twin
    built here with that payload goes (1e-12 m, tracker frame); the probe drops under the extra
    55 kg at every configuration (0.05-2 mm); the stiffnesses and the 5 kg calibration payload
    are the campaign twin's MuJoCo fields."""
    from testbed.experiments import compensation

    reach, stiffness, calibration_kg = compensation._heavy_twin(campaign, None)
    m = campaign.model
    assert stiffness == {"2": float(m.jnt_stiffness[m.joint("joint_2").id]),
                         "2p": float(m.jnt_stiffness[m.joint("joint_2p").id])}  # fmt: skip
    assert min(stiffness.values()) > 1e5
    assert calibration_kg == pytest.approx(float(m.body_mass[m.body("probe").id]))
    heavy = build_double_loop_twin(robot, campaign.errors, gravity=True,
                                   tool_T=campaign.tool_T, payload_kg=60.0)  # fmt: skip
    q = campaign.q[:6]
    want = campaign.base_T @ static_poses(heavy, q)[0]
    got = reach(q)
    assert np.abs(got - want).max() < 1e-12
    light = np.linalg.inv(campaign.base_T) @ campaign.reach(q)[0]
    drop = light[:, 2, 3] - (np.linalg.inv(campaign.base_T) @ got)[:, 2, 3]
    assert (drop > 5e-5).all() and (drop < 2e-3).all(), drop


def test_table4_on_the_palletizer_meets_the_issues_must_show(tmp_path):
    """Issue 28's must-show, from `h4 run table4 --robot abb_irb460` (seed 0): the double
    loop's held-out true error at least 3x below the serial chain's, and its gravity form
    within 1.2x of its noise-only floor. The ratios are taken here from the run's held-out
    true errors (the twin's poses against each fit's prediction), not from the run's own
    summary, which must agree with them. Catches a double-loop model that no longer follows
    the loops' length errors (it falls to the serial chain's millimetre), a gravity form
    whose basis or gains are lost (it stays at Model 2's 0.2 mm), and a summary that reports
    other numbers than it measured."""
    import json

    from testbed.experiments.runner import run_experiment

    out = run_experiment("table4", seed=0, out=tmp_path / "run", robot=NAME)
    res = json.loads((out / "results.json").read_text())
    mean = {m: v["position_mm"]["mean"] for m, v in res["validation_true"].items()}
    floor = {m: v["position_mm"]["mean"] for m, v in res["noise_floor"].items()}
    assert mean["serial"] / mean["parallelogram"] >= 3.0, mean
    assert mean["parallelogram+gravity"] <= 1.2 * floor["parallelogram+gravity"], (mean, floor)
    assert mean["parallelogram"] > 2 * mean["parallelogram+compliance"], mean  # deflections seen
    shows = res["must_show"]
    assert shows["serial_over_double_loop"] == pytest.approx(mean["serial"] / mean["parallelogram"])
    assert shows["gravity_form_over_floor"] == pytest.approx(
        mean["parallelogram+gravity"] / floor["parallelogram+gravity"]
    )

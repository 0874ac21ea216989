"""The MJCF true robot: generated file up to date, one mapping for nominal and perturbed
robots, scenes that compile and step cleanly, and clear errors for bad error sets."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from calib.errors import CalibError
from calib.robot.kinematics import evaluate
from calib.robot.structure import parallelogram_structure
from testbed.model import MJCF_DIR, ROBOT_XML, Physics
from testbed.model_build import build_true_robot, nominal_xml
from testbed.parameters import (
    REALISTIC_SIGMA,
    TestbedError,
    error_preset,
    parameter_names,
)


def test_committed_xml_is_up_to_date(robot):
    assert ROBOT_XML.read_text() == nominal_xml(robot), "run python -m testbed.model"


def test_committed_xml_is_the_spec_built_nominal(robot):
    built = build_true_robot(robot).model
    loaded = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    assert loaded.nbody == built.nbody and loaded.njnt == built.njnt
    # The file prints 6 significant digits; the spec is exact.
    np.testing.assert_allclose(loaded.body_pos, built.body_pos, atol=1e-6)
    np.testing.assert_allclose(loaded.body_quat, built.body_quat, atol=1e-6)
    np.testing.assert_allclose(loaded.body_mass, built.body_mass, rtol=1e-6)
    np.testing.assert_allclose(loaded.jnt_stiffness, built.jnt_stiffness, rtol=1e-6)
    assert loaded.eq_type[0] == mujoco.mjtEq.mjEQ_CONNECT
    assert loaded.eq_objtype[0] == mujoco.mjtObj.mjOBJ_SITE
    assert loaded.equality("parallelogram_closure").id == 0


@pytest.mark.parametrize("name", ["smart_h4.xml", "scene.xml"])
def test_scene_compiles_and_steps_without_warnings(name):
    m = mujoco.MjModel.from_xml_path(str(MJCF_DIR / name))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    # The home keyframe is a closed loop.
    gap = d.site("pin_site").xpos - d.site("frame_4p_site").xpos
    assert np.linalg.norm(gap) < 1e-5
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert [w.number for w in d.warning] == [0] * len(d.warning)
    assert np.all(np.isfinite(d.qpos))
    assert np.linalg.norm(d.site("pin_site").xpos - d.site("frame_4p_site").xpos) < 1e-3


def test_nominal_home_pose_matches_calib(robot):
    """Frame mapping: MuJoCo's nominal probe at home equals calib's nominal kinematics."""
    true = build_true_robot(robot, physics=Physics(gravity=False))
    m = true.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    ev = evaluate(parallelogram_structure(robot), np.array(robot.home)[None], tool_T=true.tool_T)
    np.testing.assert_allclose(d.site("probe_site").xpos, ev.poses[0, :3, 3], atol=1e-12)
    np.testing.assert_allclose(
        d.site("probe_site").xmat.reshape(3, 3), ev.poses[0, :3, :3], atol=1e-12
    )


def test_unknown_parameter_is_refused(robot):
    with pytest.raises(CalibError, match=r"unknown parameter 'a_9'"):
        build_true_robot(robot, {"a_9": 1e-3})
    with pytest.raises(CalibError, match=r"unknown parameter 'G1'"):
        build_true_robot(robot, {"G1": 1e-3})


def test_loop_that_cannot_close_is_refused(robot):
    with pytest.raises(TestbedError, match="cannot close at the home configuration"):
        build_true_robot(robot, {"a_3p": 0.9})


def test_presets_are_seeded_and_sized(robot):
    a = error_preset(robot, "paper", 7)
    assert a == error_preset(robot, "paper", 7) and a != error_preset(robot, "paper", 8)
    assert set(a) <= set(parameter_names(robot))
    assert len(a) == 9 * 5 - 2  # 8 chain links and link 2; no passive theta
    assert max(abs(v) for v in a.values()) <= 4e-3
    r = error_preset(robot, "realistic", 7)
    assert set(r) <= set(parameter_names(robot))
    assert abs(r["a_3p"]) < 5 * REALISTIC_SIGMA["loop_length"]
    with pytest.raises(TestbedError, match="unknown error preset 'huge'"):
        error_preset(robot, "huge", 0)

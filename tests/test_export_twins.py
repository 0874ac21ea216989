"""h4 export of the models the rigid twin does not cover: the serial model of a loop robot (a
plain chain whose joint map the header states), Model 5 (gravity terms as point masses) and the
serial compliance form (refused, with the reason proved on MuJoCo's own forces).

Oracles: MuJoCo's kinematics and statics of the written file, a URDF chain multiplied out here
from the parsed XML and yourdfpy's, the joint map read back from the file's header text.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.fit.calibration import load_calibration
from calib.robot.description import load_robot
from calib.robot.sampling import random_configurations
from testbed.cli import main
from tests.test_export import _params, _site, _site_T, _urdf_fk

LOOP_ROBOTS = ["smart_h4", "abb_irb4400l"]
_RULE = re.compile(r"^\s+(joint_\S+) = ((?:[+-]\S+\*\S+ ?)+)(?:\s+\((.*)\))?$")


def _header_rules(text: str, joints: tuple[str, ...]) -> dict[str, tuple[np.ndarray, str]]:
    """joint -> (coefficients over the controller joints, note) from the file's header lines
    `joint_3 = -1*q2 +1*q2p   (note)`."""
    head = text.split("-->")[0]
    out = {}
    for line in head.splitlines():
        m = _RULE.match(line)
        if not m:
            continue
        c = np.zeros(len(joints))
        for term in m.group(2).split():
            k, var = term.split("*")
            c[joints.index(var)] += float(k)
        out[m.group(1)] = (c, m.group(3) or "")
    return out


@pytest.mark.parametrize("robot_name", LOOP_ROBOTS)
def test_mjcf_serial_model_of_a_loop_robot_is_its_chain(tmp_path, robot_name):
    """The serial model of a loop robot exported as MJCF: a plain chain (no equality), whose
    hinges set by the joint map its header states (read back here from the text) put site
    `probe` relative to site `tracker` where load_calibration(PARAMS).predict does, to 1e-9 m
    and 1e-9 rad at 200 configurations (MuJoCo's mj_kinematics). On the Smart H4 the virtual
    joint is q2p - q2; on the IRB 4400L (crank coupled, q3 + q2) it is q3 alone. Catches a
    virtual joint of the wrong sign or without its pi - 83 deg offset, the upper arm's theta
    deviation folded into link 2 but not into the virtual joint, a header rule that is not the
    model's, a serial model built as the real loop."""
    params = _params(tmp_path, robot_name, "serial")
    out = tmp_path / "twin.xml"
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 0
    cal = load_calibration(str(params))
    robot = cal.model.robot
    text = out.read_text()
    rules = _header_rules(text, robot.joints)
    m = mujoco.MjModel.from_xml_path(str(out))
    mujoco.MjModel.from_xml_path(str(out.with_name("scene.xml")))
    hinges = {m.joint(j).name for j in range(m.njnt)}
    assert m.neq == 0 and set(rules) == hinges and len(rules) == len(robot.joints)
    virtual = [j for j, (c, _) in rules.items() if np.count_nonzero(c) > 1]
    if robot_name == "smart_h4":
        iu, ic = robot.joint_index("q2"), robot.joint_index("q2p")
        assert virtual == ["joint_3"]
        assert rules["joint_3"][0][iu] == -1 and rules["joint_3"][0][ic] == 1
    else:
        assert virtual == []  # the 4400L's crank-minus-upper-arm is its own q3
    q = random_configurations(robot, 200, np.random.default_rng(5))
    d = mujoco.MjData(m)
    want = cal.predict(q)
    for qi, wi in zip(q, want, strict=True):
        for name, (c, _) in rules.items():
            d.qpos[m.jnt_qposadr[m.joint(name).id]] = c @ qi
        mujoco.mj_kinematics(m, d)
        got = np.linalg.inv(_site(d, "tracker")) @ _site(d, "probe")
        assert np.abs(got[:3, 3] - wi[:3, 3]).max() < 1e-9
        assert np.abs(got[:3, :3] - wi[:3, :3]).max() < 1e-9


@pytest.mark.parametrize("robot_name", LOOP_ROBOTS)
def test_urdf_serial_model_of_a_loop_robot_is_its_chain(tmp_path, robot_name):
    """The serial model of a loop robot exported as URDF: its joints set by the header's joint
    map (a joint driven by several controller joints marked as set by the user), chained here
    as 4x4 products of the parsed XML and by yourdfpy, put `probe` in `tracker` where the
    calibration predicts it, to 1e-9 m / 1e-9 rad at 200 configurations. Catches the virtual
    joint given a controller joint's value (q2p instead of q2p - q2), a mimic where the value
    needs two joints, a joint map's sign put both on the axis and in the value, the header
    stating another rule than the file's origins realise."""
    params = _params(tmp_path, robot_name, "serial", seed=3)
    out = tmp_path / "serial.urdf"
    assert main(["export", str(params), "--format", "urdf", "--out", str(out)]) == 0
    cal = load_calibration(str(params))
    robot = cal.model.robot
    text = out.read_text()
    rules = _header_rules(text, robot.joints)
    user = [j for j, (_, note) in rules.items() if "set by the user" in note]
    assert user == (["joint_3"] if robot_name == "smart_h4" else [])
    assert all("mimic" not in note for _, note in rules.values())
    root = ET.fromstring(text)
    revolute = {j.get("name") for j in root.findall("joint") if j.get("type") == "revolute"}
    assert revolute == set(rules)
    q = random_configurations(robot, 200, np.random.default_rng(8))
    want = cal.predict(q)
    for qi, wi in zip(q, want, strict=True):
        values = {name: float(c @ qi) for name, (c, _) in rules.items()}
        got = np.linalg.inv(_urdf_fk(out, values, "tracker")) @ _urdf_fk(out, values, "probe")
        assert np.abs(got[:3, 3] - wi[:3, 3]).max() < 1e-9
        assert np.abs(got[:3, :3] - wi[:3, :3]).max() < 1e-9
    yourdfpy = pytest.importorskip("yourdfpy")
    u = yourdfpy.URDF.load(str(out), load_meshes=False, build_scene_graph=True)
    for qi, wi in zip(q[:20], want[:20], strict=True):
        u.update_cfg({name: float(c @ qi) for name, (c, _) in rules.items()})
        got = u.get_transform("probe", "tracker")
        assert np.abs(got[:3, 3] - wi[:3, 3]).max() < 1e-9
        assert np.abs(got[:3, :3] - wi[:3, :3]).max() < 1e-9


def test_chain_rules_carry_mimic_and_user_joints():
    """The URDF rule of each chain joint: one controller joint with coefficient +-1 carries it
    (the first such joint), a later joint driven by that joint alone is its mimic (multiplier
    the coefficient), a combination is set by the user. Catches a mimic of a joint that does
    not carry the controller joint, a second carrier of the same controller joint, a
    combination written as a mimic."""
    from calib.use.export import ChainJoint, SerialChain
    from calib.use.urdf import chain_rules

    robot = load_robot("abb_irb120")
    joints = (
        ChainJoint("1", (1.0, 0.0, 0.0)),
        ChainJoint("2", (0.0, -1.0, 0.0)),
        ChainJoint("3", (0.0, 2.0, 0.0)),
        ChainJoint("4", (0.0, -1.0, 1.0)),
        ChainJoint("5", (0.0, 0.0, 3.0)),
    )
    chain = SerialChain(robot, joints, np.eye(4), {}, ("a", "b", "c"))
    got = [(r.joint, r.how, r.of, r.coeffs) for r in chain_rules(chain)]
    assert got == [
        ("joint_1", "controller", "", (1.0, 0.0, 0.0)),
        ("joint_2", "controller", "", (0.0, 1.0, 0.0)),
        ("joint_3", "mimic", "joint_2", (0.0, 2.0, 0.0)),
        ("joint_4", "user", "", (0.0, -1.0, 1.0)),
        ("joint_5", "user", "", (0.0, 0.0, 3.0)),
    ]


def _equilibrium_against_prediction(
    out: Path, params: Path, n: int = 200
) -> tuple[float, float, mujoco.MjModel]:
    """(largest probe difference [m] between the file's static equilibrium with gravity and
    the calibration's prediction, the deflection's size: the largest probe move the gravity
    terms make in the prediction, the file's model) at n configurations. The statics: the
    testbed's exact batched Newton (testbed.equilibrium) on the file's own MjModel, springs
    about the commanded angles."""
    from testbed.equilibrium import EquilibriumSolver
    from testbed.model import Physics, TrueRobot

    cal = load_calibration(str(params))
    m = mujoco.MjModel.from_xml_path(str(out))
    robot = cal.model.robot
    # the solver reads the robot (names, joint map, the loop's start) and the model: the
    # twin's geometry and offsets are in its body placements, its masses and springs in it
    sites = ("pin_site", "frame_4p_site", "probe_site", "flange_site")
    true = TrueRobot(robot, {}, Physics(), None, m, cal.tool_T,  # type: ignore[arg-type]
                     {s: m.site(s).id for s in sites})  # fmt: skip
    q = random_configurations(robot, n, np.random.default_rng(11))
    eq = EquilibriumSolver(true).solve(q)
    twin = np.linalg.inv(_site_T(m, "tracker")) @ eq.probe_T
    want = cal.predict(q)
    x0 = cal.x.copy()
    g = cal.model.structure.gravity
    terms = set(g.gains if g is not None else ()) | {"G1", "G2", "G3"}
    for k, name in enumerate(cal.model.parameters):
        if name in terms:
            x0[k] = 0.0
    rigid = cal.model.evaluate(q, x0, base_T=cal.base_T, tool_T=cal.tool_T).poses
    size = float(np.linalg.norm(want[:, :3, 3] - rigid[:, :3, 3], axis=1).max())
    diff = float(np.linalg.norm(twin[:, :3, 3] - want[:, :3, 3], axis=1).max())
    return diff, size, m


@pytest.mark.slow
@pytest.mark.parametrize("robot_name", LOOP_ROBOTS)
def test_mjcf_gravity_twin_statics_reproduce_the_prediction(tmp_path, robot_name):
    """A parallelogram+gravity (Model 5) calibration of testbed data, exported: the file's
    static equilibrium with gravity on (MuJoCo's forces, the testbed's exact batched statics)
    reproduces the calibration's prediction to 1 % of the deflection's size (prediction with
    the gravity terms minus without) at 200 configurations. Catches the point masses fitted
    through the nominal regressor instead of the twin's own geometry's (1.4 % on the IRB
    4400L), only the identified moments fitted instead of every body frame's, a mass placed
    in its body's frame instead of the calib frame it is computed in (frame 6's Table I
    alpha), the gravity masses or the springs left out, gravity off."""
    data, params = tmp_path / "data.csv", tmp_path / "params.json"
    assert main(["simulate", "--robot", robot_name, "--out", str(data), "--poses", "120",
                 "--seed", "0"]) == 0  # fmt: skip
    assert main(["calibrate", str(data), "--robot", robot_name, "--out", str(params),
                 "--model", "parallelogram+gravity", "--closure", "spatial"]) == 0  # fmt: skip
    out = tmp_path / "twin.xml"
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 0
    diff, size, m = _equilibrium_against_prediction(out, params)
    assert m.opt.gravity[2] < 0
    assert sum(1 for b in range(m.nbody) if m.body(b).name.startswith("gravity_mass_")) >= 5
    assert size > 1e-3  # Model 5's terms move the probe by a millimetre or more here
    assert diff < 0.01 * size, (diff, size)


def test_serial_compliance_is_refused_and_why(tmp_path, capsys):
    """The serial compliance form cannot be a twin's statics (SERIAL_COMPLIANCE_PROOF): the
    proof's lemma holds on MuJoCo's own forces, the shoulder's gravity force minus the
    elbow's does not depend on the elbow's angle, for an arm with random link masses; and the
    export of serial+compliance (a plain arm, and a loop robot's serial model) is refused in
    one line that names the gains and says why, with nothing written. Catches a twin that
    writes the form anyway (it would be a twin whose statics are not the model's), a lemma
    that does not hold (then the proof is wrong and the form might be representable)."""
    from testbed.export_mjcf import SERIAL_COMPLIANCE_PROOF
    from testbed.model import layout, physics_for
    from testbed.model_build import build_true_robot

    robot = load_robot("abb_irb120")
    rng = np.random.default_rng(4)
    kg = tuple((n, float(rng.uniform(0.5, 5.0))) for n in robot.chain)
    true = build_true_robot(robot, {}, physics_for(robot, link_kg=kg, payload_kg=2.0))
    m, d = true.model, mujoco.MjData(true.model)
    shoulder, elbow = (m.jnt_dofadr[m.joint(j).id] for j in layout(robot).springs)
    q = random_configurations(robot, 20, rng)
    for qi in q:
        diffs = []
        for q3 in np.linspace(-1.5, 1.0, 5):
            d.qpos[:] = qi
            d.qpos[m.jnt_qposadr[m.joint(layout(robot).springs[1]).id]] = q3
            mujoco.mj_forward(m, d)
            diffs.append(d.qfrc_bias[shoulder] - d.qfrc_bias[elbow])
        assert np.ptp(diffs) < 1e-9 * max(abs(d.qfrc_bias[shoulder]), 1.0)
    assert "G1 k22 = 0" in SERIAL_COMPLIANCE_PROOF
    for name in ("abb_irb120", "smart_h4"):
        params = _params(tmp_path, name, "serial+compliance")
        out = tmp_path / "twin" / "x.xml"
        assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "G1, G2, G3" in err and "not the statics" in err
        assert not out.parent.exists()


def test_gravity_with_every_joint_is_refused(tmp_path, capsys):
    """Model 5 with +joints (deflections of the wrist too) to MJCF: one line naming the joints
    the twin would leave out and the reason with this calibration's numbers (the bodies on
    frame 6 deflect joint 6 and the crank by one first moment over two stiffnesses, so the
    model's K6_c_6 / K2p_c_6 must be one positive number for c = mx, my; here the values are
    random, so the two ratios differ: computed here from PARAMS.json and found in the line),
    nothing written. Catches the wrist's terms silently dropped from the twin, ratios taken
    from the wrong parameters."""
    params = _params(tmp_path, "smart_h4", "parallelogram+gravity+joints")
    out = tmp_path / "x.xml"
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "joints 4, 5, 6" in err and "leave out" in err
    p = load_calibration(str(params)).parameters
    ratios = [p[f"K6_{c}_6"] / p[f"K2p_{c}_6"] for c in ("mx", "my")]
    assert f"identified: {ratios[0]:.3g} and {ratios[1]:.3g}" in err
    assert not out.exists() and not out.with_name("scene.xml").exists()


def test_urdf_of_a_coupled_plain_arm_states_its_joint_map(tmp_path):
    """A plain arm whose controller couples axis 3 to axis 2 (chain angle 3 = q3 - q2), counts
    axis 5 the other way and puts axis 4's zero 90 deg away (the joint map of
    tests/test_robots.py) is written as URDF (once refused as coupled): joint_3 set by the
    user to -q2 + q3, joint_5 carrying q5 itself (the sign on the axis), joint_4 q4 (the offset
    in the origin); chained here from the parsed XML with the header's values, the probe is
    where the calibration predicts at 200 configurations, to 1e-9 m. Catches the map's sign
    applied twice (on the axis and in the value), the offset left out of the origin, the
    coupling dropped."""
    from calib.fit.calibration import Calibration
    from calib.fit.models import make_model
    from calib.robot.description import robot_from_dict, robot_to_dict
    from calib.use.urdf import urdf_text
    from tests.conftest import probe_frame, tracker_frame
    from tests.test_robots import _coupled

    robot = robot_from_dict(_coupled(robot_to_dict(load_robot("abb_irb120"))), "coupled")
    model = make_model("serial", robot)
    rng = np.random.default_rng(9)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    cal = Calibration(model, x, np.zeros((len(x), len(x))), tracker_frame(rng),
                      probe_frame(rng), 0, True, (), 5e-5, 1.7e-4, 1.0, 0)  # fmt: skip
    out = tmp_path / "coupled.urdf"
    out.write_text(urdf_text(cal))
    rules = _header_rules(out.read_text(), robot.joints)
    assert "set by the user" in rules["joint_3"][1]
    assert list(rules["joint_3"][0]) == [0, -1, 1, 0, 0, 0]
    assert list(rules["joint_5"][0]) == [0, 0, 0, 0, 1, 0]
    q = random_configurations(robot, 200, np.random.default_rng(2))
    for qi, wi in zip(q, cal.predict(q), strict=True):
        values = {name: float(c @ qi) for name, (c, _) in rules.items()}
        got = np.linalg.inv(_urdf_fk(out, values, "tracker")) @ _urdf_fk(out, values, "probe")
        assert np.abs(got[:3, 3] - wi[:3, 3]).max() < 1e-9
        assert np.abs(got[:3, :3] - wi[:3, :3]).max() < 1e-9

"""Robots as data: descriptions without a loop, the joint map, derived parameter lists, and the
shipped ABB IRB 120 against the ROS-Industrial URDF of it."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from calib.data.dataset import read_dataset, write_dataset
from calib.errors import CalibError
from calib.fit.identify import identify
from calib.fit.models import derived_parameters, make_model, models_for
from calib.robot.description import load_robot, robot_from_dict, robot_to_dict
from calib.robot.kinematics import evaluate
from tests.conftest import h4_in_process, probe_frame, random_q, seven_joint_arm, tracker_frame

ROBOTS = Path(__file__).resolve().parents[1] / "calib" / "robots"


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    T = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def _trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


# ROS-Industrial abb_irb120_support/urdf/irb120_3_58_macro.xacro: each joint's origin (xyz,
# rpy = 0) in its parent link and its axis, copied by hand
URDF_IRB120 = (
    ((0.0, 0.0, 0.0), "z"),
    ((0.0, 0.0, 0.29), "y"),
    ((0.0, 0.0, 0.27), "y"),
    ((0.0, 0.0, 0.07), "x"),
    ((0.302, 0.0, 0.0), "y"),
    ((0.072, 0.0, 0.0), "x"),
)


# ROS-Industrial abb_irb4400_support/urdf/irb4400l_30_243_macro.xacro, likewise, and its
# tool0 0.14 m along x of link 6
URDF_IRB4400L = (
    ((0.0, 0.0, 0.0), "z"),
    ((0.2, 0.0, 0.68), "y"),
    ((0.0, 0.0, 0.89), "y"),
    ((1.38, 0.0, 0.15), "x"),
    ((0.0, 0.0, 0.0), "y"),
    ((0.0, 0.0, 0.0), "x"),
)


def _urdf_frames(q: np.ndarray, table=URDF_IRB120) -> list[np.ndarray]:
    """The URDF's link frames 1..6 (each joint's frame after its rotation) at joints q (6,)."""
    T = np.eye(4)
    out = []
    for (xyz, axis), qi in zip(table, q):
        T = T @ _trans(*xyz) @ _rot(axis, qi)
        out.append(T)
    return out


def test_irb120_matches_the_ros_industrial_urdf():
    """Forward kinematics of abb_irb120.toml equals the ROS-I URDF (ABB's convention) at random
    joints: the joint origins (axes 2..6 and the flange) and the joint axes, and the flange's
    orientation up to one constant rotation. Catches a wrong sign of any axis, a wrong zero
    (the 90 deg of axis 2 or 3), a swapped or wrong length."""
    robot = load_robot("abb_irb120")
    model = make_model("serial", robot, base=False, tool=False)
    rng = np.random.default_rng(3)
    q = rng.uniform(robot.lower, robot.upper, size=(20, 6))
    ev = model.evaluate(q, np.zeros(len(model.parameters)))
    C = None
    for i in range(q.shape[0]):
        U = _urdf_frames(q[i])
        # DH frame k-1 carries joint k's axis as its z and, for k >= 2, the URDF joint k's origin
        # lies on it: frame 1 at joint 2's origin, 2 at joint 3's, 3 at 4's, 4 at 5's, 6 at the
        # flange (URDF joint 6's origin)
        pairs = {"1": 1, "2": 2, "3": 3, "4": 4, "6": 5}
        for name, k in pairs.items():
            np.testing.assert_allclose(ev.frames[name][i, :3, 3], U[k][:3, 3], atol=1e-12)
        for k in range(6):
            z_dh = ev.frames[str(k)][i, :3, 2] if k else np.array([0.0, 0.0, 1.0])
            axis = U[k][:3, "xyz".index(URDF_IRB120[k][1])]
            np.testing.assert_allclose(z_dh, axis, atol=1e-12)
        D = np.linalg.inv(U[5][:3, :3]) @ ev.frames["6"][i, :3, :3]
        C = D if C is None else C
        np.testing.assert_allclose(D, C, atol=1e-12)
    np.testing.assert_allclose(ev.poses[:, :3, 3], ev.frames["6"][:, :3, 3], atol=1e-15)


@pytest.mark.parametrize("model", ["parallelogram", "serial"])
def test_irb4400l_matches_the_ros_industrial_urdf(model):
    """The IRB 4400L's loop model (and its serial model) put the flange where the ROS-I URDF's
    serial chain does, at random joints in ABB's convention (axis 3 relative to the upper arm):
    the joint map's coupling of the crank to axes 2 + 3, the crank's -180 deg and the forearm's
    -90 deg offsets. Catches a missing or wrong-signed coupling and a wrong loop branch."""
    robot = load_robot("abb_irb4400l")
    m = make_model(model, robot, base=False, tool=False)
    q = random_q(robot, 30, 4)
    ev = m.evaluate(q, np.zeros(len(m.parameters)))
    C = None
    for i in range(q.shape[0]):
        U = _urdf_frames(q[i], URDF_IRB4400L)
        flange = U[5] @ _trans(0.14, 0.0, 0.0)
        np.testing.assert_allclose(ev.poses[i, :3, 3], flange[:3, 3], atol=1e-12)
        np.testing.assert_allclose(ev.frames["4"][i, :3, 3], U[3][:3, 3], atol=1e-12)
        D = flange[:3, :3].T @ ev.poses[i, :3, :3]
        C = D if C is None else C
        np.testing.assert_allclose(D, C, atol=1e-12)


def test_irb120_abb_convention_by_hand():
    """ABB's convention checked without the URDF: at zero the flange is 302 + 72 mm ahead of
    axis 1 and 290 + 270 + 70 mm up; +axis 2 moves the wrist forward, +axis 3 moves it down,
    +axis 5 tilts the flange normal down. Catches a sign flip that the URDF copy could share."""
    robot = load_robot("abb_irb120")
    model = make_model("serial", robot, base=False, tool=False)
    x0 = np.zeros(len(model.parameters))

    def flange(q):
        return model.evaluate(np.radians([q]), x0).poses[0]

    P0 = flange([0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(P0[:3, 3], [0.374, 0.0, 0.63], atol=1e-12)
    np.testing.assert_allclose(P0[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)  # flange normal forward
    assert flange([0, 10, 0, 0, 0, 0])[0, 3] > P0[0, 3]  # upper arm tilts forward
    assert flange([0, 0, 10, 0, 0, 0])[2, 3] < P0[2, 3]  # forearm tilts down
    assert flange([0, 0, 0, 0, 10, 0])[2, 2] < 0  # wrist tilts down: flange normal points down
    assert flange([10, 0, 0, 0, 0, 0])[1, 3] > 0  # axis 1 turns counter-clockwise from above


def test_irb120_limits_are_abbs():
    """The joint limits are the product specification's, in ABB's order [lower, upper]."""
    robot = load_robot("abb_irb120")
    np.testing.assert_allclose(
        np.degrees(robot.limits),
        [[-165, 165], [-110, 110], [-110, 70], [-160, 160], [-120, 120], [-400, 400]],
    )
    assert robot.joints == ("q1", "q2", "q3", "q4", "q5", "q6")
    assert robot.joint_columns[2] == "q3_deg"


def test_derived_lists_equal_table2_and_model1(robot):
    """Without [models], the H4's lists derived from the chain equal Table II's 34 and Model 1's
    30 (the hand-written lists in smart_h4.toml, in the paper's order). Catches a wrong Hayati
    rule (d where beta belongs), a passive link given a theta, the lever's tilts kept."""
    for kind, n in (("parallelogram", 34), ("serial", 30)):
        derived = derived_parameters(robot, kind)
        assert len(derived) == n
        assert derived == dict(robot.model_parameters)[kind]


def test_irb120_serial_list_is_complete_and_minimal():
    """The IRB 120's derived serial list has 30 names, with beta_2 (axes 2, 3 parallel) and no
    d_2, and the completeness check over all candidates agrees (an outside check of the greedy
    rank selection)."""
    from calib.fit.identifiability import check_complete_minimal

    robot = load_robot("abb_irb120")
    m = make_model("serial", robot)
    assert len(m.parameters) == 30
    assert "beta_2" in m.parameters and "d_2" not in m.parameters
    c = check_complete_minimal(m.structure, m.parameters, random_q(robot, 40, 5))
    assert c.minimal and c.complete, c.raising
    assert models_for(robot) == ("serial", "serial+compliance", "serial+gravity")


def _coupled(robot_dict: dict) -> dict:
    """The IRB 120 with a joint map a controller might have: axis 3 measured against the
    ground, not the upper arm (Fanuc's J2/J3 interaction: chain angle 3 = q3 - q2), axis 5
    counted the other way, axis 4's zero 90 deg away."""
    d = json.loads(json.dumps(robot_dict))
    d["robot"]["name"] = "coupled_arm"
    d["joint_map"] = {
        "q3": {"coupling": {"q2": -1.0}},
        "q5": {"sign": -1},
        "q4": {"offset_deg": 90.0},
    }
    return d


def test_joint_map_dataset_calibrates_as_chain_angles():
    """A dataset in a controller's convention (sign, offset, coupled joint) calibrates exactly
    as the same measurements in chain angles: same parameters, same residuals. The controller
    values are computed by hand from the chain angles (q3c = q3 + q2, q5c = -q5, q4c = q4 - 90).
    Catches a joint map ignored, applied with the wrong sign, or its offset counted twice."""
    plain = load_robot("abb_irb120")
    mapped = robot_from_dict(_coupled(robot_to_dict(plain)), "coupled")
    rng = np.random.default_rng(7)
    m_plain = make_model("serial+compliance", plain)
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in m_plain.structure.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = random_q(plain, 50, 8)
    true = evaluate(m_plain.structure, q, errors, base_T=base_T, tool_T=tool_T).poses
    qc = q.copy()
    qc[:, 2] = q[:, 2] + q[:, 1]
    qc[:, 4] = -q[:, 4]
    qc[:, 3] = q[:, 3] - math.pi / 2
    m_mapped = make_model("serial+compliance", mapped)
    a = identify(m_plain, q, true[:, :3, 3], true[:, :3, :3], robust=False)
    b = identify(m_mapped, qc, true[:, :3, 3], true[:, :3, :3], robust=False)
    np.testing.assert_allclose(b.x, a.x, atol=1e-9)
    assert b.history[-1].mean_position < 1e-9
    np.testing.assert_allclose(b.predict(qc), a.predict(q), atol=1e-10)


def test_serial_robot_noise_free_recovery():
    """Noise-free data from a kinematic truth of the IRB 120's serial+compliance structure
    (every candidate perturbed by up to 1 mm / 1 mrad, G1-G3 included) is recovered to 1e-4 mm
    on held-out poses: the derived list is complete for the serial chain and the compliance
    terms sit on joints 2 and 3."""
    robot = load_robot("abb_irb120")
    m = make_model("serial+compliance", robot)
    assert {t.link for t in m.structure.compliance} == {"2", "3"}
    rng = np.random.default_rng(11)
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in m.structure.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = random_q(robot, 80, 12)
    true = evaluate(m.structure, q, errors, base_T=base_T, tool_T=tool_T).poses
    cal = identify(m, q[:60], true[:60, :3, 3], true[:60, :3, :3], robust=False)
    err = np.linalg.norm(cal.predict(q[60:])[:, :3, 3] - true[60:, :3, 3], axis=1)
    assert err.max() < 1e-7


def _h4(*args: str) -> subprocess.CompletedProcess[str]:
    return h4_in_process(*args)  # the command, not the process: no start-up


def test_cli_calibrates_an_irb120_dataset_in_abb_convention(tmp_path):
    """`h4 calibrate DATA --robot abb_irb120 --model serial` reads q1_deg..q6_deg, records the
    robot in PARAMS.json, and evaluating it against the H4 is a one-line error."""
    robot = load_robot("abb_irb120")
    m = make_model("serial", robot)
    rng = np.random.default_rng(2)
    errors = {k: rng.uniform(-5e-4, 5e-4) for k in m.parameters}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = random_q(robot, 60, 3)
    true = evaluate(m.structure, q, errors, base_T=base_T, tool_T=tool_T).poses
    data = tmp_path / "DATA.csv"
    write_dataset(data, q, true, columns=robot.joint_columns)
    assert read_dataset(data, robot.joint_columns).q.shape == (60, 6)
    out = tmp_path / "PARAMS.json"
    # exact data: the plain fit (the prior's MAP is deliberately biased towards nominal)
    r = _h4("calibrate", str(data), "--robot", "abb_irb120", "--model", "serial", "--out",
            str(out), "--prior", "none")  # fmt: skip
    assert r.returncode == 0, r.stderr
    params = json.loads(out.read_text())
    assert params["robot"] == "abb_irb120"
    r = _h4("evaluate", str(out), str(data), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["position_mm"]["max"] < 1e-6
    r = _h4("evaluate", str(out), str(data), "--robot", "smart_h4")
    assert r.returncode == 2 and "abb_irb120" in r.stderr and len(r.stderr.splitlines()) == 1
    # the H4 cannot read the IRB 120's dataset: its columns are not there
    r = _h4("calibrate", str(data), "--model", "serial", "--out", str(tmp_path / "H4.json"))
    assert r.returncode == 2 and "q2p_deg" in r.stderr and not (tmp_path / "H4.json").exists()


def test_cli_refuses_a_loop_model_on_a_serial_arm(tmp_path):
    """`--model parallelogram` on the IRB 120: one line naming the file and the table, nothing
    written."""
    data = tmp_path / "DATA.csv"
    data.write_text("q1_deg\n0\n")
    out = tmp_path / "PARAMS.json"
    r = _h4("calibrate", str(data), "--robot", "abb_irb120", "--model", "parallelogram",
            "--out", str(out))  # fmt: skip
    assert r.returncode == 2
    assert "abb_irb120.toml" in r.stderr and "[parallelogram]" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()


def _h4_dict() -> dict:
    import tomllib

    return tomllib.loads((ROBOTS / "smart_h4.toml").read_text())


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda d: d["robot"]["chain"].append("9"), "[robot] chain: link '9'"),
        (lambda d: d["links"].pop(0), "[robot] chain: link '1'"),
        (lambda d: d["links"][0].update(wheel=1), "unknown key 'wheel'"),
        (lambda d: d.update(joint_map={"q7": {}}), "[joint_map] q7: no joint 'q7'"),
        (
            lambda d: d.update(joint_map={"q2": {"coupling": {"q9": 1}}}),
            "[joint_map] q2: coupling names no joint 'q9'",
        ),
        (lambda d: d["parallelogram"].update(lever="4"), "the loop does not close"),
        (lambda d: d["parallelogram"].update(coupler="8"), "[parallelogram] coupler: link '8'"),
        (lambda d: d["limits"].update(q2=[10.0, -10.0]), "[limits] q2: must be [lower, upper]"),
        (lambda d: d["limits"].pop("q5"), "[limits] missing key q5"),
        (lambda d: d.pop("tool_frame"), "missing table [tool_frame]"),
    ],
)
def test_bad_descriptions_name_table_and_key(tmp_path, edit, expect):
    """Each broken description is refused by load_robot with one line naming the file, the
    table and the key, which the error also carries as attributes (an unchecked reference
    would surface later as a KeyError traceback)."""
    from calib.use.export import robot_toml

    d = _h4_dict()
    edit(d)
    path = tmp_path / "bad.toml"
    path.write_text(robot_toml(d))
    with pytest.raises(CalibError) as exc:
        load_robot(path)
    msg = str(exc.value)
    assert str(path) in msg and expect in msg and "\n" not in msg
    # the error carries where it is as data, not only in its text
    from calib.errors import DescriptionError

    assert isinstance(exc.value, DescriptionError)
    assert exc.value.path == str(path) and exc.value.table.strip("[]") in msg
    assert exc.value.key is None or exc.value.key in msg


def test_bad_description_on_the_cli_writes_nothing(tmp_path):
    """`h4 calibrate --robot BAD.toml`: exit 2, one line, no PARAMS.json."""
    from calib.use.export import robot_toml

    d = _h4_dict()
    d["limits"]["q1"] = [170.0, -170.0]
    bad = tmp_path / "bad.toml"
    bad.write_text(robot_toml(d))
    data = tmp_path / "DATA.csv"
    data.write_text("q1_deg\n0\n")
    out = tmp_path / "PARAMS.json"
    r = _h4("calibrate", str(data), "--robot", str(bad), "--model", "serial", "--out", str(out))
    assert r.returncode == 2 and "[limits] q1" in r.stderr and not out.exists()
    assert len(r.stderr.strip().splitlines()) == 1


def test_description_round_trips_with_its_joint_map():
    """robot_to_dict -> robot_from_dict keeps the joint map (PARAMS.json carries the
    description): a lost map would make a loaded calibration predict other poses."""
    plain = load_robot("abb_irb120")
    mapped = robot_from_dict(_coupled(robot_to_dict(plain)), "coupled")
    again = robot_from_dict(robot_to_dict(mapped), "coupled")
    assert again == mapped
    assert mapped.drive("q3") == ((0.0, -1.0, 1.0, 0.0, 0.0, 0.0), 0.0)
    assert mapped.drive("q4")[1] == pytest.approx(math.pi / 2)


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("abb_irb120", "serial"),
        ("abb_irb4400l", "parallelogram"),
        ("abb_irb4400l", "parallelogram-spatial"),
        ("abb_irb4400l", "serial"),
    ],
)
def test_other_robots_jacobians_match_finite_differences(name, kind):
    """Every candidate's Jacobian column (compliance gains included) equals central
    differences to 1e-6 relative on the other shipped robots: the joint map's coupling (the
    IRB 4400L's crank turns with axes 2 + 3) and the plain arm's compliance terms on joints 2
    and 3 enter the exact derivative."""
    from tests.test_kinematics import STRUCTURES, finite_difference

    robot = load_robot(name)
    rng = np.random.default_rng(11)
    structure = STRUCTURES[kind](robot)
    q = random_q(robot, 30, seed=5)
    errors = {n: rng.uniform(-4e-3, 4e-3) for n in structure.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    ev = evaluate(structure, q, errors, base_T=base_T, tool_T=tool_T, jacobian=structure.candidates)
    assert ev.jacobian is not None
    scale = np.abs(ev.jacobian).max()
    for j, pname in enumerate(structure.candidates):
        fd = finite_difference(structure, q, errors, pname, base_T, tool_T)
        ref = max(np.abs(fd).max(), 1e-9 * scale)
        assert np.abs(ev.jacobian[:, :, j] - fd).max() <= 1e-6 * ref, pname


def test_gravity_deflections_follow_the_joint_map():
    """Model 5 on the IRB 4400L, whose crank turns with axes 2 + 3: each loop joint's
    deflection is minus the derivative of the gravity potential with respect to that joint's
    own angle (the other held) over its stiffness. The oracle is the potential by central
    differences over the controller's joints, combined by hand through the joint map:
    d/d(upper arm) = d/dq2 - d/dq3, d/d(crank) = d/dq3. Catches a regressor that takes
    controller values for chain angles (it would differentiate with respect to q2 alone)."""
    from calib.robot.gravity import STANDARD_GRAVITY, gravity_model, parameters_from_bodies
    from calib.robot.kinematics import joint_deflections

    robot = load_robot("abb_irb4400l")
    K = {"2": 1.5e6, "2p": 1.5e6}
    bodies = {
        "2": [(150.0, (-0.45, 0.02, 0.0))],
        "2p": [(30.0, (-0.15, 0.0, 0.0)), (150.0, (0.05, 0.0, 0.1))],
        "3p": [(40.0, (-0.45, 0.0, 0.05))],
        "4p": [(20.0, (-0.15, 0.0, 0.0)), (80.0, (0.1, 0.15, -0.1))],
        "4": [(60.0, (0.0, 0.45, -0.3))],
        "6": [(5.0, (0.1, -0.02, 0.15))],
    }
    physical = parameters_from_bodies(gravity_model(robot), bodies, K)
    model = make_model("parallelogram+gravity", robot)
    s = make_model("parallelogram", robot, base=False, tool=False).structure

    def potential(q):
        fr = evaluate(s, q).frames
        V = np.zeros(len(q))
        for frame, parts in bodies.items():
            for m, r in parts:
                V += STANDARD_GRAVITY * m * (fr[frame][:, 2, 3] + fr[frame][:, 2, :3] @ r)
        return V

    q = random_q(robot, 40, 9)
    got = joint_deflections(model.structure, q, physical)
    h = 1e-5

    def dV(j):
        dq = np.zeros(6)
        dq[j] = h
        return (potential(q + dq) - potential(q - dq)) / (2 * h)

    for link, expected_dV in (("2", dV(1) - dV(2)), ("2p", dV(2))):
        expected = -expected_dV / K[link]
        assert np.abs(expected).max() > 1e-4
        np.testing.assert_allclose(got[link], expected, atol=1e-8 * np.abs(expected).max())


def test_a_seven_joint_arm_from_a_description():
    """A 7-axis arm (KUKA LBR iiwa-like DH, no loop, written inline): q1..q7 without a
    `joints` list, the derived serial list of 4 + 7 x 4 + 2 = 34 names is complete and
    minimal, and a noise-free fit recovers held-out poses. Catches a hard-coded 6 joints."""
    from calib.fit.identifiability import check_complete_minimal

    robot = seven_joint_arm()
    assert robot.joints == tuple(f"q{i}" for i in range(1, 8))
    m = make_model("serial+compliance", robot)
    geometric = [n for n in m.parameters if not n.startswith("G")]
    assert len(geometric) == 34
    q = random_q(robot, 60, 1)
    c = check_complete_minimal(make_model("serial", robot).structure, tuple(geometric), q)
    assert c.minimal and c.complete, c.raising
    rng = np.random.default_rng(3)
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in m.structure.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    true = evaluate(m.structure, q, errors, base_T=base_T, tool_T=tool_T).poses
    cal = identify(m, q[:45], true[:45, :3, 3], true[:45, :3, :3], robust=False)
    err = np.linalg.norm(cal.predict(q[45:])[:, :3, 3] - true[45:, :3, 3], axis=1)
    assert err.max() < 1e-7

"""Robots of other makers written from the README alone, in their controllers' joint values:
the FANUC LR Mate 200iD (J3 to the horizontal: the J2/J3 interaction as a joint-map coupling)
and the KUKA KR 6 R900 sixx (A1 and wrist signs, A2/A3 zeros 90 deg from the chain's).

The oracle is each ROS-Industrial URDF's joint origins and axes, copied by hand, chained by a
forward model written here (Rodrigues rotations about the signed URDF axes), with the
controller-to-URDF joint mapping of the ROS-I drivers: fanuc_driver's linkage_transform (URDF
joint_3 = J3 + J23_factor * J2, J23_factor = 1 for the LR Mate 200iD) and kuka_rsi_hw_interface
(URDF joints = A1..A6 in radians)."""

from __future__ import annotations

import json
import math
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest

from calib.fit.models import make_model
from calib.robot.description import load_robot, robot_from_dict
from tests.conftest import h4_in_process

ROBOTS = Path(__file__).resolve().parents[1] / "calib" / "robots"

# ros-industrial/fanuc fanuc_lrmate200id_support/urdf/lrmate200id_macro.xacro: joint origin
# xyz (rpy = 0) in the parent link, joint axis
URDF_LRMATE200ID = (
    ((0.0, 0.0, 0.330), (0, 0, 1)),
    ((0.050, 0.0, 0.0), (0, 1, 0)),
    ((0.0, 0.0, 0.330), (0, -1, 0)),
    ((0.0, 0.0, 0.035), (-1, 0, 0)),
    ((0.335, 0.0, 0.0), (0, -1, 0)),
    ((0.080, 0.0, 0.0), (-1, 0, 0)),
)

# ros-industrial/kuka_experimental kuka_kr6_support/urdf/kr6r900sixx_macro.xacro, likewise
URDF_KR6R900SIXX = (
    ((0.0, 0.0, 0.400), (0, 0, -1)),
    ((0.025, 0.0, 0.0), (0, 1, 0)),
    ((0.455, 0.0, 0.0), (0, 1, 0)),
    ((0.0, 0.0, 0.035), (-1, 0, 0)),
    ((0.420, 0.0, 0.0), (0, 1, 0)),
    ((0.080, 0.0, 0.0), (-1, 0, 0)),
)


def fanuc_to_urdf(q: np.ndarray) -> np.ndarray:
    """fanuc_driver's linkage_transform with J23_factor = 1: URDF joint_3 = J3 + J2."""
    u = np.array(q, float)
    u[..., 2] += u[..., 1]
    return u


def kuka_to_urdf(q: np.ndarray) -> np.ndarray:
    """kuka_rsi_hw_interface: the URDF's joints are the axis values (DEG2RAD only)."""
    return np.array(q, float)


CASES = {
    "fanuc_lrmate200id": (URDF_LRMATE200ID, fanuc_to_urdf),
    "kuka_kr6r900sixx": (URDF_KR6R900SIXX, kuka_to_urdf),
}


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by `angle` about the unit vector `axis`."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def urdf_frames(table, q_urdf: np.ndarray) -> list[np.ndarray]:
    """Each URDF link frame 1..6 (after its joint's rotation) at URDF joints q_urdf (6,)."""
    T = np.eye(4)
    out = []
    for (xyz, axis), qi in zip(table, q_urdf):
        J = np.eye(4)
        J[:3, 3] = xyz
        R = np.eye(4)
        R[:3, :3] = _axis_rotation(np.array(axis, float), float(qi))
        T = T @ J @ R
        out.append(T)
    return out


def fk_misfit(robot, table, to_urdf, q: np.ndarray) -> float:
    """Largest distance [m] between the description's frames (fed controller joints q) and the
    URDF's (fed to_urdf(q)): the joint origins of axes 2..5 (DH frames 1..4), the flange (DH
    frame 6 = URDF link 6), each DH z axis against the URDF joint's axis up to its sign (a
    length scale of 1 m), and the flange's orientation up to one constant rotation."""
    model = make_model("serial", robot, base=False, tool=False)
    ev = model.evaluate(q, np.zeros(len(model.parameters)))
    worst = 0.0
    C = None
    for i in range(q.shape[0]):
        U = urdf_frames(table, to_urdf(q[i]))
        for dh, k in (("1", 1), ("2", 2), ("3", 3), ("4", 4), ("6", 5)):
            worst = max(worst, float(np.abs(ev.frames[dh][i, :3, 3] - U[k][:3, 3]).max()))
        for k in range(6):
            z_dh = ev.frames[str(k)][i, :3, 2] if k else np.array([0.0, 0.0, 1.0])
            axis = U[k][:3, :3] @ np.array(table[k][1], float)
            worst = max(worst, 1.0 - abs(float(z_dh @ axis)))
        D = U[5][:3, :3].T @ ev.frames["6"][i, :3, :3]
        C = D if C is None else C
        worst = max(worst, float(np.abs(D - C).max()))
    return worst


def _random_q(robot, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, size=(n, 6))


@pytest.mark.parametrize("name", sorted(CASES))
def test_description_in_controller_joints_equals_the_urdf(name):
    """At 40 random controller joint values the description's joint origins, axes and flange
    equal the ROS-I URDF chain's (fed the drivers' mapping) to 1e-9 m. Catches a wrong sign of
    any axis, a wrong zero (KUKA's A2 = -90 vertical, A3's 90 deg), a missing or wrong-signed
    J2/J3 coupling, a wrong or swapped length."""
    table, to_urdf = CASES[name]
    robot = load_robot(name)
    assert fk_misfit(robot, table, to_urdf, _random_q(robot, 40, 1)) < 1e-9


def _variant(name: str, joint_map: dict) -> object:
    data = tomllib.loads((ROBOTS / f"{name}.toml").read_text())
    data["joint_map"] = joint_map
    return robot_from_dict(data, f"{name}-variant.toml")


@pytest.mark.parametrize(
    "joint_map",
    [
        # no coupling: J3 read as the forearm's angle to the upper arm
        {"q3": {"sign": -1}, "q4": {"sign": -1}, "q5": {"sign": -1}, "q6": {"sign": -1}},
        # the coupling the README's example line shows, with J3's own sign not flipped
        {"q3": {"coupling": {"q2": -1.0}}, "q4": {"sign": -1}, "q5": {"sign": -1},
         "q6": {"sign": -1}},
        # the coupling with the wrong sign
        {"q3": {"sign": -1, "coupling": {"q2": 1.0}}, "q4": {"sign": -1}, "q5": {"sign": -1},
         "q6": {"sign": -1}},
    ],
)  # fmt: skip
def test_the_fanuc_coupling_matters(joint_map):
    """The LR Mate 200iD without its J2/J3 coupling, or with it wrong, misses the URDF by
    centimetres: the FK test above can fail on exactly the mistake a user makes."""
    table, to_urdf = CASES["fanuc_lrmate200id"]
    robot = _variant("fanuc_lrmate200id", joint_map)
    assert fk_misfit(robot, table, to_urdf, _random_q(robot, 40, 1)) > 0.01


def test_the_kuka_zeros_and_signs_matter():
    """The KR 6 R900 sixx with an identity joint map (KUKA's values taken as the chain's
    angles) misses the URDF: the offsets and signs are not decoration."""
    table, to_urdf = CASES["kuka_kr6r900sixx"]
    robot = _variant("kuka_kr6r900sixx", {})
    assert fk_misfit(robot, table, to_urdf, _random_q(robot, 40, 1)) > 0.01


def _flange(robot, q_deg) -> np.ndarray:
    model = make_model("serial", robot, base=False, tool=False)
    return model.evaluate(np.radians([q_deg]), np.zeros(len(model.parameters))).poses[0]


def test_fanuc_convention_by_hand():
    """FANUC's J2/J3 interaction without the URDF: at zero the flange is 50 + 335 + 80 mm ahead
    of axis 1 and 330 + 330 + 35 mm up; turning J2 alone moves the flange but does not turn it
    (the forearm keeps its angle to the horizontal); +J3 raises the flange; at J3 = J2 = 30 the
    forearm is 30 deg above the horizontal whatever J2. Catches a coupling to the wrong joint
    and a sign shared by the URDF copy and the description."""
    robot = load_robot("fanuc_lrmate200id")
    P0 = _flange(robot, [0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(P0[:3, 3], [0.465, 0.0, 0.695], atol=1e-12)
    np.testing.assert_allclose(P0[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)  # flange normal forward
    P2 = _flange(robot, [0, 25, 0, 0, 0, 0])
    np.testing.assert_allclose(P2[:3, :3], P0[:3, :3], atol=1e-12)  # J2 alone: no rotation
    assert P2[0, 3] > P0[0, 3]  # +J2 tilts the upper arm forward
    assert _flange(robot, [0, 0, 10, 0, 0, 0])[2, 3] > P0[2, 3]  # +J3 raises the forearm
    for j2 in (-40.0, 0.0, 60.0):
        normal = _flange(robot, [0, j2, 30, 0, 0, 0])[:3, 2]
        np.testing.assert_allclose(normal, [math.cos(math.radians(30)), 0, 0.5], atol=1e-12)


def test_kuka_convention_by_hand():
    """KUKA's convention without the URDF: at all-zero axes the arm is stretched out
    horizontally (flange 25 + 455 + 420 + 80 mm ahead, 400 + 35 mm up); at KUKA's home (0, -90,
    90, 0, 90, 0) the upper arm is vertical and the flange points down, 80 mm below the wrist
    centre (x 25 + 420, z 400 + 455 + 35); +A1 turns clockwise seen from above. Catches a sign
    or a zero the URDF copy and the description could share."""
    robot = load_robot("kuka_kr6r900sixx")
    P0 = _flange(robot, [0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(P0[:3, 3], [0.98, 0.0, 0.435], atol=1e-12)
    home = _flange(robot, np.degrees(robot.home))
    np.testing.assert_allclose(home[:3, 3], [0.445, 0.0, 0.81], atol=1e-12)
    np.testing.assert_allclose(home[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    assert _flange(robot, [10, 0, 0, 0, 0, 0])[1, 3] < 0  # clockwise from above: toward -y
    assert _flange(robot, [0, 10, 0, 0, 0, 0])[2, 3] < P0[2, 3]  # +A2 tilts the arm down


def _h4(*args: str) -> subprocess.CompletedProcess[str]:
    return h4_in_process(*args)  # the command, not the process: no start-up


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_testbed_dataset_in_controller_joints_calibrates(tmp_path, name):
    """A user's description given as a FILE: `h4 simulate --robot FILE` (no gravity, no noise)
    writes the controller's joints, and `h4 calibrate --robot FILE --model serial` on it
    predicts the held-out validation rows to 1e-4 mm. Catches a testbed or a fit that reads
    the controller's values as chain angles (the residual would be centimetres)."""
    robot_file = tmp_path / f"my_{name}.toml"
    robot_file.write_text((ROBOTS / f"{name}.toml").read_text().replace(
        f'name = "{name}"', f'name = "my_{name}"'))  # fmt: skip
    data = tmp_path / "DATA.csv"
    r = _h4("simulate", "--robot", str(robot_file), "--out", str(data), "--poses", "90",
            "--no-gravity", "--noise-mm", "0", "--noise-deg", "0", "--seed", "3")  # fmt: skip
    assert r.returncode == 0, r.stderr
    header = data.read_text().splitlines()[0].split(",")
    assert header[2:8] == [f"q{i}_deg" for i in range(1, 7)]
    out = tmp_path / "PARAMS.json"
    r = _h4("calibrate", str(data), "--robot", str(robot_file), "--model", "serial",
            "--out", str(out), "--no-robust")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["robot"] == f"my_{name}"
    r = _h4("evaluate", str(out), str(data), "--split", "validation", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["n"] >= 20 and res["position_mm"]["max"] < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "edit", "joint", "entry"),
    [
        # the J2/J3 interaction forgotten: J3 read as the forearm's angle to the upper arm
        ("fanuc_lrmate200id",
         ("q3 = { sign = -1, coupling = { q2 = -1.0 } }", "q3 = { sign = -1 }"),
         "q3", "q3 = { sign = -1, coupling = { q2 = -1 } }"),
        # the README's example coupling taken as it stands
        ("fanuc_lrmate200id", ("q3 = { sign = -1, coupling", "q3 = { sign = 1, coupling"),
         "q3", "q3 = { sign = -1, coupling = { q2 = -1 } }"),
        # KUKA's A2 zero put on the wrong side of the vertical
        ("kuka_kr6r900sixx", ("q2 = { offset_deg = 90.0 }", "q2 = { offset_deg = -90.0 }"),
         "q2", "q2 = { sign = 1, offset_deg = 90 }"),
        # KUKA's clockwise A1 taken as counter-clockwise
        ("kuka_kr6r900sixx", ("q1 = { sign = -1 }", "q1 = { sign = 1 }"),
         "q1", "q1 = { sign = -1 }"),
    ],
)  # fmt: skip
def test_a_wrong_joint_map_is_named_before_the_fit(tmp_path, name, edit, joint, entry):
    """Data of the shipped robot calibrated with a description whose joint map has one
    plausible mistake: `h4 calibrate` refuses with one line naming the dataset, the joint and
    the [joint_map] entry that fits (the shipped one), and writes nothing, instead of a
    non-converged, implausible fit. Catches a check that suggests the wrong entry (the
    suggestion must compose the change with the description's own sign and coupling)."""
    data = tmp_path / "DATA.csv"
    r = _h4("simulate", "--robot", name, "--out", str(data), "--poses", "60", "--seed", "4")
    assert r.returncode == 0, r.stderr
    text = (ROBOTS / f"{name}.toml").read_text()
    assert edit[0] in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(edit[0], edit[1]))
    out = tmp_path / "PARAMS.json"
    r = _h4("calibrate", str(data), "--robot", str(bad), "--model", "serial", "--out", str(out))
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and str(data) in line and str(bad) in line
    assert f"[joint_map] {entry}" in line, line
    assert not out.exists()
    # the suggested entry, written into the file, is the shipped map: the robot calibrates
    fixed = tmp_path / "fixed.toml"
    key, value = entry.split(" = ", 1)
    lines = [f"{key} = {value}" if ln.startswith(f"{key} = {{") else ln
             for ln in bad.read_text().splitlines()]  # fmt: skip
    fixed.write_text("\n".join(lines) + "\n")
    r = _h4("calibrate", str(data), "--robot", str(fixed), "--model", "serial", "--out", str(out))
    assert r.returncode == 0, r.stderr


def test_the_convention_check_suggests_from_the_descriptions_own_map():
    """calib.fit.plausibility.check_joint_convention on positions alone: the error carries the
    joint, the change and both misfits as data; a correct description passes with its misfit
    (the simulated robot's realistic errors: below a millimetre or so)."""
    from calib.errors import JointConventionError
    from calib.fit.plausibility import check_joint_convention
    from tests.conftest import tracker_frame

    good = load_robot("fanuc_lrmate200id")
    q = _random_q(good, 40, 9)
    truth = make_model("serial", good)
    rng = np.random.default_rng(5)
    x = rng.uniform(-5e-4, 5e-4, len(truth.parameters))
    P = (tracker_frame(rng) @ truth.evaluate(q, x).poses)[:, :3, 3]
    flange = make_model("serial", good).evaluate(q, np.zeros(len(truth.parameters))).poses
    assert check_joint_convention(truth, q, flange, P) < 5e-3
    bad = _variant("fanuc_lrmate200id", {"q3": {"sign": -1}, "q4": {"sign": -1},
                                         "q5": {"sign": -1}, "q6": {"sign": -1}})  # fmt: skip
    m = make_model("serial", bad)
    with pytest.raises(JointConventionError) as exc:
        check_joint_convention(m, q, m.evaluate(q, np.zeros(len(m.parameters))).poses, P, "D")
    assert exc.value.joint == "q3" and exc.value.change == "q3 + q2"
    assert exc.value.misfit_mm[0] > 10 * exc.value.misfit_mm[1]


def test_controller_joint_names_on_a_plain_chain_need_no_variables():
    """`[robot] joints = ["J1", .., "J6"]` on a plain chain whose links name no `variable`:
    the names drive the actuated links in chain order (dataset columns J1_deg..), as q1..q6 do
    without the list; a wrong count is one line naming [robot] joints. Catches the old
    refusal "an actuated link needs a variable" for a description the README's example
    invites."""
    from calib.errors import DescriptionError

    data = tomllib.loads((ROBOTS / "fanuc_lrmate200id.toml").read_text())
    names = [f"J{i}" for i in range(1, 7)]
    data["robot"]["joints"] = names
    data["limits"] = {f"J{k[1]}": v for k, v in data["limits"].items()}
    data["joint_map"] = {"J3": {"sign": -1, "coupling": {"J2": -1.0}}, "J4": {"sign": -1},
                         "J5": {"sign": -1}, "J6": {"sign": -1}}  # fmt: skip
    named = robot_from_dict(data, "named.toml")
    assert named.joint_columns == tuple(f"J{i}_deg" for i in range(1, 7))
    assert [lk.variable for lk in named.links] == names
    table, to_urdf = CASES["fanuc_lrmate200id"]
    assert fk_misfit(named, table, to_urdf, _random_q(named, 20, 2)) < 1e-9
    data["robot"]["joints"] = names[:5]
    with pytest.raises(DescriptionError, match=r"named.toml: \[robot\] joints: 5 joints for 6"):
        robot_from_dict(data, "named.toml")


@pytest.mark.slow
def test_identifiability_of_candidate_joints_alone(tmp_path):
    """`h4 identifiability CANDIDATES.csv` on a file with the robot's joint columns only (as
    README step 3 and `h4 select` take it) analyses full poses at those configurations: the
    same rank and condition numbers as the same configurations measured with orientation.
    Catches a joints-only path that drops the orientation rows or reads other columns."""
    data = tmp_path / "DATA.csv"
    r = _h4("simulate", "--robot", "kuka_kr6r900sixx", "--out", str(data), "--poses", "40",
            "--validation-fraction", "0", "--seed", "5")  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = [ln.split(",") for ln in data.read_text().splitlines()]
    cols = [rows[0].index(f"q{i}_deg") for i in range(1, 7)]
    candidates = tmp_path / "CANDIDATES.csv"
    candidates.write_text("\n".join(",".join(r[c] for c in cols) for r in rows) + "\n")
    args = ("--robot", "kuka_kr6r900sixx", "--model", "serial", "--json")
    a = _h4("identifiability", str(candidates), *args)
    b = _h4("identifiability", str(data), *args)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    assert ja["rank"] == 30 and ja["poses"] == 40
    # the measured file is analysed at the base and tool registered from its measurements (the
    # probe's offset), the candidates at the flange: the candidates' numbers are the library's
    # for full poses at the flange, at those configurations
    from calib.data.dataset import read_dataset
    from calib.fit.identifiability import analyse

    robot = load_robot("kuka_kr6r900sixx")
    q = read_dataset(data, robot.joint_columns).q
    lib = analyse(make_model("serial", robot), q, has_orientation=np.ones(len(q), dtype=bool))
    assert ja["condition_scaled"] == pytest.approx(lib.condition, rel=1e-9)
    assert ja["condition_unscaled"] == pytest.approx(lib.condition_unscaled, rel=1e-9)
    assert ja["O1"] == pytest.approx(lib.O1, rel=1e-9)
    assert ja == {**jb, "condition_scaled": ja["condition_scaled"],
                  "condition_unscaled": ja["condition_unscaled"], "O1": ja["O1"],
                  "poorly_determined": ja["poorly_determined"],
                  "expected_std": ja["expected_std"]}  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda t: t["link_kg"].update({"7": 0.1}), "[testbed] link_kg.7: no such link"),
        (lambda t: t["link_kg"].pop("6"), "[testbed] link_kg: missing link '6'"),
        (lambda t: t["spring_stiffness"].update({"4": 1e4}),
         "[testbed] spring_stiffness.4: no such link (joints that carry the weight: 2, 3)"),
        (lambda t: t["link_kg"].update({"2": -4.0}), "[testbed] link_kg.2: must be a number"),
    ],
)  # fmt: skip
def test_testbed_table_names_are_checked(edit, expect):
    """A [testbed] table with a misspelt link, a link left out, a spring on a joint the twin has
    no spring on, or a negative mass is one line naming the file and the key. Before, each was
    silently replaced by a default (1 kg, the Smart H4's 1.5e6 Nm/rad) or ignored."""
    from testbed.model import physics_for
    from testbed.parameters import TestbedError

    data = tomllib.loads((ROBOTS / "fanuc_lrmate200id.toml").read_text())
    edit(data["testbed"])
    robot = robot_from_dict(data, "mine.toml")
    with pytest.raises(TestbedError) as exc:
        physics_for(robot)
    assert str(exc.value).startswith("mine.toml: ") and expect in str(exc.value)
    assert "\n" not in str(exc.value)

"""`h4 describe`: a description derived from a URDF, and `h4 describe --check`.

Oracle: the URDF files in tests/data/ (the ROS-Industrial joint origins, axes and limits that
tests/test_robots.py and tests/test_robots_user.py copy by hand, plus ROS-I's tool0) chained
here by a forward model of the test's own (Rodrigues rotations about the signed URDF axes,
URDF rpy as Rz Ry Rx), against calib's forward kinematics of the generated description."""

from __future__ import annotations

import json
import math
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from calib.cli import main
from calib.fit.models import make_model
from calib.robot.description import load_robot
from tests.conftest import h4_in_process

DATA = Path(__file__).resolve().parent / "data"
ROBOTS = Path(__file__).resolve().parents[1] / "calib" / "robots"
URDFS = ["abb_irb120", "fanuc_lrmate200id", "kuka_kr6r900sixx"]


def _rot(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _oracle_chain(path: Path):
    """(origin 4x4, axis or None, limits or None) of each joint from the root to the only
    leaf, in order (a continuous joint: +-pi)."""
    root = ET.parse(path).getroot()
    by_parent = {j.find("parent").get("link"): j for j in root.findall("joint")}
    link = "base_link"
    out = []
    while link in by_parent:
        j = by_parent[link]
        T = np.eye(4)
        o = j.find("origin")
        T[:3, 3] = [float(v) for v in o.get("xyz").split()]
        r, p, y = (float(v) for v in o.get("rpy").split())
        T[:3, :3] = _rot([0, 0, 1], y) @ _rot([0, 1, 0], p) @ _rot([1, 0, 0], r)
        ax = j.find("axis")
        moving = j.get("type") in ("revolute", "continuous")
        axis = [float(v) for v in ax.get("xyz").split()] if moving else None
        lim = j.find("limit")
        limits = (float(lim.get("lower")), float(lim.get("upper"))) if lim is not None else None
        if moving and limits is None:
            limits = (-math.pi, math.pi)
        out.append((T, axis, limits))
        link = j.find("child").get("link")
    return out


def _oracle_tip(chain, q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    k = 0
    for origin, axis, _ in chain:
        T = T @ origin
        if axis is not None:
            R = np.eye(4)
            R[:3, :3] = _rot(axis, float(q[k]))
            T = T @ R
            k += 1
    return T


def _describe(tmp_path: Path, urdf: Path, name: str = "my_robot", *extra: str) -> Path:
    out = tmp_path / f"{name}.toml"
    assert main(["describe", str(urdf), "--out", str(out), "--name", name, *extra], plugins=[]) == 0
    return out


def _misfit(robot, chain, n: int, seed: int = 1) -> tuple[float, float]:
    lo = np.array([lim[0] for _, axis, lim in chain if axis is not None])
    hi = np.array([lim[1] for _, axis, lim in chain if axis is not None])
    q = np.random.default_rng(seed).uniform(lo, hi, size=(n, len(lo)))
    model = make_model("serial", robot, base=False, tool=False)
    ev = model.evaluate(q, np.zeros(len(model.parameters)))
    flange = ev.frames[robot.chain[-1]]
    pos = rot = 0.0
    for i in range(n):
        U = _oracle_tip(chain, q[i])
        pos = max(pos, float(np.abs(flange[i, :3, 3] - U[:3, 3]).max()))
        rot = max(rot, float(np.abs(flange[i, :3, :3] - U[:3, :3]).max()))
    return pos, rot


@pytest.mark.parametrize("name", URDFS)
def test_described_urdf_equals_its_chain(tmp_path, name):
    """The description `h4 describe` writes for each ROS-I URDF puts the flange (tool0) where
    the test's own URDF chain does, position and orientation, at 200 random joints within
    the limits, to 1e-9 m / 1e-9; its limits are the URDF's in degrees. Catches a wrong common
    normal (sign of a, d, alpha or theta), an axis taken unsigned (KUKA's -z axis 1, FANUC's
    -y joint 3), a tip transform dropped, degrees written as radians."""
    urdf = DATA / f"{name}.urdf"
    robot = load_robot(_describe(tmp_path, urdf))
    chain = _oracle_chain(urdf)
    pos, rot = _misfit(robot, chain, 200)
    assert pos < 1e-9 and rot < 1e-9
    expect = [lim for _, axis, lim in chain if axis is not None]
    np.testing.assert_allclose(robot.limits, expect, atol=1e-12)


def _parallel_urdf(tmp_path: Path, tilt: float) -> Path:
    """The IRB 120 with joint 3's axis tilted by `tilt` [rad] about x (2 and 3 stay nearly
    parallel) and an offset of joint 3 sideways."""
    text = (DATA / "abb_irb120.urdf").read_text()
    text = text.replace(
        '<origin xyz="0 0 0.27" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>',
        f'<origin xyz="0.01 0.02 0.27" rpy="0 0 0"/>\n    <axis xyz="0 {math.cos(tilt)!r} '
        f'{math.sin(tilt)!r}"/>',
    )
    assert "0.01 0.02 0.27" in text
    path = tmp_path / "tilted.urdf"
    path.write_text(text)
    return path


@pytest.mark.parametrize("tilt", [0.0, 0.004])
def test_parallel_axes_get_hayati_beta(tmp_path, tilt):
    """Joints 2 and 3 parallel (tilt 0) or 0.23 deg apart: link 2 is a Hayati link (d = 0, the
    tilt in alpha and beta) and the description stays exact. Catches the DH construction used on
    (nearly) parallel axes (d of metres, or no exact fit) and beta written with a wrong sign."""
    urdf = _parallel_urdf(tmp_path, tilt)
    robot = load_robot(_describe(tmp_path, urdf))
    link2 = robot.link("2")
    assert link2.d == 0.0
    # the angle between axes 2 and 3, carried by alpha and beta together
    assert math.acos(math.cos(link2.alpha) * math.cos(link2.beta)) == pytest.approx(tilt, abs=1e-9)
    assert (link2.beta != 0.0) == (tilt != 0.0)
    pos, rot = _misfit(robot, _oracle_chain(urdf), 200)
    assert pos < 1e-9 and rot < 1e-9


def test_check_passes_its_own_and_names_a_wrong_joint(tmp_path, capsys):
    """`h4 describe --check` exits 0 on the generated description and 2 on one with joint 4's
    twist edited, naming URDF joint_5 (the first whose axis then disagrees) on stderr. Catches
    a check that compares nothing, or names the wrong joint."""
    urdf = DATA / "fanuc_lrmate200id.urdf"
    toml = _describe(tmp_path, urdf)
    assert main(["describe", "--check", str(toml), str(urdf)], plugins=[]) == 0
    assert "mm" in capsys.readouterr().out
    text = toml.read_text()
    block = text.index('name = "4"')
    i = text.index("alpha_deg = ", block)
    j = text.index("\n", i)
    bad = tmp_path / "bad.toml"
    bad.write_text(text[:i] + "alpha_deg = 89.0" + text[j:])
    assert main(["describe", "--check", str(bad), str(urdf)], plugins=[]) == 2
    err = capsys.readouterr().err
    assert "joint_5" in err and len(err.strip().splitlines()) == 1


def _edit(tmp_path: Path, old: str, new: str) -> Path:
    text = (DATA / "kuka_kr6r900sixx.urdf").read_text()
    assert old in text
    path = tmp_path / "edited.urdf"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ('name="joint_3" type="revolute"', 'name="joint_3" type="prismatic"', "joint 'joint_3'"),
        ('<axis xyz="0 1 0"/>', "", "joint 'joint_2' has no <axis>"),
        ('  <joint name="joint_6-tool0"',
         '  <joint name="side" type="fixed"><parent link="link_3"/><child link="tool0"/>'
         '</joint>\n  <joint name="joint_6-tool0"', "link 'tool0' is the child of joints"),
        ('  <joint name="joint_6-tool0"',
         '  <link name="camera"/><joint name="cam" type="fixed"><parent link="link_3"/>'
         '<child link="camera"/></joint>\n  <joint name="joint_6-tool0"', "give --tip"),
        ('<origin xyz="0.025 0 0"', '<origin xyz="0.025 zero 0"', "joint 'joint_2' <origin xyz>"),
        ("</robot>", "", "not valid XML"),
    ],
)  # fmt: skip
def test_bad_urdf_is_one_line_and_writes_nothing(tmp_path, capsys, old, new, expect):
    """A prismatic joint, a joint without an axis, a loop, a branch without --tip, a bad
    number, broken XML: exit 2, one line naming the file and the element, no output file.
    Catches a traceback, a silently chosen branch, a description of a different chain."""
    urdf = _edit(tmp_path, old, new)
    out = tmp_path / "robot.toml"
    assert main(["describe", str(urdf), "--out", str(out)], plugins=[]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(urdf) in err and expect in err, err
    assert not out.exists()


def test_branch_with_tip_is_described(tmp_path):
    """With --tip the branch is chosen and the description is exact to tool0. Catches --tip
    ignored (the camera branch has 3 joints: refused)."""
    urdf = _edit(tmp_path, '  <joint name="joint_6-tool0"',
                 '  <link name="camera"/><joint name="cam" type="fixed"><parent link="link_3"/>'
                 '<child link="camera"/></joint>\n  <joint name="joint_6-tool0"')  # fmt: skip
    robot = load_robot(_describe(tmp_path, urdf, "my_robot", "--tip", "tool0"))
    pos, rot = _misfit(robot, _oracle_chain(DATA / "kuka_kr6r900sixx.urdf"), 50)
    assert pos < 1e-9 and rot < 1e-9


def _h4(*args: str) -> subprocess.CompletedProcess[str]:
    return h4_in_process(*args)  # the command, not the process: no start-up


@pytest.mark.slow
def test_described_robot_simulates_and_calibrates(tmp_path):
    """The description derived from the KUKA URDF (a fixed base link: axis 1 is -z) drives
    `h4 simulate --no-gravity` and `h4 calibrate --model serial`, which predicts held-out rows
    to 1e-4 mm. Catches a generated file the testbed or the derived parameter lists cannot
    use (the fixed links, the empty joint map)."""
    robot_file = _describe(tmp_path, DATA / "kuka_kr6r900sixx.urdf", "urdf_kuka")
    data = tmp_path / "DATA.csv"
    r = _h4("simulate", "--robot", str(robot_file), "--out", str(data), "--poses", "90",
            "--no-gravity", "--noise-mm", "0", "--noise-deg", "0", "--seed", "3")  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = tmp_path / "PARAMS.json"
    r = _h4("calibrate", str(data), "--robot", str(robot_file), "--model", "serial",
            "--out", str(out), "--no-robust")  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = _h4("evaluate", str(out), str(data), "--split", "validation", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["n"] >= 20 and res["position_mm"]["max"] < 1e-4


@pytest.mark.parametrize(
    ("name", "urdf_joints", "status"),
    [
        ("fanuc_lrmate200id", "q1, q2, q3 + q2, q4, q5, q6", "turn"),  # fanuc_driver's J23
        ("fanuc_lrmate200id", "q1, q2, q3, q4, q5, q6", "joint_4"),  # the J2/J3 coupling lost
        ("kuka_kr6r900sixx", "q1, q2, q3, q4, q5, q6", "turn"),  # kuka_rsi_hw_interface
        ("kuka_kr6r900sixx", "q1, q2 - 90, q3, q4, q5, q6", "joint_3"),  # A2's zero moved
    ],
)
def test_check_a_shipped_description_in_controller_joints(capsys, name, urdf_joints, status):
    """`--urdf-joints` feeds the URDF the ROS-I drivers' mapping of the controller's joints:
    the shipped FANUC and KUKA descriptions then agree with their URDFs on every joint axis and
    the flange position, and the only difference named (exit 0, a note) is their flange frame,
    turned by a constant 180 deg from ROS-I's tool0; a wrong mapping names the first joint
    after the error (exit 2).
    Catches a check that ignores the joint map, takes the axes' signs as errors where a joint
    map flips them, or names the joint of the error instead of the first one it moves."""
    args = ["describe", "--check", str(ROBOTS / f"{name}.toml"), str(DATA / f"{name}.urdf")]
    rc = main([*args, "--urdf-joints", urdf_joints], plugins=[])
    out, err = capsys.readouterr()
    if status == "turn":  # a flange-frame convention: said on stdout, exit 0
        assert rc == 0 and "flange position agree" in out and "constant 180 deg" in out, out
    else:
        assert rc == 2 and f"first joint whose axis disagrees: {status}" in err, err


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("q1, q2, q3", "3 expressions for 6 URDF joints"),
        ("q1, q2, q3 + q9, q4, q5, q6", "no joint 'q9'"),
        ("q1, q2, q3 * q2, q4, q5, q6", "item 3"),
    ],
)
def test_bad_urdf_joints_is_one_line(capsys, text, expect):
    """A wrong --urdf-joints expression: exit 2 and one line naming the item. Catches eval()
    of user text and a silently ignored term."""
    name = "kuka_kr6r900sixx"
    args = ["describe", "--check", str(ROBOTS / f"{name}.toml"), str(DATA / f"{name}.urdf")]
    assert main([*args, "--urdf-joints", text], plugins=[]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err, err


SEVEN = [  # (xyz, rpy, axis) of a made-up 7-joint arm with turned joint frames and odd axes
    ((0.0, 0.0, 0.15), (0.0, 0.0, 0.3), (0, 0, 1)),
    ((0.0, 0.02, 0.2), (math.pi / 2, 0.0, math.pi), (0, 0, 1)),
    ((0.0, -0.3, 0.01), (-math.pi / 2, 0.1, 0.0), (0, 0.0, 2.0)),
    ((0.05, 0.0, 0.25), (math.pi / 2, 0.0, 0.0), (0, 1, 1)),
    ((0.0, 0.2, 0.0), (-math.pi / 2, math.pi, 0.2), (1, 0, 0)),
    ((0.0, 0.0, 0.2), (0.3, -0.4, 0.5), (0, -1, 0)),
    ((0.0, 0.08, 0.0), (-math.pi / 2, math.pi, 0.0), (0, 0, 1)),
]


def test_seven_joints_with_turned_frames(tmp_path):
    """A 7-joint chain whose joint origins carry rpy rotations and whose axes are not unit or
    along the link frames' axes (a continuous joint among them), plus a tool0 off the last
    axis: the description is exact at 200 random joints. Catches rpy composed in the wrong
    order, an axis not normalised, the tip's offset from the last axis dropped, and a
    continuous joint refused or given no limits."""
    lines = ['<robot name="seven">', '<link name="base_link"/>']
    lines += [f'<link name="l{i}"/>' for i in range(1, 8)] + ['<link name="tool0"/>']
    for i, (xyz, rpy, axis) in enumerate(SEVEN, 1):
        kind = "continuous" if i == 7 else "revolute"
        limit = "" if i == 7 else '<limit lower="-2.5" upper="2.5" effort="1" velocity="1"/>'
        parent = "base_link" if i == 1 else f"l{i - 1}"
        origin = f'xyz="{" ".join(map(repr, xyz))}" rpy="{" ".join(map(repr, rpy))}"'
        lines.append(
            f'<joint name="j{i}" type="{kind}"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin {origin}/><axis xyz="{" ".join(map(str, axis))}"/>{limit}</joint>'
        )
    lines.append(
        '<joint name="t" type="fixed"><parent link="l7"/><child link="tool0"/>'
        '<origin xyz="0.01 0.02 0.05" rpy="0.1 0.2 0.3"/></joint></robot>'
    )
    urdf = tmp_path / "seven.urdf"
    urdf.write_text("\n".join(lines))
    robot = load_robot(_describe(tmp_path, urdf))
    assert len(robot.joints) == 7
    np.testing.assert_allclose(robot.limits[6], (-math.pi, math.pi))
    pos, rot = _misfit(robot, _oracle_chain(urdf), 200)
    assert pos < 1e-9 and rot < 1e-9


def test_irb120_links_equal_the_hand_written_description(tmp_path):
    """The IRB 120 is described with the DH frames that abb_irb120.toml chose by hand (ABB's
    zeros coincide with the URDF's): links 1..6 have its d, a, alpha and beta, and its theta on
    links 1..5 (link 6's theta turns the flange onto ROS-I's tool0). Catches a construction that
    is exact but picks needlessly odd frames (a normal's sign flipped, d moved along an axis)."""
    derived = load_robot(_describe(tmp_path, DATA / "abb_irb120.urdf"))
    hand = load_robot("abb_irb120")
    for name in hand.chain:
        a, b = derived.link(name), hand.link(name)
        kinds = ("d", "a", "alpha", "beta") + (("theta",) if name != "6" else ())
        for kind in kinds:
            assert a.value(kind) == pytest.approx(b.value(kind), abs=1e-12), (name, kind)


def test_check_follows_the_joint_map_the_user_sets(tmp_path, capsys):
    """After the user gives the generated description a coupled joint map (chain angle 3 =
    q3 - q2), `--check` still passes (the chain angles are solved from the map), passes with
    the matching `--urdf-joints`, and fails with the identity one. Catches a check that feeds
    the controller's values as chain angles, or ignores the coupling."""
    urdf = DATA / "fanuc_lrmate200id.urdf"
    toml = _describe(tmp_path, urdf)
    toml.write_text(
        toml.read_text().replace(
            "[joint_map]\n", "[joint_map]\nq3 = { coupling = { q2 = -1.0 } }\n"
        )
    )
    assert load_robot(toml).map_of("q3").coupling == (("q2", -1.0),)
    args = ["describe", "--check", str(toml), str(urdf)]
    assert main(args, plugins=[]) == 0
    assert main([*args, "--urdf-joints", "q1, q2, q3 - q2, q4, q5, q6"], plugins=[]) == 0
    assert main([*args, "--urdf-joints", "q1, q2, q3, q4, q5, q6"], plugins=[]) == 2
    assert "first joint whose axis disagrees: joint_4" in capsys.readouterr().err

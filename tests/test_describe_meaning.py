"""`h4 describe` on cases the URDFs of tests/data do not have, and what `h4 describe --check`
reports, against a forward model of the URDF written in tests/test_describe.py and rotation
angles from scipy (not calib)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.cli import main
from calib.fit.models import make_model
from calib.robot.description import load_robot
from tests.test_describe import DATA, ROBOTS, _describe, _misfit, _oracle_chain, _oracle_tip


def _flipped_tip_urdf(tmp_path: Path, turn: float) -> Path:
    """The IRB 120's URDF with tool0's z against joint 6's axis (x of link_6) and tool0 turned
    by `turn` [rad] about it: the last derived link gets alpha = 180 deg, and the tip's turn
    folds into its theta with the sign of cos(alpha)."""
    c, s = math.cos(turn), math.sin(turn)
    R = np.array([[0.0, 0.0, -1.0], [c, s, 0.0], [s, -c, 0.0]])  # columns x, y, z = -x
    r, p, y = Rotation.from_matrix(R).as_euler("xyz")
    text = (DATA / "abb_irb120.urdf").read_text()
    old = '<origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>'
    assert text.count(old) == 1
    path = tmp_path / "flipped.urdf"
    rpy = " ".join(repr(float(v)) for v in (r, p, y))
    path.write_text(text.replace(old, f'<origin xyz="0 0 0" rpy="{rpy}"/>'))
    return path


def test_a_flipped_turned_tool_frame_is_described_exactly(tmp_path):
    """The tool frame z against the last joint's axis and turned 0.4 rad about it: the
    description reaches tool0 at random joints to 1e-12 (the URDF chained by the test's own
    forward model). Catches the tip's turn folded into the last theta without the sign of
    cos(alpha) (the description then misses the tip, or h4 describe fails)."""
    urdf = _flipped_tip_urdf(tmp_path, 0.4)
    out = _describe(tmp_path, urdf, "flipped")
    robot = load_robot(out)
    assert abs(abs(math.degrees(robot.link(robot.chain[-1]).alpha)) - 180.0) < 1e-9
    pos, rot = _misfit(robot, _oracle_chain(urdf), 30)
    assert pos < 1e-12 and rot < 1e-12


def _turned_irb120(tmp_path: Path, deg: float) -> Path:
    """The shipped IRB 120 description with its last link's theta turned by `deg`."""
    text = (ROBOTS / "abb_irb120.toml").read_text()
    head, sep, tail = text.partition('name = "6"')
    tail = tail.replace("theta_deg = 0.0", f"theta_deg = {deg}", 1)
    path = tmp_path / "turned.toml"
    path.write_text(head + sep + tail)
    return path


def test_check_reports_the_flange_turn_it_finds(tmp_path, capsys):
    """The IRB 120's description with its flange turned 25 deg more about its axis: `h4
    describe --check` agrees on every axis and the flange position and reports the constant
    turn between its flange and tool0, the angle scipy gives at random joints. Catches a wrong
    angle formula (the report's degrees) and a turn that is not constant called constant."""
    path = _turned_irb120(tmp_path, 25.0)
    robot = load_robot(path)
    model = make_model("serial", robot, base=False, tool=False)
    chain = _oracle_chain(DATA / "abb_irb120.urdf")
    q = np.random.default_rng(2).uniform(-1.0, 1.0, size=(10, 6))
    flange = model.evaluate(q, np.zeros(len(model.parameters))).frames[robot.chain[-1]]
    angles = [Rotation.from_matrix(F[:3, :3].T @ _oracle_tip(chain, qi)[:3, :3]).magnitude()
              for F, qi in zip(flange, q)]  # fmt: skip
    assert np.ptp(angles) < 1e-9  # a constant turn
    want = math.degrees(angles[0])
    assert 150.0 < want < 179.0
    rc = main(["describe", "--check", str(path), str(DATA / "abb_irb120.urdf")], plugins=[])
    out = capsys.readouterr().out
    assert rc == 0, out
    m = re.search(r"orientation ([0-9.]+) deg", out)
    assert m is not None and float(m.group(1)) == pytest.approx(want, abs=0.6), out
    n = re.search(r"turned by a constant ([0-9.]+) deg", out)
    assert n is not None and float(n.group(1)) == pytest.approx(want, abs=0.6), out


def test_check_refuses_a_flange_turn_that_varies(capsys):
    """The URDF's joint 6 fed the negated controller joint (`--urdf-joints ..., -q6`): every
    axis line and the flange position still agree, but the flange's turn against tool0 is
    2 q6, different at every pose: not a frame convention; exit 2. Catches a check that calls
    any turn constant."""
    args = ["describe", "--check", str(ROBOTS / "abb_irb120.toml"), str(DATA / "abb_irb120.urdf")]
    assert main([*args, "--urdf-joints", "q1, q2, q3, q4, q5, -q6"], plugins=[]) == 2
    out, err = capsys.readouterr()
    assert "constant" not in out and "flange frame differs" in err


def test_urdf_joints_constants_are_degrees(capsys):
    """`--urdf-joints "..., q5 - 90, ..."`: the constant is degrees. The IRB 120 against its
    URDF fed q5 - 90: the first joint whose axis disagrees is joint 6 (moved by 90 deg about
    joint 5); fed q5 - 360 (a whole turn), everything agrees again. Catches a constant taken
    in radians (360 rad is not a turn)."""
    args = ["describe", "--check", str(ROBOTS / "abb_irb120.toml"), str(DATA / "abb_irb120.urdf")]
    assert main([*args, "--urdf-joints", "q1, q2, q3, q4, q5 - 360, q6"], plugins=[]) == 0
    capsys.readouterr()
    assert main([*args, "--urdf-joints", "q1, q2, q3, q4, q5 - 90, q6"], plugins=[]) == 2
    err = capsys.readouterr().err
    assert "joint_6" in err, err


def test_check_solves_the_controller_joints_through_a_map_offset(tmp_path, capsys):
    """After the user gives the generated description a joint-map offset (chain angle 2 =
    q2 + 90 deg, a controller whose zero is elsewhere), `--check` still passes (the
    controller joints are solved from the map: q2 = u2 - 90 deg), passes with the matching
    `--urdf-joints "..., q2 + 90, ..."`, and fails with the identity one. Catches the offset
    added instead of subtracted when solving the map (the chain then sits 180 deg away)."""
    urdf = DATA / "fanuc_lrmate200id.urdf"
    toml = _describe(tmp_path, urdf)
    toml.write_text(
        toml.read_text().replace("[joint_map]\n", "[joint_map]\nq2 = { offset_deg = 90.0 }\n")
    )
    assert math.degrees(load_robot(toml).map_of("q2").offset) == pytest.approx(90.0)
    args = ["describe", "--check", str(toml), str(urdf)]
    assert main(args, plugins=[]) == 0
    assert main([*args, "--urdf-joints", "q1, q2 + 90, q3, q4, q5, q6"], plugins=[]) == 0
    assert main([*args, "--urdf-joints", "q1, q2, q3, q4, q5, q6"], plugins=[]) == 2
    assert "first joint whose axis disagrees: joint_3" in capsys.readouterr().err

"""Robot descriptions of trust round 3 (issue 24): a singular [joint_map] (#4), URDF cycles
(#6) and robot names that are not identifiers (#10) are refused when loaded, in one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.cli import main
from calib.data.dataset import write_dataset
from calib.errors import CalibError
from calib.robot.description import load_robot
from tests.conftest import in_child_process, in_process

ROBOTS = Path(__file__).resolve().parents[1] / "calib" / "robots"


def _with_joint_map(tmp_path: Path, lines: str) -> Path:
    """fanuc_lrmate200id.toml with its [joint_map] replaced by `lines`."""
    text = (ROBOTS / "fanuc_lrmate200id.toml").read_text()
    start = text.index("[joint_map]\n")
    end = text.index("\n\n", start)
    path = tmp_path / "robot.toml"
    path.write_text(text[:start] + "[joint_map]\n" + lines + text[end:])
    return path


SINGULAR = "q2 = {coupling = {q3 = 1.0}}\nq3 = {sign = -1, coupling = {q2 = -1.0}}"


def test_a_singular_joint_map_is_refused_on_load(tmp_path):
    """The issue's map: angle2 = q2 + q3 and angle3 = -q3 - q2 (by hand: rows [1, 1] and
    [-1, -1], determinant 0). Refused naming [joint_map] and both joints; the FANUC's own map
    (angle3 = -q3 - q2, angle2 = q2: determinant -1) and a strongly coupled but invertible one
    load. Catches no check, and a check that refuses any coupling."""
    with pytest.raises(CalibError, match=r"\[joint_map\]: singular: the controller joints q2, q3"):
        load_robot(_with_joint_map(tmp_path, SINGULAR))
    load_robot(ROBOTS / "fanuc_lrmate200id.toml")
    load_robot(
        _with_joint_map(tmp_path, "q2 = {coupling = {q3 = 0.9}}\nq3 = {coupling = {q2 = 1.0}}")
    )


def test_calibrate_refuses_a_singular_joint_map_in_one_line(tmp_path, capsys):
    """The issue's path: calibrate accepted it and compensate later said "out of reach"."""
    robot = _with_joint_map(tmp_path, SINGULAR)
    data = tmp_path / "D.csv"
    q = np.radians(np.tile([0.0, 10.0, -10.0, 0.0, 20.0, 0.0], (12, 1)))
    poses = np.tile(np.eye(4), (12, 1, 1))
    write_dataset(data, q, poses, {})
    code = main(["calibrate", str(data), "--model", "serial", "--robot", str(robot),
                 "--out", str(tmp_path / "P.json")])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "singular" in err[0] and str(robot) in err[0], err
    assert not (tmp_path / "P.json").exists()


def _urdf(links: list[str], joints: list[tuple[str, str, str]]) -> str:
    body = "".join(f'<link name="{lk}"/>' for lk in links)
    for name, parent, child in joints:
        body += (
            f'<joint name="{name}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>'
            '<limit lower="-1" upper="1" effort="0" velocity="1"/></joint>'
        )
    return f'<?xml version="1.0"?><robot name="r">{body}</robot>'


CHAIN = [("j1", "base", "l1"), ("j2", "l1", "l2")]
CYCLES = {
    # a joint from a link to itself, the walk down from it endless
    "self": (["x"], [("jx", "x", "x")], ["--base", "x"], "'jx' form a cycle"),
    # a ring of two beside the chain, the walk up from its link endless
    "ring of two": (["c", "d"], [("jc", "c", "d"), ("jd", "d", "c")], ["--tip", "c"],
                    "form a cycle"),
    # a ring of three, the walk down from its link endless
    "ring of three": (["e", "f", "g"], [("je", "e", "f"), ("jf", "f", "g"), ("jg", "g", "e")],
                      ["--base", "e"], "form a cycle"),
}  # fmt: skip


@pytest.mark.parametrize("shape", list(CYCLES))
def test_a_urdf_with_a_cycle_is_refused_not_walked_forever(tmp_path, shape):
    """Issue 24 #6: three shapes of cycle made `h4 describe` (and --check) loop forever. Each
    now: exit 2 within the timeout, one line naming the joints of the cycle, no output file.
    Run in a child process, so that the old endless walk fails the test instead of hanging
    it."""

    extra_links, extra_joints, flags, message = CYCLES[shape]
    urdf = tmp_path / "r.urdf"
    urdf.write_text(_urdf(["base", "l1", "l2", *extra_links], CHAIN + extra_joints))
    out = tmp_path / "r.toml"
    for args in (
        [str(urdf), "--out", str(out), *flags],
        ["--check", str(ROBOTS / "abb_irb120.toml"), str(urdf), *flags],
    ):
        res = in_child_process(main, ["h4", "describe", *args], timeout=60)
        err = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(err) == 1, res.stderr
        assert message in err[0] and str(urdf) in err[0], err
        assert not out.exists()


@pytest.mark.parametrize(
    "name", ["/abs/path", "../../x", "a/b", "", "x y", "<r>", "1abc", "a" * 65]
)
def test_a_robot_name_that_is_not_an_identifier_is_refused(tmp_path, name):
    """Issue 24 #10: `name = "/abs/path"` or `"../../x"` made `python -m testbed.model FILE`
    write outside mjcf/. Now load_robot refuses it naming [robot] name, and the command
    exits 2 in one line, writing nothing anywhere. Catches a name taken as a path."""
    from testbed.model_build import main as model_main  # what `python -m testbed.model` runs

    text = (
        (ROBOTS / "abb_irb120.toml").read_text().replace('name = "abb_irb120"', f"name = {name!r}")
    )
    path = tmp_path / "sub" / "robot.toml"
    path.parent.mkdir()
    path.write_text(text)
    with pytest.raises(CalibError, match=r"\[robot\] name: must be an identifier"):
        load_robot(path)
    before = sorted(tmp_path.rglob("*"))
    res = in_process(model_main, ["python -m testbed.model", str(path)], cwd=tmp_path / "sub")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "must be an identifier" in res.stderr
    assert sorted(tmp_path.rglob("*")) == before
    assert not Path("/abs").exists()


def test_identifier_names_load():
    """Every shipped robot's name, and a name with - and _, load."""
    for toml in ROBOTS.glob("*.toml"):
        load_robot(toml)
    from calib.robot.description_checks import robot_name

    assert robot_name("my-robot_2", "x.toml") == "my-robot_2"

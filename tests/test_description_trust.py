"""Robot descriptions of trust round 3 (issue 24): a singular [joint_map] (#4), URDF cycles
(#6) and robot names that are not identifiers (#10) are refused when loaded, in one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.cli import main
from calib.dataset import write_dataset
from calib.description import load_robot
from calib.errors import CalibError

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

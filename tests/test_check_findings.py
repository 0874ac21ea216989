"""`h4 check`'s facts and notes on a campaign written here whose truth is known: three SMRs at
each of 20 configurations of an IRB 120 (calib's serial model with errors, tests/conftest.py),
one configuration measured twice under another pose_id, one with the wrist (joint 5) within
2 deg of straight, one with joint 4 at 1 deg and one with joint 5 at 90 deg (neither near the
wrist singularity), and a description of a larger robot."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from calib.cli import main
from calib.robot.description import load_robot
from tests.conftest import kinematic_truth, random_q, write_csv

ROBOT = "abb_irb120"
ROBOTS = Path(__file__).resolve().parents[1] / "calib" / "robots"
SMRS = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.02, 0.06, 0.0]])
N = 20


def _campaign(
    path: Path, beyond: int | None = None, split: int | None = None
) -> tuple[Path, np.ndarray]:
    """The campaign of the module docstring; returns it and the joints of its configurations
    (row 2 + 3 k is the first row of configuration k; the repeat is the last, k = N).
    beyond: a configuration whose joint 1 is set 2 deg past its upper limit; split: a `split`
    column, configurations before this one `calibration`, the rest `validation`."""
    robot = load_robot(ROBOT)
    truth = kinematic_truth(robot, "serial", seed=2)
    q = random_q(robot, N, 4)
    i4, i5 = robot.joint_index("q4"), robot.joint_index("q5")
    q[:, i5] = np.radians(np.random.default_rng(5).uniform(25.0, 65.0, N))  # wrists bent
    q[3, i5] = math.radians(1.5)  # near the wrist singularity
    q[6, i4] = math.radians(1.0)  # joint 4 near 0: not a singularity
    q[9, i5] = math.radians(90.0)  # the wrist at right angles: not one either
    if beyond is not None:
        q[beyond, 0] = robot.upper[0] + math.radians(2.0)
    q = np.vstack([q, q[12]])  # configuration 12 again, under another pose_id
    poses = truth.predict(q)
    rows = []
    for i in range(len(q)):
        for t, o in enumerate(SMRS):
            p = 1e3 * (poses[i] @ np.append(o, 1.0))[:3]
            rows.append([f"k{i:02d}", f"smr{t + 1}", *map(repr, p.tolist()),
                         *map(repr, np.degrees(q[i]).tolist())])  # fmt: skip
            if split is not None:
                rows[-1].append("calibration" if i < split else "validation")
    head = ["pose_id", "target", "x_mm", "y_mm", "z_mm", *robot.joint_columns]
    head += ["split"] if split is not None else []
    write_csv(path, head, rows)
    return path, q


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    path, _ = _campaign(tmp_path_factory.mktemp("check") / "smrs.csv")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["check", str(path), "--robot", ROBOT, "--model", "serial", "--json"])
    return rc, json.loads(buf.getvalue())


def _notes(report: dict) -> list[dict]:
    return [f for f in report["findings"] if not f["fatal"]]


def test_holds_count_configurations_and_rows(report):
    """63 rows, 21 configurations (the repeat is one of its own: another pose_id), three
    targets of 21 rows each. Catches rows counted as configurations."""
    rc, r = report
    assert rc == 0 and r["usable"]
    assert r["holds"]["rows"] == 63 and r["holds"]["configurations"] == 21
    assert r["holds"]["targets"] == {"smr1": 21, "smr2": 21, "smr3": 21}


def test_identifiability_counts_three_rows_per_reflector(report):
    """63 position-only rows are 189 measurement rows. Catches six rows counted per row (a
    reflector has no orientation)."""
    _, r = report
    assert r["identifiability"]["rows"] == 3 * 63


def test_only_the_repeated_configuration_is_called_measured_twice(report):
    """The three rows of the repeat (k20, rows 62-64) are each named as the same joints as
    row 38 (k12's first); the three SMR rows of one configuration are not. Catches the SMR rows of
    a configuration called a configuration measured twice."""
    _, r = report
    twice = [f for f in _notes(r) if "measured twice" in f["message"]]
    assert [f["row"] for f in twice] == [62, 63, 64]
    assert all("the same joints as row 38 " in f["message"] for f in twice)


def test_wrist_singularity_note_names_the_straight_wrist(report):
    """The wrist note names configuration k03's three rows (joint 5 at 1.5 deg), not k06's
    (joint 4 at 1 deg) nor k09's (joint 5 at 90 deg). Catches the note taken from another
    joint's angle or at 90 deg."""
    _, r = report
    wrist = [f for f in _notes(r) if "wrist singularity" in f["message"]]
    assert len(wrist) == 1
    assert wrist[0]["message"].startswith("3 rows within 5 deg of the wrist singularity")
    assert wrist[0]["message"].endswith("rows 11, 12, 13")


def test_a_description_of_a_larger_robot_is_noted(tmp_path, capsys):
    """The same campaign checked against the IRB 120 with its upper arm 20 % longer:
    the nominal robot misses by centimetres, which `h4 check` notes (another robot of the
    family?) without refusing the file; against the right description it says nothing of the
    kind. Catches the note never given."""
    path, _ = _campaign(tmp_path / "smrs.csv")
    text = (ROBOTS / f"{ROBOT}.toml").read_text()
    assert text.count("a_m = 0.270 ") == 1
    big = tmp_path / "big.toml"
    big.write_text(text.replace("a_m = 0.270 ", "a_m = 0.324 "))
    assert main(["check", str(path), "--robot", str(big), "--json"]) == 0
    notes = _notes(json.loads(capsys.readouterr().out))
    assert any("is " in f["message"] and "the robot measured" in f["message"] for f in notes)
    assert main(["check", str(path), "--robot", ROBOT, "--json"]) == 0
    notes = _notes(json.loads(capsys.readouterr().out))
    assert not any("the robot measured" in f["message"] for f in notes)


def test_a_split_file_counts_its_calibration_rows_and_names_lines(tmp_path, capsys):
    """The campaign with a `split` column (configurations k00-k13 calibration, 42 rows; the
    rest validation) and configuration k07's joint 1 2 deg past its limit: the identifiability
    counts the 42 calibration rows' 126 measurement rows (what a fit uses), and the limit
    note names k07's lines in the file, 23-25 (row 2 + 3 k). Catches the validation rows
    analysed too and the rows named by their index instead of their line."""
    path, _ = _campaign(tmp_path / "split.csv", beyond=7, split=14)
    assert main(["check", str(path), "--robot", ROBOT, "--model", "serial", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["holds"]["rows_per_split"] == {"calibration": 42, "validation": 21}
    assert r["identifiability"]["rows"] == 3 * 42
    beyond = [f for f in _notes(r) if "outside its limits" in f["message"]]
    assert [(f["row"], f["column"]) for f in beyond] == [
        (23, "q1_deg"),
        (24, "q1_deg"),
        (25, "q1_deg"),
    ]

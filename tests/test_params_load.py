"""Issue 24 #5 (and #12's nested PARAMS.json): a PARAMS.json edited by hand is refused on
load with one line naming the key, instead of evaluating to exit 0 and null statistics."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from calib.cli import main
from calib.data.dataset import write_dataset
from tests.conftest import noisy_campaign


@pytest.fixture(scope="module")
def fitted(robot, tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("fit")
    q, _, noisy = noisy_campaign(robot, "parallelogram", n=40)
    data = d / "D.csv"
    write_dataset(data, q, noisy, {"pose_id": [f"p{i}" for i in range(40)]})
    assert main(["calibrate", str(data), "--model", "2", "--out", str(d / "P.json")]) in (0, 3)
    return d / "P.json", data


def _set(doc: dict, path: str, value: object) -> None:
    keys = path.split(".")
    for k in keys[:-1]:
        doc = doc[k]
    doc[keys[-1]] = value


EDITS = [
    ("parameters.d_1", 1e308, "parameters.d_1"),  # the issue's: exit 0 and null statistics
    ("parameters.d_1", True, "parameters.d_1 must be a number, got true"),  # read as 1.0
    ("parameters.a_2", "0.001", "parameters.a_2 must be a number"),
    ("parameters.a_2", None, "parameters.a_2 must be a number, got null"),
    ("parameters.theta_1", float("nan"), "parameters.theta_1 must be a finite number"),
    ("parameters.theta_1", float("inf"), "parameters.theta_1 must be a finite number"),
    ("parameters.d_1", 250.0, "not a possible deviation"),  # 250 m: longer than the robot
    ("parameters.alpha_1", 40.0, "not a possible deviation"),  # 40 rad: over a full turn
    ("base_T", [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "base_T is not a rigid"),
    ("tool_T", [[1, 0, 0, 1e9], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "tool_T's translation"),
    ("base_T", [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], "base_T must be a list of 4"),
    ("converged", "yes", "converged must be true or false"),
    ("iterations", 2.5, "iterations must be a whole number"),
    ("sigma_position_m", -1.0, "sigma_position_m must be positive"),
    ("variance_factor", True, "variance_factor must be a number"),
]


@pytest.mark.parametrize(
    ("key", "value", "message"), EDITS, ids=[f"{k}={v!r}"[:40] for k, v, _ in EDITS]
)
def test_a_hand_edited_params_is_refused_in_one_line(fitted, tmp_path, capsys, key, value, message):
    """Each edit: `h4 evaluate` exits 2 with one line naming the key. Catches a value read
    as a number it is not (true as 1.0, "0.001" parsed), a non-finite or absurd deviation
    evaluated to NaN statistics, and a frame that is not a rigid transform."""
    params, data = fitted
    doc = json.loads(params.read_text())
    _set(doc, key, value)
    edited = tmp_path / "P.json"
    edited.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["evaluate", str(edited), str(data)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(edited) in err[0] and message in err[0], err


def test_the_unedited_params_evaluates(fitted, capsys):
    """The same file unedited: exit 0 with finite numbers (the checks refuse only edits)."""
    params, data = fitted
    capsys.readouterr()
    assert main(["evaluate", str(params), str(data), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert 0 < stats["position_mm"]["mean"] < 0.5


def test_a_deeply_nested_params_is_one_line(tmp_path, capsys, fitted):
    """Issue 24 #12: 200,000 nested `[` gave a RecursionError traceback."""
    nested = tmp_path / "P.json"
    nested.write_text("[" * 200_000)
    assert main(["evaluate", str(nested), str(fitted[1])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nested too deeply" in err[0], err

"""The command line under a user's mistakes (issue 10): nothing lost, nothing silently wrong.

Each test reproduces one mistake and checks the outcome: the inputs intact byte for byte, the
exit status (2 refused, 3 doubtful), and a one-line message naming the cause. The commands run
in-process (`testbed.cli.main`), so an uncaught exception fails the test as a traceback would.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import calib.fit.fit_dataset
import calib.fit.identify
from calib.data.dataset import read_dataset, write_dataset
from calib.data.outputs import finite_json, plan_outputs, write_group
from calib.errors import (
    CalibError,
    JointLimitError,
    OutputOverlapError,
    QuaternionConventionError,
    UnitsError,
)
from calib.fit.plausibility import doubts, joints_into_limits
from calib.robot.description import load_robot
from testbed.cli import main
from tests.conftest import noisy_campaign


def h4(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str, *words: str) -> None:
    """stderr is one line (`h4: error: ...`) that contains every word."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("h4: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="module")
def campaign(robot):
    """90 poses of a known kinematic truth (parallelogram), tracker noise; q, true, measured."""
    return noisy_campaign(robot, "parallelogram")


@pytest.fixture
def data(tmp_path, campaign) -> Path:
    q, _, noisy = campaign
    path = tmp_path / "DATA.csv"
    write_dataset(path, q, noisy, {"pose_id": [f"p{i}" for i in range(len(q))]})
    return path


def rewrite(path: Path, out: Path, fn) -> Path:
    """A copy of a dataset CSV with fn(header, row) applied to each data row."""
    rows = list(csv.reader(io.StringIO(path.read_text())))
    header = rows[0]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows[1:]:
        w.writerow(fn(header, list(r)))
    out.write_text(buf.getvalue())
    return out


def snapshot(*paths: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in paths}


def unchanged(before: dict[Path, bytes]) -> None:
    for p, b in before.items():
        assert p.read_bytes() == b, f"{p} changed"


# ---- data loss ------------------------------------------------------------------------------


def test_calibrate_out_equal_to_the_dataset_is_refused(capsys, data):
    """Catches a calibrate that writes --out without comparing it with its input."""
    before = snapshot(data)
    rc, _, err = h4(capsys, "calibrate", data, "--model", "2", "--out", data)
    assert rc == 2
    one_line(err, "DATA.csv", "would replace the dataset input")
    unchanged(before)


def test_calibrate_side_file_equal_to_an_input_is_refused(capsys, data, tmp_path):
    """Catches an overlap check that looks at --out only, not at PARAMS.summary.md /
    PARAMS.robot.toml (here the dataset is named like the summary; a hard link to it too)."""
    side = tmp_path / "P.summary.md"
    side.write_bytes(data.read_bytes())
    link = tmp_path / "Q.robot.toml"
    os.link(data, link)
    before = snapshot(side, data)
    rc, _, err = h4(capsys, "calibrate", side, "--model", "2", "--out", tmp_path / "P.json")
    assert rc == 2
    one_line(err, "P.summary.md", "summary output would replace the dataset input")
    rc, _, err = h4(capsys, "calibrate", data, "--model", "2", "--out", tmp_path / "Q.json")
    assert rc == 2
    one_line(err, "robot description output would replace the dataset input")
    unchanged(before)
    assert not (tmp_path / "P.json").exists() and not (tmp_path / "Q.json").exists()


@pytest.fixture
def params(capsys, data, tmp_path) -> Path:
    out = tmp_path / "PARAMS.json"
    rc, _, err = h4(capsys, "calibrate", data, "--model", "2", "--out", out)
    assert rc == 0, err
    return out


def test_compensate_out_equal_to_targets_or_params_is_refused(capsys, params, data):
    """Catches compensate replacing the targets or PARAMS.json with its joints."""
    before = snapshot(params, data)
    for out in (data, params):
        rc, _, err = h4(capsys, "compensate", params, data, "--out", out)
        assert rc == 2
        one_line(err, str(out), "would replace the")
    unchanged(before)


@pytest.mark.parametrize(
    ("command", "order"),
    [("evaluate", "PARAMS.json DATA.csv"), ("iso9283", "CYCLES.csv PARAMS.json")],
)
def test_params_and_dataset_swapped_are_named_with_the_order(capsys, params, data, command, order):
    """Catches evaluate (PARAMS.json first) and iso9283 (the dataset first) given their two
    files the other way round answering with a JSON parse error about the CSV file."""
    first, second = (data, params) if command == "evaluate" else (params, data)
    rc, _, err = h4(capsys, command, first, second)
    assert rc == 2
    one_line(err, "other way round", f"h4 {command} {order}")


def test_export_out_equal_to_params_is_refused(capsys, params):
    """Catches h4 export writing its table or URDF over PARAMS.json (its .md side file too)."""
    before = snapshot(params)
    rc, _, err = h4(capsys, "export", params, "--format", "urdf", "--out", params)
    assert rc == 2
    one_line(err, "would replace the parameters input")
    md = params.with_suffix(".md")  # a PARAMS.json named PARAMS.md: the table's side file
    md.write_bytes(params.read_bytes())
    before = snapshot(params, md)
    rc, _, err = h4(capsys, "export", md, "--format", "table", "--out", params.with_suffix(".t"))
    assert rc == 2
    one_line(err, "PARAMS.md", "would replace the parameters input")
    unchanged(before)
    assert not params.with_suffix(".csv").exists()


def test_select_out_equal_to_candidates_is_refused(capsys, data):
    """Catches select writing its chosen rows over the candidate list."""
    before = snapshot(data)
    rc, _, err = h4(capsys, "select", data, "--k", "40", "--out", data)
    assert rc == 2
    one_line(err, "would replace the candidates input")
    unchanged(before)


def test_group_write_restores_what_was_there_when_a_rename_fails(tmp_path, monkeypatch):
    """Catches a rollback that deletes an output that existed before (h4 simulate deleted an
    old DATA.csv when DATA.truth.json failed), or leaves the first output of a failed group."""
    old = tmp_path / "DATA.csv"
    old.write_text("old data\n")
    new = tmp_path / "DATA.truth.json"
    real = os.replace

    def failing(src, dst):
        if Path(dst) == new:
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OSError):
        write_group({old: "new data\n", new: "{}\n"})
    monkeypatch.setattr(os, "replace", real)
    assert old.read_text() == "old data\n"
    assert not new.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DATA.csv"]  # no temporary left


def test_simulate_whose_truth_cannot_be_written_keeps_the_old_dataset(capsys, tmp_path):
    """Catches simulate deleting a DATA.csv that existed before when the truth file fails."""
    old = tmp_path / "DATA.csv"
    old.write_text("q1_deg\n1\n")
    (tmp_path / "DATA.truth.json").mkdir()  # cannot be written as a file
    rc, _, err = h4(capsys, "simulate", "--out", old, "--poses", "3")
    assert rc == 2
    one_line(err, "DATA.truth.json", "is a folder")
    assert old.read_text() == "q1_deg\n1\n"


def test_a_failing_side_file_leaves_no_params_json(capsys, data, tmp_path, monkeypatch):
    """Catches outputs written one after the other: the summary failing left PARAMS.json."""
    out = tmp_path / "P.json"
    real = os.replace

    def failing(src, dst):
        if str(dst).endswith(".summary.md"):
            raise OSError(13, "Permission denied", str(dst))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    rc, _, err = h4(capsys, "calibrate", data, "--model", "2", "--out", out)
    assert rc == 2
    one_line(err, "Permission denied")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DATA.csv"]


def test_plan_outputs_carries_its_data():
    """Catches an overlap error whose paths could only be parsed back out of its text."""
    with pytest.raises(OutputOverlapError) as exc:
        plan_outputs({"dataset": "a/D.csv"}, {"parameters": "a/../a/D.csv"})
    assert exc.value.output_role == "parameters" and exc.value.other_role == "dataset"


# ---- confident wrong answers ----------------------------------------------------------------


def _scaled(data: Path, out: Path, factor: float) -> Path:
    def fn(h, r):
        for c in ("x_mm", "y_mm", "z_mm"):
            r[h.index(c)] = repr(float(r[h.index(c)]) / factor)
        return r

    return rewrite(data, out, fn)


@pytest.mark.parametrize(("factor", "unit"), [(25.4, "inches"), (1000.0, "metres")])
def test_positions_in_inches_or_metres_are_named(capsys, data, tmp_path, factor, unit):
    """Catches a fit that converges on positions in the wrong unit (micrometre residuals,
    link deviations of a metre) instead of naming the unit and the factor."""
    bad = _scaled(data, tmp_path / "BAD.csv", factor)
    before = snapshot(bad)
    rc, _, err = h4(capsys, "calibrate", bad, "--model", "2", "--out", tmp_path / "P.json")
    assert rc == 2
    one_line(err, "BAD.csv", unit, f"multiply them by {factor:g}")
    unchanged(before)
    assert not (tmp_path / "P.json").exists()
    from calib.fit.models import make_model
    from calib.fit.plausibility import check_measurements

    with pytest.raises(UnitsError) as exc:
        check_measurements(make_model("2", load_robot()), read_dataset(bad))
    assert exc.value.factor == factor and exc.value.unit == unit


@pytest.mark.parametrize(
    ("order", "word"),
    [([1, 2, 3, 0], "written x,y,z,w"), ("conj", "conjugated")],
)
def test_quaternion_order_or_conjugation_is_named(capsys, data, tmp_path, order, word):
    """Catches a fit on quaternions written x,y,z,w or conjugated (tens of mm of residual,
    "converged") instead of naming the convention that fits."""
    cols = ["qw", "qx", "qy", "qz"]

    def fn(h, r):
        v = [r[h.index(c)] for c in cols]
        if order == "conj":
            v = [v[0]] + [repr(-float(x)) for x in v[1:]]
        else:
            v = [v[i] for i in order]
        for c, x in zip(cols, v):
            r[h.index(c)] = x
        return r

    bad = rewrite(data, tmp_path / "BAD.csv", fn)
    rc, _, err = h4(capsys, "calibrate", bad, "--model", "2", "--out", tmp_path / "P.json")
    assert rc == 2
    one_line(err, "BAD.csv", word)
    assert not (tmp_path / "P.json").exists()
    from calib.fit.models import make_model
    from calib.fit.plausibility import check_measurements

    with pytest.raises(QuaternionConventionError) as exc:
        check_measurements(make_model("2", load_robot()), read_dataset(bad))
    assert exc.value.convention == ("conjugate" if order == "conj" else "qx,qy,qz,qw")


def test_no_base_on_tracker_coordinates_is_named(capsys, data, tmp_path):
    """Catches --no-base on measurements in the tracker frame (metres from the robot's base):
    the fit wandered into configurations the loop cannot close instead of naming the frame."""
    rc, _, err = h4(capsys, "calibrate", data, "--model", "2", "--no-base", "--out",
                    tmp_path / "P.json")  # fmt: skip
    assert rc == 2
    one_line(err, "DATA.csv", "--no-base", "robot base frame")
    from calib.fit.models import make_model

    q = read_dataset(data).q
    model = make_model("2", load_robot(), base=False)
    x = np.full(len(model.parameters), 2e-4)
    in_base = tmp_path / "BASE.csv"
    write_dataset(in_base, q, model.evaluate(q, x).poses)
    rc, _, err = h4(capsys, "calibrate", in_base, "--model", "2", "--no-base", "--out",
                    tmp_path / "P.json")  # fmt: skip
    assert rc == 0, err  # measurements in the base frame pass


def test_the_joint_rule_is_the_same_in_simulate_and_calibrate(capsys, tmp_path, robot):
    """Catches commands that disagree on a joint value outside its limits: 155.35 and -204.65
    deg are the same command for q2p limited to [-250, -100]; simulate refused the first."""
    joints = tmp_path / "J.csv"
    joints.write_text(
        "q1_deg,q2_deg,q2p_deg,q4_deg,q5_deg,q6_deg\n"
        "10,-90,155.35,0,0,0\n10,-90,-204.65,0,0,0\n20,-80,-190,10,20,30\n"
    )
    before = snapshot(joints)
    rc, _, err = h4(capsys, "simulate", "--joints", joints, "--out", tmp_path / "S.csv")
    assert rc == 0, err
    unchanged(before)
    d = read_dataset(tmp_path / "S.csv")
    # the output carries the representative inside the limits
    assert np.degrees(d.q[0, 2]) == pytest.approx(-204.65, abs=1e-9)
    np.testing.assert_array_equal(d.q[0], d.q[1])
    q = np.radians([[10.0, -90.0, 155.35, 0, 0, 0], [3000.0, -90, -187, 0, 0, 0]])
    wrapped = np.degrees(joints_into_limits(robot, q))
    np.testing.assert_allclose(wrapped[:, [0, 2]], [[10, -204.65], [120, -187]], atol=1e-9)
    inside = np.radians([[1.0, -90, -187, 170, 0, -180]])
    assert joints_into_limits(robot, inside).tobytes() == inside.tobytes()  # bit for bit


def test_select_writes_the_representative_inside_the_limits(capsys, data, tmp_path):
    """Catches select copying a candidate's joint cell as given (155.35) instead of the
    representative inside the limits that it chose from (-204.65)."""

    def fn(h, r):
        if r[h.index("pose_id")] in ("p0", "p1"):
            r[h.index("q2p_deg")] = repr(float(r[h.index("q2p_deg")]) + 360.0)
        return r

    wrapped = rewrite(data, tmp_path / "CAND.csv", fn)
    rc, _, err = h4(capsys, "select", wrapped, "--k", "90", "--out", tmp_path / "C.csv")
    assert rc == 0, err
    chosen = read_dataset(tmp_path / "C.csv")
    original = read_dataset(data)
    for i, pid in enumerate(chosen.extra["pose_id"]):
        k = original.extra["pose_id"].index(pid)
        np.testing.assert_allclose(chosen.q[i], original.q[k], rtol=0, atol=1e-12)


def test_joints_in_radians_are_refused_with_a_hint(capsys, data, tmp_path):
    """Catches joints in radians fitted as degrees (2 m residual, exit 0)."""

    def fn(h, r):
        for c in ("q1_deg", "q2_deg", "q2p_deg", "q4_deg", "q5_deg", "q6_deg"):
            r[h.index(c)] = repr(math.radians(float(r[h.index(c)])))
        return r

    bad = rewrite(data, tmp_path / "RAD.csv", fn)
    commands = [
        ["calibrate", bad, "--model", "2", "--out", tmp_path / "P.json"],
        ["identifiability", bad],
        ["select", bad, "--k", "5", "--out", tmp_path / "C"],
    ]
    for cmd in commands:
        rc, _, err = h4(capsys, *cmd)
        assert rc == 2, cmd
        one_line(err, "RAD.csv", "look like radians")
    with pytest.raises(JointLimitError) as exc:
        joints_into_limits(load_robot(), np.radians([[0.1, -1.5, -3.2, 0, 0, 0]]), "X.csv")
    assert exc.value.joint == "q2" and exc.value.radians and exc.value.column == "q2_deg"


def test_joint_with_no_representative_inside_is_refused(capsys, data, tmp_path):
    """Catches calibrate accepting a joint outside its limits by any number of turns."""

    def fn(h, r):
        if r[h.index("pose_id")] == "p3":
            r[h.index("q5_deg")] = "130"  # limits [-120, 120]; 130 - 360 = -230
        return r

    bad = rewrite(data, tmp_path / "BAD.csv", fn)
    rc, _, err = h4(capsys, "calibrate", bad, "--model", "2", "--out", tmp_path / "P.json")
    assert rc == 2
    one_line(err, "BAD.csv: row 5: q5 = 130.0000 deg is outside its limits [-120.0, 120.0]")


def test_not_converged_exits_3_and_says_so_in_params(capsys, data, tmp_path, monkeypatch):
    """Catches "did NOT converge" with exit status 0."""
    real = calib.fit.fit_dataset.identify_dataset
    monkeypatch.setattr(
        calib.fit.fit_dataset, "identify_dataset", lambda *a, **k: real(*a, max_iterations=1, **k)
    )
    out = tmp_path / "P.json"
    rc, stdout, err = h4(capsys, "calibrate", data, "--model", "2", "--out", out)
    assert rc == 3
    assert "did NOT converge" in stdout
    assert "h4: warning: doubtful: not converged" in err
    assert any(r.startswith("not converged") for r in json.loads(out.read_text())["doubtful"])
    rc, _, err = h4(capsys, "calibrate", data, "--model", "2", "--out", tmp_path / "S.json",
                    "--strict")  # fmt: skip
    assert rc == 2 and not (tmp_path / "S.json").exists()
    one_line(err, "--strict", "not converged")


def _blunders(campaign, tmp_path: Path, fraction: float, mm: float) -> Path:
    q, _, noisy = campaign
    rng = np.random.default_rng(3)
    bad = noisy.copy()
    rows = rng.choice(len(q), int(fraction * len(q)), replace=False)
    direction = rng.normal(size=(rows.size, 3))
    bad[rows, :3, 3] += mm * 1e-3 * direction / np.linalg.norm(direction, axis=1)[:, None]
    path = tmp_path / f"OUT{fraction}.csv"
    write_dataset(path, q, bad)
    return path


def test_sixty_percent_outliers_is_doubtful(capsys, campaign, tmp_path):
    """Catches a robust fit that rejects nothing of 60% outliers and says "converged", exit 0."""
    path = _blunders(campaign, tmp_path, 0.6, 5.0)
    out = tmp_path / "P.json"
    rc, _, err = h4(capsys, "calibrate", path, "--model", "2", "--out", out)
    assert rc == 3
    assert "doubtful: variance factor" in err or "doubtful: robust rejection" in err
    assert json.loads(out.read_text())["doubtful"]


def test_rejection_beyond_its_breakdown_is_doubtful(capsys, campaign, tmp_path):
    """Catches a robust fit that drops a third of the rows without a word."""
    path = _blunders(campaign, tmp_path, 0.34, 3.0)
    out = tmp_path / "P.json"
    rc, stdout, err = h4(capsys, "calibrate", path, "--model", "2", "--out", out)
    assert rc == 3
    assert "rejected 30 outlying rows" in stdout
    assert "doubtful: robust rejection at its breakdown: 30 of 90 rows rejected (33%" in err


def test_seven_poses_are_doubtful(capsys, data, tmp_path):
    """Catches seven poses fitting 34 parameters to 0.001 mm with exit 0 (they validate at
    3-7 mm), and an evaluation of that calibration with exit 0."""
    lines = data.read_text().splitlines()
    few = tmp_path / "FEW.csv"
    few.write_text("\n".join(lines[:8]) + "\n")
    out = tmp_path / "P.json"
    rc, _, err = h4(capsys, "calibrate", few, "--model", "2", "--out", out)
    assert rc == 3
    assert "doubtful: too few measurements: 7 rows of the CSV give 42 residuals" in err
    assert "for 34 parameters" in err
    rc, stdout, err = h4(capsys, "evaluate", out, data, "--json")
    assert rc == 3 and json.loads(stdout)["n"] == 90
    assert "P.json: too few measurements" in err


def test_implausible_deviations_are_doubtful_with_overridable_bounds(params):
    """Catches a fit whose link deviations are beyond a manufactured robot's (a metre), and
    bounds that cannot be set."""
    cal = calib.fit.identify.load_calibration(str(params))
    x = cal.x.copy()
    x[cal.model.parameters.index("a_2")] = 0.3
    bad = replace(cal, x=x)
    has_rot = np.ones(90, bool)
    found = doubts(bad, has_rot)
    assert [d.code for d in found] == ["implausible deviation"]
    assert "a_2 = 300 mm" in found[0].message
    assert doubts(bad, has_rot, bounds=(0.5, 1.0)) == []
    assert doubts(cal, has_rot) == []
    text = (
        Path(load_robot().path)
        .read_text()
        .replace("max_length_deviation_m = 0.05", "max_length_deviation_m = 0.5")
    )
    wide = params.parent / "WIDE.toml"
    wide.write_text(text)
    robot = load_robot(wide)
    assert robot.deviation_bounds == (0.5, math.radians(10.0))
    moved = replace(
        bad, model=replace(bad.model, structure=replace(bad.model.structure, robot=robot))
    )
    assert doubts(moved, has_rot) == []  # the description's bound is the default


# ---- silently dropped or ambiguous input ----------------------------------------------------


def test_unknown_split_values_are_named(capsys, data, tmp_path):
    """Catches `split` values Calibration / calib dropping their rows silently."""
    labels = iter(["Calibration", "calib"] + ["calibration", "validation"] * 50)

    def fn(h, r):
        return [*r, next(labels)]

    rows = list(csv.reader(io.StringIO(data.read_text())))
    text = (
        ",".join([*rows[0], "split"])
        + "\n"
        + "".join(",".join(fn(rows[0], r)) + "\n" for r in rows[1:])
    )
    bad = tmp_path / "SPLIT.csv"
    bad.write_text(text)
    rc, _, err = h4(capsys, "calibrate", bad, "--model", "2", "--out", tmp_path / "P.json")
    assert rc == 2
    one_line(err, "SPLIT.csv: row 2: split = 'Calibration'", "'Calibration', 'calib'")


def test_duplicate_header_column_is_refused(capsys, data, tmp_path):
    """Catches a duplicated column where the last copy silently wins."""
    text = data.read_text().replace("x_mm", "y_mm", 1)
    bad = tmp_path / "DUP.csv"
    bad.write_text(text)
    rc, _, err = h4(capsys, "calibrate", bad, "--model", "2", "--out", tmp_path / "P.json")
    assert rc == 2
    one_line(err, "column y_mm appears twice")


def test_utf8_bom_is_accepted(capsys, data, tmp_path):
    """Catches a BOM renaming the first column (pose_id labels vanish, or `missing column`)."""
    bom = tmp_path / "BOM.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + data.read_bytes())
    a, b = read_dataset(data), read_dataset(bom)
    assert b.extra == a.extra and "pose_id" in b.extra
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.positions, b.positions)


@pytest.mark.parametrize(("sep", "name"), [(";", "semicolons"), ("\t", "tabs")])
def test_other_separators_are_named(capsys, data, tmp_path, sep, name):
    """Catches a `;` or tab separated file reported as `missing column`."""
    bad = tmp_path / "SEP.csv"
    bad.write_text(data.read_text().replace(",", sep))
    rc, _, err = h4(capsys, "evaluate", tmp_path / "nope.json", bad)
    assert rc == 2  # the PARAMS.json is missing: checked first
    rc, _, err = h4(capsys, "calibrate", bad, "--model", "2", "--out", tmp_path / "P.json")
    assert rc == 2
    one_line(err, "SEP.csv", f"separated by {name}")


def test_params_json_missing_a_parameter_is_refused(capsys, params, data):
    """Catches a PARAMS.json without one parameter (and its covariance) used with that
    parameter at nominal (11 mm error)."""
    d = json.loads(params.read_text())
    del d["parameters"]["a_2"]
    del d["std"]["a_2"]
    del d["covariance"]
    params.write_text(json.dumps(d))
    rc, _, err = h4(capsys, "evaluate", params, data)
    assert rc == 2
    one_line(err, "PARAMS.json: parameters has no value for a_2")


def test_evaluate_json_is_always_valid_json(capsys, params, data):
    """Catches `evaluate --json` printing Infinity / NaN (not JSON)."""
    d = json.loads(params.read_text())
    d["parameters"]["d_1"] = 1e308
    params.write_text(json.dumps(d))
    rc, out, err = h4(capsys, "evaluate", params, data, "--json")

    def refuse(name: str) -> float:
        raise AssertionError(f"not JSON: {name}")

    if rc == 0:
        json.loads(out, parse_constant=refuse)
    else:
        one_line(err)
    assert (
        finite_json({"a": [math.inf, -math.inf, math.nan, 1.0]}) == '{"a": [null, null, null, 1.0]}'
    )


# ---- collisions and tracebacks --------------------------------------------------------------


def test_two_runs_in_the_same_second_both_keep_their_work(tmp_path, monkeypatch):
    """Catches run folders named by the second only: the second run lost its finished work
    ("Directory not empty")."""
    import datetime as dt

    from testbed.experiments import runner

    class Frozen(dt.datetime):
        @classmethod
        def now(cls, tz=None):  # type: ignore[override]
            return dt.datetime(2026, 1, 1, 12, 0, 0)

    def experiment(ctx):
        ctx.results["seed"] = ctx.seed

    monkeypatch.setattr(runner.dt, "datetime", Frozen)
    monkeypatch.setattr(runner, "REPO", tmp_path)
    monkeypatch.setitem(runner.EXPERIMENTS, "noop", runner.Experiment("noop", "", experiment))
    a = runner.run_experiment("noop", seed=1)
    b = runner.run_experiment("noop", seed=2)
    assert a != b and a.parent == b.parent
    ra, rb = (json.loads((f / "results.json").read_text()) for f in (a, b))
    assert ra.pop("versions")["h4-calib"] == rb.pop("versions")["h4-calib"]
    assert ra == {"seed": 1} and rb == {"seed": 2}

    def squatter(ctx):  # another process fills the reserved folder meanwhile
        (ctx.out.parent / "20260101-120000-3" / "x").write_text("theirs")

    monkeypatch.setitem(runner.EXPERIMENTS, "noop", runner.Experiment("noop", "", squatter))
    c = runner.run_experiment("noop", seed=3)
    assert (c / "results.json").exists() and c.name != "20260101-120000-3"
    assert (tmp_path / "runs" / "noop" / "20260101-120000-3" / "x").read_text() == "theirs"


def test_non_utf8_files_are_named(capsys, data, params, tmp_path):
    """Catches a UnicodeDecodeError traceback on a Latin-1 dataset, PARAMS.json or description."""
    latin = tmp_path / "L1.csv"
    latin.write_bytes(data.read_bytes().replace(b"pose_id", b"pos\xe9_id"))
    rc, _, err = h4(capsys, "calibrate", latin, "--model", "2", "--out", tmp_path / "P.json")
    assert rc == 2
    one_line(err, "L1.csv: row 1: not UTF-8", "0xe9")
    p = tmp_path / "L1.json"
    p.write_bytes(params.read_bytes().replace(b'"model"', b'"mod\xe9l"', 1))
    rc, _, err = h4(capsys, "evaluate", p, data)
    assert rc == 2
    one_line(err, "L1.json: not UTF-8")
    toml = tmp_path / "R.toml"
    toml.write_bytes(b"# r\xe9sum\xe9\n")
    rc, _, err = h4(capsys, "calibrate", data, "--model", "2", "--robot", toml, "--out",
                    tmp_path / "P.json")  # fmt: skip
    assert rc == 2
    one_line(err, "R.toml: not UTF-8")
    u16 = tmp_path / "U16.csv"
    u16.write_bytes(data.read_text().encode("utf-16"))
    rc, _, err = h4(capsys, "simulate", "--joints", u16, "--out", tmp_path / "S.csv")
    assert rc == 2
    one_line(err, "U16.csv", "UTF-16")


@pytest.mark.parametrize(
    ("old", "new", "words"),
    [
        ('joints = ["q1"', 'joints = 5\nx = ["q1"', "[robot] joints: must be an array of names"),
        ("q1 = [-170.0, 170.0]", 'q1 = "wide"', "[limits] q1: must be [lower_deg, upper_deg]"),
        ("q1 = [-170.0, 170.0]", "q1 = [-170.0]", "[limits] q1: must be [lower_deg"),
        (
            "q_deg = [0.0, -90.0, -187.0, 0.0, 0.0, 0.0]",
            "q_deg = [0.0]",
            "[home] q_deg: 1 values for 6 joints",
        ),
        ("singularity_margin_deg = 10.0", 'singularity_margin_deg = "x"', "singularity_margin"),
        ('chain = ["1"', 'chain = "1"\ny = ["1"', "[robot] chain: must be an array of names"),
        ('upper_arm = "2"', "upper_arm = 2", "[parallelogram] upper_arm: link 2 is not described"),
        ('name = "comau_smart_h4"', "", "[robot] missing key name"),
    ],
)
def test_malformed_robot_description_fields_are_named(capsys, data, tmp_path, old, new, words):
    """Catches tracebacks (TypeError, KeyError, ValueError) on malformed description fields."""
    text = (Path(load_robot().path)).read_text()
    assert old in text
    bad = tmp_path / "BAD.toml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(CalibError):
        load_robot(bad)
    rc, _, err = h4(capsys, "calibrate", data, "--model", "2", "--robot", bad, "--out",
                    tmp_path / "P.json")  # fmt: skip
    assert rc == 2
    one_line(err, "BAD.toml", words)


def test_negative_seed_is_one_line(capsys, tmp_path):
    """Catches numpy's ValueError traceback for --seed -1."""
    rc, _, err = h4(capsys, "simulate", "--out", tmp_path / "S.csv", "--seed", "-1")
    assert rc == 2
    one_line(err, "--seed must be a whole number >= 0, got -1")
    rc, _, err = h4(capsys, "run", "table3", "--seed", "-1", "--out", tmp_path / "run")
    assert rc == 2
    one_line(err, "--seed must be a whole number >= 0")
    assert not (tmp_path / "run").exists() and not (tmp_path / "S.csv").exists()


@pytest.mark.parametrize(
    "option", ["robots=abc", "robots=2.5", "robots=0", "pool=[1]", "repeats=NaN"]
)
def test_non_numeric_option_is_one_line(capsys, tmp_path, option):
    """Catches int("abc") tracebacks (and silently truncated 2.5) for experiment options."""
    out = tmp_path / "run"
    rc, _, err = h4(capsys, "run", "pose-selection", "--option", option, "--out", out)
    assert rc == 2
    key = option.split("=")[0]
    one_line(err, f"--option {key}=", "expected a whole number")
    assert not out.exists()

"""The h4 command line on dataset CSVs: calibrate, evaluate, and bad input."""

from __future__ import annotations

import json
import subprocess
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from calib.data.dataset import read_dataset, write_dataset
from tests.conftest import h4_in_process, noisy_campaign


def h4(*args: str) -> subprocess.CompletedProcess[str]:
    return h4_in_process(*args)  # the command, not the process: no start-up


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, robot):
    """60 calibration and 30 validation rows from a known kinematic truth with tracker noise."""
    q, true, noisy = noisy_campaign(robot, "parallelogram")
    path = tmp_path_factory.mktemp("data") / "DATA.csv"
    split = ["calibration"] * 60 + ["validation"] * 30
    write_dataset(path, q, noisy, {"pose_id": [f"p{i:03d}" for i in range(90)], "split": split})
    return path, q, true


def test_dataset_reads_back_the_same_doubles(dataset, tmp_path, robot):
    path, q, _ = dataset
    d = read_dataset(path)
    # the file's mm and degrees read back exactly; only the unit conversion rounds (1 ulp)
    np.testing.assert_allclose(d.q, q, rtol=4e-16, atol=0)
    _, _, true = dataset
    assert np.abs(d.positions - true[:, :3, 3]).max() < 1e-3  # noise only, and in metres
    again = tmp_path / "again.csv"
    write_dataset(again, d.q, d.poses, d.extra)
    e = read_dataset(again)
    np.testing.assert_allclose(e.q, d.q, rtol=4e-16, atol=0)
    np.testing.assert_allclose(e.positions, d.positions, rtol=4e-16, atol=0)
    np.testing.assert_allclose(e.rotations, d.rotations, atol=1e-15)
    assert e.extra == d.extra


def test_calibrate_then_evaluate(dataset, tmp_path):
    path, _, _ = dataset
    out = tmp_path / "PARAMS.json"
    res = h4("calibrate", str(path), "--model", "4", "--out", str(out))
    assert res.returncode == 0, res.stderr
    params = json.loads(out.read_text())
    assert params["model"] == "parallelogram+compliance"
    assert set(params["parameters"]) == set(params["std"]) and len(params["parameters"]) == 37
    assert params["converged"] and params["iterations"] >= 1
    assert params["n_poses"] == 60  # only the calibration split
    # what made it, to reproduce it later (the installed versions, not the code's own idea)
    assert params["versions"]["numpy"] == np.__version__
    assert params["versions"]["h4-calib"] == metadata.version("h4-calib")
    assert {"scipy", "python"} <= set(params["versions"]) and "git_commit" in params
    res = h4("evaluate", str(out), str(path), "--json", "--split", "validation")
    assert res.returncode == 0, res.stderr
    stats = json.loads(res.stdout)
    assert stats["n"] == 30
    assert set(stats) >= {"n", "position_mm", "orientation_deg"}
    # Against noisy measurements the noise dominates: N(0, 0.05 mm) per axis has a mean 3D
    # length of 2 sigma sqrt(2 / pi) = 0.080 mm (Maxwell) and a std of 0.034 mm, so the mean
    # of 30 rows scatters by 0.006 mm; the fit's own prediction error (noise-only, ~0.02 mm)
    # adds in quadrature. 0.065-0.10 mm is 2.5 of those std either side.
    assert 0.065 < stats["position_mm"]["mean"] < 0.10
    assert stats["orientation_deg"]["mean"] < 0.03


def _bad(tmp_path: Path, text: str) -> tuple[subprocess.CompletedProcess[str], Path]:
    data = tmp_path / "BAD.csv"
    data.write_text(text)
    out = tmp_path / "PARAMS.json"
    return h4("calibrate", str(data), "--model", "parallelogram", "--out", str(out)), out


def _assert_one_line_error(res: subprocess.CompletedProcess[str], pattern: str) -> None:
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    import re

    assert re.search(pattern, lines[0]), lines[0]


def test_version_names_the_package_version_and_libraries():
    res = h4("--version")
    assert res.returncode == 0, res.stderr
    first, libs = res.stdout.splitlines()[:2]
    assert first.startswith(f"h4 {metadata.version('h4-calib')}")
    assert f"numpy {np.__version__}" in libs and "scipy " in libs
    # run from this checkout: the commit is named (a wheel install names none)
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:
        assert f"git {head.stdout.strip()}" in first


def test_missing_column(tmp_path):
    res, out = _bad(
        tmp_path, "q1_deg,q2_deg,q2p_deg,q4_deg,q5_deg,x_mm,y_mm,z_mm\n1,2,3,4,5,6,7,8\n"
    )
    _assert_one_line_error(res, r"BAD\.csv: missing column q6_deg")
    assert not out.exists()


def _rows(dataset, n=40):
    lines = dataset[0].read_text().splitlines()
    return lines[0], lines[1 : n + 1]


def test_non_numeric_cell_names_row_and_column(dataset, tmp_path):
    header, rows = _rows(dataset)
    cells = rows[4].split(",")
    cells[header.split(",").index("y_mm")] = "12,5".replace(",", ";")
    rows[4] = ",".join(cells)
    res, out = _bad(tmp_path, "\n".join([header, *rows]) + "\n")
    _assert_one_line_error(res, r"BAD\.csv: row 6, column y_mm: not a number: '12;5'")
    assert not out.exists()


def test_nan_cell_is_refused(dataset, tmp_path):
    header, rows = _rows(dataset)
    cells = rows[0].split(",")
    cells[header.split(",").index("q2_deg")] = "nan"
    rows[0] = ",".join(cells)
    res, out = _bad(tmp_path, "\n".join([header, *rows]) + "\n")
    _assert_one_line_error(res, r"row 2, column q2_deg: not a finite number")
    assert not out.exists()


def test_too_few_rows(dataset, tmp_path):
    header, rows = _rows(dataset, n=4)
    res, out = _bad(tmp_path, "\n".join([header, *rows]) + "\n")
    _assert_one_line_error(res, r"4 poses give 24 measurement rows, fewer than the 34 parameters")
    assert not out.exists()


def test_singular_row_is_named(dataset, tmp_path):
    header, rows = _rows(dataset)
    cols = header.split(",")
    cells = rows[9].split(",")
    q2 = float(cells[cols.index("q2_deg")])
    cells[cols.index("q2p_deg")] = repr(q2 - 178.0)
    rows[9] = ",".join(cells)
    res, out = _bad(tmp_path, "\n".join([header, *rows]) + "\n")
    _assert_one_line_error(
        res, r"row 11 \(pose_id p009\): parallelogram within 10\.0 deg of folding flat"
    )
    assert not out.exists()


def test_constant_theta1_is_rank_deficient(dataset, tmp_path):
    header, rows = _rows(dataset)
    cols = header.split(",")
    fixed = []
    for row in rows:
        cells = row.split(",")
        cells[cols.index("q1_deg")] = "10.0"
        fixed.append(",".join(cells))
    res, out = _bad(tmp_path, "\n".join([header, *fixed]) + "\n")
    _assert_one_line_error(res, r"identifies only \d+ of 34 parameters \(dependent: ")
    assert not out.exists()


def test_unknown_model(dataset, tmp_path):
    out = tmp_path / "P.json"
    res = h4("calibrate", str(dataset[0]), "--model", "7", "--out", str(out))
    _assert_one_line_error(res, r"unknown model '7' \(models: serial, parallelogram, ")
    assert not out.exists()


def test_missing_file_and_bad_params(tmp_path, dataset):
    res = h4(
        "calibrate", str(tmp_path / "nope.csv"), "--model", "2", "--out", str(tmp_path / "o.json")
    )
    _assert_one_line_error(res, r"nope\.csv: no such file")
    bad = tmp_path / "PARAMS.json"
    bad.write_text('{"model": "parallelogram"}')
    res = h4("evaluate", str(bad), str(dataset[0]))
    _assert_one_line_error(res, r"PARAMS\.json: missing key 'description'")


@pytest.mark.slow
def test_run_refuses_unknown_and_malformed_options(tmp_path):
    out = tmp_path / "run"
    res = h4("run", "table3", "--option", "foo=1", "--out", str(out))
    _assert_one_line_error(res, r"experiment table3: unknown option 'foo' \(options: robot\)")
    res = h4("run", "compensation", "--option", "n_targets", "--out", str(out))
    _assert_one_line_error(res, r"--option 'n_targets': expected KEY=VALUE")
    assert not out.exists()
    assert not any(tmp_path.iterdir())  # no half-written run folder either


def test_evaluate_position_only_prints_strict_json(dataset, tmp_path):
    """No NaN in the output: the orientation of a position-only dataset is null."""
    path, _, _ = dataset
    d = read_dataset(path)
    pos = tmp_path / "POS.csv"
    write_dataset(pos, d.q, d.poses, d.extra, orientation=False)
    out = tmp_path / "PARAMS.json"
    assert h4("calibrate", str(pos), "--model", "2", "--out", str(out)).returncode == 0

    def no_nan(name: str) -> float:
        raise AssertionError(f"{name} in JSON output")

    res = h4("evaluate", str(out), str(pos), "--json")
    assert res.returncode == 0, res.stderr
    stats = json.loads(res.stdout, parse_constant=no_nan)
    assert stats["orientation_deg"] == {"mean": None, "std": None, "max": None}
    # all 90 rows, 60 of them fitted by 31 parameters: the noise's 0.080 mm (see above), a
    # little less where fitted; the mean of 90 scatters by 0.004 mm
    assert 0.065 < stats["position_mm"]["mean"] < 0.095


@pytest.mark.slow
def test_select_chooses_a_better_design_than_random_subsets(dataset, tmp_path, robot):
    from calib.design.criteria import candidate_set, score
    from calib.fit.models import make_model

    path, q, _ = dataset
    out = tmp_path / "CHOSEN.csv"
    res = h4("select", str(path), "--k", "40", "--model", "2", "--out", str(out))
    assert res.returncode == 0, res.stderr
    lines = out.read_text().splitlines()
    assert lines[0].startswith("selection_rank,candidate_row,pose_id")
    rows = [int(line.split(",")[1]) - 2 for line in lines[1:]]
    assert len(rows) == 40 and len(set(rows)) == 40
    cands = candidate_set(make_model("parallelogram", robot), q)
    chosen = score(cands, rows, "D")
    rng = np.random.default_rng(0)
    for _ in range(20):
        assert chosen > score(cands, rng.choice(len(q), 40, replace=False), "D")
    res = h4("select", str(path), "--k", "500", "--out", str(tmp_path / "X.csv"))
    _assert_one_line_error(res, r"cannot choose 500 configurations from 90 feasible candidates")
    assert not (tmp_path / "X.csv").exists()


def test_identifiability_reports_rank_and_dependent_parameters(dataset, tmp_path, robot):
    path, _, _ = dataset
    res = h4("identifiability", str(path), "--model", "2", "--json")
    assert res.returncode == 0, res.stderr
    full = json.loads(res.stdout)
    assert full["rank"] == full["parameters"] == 34 and full["dependent"] == {}
    # what the library computes for these rows, printed (not another field, not unscaled)
    from calib.data.dataset import read_dataset
    from calib.fit.identifiability import analyse
    from calib.fit.models import make_model
    from calib.fit.rigid import register

    _, q, _ = dataset
    model = make_model("parallelogram", robot)
    # the calibration split, at the base and tool registered from its measurements (as a fit
    # starts; the probe's offset decides what positions identify)
    cal = read_dataset(path).split("calibration")
    flange = model.evaluate(q[:60], np.zeros(len(model.parameters))).poses
    base_T, tool_T = register(flange, cal.positions, cal.rotations, cal.has_orientation)
    lib = analyse(model, q[:60], base_T=base_T, tool_T=tool_T)
    assert full["condition_scaled"] == pytest.approx(lib.condition, rel=1e-6)
    assert 10 < full["condition_scaled"] < 1e4
    # theta_1 constant: the base rotation cannot be told from the waist's
    lines = path.read_text().splitlines()
    col = lines[0].split(",").index("q1_deg")
    fixed = [lines[0]] + [
        ",".join("10.0" if j == col else c for j, c in enumerate(line.split(",")))
        for line in lines[1:]
    ]
    bad = tmp_path / "Q1.csv"
    bad.write_text("\n".join(fixed) + "\n")

    def strict(name: str) -> float:
        raise AssertionError(f"{name} in JSON output")

    res = h4("identifiability", str(bad), "--model", "2", "--json")
    deficient = json.loads(res.stdout, parse_constant=strict)
    assert deficient["rank"] < 34 and deficient["condition_scaled"] is None
    assert {"a_0", "b_0"} <= set(deficient["dependent"])


@pytest.mark.slow
def test_run_compensation_refuses_a_malformed_mass(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = h4("run", "compensation", "--option", "wrist_kg=[60,4]", "--out", str(out))
    _assert_one_line_error(res, r"option wrist_kg=\[60, 4\]: expected three masses")
    res = h4("run", "compensation", "--option", "payload_kg=-1", "--out", str(out))
    _assert_one_line_error(res, r"option payload_kg: -1 is not a mass")
    assert not out.exists()
    assert not any(tmp_path.iterdir())  # no half-written run folder either

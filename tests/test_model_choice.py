"""Model choice by held-out error (calib.fit.model_choice, `h4 crossvalidate --model A,B,...`):
the one-standard-error rule on hand-made scores, every model on the very same folds, the
command's table, JSON and exit status on a campaign of the MuJoCo twin, and on the real FANUC
campaign where a copy is on the machine."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calib.cli import main
from calib.data.dataset import read_dataset, write_dataset
from calib.fit.crossvalidation import assign_folds
from calib.fit.identify import FitOptions
from calib.fit.model_choice import ModelScore, choose, compare
from calib.fit.models import make_model
from calib.fit.plausibility import deviation_bounds


def _score(name, parameters, mean, se, failed=()):
    return ModelScore(name, parameters, mean, 2 * mean, se, 0.5 * mean, mean, (), failed)


def test_one_standard_error_rule_by_hand():
    """Smallest mean 0.20 +- 0.03 (C, 60 parameters): B (33) at 0.22 is within one standard
    error, A (30) at 0.25 is not, so B, "simplest within one standard error"; with B at 0.24
    nothing simpler is within it: C, "smallest held-out error"; a model with a failed fold is
    never chosen, even with the smallest mean (then B is the best, A within its band); a tie
    in parameters goes to the one listed first. Catches the largest error chosen, the
    richest model within the band, the band measured from another model's error or standard
    error, failed models competing."""
    a, c = _score("A", 30, 0.25, 0.01), _score("C", 60, 0.20, 0.03)
    got = choose([a, _score("B", 33, 0.22, 0.05), c])
    assert got is not None and (got.model, got.best) == ("B", "C")
    assert got.reason == "simplest within one standard error of the smallest"
    assert got.threshold_mm == pytest.approx(0.23)
    got = choose([a, _score("B", 33, 0.24, 0.05), c])
    assert got is not None and (got.model, got.best, got.reason) == (
        "C", "C", "smallest held-out error")  # fmt: skip
    got = choose([a, _score("B", 33, 0.24, 0.05), _score("C", 60, 0.10, 0.01, failed=(2,))])
    assert got is not None and (got.model, got.best) == ("A", "B")
    tie = choose([_score("X", 30, 0.21, 0.02), _score("Y", 30, 0.20, 0.02)])
    assert tie is not None and tie.model == "X"
    assert choose([_score("C", 60, 0.1, 0.01, failed=(1,))]) is None


@pytest.fixture(scope="module")
def twin_campaign(tmp_path_factory):
    """60 configurations of the IRB 120's MuJoCo twin with compliant joints (joint 1 and the
    wrist too) and the tracker's noise, as a dataset CSV with pose_ids."""
    from tests.test_serial_gravity import _simulate

    robot, _, sim, _, _ = _simulate("abb_irb120", 2, 0.05, 0.01, n=60)
    path = tmp_path_factory.mktemp("choice") / "DATA.csv"
    write_dataset(path, sim.q, sim.measurement.poses,
                  {"pose_id": [f"k{i + 1:02d}" for i in range(60)]},
                  columns=robot.joint_columns)  # fmt: skip
    return robot, path


def test_every_model_is_cross_validated_on_the_same_folds(twin_campaign):
    """compare() holds out the same configurations in every fold for every model, the folds
    of assign_folds(k, seed); its scores are each model's own pooled errors. Catches folds
    drawn anew per model (another seed, another order): the comparison would then reward
    the model that drew the easier folds."""
    robot, path = twin_campaign
    data = read_dataset(str(path), robot.joint_columns)
    models = [make_model(n, robot) for n in ("serial", "serial+compliance", "serial+gravity")]
    c = compare(models, data, FitOptions(sigma_pos=5e-5, sigma_rot=math.radians(0.01)),
                deviation_bounds(robot), k=4, seed=3)  # fmt: skip
    want = assign_folds(data, 4, 3)
    np.testing.assert_array_equal(c.folds, want)
    names = data.extra["pose_id"]
    expected = [tuple(dict.fromkeys(names[i] for i in np.flatnonzero(want == f))) for f in range(4)]
    for cv in c.results:
        assert [f.configurations for f in cv.folds] == expected, cv.model
    for s, cv in zip(c.scores, c.results, strict=True):
        assert s.held_out_mean_mm == cv.pooled()["held_out"]["position_mm"]["mean"]
        means = [f.held_out.mean_mm for f in cv.folds]
        assert s.standard_error_mm == pytest.approx(np.std(means, ddof=1) / 2.0)
    assert [s.parameters for s in c.scores] == [30, 33, 60]


def test_h4_crossvalidate_compares_models(twin_campaign, capsys, tmp_path):
    """`h4 crossvalidate --model serial,serial+gravity`: one table (a line per model, with its
    parameter count), the choice and its rule; --json has the comparison, the choice and each
    model's cross-validation; serial+gravity (the twin's statics) is chosen over serial (which
    misses the deflections: 0.159 against 0.105 mm held out, the noise included). --out
    writes both files. A list with an unknown or a repeated model is one line, exit 2,
    nothing written."""
    _, path = twin_campaign
    cmd = ["crossvalidate", str(path), "--robot", "abb_irb120", "--folds", "3"]
    assert main([*cmd, "--model", "serial,serial+gravity", "--out", str(tmp_path / "o")]) == 0
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if ln.startswith("| serial")]
    assert len(lines) == 2 and "| serial+gravity (chosen) | 60 |" in lines[1], text
    assert "Use serial+gravity: the smallest held-out error" in text
    assert "Rule: one standard error" in text
    assert main([*cmd, "--model", "serial,serial+gravity", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["models"] == ["serial", "serial+gravity"] and d["folds"] == 3
    assert d["choice"]["model"] == "serial+gravity" and d["choice"]["rule"] == "one standard error"
    held = {c["model"]: c["held_out"]["position_mm"]["mean"] for c in d["comparison"]}
    assert held["serial"] > 1.3 * held["serial+gravity"], held  # 0.159 against 0.105 mm
    assert [cv["model"] for cv in d["crossvalidations"]] == d["models"]
    saved = json.loads((tmp_path / "o" / "crossvalidation.json").read_text())
    assert saved["choice"] == d["choice"] and (tmp_path / "o" / "crossvalidation.md").is_file()
    for bad, word in (("serial,nonsense", "nonsense"), ("serial,serial", "twice")):
        out = tmp_path / bad.replace(",", "_")
        assert main([*cmd, "--model", bad, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and word in err[0] and not out.exists()


@pytest.mark.slow
def test_real_fanuc_campaign_prefers_serial_gravity(tmp_path, capsys):
    """The real R-2000iC/165F campaign (where a copy is on the machine), 6 folds in file order:
    serial+gravity's held-out mean is below serial+compliance's and is chosen (the docs'
    walkthrough states the leave-one-out numbers: 0.194 against 0.233 mm)."""
    from tests.test_real_fanuc import _convert, _real_source

    data = tmp_path / "fanuc.csv"
    assert _convert(_real_source(tmp_path), data).returncode == 0
    capsys.readouterr()
    cmd = ["crossvalidate", str(data), "--robot", "fanuc_r2000ic165f", "--folds", "6",
           "--in-order", "--json", "--model", "serial+compliance,serial+gravity"]  # fmt: skip
    assert main(cmd) in (0, 3)
    d = json.loads(capsys.readouterr().out)
    held = {c["model"]: c["held_out"]["position_mm"]["mean"] for c in d["comparison"]}
    assert held["serial+gravity"] < held["serial+compliance"], held
    assert d["choice"]["model"] == "serial+gravity"

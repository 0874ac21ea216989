"""`h4 run compensation`, the experiment whose table the README quotes, run as published
(seed 0, 90 calibration poses, 200 targets): the relations the README draws from it."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest

ORDER = ("nominal", "serial", "serial+compliance", "parallelogram", "parallelogram+compliance",
         "parallelogram+gravity")  # fmt: skip


@pytest.fixture(scope="module")
def results(compensation_run: Path) -> dict:
    out = compensation_run  # conftest's one run of the suite
    assert (out / "recording.rrd").stat().st_size > 0
    assert "Model 4 after compensation" in (out / "summary.md").read_text()
    return json.loads(Path(out / "results.json").read_text())


def test_every_target_is_compensated_and_each_model_part_helps(results):
    """Catches compensation that skips reachable targets, and a model ordering the README's
    table would misreport: each part of the model (loop, compliance, gravity) lowers the
    true error at the targets, and calibration cuts the nominal error at least 50-fold with
    Model 4 (README: 60-fold)."""
    errors = {k: v["position_mm"]["mean"] for k, v in results["errors"].items()}
    assert set(errors) == set(ORDER)
    assert not any(results["skipped"].values()), results["skipped"]
    assert all(errors[a] > errors[b] for a, b in itertools.pairwise(ORDER)), errors
    assert errors["nominal"] > 50 * errors["parallelogram+compliance"]


def test_model5_reaches_its_floor_and_model4_does_not(results):
    """The README's reading of the table: Model 5 at its noise-only floor (within 1.2x: the
    floor is itself one noisy refit, which scatters by about 5%), Model 4 more than 2x above
    it (the paper's compliance form cannot follow the wrist's centre of mass; README: 4.1x).
    Catches a floor computed from the wrong predictions (it would not sit under Model 5) and
    a must_show ratio that is not errors over floor."""
    e = {k: v["position_mm"]["mean"] for k, v in results["errors"].items()}
    f = {k: v["position_mm"]["mean"] for k, v in results["floor"].items()}
    assert 0.9 < e["parallelogram+gravity"] / f["parallelogram+gravity"] < 1.2
    assert e["parallelogram+compliance"] / f["parallelogram+compliance"] > 2.0
    ms = results["must_show"]
    ratio = e["parallelogram+compliance"] / f["parallelogram+compliance"]
    assert ms["ratio to floor"] == pytest.approx(ratio, rel=1e-12)
    assert ms["within 2x the floor"] is False
    # every floor is the tracker noise's share, 0.02-0.04 mm for 0.05 mm noise on 90 poses
    assert all(0.02 < v < 0.04 for v in f.values()), f

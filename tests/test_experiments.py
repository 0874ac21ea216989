"""Issue 4: the table4/table5 experiments, their recordings read back, and the "Must show"
accuracy relations on a few seeds (benchmarks/bench_models.py runs 10)."""

from __future__ import annotations

import json
from collections import defaultdict
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from testbed.experiments import run_experiment
from testbed.experiments.campaign import GRAVITY_MODEL, model_names, must_show
from testbed.recording import entity_name

SEEDS = (0, 1, 2, 3)
STATS_KEYS = {"n", "position_mm", "orientation_deg"}


def _rows(path: Path) -> dict[str, dict[str, int]]:
    """entity path -> {timeline (or "static"): rows}."""
    out: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for chunk in RrdReader(str(path)).stream().to_chunks():
        names = [t for t in chunk.timeline_names if t != "log_time"] or ["static"]
        for t in names:
            out[chunk.entity_path][t] += chunk.num_rows
    return out


@pytest.fixture(scope="module")
def checks() -> list[dict]:
    return [must_show(seed) for seed in SEEDS]


def test_table4_results_have_the_interface_keys(table4_run: Path) -> None:
    res = json.loads((table4_run / "results.json").read_text())
    models = {"nominal", *model_names()}
    for split in ("calibration", "validation", "validation_true"):
        assert set(res[split]) == models
        for stats in res[split].values():
            assert STATS_KEYS <= set(stats)
            assert set(stats["position_mm"]) == {"mean", "std", "max"}
            assert set(stats["orientation_deg"]) == {"mean", "std", "max"}
    assert res["calibration"]["serial"]["n"] == 90 and res["validation"]["serial"]["n"] == 90
    assert set(res["compliance_off"]) == {"planar", "spatial"}
    assert "floor" in (table4_run / "summary.md").read_text()
    config = json.loads((table4_run / "config.json").read_text())
    assert set(config) >= {"seed", "git_commit", "versions"}
    # the installed versions, in both files (results.json without the commit, so that it stays
    # byte-identical across commits that change no number)
    for versions in (config["versions"], res["versions"]):
        assert versions["numpy"] == np.__version__ and versions["mujoco"] == metadata.version(
            "mujoco"
        )


def test_table4_recording_holds_every_pose_and_iteration(table4_run: Path) -> None:
    """Catches: a pose or iteration missing from the recording, an entity renamed away from
    the README's list, or a view's data put on a second timeline (which blanks the others
    when the viewer switches to it)."""
    rows = _rows(table4_run / "recording.rrd")
    res = json.loads((table4_run / "results.json").read_text())
    n = res["poses"]["calibration"] + res["poses"]["validation"]
    for kind in ("capsules", "cylinders", "boxes"):
        assert rows[f"/robot/geometry/{kind}"]["pose"] == n
    assert rows["/tracker/line_of_sight"]["pose"] == n
    for ent in ("/summary", "/tracker", "/probe/measured", "/probe/true", "/legend/colours"):
        assert ent in rows
    timelines = {t for r in rows.values() for t in r}
    assert timelines == {"pose", "static"}, timelines
    for name in ("nominal", *model_names()):
        e = entity_name(name)
        assert rows[f"/pose_error_mm/{e}"]["pose"] == n
        assert f"/probe/predicted/{e}" in rows
        arrows = [k for k in rows if k.startswith(f"/error_vectors/{e}/x")]
        assert len(arrows) == 1 and int(arrows[0].rsplit("/x", 1)[1]) >= 1
        if name == "nominal":
            continue
        for series in ("log10_cost", "log10_mean_position_mm"):
            assert rows[f"/convergence/{e}/{series}"]["static"] == 1
        for part in ("after", "before_nominal"):
            assert rows[f"/error_distribution/{e}/{part}"]["static"] == 1
        assert f"/parameters/{e}/identified_minus_true/lengths" in rows
        assert f"/parameters/{e}/identified_minus_true/table" in rows


def test_table5_run(tmp_path: Path) -> None:
    out = run_experiment("table5", seed=0, out=tmp_path / "run")
    res = json.loads((out / "results.json").read_text())
    rows = {r["parameter"]: r for r in res["table5"]}
    assert rows["alpha_2"]["identified"] is None  # not in Table II's set
    # in-plane loop angles come out within a few standard deviations of the truth
    for name in ("alpha_3p", "beta_3p", "theta_2"):
        r = rows[name]
        assert abs(r["identified"] - r["true"]) < 5 * r["std"] + 1e-3
    assert "/parameters/identified_minus_true_mm_deg" in _rows(out / "recording.rrd")


def _count(checks: list[dict], key: str) -> int:
    return sum(c["holds"][key] for c in checks)


@pytest.mark.parametrize(
    "key",
    [
        "nominal worst",
        "parallelogram: 1 > 2",
        "parallelogram: 3 > 4",
        "compliance: 1 > 3",
        "compliance: 2 > 4",
    ],
)
def test_each_part_of_the_model_earns_its_place(checks: list[dict], key: str) -> None:
    assert _count(checks, key) == len(SEEDS), [c["values"]["validation_true_mm"] for c in checks]


def test_noise_floor_relations(checks: list[dict]) -> None:
    for key in ("1 >= 2 x 4", "4 above its floor (> 1.5x)", "floors below the fits (ratio > 0.9)"):
        assert _count(checks, key) == len(SEEDS), key


@pytest.mark.skipif(GRAVITY_MODEL not in model_names(), reason="Model 5 not in calib yet")
def test_model5_near_its_floor_and_better_than_model4(checks: list[dict]) -> None:
    assert _count(checks, "5 within 1.5x floor") == len(SEEDS)
    assert _count(checks, "5 beats 4") == len(SEEDS)


@pytest.mark.parametrize("closure", ["planar", "spatial"])
def test_compliance_off_model2_on_its_floor_and_model4_gains_nothing(
    checks: list[dict], closure: str
) -> None:
    assert _count(checks, f"off, {closure}: 2 within 1.2x floor") == len(SEEDS)
    assert _count(checks, f"off, {closure}: 4 gains nothing on 2 (> 0.95x)") == len(SEEDS)
    assert _count(checks, "off: 3 stays above 3x its floor") == len(SEEDS)


def test_orientation_errors_at_the_trackers_level(checks: list[dict], table4_run: Path) -> None:
    assert _count(checks, "orientation 2, 4 below 0.01 deg") == len(SEEDS)
    res = json.loads((table4_run / "results.json").read_text())
    for name in ("parallelogram", "parallelogram+compliance"):
        rpy = res["calibration"][name]["rpy_deg"]
        # |N(0, 0.01 deg)| has mean 0.008 deg; the fit leaves about that
        assert all(rpy[k]["mean"] < 0.015 for k in ("roll", "pitch", "yaw")), rpy

"""`h4 sweep`'s resume and summary rules on folders and records written here (no experiment
run): a run folder counts as complete only with every file of a run and this sweep's
arguments; summary.md's default metrics are the models' mean errors and scalar results that
vary; the time left reads in hours and minutes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from calib.errors import CalibError
from testbed.sweep import completed_results, progress_line
from testbed.sweep_report import metric_table
from testbed.sweep_spec import RUN_FILES, SweepSpec


def _spec(out: Path, **kw) -> SweepSpec:
    return SweepSpec("table3", (0, 1), {"n_poses": [30, 60]}, {"noise": 0.5}, out, **kw)


def _write_run(spec: SweepSpec, task, options=None, drop: str | None = None) -> None:
    run = spec.out / task.run
    run.mkdir(parents=True)
    config = {"experiment": spec.experiment, "seed": task.seed,
              "options": spec.task_options(task) if options is None else options}  # fmt: skip
    for f in RUN_FILES:
        if f != drop:
            (run / f).write_text("{}")
    (run / "config.json").write_text(json.dumps(config))
    if drop != "results.json":
        (run / "results.json").write_text(json.dumps({"x": 1.0}))
    if drop == "config.json":
        (run / "config.json").unlink()


def test_a_run_folder_is_complete_only_with_every_file(tmp_path):
    """A run folder with all of config.json, results.json, summary.md and recording.rrd is
    complete (its results read back); one without its summary or recording is not (the task
    runs again). Catches a resume that skips a task whose run folder lacks a file."""
    spec = _spec(tmp_path / "sweep")
    tasks = spec.tasks()
    _write_run(spec, tasks[0])
    assert completed_results(spec, tasks[0]) == {"x": 1.0}
    for task, missing in zip(tasks[1:], ("summary.md", "recording.rrd")):
        _write_run(spec, task, drop=missing)
        assert completed_results(spec, task) is None, missing


def test_a_run_of_other_options_is_refused_not_reused(tmp_path):
    """A complete run folder whose config.json has other options (noise 0.3, not this sweep's
    0.5): a CalibError naming the file, not that run's results taken as this task's. Catches
    a resume that compares only the experiment and the seed."""
    spec = _spec(tmp_path / "sweep")
    task = spec.tasks()[0]
    _write_run(spec, task, options={**spec.task_options(task), "noise": 0.3})
    with pytest.raises(CalibError, match="a run of other arguments"):
        completed_results(spec, task)


def _records(spec: SweepSpec) -> list[dict]:
    out = []
    for k, task in enumerate(spec.tasks()):
        results = {
            "models": ["serial", "parallelogram"],
            "masses_kg": {"payload": 5.0},  # an input: the same in every task
            "validation_true": {
                "serial": {"position_mm": {"mean": 0.8 + 0.1 * k, "max": 2.0 + k}},
                "parallelogram": {"position_mm": {"mean": 0.3 + 0.01 * k, "max": 1.0 + k}},
            },
        }
        out.append({"seed": task.seed, "grid": task.grid, "results": results, "error": None})
    return out


def test_summary_reports_varying_means_by_default(tmp_path):
    """Without --metric: the models' mean errors (validation_true.position_mm.mean), per grid
    point and model in seed order; not their maxima, not an input that is the same in every
    task. With --metric on it, the constant is reported. Catches the maxima as the headline
    and summary.md filled with constants."""
    spec = _spec(tmp_path / "sweep")
    table = metric_table(spec, _records(spec))
    assert list(table) == ["validation_true.position_mm.mean"]
    got = table["validation_true.position_mm.mean"]
    assert got["n_poses=30"]["serial"] == pytest.approx([0.8, 0.9])
    assert got["n_poses=60"]["parallelogram"] == pytest.approx([0.32, 0.33])
    chosen = _spec(tmp_path / "sweep", metrics=("masses_kg.*",))
    assert list(metric_table(chosen, _records(chosen))) == ["masses_kg.payload"]


def test_time_left_reads_in_hours_and_minutes():
    """2 h 5 min 10 s left reads "2 h 05 min", 59 min 59 s "59 min 59 s". Catches the minutes
    of an hour not taken modulo 60 ("2 h 125 min")."""
    assert progress_line(10, 1, 1, 0, 0, 7510.0).endswith("time left ~2 h 05 min")
    assert progress_line(10, 1, 1, 0, 0, 3599.0).endswith("time left ~59 min 59 s")

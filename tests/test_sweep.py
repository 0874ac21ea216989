"""`h4 sweep` (testbed.sweep): the grid and seeds, bad input, a failing task, resuming an
interrupted sweep, and results that do not depend on the number of workers.

The end-to-end tests run `h4` in a subprocess with the probe experiment of
tests/sweep_experiments.py registered (its values per seed are known by hand)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from calib.errors import CalibError
from testbed.cli import main
from testbed.sweep import progress_line
from testbed.sweep_spec import parse_grid, parse_seeds, point_slug
from tests.conftest import as_from_a_terminal, h4_in_process

REPO = Path(__file__).resolve().parents[1]
PROBE = (
    "import sys, tests.sweep_experiments; from testbed.cli import main; "
    "sys.exit(main(sys.argv[1:]))"
)


def h4(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def h4_here(*args: str) -> subprocess.CompletedProcess[str]:
    """`h4 ARGS` with the probe registered, as `h4` above reports it, run by `testbed.cli.main`
    in this process (`h4_in_process`: none of a new Python's start-up, 3 to 4 s of CPU per
    command on this machine; the sweep's Dask workers are forked from this process, as
    tests/test_sweep_workers.py's are). For a test about what the sweep does, not about the
    process (a Ctrl-C keeps `h4`'s subprocess)."""
    import tests.sweep_experiments  # noqa: F401  (registers the probe experiment)

    return h4_in_process(*args, cwd=REPO)


def test_parse_seeds_ranges_and_lists():
    """Inclusive ranges, single seeds, lists without repeats: catches an exclusive upper end
    (0-3 giving 3 seeds) and a repeated seed run twice."""
    assert parse_seeds("0-3") == (0, 1, 2, 3)
    assert parse_seeds("7") == (7,)
    assert parse_seeds("0-2,5,1") == (0, 1, 2, 5)
    for bad in ("5-2", "a-b", "", "-1", "1-"):
        with pytest.raises(CalibError):
            parse_seeds(bad)


def test_parse_grid_values_and_slugs():
    """Values read as JSON (numbers stay numbers in the run's options) and folder names that
    keep grid points apart: catches values left as strings and two points in one folder."""
    grid = parse_grid(["n_targets=50,100", "payload_kg=0.5"])
    assert grid == {"n_targets": [50, 100], "payload_kg": [0.5]}
    assert point_slug({"n_targets": 50, "payload_kg": 0.5}) == "n_targets=50,payload_kg=0.5"
    assert point_slug({}) == "default"
    assert "/" not in point_slug({"m": "a/b"})
    for bad in (["n_targets"], ["=1,2"], ["n=1,,2"], ["n=1", "n=2"]):
        with pytest.raises(CalibError):
            parse_grid(bad)


def test_progress_line_counts_and_time_left():
    """What the terminal shows: catches time left from the skipped tasks and a missing
    failed count."""
    line = progress_line(8, 3, 2, 1, 1, 65.0)
    assert line == "3/8 done (1 already complete), 2 running, 1 failed, time left ~1 min 05 s"
    assert progress_line(8, 1, 1, 0, 1, None).endswith("time left: estimating")
    assert progress_line(2, 2, 0, 0, 0, 0.0).endswith("finished")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["no-such-experiment", "--seeds", "0-1"], "unknown experiment 'no-such-experiment'"),
        (["table3", "--seeds", "0-1", "--grid", "robots=1,2"], "unknown option 'robots'"),
        (["table3", "--seeds", "0-1", "--option", "quick=true"], "unknown option 'quick'"),
        (["table3", "--seeds", "3-1"], "the range 3-1 is empty"),
        (["table3", "--seeds", "0-1", "--workers", "0"], "--workers must be at least 1"),
        (
            ["compensation", "--seeds", "0", "--grid", "n_targets=5,6", "--option", "n_targets=5"],
            "both fixed",
        ),
    ],
)
def test_bad_input_is_one_line_and_starts_nothing(tmp_path, capsys, args, message):
    """Each bad argument: exit 2, one line naming it, no sweep folder. Catches a traceback,
    a cluster started (or a folder made) before the arguments are checked."""
    out = tmp_path / "sweep"
    assert main(["sweep", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_a_scheduler_that_does_not_answer_is_one_line(tmp_path, capsys):
    """A --scheduler address where nothing listens: exit 2 after the timeout, one line that
    names the address, nothing written. Catches waiting forever and a traceback. The bound
    (below Dask's own 30 s connect timeout, so that a --timeout ignored fails) times the
    command alone: Dask and the experiments are imported first (12 s of the old 30 s at a load
    of 5, where the command itself took under 3 s)."""
    import distributed  # noqa: F401

    import testbed.experiments
    import testbed.sweep  # noqa: F401

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "sweep"
    t0 = time.perf_counter()
    code = main(
        ["sweep", "table3", "--seeds", "0-1", "--scheduler", f"tcp://127.0.0.1:{port}",
         "--timeout", "1", "--out", str(out)]
    )  # fmt: skip
    assert code == 2 and time.perf_counter() - t0 < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"tcp://127.0.0.1:{port}" in err[0] and "within 1 s" in err[0], err
    assert not out.exists()


def test_sweep_over_a_grid_with_a_failing_seed(tmp_path):
    """Seeds 0-3 at scale 1 and 2, seed 2 failing: the six others complete, the failure is
    named with its seed and error and the sweep exits 2 after writing everything; sweep.json
    lists all eight in task order with the runs' own results; summary.md's numbers are the
    probe's by hand. Catches a failure that stops the sweep, results filed under the wrong
    seed or grid point, and a failed seed counted in the statistics. (In this process,
    `h4_here`: the exit status and stderr are `testbed.cli.main`'s, as the process's.)"""
    out = tmp_path / "sweep"
    res = h4_here("sweep", "sweep-probe", "--seeds", "0-3", "--grid", "scale=1,2",
                  "--option", "fail_seed=2", "--workers", "2", "--out", str(out))  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert "seed 2 at {'scale': 1} failed: RuntimeError: probe failure at seed 2" in res.stderr
    assert "no dashboard (--dashboard to have one)" in res.stderr  # the default
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith('h4: error: 2 of 8 tasks failed (first: seed 2 at {"scale": 1}')
    doc = json.loads((out / "sweep.json").read_text())
    tasks = doc["tasks"]
    assert [(t["grid"]["scale"], t["seed"]) for t in tasks] == [
        (s, k) for s in (1, 2) for k in range(4)
    ]
    for t in tasks:
        if t["seed"] == 2:
            assert t["results"] is None and "probe failure at seed 2" in t["error"]
            assert not (out / t["run"]).exists()
            continue
        assert t["error"] is None
        run_results = json.loads((out / t["run"] / "results.json").read_text())
        assert t["results"] == run_results
        assert t["results"]["score"]["a"] == t["grid"]["scale"] * t["seed"]
        config = json.loads((out / t["run"] / "config.json").read_text())
        assert config["seed"] == t["seed"] and config["options"]["scale"] == t["grid"]["scale"]
    summary = (out / "summary.md").read_text()
    # scale 2, model a over seeds 0, 1, 3: mean 2 * 4 / 3
    assert "| scale=2 | a | 3 | 2.667 |" in summary
    # seed 0: a < b < c; seeds 1 and 3: c < a < b
    assert "| c < a < b | 2 of 3 |" in summary and "| a < b < c | 1 of 3 |" in summary
    assert (out / "recording.rrd").stat().st_size > 0


def _complete(out: Path) -> dict[str, str]:
    return {
        p.parent.name: p.read_text()
        for p in sorted((out / "runs/default").glob("seed-*/config.json"))
    }


def test_an_interrupted_sweep_resumes_without_rerunning_complete_tasks(tmp_path):
    """Interrupt a sweep (SIGINT) once two tasks are complete, start it again with the same
    arguments: it finishes, the complete tasks are not run again (their config.json, with its
    start stamp, is untouched; running them again would also fail as their folders exist) and
    sweep.json lists all six. Catches a resume that re-runs or forgets complete tasks and one
    that trips over the interrupted task's temporary folder. (The Ctrl-C is a process's, so
    the interrupted sweep is `h4`'s subprocess; the resume runs in this process, `h4_here`.)"""
    out = tmp_path / "sweep"
    # --no-dashboard, the default, given so that the flag stays accepted (scripts pass it);
    # test_sweep_trust's loopback test asks for the dashboard
    args = ["sweep", "sweep-probe", "--seeds", "0-5", "--option", "sleep_s=1.5",
            "--workers", "1", "--no-dashboard", "--out", str(out)]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-c", PROBE, *args],
        cwd=REPO,
        env=env,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=as_from_a_terminal,
    )
    deadline = time.monotonic() + 120
    while len(_complete(out)) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    running = proc.poll() is None
    proc.send_signal(signal.SIGINT)
    # the precondition: signalled while the sweep ran, two tasks complete (else the test
    # would test nothing, or fail below for a reason other than the resume)
    assert running and len(_complete(out)) >= 2, ("not interrupted mid-sweep", running, out)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    before = _complete(out)
    assert 2 <= len(before) < 6, err
    assert not (out / "sweep.json").exists()  # written whole at the end only
    res = h4_here(*args)  # the resume is the sweep's, not the process's: in this process
    assert res.returncode == 0, res.stderr
    assert f"({len(before)} already complete)" in res.stderr
    after = _complete(out)
    assert len(after) == 6
    assert {k: after[k] for k in before} == before
    doc = json.loads((out / "sweep.json").read_text())
    assert [t["seed"] for t in doc["tasks"]] == list(range(6))
    assert all(t["error"] is None and t["results"]["score"]["a"] == t["seed"] for t in doc["tasks"])
    assert not list((out / "runs/default").glob(".seed-*"))  # no temporary folder left


def _without_times(doc: dict) -> dict:
    for t in doc["tasks"]:
        t.pop("elapsed_s")
    return doc


def test_results_do_not_depend_on_the_number_of_workers(tmp_path):
    """`h4 sweep table3 --seeds 0-3` with two workers and with one: identical sweep.json apart
    from the task times. Catches results gathered in completion order, and anything in a task
    seeded from the worker or shared between tasks. (In this process, `h4_here`: real Dask
    workers, forked from here as from an `h4` process; what the test is about is theirs.)"""
    docs = []
    for workers in ("2", "1"):
        out = tmp_path / f"w{workers}"
        # --no-dashboard: as in the interrupted sweep's test
        res = h4_here("sweep", "table3", "--seeds", "0-3", "--workers", workers,
                      "--no-dashboard", "--out", str(out))  # fmt: skip
        assert res.returncode == 0, res.stderr
        docs.append(_without_times(json.loads((out / "sweep.json").read_text())))
    assert docs[0] == docs[1]
    assert len(docs[0]["tasks"]) == 4
    assert docs[0]["tasks"][0]["results"]["iterations"] >= 1


def test_model_metrics_finds_models_by_list_or_by_name():
    """Per-model metrics from a `models` list (table4: `nominal` not in it) or, without one,
    from the calibration model names keying an object (compensation); other numbers are
    results of model `-`, the seed is not. Catches a model's numbers filed under the
    metric's name, `nominal` counted in table4's orderings, and the seed summarised."""
    from testbed.sweep_report import model_metrics

    table4 = {
        "seed": 3,
        "models": ["serial", "parallelogram"],
        "validation_true": {
            "nominal": {"position_mm": {"mean": 7.0}},
            "serial": {"position_mm": {"mean": 0.8}, "n": 90},
            "parallelogram": {"position_mm": {"mean": 0.3}, "n": 90},
        },
        "ratio_to_floor": {"serial": 27.0, "parallelogram": 8.7},
        "converged": {"serial": True},
    }
    m = model_metrics(table4)
    assert m["validation_true.position_mm.mean"] == {"serial": 0.8, "parallelogram": 0.3}
    assert m["ratio_to_floor"] == {"serial": 27.0, "parallelogram": 8.7}
    assert "converged" not in m and "seed" not in m
    compensation = {"errors": {"nominal": {"mean": 5.0}, "serial": {"mean": 0.6}},
                    "must_show": {"ratio to floor": 3.7, "ok": False}}  # fmt: skip
    m = model_metrics(compensation)
    assert m["errors.mean"] == {"nominal": 5.0, "serial": 0.6}
    assert m["must_show.ratio to floor"] == {"-": 3.7}
    assert "must_show.ok" not in m

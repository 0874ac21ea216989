"""The sweep's local workers (issue 29): forked from the sweep's process after it imported the
experiment, so a worker starts with the experiment's modules instead of importing them again
(10 s a worker on a busy machine), with one BLAS thread, a restarted worker forked too; and
the timeline execute reports. What a worker holds is read on the worker itself, before any
task, not timed (speed is benchmarks/bench_sweep.py's)."""

from __future__ import annotations

import io
import os
import signal
import sys
import time
from typing import Any

import pytest

import tests.sweep_experiments as probe
from testbed.cli import main
from testbed.sweep import TIMELINE, connect, execute
from testbed.sweep_spec import SweepSpec
from tests.test_sweep_trust import _listening

LOOPBACK = {"127.0.0.1", "::1"}


def _worker_state(dask_worker: Any) -> dict[str, Any]:
    """On a worker (client.run passes it as `dask_worker`): its pid, which of the sweep's
    modules it has, the mark the test left on the probe module in its own process, its BLAS
    libraries' thread counts and its profiler's periodic callbacks."""
    from threadpoolctl import threadpool_info

    mods = ("tests.sweep_experiments", "testbed.experiments", "testbed.simulate", "mujoco")
    probe_module = sys.modules.get("tests.sweep_experiments")
    return {
        "pid": os.getpid(),
        "modules": [m for m in mods if m in sys.modules],
        "mark": getattr(probe_module, "PARENT_MARK", None),
        "blas_threads": [lib["num_threads"] for lib in threadpool_info()],
        "sigint": getattr(signal.getsignal(signal.SIGINT), "__qualname__", None),
        "profiler": sorted(k for k in dask_worker.periodic_callbacks if "profile" in k),
    }


def _states(client: Any) -> list[dict[str, Any]]:
    return list(client.run(_worker_state).values())


def test_local_workers_start_forked_with_the_experiment_imported(monkeypatch):
    """Two workers, asked before any task: each has the probe experiment's module, the
    testbed and MuJoCo imported, and the very module object of this process (a mark set here
    after the import, which a worker that imported the module again would not have), one
    BLAS thread although this process allows two; a worker killed and restarted by its nanny
    is forked the same way; every socket of the cluster (no dashboard) is on loopback.
    Catches workers spawned (Dask's default: every worker imports the testbed again), the
    start method set only while the cluster starts, forked workers left with the parent's
    BLAS threads (two workers on two cores would each run two), workers running Dask's
    profiler (its 10 ms stack samples take the task's GIL: 3.5 % of a core a worker) and a
    listener on all interfaces."""
    from threadpoolctl import threadpool_limits

    monkeypatch.delenv("H4_SWEEP_START_METHOD", raising=False)
    mark = f"parent {os.getpid()} {time.time()}"
    monkeypatch.setattr(probe, "PARENT_MARK", mark, raising=False)
    with threadpool_limits(limits=2):
        cluster = connect(None, 2, 30.0, io.StringIO(), (probe.__name__,), dashboard=False)
        with cluster as client:
            states = _states(client)
            assert len(states) == 2
            listening = _listening(os.getpid())  # without the dashboard too: loopback only
            assert len(listening) >= 3 and {ip for ip, _ in listening} <= LOOPBACK, listening
            for state in states:
                assert state["modules"] == [probe.__name__, "testbed.experiments",
                                            "testbed.simulate", "mujoco"], state  # fmt: skip
                assert state["mark"] == mark, state
                assert state["blas_threads"] and set(state["blas_threads"]) == {1}, state
                assert state["sigint"] == "quiet_on_interrupt.<locals>.on_interrupt", state
                assert state["profiler"] == [], state
            killed = states[0]["pid"]
            os.kill(killed, signal.SIGKILL)  # its nanny starts another
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                answers = client.run(_worker_state, on_error="return").values()
                restarted = [a for a in answers if isinstance(a, dict) and a["pid"] != killed]
                if len(restarted) == 2:
                    break
                time.sleep(0.1)
            assert len(restarted) == 2, answers
            assert all(s["mark"] == mark and set(s["blas_threads"]) == {1} for s in restarted)
            assert all(s["profiler"] == [] for s in restarted), restarted


@pytest.mark.slow  # a spawned worker imports the testbed: 2 s quiet, 30 s at load 15
def test_spawned_workers_import_the_experiment_at_their_start(monkeypatch):
    """H4_SWEEP_START_METHOD=spawn (where fork is not the norm): the workers are new
    interpreters (no mark of this process) that have imported the experiment's module before
    any task (Dask's preload), with one BLAS thread. Catches the preload left out, which
    leaves the import to the first task."""
    monkeypatch.setenv("H4_SWEEP_START_METHOD", "spawn")
    monkeypatch.setattr(probe, "PARENT_MARK", "parent", raising=False)
    with connect(None, 1, 60.0, io.StringIO(), (probe.__name__,), dashboard=False) as client:
        [state] = _states(client)
    assert state["mark"] is None
    assert probe.__name__ in state["modules"] and "testbed.experiments" in state["modules"]
    assert set(state["blas_threads"]) == {1}
    assert state["profiler"] == [], state  # the profiler's config reaches a spawned worker


def test_a_sweep_reports_its_timeline_and_finds_its_module_imported(tmp_path, monkeypatch):
    """execute's timeline: every stage stamped, in order, and the tasks found their module
    already imported on their worker; sweep.json's tasks keep their fields (the workers'
    stamps are not written). Catches the experiment's module not passed to the cluster's
    preload (run_task then imports it) and the worker's stamps leaking into sweep.json."""
    monkeypatch.delenv("H4_SWEEP_START_METHOD", raising=False)
    spec = SweepSpec(probe.NAME, (0, 1), {}, {}, tmp_path / "sweep")
    timeline: dict[str, Any] = {}
    records = execute(spec, workers=1, stream=io.StringIO(), timeline=timeline, dashboard=False)
    stamps = [timeline[name] for name in TIMELINE]
    assert stamps == sorted(stamps), timeline
    assert timeline["preloaded"] is True
    assert [w["pid"] for w in timeline["workers"]] == [timeline["workers"][0]["pid"]] * 2
    assert all(0 <= w["thread_cpu_s"] <= w["cpu_s"] + 1e-3 for w in timeline["workers"])
    assert all(set(r) == {"seed", "grid", "run", "results", "error", "elapsed_s"} for r in records)
    assert [r["results"]["score"]["a"] for r in records] == [0.0, 1.0]


@pytest.mark.parametrize(
    ("env", "args", "message"),
    [
        ("forkserver", [], "H4_SWEEP_START_METHOD='forkserver': expected fork or spawn"),
        ("", ["--no-dashboard", "--scheduler", "tcp://127.0.0.1:1"], "--no-dashboard is for"),
        ("", ["--dashboard", "--scheduler", "tcp://127.0.0.1:1"], "--dashboard is for the local"),
        ("", ["--dashboard", "--no-dashboard"], "--dashboard and --no-dashboard: choose one"),
    ],
)
def test_a_bad_start_method_or_dashboard_option_is_one_line(tmp_path, capsys, monkeypatch, env,
                                                            args, message):  # fmt: skip
    """Exit 2, one line, nothing started or written. Catches an unknown start method passed
    on to Dask (its traceback) or quietly replaced."""
    monkeypatch.setenv("H4_SWEEP_START_METHOD", env)
    out = tmp_path / "sweep"
    code = main(["sweep", probe.NAME, "--seeds", "0", *args, "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_a_workers_ctrl_c_silences_its_dask_loggers_then_interrupts_as_before():
    """A terminal's Ctrl-C reaches the workers too; a worker whose scheduler has closed logs
    its failed heartbeat with a traceback unless its own loggers are silenced (seen under
    load). Catches the handler not installed, a logger left out, and a handler that swallows
    the interrupt instead of raising it as Python's did."""
    import logging

    from testbed.sweep_worker import QUIET_LOGGERS, quiet_on_interrupt

    before = signal.getsignal(signal.SIGINT)
    levels = {name: logging.getLogger(name).level for name in QUIET_LOGGERS}
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        quiet_on_interrupt()
        assert all(logging.getLogger(n).level == levels[n] for n in QUIET_LOGGERS)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the handler runs at the next bytecode; never reached
        assert sorted(QUIET_LOGGERS) == ["asyncio", "distributed", "tornado"]
        for name in QUIET_LOGGERS:
            assert logging.getLogger(name).level > logging.CRITICAL, name
    finally:
        signal.signal(signal.SIGINT, before)
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


def test_workers_that_hang_at_their_start_are_one_line_within_the_bound(monkeypatch):
    """A worker whose start never ends (a preload that waits for ever, as a forked worker
    stuck on a lock would): the cluster's start is a CalibError naming the sweep, the start
    method, the preload and the bound, after that bound and not for ever (Dask's own
    LocalCluster(n_workers=N) waits without one), and the hung worker is killed so that the
    cluster closes (Dask's close waits for a starting worker to be running). Run in a thread
    joined with a bound, so that a hang fails the test instead of stalling the suite.
    Catches the unbounded start and the close that waits for the hung worker."""
    import threading

    from calib.errors import CalibError
    from testbed.sweep import local_cluster

    monkeypatch.delenv("H4_SWEEP_START_METHOD", raising=False)
    outcome: dict[str, Any] = {}

    def start() -> None:
        try:
            with local_cluster(1, ("tests.hung_start",), dashboard=False, start_timeout=1.0):
                outcome["started"] = True
        except CalibError as exc:
            outcome["refused"] = str(exc)

    t0 = time.monotonic()
    thread = threading.Thread(target=start, daemon=True)
    thread.start()
    # the bound tells a hang (for ever) from a start refused after 1 s (2.6 s in all at a
    # load of 5): 120 s, not the old 30 s a loaded machine could come near, catches it alike
    thread.join(120.0)
    waited = time.monotonic() - t0
    assert not thread.is_alive(), "the cluster's start or close still waits after 120 s"
    assert outcome.get("refused") == (
        "h4 sweep (forked workers, preloading tests.hung_start): 0 of 1 local Dask workers "
        "running after 1 s (a worker hangs at its start); nothing was run"
    ), outcome
    assert waited >= 1.0, waited

"""A run frees its rerun recording streams (issue 29's loose end): rerun's Python bindings keep
every stream they made, each with a batcher and a forwarding thread, until the process ends,
so a sweep worker running table4 tasks gained 4 threads a task (its data stream and the
blueprint stream it sent: 38 threads after 8 tasks). These threads are rerun's own (Rust), not
Python's: `threading.active_count()` does not see them, so they are counted from
/proc/self/task by their names."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import rerun_bindings
from rerun.chunk import RrdReader

import tests.sweep_experiments as probe
from testbed.sweep import run_task

RERUN_THREADS = ("ChunkBatcher", "RecordingStream")  # their names, cut to 15 characters


def _rerun_threads() -> int:
    """How many of this process's threads are a rerun recording stream's."""
    count = 0
    for task in Path("/proc/self/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
        except OSError:  # ended meanwhile
            continue
        count += name.startswith(RERUN_THREADS)
    return count


def _settled(limit: int, within_s: float = 2.0) -> int:
    """The rerun thread count once it is at most `limit` (a dropped stream's threads are
    joined, so at once), or after within_s seconds."""
    deadline = time.monotonic() + within_s
    while (n := _rerun_threads()) > limit and time.monotonic() < deadline:
        time.sleep(0.05)
    return n


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts Linux's threads")
def test_a_task_leaves_no_recording_threads_and_a_complete_recording(tmp_path):
    """Three sweep tasks in this process, each logging entities and sending a blueprint as an
    experiment does, the second one failing after it logged: after each good one neither
    rerun's threads nor Python's are more than before the first, and each recording.rrd has
    its footer (complete, closed) and the entities logged. Catches a run that disconnects
    its stream but leaves rerun holding it (the leak), a stream of a failed run kept for
    good, and a release that comes before the flush (a recording cut short)."""
    before, python_before = _rerun_threads(), threading.active_count()
    runs = []
    for seed, fail in ((0, None), (1, 1), (2, None)):
        run_dir = tmp_path / f"seed-{seed}"
        options = {"record": 1, "fail_seed": fail} if fail is not None else {"record": 1}
        out = run_task(probe.__name__, probe.NAME, seed, options, str(run_dir))
        if fail is not None:
            assert out["error"] == f"RuntimeError: probe failure at seed {seed}", out
            assert not run_dir.exists()
            continue
        assert out["error"] is None, out
        assert _settled(before) <= before, (seed, _rerun_threads(), before)
        assert threading.active_count() <= python_before
        runs.append(run_dir / "recording.rrd")
    for rrd in runs:
        assert rerun_bindings.check_for_rrd_footer(str(rrd)), rrd
        entities = {c.entity_path.lstrip("/") for c in RrdReader(str(rrd)).stream().to_chunks()}
        assert set(probe.RECORDED) <= entities, (rrd, entities)


def _two_runs(out: str) -> None:
    """In the forked child: two recording tasks; their errors (None when they ran) to `out`."""
    import json

    errors = [
        run_task(probe.__name__, probe.NAME, seed, {"record": 1}, f"{out}-{seed}")["error"]
        for seed in (0, 1)
    ]
    Path(out).write_text(json.dumps(errors))


def test_a_run_in_a_process_forked_from_one_that_records_completes(tmp_path):
    """A sweep worker forked from a process that holds a stream has a copy of it without its
    threads, which rerun cannot flush (its release raises "Fork detected during flush"): the
    worker's runs still complete, with complete recordings. Catches the release failing every
    run of such a worker."""
    import json
    import multiprocessing

    import rerun as rr

    held = rr.RecordingStream("held", recording_id="held-by-the-parent")
    held.save(str(tmp_path / "held.rrd"))
    try:
        out = tmp_path / "errors.json"
        child = multiprocessing.get_context("fork").Process(target=_two_runs, args=(str(out),))
        child.start()
        child.join(60)
        assert child.exitcode == 0, child.exitcode
    finally:
        held.disconnect()
    assert json.loads(out.read_text()) == [None, None]
    for seed in (0, 1):
        assert rerun_bindings.check_for_rrd_footer(f"{out}-{seed}/recording.rrd")

"""`h4 sweep`: one experiment over a range of seeds and a grid of its options, as tasks on Dask
distributed (a LocalCluster on this machine, or the cluster at --scheduler).

Each task is one `h4 run` (testbed.experiments.runner.run_experiment) into its own run folder,
OUT/runs/<grid point>/seed-<S>/. The sweep folder OUT then holds

- sweep.json: {"experiment", "seeds", "grid", "options", "tasks": [{"seed", "grid", "run",
  "results", "error", "elapsed_s"}, ...]} in task order (grid point, then seed), `run` relative
  to OUT, `results` the run's results.json (null when the task failed, `error` says why);
- summary.md: per metric, model and grid point the mean, std and 95% interval over the seeds,
  and how often each ordering of the models (and each pair's order) holds;
- recording.rrd: the metrics against the grid point and the seed.

Started again with the same arguments, a sweep skips the tasks whose run folders are complete
and runs the rest (failed ones included). A task that fails is reported with its seed and
error and does not stop the others. Each task is seeded by its own seed alone, so the results
do not depend on the number of workers or the order the tasks run in.

The spec (its parsing, checks and the command's options) is testbed.sweep_spec, the outputs
(sweep.json, summary.md, recording.rrd) testbed.sweep_report; this module runs the tasks.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import importlib
import io
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from calib.errors import CalibError
from testbed.sweep_report import write_outputs
from testbed.sweep_spec import (
    DEFAULT_OUT,
    DEFAULT_TIMEOUT_S,
    RUN_FILES,
    SweepSpec,
    Task,
    check_own_folder,
    check_spec,
    parse_grid,
    parse_options,
    parse_seeds,
    point_slug,
)

LOOPBACK = "127.0.0.1"  # where the local cluster listens


def _config_matches(config: dict[str, Any], spec: SweepSpec, task: Task) -> bool:
    return (
        config.get("experiment") == spec.experiment
        and config.get("seed") == task.seed
        and config.get("options") == spec.task_options(task)
    )


def completed_results(spec: SweepSpec, task: Task) -> dict[str, Any] | None:
    """The results of the task's run folder when it is complete (every file of a run, and a
    config.json of this experiment, seed and options), None when there is none. A run folder
    of other arguments is a CalibError: the sweep folder is another sweep's."""
    run = spec.out / task.run
    if not run.is_dir():
        return None
    where = run / "config.json"
    try:
        config = json.loads(where.read_text())
        results = json.loads((run / "results.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None  # not a complete run (run_experiment writes its folder whole)
    if not all((run / f).is_file() for f in RUN_FILES):
        return None
    if not isinstance(config, dict) or not _config_matches(config, spec, task):
        raise CalibError(
            f"{where}: a run of other arguments than this sweep's (experiment "
            f"{spec.experiment}, seed {task.seed}, options {spec.task_options(task)}); "
            "use another --out"
        )
    return results if isinstance(results, dict) else {"value": results}


def _remove_stale_temporaries(spec: SweepSpec, tasks: Sequence[Task]) -> int:
    """run_experiment's temporary folders (.seed-S.*) left by a sweep or a worker killed
    mid-task (no task of this sweep runs when it is called); returns how many."""
    removed = 0
    for task in tasks:
        run = spec.out / task.run
        if run.parent.is_dir():
            for tmp in run.parent.glob(f".{run.name}.*"):
                shutil.rmtree(tmp, ignore_errors=True)
                removed += 1
    return removed


# ----------------------------------------------------------------------- the task itself


def run_task(
    module: str, experiment: str, seed: int, options: dict[str, Any], run_dir: str
) -> dict[str, Any]:
    """One task, on a worker: `h4 run` of `experiment` (registered by importing `module`)
    into run_dir. Returns {"results", "error", "elapsed_s", "worker"}; an exception of the
    experiment is the error (type and message), not raised. What the run prints goes to
    run_dir + ".log". "worker" says when (time.time()) the task (its seed) started, had its
    module imported and ended, in which process, whether the module was there already, and
    the CPU time over the task of the process (`cpu_s`: the worker's event loop too) and of
    the task's own thread (`thread_cpu_s`)."""
    started, cpu0, thread0 = time.time(), time.process_time(), time.thread_time()
    preloaded = module in sys.modules
    importlib.import_module(module)
    from testbed.experiments import run_experiment

    imported = time.time()
    log = io.StringIO()
    t0 = time.perf_counter()
    results: dict[str, Any] | None = None
    error: str | None = None
    try:
        with contextlib.redirect_stderr(log), contextlib.redirect_stdout(log):
            path = run_experiment(experiment, seed=seed, out=run_dir, **options)
        results = json.loads((path / "results.json").read_text())
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}".splitlines()[0]
        log.write(f"\nfailed: {error}\n")
    with contextlib.suppress(OSError):
        Path(run_dir + ".log").write_text(log.getvalue())
    elapsed = time.perf_counter() - t0
    worker = {"pid": os.getpid(), "seed": seed, "preloaded": preloaded, "started": started,
              "imported": imported, "ended": time.time(),
              "cpu_s": time.process_time() - cpu0,
              "thread_cpu_s": time.thread_time() - thread0}  # fmt: skip
    return {"results": results, "error": error, "elapsed_s": elapsed, "worker": worker}


# ----------------------------------------------------------------------------- progress


def progress_line(
    total: int, done: int, running: int, failed: int, skipped: int, left_s: float | None
) -> str:
    """`done/total done (k skipped), r running, f failed, time left` (done counts the
    skipped and the failed)."""
    parts = [f"{done}/{total} done"]
    if skipped:
        parts[0] += f" ({skipped} already complete)"
    parts += [f"{running} running", f"{failed} failed"]
    if done >= total:
        parts.append("finished")
    elif left_s is None:
        parts.append("time left: estimating")
    else:
        parts.append(f"time left ~{_duration(left_s)}")
    return ", ".join(parts)


def _duration(seconds: float) -> str:
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


HEARTBEAT_S = 30.0  # a log's progress line at least this often


@dataclass
class Progress:
    """The progress of a sweep on a terminal (one line rewritten in place) or a log (a line
    per finished task, and one every HEARTBEAT_S seconds while none finishes, so that a log
    never goes quiet for minutes)."""

    total: int
    skipped: int
    stream: TextIO
    started: float = field(default_factory=time.perf_counter)
    done: int = 0
    failed: int = 0
    running: int = 0
    _width: int = 0
    _logged: tuple[int, float] = (-1, 0.0)  # a log's last line: tasks done, when

    def __post_init__(self) -> None:
        self.done = self.skipped
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._logged = (self.done, time.perf_counter())

    def left_s(self) -> float | None:
        ran = self.done - self.skipped
        if ran == 0:
            return None
        return (time.perf_counter() - self.started) / ran * (self.total - self.done)

    def line(self) -> str:
        return progress_line(
            self.total, self.done, self.running, self.failed, self.skipped, self.left_s()
        )

    def show(self, force: bool = False) -> None:
        if self.tty:
            text = f"[sweep] {self.line()}"
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
            self.stream.flush()
        else:
            now = time.perf_counter()
            if force or self.done != self._logged[0] or now - self._logged[1] >= HEARTBEAT_S:
                print(f"[sweep] {self.line()}", file=self.stream, flush=True)
                self._logged = (self.done, now)

    def say(self, message: str) -> None:
        """A message on its own line (above the progress line on a terminal)."""
        if self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self._width = 0
        print(message, file=self.stream, flush=True)
        self.show()

    def finish(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


# ------------------------------------------------------------------------------ running


SCHEDULER_SCHEMES = ("tcp", "tls")
TLS_KEYS = ("distributed.comm.tls.ca-file", "distributed.comm.tls.client.cert")


def check_scheduler(address: str) -> str:
    """`address` when it is tcp://HOST:PORT or tls://HOST:PORT, else a CalibError in one
    line: Dask's other schemes (inproc, ucx, ws) and anything else are refused before any
    connection. What connecting to a scheduler means: docs/sweep-security.md."""
    from urllib.parse import urlsplit

    expected = "expected tcp://HOST:PORT or tls://HOST:PORT"
    scheme, sep, _ = address.partition("://")
    if not sep or scheme not in SCHEDULER_SCHEMES:
        what = f"the scheme {scheme}:// is not supported" if sep else "no scheme"
        raise CalibError(f"--scheduler {address!r}: {what} ({expected})")
    try:
        parts = urlsplit(address)
        port = parts.port
    except ValueError as exc:
        raise CalibError(f"--scheduler {address!r}: {exc} ({expected})") from None
    if not parts.hostname or port is None or parts.path not in ("", "/") or parts.query:
        raise CalibError(f"--scheduler {address!r}: {expected}")
    return address


def scheduler_security(address: str) -> Any:
    """The Dask Security for `address` (checked): none for tcp://, for tls:// Dask's TLS
    configuration (distributed.comm.tls.ca-file, .client.cert, .client.key: a Dask YAML or
    DASK_DISTRIBUTED__COMM__TLS__... variables), encryption required; a CalibError naming
    the keys when they are not set."""
    check_scheduler(address)
    if not address.startswith("tls://"):
        return None
    import dask
    from distributed import Security

    missing = [k for k in TLS_KEYS if not dask.config.get(k, None)]
    if missing:
        raise CalibError(
            f"--scheduler {address}: tls:// needs Dask's TLS configuration, and "
            f"{', '.join(missing)} {'is' if len(missing) == 1 else 'are'} not set (e.g. "
            "DASK_DISTRIBUTED__COMM__TLS__CA_FILE=ca.pem DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT"
            "=me.pem; docs/sweep-security.md)"
        )
    return Security(require_encryption=True)


def _loopback(address: str) -> bool:
    from urllib.parse import urlsplit

    host = urlsplit(address).hostname or ""
    return host in ("localhost", "::1") or host.startswith("127.")


@contextlib.contextmanager
def connect(
    scheduler: str | None,
    workers: int | None,
    timeout: float,
    stream: TextIO,
    preload: Sequence[str] = (),
    start_method: str | None = None,
    dashboard: bool = False,
) -> Iterator[Any]:
    """A dask.distributed Client: of the scheduler at `scheduler` (CalibError when it does
    not answer within `timeout` seconds), else of a new local cluster (local_cluster) whose
    workers have the modules `preload` imported before their first task, closed on
    leaving."""
    from distributed import Client

    if scheduler is not None:
        security = scheduler_security(scheduler)
        if scheduler.startswith("tcp://") and not _loopback(scheduler):
            print(
                f"[sweep] warning: --scheduler {scheduler}: tcp:// is neither encrypted nor "
                "authenticated, and a scheduler can run code in this process: use tls:// "
                "with Dask's TLS configuration (docs/sweep-security.md)",
                file=stream,
            )
        try:
            client = Client(scheduler, timeout=timeout, security=security)
        except (OSError, TimeoutError) as exc:
            raise CalibError(
                f"--scheduler {scheduler}: no Dask scheduler answered within {timeout:g} s "
                f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
            ) from None
        with client:
            yield client
        return
    local = local_cluster(workers, preload, start_method, dashboard)
    with local as cluster, Client(cluster) as client:
        try:
            yield client
        except BaseException:
            _quiet_shutdown()
            raise


# The local cluster's workers do not run Dask's statistical profiler: it samples the task's
# stack every 10 ms on the worker's event loop, taking the task's GIL each time, for the
# dashboard's Profile page. Measured (benchmarks/bench_side_by_side.py's machine, load 10):
# 5 % of a core per worker while its task sleeps, 1.5 % without it, i.e. 3.5 % of the
# sweep's capacity on a machine with as many cores as workers (docs/performance.md).
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}


@contextlib.contextmanager
def local_cluster(
    workers: int | None,
    preload: Sequence[str] = (),
    start_method: str | None = None,
    dashboard: bool = False,
    start_timeout: float | None = None,
) -> Iterator[Any]:
    """A LocalCluster of `workers` processes (default: one per core) with one thread each, on
    loopback only, with Dask's dashboard if `dashboard` (importing and starting bokeh's server is
    about 1 s of the sweep's start-up), closed on leaving. The workers are forked from this process
    (start_method "fork", Linux's default: testbed.sweep_worker.start_method) after it has imported
    the modules `preload`, so they start with them (and all this process had imported) instead of
    importing them again; spawned ("spawn"), Dask's preload imports them in each worker at its
    start. Either way testbed.sweep_worker.dask_setup runs in each worker before its first task. The
    start method and WORKER_CONFIG (no profiler) hold for the cluster's lifetime, so a worker the
    nanny restarts is forked too. Workers not all running within `start_timeout` seconds
    (None: its default bound) are a CalibError in one line
    (calib.fit.fold_workers.started_cluster)."""
    import logging

    import dask

    from calib.fit.fold_workers import started_cluster
    from testbed import sweep_worker

    method = start_method or sweep_worker.start_method()
    for name in preload:
        importlib.import_module(name)  # here, before the fork: the workers inherit them
    if method == "fork":
        from testbed.recording import release_recordings

        release_recordings()  # a forked worker can free no stream it inherits: let it inherit none
    n = workers or os.cpu_count() or 1
    with dask.config.set({**WORKER_CONFIG, "distributed.worker.multiprocessing-method": method}):
        cluster = started_cluster(
            n,
            f"h4 sweep ({method}ed workers, preloading {', '.join(preload) or 'nothing'})",
            start_timeout,
            threads_per_worker=1,
            processes=True,
            # loopback only: the scheduler, the workers and the dashboard take no
            # connection from another machine (a scheduler runs what it is sent:
            # docs/sweep-security.md)
            host=LOOPBACK,
            dashboard_address=f"{LOOPBACK}:8787" if dashboard else None,
            silence_logs=logging.ERROR,
            preload=[*preload, __name__, sweep_worker.__name__],
        )
        with cluster as local:
            yield local


def _quiet_shutdown() -> None:
    """Nothing more from Dask's loggers: a Ctrl-C closes the cluster while its tasks run, and
    its nannies log each cancelled close as an ERROR with a traceback (issue 24 #12), where
    the user should read the sweep's one line and "h4: interrupted" alone."""
    from testbed.sweep_worker import silence_dask_loggers

    silence_dask_loggers()


def _dashboard(client: Any, wanted: bool) -> str:
    if not wanted:
        return "no dashboard (--dashboard to have one)"
    try:
        import bokeh  # noqa: F401  (the dashboard is served only with bokeh)
    except ImportError:
        return "no dashboard (pip install 'bokeh>=3.1' to have one)"
    return f"dashboard: {client.dashboard_link}"


def execute(
    spec: SweepSpec,
    scheduler: str | None = None,
    workers: int | None = None,
    timeout: float = DEFAULT_TIMEOUT_S,
    stream: TextIO | None = None,
    timeline: dict[str, Any] | None = None,
    start_method: str | None = None,
    dashboard: bool = False,
) -> list[dict[str, Any]]:
    """Run the sweep's tasks that are not complete yet and write sweep.json, summary.md and
    recording.rrd; returns the task records (sweep.json's tasks). Bad arguments and a
    scheduler that does not answer raise CalibError before any task starts. `timeline`, when
    given, is filled with when each stage ended (TIMELINE, time.time()), "preloaded" (whether
    every task found its module imported) and "workers" (run_task's "worker" of each task
    that ran); `start_method` and `dashboard`: local_cluster's."""
    from testbed.experiments import EXPERIMENTS

    stamps = timeline if timeline is not None else {}
    stamps["start"] = time.time()
    stream = stream or sys.stderr  # the stderr of the call, not of the import
    check_spec(spec)
    check_own_folder(spec.out)
    module = EXPERIMENTS[spec.experiment].func.__module__
    tasks = spec.tasks()
    records: dict[int, dict[str, Any]] = {}
    for i, task in enumerate(tasks):
        results = completed_results(spec, task)
        if results is not None:
            records[i] = _record(task, results, None, None)
    todo = [i for i in range(len(tasks)) if i not in records]
    progress = Progress(len(tasks), len(records), stream)
    _say_removed(progress, _remove_stale_temporaries(spec, tasks), "a killed run")
    if todo:
        cluster = connect(scheduler, workers, timeout, stream, (module,), start_method, dashboard)
        with cluster as client:
            stamps["cluster_up"] = time.time()
            (spec.out / "runs").mkdir(parents=True, exist_ok=True)
            n = len(client.scheduler_info().get("workers", {}))
            where = f"the cluster at {scheduler}" if scheduler else "a local cluster"
            progress.say(
                f"[sweep] {spec.experiment}: {len(todo)} tasks to run on {where} of {n} "
                f"worker{'s' if n != 1 else ''} ({len(records)} already complete); "
                f"{_dashboard(client, dashboard)}"
            )
            ran = _run_all(client, spec, module, tasks, todo, records, progress)
            stamps["last_result"] = time.time()
        stamps["cluster_closed"] = time.time()
        _stamp_tasks(stamps, ran)
        # a worker killed mid-task leaves its temporary folder; Dask ran the task again
        _say_removed(progress, _remove_stale_temporaries(spec, tasks), "a killed worker")
    else:
        progress.say(f"[sweep] {spec.experiment}: all {len(tasks)} tasks already complete")
    progress.show(force=True)
    progress.finish()
    ordered = [records[i] for i in range(len(tasks))]
    write_outputs(spec, ordered)
    stamps["written"] = time.time()
    return ordered


# the stages of a sweep that execute's `timeline` stamps, in order (benchmarks/bench_sweep.py)
TIMELINE = ("start", "cluster_up", "first_task_started", "first_task_imported", "last_result",
            "cluster_closed", "written")  # fmt: skip


def _stamp_tasks(stamps: dict[str, Any], ran: list[dict[str, Any]]) -> None:
    """The first task's start and end of imports on its worker, from run_task's "worker"s."""
    if ran:
        first = min(ran, key=lambda w: w["started"])
        stamps["first_task_started"] = first["started"]
        stamps["first_task_imported"] = first["imported"]
        stamps["preloaded"] = all(w["preloaded"] for w in ran)
    stamps["workers"] = ran


def _say_removed(progress: Progress, removed: int, by: str) -> None:
    if removed:
        progress.say(
            f"[sweep] removed {removed} temporary run folder{'s' if removed != 1 else ''} "
            f"left by {by} (.seed-*)"
        )


def _record(
    task: Task, results: dict[str, Any] | None, error: str | None, elapsed: float | None
) -> dict[str, Any]:
    rec: dict[str, Any] = {"seed": task.seed, "grid": task.grid, "run": task.run}
    rec["results"] = results
    rec["error"] = error
    rec["elapsed_s"] = elapsed
    return rec


def _run_all(
    client: Any,
    spec: SweepSpec,
    module: str,
    tasks: list[Task],
    todo: list[int],
    records: dict[int, dict[str, Any]],
    progress: Progress,
) -> list[dict[str, Any]]:
    """Submit the tasks `todo` and collect them into `records` as they finish, showing the
    progress; a failed task is said at once. Cancels what is left on an interrupt. Returns
    the "worker" of each task that ran (run_task's)."""
    stamp = dt.datetime.now().strftime("%Y%m%d%H%M%S%f")
    futures = {}
    for i in todo:
        task = tasks[i]
        run_dir = str((spec.out / task.run).resolve())
        key = f"h4-sweep-{spec.experiment}-{point_slug(task.grid)}-seed-{task.seed}-{stamp}"
        futures[i] = client.submit(
            run_task,
            module,
            spec.experiment,
            task.seed,
            spec.task_options(task),
            run_dir,
            key=key,
            pure=False,
        )
    keys = {f.key for f in futures.values()}
    pending = dict(futures)
    ran: list[dict[str, Any]] = []
    try:
        while pending:
            for i, fut in list(pending.items()):
                if not fut.done():
                    continue
                del pending[i]
                out = _outcome(fut)
                if out.get("worker"):
                    ran.append(out["worker"])
                records[i] = _record(tasks[i], out["results"], out["error"], out["elapsed_s"])
                progress.done += 1
                if out["error"] is not None:
                    progress.failed += 1
                    where = f" at {tasks[i].grid}" if tasks[i].grid else ""
                    progress.say(f"[sweep] seed {tasks[i].seed}{where} failed: {out['error']}")
            progress.running = _running(client, keys)
            progress.show()
            if pending:  # until a task ends (at once, not at the next tick), or a tick
                _wait_for_one(list(pending.values()), POLL_S)
    except BaseException as exc:
        client.cancel(list(pending.values()))
        if isinstance(exc, KeyboardInterrupt):
            progress.say(
                f"[sweep] interrupted with {progress.done} of {progress.total} tasks done: the "
                "same command runs the rest"
            )
        progress.finish()
        raise
    return ran


POLL_S = 0.25  # the progress line's tick while no task ends


def _wait_for_one(futures: list[Any], timeout: float) -> None:
    """Return when one of `futures` is done or after `timeout` seconds."""
    from distributed import wait

    with contextlib.suppress(TimeoutError):
        wait(futures, timeout=timeout, return_when="FIRST_COMPLETED")


def _outcome(fut: Any) -> dict[str, Any]:
    """run_task's answer, or the error of a task that died (its worker lost, say)."""
    try:
        out = fut.result()
    except Exception as exc:
        return {"results": None, "error": f"{type(exc).__name__}: {exc}", "elapsed_s": None}
    return dict(out)


def _running(client: Any, keys: set[str]) -> int:
    try:
        processing = client.processing()
    except Exception:  # the count is cosmetic; the scheduler may be busy
        return 0
    return sum(1 for ks in processing.values() for k in ks if k in keys)


def spec_from_args(args: argparse.Namespace) -> SweepSpec:
    seeds = parse_seeds(args.seeds)
    grid = parse_grid(args.grid)
    options = parse_options(args.option)
    if args.quick:
        options["quick"] = True
    if args.workers is not None and args.workers < 1:
        raise CalibError(f"--workers must be at least 1, got {args.workers}")
    if args.workers is not None and args.scheduler is not None:
        raise CalibError("--workers is for the local cluster; with --scheduler the cluster's run")
    if args.dashboard and args.no_dashboard:
        raise CalibError("--dashboard and --no-dashboard: choose one")
    for flag in ("dashboard", "no_dashboard"):
        if getattr(args, flag) and args.scheduler is not None:
            name = "--" + flag.replace("_", "-")
            raise CalibError(f"{name} is for the local cluster; --scheduler has its own")
    if args.scheduler is not None:
        scheduler_security(args.scheduler)  # a bad address or TLS set-up: before anything
    else:
        from testbed.sweep_worker import start_method

        start_method()  # a bad H4_SWEEP_START_METHOD: before anything too
    if not (args.timeout > 0 and math.isfinite(args.timeout)):
        raise CalibError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    if args.out:
        out = Path(args.out)
    else:
        name = f"{args.experiment}-seeds-{seeds[0]}-{seeds[-1]}"
        if grid:
            name += "-" + "-".join(grid)
        out = DEFAULT_OUT / name
    spec = SweepSpec(args.experiment, seeds, grid, options, out, tuple(args.metric))
    check_spec(spec)
    if out.exists() and not out.is_dir():
        raise CalibError(f"--out {out}: exists and is not a folder")
    check_own_folder(out)
    return spec


def run(args: argparse.Namespace) -> None:
    """`h4 sweep`: CalibError on bad input (nothing started) and when a task failed (after
    all the others ran and the outputs were written)."""
    spec = spec_from_args(args)
    records = execute(spec, args.scheduler, args.workers, args.timeout, dashboard=args.dashboard)
    failed = [r for r in records if r["error"] is not None]
    print(f"wrote {spec.out}/sweep.json, summary.md, recording.rrd ({len(records)} tasks)")
    if failed:
        first = failed[0]
        raise CalibError(
            f"{len(failed)} of {len(records)} tasks failed (first: seed {first['seed']}"
            f"{' at ' + json.dumps(first['grid']) if first['grid'] else ''}: {first['error']});"
            " run the same command again to retry them"
        )

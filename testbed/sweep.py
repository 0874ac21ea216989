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
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import fnmatch
import hashlib
import importlib
import io
import itertools
import json
import math
import os
import re
import shutil
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from calib.data.dataset import atomic_write_text
from calib.errors import CalibError
from calib.fit.statistics import (
    complete_count,
    mean_interval,
    ordering_frequencies,
    pairwise_frequencies,
)

DEFAULT_TIMEOUT_S = 10.0  # how long a --scheduler gets to answer
DEFAULT_OUT = Path("runs") / "sweeps"
RUN_FILES = ("config.json", "results.json", "summary.md", "recording.rrd")
LEVEL = 0.95  # of the confidence intervals in summary.md
LOOPBACK = "127.0.0.1"  # where the local cluster listens

# ------------------------------------------------------------------------------ the spec


@dataclass(frozen=True)
class Task:
    """One run of the sweep: its seed, its grid point (option -> value) and its run folder
    relative to the sweep folder."""

    seed: int
    grid: dict[str, Any]
    run: str


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs: `experiment` for every seed and every point of `grid` (option ->
    the values it takes; points are the product in the keys' order), with the fixed
    `options` besides, into the sweep folder `out`. `metrics`: the result paths summary.md
    reports (fnmatch patterns; empty: each model's mean errors and its scalar results)."""

    experiment: str
    seeds: tuple[int, ...]
    grid: dict[str, list[Any]]
    options: dict[str, Any]
    out: Path
    metrics: tuple[str, ...] = ()

    def points(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        return [dict(zip(keys, vs)) for vs in itertools.product(*self.grid.values())]

    def tasks(self) -> list[Task]:
        return [
            Task(seed, point, f"runs/{point_slug(point)}/seed-{seed}")
            for point in self.points()
            for seed in self.seeds
        ]

    def task_options(self, task: Task) -> dict[str, Any]:
        return {**self.options, **task.grid}


_SAFE = r"[A-Za-z0-9_.=,+-]"


def _value_text(value: Any) -> str:
    """A grid value as written in a folder name: a string bare (as --grid takes it), where
    --grid would read it back as that string, anything else as JSON."""
    if isinstance(value, str) and value and parse_value(value) == value:
        return value
    return json.dumps(value, separators=(",", ":"))


def point_slug(point: dict[str, Any]) -> str:
    """A grid point as a folder name (and Dask key): `default` for none, else key=value
    joined by `,`. Where a character had to be replaced (a path's `/`, a quote), a hash of
    the point follows, so that two points never share a folder: `robot=/a/h4.toml` and
    `robot=/a_h4.toml` read alike but are different robots."""
    if not point:
        return "default"
    text = ",".join(f"{k}={_value_text(v)}" for k, v in point.items())
    slug = re.sub(f"[^{_SAFE[1:-1]}]", "_", text)
    if slug != text:
        exact = json.dumps(point, sort_keys=True, separators=(",", ":"))
        slug += "-" + hashlib.sha256(exact.encode()).hexdigest()[:10]
    return slug


def parse_seeds(text: str) -> tuple[int, ...]:
    """`A-B` (inclusive), `A`, or a comma-separated list of those: the seeds, in order, each
    once. Raises CalibError on anything else or when no seed is left."""
    seeds: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if m is None:
            raise CalibError(f"--seeds {text!r}: expected A-B, A or a list of them (e.g. 0-9)")
        a = int(m.group(1))
        b = a if m.group(2) is None else int(m.group(2))
        if b < a:
            raise CalibError(f"--seeds {text!r}: the range {a}-{b} is empty")
        seeds += [s for s in range(a, b + 1) if s not in seeds]
    if not seeds:  # pragma: no cover - every part matched holds a seed
        raise CalibError(f"--seeds {text!r}: no seed")
    return tuple(seeds)


def parse_value(text: str) -> Any:
    """An option value: JSON where it parses (3, 0.5, true, [1, 2]), else the text."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_grid(pairs: Sequence[str]) -> dict[str, list[Any]]:
    """`KEY=V1,V2,...` pairs -> key -> values (each read as `parse_value`)."""
    grid: dict[str, list[Any]] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        key = key.strip()
        values = [v.strip() for v in text.split(",")]
        if not sep or not key or not all(values):
            raise CalibError(f"--grid {pair!r}: expected KEY=V1,V2,... with no empty value")
        if key in grid:
            raise CalibError(f"--grid {pair!r}: {key} is already on the grid")
        parsed = [parse_value(v) for v in values]
        for i, v in enumerate(parsed):
            if v in parsed[:i]:
                raise CalibError(f"--grid {pair!r}: the value {values[i]} twice")
        grid[key] = parsed
    return grid


def parse_options(pairs: Sequence[str]) -> dict[str, Any]:
    """`KEY=VALUE` pairs (as `h4 run --option`)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key.strip():
            raise CalibError(f"--option {pair!r}: expected KEY=VALUE")
        out[key.strip()] = parse_value(text)
    return out


def check_spec(spec: SweepSpec) -> None:
    """Unknown experiment, option or grid key, or a key both fixed and on the grid: a
    CalibError naming it (before anything starts)."""
    from testbed.experiments import EXPERIMENTS

    if spec.experiment not in EXPERIMENTS:
        raise CalibError(
            f"unknown experiment {spec.experiment!r} (experiments: {', '.join(EXPERIMENTS)})"
        )
    valid = EXPERIMENTS[spec.experiment].options
    for flag, keys in (("--grid", list(spec.grid)), ("--option", list(spec.options))):
        for key in keys:
            if key not in valid:
                names = ", ".join(valid) if valid else "none"
                raise CalibError(
                    f"experiment {spec.experiment}: unknown option {key!r} in {flag} "
                    f"(options: {names})"
                )
    both = sorted(set(spec.grid) & set(spec.options))
    if both:
        raise CalibError(f"option {both[0]!r} is both fixed (--option) and on the --grid")
    slugs: dict[str, dict[str, Any]] = {}
    for point in spec.points():
        other = slugs.setdefault(point_slug(point), point)
        if other != point:  # pragma: no cover - the hash keeps them apart
            raise CalibError(f"--grid: the points {other} and {point} share a folder name")


# ------------------------------------------------------------------ run folders, resuming


def check_own_folder(out: Path) -> None:
    """A CalibError when `out` holds anything but a sweep's own files: a sweep writes its
    sweep.json, summary.md and recording.rrd there and its run folders under runs/, and must
    never replace another command's files (an `h4 run` folder's summary.md, say). The sweep's
    own folder is one that does not exist yet, is empty, holds a sweep.json, or holds only
    runs/ (a sweep interrupted before its first sweep.json)."""
    if not out.is_dir():
        return
    names = sorted(p.name for p in out.iterdir())
    if not names or "sweep.json" in names or names == ["runs"]:
        return
    foreign = [n for n in names if n != "runs"]
    raise CalibError(
        f"--out {out}: not a sweep folder (it holds {', '.join(foreign[:4])}"
        f"{', ...' if len(foreign) > 4 else ''} and no sweep.json); a sweep writes its files "
        "only into an empty or new folder or one of its own: use another --out"
    )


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
    into run_dir. Returns {"results", "error", "elapsed_s"}; an exception of the experiment is
    the error (type and message), not raised. What the run prints goes to run_dir + ".log"."""
    importlib.import_module(module)
    from testbed.experiments import run_experiment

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
    return {"results": results, "error": error, "elapsed_s": time.perf_counter() - t0}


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
    scheduler: str | None, workers: int | None, timeout: float, stream: TextIO
) -> Iterator[Any]:
    """A dask.distributed Client: of the scheduler at `scheduler` (CalibError when it does
    not answer within `timeout` seconds), else of a new LocalCluster of `workers` processes
    with one thread each, closed on leaving."""
    import logging

    from distributed import Client, LocalCluster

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
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "port 8787 is in use": another port is taken
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            # loopback only: the scheduler, the workers and the dashboard take no connection
            # from another machine (a scheduler runs what it is sent: docs/sweep-security.md)
            host=LOOPBACK,
            dashboard_address=f"{LOOPBACK}:8787",
            silence_logs=logging.ERROR,
        )
    with cluster, Client(cluster) as client:
        try:
            yield client
        except BaseException:
            _quiet_shutdown()
            raise


def _quiet_shutdown() -> None:
    """Nothing more from Dask's loggers: a Ctrl-C closes the cluster while its tasks run, and
    its nannies log each cancelled close as an ERROR with a traceback (issue 24 #12), where
    the user should read the sweep's one line and "h4: interrupted" alone."""
    import logging

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def _dashboard(client: Any) -> str:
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
) -> list[dict[str, Any]]:
    """Run the sweep's tasks that are not complete yet and write sweep.json, summary.md and
    recording.rrd; returns the task records (sweep.json's tasks). Bad arguments and a
    scheduler that does not answer raise CalibError before any task starts."""
    from testbed.experiments import EXPERIMENTS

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
        with connect(scheduler, workers, timeout, stream) as client:
            (spec.out / "runs").mkdir(parents=True, exist_ok=True)
            n = len(client.scheduler_info().get("workers", {}))
            where = f"the cluster at {scheduler}" if scheduler else "a local cluster"
            progress.say(
                f"[sweep] {spec.experiment}: {len(todo)} tasks to run on {where} of {n} "
                f"worker{'s' if n != 1 else ''} ({len(records)} already complete); "
                f"{_dashboard(client)}"
            )
            _run_all(client, spec, module, tasks, todo, records, progress)
        # a worker killed mid-task leaves its temporary folder; Dask ran the task again
        _say_removed(progress, _remove_stale_temporaries(spec, tasks), "a killed worker")
    else:
        progress.say(f"[sweep] {spec.experiment}: all {len(tasks)} tasks already complete")
    progress.show(force=True)
    progress.finish()
    ordered = [records[i] for i in range(len(tasks))]
    write_outputs(spec, ordered)
    return ordered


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
) -> None:
    """Submit the tasks `todo` and collect them into `records` as they finish, showing the
    progress; a failed task is said at once. Cancels what is left on an interrupt."""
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
    try:
        while pending:
            for i, fut in list(pending.items()):
                if not fut.done():
                    continue
                del pending[i]
                out = _outcome(fut)
                records[i] = _record(tasks[i], out["results"], out["error"], out["elapsed_s"])
                progress.done += 1
                if out["error"] is not None:
                    progress.failed += 1
                    where = f" at {tasks[i].grid}" if tasks[i].grid else ""
                    progress.say(f"[sweep] seed {tasks[i].seed}{where} failed: {out['error']}")
            progress.running = _running(client, keys)
            progress.show()
            if pending:
                time.sleep(0.25)
    except BaseException as exc:
        client.cancel(list(pending.values()))
        if isinstance(exc, KeyboardInterrupt):
            progress.say(
                f"[sweep] interrupted with {progress.done} of {progress.total} tasks done: the "
                "same command runs the rest"
            )
        progress.finish()
        raise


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


# ------------------------------------------------------------------------------ outputs


def write_outputs(spec: SweepSpec, records: list[dict[str, Any]]) -> None:
    """sweep.json, summary.md and recording.rrd in the sweep folder (each written whole)."""
    spec.out.mkdir(parents=True, exist_ok=True)
    doc = {
        "experiment": spec.experiment,
        "seeds": list(spec.seeds),
        "grid": spec.grid,
        "options": spec.options,
        "tasks": records,
    }
    atomic_write_text(spec.out / "sweep.json", json.dumps(doc, indent=2) + "\n")
    table = metric_table(spec, records)
    atomic_write_text(spec.out / "summary.md", summary_markdown(spec, records, table))
    write_recording(spec, records, table)


def _models_of(results: dict[str, Any]) -> list[str]:
    """The results' `models` list, else the calibration models (and `nominal`) that key any
    of its top-level objects."""
    models = results.get("models")
    if isinstance(models, list) and models and all(isinstance(m, str) for m in models):
        return models
    from calib.fit.models import MODELS

    known = {"nominal", *MODELS}
    found: list[str] = []
    for value in results.values():
        if isinstance(value, dict):
            found += [k for k in value if k in known and k not in found]
    return found


def model_metrics(results: dict[str, Any]) -> dict[str, dict[str, float]]:
    """metric -> model -> value of one run's results: every numeric leaf under
    `results[KEY][MODEL]` is the metric `KEY.rest.of.path` of MODEL (models: `_models_of`);
    the numeric leaves of the other keys (to two levels; not the seed) are metrics of the one
    model `-`."""
    out: dict[str, dict[str, float]] = {}
    models = _models_of(results)
    for key, value in results.items():
        if isinstance(value, dict) and any(m in value for m in models):
            for model in models:
                if model in value:
                    for path, v in _leaves(value[model], key):
                        out.setdefault(path, {})[model] = v
        elif key != "seed":
            for path, v in _leaves(value, key, depth=1):
                out.setdefault(path, {})["-"] = v
    return out


def _leaves(value: Any, prefix: str, depth: int = 4) -> Iterator[tuple[str, float]]:
    if isinstance(value, bool) or depth < 0:
        return
    if isinstance(value, int | float):
        if math.isfinite(value):
            yield prefix, float(value)
        return
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _leaves(v, f"{prefix}.{k}" if prefix else str(k), depth - 1)


def _headline(metric: str, models: Iterable[str]) -> bool:
    """The default metrics of summary.md: a model's scalar result (KEY) or its mean errors
    (KEY.what.mean); of results without a model, those to two levels too."""
    parts = metric.split(".")
    if list(models) == ["-"] and len(parts) == 2:
        return True
    return len(parts) == 1 or (len(parts) == 3 and parts[-1] == "mean")


MetricTable = dict[str, dict[str, dict[str, list[float | None]]]]


def metric_table(spec: SweepSpec, records: list[dict[str, Any]]) -> MetricTable:
    """metric -> grid point slug -> model -> values in seed order (None where the task failed
    or lacks it), for the metrics summary.md reports."""
    per_task = [model_metrics(r["results"]) if r["results"] else {} for r in records]
    names: list[str] = []
    for m in per_task:
        names += [k for k in m if k not in names]
    if spec.metrics:
        names = [n for n in names if any(fnmatch.fnmatchcase(n, p) for p in spec.metrics)]
    else:
        names = [n for n in names if _headline(n, _models_in(per_task, n))]
    table: MetricTable = {}
    for name in names:
        models = _models_in(per_task, name)
        by_point: dict[str, dict[str, list[float | None]]] = {}
        for point in spec.points():
            slug = point_slug(point)
            rows = [(r, m) for r, m in zip(records, per_task) if r["grid"] == point]
            by_point[slug] = {
                model: [m.get(name, {}).get(model) for _, m in rows] for model in models
            }
        values = {v for m in by_point.values() for vs in m.values() for v in vs if v is not None}
        if spec.metrics or len(values) > 1:  # by default, no constants (the inputs' masses)
            table[name] = by_point
    return table


def _models_in(per_task: list[dict[str, dict[str, float]]], metric: str) -> list[str]:
    models: list[str] = []
    for m in per_task:
        models += [k for k in m.get(metric, {}) if k not in models]
    return models


def _fmt(v: float) -> str:
    return "—" if not math.isfinite(v) else f"{v:.4g}"


def summary_markdown(spec: SweepSpec, records: list[dict[str, Any]], table: MetricTable) -> str:
    """summary.md: what ran, then per metric its statistics per grid point and model and,
    with several models, how often each ordering and each pair's order holds. Metrics of
    experiments without models go in one table."""
    lines = _summary_head(spec, records)
    single = {m: t for m, t in table.items() if all(list(v) == ["-"] for v in t.values())}
    if single:
        lines += ["", "## Results", ""]
        lines += ["| result | grid point | seeds | mean | std | 95% interval |"]
        lines += ["|---|---|---:|---:|---:|---|"]
        for metric, by_point in single.items():
            for slug, models in by_point.items():
                lines.append(f"| {metric} | {slug} | {_stats_cells(models['-'])} |")
    for metric, by_point in table.items():
        if metric in single:
            continue
        lines += ["", f"## {metric}", ""]
        lines += ["| grid point | model | seeds | mean | std | 95% interval |"]
        lines += ["|---|---|---:|---:|---:|---|"]
        for slug, models in by_point.items():
            for model, values in models.items():
                lines.append(f"| {slug} | {model} | {_stats_cells(values)} |")
        for slug, models in by_point.items():
            if len(models) > 1:
                lines += _ordering_lines(slug, models)
    return "\n".join(lines) + "\n"


def _summary_head(spec: SweepSpec, records: list[dict[str, Any]]) -> list[str]:
    failed = [r for r in records if r["error"] is not None]
    seeds = spec.seeds
    contiguous = seeds == tuple(range(seeds[0], seeds[-1] + 1))
    lines = [
        f"# Sweep: {spec.experiment}",
        "",
        f"- seeds: {len(seeds)} ("
        + (f"{seeds[0]}–{seeds[-1]}" if contiguous else ", ".join(map(str, seeds)))
        + ")",
        f"- grid: {json.dumps(spec.grid) if spec.grid else 'none'}",
        f"- fixed options: {json.dumps(spec.options) if spec.options else 'none'}",
        f"- tasks: {len(records)}, {len(records) - len(failed)} complete, {len(failed)} failed",
        f"- intervals: {LEVEL:.0%} confidence interval of the mean over the seeds (Student t)",
        "- orderings: smallest value first, over the seeds where every model has a value",
    ]
    for r in failed:
        at = f" at {json.dumps(r['grid'])}" if r["grid"] else ""
        lines.append(f"  - failed: seed {r['seed']}{at}: {r['error']}")
    return lines


def _stats_cells(values: list[float | None]) -> str:
    iv = mean_interval(values, LEVEL)
    span = "—" if not math.isfinite(iv.low) else f"{_fmt(iv.low)} – {_fmt(iv.high)}"
    return f"{iv.n} | {_fmt(iv.mean)} | {_fmt(iv.std)} | {span}"


def _ordering_lines(slug: str, models: dict[str, list[float | None]]) -> list[str]:
    n = complete_count(models)
    lines = ["", f"Orderings at {slug} ({n} seeds):", ""]
    lines += ["| ordering (smallest first) | seeds |", "|---|---:|"]
    for order, count in ordering_frequencies(models):
        lines.append(f"| {' < '.join(order)} | {count} of {n} |")
    pairs = pairwise_frequencies(models)
    names = list(models)
    lines += ["", "| seeds where the row is below the column | " + " | ".join(names) + " |"]
    lines += ["|---|" + "---:|" * len(names)]
    for a in names:
        cells = ["" if a == b else str(pairs[(a, b)]) for b in names]
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    return lines


def write_recording(spec: SweepSpec, records: list[dict[str, Any]], table: MetricTable) -> None:
    """recording.rrd: per metric and model, the mean and interval on the `grid_point`
    timeline (the index of the point in summary.md's order) and every seed's value on the
    `seed` timeline, one series per grid point; the grid points as a markdown table."""
    import rerun as rr

    from testbed.recording import entity_name, log_markdown

    rec = rr.RecordingStream("h4_sweep", recording_id=f"sweep-{spec.experiment}")
    tmp = spec.out / ".recording.rrd.tmp"
    rec.save(str(tmp))
    points = [point_slug(p) for p in spec.points()]
    log_markdown(
        rec,
        "grid",
        "| grid_point | options |\n|---:|---|\n"
        + "\n".join(f"| {i} | {s} |" for i, s in enumerate(points)),
    )
    for metric, by_point in table.items():
        base = "metrics/" + "/".join(entity_name(p) for p in metric.split("."))
        for i, slug in enumerate(points):
            rec.set_time("grid_point", sequence=i)
            for model, values in by_point[slug].items():
                iv = mean_interval(values, LEVEL)
                path = f"{base}/{entity_name(model)}"
                for what, v in (("mean", iv.mean), ("low", iv.low), ("high", iv.high)):
                    if math.isfinite(v):
                        rec.log(f"{path}/{what}", rr.Scalars(v))
        rec.reset_time()
        for slug in points:
            for model, values in by_point[slug].items():
                for seed, value in zip(spec.seeds, values):
                    if value is not None:
                        rec.set_time("seed", sequence=seed)
                        rec.log(f"seeds/{base}/{entity_name(model)}/{slug}", rr.Scalars(value))
        rec.reset_time()
    rec.flush()
    rec.disconnect()
    tmp.replace(spec.out / "recording.rrd")


# --------------------------------------------------------------------------------- CLI


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", help="experiment name (h4 run --list)")
    p.add_argument("--seeds", required=True, help="seeds A-B (inclusive), e.g. 0-9")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="an experiment option and the values it takes (repeatable: the product)",
    )
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an experiment option the same for every task (repeatable)",
    )
    p.add_argument("--quick", action="store_true", help="the experiment's smaller run")
    p.add_argument(
        "--scheduler",
        help="address of a running Dask scheduler (tcp://HOST:8786, or tls:// with Dask's TLS "
        "configuration: docs/sweep-security.md); default: a local cluster",
    )
    p.add_argument("--workers", type=int, help="local cluster's worker processes (default: cores)")
    p.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        help="seconds the --scheduler gets to answer",
    )
    p.add_argument(
        "--metric",
        action="append",
        default=[],
        help="a result path for summary.md, e.g. 'validation_true.position_mm.mean' (fnmatch "
        "patterns; repeatable; default: each model's mean errors and scalar results)",
    )
    p.add_argument(
        "--out", help="sweep folder (default runs/sweeps/<experiment>-seeds-A-B[-grid keys])"
    )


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
    if args.scheduler is not None:
        scheduler_security(args.scheduler)  # a bad address or TLS set-up: before anything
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
    records = execute(spec, args.scheduler, args.workers, args.timeout)
    failed = [r for r in records if r["error"] is not None]
    print(f"wrote {spec.out}/sweep.json, summary.md, recording.rrd ({len(records)} tasks)")
    if failed:
        first = failed[0]
        raise CalibError(
            f"{len(failed)} of {len(records)} tasks failed (first: seed {first['seed']}"
            f"{' at ' + json.dumps(first['grid']) if first['grid'] else ''}: {first['error']});"
            " run the same command again to retry them"
        )

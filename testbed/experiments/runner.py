"""The run folder, its config.json and the registry of experiments."""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import rerun as rr

from calib.data.dataset import atomic_write_text
from calib.errors import CalibError
from calib.provenance import git_commit, versions

if TYPE_CHECKING:
    from calib.robot.description import Robot

REPO = Path(__file__).resolve().parents[2]


@dataclass
class RunContext:
    """What an experiment gets: its seed and options, and what it fills in."""

    name: str
    seed: int
    out: Path
    rec: rr.RecordingStream
    options: dict[str, Any] = field(default_factory=dict)
    results: dict[str, Any] = field(default_factory=dict)
    summary: list[str] = field(default_factory=list)

    def progress(self, message: str) -> None:
        print(f"[{self.name}] {message}", file=sys.stderr, flush=True)

    def option(self, key: str, default: Any, kind: type = int, minimum: float | None = None) -> Any:
        """ctx.options[key] as `kind` (int, float, str; default when absent); a value of
        another type (`--option robots=abc`) or below `minimum` is a CalibError naming it."""
        if key not in self.options:
            return default
        return option_value(self.name, key, self.options[key], kind, minimum)


def option_value(
    experiment: str, key: str, value: Any, kind: type = int, minimum: float | None = None
) -> Any:
    """`value` as `kind`; CalibError `experiment NAME: --option KEY=VALUE: expected ...`."""
    what = {int: "a whole number", float: "a number", str: "a string"}.get(kind, kind.__name__)
    ok = (
        (kind is int and isinstance(value, int) and not isinstance(value, bool))
        or (kind is float and isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))
        or (kind is str and isinstance(value, str))
    )  # fmt: skip
    if ok and minimum is not None and value < minimum:
        what += f" >= {minimum:g}"
        ok = False
    if not ok:
        raise CalibError(f"experiment {experiment}: --option {key}={value!r}: expected {what}")
    return kind(value)


LOOPS_EXPERIMENTS = ("table4", "pose-selection", "compensation", "iso9283")


def robot_option(ctx: RunContext, *, loops: bool = False) -> Robot:
    """The `robot` option (`--robot NAME|FILE.toml` or `--option robot=...`: a name in
    calib/robots/ or a TOML path), default the Smart H4. loops: the experiment takes a robot
    with `[[loops]]` (its double-loop twin); else such a robot is refused in one line, before
    any work or progress."""
    from calib.robot.description import load_robot

    robot = load_robot(str(ctx.options.get("robot", "smart_h4")))
    if robot.extra_loops and not loops:
        raise CalibError(
            f"experiment {ctx.name}: robot {robot.name} has [[loops]] ({robot.path}): this "
            f"experiment does not take it yet (these do: {', '.join(LOOPS_EXPERIMENTS)})"
        )
    return robot


def paper_robot_only(ctx: RunContext) -> None:
    """Refuse a `robot` option other than the paper's robot (the default description) in an
    experiment that reproduces the paper: CalibError naming the experiment and the value."""
    from calib.robot.description import load_robot

    if "robot" not in ctx.options:
        return
    paper_robot = load_robot()
    if robot_option(ctx, loops=True).name != paper_robot.name:
        raise CalibError(
            f"experiment {ctx.name}: --option robot={ctx.options['robot']}: it reproduces the "
            f"paper on its {paper_robot.title} only; other robots: "
            "table4, iso9283, unmodelled, pose-selection, compensation"
        )


@dataclass(frozen=True)
class Experiment:
    name: str
    summary: str
    func: Callable[[RunContext], None]
    options: tuple[str, ...] = ()  # the keyword options it reads from ctx.options
    paper_only: bool = False  # reproduces the paper on its Smart H4: a robot option is refused

    def listed_options(self) -> tuple[str, ...]:
        """The options `h4 run --list` offers (not the robot of a paper-only experiment,
        which it accepts only to refuse another robot by name)."""
        return tuple(o for o in self.options if not (self.paper_only and o == "robot"))


EXPERIMENTS: dict[str, Experiment] = {}


def register(
    name: str, summary: str, options: tuple[str, ...] = (), paper_only: bool = False
) -> Callable[[Callable[[RunContext], None]], Callable[[RunContext], None]]:
    """Register an experiment under `name`; `options` are the keyword options it reads from
    ctx.options (anything else given to run_experiment is refused by name). `paper_only`: it
    reproduces the paper on its robot (a robot option is accepted, to be refused by
    paper_robot_only when it names another robot, and not listed)."""
    if paper_only and "robot" not in options:
        options = ("robot", *options)

    def deco(func: Callable[[RunContext], None]) -> Callable[[RunContext], None]:
        EXPERIMENTS[name] = Experiment(name, summary, func, options, paper_only)
        return func

    return deco


def run_experiment(name: str, seed: int = 0, out: str | Path | None = None, **options: Any) -> Path:
    """Run experiment `name` into `out` (default runs/<name>/<timestamp>); returns the folder.

    Everything is written to a temporary folder first and moved into place at the end, so an
    experiment that fails leaves no half-written run folder behind.
    """
    if name not in EXPERIMENTS:
        raise CalibError(f"unknown experiment {name!r} (experiments: {', '.join(EXPERIMENTS)})")
    exp = EXPERIMENTS[name]
    unknown = sorted(set(options) - set(exp.options))
    if unknown:
        valid = ", ".join(exp.options) if exp.options else "none"
        raise CalibError(f"experiment {name}: unknown option {unknown[0]!r} (options: {valid})")
    if not (isinstance(seed, int) and seed >= 0):
        raise CalibError(f"--seed must be a whole number >= 0, got {seed!r}")
    from testbed.recording import RunRecording, release_recordings

    release_recordings()  # the stream of a run that failed, once its traceback is gone
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    final, reserved = _reserve_folder(Path(out) if out else None, REPO / "runs" / name, stamp)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    rec: rr.RecordingStream | None = None
    try:
        rec = RunRecording(f"h4_{name}", recording_id=f"{name}-{seed}-{stamp}")
        rec.save(str(tmp / "recording.rrd"))
        ctx = RunContext(name=name, seed=seed, out=tmp, rec=rec, options=dict(options))
        t0 = time.perf_counter()
        exp.func(ctx)
        elapsed = time.perf_counter() - t0
        config = {
            "experiment": name,
            "seed": seed,
            "options": options,
            "versions": versions(),
            "git_commit": git_commit() or "unknown",
            "machine": {"platform": platform.platform(), "processor": platform.machine()},
            "started": stamp,
            "elapsed_s": elapsed,
        }
        atomic_write_text(tmp / "config.json", json.dumps(config, indent=2) + "\n")
        # the versions, but not the commit: results.json stays byte-identical across commits
        results = {**ctx.results, "versions": versions()}
        atomic_write_text(tmp / "results.json", json.dumps(results, indent=2) + "\n")
        atomic_write_text(tmp / "summary.md", "\n".join(ctx.summary) + "\n")
        rec.flush()
        rec.disconnect()  # recording.rrd complete (its footer written), its file closed
        del ctx
        rec = None
        release_recordings()  # its threads and its blueprint's (rerun keeps them otherwise)
        for f in tmp.iterdir():
            f.chmod(0o644)
        tmp.chmod(0o755)
        # the finished run replaces the empty folder reserved for it (rename onto an empty
        # folder is atomic); were it no longer empty, the run stays in a folder of its own
        try:
            os.rename(tmp, final)
        except OSError:
            final = _unique_folder(final.parent, final.name, create=False)
            os.rename(tmp, final)
    except BaseException:
        if rec is not None:
            rec.disconnect()  # its file closed before its folder goes
        shutil.rmtree(tmp, ignore_errors=True)
        if reserved:
            try:
                final.rmdir()
            except OSError:
                pass
        raise
    return final


def _unique_folder(parent: Path, name: str, create: bool = True) -> Path:
    """parent/name, or parent/name-2, -3, ...: the first that does not exist, created at once
    (mkdir is atomic: two runs started in the same second get different folders)."""
    parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 10_000):
        path = parent / (name if k == 1 else f"{name}-{k}")
        if not create:
            if not path.exists():
                return path
            continue
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise CalibError(f"{parent}: no free run folder name for {name}")


def _reserve_folder(out: Path | None, runs: Path, stamp: str) -> tuple[Path, bool]:
    """The run folder and whether this run created it: the given --out (refused if it exists
    and is not empty) or a new unique runs/<name>/<stamp>[-k]."""
    if out is None:
        return _unique_folder(runs, stamp), True
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CalibError(f"{out}: run folder exists and is not empty")
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        out.mkdir()
    except FileExistsError:
        return out, False
    return out, True

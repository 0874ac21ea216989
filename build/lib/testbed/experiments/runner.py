"""The run folder, its config.json and the registry of experiments."""

from __future__ import annotations

import datetime as dt
import json
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import rerun as rr

from calib.dataset import atomic_write_text
from calib.errors import CalibError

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


@dataclass(frozen=True)
class Experiment:
    name: str
    summary: str
    func: Callable[[RunContext], None]
    options: tuple[str, ...] = ()  # the keyword options it reads from ctx.options


EXPERIMENTS: dict[str, Experiment] = {}


def register(
    name: str, summary: str, options: tuple[str, ...] = ()
) -> Callable[[Callable[[RunContext], None]], Callable[[RunContext], None]]:
    """Register an experiment under `name`; `options` are the keyword options it reads from
    ctx.options (anything else given to run_experiment is refused by name)."""

    def deco(func: Callable[[RunContext], None]) -> Callable[[RunContext], None]:
        EXPERIMENTS[name] = Experiment(name, summary, func, options)
        return func

    return deco


def _git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("numpy", "scipy", "mujoco", "rerun-sdk", "gymnasium", "h4-calib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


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
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    final = Path(out) if out else REPO / "runs" / name / stamp
    if final.exists() and any(final.iterdir()):
        raise CalibError(f"{final}: run folder exists and is not empty")
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        rec = rr.RecordingStream(f"h4_{name}", recording_id=f"{name}-{seed}-{stamp}")
        rec.save(str(tmp / "recording.rrd"))
        ctx = RunContext(name=name, seed=seed, out=tmp, rec=rec, options=dict(options))
        t0 = time.perf_counter()
        exp.func(ctx)
        elapsed = time.perf_counter() - t0
        config = {
            "experiment": name,
            "seed": seed,
            "options": options,
            "versions": _versions(),
            "git_commit": _git_commit(),
            "machine": {"platform": platform.platform(), "processor": platform.machine()},
            "started": stamp,
            "elapsed_s": elapsed,
        }
        atomic_write_text(tmp / "config.json", json.dumps(config, indent=2) + "\n")
        atomic_write_text(tmp / "results.json", json.dumps(ctx.results, indent=2) + "\n")
        atomic_write_text(tmp / "summary.md", "\n".join(ctx.summary) + "\n")
        rec.flush()
        rec.disconnect()
        for f in tmp.iterdir():
            f.chmod(0o644)
        tmp.chmod(0o755)
        if final.exists():
            final.rmdir()
        tmp.rename(final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final

"""What `h4 sweep` runs (testbed.sweep): the tasks of a sweep (`SweepSpec`, `Task`), the parsing
and checks of --seeds, --grid and --option, the sweep folder's own checks, and the command's
options (`add_arguments`). It imports neither Dask nor the statistics, so that building `h4`'s
parser stays quick (issue 29). Split from testbed.sweep (issue 27, phase 2).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calib.errors import CalibError

# `h4 sweep -h`'s description: the first paragraph of testbed.sweep's docstring
DESCRIPTION = (
    "`h4 sweep`: one experiment over a range of seeds and a grid of its options, as tasks on Dask\n"
    "distributed (a LocalCluster on this machine, or the cluster at --scheduler)."
)
DEFAULT_TIMEOUT_S = 10.0  # how long a --scheduler gets to answer
DEFAULT_OUT = Path("runs") / "sweeps"
RUN_FILES = ("config.json", "results.json", "summary.md", "recording.rrd")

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
        "--dashboard",
        action="store_true",
        help="serve Dask's dashboard for the local cluster, on 127.0.0.1 (needs bokeh; about "
        "1 s more start-up)",
    )
    p.add_argument(
        "--no-dashboard",
        action="store_true",
        help="no Dask dashboard (the default since it cost a sweep about 1 s of its start-up)",
    )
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

"""The outputs of `h4 sweep` (testbed.sweep): sweep.json, summary.md (per metric, model and grid
point the mean, std and interval over the seeds, and the orderings of the models) and
recording.rrd. Split from testbed.sweep (issue 27, phase 2).
"""

from __future__ import annotations

import fnmatch
import json
import math
from collections.abc import Iterable, Iterator
from typing import Any

from calib.data.dataset import atomic_write_text
from calib.fit.statistics import (
    complete_count,
    mean_interval,
    ordering_frequencies,
    pairwise_frequencies,
)
from testbed.sweep_spec import SweepSpec, point_slug

LEVEL = 0.95  # of the confidence intervals in summary.md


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

    from testbed.recording import entity_name, log_markdown, release_recordings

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
    del rec
    release_recordings()  # its threads: rerun keeps every stream otherwise
    tmp.replace(spec.out / "recording.rrd")

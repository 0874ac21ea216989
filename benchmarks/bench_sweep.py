"""Benchmark: `h4 sweep` with 2 workers against 1 on a CPU-bound sweep, in the same run.

    python benchmarks/bench_sweep.py [--experiment table4] [--seeds 0-23] [--rounds 1]
                                     [--out benchmarks/results/bench_sweep.json]

Each round runs the whole sweep (local cluster start, every task, the outputs) once with one
worker and once with two, into fresh folders, and checks that both give the same sweep.json
apart from times. The speed-up is the ratio of the wall times (medians over the rounds); the
sum of the tasks' own times says how much of a sweep is the tasks. Prints a markdown table and
writes the numbers as JSON (machine, date and load average included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import io
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

from testbed.sweep import execute
from testbed.sweep_spec import SweepSpec, parse_seeds


def one_sweep(experiment: str, seeds: tuple[int, ...], workers: int) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory(prefix="bench_sweep.") as tmp:
        spec = SweepSpec(experiment, seeds, {}, {}, Path(tmp) / "sweep")
        t0 = time.perf_counter()
        records = execute(spec, workers=workers, stream=io.StringIO())
        wall = time.perf_counter() - t0
    failed = [r for r in records if r["error"]]
    if failed:
        raise SystemExit(f"seed {failed[0]['seed']} failed: {failed[0]['error']}")
    return wall, {"tasks": records}


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--experiment", default="table4")
    ap.add_argument("--seeds", default="0-23")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--out", default="benchmarks/results/bench_sweep.json")
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    load_before = os.getloadavg()
    walls: dict[int, list[float]] = {1: [], 2: []}
    task_s: dict[int, list[float]] = {1: [], 2: []}
    docs = {}
    for _ in range(args.rounds):
        for workers in (1, 2):
            wall, doc = one_sweep(args.experiment, seeds, workers)
            walls[workers].append(wall)
            task_s[workers].append(sum(t["elapsed_s"] for t in doc["tasks"]))
            for t in doc["tasks"]:
                t.pop("elapsed_s")
            docs[workers] = doc
            print(f"  {workers} worker(s): {wall:6.1f} s", flush=True)
    identical = docs[1] == docs[2]
    w1, w2 = statistics.median(walls[1]), statistics.median(walls[2])
    result = {
        "benchmark": "bench_sweep",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
        },
        "experiment": args.experiment,
        "seeds": list(seeds),
        "rounds": args.rounds,
        "wall_s": walls,
        "sum_of_task_s": task_s,
        "speedup": w1 / w2,
        "identical_sweep_json": identical,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print()
    print(f"| h4 sweep {args.experiment} --seeds {args.seeds} ({len(seeds)} tasks) "
          "| wall time | sum of task times |")  # fmt: skip
    print("|---|---:|---:|")
    for w in (1, 2):
        print(f"| --workers {w} | {statistics.median(walls[w]):.1f} s "
              f"| {statistics.median(task_s[w]):.1f} s |")  # fmt: skip
    print(f"| speed-up | {w1 / w2:.2f}x | |")
    print(f"same sweep.json apart from times: {identical}; load average before "
          f"{load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}; wrote {out}")  # fmt: skip
    if not identical:
        raise SystemExit("the two sweeps differ")


if __name__ == "__main__":
    main()

"""Benchmark: issue 4's "Must show" orderings of the table4 experiment over 10 seeds.

    python benchmarks/bench_models.py [--seeds 10] [--out benchmarks/results/bench_models.json]

For each seed: the testbed campaign of `h4 run table4` (90 + 90 configurations, gravity and
compliance, tracker noise), every model fitted, its noise-only floor, and the compliance-off
runs with both closures (`testbed.experiments.campaign.must_show`). Prints how many seeds satisfy
each relation and writes the per-seed numbers as JSON (machine and date included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import time
from pathlib import Path

from testbed.experiments.campaign import must_show


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/results/bench_models.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    runs = [must_show(seed) for seed in range(args.seeds)]
    elapsed = time.perf_counter() - t0
    counts = {k: sum(r["holds"][k] for r in runs) for k in runs[0]["holds"]}
    print(f"| relation (validation_true, mean position) | seeds satisfying (of {args.seeds}) |")
    print("|---|---:|")
    for k, c in counts.items():
        print(f"| {k} | {c} |")
    print(f"\n{args.seeds} seeds in {elapsed:.1f} s")
    result = {
        "benchmark": "bench_models",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "seeds": args.seeds,
        "elapsed_s": elapsed,
        "counts": counts,
        "runs": runs,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

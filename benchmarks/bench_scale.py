"""Benchmark: big campaigns in constant memory. Fit time and peak memory of
`parallelogram+compliance` at 10,000, 100,000 and 1,000,000 poses, chunked (the default) and, up
to 100,000 poses, with the whole Jacobian at once (`chunk` above the pose count), with the
parameters of both compared.

    python benchmarks/bench_scale.py [--quick] [--sizes 10000,100000,1000000]
                                     [--out benchmarks/results/bench_scale.json]

Peak memory is what tracemalloc sees allocated during the fit (numpy reports its arrays to it),
beyond the inputs; the target is 100 MiB at 100,000 poses. Prints a markdown table and writes
the numbers as JSON (machine and date included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np
from campaigns import campaign  # benchmarks/campaigns.py

from calib.fit.identify import identify
from calib.fit.normal_equations import CHUNK_POSES

WHOLE_UP_TO = 100_000  # the unchunked fit beyond this needs more than this machine's memory


def measure(model, q, P, R, chunk: int) -> tuple[dict[str, float], np.ndarray]:
    """One fit under tracemalloc: seconds, peak MiB, iterations; and the parameters."""
    tracemalloc.start()
    t0 = time.perf_counter()
    cal = identify(model, q, P, R, chunk=chunk)
    elapsed = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    n = q.shape[0]
    row = {
        "seconds": elapsed,
        "peak_MiB": peak / 2**20,
        "bytes_per_pose": peak / n,
        "iterations": cal.iterations,
        "converged": cal.converged,
        "mean_position_mm": cal.history[-1].mean_position * 1e3,
    }
    return row, cal.x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10,000 and 100,000 poses only")
    ap.add_argument("--sizes", help="comma-separated pose counts (default 10k, 100k, 1M)")
    ap.add_argument("--out", default="benchmarks/results/bench_scale.json")
    args = ap.parse_args()
    sizes = [10_000, 100_000] if args.quick else [10_000, 100_000, 1_000_000]
    if args.sizes:
        sizes = [int(s) for s in args.sizes.split(",")]
    warm = campaign(200, seed=9)
    identify(*warm)
    rows = []
    for n in sizes:
        model, q, P, R = campaign(n, seed=1)
        inputs = (q.nbytes + P.nbytes + R.nbytes) / 2**20
        row, x = measure(model, q, P, R, CHUNK_POSES)
        row |= {"poses": n, "chunk": CHUNK_POSES, "inputs_MiB": inputs}
        print(
            f"  {n:>8d} poses by chunks of {CHUNK_POSES}: {row['seconds']:8.1f} s, "
            f"peak {row['peak_MiB']:7.1f} MiB (inputs {inputs:.0f} MiB)",
            flush=True,
        )
        if n <= WHOLE_UP_TO:
            whole, x_whole = measure(model, q, P, R, n)
            row["whole"] = whole
            row["relative_difference_of_parameters"] = float(
                np.linalg.norm(x - x_whole) / np.linalg.norm(x_whole)
            )
            print(
                f"  {n:>8d} poses whole:          {whole['seconds']:8.1f} s, "
                f"peak {whole['peak_MiB']:7.1f} MiB; parameters differ by "
                f"{row['relative_difference_of_parameters']:.1e} (relative)",
                flush=True,
            )
        rows.append(row)
        del q, P, R
    max_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
    result = {
        "benchmark": "bench_scale",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "load_average": os.getloadavg(),
            "python": platform.python_version(),
            "numpy": np.__version__,
        },
        "model": "parallelogram+compliance",
        "process_max_rss_MiB": max_rss,
        "sizes": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print()
    print("| poses | chunked: time | peak memory | whole Jacobian: time | peak memory |")
    print("|---:|---:|---:|---:|---:|")
    for r in rows:
        w = r.get("whole")
        tail = f"{w['seconds']:.1f} s | {w['peak_MiB']:.0f} MiB" if w else "- | -"
        print(f"| {r['poses']:,} | {r['seconds']:.1f} s | {r['peak_MiB']:.0f} MiB | {tail} |")
    print(f"(process peak RSS {max_rss:.0f} MiB; wrote {out})")


if __name__ == "__main__":
    main()

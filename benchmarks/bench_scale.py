"""Benchmark: big campaigns in constant memory. Fit time and peak memory of
`parallelogram+compliance` at 10,000, 100,000 and 1,000,000 poses, chunked (the default) and, up
to 100,000 poses, with the whole Jacobian at once (`chunk` above the pose count), with the
parameters of both compared.

    python benchmarks/bench_scale.py [--quick] [--sizes 10000,100000,1000000] [--no-whole]
                                     [--out benchmarks/results/bench_scale.json]

Peak memory is what tracemalloc sees allocated during a second fit (numpy reports its arrays to
it), beyond the inputs; the target is 100 MiB at 100,000 poses (the fit keeps no chunk's
Jacobian since branch tgrad: 59 MiB there). The times are of a first fit,
untraced. Time per pose (wall and CPU) beside
the arithmetic limit (benchmarks/campaigns.py: FLOP_PER_POSE at the one-thread BLAS speed
measured in the same run); the target is at most 5x it at 100,000 poses. The fits run without
outlier rejection (its neighbour scores, a Gaussian process over the poses, grow as the cube of
the poses: 12 s of CPU at 1,000 poses). Prints a markdown table and writes
the numbers as JSON (machine and date included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np
from campaigns import (  # benchmarks/campaigns.py
    FLOP_PER_POSE,
    blas_rate,
    campaign,
    machine,
    warm_up,
)

from calib.fit.identify import identify
from calib.fit.normal_equations import CHUNK_POSES
from calib.robot import chain_batch

WHOLE_UP_TO = 100_000  # the unchunked fit beyond this needs more than this machine's memory


def measure(model, q, P, R, chunk: int) -> tuple[dict[str, float], np.ndarray]:
    """Two fits: the first timed (seconds, CPU), the second under tracemalloc (peak MiB),
    as bench_fit does (tracemalloc's bookkeeping of every allocation made the fit 2-3x slower:
    its time was not the fit's); iterations; and the parameters."""
    t0, c0 = time.perf_counter(), time.process_time()
    cal = identify(model, q, P, R, chunk=chunk, robust=False)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    tracemalloc.start()
    identify(model, q, P, R, chunk=chunk, robust=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    n = q.shape[0]
    row = {
        "seconds": elapsed,
        "us_per_pose": elapsed / q.shape[0] * 1e6,
        "cpu_us_per_pose": cpu / q.shape[0] * 1e6,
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
    ap.add_argument(
        "--no-whole", action="store_true", help="chunked only (no whole-Jacobian comparison)"
    )
    args = ap.parse_args()
    sizes = [10_000, 100_000] if args.quick else [10_000, 100_000, 1_000_000]
    if args.sizes:
        sizes = [int(s) for s in args.sizes.split(",")]
    start = machine()
    limit_us = FLOP_PER_POSE / blas_rate() * 1e6
    # the compiled kernels as the largest fit loads them itself (from 50,000 poses), loaded
    # here so that no timed fit pays numba's import (0.5 s of CPU, 5 us a pose at 100,000)
    chain_batch.use_kernels_for(max(sizes))
    warm_up()
    rows = []
    for n in sizes:
        model, q, P, R = campaign(n, seed=1)
        inputs = (q.nbytes + P.nbytes + R.nbytes) / 2**20
        row, x = measure(model, q, P, R, CHUNK_POSES)
        row |= {"poses": n, "chunk": CHUNK_POSES, "inputs_MiB": inputs}
        row["times_arithmetic_limit"] = row["cpu_us_per_pose"] / limit_us
        print(
            f"  {n:>8d} poses by chunks of {CHUNK_POSES}: {row['seconds']:8.1f} s "
            f"({row['us_per_pose']:.1f} us/pose; CPU {row['cpu_us_per_pose']:.1f} us/pose, "
            f"{row['times_arithmetic_limit']:.1f}x the limit of {limit_us:.2f}), "
            f"peak {row['peak_MiB']:7.1f} MiB (inputs {inputs:.0f} MiB)",
            flush=True,
        )
        if n <= WHOLE_UP_TO and not args.no_whole:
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
        "machine": {**start, "load_average_end": os.getloadavg()},
        "arithmetic_limit_us_per_pose": limit_us,
        "model": "parallelogram+compliance",
        "process_max_rss_MiB": max_rss,
        "sizes": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print()
    print("| poses | chunked: time | CPU per pose / limit | peak memory | whole Jacobian: time "
          "| peak memory |")  # fmt: skip
    print("|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        w = r.get("whole")
        tail = f"{w['seconds']:.1f} s | {w['peak_MiB']:.0f} MiB" if w else "- | -"
        print(
            f"| {r['poses']:,} | {r['seconds']:.1f} s | {r['times_arithmetic_limit']:.1f}x "
            f"| {r['peak_MiB']:.0f} MiB | {tail} |"
        )
    print(f"(load {start['load_average'][0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
          f"end, {start['date']})")  # fmt: skip
    print(f"(process peak RSS {max_rss:.0f} MiB; wrote {out})")


if __name__ == "__main__":
    main()

"""Benchmark: big campaigns in constant memory. Fit time and peak memory of
`parallelogram+compliance` at 10,000, 100,000 and 1,000,000 poses, chunked (the default) and, up
to 100,000 poses, with the whole Jacobian at once (`chunk` above the pose count), with the
parameters of both compared.

    python benchmarks/bench_scale.py [--quick] [--sizes 10000,100000,1000000] [--no-whole]
                                     [--rounds 3] [--out benchmarks/results/bench_scale.json]

Peak memory is what tracemalloc sees allocated during a fit after the timed ones (numpy
reports its arrays to it), beyond the inputs; the target is 100 MiB at 100,000 poses (the fit
keeps no chunk's Jacobian since branch tgrad: 59 MiB there). Time per pose (wall and CPU,
untraced) beside the arithmetic limit (benchmarks/campaigns.py: FLOP_PER_POSE at the
one-thread BLAS speed measured in the same run); the target is at most 5x it at 100,000 poses.

This virtual machine runs in phases: minutes in which everything, its one-thread BLAS and the
fit alike, runs about 1.4x slower than in others (limits of 1.12 and 1.6-1.8 us minutes apart),
so a limit measured once made the ratio a draw. Each size is fitted `--rounds` times, each fit
between two measurements of the limit; a round's limit is the faster of its two (a phase that
changed within the round counts against the fit). The ratio reported is the median of the
rounds' own ratios (the target's), beside the rounds' median CPU over the fastest limit of the
whole run (the strictest: a fast phase's limit against fits that may have run in a slow one).
The fits run without outlier rejection (its neighbour scores, a Gaussian process
over the poses, grow as the cube of the poses: 12 s of CPU at 1,000 poses). Prints a markdown
table and writes the numbers as JSON (machine and date included).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time
import tracemalloc

import numpy as np
from campaigns import (  # benchmarks/campaigns.py
    campaign,
    limit_us,
    machine,
    warm_up,
    write_result,
)

from calib.fit.calibration import Calibration
from calib.fit.identify import identify
from calib.fit.normal_equations import CHUNK_POSES
from calib.robot import chain_batch

WHOLE_UP_TO = 100_000  # the unchunked fit beyond this needs more than this machine's memory


def timed_rounds(model, q, P, R, chunk: int, rounds: int) -> tuple[list[dict], Calibration]:
    """`rounds` (at least 1) fits, each between two measurements of the limit: per round the
    faster limit and both, the wall and CPU seconds; and the last fit's result."""
    out: list[dict] = []
    for _ in range(rounds):
        before = limit_us()
        t0, c0 = time.perf_counter(), time.process_time()
        cal = identify(model, q, P, R, chunk=chunk, robust=False)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
        after = limit_us()
        out.append(
            {"limit_us": min(before, after), "limits_us": [before, after], "seconds": seconds,
             "cpu_seconds": cpu}
        )  # fmt: skip
    return out, cal  # bound by the loop: rounds >= 1


def ratios(rounds: list[dict], n: int) -> dict[str, float]:
    """The rounds' CPU per pose over the limits: the median of each round's own ratio (the
    target's), the median CPU over the fastest limit of the run and over the median limit."""
    med = statistics.median
    cpu = [r["cpu_seconds"] / n * 1e6 for r in rounds]
    limits = [r["limit_us"] for r in rounds]
    return {
        "cpu_us_per_pose": med(cpu),
        "cpu_us_per_pose_min": min(cpu),
        "fastest_limit_us": min(limits),
        "median_limit_us": med(limits),
        "times_arithmetic_limit": med(c / lim for c, lim in zip(cpu, limits, strict=True)),
        "times_fastest_limit": med(cpu) / min(limits),
        "times_median_limit": med(cpu) / med(limits),
    }


def measure(model, q, P, R, chunk: int, rounds: int) -> tuple[dict, np.ndarray]:
    """`rounds` timed fits (`timed_rounds`), then one under tracemalloc (peak MiB), as
    bench_fit does (tracemalloc's bookkeeping of every allocation made the fit 2-3x slower:
    its time was not the fit's); iterations; and the parameters."""
    n = q.shape[0]
    timed, cal = timed_rounds(model, q, P, R, chunk, rounds)
    elapsed = statistics.median(r["seconds"] for r in timed)
    tracemalloc.start()
    identify(model, q, P, R, chunk=chunk, robust=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    row = {
        "seconds": elapsed,
        "us_per_pose": elapsed / n * 1e6,
        **ratios(timed, n),
        "rounds": timed,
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
    ap.add_argument(
        "--rounds", type=int, default=3,
        help="timed fits per size, each after a measurement of the limit (default 3)",
    )  # fmt: skip
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error(f"--rounds must be at least 1, not {args.rounds}")
    sizes = [10_000, 100_000] if args.quick else [10_000, 100_000, 1_000_000]
    if args.sizes:
        sizes = [int(s) for s in args.sizes.split(",")]
    start = machine()
    # the compiled kernels as the largest fit loads them itself (from 50,000 poses), loaded
    # here so that no timed fit pays numba's import (0.5 s of CPU, 5 us a pose at 100,000)
    chain_batch.use_kernels_for(max(sizes))
    warm_up()
    rows = []
    for n in sizes:
        model, q, P, R = campaign(n, seed=1)
        inputs = (q.nbytes + P.nbytes + R.nbytes) / 2**20
        row, x = measure(model, q, P, R, CHUNK_POSES, args.rounds)
        row |= {"poses": n, "chunk": CHUNK_POSES, "inputs_MiB": inputs}
        rounds = "; ".join(
            f"{r['cpu_seconds'] / n * 1e6:.2f} / {r['limit_us']:.2f}" for r in row["rounds"]
        )
        print(
            f"  {n:>8d} poses by chunks of {CHUNK_POSES}: {row['seconds']:8.1f} s "
            f"({row['us_per_pose']:.1f} us/pose; CPU {row['cpu_us_per_pose']:.2f} us/pose; "
            f"{row['times_arithmetic_limit']:.2f}x the limit, the median of the rounds' own; "
            f"{row['times_fastest_limit']:.2f}x the fastest limit of {row['fastest_limit_us']:.2f}"
            f"; rounds CPU / limit: {rounds}), peak {row['peak_MiB']:7.1f} MiB "
            f"(inputs {inputs:.0f} MiB)",
            flush=True,
        )
        if n <= WHOLE_UP_TO and not args.no_whole:
            whole, x_whole = measure(model, q, P, R, n, 1)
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
    out = write_result(
        args.out,
        "bench_scale",
        start,
        {
            "arithmetic_limit_us_per_pose": min(r["fastest_limit_us"] for r in rows),
            "rounds": args.rounds,
            "model": "parallelogram+compliance",
            "process_max_rss_MiB": max_rss,
            "sizes": rows,
        },
    )
    print()
    print("| poses | chunked: time | CPU per pose / limit, the rounds' median (over the fastest "
          "limit) | peak memory | whole Jacobian: time | peak memory |")  # fmt: skip
    print("|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        w = r.get("whole")
        tail = f"{w['seconds']:.1f} s | {w['peak_MiB']:.0f} MiB" if w else "- | -"
        print(
            f"| {r['poses']:,} | {r['seconds']:.1f} s | {r['times_arithmetic_limit']:.2f}x "
            f"({r['times_fastest_limit']:.2f}x) "
            f"| {r['peak_MiB']:.0f} MiB | {tail} |"
        )
    print(f"(load {start['load_average'][0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
          f"end, {start['date']})")  # fmt: skip
    print(f"(process peak RSS {max_rss:.0f} MiB; wrote {out})")


if __name__ == "__main__":
    main()

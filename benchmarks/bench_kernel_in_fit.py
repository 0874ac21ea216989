"""Benchmark: the one compiled pass (`calib.robot.kernels_pose.evaluate`) inside a chunked fit
of 100,000 poses against the same calls replayed, by mode (poses, weighted Jacobian, J^T u),
on the compiled kernels with one BLAS thread (issue 29, branch perpass: why the kernel costs
more in the fit than in `bench_scale_stages`' one chunk repeated).

    python benchmarks/bench_kernel_in_fit.py [--poses 100000] [--replays 20] [--out FILE.json]

- in the fit: the kernel's CPU per pose by mode, all calls and the calls that took no page
  fault (their median), and the page faults its calls took (first touches of memory);
- replayed after the fit, on `--replays` of the fit's own whole chunks per mode (their
  arguments kept: the replays take no faults): each call repeated (the least of 5: its
  inputs in cache, as `bench_scale_stages` measures a stage), and the calls once each in turn
  (each chunk's inputs cold, as in the fit's passes), medians.

The fit itself is timed apart (a first fit, nothing kept) from the replays' fit (which keeps
the replayed calls' arguments, and so their memory).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time

from campaigns import campaign, machine, warm_up, write_result  # benchmarks/campaigns.py
from threadpoolctl import threadpool_limits

from calib.fit.identify import identify
from calib.fit.normal_equations import CHUNK_POSES
from calib.robot import chain_batch, kernels_pose

MODES = {
    kernels_pose.POSES: "poses",
    kernels_pose.JACOBIAN: "jacobian",
    kernels_pose.TIMES: "J^T u",
}
MODE_ARG, POSES_ARG = 14, 15  # the kernel's arguments: its mode, its poses (N, 16)


def _faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def in_fit(n: int, keep: int) -> tuple[dict, dict[int, list[tuple]]]:
    """One fit of n poses with the kernel's calls timed (CPU and page faults of each), and
    the arguments of the first `keep` whole chunks' calls per mode (0: none kept)."""
    kernel = kernels_pose.evaluate
    calls: list[tuple[int, int, int, float]] = []  # mode, poses, faults, CPU seconds
    kept: dict[int, list[tuple]] = {m: [] for m in MODES}

    def timed(*a):
        f0, t0 = _faults(), time.thread_time()
        status = kernel(*a)
        d, f = time.thread_time() - t0, _faults() - f0
        m, size = int(a[MODE_ARG]), a[POSES_ARG].shape[0]
        calls.append((m, size, f, d))
        if len(kept[m]) < keep and size == CHUNK_POSES:
            kept[m].append(a)
        return status

    model, q, P, R = campaign(n, seed=1)
    kernels_pose.evaluate = timed
    try:
        t0 = time.thread_time()
        identify(model, q, P, R, robust=False)
        total = time.thread_time() - t0
    finally:
        kernels_pose.evaluate = kernel
    by_mode = {}
    for m, label in MODES.items():
        mine = [c for c in calls if c[0] == m]
        clean = [c[3] / c[1] * 1e6 for c in mine if c[2] == 0 and c[1] == CHUNK_POSES]
        by_mode[label] = {
            "calls": len(mine),
            "us_per_pose": sum(c[3] for c in mine) / max(1, sum(c[1] for c in mine)) * 1e6,
            "us_per_pose_of_the_fit": sum(c[3] for c in mine) / n * 1e6,
            "median_without_faults": statistics.median(clean) if clean else float("nan"),
            "page_faults": sum(c[2] for c in mine),
        }
    return {"cpu_us_per_pose": total / n * 1e6, "by_mode": by_mode}, kept


def replayed(kept: dict[int, list[tuple]]) -> dict[str, dict[str, float]]:
    """us per pose of the kept calls: each repeated (least of 5), then once each in turn."""
    kernel = kernels_pose.evaluate
    out = {}
    for m, args in kept.items():
        if not args:
            continue
        n = args[0][POSES_ARG].shape[0]
        warm = []
        for a in args:
            best = float("inf")
            for _ in range(5):
                t0 = time.thread_time()
                kernel(*a)
                best = min(best, time.thread_time() - t0)
            warm.append(best / n * 1e6)
        cold = []
        for a in args:
            t0 = time.thread_time()
            kernel(*a)
            cold.append((time.thread_time() - t0) / n * 1e6)
        out[MODES[m]] = {"repeated": statistics.median(warm), "in_turn": statistics.median(cold)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=100_000)
    ap.add_argument("--replays", type=int, default=20)
    ap.add_argument("--out", default="benchmarks/results/bench_kernel_in_fit.json")
    args = ap.parse_args()
    start = machine()
    chain_batch.use_kernels()
    with threadpool_limits(limits=1, user_api="blas"):
        warm_up()
        fit, _ = in_fit(args.poses, 0)
        _, kept = in_fit(args.poses, args.replays)
        replays = replayed(kept)
    out = write_result(
        args.out,
        "bench_kernel_in_fit",
        start,
        {
            "fit": fit,
            "replayed_us_per_pose": replays,
        },
    )
    print(f"fit of {args.poses:,} poses: CPU {fit['cpu_us_per_pose']:.2f} us/pose")
    print("| mode | calls | in the fit, us/pose | without faults (median) | faults | "
          "replayed: repeated | in turn |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, v in fit["by_mode"].items():
        r = replays.get(label, {"repeated": float("nan"), "in_turn": float("nan")})
        print(f"| {label} | {v['calls']} | {v['us_per_pose']:.3f} | "
              f"{v['median_without_faults']:.3f} | {v['page_faults']} | {r['repeated']:.3f} | "
              f"{r['in_turn']:.3f} |")  # fmt: skip
    print(f"(load {start['load_average'][0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
          f"end, {start['date']}; wrote {out})")  # fmt: skip


if __name__ == "__main__":
    main()

"""Benchmark: time per fit of `parallelogram+compliance`, against scipy's least_squares on the
same residual, in one run: with a finite-difference Jacobian (what a user would otherwise
write) and given the project's own analytic Jacobian (what scipy's solver costs by itself);
then fit time and peak memory from 30 to 100,000 poses, each time per pose beside the
arithmetic limit (FLOP_PER_POSE at this machine's one-thread BLAS speed, measured here).

Both fits run the compiled kernels (calib.robot.kernels, turned on here by
`chain_batch.use_kernels`, as a process that fits many times would; a command on a small file
runs the numpy path instead, which does not load numba); `jit` is what they cost a fresh
process: the compilation once per install, then numba's import and the cached kernels' load.

The fits compared with scipy run without outlier rejection (scipy has none, and the default
rejection's neighbour scores, a Gaussian process over the poses, cost far more than the fit:
their time is reported on its own line, `default_with_rejection_ms`).

    python benchmarks/bench_fit.py [--quick] [--out benchmarks/results/bench_fit.json]

Prints a markdown table and writes the numbers as JSON (machine and date included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy
import scipy.optimize
from campaigns import (  # benchmarks/campaigns.py
    FLOP_PER_POSE,
    SIGMA_POS,
    SIGMA_ROT,
    blas_rate,
    campaign,
    limit_us,
    machine,
    warm_up,
)
from threadpoolctl import threadpool_limits

from calib.fit.identify import identify
from calib.fit.rigid import pose_residuals, register
from calib.robot import chain_batch

chain_batch.use_kernels()  # the compiled path for every fit here (chain_batch.compiled)


def scipy_fit(model, q, P, R, analytic: bool = False):
    """least_squares (trf) on the same weighted residual, from the same registered base and
    tool frames: with a 2-point finite-difference Jacobian (what a user would otherwise do),
    or with `analytic` the Jacobian calib.robot.kinematics computes (the one identify() uses), so
    the two differ only in the solver."""
    nominal = model.evaluate(q, np.zeros(len(model.parameters))).poses
    w = np.array([1 / SIGMA_ROT] * 3 + [1 / SIGMA_POS] * 3)

    spent: list[float] = []  # seconds in calib's model evaluations, this run

    def run() -> scipy.optimize.OptimizeResult:
        spent.clear()
        B, T = register(nominal, P, R, np.ones(len(q), bool))
        cache: dict[str, np.ndarray] = {}

        def evaluate(x: np.ndarray) -> None:
            if "x" not in cache or not np.array_equal(cache["x"], x):
                t0 = time.perf_counter()
                ev = model.evaluate(q, x, base_T=B, tool_T=T, jacobian=analytic)
                spent.append(time.perf_counter() - t0)
                cache["x"] = x.copy()
                cache["r"] = (pose_residuals(ev.poses, P, R) * w).ravel()
                if analytic:
                    # residual = measured - predicted: its derivative is minus the pose's
                    cache["J"] = -(ev.jacobian * w[None, :, None]).reshape(-1, len(x))

        def fun(x: np.ndarray) -> np.ndarray:
            evaluate(x)
            return cache["r"]

        def jac(x: np.ndarray) -> np.ndarray:
            evaluate(x)
            return cache["J"]

        return scipy.optimize.least_squares(
            fun, np.zeros(len(model.parameters)), jac=jac if analytic else "2-point"
        )

    run.spent = spent  # type: ignore[attr-defined]
    return run


def compare(model, q, P, R, rounds: int) -> dict[str, float]:
    """Interleaved timing (ten of ours, one scipy fit with finite differences and three with
    the analytic Jacobian, per round), so that the machine's drifts hit all alike; medians
    and minima of each."""
    run_fd = scipy_fit(model, q, P, R)
    run_an = scipy_fit(model, q, P, R, analytic=True)
    cal = identify(model, q, P, R, robust=False)  # warm-up
    res, res_an = run_fd(), run_an()
    ours, fd, an, default, solver = [], [], [], [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        identify(model, q, P, R)  # the default: with the outlier rejection's scores
        default.append(time.perf_counter() - t0)
        for _ in range(10):
            t0 = time.perf_counter()
            cal = identify(model, q, P, R, robust=False)
            ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = run_fd()
        fd.append(time.perf_counter() - t0)
        for _ in range(3):
            t0 = time.perf_counter()
            res_an = run_an()
            an.append(time.perf_counter() - t0)
            solver.append(an[-1] - sum(run_an.spent))
    med = statistics.median
    return {
        "ours_ms": med(ours) * 1e3,
        "ours_min_ms": min(ours) * 1e3,
        "ours_iterations": cal.iterations,
        "ours_cost": cal.history[-1].cost,
        "scipy_least_squares_fd_ms": med(fd) * 1e3,
        "scipy_min_ms": min(fd) * 1e3,
        "scipy_nfev": int(res.nfev),
        "scipy_njev": int(res.njev),
        "scipy_model_evaluations": int(res.nfev + res.njev * len(model.parameters)),
        "scipy_cost": float(res.cost),
        "speedup": med(fd) / med(ours),
        "speedup_of_minima": min(fd) / min(ours),
        "scipy_analytic_ms": med(an) * 1e3,
        "scipy_analytic_min_ms": min(an) * 1e3,
        "scipy_analytic_nfev": int(res_an.nfev),
        "scipy_analytic_njev": int(res_an.njev),
        "scipy_analytic_cost": float(res_an.cost),
        "speedup_vs_analytic": med(an) / med(ours),
        "speedup_vs_analytic_of_minima": min(an) / min(ours),
        "default_with_rejection_ms": med(default) * 1e3,
        # scipy's time outside calib's model evaluations (its solver, the residuals, the
        # registration): our fit can be at most this over our time faster than scipy's
        # solver alone, whatever our evaluations cost
        "scipy_analytic_outside_evaluations_ms": med(solver) * 1e3,
        "rounds": rounds,
    }


def scaling(sizes: list[int]) -> list[dict[str, float]]:
    """Fit time (without tracing) and peak traced memory (a second fit under tracemalloc);
    the time per pose over the arithmetic limit [us per pose], the faster of two measured
    right before and right after the fit (the machine's speed moves within minutes:
    benchmarks/bench_scale.py)."""
    rows = []
    warm_up()  # every kernel, the chunked path's too, loaded once for the process
    for n in sizes:
        model, q, P, R = campaign(n, seed=1)
        warm = min(n, 200)
        identify(model, q[:warm], P[:warm], R[:warm], robust=False)  # warm-up
        before = limit_us()
        t0, c0 = time.perf_counter(), time.process_time()
        cal = identify(model, q, P, R, robust=False)
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        limit = min(before, limit_us())
        tracemalloc.start()
        identify(model, q, P, R, robust=False)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append(
            {
                "poses": n,
                "seconds": elapsed,
                "peak_MiB": peak / 2**20,
                "iterations": cal.iterations,
                "us_per_pose": elapsed / n * 1e6,
                "cpu_us_per_pose": cpu / n * 1e6,
                # by the CPU time: on a shared machine the wall time counts other processes
                "times_arithmetic_limit": cpu / n * 1e6 / limit,
                "limit_us": limit,
                "bytes_per_pose": peak / n,
            }
        )
        print(
            f"  {n:>7d} poses: {elapsed * 1e3:9.1f} ms ({elapsed / n * 1e6:.1f} us/pose; CPU "
            f"{cpu / n * 1e6:.1f} us/pose, {cpu / n * 1e6 / limit:.1f}x the limit of "
            f"{limit:.2f}), "
            f"peak {peak / 2**20:8.1f} MiB",
            flush=True,
        )
    return rows


# In a fresh process, after the imports a fit needs: numba's import and every kernel of a fit
# compiled or loaded from the cache (one evaluation with the Jacobian, one residual), [wall s,
# CPU s] printed
_FIRST_FIT = """
import time
import numpy as np
from calib.fit.models import make_model
from calib.fit.rigid import fit_residuals
from calib.robot.description import load_robot
model = make_model("parallelogram+compliance", load_robot())
q = np.tile(np.radians([10.0, -90.0, -160.0, 20.0, 30.0, 40.0]), (3, 1))
t0, c0 = time.perf_counter(), time.process_time()
from calib.robot import chain_batch
chain_batch.use_kernels()
ev = model.evaluate(q, np.zeros(len(model.parameters)), jacobian=True)
fit_residuals(ev.poses, ev.poses[:, :3, 3], ev.poses[:, :3, :3])
print(time.perf_counter() - t0, time.process_time() - c0)
"""


def jit_cost() -> dict[str, float]:
    """What the compiled kernels (calib.robot.kernels) cost a fresh process before its first
    fit, beyond a warm fit: with an empty numba cache (the first run after an install: the
    compilation) and with the cache that run wrote (every later process: numba's import and
    the cached kernels' load), wall and CPU seconds, in subprocesses."""
    import subprocess
    import sys
    import tempfile

    code = _FIRST_FIT
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("compile", "cached"):
            got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True)  # fmt: skip
            wall, cpu = (float(v) for v in got.stdout.split())
            out[f"{label}_s"], out[f"{label}_cpu_s"] = wall, cpu
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and sizes")
    ap.add_argument("--out", default="benchmarks/results/bench_fit.json")
    ap.add_argument(
        "--blas-threads", type=int, default=1, help="BLAS threads for the scipy fit (default 1)"
    )
    args = ap.parse_args()
    start = machine()
    rate = blas_rate()
    limit = FLOP_PER_POSE / rate * 1e6
    print(f"one-thread BLAS {rate / 1e9:.1f} Gflop/s: the arithmetic limit {limit:.2f} us/pose")
    model, q, P, R = campaign(90)
    # Both fits with the same BLAS threading: identify() limits itself to one thread, and on
    # this 2-core machine scipy's threads spinning against any other process made it up to 5x
    # slower, which would flatter the ratio.
    with threadpool_limits(limits=args.blas_threads, user_api="blas"):
        f = compare(model, q, P, R, rounds=3 if args.quick else 10)
    f["blas_threads"] = args.blas_threads
    sizes = (
        [30, 100, 1000, 10000] if args.quick else [30, 100, 300, 1000, 3000, 10000, 30000, 100000]
    )
    print("scaling:")
    rows = scaling(sizes)
    result = {
        "benchmark": "bench_fit",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {**start, "scipy": scipy.__version__, "load_average_end": os.getloadavg()},
        "blas_flops": rate,
        "arithmetic_limit_us_per_pose": limit,
        "fit_90_poses": {"model": model.name, "parameters": len(model.parameters), **f},
        "scaling": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print()
    print(f"| fit of {model.name} ({len(model.parameters)} parameters), 90 poses "
          "| median | min |")  # fmt: skip
    print("|---|---:|---:|")
    print(
        f"| calib Gauss-Newton, analytic Jacobian ({f['ours_iterations']} iterations) "
        f"| {f['ours_ms']:.2f} ms | {f['ours_min_ms']:.2f} ms |"
    )
    print(
        "| scipy least_squares, finite-difference Jacobian "
        f"({f['scipy_model_evaluations']} model evaluations) "
        f"| {f['scipy_least_squares_fd_ms']:.1f} ms | {f['scipy_min_ms']:.1f} ms |"
    )
    print(f"| speed-up over finite differences | {f['speedup']:.0f}x "
          f"| {f['speedup_of_minima']:.0f}x |")  # fmt: skip
    print(
        "| scipy least_squares, given calib's analytic Jacobian "
        f"({f['scipy_analytic_nfev']} residuals, {f['scipy_analytic_njev']} Jacobians) "
        f"| {f['scipy_analytic_ms']:.1f} ms | {f['scipy_analytic_min_ms']:.1f} ms |"
    )
    print(
        f"| speed-up over scipy with the analytic Jacobian | {f['speedup_vs_analytic']:.1f}x "
        f"| {f['speedup_vs_analytic_of_minima']:.1f}x |"
    )
    print(
        "| scipy given the analytic Jacobian: its time outside calib's evaluations "
        f"| {f['scipy_analytic_outside_evaluations_ms']:.1f} ms | |"
    )
    print(
        f"| calib default fit, with the outlier rejection's neighbour scores "
        f"| {f['default_with_rejection_ms']:.1f} ms | |"
    )
    jit = jit_cost()
    result["jit"] = jit
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"compiled kernels, before a fresh process's first fit: {jit['compile_s']:.1f} s "
        f"(CPU {jit['compile_cpu_s']:.1f} s) with an empty numba cache (once per install), "
        f"{jit['cached_s']:.2f} s (CPU {jit['cached_cpu_s']:.2f} s) from the cache"
    )
    big = rows[-1]
    print()
    print("| ratio (this run) | measured | target |")
    print("|---|---:|---:|")
    print(f"| fit vs scipy given the same Jacobian, 90 poses (medians) "
          f"| {f['speedup_vs_analytic']:.2f}x | 5x |")  # fmt: skip
    print(f"| CPU time per pose / arithmetic limit, {big['poses']:,} poses "
          f"| {big['times_arithmetic_limit']:.1f}x | at most 5x |")  # fmt: skip
    print(
        f"(load {start['load_average'][0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
        f"end, {os.cpu_count()} CPUs, {start['date']})"
    )
    print(
        f"(final cost: ours {f['ours_cost']:.6f}, scipy with finite differences "
        f"{f['scipy_cost']:.6f}, with the analytic Jacobian {f['scipy_analytic_cost']:.6f})"
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

"""Benchmark: time per fit of `parallelogram+compliance`, against scipy's least_squares with a
finite-difference Jacobian on the same residual, in one run; then fit time and peak memory from
30 to 100,000 poses.

    python benchmarks/bench_fit.py [--quick] [--out benchmarks/results/bench_fit.json]

Prints a markdown table and writes the numbers as JSON (machine and date included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import statistics
import time
import tracemalloc
from pathlib import Path

import numpy as np
import scipy
import scipy.optimize

from calib.description import load_robot
from calib.identify import identify, pose_residuals, register
from calib.kinematics import evaluate
from calib.models import make_model
from calib.sampling import random_configurations
from calib.transforms import matrix_from_rotvec, transform_from_rt

SIGMA_POS, SIGMA_ROT = 0.05e-3, math.radians(0.01)


def scenario(n: int, seed: int = 0):
    robot = load_robot()
    model = make_model("parallelogram+compliance", robot)
    rng = np.random.default_rng(seed)
    s = model.structure
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in s.candidates}
    base_T = transform_from_rt(matrix_from_rotvec([0.1, -0.2, 2.0]), [3.0, 1.5, -0.4])
    tool_T = transform_from_rt(matrix_from_rotvec([0.0, 0.3, 0.0]), [0.1, 0.0, 0.15])
    q = random_configurations(robot, n, rng)
    true = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    P = true[:, :3, 3] + rng.normal(scale=SIGMA_POS, size=(n, 3))
    R = matrix_from_rotvec(rng.normal(scale=SIGMA_ROT, size=(n, 3))) @ true[:, :3, :3]
    return model, q, P, R


def time_ours(model, q, P, R, repeats: int) -> tuple[float, object]:
    identify(model, q, P, R)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        cal = identify(model, q, P, R)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), cal


def time_scipy(model, q, P, R, repeats: int) -> tuple[float, float, int]:
    """least_squares (trf) with a 2-point finite-difference Jacobian on the same weighted
    residual, from the same registered base and tool frames."""
    nominal = model.evaluate(q, np.zeros(len(model.parameters))).poses
    w = np.array([1 / SIGMA_ROT] * 3 + [1 / SIGMA_POS] * 3)

    def run() -> scipy.optimize.OptimizeResult:
        B, T = register(nominal, P, R, np.ones(len(q), bool))

        def fun(x: np.ndarray) -> np.ndarray:
            poses = model.evaluate(q, x, base_T=B, tool_T=T).poses
            return (pose_residuals(poses, P, R) * w).ravel()

        return scipy.optimize.least_squares(fun, np.zeros(len(model.parameters)), jac="2-point")

    run()
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = run()
        times.append(time.perf_counter() - t0)
    assert res is not None
    return statistics.median(times), float(res.cost), int(res.nfev)


def scaling(sizes: list[int]) -> list[dict[str, float]]:
    """Fit time (without tracing) and peak traced memory (a second fit under tracemalloc)."""
    rows = []
    for n in sizes:
        model, q, P, R = scenario(n, seed=1)
        identify(model, q[: min(n, 200)], P[: min(n, 200)], R[: min(n, 200)])  # warm-up
        t0 = time.perf_counter()
        cal = identify(model, q, P, R)
        elapsed = time.perf_counter() - t0
        tracemalloc.start()
        identify(model, q, P, R)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append(
            {
                "poses": n,
                "seconds": elapsed,
                "peak_MiB": peak / 2**20,
                "iterations": cal.iterations,
                "us_per_pose": elapsed / n * 1e6,
                "bytes_per_pose": peak / n,
            }
        )
        print(f"  {n:>7d} poses: {elapsed * 1e3:9.1f} ms, peak {peak / 2**20:8.1f} MiB", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and sizes")
    ap.add_argument("--out", default="benchmarks/results/bench_fit.json")
    args = ap.parse_args()
    repeats = 5 if args.quick else 30
    model, q, P, R = scenario(90)
    t_ours, cal = time_ours(model, q, P, R, repeats)
    t_scipy, cost_scipy, nfev = time_scipy(model, q, P, R, max(3, repeats // 10))
    our_cost = cal.history[-1].cost
    sizes = (
        [30, 100, 1000, 10000] if args.quick else [30, 100, 300, 1000, 3000, 10000, 30000, 100000]
    )
    print("scaling:")
    rows = scaling(sizes)
    result = {
        "benchmark": "bench_fit",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
        },
        "fit_90_poses": {
            "model": model.name,
            "parameters": len(model.parameters),
            "ours_ms": t_ours * 1e3,
            "ours_iterations": cal.iterations,
            "ours_cost": our_cost,
            "scipy_least_squares_fd_ms": t_scipy * 1e3,
            "scipy_nfev": nfev,
            "scipy_cost": cost_scipy,
            "speedup": t_scipy / t_ours,
        },
        "scaling": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    f = result["fit_90_poses"]
    print()
    print(f"| fit of {model.name} (37 parameters), 90 poses | time per fit |")
    print("|---|---:|")
    print(
        f"| calib Gauss-Newton, analytic Jacobian ({cal.iterations} iterations) "
        f"| {f['ours_ms']:.2f} ms |"
    )
    print(f"| scipy least_squares, finite-difference Jacobian ({nfev} evaluations) | "
          f"{f['scipy_least_squares_fd_ms']:.1f} ms |")  # fmt: skip
    print(f"| speed-up | {f['speedup']:.0f}x |")
    print(f"(final cost: ours {our_cost:.6f}, scipy {cost_scipy:.6f})")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

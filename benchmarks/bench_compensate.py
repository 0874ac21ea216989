"""Benchmark: compensation throughput (`calib.use.compensation.compensate`) of
`parallelogram+compliance` (or `--model`) for 1,000 targets, with joint columns (a nominal
program) and without, against scipy's least_squares per target on the same residual, in one run.

    python benchmarks/bench_compensate.py [--quick] [--out benchmarks/results/bench_compensate.json]

The targets are what a program taught on the nominal model asks for: the nominal model's probe
poses (with the registered base and tool frames) at 1,000 configurations drawn within the joint
and loop limits; the calibration is a kinematic truth with errors of +-1e-3 on every parameter.
scipy: `least_squares` (trf, 2-point finite-difference Jacobian) per target on the same
residual (orientation rad x 1 m, position m) of the calibrated model, started from the same
nominal joints, on a sample of the targets; its targets/s is compared with ours with joint
columns (ours also includes the nominal solve). Prints a markdown table and writes JSON.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import scipy
import scipy.optimize
from threadpoolctl import threadpool_limits

from calib.fit.calibration import Calibration
from calib.fit.models import make_model
from calib.fit.rigid import pose_residuals
from calib.robot.description import load_robot
from calib.robot.sampling import random_configurations
from calib.robot.transforms import matrix_from_rotvec, transform_from_rt
from calib.use.compensation import compensate

N_TARGETS = 1000


def scenario(
    n: int = N_TARGETS, seed: int = 0, model_name: str = "parallelogram+compliance"
) -> tuple[Calibration, np.ndarray, np.ndarray]:
    """A calibration of known truth (Model 4 by default), n nominal-program targets and their
    joints."""
    robot = load_robot()
    model = make_model(model_name, robot)
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    base_T = transform_from_rt(matrix_from_rotvec([0.1, -0.2, 2.0]), [3.0, 1.5, -0.4])
    tool_T = transform_from_rt(matrix_from_rotvec([0.0, 0.3, 0.0]), [0.1, 0.0, 0.15])
    cal = Calibration(model, x, np.zeros((len(x), len(x))), base_T, tool_T, 0, True, (),
                      5e-5, 1.7e-4, 1.0, 0)  # fmt: skip
    q = random_configurations(robot, n, rng)
    targets = model.evaluate(q, np.zeros(len(x)), base_T=base_T, tool_T=tool_T).poses
    return cal, targets, q


def time_ours(cal: Calibration, targets: np.ndarray, q: np.ndarray | None, rounds: int) -> dict:
    times, solved = [], 0
    for _ in range(rounds):
        t0 = time.perf_counter()
        res = compensate(cal, targets, q)
        times.append(time.perf_counter() - t0)
        solved = int(res.ok.sum())
    best, med = min(times), statistics.median(times)
    return {
        "targets": len(targets),
        "solved": solved,
        "median_s": med,
        "min_s": best,
        "targets_per_s": len(targets) / med,
        "targets_per_s_of_min": len(targets) / best,
    }


def time_scipy(cal: Calibration, targets: np.ndarray, q: np.ndarray, sample: int) -> dict:
    """least_squares per target from the nominal joints, on `sample` of the targets."""
    model = cal.model
    t0 = time.perf_counter()
    solved = 0
    for i in range(sample):
        T = targets[i : i + 1]

        def residual(qq: np.ndarray, T: np.ndarray = T) -> np.ndarray:
            p = model.evaluate(qq[None, :], cal.x, base_T=cal.base_T, tool_T=cal.tool_T).poses
            return pose_residuals(p, T[:, :3, 3], T[:, :3, :3])[0]

        r = scipy.optimize.least_squares(residual, q[i], xtol=1e-14, ftol=1e-14, gtol=1e-14)
        solved += int(np.linalg.norm(r.fun[3:]) < 1e-9)
    elapsed = time.perf_counter() - t0
    return {"targets": sample, "solved": solved, "s": elapsed, "targets_per_s": sample / elapsed}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, a smaller scipy sample")
    ap.add_argument("--out", default="benchmarks/results/bench_compensate.json")
    ap.add_argument("--model", default="parallelogram+compliance",
                    help="the calibration's model (parallelogram+gravity: Model 5's deflections "
                         "depend on every joint)")  # fmt: skip
    args = ap.parse_args()
    cal, targets, q = scenario(model_name=args.model)
    rounds = 2 if args.quick else 5
    compensate(cal, targets[:20], q[:20])  # warm-up (imports, caches)
    with threadpool_limits(limits=1, user_api="blas"):  # as compensate() runs itself
        with_joints = time_ours(cal, targets, q, rounds)
        without = time_ours(cal, targets, None, rounds)
        sp = time_scipy(cal, targets, q, 20 if args.quick else 100)
    ratio = with_joints["targets_per_s"] / sp["targets_per_s"]
    result = {
        "benchmark": "bench_compensate",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "load_average": os.getloadavg(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
        },
        "model": cal.model.name,
        "with_joint_columns": with_joints,
        "without_joint_columns": without,
        "scipy_least_squares_per_target": sp,
        "speedup_with_joint_columns": ratio,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"| compensation of {cal.model.name}, {N_TARGETS} targets | solved | targets/s "
          "(median) | targets/s (best) |")  # fmt: skip
    print("|---|---:|---:|---:|")
    for name, r in (("with joint columns", with_joints), ("without joint columns", without)):
        print(f"| calib, {name} | {r['solved']} | {r['targets_per_s']:.0f} "
              f"| {r['targets_per_s_of_min']:.0f} |")  # fmt: skip
    print(f"| scipy least_squares per target ({sp['targets']} targets) | {sp['solved']} "
          f"| {sp['targets_per_s']:.1f} | |")  # fmt: skip
    print(f"| speed-up with joint columns | | {ratio:.0f}x | |")
    print(f"(load average {os.getloadavg()[0]:.2f}); wrote {out}")


if __name__ == "__main__":
    main()

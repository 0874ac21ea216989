"""Benchmark: issue 16's gymnasium checks of `H4Calibration-v0` in vector environments.

    python benchmarks/bench_env.py [--steps 1000] [--out benchmarks/results/bench_env.json]

Runs `gymnasium.make_vec("H4Calibration-v0", num_envs=2, vectorization_mode=MODE)` for
`--steps` steps of a random policy, MODE = sync and async, and reports the wall time, the share
of steps that measured (the autoreset steps after each 30-step episode count as steps that did
not), the truncations and terminations, and the mean final validation error of the episodes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import time
from pathlib import Path

import gymnasium
import numpy as np

import testbed  # noqa: F401  (registers H4Calibration-v0)


def run(mode: str, steps: int, seed: int) -> dict[str, float]:
    envs = gymnasium.make_vec("H4Calibration-v0", num_envs=2, vectorization_mode=mode)
    t0 = time.perf_counter()
    try:
        envs.reset(seed=seed)
        envs.action_space.seed(seed)
        measured = truncated = terminated = 0
        finals: list[float] = []
        for _ in range(steps):
            _, _, term, trunc, info = envs.step(envs.action_space.sample())
            measured += int(info["measured"].sum())
            truncated += int(trunc.sum())
            terminated += int(term.sum())
            finals += [float(v) for v in info["validation_error_mm"][trunc]]
    finally:
        envs.close()
    return {
        "wall_s": time.perf_counter() - t0,
        "measured_share": measured / (2 * steps),
        "truncated": truncated,
        "terminated": terminated,
        "final_validation_mm": float(np.mean(finals)) if finals else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results/bench_env.json")
    args = ap.parse_args()
    results = {}
    for mode in ("sync", "async"):
        r = run(mode, args.steps, args.seed)
        results[mode] = r
        print(
            f"{mode}: {args.steps} steps x 2 envs in {r['wall_s']:.1f} s, measured on "
            f"{100 * r['measured_share']:.1f}% of steps, {r['truncated']} truncations, "
            f"{r['terminated']} terminations, mean final validation error "
            f"{r['final_validation_mm']:.4f} mm"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "benchmark": "bench_env",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "load": os.getloadavg(),
        "steps": args.steps,
        "results": results,
    }
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

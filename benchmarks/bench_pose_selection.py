"""Benchmark: issue 16's target for the full `h4 run pose-selection` (at most 60 s).

    python benchmarks/bench_pose_selection.py [--seed 0] [--quick]
        [--out benchmarks/results/bench_pose_selection.json]

Runs the whole experiment (4 robots, pools of 1,500, K = 10-120, the design bound, the greedy
policy through H4Calibration-v0, every fit) into a temporary run folder and reports its wall
time, the CPU time of this process, the load average before and after (the machine is shared:
a wall time far above the CPU time means other work took the cores), and a digest of the
optimised selections' scores so that two runs can be compared for identical selections.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from testbed.experiments import run_experiment

TARGET_S = 60.0


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="the --quick experiment instead")
    ap.add_argument("--out", default="benchmarks/results/bench_pose_selection.json")
    args = ap.parse_args()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        run = run_experiment(
            "pose-selection", seed=args.seed, out=Path(tmp) / "run", quick=args.quick
        )
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        results = json.loads((run / "results.json").read_text())
    load_after = os.getloadavg()
    picks = [[s["seed"], s["k"], s["score"], s["exchanges"]] for s in results["selection"]]
    digest = hashlib.sha256(json.dumps(picks).encode()).hexdigest()[:16]
    print(f"pose-selection --seed {args.seed}{' --quick' if args.quick else ''}")
    print(f"wall {wall:.1f} s, CPU {cpu:.1f} s (target: wall <= {TARGET_S:.0f} s, full run)")
    print(f"load average (1 min) before {load_before[0]:.2f}, after {load_after[0]:.2f}")
    print(f"selection digest {digest} ({len(picks)} selections)")
    result = {
        "benchmark": "bench_pose_selection",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
        },
        "seed": args.seed,
        "quick": args.quick,
        "wall_s": wall,
        "cpu_s": cpu,
        "target_s": TARGET_S,
        "load_before": load_before,
        "load_after": load_after,
        "selection_digest": digest,
        "selection": picks,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

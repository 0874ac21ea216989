"""Benchmark: `h4 evaluate` and `h4 check` on big files in bounded memory. Peak resident memory
(RSS, of the command's own process) and wall time at 100,000 and 1,000,000 rows; the target is
600 MiB for `h4 evaluate` on 1,000,000 rows (issue 24, finding 14).

    python benchmarks/bench_memory.py [--quick] [--sizes 100000,1000000]
                                      [--work DIR] [--out benchmarks/results/bench_memory.json]

A 200-configuration campaign is simulated (`h4 simulate`) and calibrated (`h4 calibrate`,
parallelogram); the big files are that calibration's own predictions at random configurations
within the limits, plus 0.05 mm / 0.01 deg of noise (written 10,000 rows at a time, so making
them needs little memory), with pose_id and split columns as `h4 simulate` writes them. Each
command runs as a child process; its peak RSS is the `ru_maxrss` that `os.wait4` returns for
that child alone. As the comparison a user would otherwise get, the same run reads the file
with the csv module into Python lists (the least any reader that holds the whole table keeps),
in a child too. Prints a markdown table; writes the numbers as JSON (machine and load included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

PIECE = 10_000  # rows made and written at a time
SIGMA_POS, SIGMA_DEG = 0.05e-3, 0.01
TARGET_MIB = 600.0  # h4 evaluate on 1,000,000 rows


def h4() -> str:
    return str(Path(sys.executable).with_name("h4"))


def calibration(work: Path) -> Path:
    """PARAMS.json of a small simulated campaign (made once per work folder)."""
    params = work / "P.json"
    if not params.exists():
        small = work / "small.csv"
        run = dict(check=True, cwd=work, stdout=subprocess.DEVNULL)
        simulate = [h4(), "simulate", "--poses", "200", "--seed", "1", "--out", str(small)]
        subprocess.run(simulate, **run)
        subprocess.run(
            [h4(), "calibrate", str(small), "--model", "parallelogram", "--out", str(params)], **run
        )
    return params


def big_file(work: Path, params: Path, n: int) -> Path:
    """A dataset CSV of n rows predicted by the calibration, with noise (made once)."""
    from calib.data.dataset import dataset_csv
    from calib.fit.calibration import load_calibration
    from calib.robot.sampling import random_configurations
    from calib.robot.transforms import matrix_from_rotvec

    path = work / f"rows{n}.csv"
    if path.exists():
        return path
    cal = load_calibration(str(params))
    robot = cal.model.robot
    rng = np.random.default_rng(n)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as fh:
        for start in range(0, n, PIECE):
            k = min(PIECE, n - start)
            q = random_configurations(robot, k, rng)
            poses = cal.predict(q)
            poses[:, :3, 3] += rng.normal(scale=SIGMA_POS, size=(k, 3))
            turn = matrix_from_rotvec(rng.normal(scale=math.radians(SIGMA_DEG), size=(k, 3)))
            poses[:, :3, :3] = turn @ poses[:, :3, :3]
            ids = np.arange(start, start + k)
            split = np.where(rng.random(k) < 0.25, "validation", "calibration")
            text = dataset_csv(
                q, poses, {"pose_id": ids, "split": split}, columns=robot.joint_columns
            )
            fh.write(text if start == 0 else text.split("\n", 1)[1])
    tmp.replace(path)
    return path


def measure(argv: list[str]) -> dict[str, float | int]:
    """Run argv as a child: its exit status, wall seconds and peak RSS [MiB] (its own)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {
        "exit": proc.returncode,
        "seconds": time.perf_counter() - t0,
        "peak_MiB": usage.ru_maxrss / 2**10,  # Linux: kilobytes
    }


CSV_NAME = "csv module, lists"
CSV_LISTS = "import csv, sys; rows = list(csv.reader(open(sys.argv[1], newline='')))"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100,000 rows only")
    ap.add_argument("--sizes", help="comma-separated row counts (default 100k, 1M)")
    ap.add_argument("--work", default="benchmarks/results/bench_memory", help="files made here")
    ap.add_argument("--out", default="benchmarks/results/bench_memory.json")
    args = ap.parse_args()
    sizes = [100_000] if args.quick else [100_000, 1_000_000]
    if args.sizes:
        sizes = [int(s) for s in args.sizes.split(",")]
    work = Path(args.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    print(f"==> a calibration to evaluate ({work})", flush=True)
    params = calibration(work)
    load_before = os.getloadavg()
    rows = []
    for n in sizes:
        print(f"==> {n:,} rows: making the file", flush=True)
        data = big_file(work, params, n)
        commands = {
            "evaluate": [h4(), "evaluate", str(params), str(data)],
            "evaluate --split validation": [
                h4(), "evaluate", str(params), str(data), "--split", "validation"
            ],
            "check": [h4(), "check", str(data)],
            CSV_NAME: [sys.executable, "-c", CSV_LISTS, str(data)],
        }  # fmt: skip
        for name, argv in commands.items():
            r = measure(argv)
            r |= {"rows": n, "command": name, "file_MiB": data.stat().st_size / 2**20}
            print(
                f"  {name:<28} exit {r['exit']}  {r['seconds']:7.1f} s  "
                f"peak {r['peak_MiB']:7.0f} MiB",
                flush=True,
            )
            rows.append(r)
    result = {
        "benchmark": "bench_memory",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
            "python": platform.python_version(),
        },
        "target": f"h4 evaluate on 1,000,000 rows under {TARGET_MIB:g} MiB",
        "runs": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print()
    print("| rows | command | exit | time | peak RSS | csv lists, same file |")
    print("|---:|---|---:|---:|---:|---:|")
    for r in rows:
        if r["command"] == CSV_NAME:
            continue
        ref = next(x for x in rows if x["rows"] == r["rows"] and x["command"] == CSV_NAME)
        print(
            f"| {r['rows']:,} | h4 {r['command']} | {r['exit']} | {r['seconds']:.1f} s | "
            f"{r['peak_MiB']:.0f} MiB | {ref['peak_MiB']:.0f} MiB |"
        )
    after = os.getloadavg()[0]
    print(f"(load average {load_before[0]:.1f} before, {after:.1f} after; wrote {out})")
    big = [r for r in rows if r["rows"] >= 1_000_000 and r["command"] == "evaluate"]
    if big and big[0]["peak_MiB"] >= TARGET_MIB:
        print(f"h4 evaluate on {big[0]['rows']:,} rows: over the {TARGET_MIB:g} MiB target")
        sys.exit(1)


if __name__ == "__main__":
    main()

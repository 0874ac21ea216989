"""Start-up of `h4` (issue 29): `h4 --help` and `h4 check` on a small file against what any
numerical Python pays, `python -c "import numpy, scipy.linalg"`, measured side by side.

Each round runs the three commands once, in turn (interleaved, so that a busy spell of the
shared machine falls on all three alike); the medians over the rounds and their ratios are
printed as JSON with the load average and the date. Targets (issue 29): `h4 --help` at most
1x, `h4 check` at most 2x. `h4` is run as `python -c "from calib.entry import main; ..."` (what
the installed script does), so PYTHONPATH selects the code measured (e.g. an older checkout).

Usage: python benchmarks/bench_startup.py [--rounds 10] [--poses 40]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

H4 = "import sys; from calib.entry import main; sys.argv[0] = 'h4'; sys.exit(main())"
BASELINE = "import numpy, scipy.linalg"


def _seconds(argv: list[str]) -> float:
    start = time.perf_counter()
    out = subprocess.run(argv, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if out.returncode not in (0, 3):  # 3: a result h4 doubts, still a full run
        raise SystemExit(f"{' '.join(argv)}: exit {out.returncode}\n{out.stderr}")
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--poses", type=int, default=40, help="rows of the file h4 check reads")
    args = ap.parse_args()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "DATA.csv"
        subprocess.run(
            [py, "-c", H4, "simulate", "--poses", str(args.poses), "--out", str(data)],
            check=True, capture_output=True,
        )  # fmt: skip
        commands = {
            "numpy_scipy_linalg": [py, "-c", BASELINE],
            "h4_help": [py, "-c", H4, "--help"],
            "h4_check": [py, "-c", H4, "check", str(data)],
        }
        for argv in commands.values():  # warm the file cache and the .pyc files
            _seconds(argv)
        times: dict[str, list[float]] = {k: [] for k in commands}
        load_before = os.getloadavg()
        for _ in range(args.rounds):
            for name, argv in commands.items():
                times[name].append(_seconds(argv))
        load_after = os.getloadavg()
    median = {k: statistics.median(v) for k, v in times.items()}
    base = median["numpy_scipy_linalg"]
    report = {
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "load_average_1_5_15": {"before": load_before, "after": load_after},
        "cpus": os.cpu_count(),
        "rounds": args.rounds,
        "median_s": {k: round(v, 4) for k, v in median.items()},
        "ratio_h4_help": round(median["h4_help"] / base, 2),
        "ratio_h4_check": round(median["h4_check"] / base, 2),
        "targets": {"ratio_h4_help": 1.0, "ratio_h4_check": 2.0},
        "check_poses": args.poses,
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

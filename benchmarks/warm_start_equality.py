"""Cross-validation folds from the fit of every row against folds from the nominal robot, and
both against the folds' true minimum (the same folds fitted with no step criterion and a
tolerance of 1e-15): the largest relative difference of the folds' held-out means, the
iterations, the rejected rows and doubts (docs/performance.md, "Warm starts"). On the real
FANUC campaign (when its copy is on the machine), the UR10e campaign of docs/real-data/ and a
simulated narrow campaign (tests/narrow.py), with and without the prior.

    OPENBLAS_NUM_THREADS=1 python benchmarks/warm_start_equality.py [--quick]

--quick: 6 folds of FANUC and 5 of UR10e only (no leave-one-out, no narrow campaign).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from bench_rejection_quick import ROOT, _fanuc, _narrow  # benchmarks/bench_rejection_quick.py

import calib.fit.gauss_newton as gn
from calib.data.dataset import read_dataset
from calib.fit.crossvalidation import crossvalidate
from calib.fit.identify import FitOptions
from calib.fit.models import make_model
from calib.robot.description import load_robot


def _ur10e(folder: Path):
    out = folder / "ur10e.csv"
    joints = "shoulder_pan_joint,shoulder_lift_joint,elbow_joint,wrist_1_joint,wrist_2_joint,"
    joints += "wrist_3_joint"
    src = ROOT / "docs" / "real-data" / "figaroh-ur10e" / "calibration.csv"
    script = ROOT / "scripts" / "figaroh_to_dataset.py"
    subprocess.run([sys.executable, str(script), str(src), "--out", str(out), "--joints", joints],
                   check=True, capture_output=True)  # fmt: skip
    return read_dataset(out, load_robot("ur10e").joint_columns)


def compare(name: str, robot: str, data, model: str, options: FitOptions, **kw) -> None:
    m = make_model(model, load_robot(robot))
    for prior in (True, False):
        opt = replace(options, prior=prior)
        res = {}
        for label, warm, tight in (("cold", False, False), ("warm", True, False),
                                   ("minimum", False, True)):  # fmt: skip
            step = gn.STEP_FRACTION
            o = replace(opt, tolerance=1e-15, max_iterations=300) if tight else opt
            gn.STEP_FRACTION = 0.0 if tight else step
            c0 = time.process_time()
            try:
                cv = crossvalidate(m, data, o, (0.05, 0.2), warm=warm, **kw)
            finally:
                gn.STEP_FRACTION = step
            res[label] = (
                np.array([f.held_out.mean_mm if f.held_out else np.nan for f in cv.folds]),
                sum(f.iterations or 0 for f in cv.folds), time.process_time() - c0,
                [(f.rejected, f.doubts) for f in cv.folds],
            )  # fmt: skip
        c, w, t = res["cold"][0], res["warm"][0], res["minimum"][0]

        def rel(a: np.ndarray, b: np.ndarray) -> float:
            return float(np.nanmax(np.abs(a - b) / np.abs(b)))

        print(
            f"| {name} | {'yes' if prior else 'no'} | {rel(w, c):.1e} | {rel(c, t):.1e} | "
            f"{rel(w, t):.1e} | {res['cold'][1]} / {res['warm'][1]} | "
            f"{res['cold'][2]:.2f} / {res['warm'][2]:.2f} | "
            f"{'yes' if res['cold'][3] == res['warm'][3] else 'NO'} |",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(
        "| campaign, model, folds | prior | warm vs cold | cold vs minimum | warm vs minimum | "
        "iterations cold / warm | CPU s cold / warm | same rejections and doubts |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        fanuc = _fanuc(folder)
        if fanuc is not None:
            cases = [("serial", {"k": 6})] + ([] if args.quick else [("serial", {"k": None}),
                                                                      ("serial+compliance",
                                                                       {"k": 6})])  # fmt: skip
            for model, kw in cases:
                folds = "leave-one-out" if kw["k"] is None else str(kw["k"])
                compare(f"FANUC, {model}, {folds}", "fanuc_r2000ic165f", fanuc, model,
                        FitOptions(), **kw)  # fmt: skip
        ur = _ur10e(folder)
        ur_options = FitOptions(sigma_pos=1.5e-3, sigma_rot=math.radians(0.3))
        compare("UR10e, serial, 5 in file order", "ur10e", ur, "serial", ur_options, k=5,
                in_order=True)  # fmt: skip
        if not args.quick:
            compare("UR10e, serial, leave-one-out", "ur10e", ur, "serial", ur_options, k=None)
            compare("narrow (seed 0), serial, 5", "abb_irb120", _narrow(folder), "serial",
                    FitOptions(sigma_pos=1e-5), k=5)  # fmt: skip


if __name__ == "__main__":
    main()

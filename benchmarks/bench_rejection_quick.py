"""The rows of `bench_rejection.py --quick` (issue 29, `make bench`): the rejection against no
rejection and scipy at the issue's baseline, one refit from the nominal robot against from the
last fit, the SMR neighbour scores dense against local, crossvalidate's folds from the nominal
robot against from the fit of every row. See bench_rejection.py's docstring."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from bench_fit import scipy_fit  # benchmarks/bench_fit.py
from bench_rejection import blundered  # benchmarks/bench_rejection.py
from campaigns import machine  # benchmarks/campaigns.py
from threadpoolctl import threadpool_limits

from calib.fit.identify import FitOptions, fit, measurements
from calib.fit.models import make_model
from calib.robot.description import load_robot

ROOT = Path(__file__).resolve().parents[1]
FANUC = Path(
    os.environ.get("H4_BOBY_KLIMCHIK", "/work/.mirror/RABKKK+LaserTrackerPoseData4KinIdent/repo")
)
# issue 29's statement: Model 1, 1,000 poses, 10 rejected
BASELINE = {"with_rejection_ms": 47.0, "without_ms": 10.7, "vs_scipy": 0.71}


def cpu(f: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.process_time()
    out = f()
    return time.process_time() - t0, out


def issue_baseline(rounds: int = 5) -> dict[str, Any]:
    """Model 1 on the 1,000 blundered poses: each fit timed `rounds` times, interleaved
    (the neighbours' fit twice: it takes about a second), medians [ms]."""
    model = make_model("1", load_robot())
    _, q, P, R, bad = blundered(1000)
    d = measurements(model, q, P, R)
    scipy_run = scipy_fit(model, q, P, R, analytic=True)
    first = fit(model, d, FitOptions(robust=False))
    misfit = fit(model, d, FitOptions(rejection="misfit"))
    assert misfit.robust is not None
    kept = np.setdiff1d(np.arange(len(d)), [r.index for r in misfit.robust.rejected])
    sub = d.subset(kept)
    warm = FitOptions(robust=False, x0=first.x, base_T=first.base_T, tool_T=first.tool_T)
    runs: dict[str, Callable[[], Any]] = {
        "none": lambda: fit(model, d, FitOptions(robust=False)),
        "misfit": lambda: fit(model, d, FitOptions(rejection="misfit")),
        "scipy": scipy_run,
        "refit_from_nominal": lambda: fit(model, sub, FitOptions(robust=False)),
        "refit_from_last_fit": lambda: fit(model, sub, warm),
    }
    times: dict[str, list[float]] = {k: [] for k in [*runs, "neighbours"]}
    results: dict[str, Any] = {}
    for r in range(rounds):
        for name, f in runs.items():
            t, results[name] = cpu(f)
            times[name].append(t)
        if r < 2:
            t, results["neighbours"] = cpu(lambda: fit(model, d, FitOptions()))
            times["neighbours"].append(t)
    ms = {k: statistics.median(v) * 1e3 for k, v in times.items()}
    found = {
        k: sorted(r.index for r in results[k].robust.rejected) for k in ("misfit", "neighbours")
    }
    return {
        "ms": ms,
        "rejected": {k: len(v) for k, v in found.items()},
        "blunders_found": {k: len(set(v) & bad) for k, v in found.items()},
        "iterations": {
            k: results[k].iterations for k in ("refit_from_nominal", "refit_from_last_fit")
        },
        "refit_parameters_max_difference": float(
            np.max(np.abs(results["refit_from_nominal"].x - results["refit_from_last_fit"].x))
        ),
        "misfit_over_none": ms["misfit"] / ms["none"],
        "scipy_over_misfit": ms["scipy"] / ms["misfit"],
        "neighbours_over_none": ms["neighbours"] / ms["none"],
        "refit_speedup": ms["refit_from_nominal"] / ms["refit_from_last_fit"],
    }


LEVER = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.02, 0.06, 0.0]])


def smr_rows(n: int, seed: int = 0) -> Any:
    """n configurations of three SMRs in a 1.2 rad cube with a smooth field (tests/
    test_rejection_scale.py's), noise 0.05 mm, three blunders of 2 mm."""
    from calib.fit.residual import Rows

    rng = np.random.default_rng(seed)
    qc = rng.uniform(-0.6, 0.6, (n, 6))
    f = np.zeros((n, 6))
    f[:, 0] = 4e-4 * np.sin(qc[:, 4])
    f[:, 3] = 2e-4 * np.sin(2 * qc[:, 1]) + 1e-4 * qc[:, 2]
    f[:, 4] = 1.5e-4 * np.cos(qc[:, 0] + qc[:, 3])
    f[:, 5] = 2e-4 * qc[:, 1] * qc[:, 2]
    f = np.repeat(f, 3, axis=0)
    lever = np.tile(LEVER, (n, 1))
    y = np.zeros((3 * n, 6))
    y[:, 3:] = f[:, 3:] + np.cross(f[:, :3], lever) + rng.normal(size=(3 * n, 3)) * 5e-5
    for i in (5, 52, 200):
        y[i, 3:] += 2e-3 / np.sqrt(3)
    w = np.zeros((3 * n, 6))
    w[:, 3:] = 2e4
    return Rows(np.repeat(qc, 3, axis=0), y, w, lever)


def smr_scores() -> dict[str, Any]:
    """CPU seconds of the neighbour scores of three-SMR configurations, dense and local."""
    from calib.fit.residual_scores import neighbour_scores

    out: dict[str, Any] = {}
    rows = smr_rows(200)
    out["200_dense_s"], dense = cpu(lambda: neighbour_scores(rows, local=False))
    out["200_local_s"], local = cpu(lambda: neighbour_scores(rows, local=True))
    out["200_median_score_ratio"] = float(np.median(local[0] / dense[0]))
    out["200_blunder_score_ratio"] = (local[0][[5, 52, 200]] / dense[0][[5, 52, 200]]).tolist()
    big = smr_rows(1000, seed=1)
    out["1000_local_s"], _ = cpu(lambda: neighbour_scores(big))
    # the dense form grows as the cube of the measurements
    out["1000_dense_estimated_s"] = out["200_dense_s"] * 5**3
    return out


def _fanuc(folder: Path) -> Any:
    """The real FANUC campaign converted into `folder` (None when its copy is absent)."""
    from calib.data.dataset import read_dataset

    src = folder / "N1N2N3Jval.csv"
    r = subprocess.run(["git", "-C", str(FANUC), "show", "HEAD:N1N2N3Jval.csv"],
                       capture_output=True, timeout=30)  # fmt: skip
    if r.returncode != 0 or not r.stdout:
        return None
    src.write_bytes(r.stdout)
    out = folder / "fanuc.csv"
    convert = [sys.executable, str(ROOT / "scripts" / "convert_boby_klimchik.py"), str(src)]
    subprocess.run([*convert, "--out", str(out)], check=True, capture_output=True)
    return read_dataset(out, load_robot("fanuc_r2000ic165f").joint_columns)


def _narrow(folder: Path) -> Any:
    sys.path.insert(0, str(ROOT))
    from tests.narrow import campaign

    return campaign(0, folder).data


def cv_pair(robot: str, data: Any, options: FitOptions, k: int | None) -> dict[str, Any]:
    """crossvalidate from the nominal robot (before) and from the fit of every row (now)."""
    from calib.fit.crossvalidation import crossvalidate

    model = make_model("serial", load_robot(robot))
    out: dict[str, Any] = {}
    held = {}
    for label, warm in (("before", False), ("now", True)):
        t0, c0 = time.perf_counter(), time.process_time()
        cv = crossvalidate(model, data, options, (0.05, 0.2), k=k, warm=warm)
        out[f"{label}_cpu_s"] = time.process_time() - c0
        out[f"{label}_wall_s"] = time.perf_counter() - t0
        out[f"{label}_iterations"] = [f.iterations for f in cv.folds]
        held[label] = np.array([f.held_out.mean_mm for f in cv.folds if f.held_out])
    out["held_out_max_relative_difference"] = float(
        np.max(np.abs(held["now"] - held["before"]) / held["before"])
    )
    return out


def quick(out_path: str) -> None:
    info = machine()
    print(f"{info['date']}; load average {info['load_average']}; one BLAS thread", flush=True)
    with threadpool_limits(limits=1, user_api="blas"):
        m, q, P, R, _ = blundered(100)
        fit(m, measurements(m, q, P, R), FitOptions())  # warm up
        base = issue_baseline()
        smr = smr_scores()
        cvs = {}
        with tempfile.TemporaryDirectory() as tmp:
            fanuc = _fanuc(Path(tmp))
            if fanuc is not None:
                cvs["FANUC serial, 6 folds"] = cv_pair(
                    "fanuc_r2000ic165f", fanuc, FitOptions(prior=True), 6
                )
            cvs["narrow campaign (seed 0), serial, 5 folds"] = cv_pair(
                "abb_irb120", _narrow(Path(tmp)), FitOptions(sigma_pos=1e-5, prior=True), 5
            )
    ms = base["ms"]
    print("\n| what | now | beside | ratio | issue 29's baseline |\n|---|---:|---:|---:|---|")
    print(
        f"| Model 1, 1,000 poses, `misfit` rejection ({base['rejected']['misfit']} rejected) "
        f"vs none | {ms['misfit']:.1f} ms | {ms['none']:.1f} ms | "
        f"{base['misfit_over_none']:.2f}x | 47 ms vs 10.7 ms (4.4x) |"
    )
    print(
        f"| the same vs scipy least_squares (same Jacobian, no rejection) | {ms['misfit']:.1f} ms"
        f" | {ms['scipy']:.1f} ms | {base['scipy_over_misfit']:.2f}x scipy | 0.71x scipy |"
    )
    print(
        f"| the same, default `neighbours` rejection ({base['rejected']['neighbours']} rejected)"
        f" vs none | {ms['neighbours']:.0f} ms | {ms['none']:.1f} ms | "
        f"{base['neighbours_over_none']:.0f}x | |"
    )
    it = base["iterations"]
    print(
        f"| one refit of the kept rows, from the last fit vs from nominal | "
        f"{ms['refit_from_last_fit']:.1f} ms ({it['refit_from_last_fit']} iterations) | "
        f"{ms['refit_from_nominal']:.1f} ms ({it['refit_from_nominal']}) | "
        f"{base['refit_speedup']:.2f}x | refits from scratch |"
    )
    print(
        f"| neighbour scores, 200 configurations x 3 SMRs, local vs dense | "
        f"{smr['200_local_s']:.2f} s | {smr['200_dense_s']:.2f} s | "
        f"{smr['200_dense_s'] / smr['200_local_s']:.1f}x | cubic |"
    )
    print(
        f"| the same at 1,000 configurations (dense estimated by the cube) | "
        f"{smr['1000_local_s']:.2f} s | ~{smr['1000_dense_estimated_s']:.0f} s | "
        f"~{smr['1000_dense_estimated_s'] / smr['1000_local_s']:.0f}x | |"
    )
    for name, c in cvs.items():
        print(f"| crossvalidate {name}: folds from the full fit vs from nominal, CPU | "
              f"{c['now_cpu_s']:.2f} s ({sum(c['now_iterations'])} iterations) | "
              f"{c['before_cpu_s']:.2f} s ({sum(c['before_iterations'])}) | "
              f"{c['before_cpu_s'] / c['now_cpu_s']:.2f}x; held out equal to "
              f"{c['held_out_max_relative_difference']:.0e} | serial from nominal |")  # fmt: skip
    print(f"\nload average at the end {[round(x, 2) for x in os.getloadavg()]}")
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    result = {"machine": info, "issue_baseline": base, "smr_scores": smr,
              "crossvalidate": cvs, "baseline_stated": BASELINE}  # fmt: skip
    Path(out_path).write_text(json.dumps(result, indent=1) + "\n")

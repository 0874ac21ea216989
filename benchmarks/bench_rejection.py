"""Benchmark: the cost of outlier rejection. CPU seconds of identify() on the synthetic campaign
(`campaigns.py`, `parallelogram+compliance`) with 10 blunders of 1 mm and a smooth error field
the model lacks (sub-millimetre, in the joints: what makes the neighbour regression choose a
correction), under the default rejection (`neighbours`), `misfit`, and none, by pose count;
each as a ratio to the fit without rejection in the same run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_rejection.py [--sizes 250,500,1000,2000]
                                   [--skip-neighbours-above N] [--out FILE.json]

CPU time (time.process_time) so a busy machine inflates it less than wall time; the load
average is printed beside the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from campaigns import campaign  # benchmarks/campaigns.py

from calib.fit.identify import FitOptions, fit, identify, measurements


def field(q: np.ndarray) -> np.ndarray:
    """A smooth position error (N, 3) [m] the model cannot follow."""
    out = np.zeros((len(q), 3))
    out[:, 0] = 2e-4 * np.sin(2 * q[:, 1]) + 1e-4 * q[:, 2]
    out[:, 1] = 1.5e-4 * np.cos(q[:, 0] + q[:, 3])
    out[:, 2] = 2e-4 * q[:, 1] * q[:, 2]
    return out


def blundered(n: int, seed: int = 1):
    model, q, P, R = campaign(n, seed=seed)
    P = P + field(q)
    rng = np.random.default_rng(seed + 100)
    bad = rng.choice(n, size=10, replace=False)
    P[bad] += rng.normal(size=(10, 3)) / np.sqrt(3) * 1e-3
    return model, q, P, R, set(bad.tolist())


def cpu(model, d, options: FitOptions):
    """CPU seconds of fit() and its result."""
    t0 = time.process_time()
    out = fit(model, d, options)
    return time.process_time() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="250,500,1000,2000")
    ap.add_argument("--skip-neighbours-above", type=int, default=10**9)
    ap.add_argument("--out")
    args = ap.parse_args()
    identify(*blundered(100)[:4])  # warm up
    rows = []
    print(
        f"load average {os.getloadavg()[0]:.1f}; OPENBLAS_NUM_THREADS="
        f"{os.environ.get('OPENBLAS_NUM_THREADS')}"
    )
    print("| poses | none s | misfit s | neighbours s | neighbours / none | rejected (of 10) |")
    print("|---|---|---|---|---|---|")
    for n in [int(s) for s in args.sizes.split(",")]:
        model, q, P, R, bad = blundered(n)
        d = measurements(model, q, P, R)
        t_none, _ = cpu(model, d, FitOptions(robust=False))
        t_mis, c_mis = cpu(model, d, FitOptions(rejection="misfit"))
        row = {
            "poses": n,
            "none_s": t_none,
            "misfit_s": t_mis,
            "misfit_rejected": sorted(r.index for r in c_mis.robust.rejected),
        }
        t_nb, hit = float("nan"), "-"
        if n <= args.skip_neighbours_above:
            t_nb, c_nb = cpu(model, d, FitOptions())
            got = {r.index for r in c_nb.robust.rejected}
            row["neighbours_rejected"] = sorted(got)
            hit = f"{len(got & bad)} (+{len(got - bad)} good)"
        row["neighbours_s"] = t_nb
        row["load"] = os.getloadavg()[0]
        rows.append(row)
        print(
            f"| {n} | {t_none:.2f} | {t_mis:.2f} | {t_nb:.2f} | {t_nb / t_none:.1f} | {hit} |"
            f" load {row['load']:.1f}",
            flush=True,
        )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()

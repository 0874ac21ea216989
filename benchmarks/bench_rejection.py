"""Benchmark: the cost of outlier rejection. CPU seconds of identify() on the synthetic campaign
(`campaigns.py`, `parallelogram+compliance`) with 10 blunders of 1 mm and a smooth error field
the model lacks (sub-millimetre, in the joints: what makes the neighbour regression choose a
correction), under the default rejection (`neighbours`), `misfit`, and none, by pose count;
each as a ratio to the fit without rejection in the same run.

`--quick` (what `make bench` runs, under a minute on a quiet machine) instead measures, side
by side in one run, what issue 29 states:

- the issue's baseline, Model 1 on 1,000 poses with 10 rejected (47 ms with rejection against
  10.7 ms without, 0.71x scipy): the fit with `misfit` rejection, with `neighbours`, without,
  scipy's least_squares given the same Jacobian (no rejection: it has none), and one refit of
  the rows kept from the nominal robot (how the rejection refitted before) against from the
  last fit (how it refits);
- the neighbour scores of configurations of three SMRs: the dense form against the local one
  (`_LocalBlocks`) at 200 configurations, the local one alone at 1,000 (the dense form there
  is an eigendecomposition of 9,000 measurements per length);
- `crossvalidate` with every fold from the nominal robot (before) against from the fit of every
  row (now), on the real FANUC campaign (6 folds; when its copy is on the machine) and a
  simulated narrow one (tests/narrow.py): CPU time, iterations, the largest difference of the
  folds' held-out means.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_rejection.py [--sizes 250,500,1000,2000]
                                   [--skip-neighbours-above N] [--out FILE.json]
    python benchmarks/bench_rejection.py --quick [--out benchmarks/results/bench_rejection.json]

CPU time (time.process_time) so a busy machine inflates it less than wall time; the load
average and date are printed beside the numbers.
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
    ap.add_argument("--quick", action="store_true", help="issue 29's rows (make bench)")
    ap.add_argument("--out")
    args = ap.parse_args()
    if args.quick:
        from bench_rejection_quick import quick  # benchmarks/bench_rejection_quick.py

        quick(args.out or "benchmarks/results/bench_rejection.json")
        return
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

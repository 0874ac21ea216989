"""The wrist pattern's creep measured to its end (docs/real-campaigns.md): per fold of a
narrow pattern campaign (tests/narrow.py, `pattern=True`), h4's plain fit (no prior, no
rejection) allowed --cap iterations, its cost at 25 and 50 iterations and at its end, and the
reference fit's (tests/reference_fit.py) Jacobian count and cost on the same rows.

    python scripts/narrow_valley.py --seed 0 [--cap 3000] [--no-reference]

Slow: the campaign's simulation (a minute or more) and the reference (30-60 s per fold).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import tests.reference_fit as rf
from calib.fit.crossvalidation import assign_folds
from calib.fit.identify import FitOptions
from calib.fit.models import make_model
from calib.fit.target_files import rows_from_dataset
from calib.fit.targets import fit_rows
from calib.robot.description import load_robot
from testbed.model import joint_values
from tests import narrow


def reference(c: narrow.Campaign, train: np.ndarray) -> tuple[int, float, float]:
    """The reference fit of the rows `train`: Jacobians evaluated, cost, CPU seconds."""
    calls = [0]
    jacobian = rf._residual_jacobian

    def counted(*args):
        calls[0] += 1
        return jacobian(*args)

    rf._residual_jacobian = counted
    try:
        S, flange = narrow.screws()
        qpos = joint_values(load_robot(narrow.ROBOT), c.data.q)[train]
        t = time.process_time()
        fit = rf.fit_reference(S, qpos, np.zeros(int(train.sum()), int),
                               c.data.positions[train], sigma=(narrow.NOISE_MM * 1e-3, 1.0),
                               x_start=flange[None])  # fmt: skip
        return calls[0], fit.cost, time.process_time() - t
    finally:
        rf._residual_jacobian = jacobian


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cap", type=int, default=3000, help="h4's iteration limit")
    ap.add_argument("--no-reference", action="store_true", help="h4's fits only")
    args = ap.parse_args(argv)
    sigma = narrow.NOISE_MM * 1e-3
    model = make_model("serial", load_robot(narrow.ROBOT))
    with tempfile.TemporaryDirectory() as tmp:
        print(f"simulating the pattern campaign of seed {args.seed} ...", flush=True)
        c = narrow.campaign(args.seed, Path(tmp), pattern=True)
    folds = assign_folds(c.data, narrow.FOLDS, 0)
    print("| fold | h4 iterations | h4 cost at 25 / 50 / end | s | reference Jacobians | "
          "reference cost | s |\n|---:|---:|---|---:|---:|---:|---:|")  # fmt: skip
    for f in range(narrow.FOLDS):
        train = folds != f
        rows = rows_from_dataset(c.data.subset(train), sigma, 1.0)
        t = time.process_time()
        cal = fit_rows(model, rows, FitOptions(sigma_pos=sigma, robust=False,
                                               max_iterations=args.cap))  # fmt: skip
        dt = time.process_time() - t
        h = [it.cost for it in cal.history]
        at = [h[min(k, len(h) - 1)] for k in (25, 50)]
        ref = (0, math.nan, math.nan) if args.no_reference else reference(c, train)
        print(f"| {f} | {cal.iterations} ({cal.extra['stopped']}) | {at[0]:.3f} / {at[1]:.3f} / "
              f"{h[-1]:.6f} | {dt:.1f} | {ref[0]} | {ref[1]:.6f} | {ref[2]:.0f} |",
              flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Can a local method reach the wrist pattern's unregularised optimum in 25 iterations?
(issue 31, docs/real-campaigns.md "Continuation, warm starts and accelerations"): per fold of
a narrow pattern campaign (tests/narrow.py, `pattern=True`; no rejection), the plain fit's
optimum (3,000 iterations), then

- `continuation`: the fit with the prior, refitted warm (calib.fit.warm_start) with the
  prior's sizes times each factor of a schedule, then without it; each stage at most
  --stage-cap iterations; total iterations, cost against the optimum's, held-out mean;
- `directions`: at the plain fit's 25th iterate, the best point of a line search along the
  last step, the last five, the negative-curvature eigenvector of the exact Hessian (central
  differences of the analytic gradient) and the Newton step in its positive part, each as a
  fraction of the gap to the optimum; the straight chord from there to the optimum;
- `sight` (--sight): the fewest straight segments along the converged path whose every
  point stays within the cost of the segment's start.

    python scripts/narrow_continuation.py --seed 0 [--sight]

A minute for the campaign's simulation, then 10-60 s per fold.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import calib.fit.gauss_newton as gn
from calib.fit.crossvalidation import assign_folds
from calib.fit.identify import FitOptions
from calib.fit.models import make_model
from calib.fit.target_files import rows_from_dataset
from calib.fit.targets import _identifiable, _start, fit_rows
from calib.fit.warm_start import start_of
from calib.robot.description import load_robot
from tests import narrow

SIGMA = narrow.NOISE_MM * 1e-3
SCHEDULES = ((), (1.0,), (1.0, 10.0, 100.0), (1.0, 10.0, 100.0, 1000.0))


def fit(robot, rows, cap: int, prior: bool, start=None):
    options = FitOptions(sigma_pos=SIGMA, robust=False, max_iterations=cap, prior=prior,
                         start=start)  # fmt: skip
    return fit_rows(make_model("serial", robot), rows, options)


def continuation(robot, rows, factors, stage_cap: int, final_cap: int):
    """The prior at its sizes times each factor, warm from the stage before, then none:
    (iterations per stage, the last fit)."""
    length, angle = robot.prior_sizes
    cal, its = None, []
    for k in factors:
        scaled = replace(robot, prior_sizes=(length * k, angle * k))
        cal = fit(scaled, rows, stage_cap, True, None if cal is None else start_of(cal))
        its.append(cal.iterations)
    cal = fit(robot, rows, final_cap, False, None if cal is None else start_of(cal))
    return [*its, cal.iterations], cal


def held_mm(cal, data, te) -> float:
    p = cal.predict_targets(data.q[te], ["smr1"] * int(te.sum()))[:, :3, 3]
    return float(np.linalg.norm(p - data.positions[te], axis=1).mean() * 1e3)


class ValleyPath:
    """The plain fit's problem (registered, unidentifiable parameters dropped as fit_rows
    does) and its accepted iterates."""

    def __init__(self, model, rows, cap: int) -> None:
        pb = _start(model, rows, None, None, None)
        x0 = pb.start()
        st = pb.evaluate(x0, True)
        self.pb, x0, st, _ = _identifiable(pb, x0, st, True)
        self.points = [x0]
        original = gn._damped_step

        def recorded(problem, x, system, *args):
            trial, mu = original(problem, x, system, *args)
            if trial is not None:
                self.points.append(x + trial.step / system.norms)
            return trial, mu

        gn._damped_step = recorded
        try:
            self.solution = gn.iterate(self.pb, x0, st, self.pb.normals(st[2]), cap, 1e-10)
        finally:
            gn._damped_step = original
        self.norms = self.pb.normals(st[2]).norms

    def cost(self, x: np.ndarray) -> float:
        return 0.5 * float(np.sum(self.pb.evaluate(x, False)[1] ** 2))

    def gradient(self, z: np.ndarray) -> np.ndarray:
        """The cost's gradient in the column-scaled coordinates z = x * norms."""
        _, rw, J = self.pb.evaluate(z / self.norms, True)
        Jw = (J * self.pb.weights[:, :, None]).reshape(-1, J.shape[-1])
        return -(Jw.T @ rw.reshape(-1)) / self.norms

    def hessian(self, x: np.ndarray, h: float = 0.1) -> np.ndarray:
        z, n = x * self.norms, len(x)
        H = np.array([(self.gradient(z + h * e) - self.gradient(z - h * e)) / (2 * h)
                      for e in np.eye(n)])  # fmt: skip
        return 0.5 * (H + H.T)


def directions(path: ValleyPath, k: int = 25) -> list[str]:
    """Line searches from the k-th iterate: each direction's best gain, fraction of the gap."""
    P, end = path.points, path.solution
    x = P[k]
    c, gap = path.cost(x), path.cost(x) - end.cost
    ts = np.concatenate([-np.logspace(-3, 7, 41), np.logspace(-3, 7, 81)])

    def gain(d: np.ndarray) -> float:
        return (c - min(path.cost(x + t * d) for t in ts)) / gap

    lam, V = np.linalg.eigh(path.hessian(x))
    g = path.gradient(x * path.norms)
    pos = lam > 0
    newton = -(V[:, pos] @ ((V[:, pos].T @ g) / lam[pos])) / path.norms
    chord = max(path.cost(x + t * (end.x - x)) for t in np.linspace(0, 1, 41))
    return [
        f"{gain(P[k] - P[k - 1]):.1%}",
        f"{gain(P[k] - P[k - 5]):.1%}",
        f"{gain(V[:, 0] / path.norms):.1%} ({lam[0]:.2g})",
        f"{gain(newton):.1%}",
        f"{chord:.3g}",
    ]


def sight(path: ValleyPath) -> tuple[int, int]:
    """The fewest straight segments between points of the path, every point of each (19
    inner samples) within its start's cost (greedy: the farthest such point, looking 20
    beyond the last that passed); and the longest, in steps."""
    P, i, segments, longest = path.points, 0, 0, 0
    ts = np.linspace(0, 1, 21)[1:-1]
    while i < len(P) - 1:
        best, j, fails = i + 1, i + 1, 0
        while j < len(P) and fails < 20:
            top = path.cost(P[i])
            if all(path.cost(P[i] + t * (P[j] - P[i])) <= top for t in ts):
                best, fails = j, 0
            else:
                fails += 1
            j += 1
        segments, longest, i = segments + 1, max(longest, best - i), best
    return segments, longest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stage-cap", type=int, default=25)
    ap.add_argument("--sight", action="store_true", help="also the line of sight along the path")
    args = ap.parse_args(argv)
    robot = load_robot(narrow.ROBOT)
    with tempfile.TemporaryDirectory() as tmp:
        print(f"simulating the pattern campaign of seed {args.seed} ...", flush=True)
        data = narrow.campaign(args.seed, Path(tmp), pattern=True).data
    folds = assign_folds(data, narrow.FOLDS, 0)
    print("| fold | optimum: iterations, cost, held out mm | schedule | iterations | "
          "relative cost | held out mm |\n|---:|---|---|---|---:|---:|")  # fmt: skip
    lines = []
    for f in range(narrow.FOLDS):
        tr, te = folds != f, folds == f
        rows = rows_from_dataset(data.subset(tr), SIGMA, 1.0)
        best = fit(robot, rows, 3000, False)
        c0 = best.history[-1].cost
        head = f"| {f} | {best.iterations}, {c0:.6f}, {held_mm(best, data, te):.5f} |"
        for factors in SCHEDULES:
            its, cal = continuation(robot, rows, factors, args.stage_cap, args.stage_cap)
            rel = (cal.history[-1].cost - c0) / c0
            label = ", ".join(f"{k:g}" for k in factors) or "none"
            print(f"{head} {label} | {sum(its)} {its} | {rel:.2e} | "
                  f"{held_mm(cal, data, te):.5f} |", flush=True)  # fmt: skip
            head = "| | |"
        path = ValleyPath(make_model("serial", robot), rows, 3000)
        cells = directions(path)
        if args.sight:
            cells += [f"{sight(path)}"]
        lines.append(f"| {f} | " + " | ".join(cells) + " |")
    print("\nAt the plain fit's 25th iterate, the best gain of a line search (fraction of the gap "
          "to the optimum) along:\n\n| fold | last step | last 5 steps | most negative curvature "
          "(eigenvalue, scaled) | Newton, positive part | max cost on the chord to the optimum |"
          + (" segments in sight, longest |" if args.sight else "")
          + "\n|---:|---:|---:|---:|---:|---:|" + ("---|" if args.sight else ""))  # fmt: skip
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

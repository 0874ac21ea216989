"""Benchmark: the chunked passes of a 100,000-pose fit by a pass's evaluator
(`Model.pass_evaluator`: what no pose changes made once per pass, issue 29, branch perpass)
against the same passes with every chunk through its own `Model.evaluate` (what the passes did
before), interleaved in one process on the compiled kernels with one BLAS thread, at the fit's
first linearization point.

    python benchmarks/bench_pass_evaluator.py [--rounds 11] [--out FILE.json]

Each round runs a linearization, a residual pass and a gradient (J^T u) pass each way, in
alternating order; reported: the least and the median CPU us per pose of each, their
difference, and a fit's passes (2 linearizations, 4 pose passes counted as residual ones, 3
gradients) from the medians. The two ways give the same numbers (checked here, bit for bit).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from campaigns import first_linearization, machine, warm_up, write_result  # benchmarks/campaigns.py
from threadpoolctl import threadpool_limits

from calib.fit.models import Model
from calib.robot import chain_batch

PASSES_IN_A_FIT = {"linearize": 2, "residual": 4, "gradient": 3}


def by_calls(self, x, *, base_T=None, tool_T=None, jacobian=False):
    """A stand-in for a pass's evaluator that calls `Model.evaluate` for every chunk."""
    return lambda q, terms=None, **kw: self.evaluate(
        q, x, base_T=base_T, tool_T=tool_T, jacobian=jacobian, terms=terms, **kw
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=11)
    ap.add_argument("--out", default="benchmarks/results/bench_pass_evaluator.json")
    args = ap.parse_args()
    start = machine()
    chain_batch.use_kernels()
    ways = {"Model.evaluate per chunk": by_calls, "a pass's evaluator": Model.pass_evaluator}
    spent: dict[tuple[str, str], list[float]] = {}
    results: dict[str, list] = {}
    with threadpool_limits(limits=1, user_api="blas"):
        warm_up()
        chunks, model, x = first_linearization()
        n = chunks.q.shape[0]
        _, lin = chunks.linearize(model, x)
        _, rw = chunks.residual(model, x * 1.01)
        passes = {
            "linearize": lambda: chunks.linearize(model, x)[1].N,
            "residual": lambda: chunks.residual(model, x)[0],
            "gradient": lambda: chunks.gradient(lin, rw),
        }
        try:
            for r in range(args.rounds):
                for way in list(ways) if r % 2 == 0 else list(ways)[::-1]:
                    Model.pass_evaluator = ways[way]  # type: ignore[method-assign]
                    for name, f in passes.items():
                        t0 = time.thread_time()
                        got = f()
                        us = (time.thread_time() - t0) / n * 1e6
                        spent.setdefault((way, name), []).append(us)
                        results.setdefault(name + way, got)
        finally:
            Model.pass_evaluator = ways["a pass's evaluator"]  # type: ignore[method-assign]
    a, b = ways
    same = all(np.array_equal(results[name + a], results[name + b]) for name in passes)
    table = {
        f"{name}, {way}": {"min": min(v), "median": statistics.median(v)}
        for (way, name), v in spent.items()
    }
    fit = {
        way: sum(statistics.median(spent[(way, k)]) * c for k, c in PASSES_IN_A_FIT.items())
        for way in ways
    }
    out = write_result(
        args.out,
        "bench_pass_evaluator",
        start,
        {
            "rounds": args.rounds,
            "us_per_pose": table,
            "a_fits_passes_us_per_pose": fit,
            "bit_for_bit": same,
        },
    )
    print(f"| pass (least / median of {args.rounds}, CPU us per pose) | {a} | {b} | difference |")
    print("|---|---:|---:|---:|")
    for name in passes:
        va, vb = table[f"{name}, {a}"], table[f"{name}, {b}"]
        print(f"| {name} | {va['min']:.3f} / {va['median']:.3f} | {vb['min']:.3f} / "
              f"{vb['median']:.3f} | {vb['median'] - va['median']:+.3f} |")  # fmt: skip
    print(f"| a fit's passes, from the medians | {fit[a]:.3f} | {fit[b]:.3f} | "
          f"{fit[b] - fit[a]:+.3f} |")  # fmt: skip
    print(f"bit for bit: {same}")
    print(f"(load {start['load_average'][0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
          f"end, {start['date']}; wrote {out})")  # fmt: skip


if __name__ == "__main__":
    main()

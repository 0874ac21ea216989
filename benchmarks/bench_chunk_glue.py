"""Benchmark: the chunked passes' glue (issue 29, branch chunkglue): what a call of
`Model.evaluate` on one chunk costs beside its compiled kernel, and what each chunked pass of a
100,000-pose fit costs per pose when run again in the same process (warm, at the fit's own
points), on the compiled kernels with one BLAS thread.

    python benchmarks/bench_chunk_glue.py [--rounds 11] [--out FILE.json]

- per call (CHUNK_POSES poses, with the chunk's joint terms; the least of 5 runs of 100
  calls): the whole call and its glue (the call less the kernel's own time), poses alone, the
  weighted Jacobian into memory, J^T u; each by `Model.evaluate` and (since branch perpass)
  by one pass's evaluator (`Model.pass_evaluator`, made once per 100 calls);
- per pass (`ChunkedNormals.linearize`, `residual`, `gradient` of the fit's first
  linearization, `rounds` runs each, interleaved): the least and the median, us per pose; and
  the joint terms of one chunk (`joint_terms`, once per chunk and fit).

To compare two checkouts, run each (`PYTHONPATH` naming the other's tree first), one after the
other, several times.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from campaigns import (  # benchmarks/campaigns.py
    campaign,
    first_linearization,
    machine,
    warm_up,
    write_result,
)
from threadpoolctl import threadpool_limits

from calib.fit.normal_equations import CHUNK_POSES
from calib.robot import chain_batch, kernels_pose
from calib.robot.kinematics import joint_terms


def per_call() -> dict[str, dict[str, float]]:
    """us per call of one chunk's evaluation, whole and less the kernel's time."""
    model, q, _, _ = campaign(CHUNK_POSES, seed=1)
    spent = [0.0]
    kernel = kernels_pose.evaluate

    def timed(*args):
        t = time.process_time()
        status = kernel(*args)
        spent[0] += time.process_time() - t
        return status

    x = np.full(len(model.parameters), 1e-6)
    terms = joint_terms(model.structure, q)
    eye = np.eye(4)
    work = np.empty((len(x), 6, CHUNK_POSES))
    w, u = np.ones((6, CHUNK_POSES)), np.ones((6, CHUNK_POSES))
    modes = {
        "poses": {},
        "weighted Jacobian": {"jacobian": True, "out": work, "row_weights": w},
        "J^T u": {"jacobian": True, "times": u},
    }

    def by_calls(kw: dict) -> None:  # 100 calls of Model.evaluate
        for _ in range(100):
            model.evaluate(q, x, base_T=eye, tool_T=eye, terms=terms, **kw)

    def by_pass(kw: dict) -> None:  # 100 calls of one pass's evaluator (since branch perpass)
        kw = dict(kw)
        ev = model.pass_evaluator(x, base_T=eye, tool_T=eye, jacobian=kw.pop("jacobian", False))
        for _ in range(100):
            ev(q, terms, **kw)

    ways = [("", by_calls)]
    if hasattr(model, "pass_evaluator"):
        ways.append((", a pass's evaluator", by_pass))
    out = {}
    kernels_pose.evaluate = timed
    try:
        for label, kw in modes.items():
            for suffix, calls in ways:
                whole = glue = float("inf")
                for _ in range(5):
                    spent[0] = 0.0
                    t = time.process_time()
                    calls(kw)
                    total = (time.process_time() - t) / 100
                    whole, glue = min(whole, total), min(glue, total - spent[0] / 100)
                out[label + suffix] = {"call_us": whole * 1e6, "glue_us": glue * 1e6}
    finally:
        kernels_pose.evaluate = kernel
    best = float("inf")
    for _ in range(15):
        t = time.process_time()
        joint_terms(model.structure, q)
        best = min(best, time.process_time() - t)
    out["joint_terms"] = {"call_us": best * 1e6}
    return out


def per_pass(rounds: int) -> dict[str, dict[str, float]]:
    """us per pose of each chunked pass at a 100,000-pose fit's first linearization point."""
    chunks, model, x = first_linearization(100_000)
    n = chunks.q.shape[0]
    _, lin = chunks.linearize(model, x)
    _, rw = chunks.residual(model, x * 1.01)
    passes = {
        "linearize": lambda: chunks.linearize(model, x),
        "residual": lambda: chunks.residual(model, x),
        "gradient": lambda: chunks.gradient(lin, rw),
    }
    spent: dict[str, list[float]] = {k: [] for k in passes}
    for _ in range(rounds):
        for name, f in passes.items():
            t = time.process_time()
            f()
            spent[name].append((time.process_time() - t) / n * 1e6)
    return {k: {"min": min(v), "median": statistics.median(v)} for k, v in spent.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=11)
    ap.add_argument("--out", default="benchmarks/results/bench_chunk_glue.json")
    args = ap.parse_args()
    start = machine()
    chain_batch.use_kernels()
    with threadpool_limits(limits=1, user_api="blas"):
        warm_up()
        calls = per_call()
        passes = per_pass(args.rounds)
    out = write_result(
        args.out,
        "bench_chunk_glue",
        start,
        {
            "per_call_us": calls,
            "per_pass_us_per_pose": passes,
        },
    )
    print(f"| one chunk ({CHUNK_POSES} poses) | call us | glue us (less the kernel) |")
    print("|---|---:|---:|")
    for k, v in calls.items():
        print(f"| {k} | {v['call_us']:.0f} | {v.get('glue_us', float('nan')):.0f} |")
    print()
    print(f"| pass at 100,000 poses ({args.rounds} runs) | least us/pose | median |")
    print("|---|---:|---:|")
    for k, v in passes.items():
        print(f"| {k} | {v['min']:.3f} | {v['median']:.3f} |")
    print(f"(load {start['load_average'][0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
          f"end, {start['date']}; wrote {out})")  # fmt: skip


if __name__ == "__main__":
    main()

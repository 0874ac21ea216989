"""Benchmark: where a chunked fit's CPU time goes at 100,000 poses, stage by stage, against
the arithmetic limit (issue 29's "at most 5x the arithmetic limit per pose").

    python benchmarks/bench_scale_stages.py [--poses 100000] [--out FILE.json]

Two measurements in one run, on the compiled kernels with one BLAS thread:

- the fit itself, its CPU time (this thread's) split by pass of `calib.fit.normal_equations`
  (the registration's poses, the linearizations, the gradients of other residuals, the
  residual passes) and the kernel's part of it (system time: first touches of fresh memory);
- one chunk's stages (CHUNK_POSES poses, the least of many repeats): an evaluation of the
  poses alone, one with the weighted Jacobian written into the fit's memory (a
  linearization's), the residuals, the normal matrix's product, the gradient's product, and
  (since branch tgrad) the evaluation of J^T u without the Jacobian (a gradient's), each per
  pose;

then the floor those stages set on the fit as it is (its passes times the stages' costs: the
linearizations, the pose passes, and the gradients of residuals from elsewhere: each chunk's
J^T u, or in code before branch tgrad the kept Jacobians' products for the first chunks and
Jacobians evaluated anew for the others) beside 5x the limit. The limit is FLOP_PER_POSE at
the one-thread BLAS speed measured here (benchmarks/campaigns.py), as bench_fit and
bench_scale measure it.
"""

from __future__ import annotations

import argparse
import inspect
import os
import resource
import time

import numpy as np
from campaigns import (  # benchmarks/campaigns.py
    campaign,
    limit_us,
    machine,
    warm_up,
    write_result,
)
from threadpoolctl import threadpool_limits

from calib.fit import identify as identify_module
from calib.fit import normal_equations
from calib.fit.identify import identify
from calib.fit.normal_equations import CHUNK_POSES, ChunkedNormals
from calib.fit.rigid import fit_residuals
from calib.robot import chain_batch
from calib.robot.kinematics import joint_terms

chain_batch.use_kernels()
PASSES = ("linearize", "gradient", "residual")


def fit_by_pass(n: int) -> dict:
    """One fit of n poses: CPU per pose by pass (calls, us per pose), user and system time."""
    spent: dict[str, list[float]] = {}

    def timed(owner: object, name: str) -> None:
        f = getattr(owner, name)

        def g(*a, **k):
            t = time.thread_time()
            out = f(*a, **k)
            d = spent.setdefault(name, [0, 0.0])
            d[0] += 1
            d[1] += time.thread_time() - t
            return out

        setattr(owner, name, g)

    anew = [0]
    gradient = ChunkedNormals.gradient

    def counted(self, lin, rw):
        anew[0] += rw is not lin.rw  # (lin.rw's gradient is lin.b: no pass)
        return gradient(self, lin, rw)

    ChunkedNormals.gradient = counted  # type: ignore[method-assign]
    for name in PASSES:
        timed(ChunkedNormals, name)
    # the registration's pass: its (N, 4, 4) poses (`chunked_poses`, before branch regsum) or
    # their sums (`chunked_registration`); `_frames` the registration on them (on the poses:
    # `register`'s whole-array passes; on the sums an O(1) solve), `_set_up` all of the
    # set-up with the first linearization (each inclusive of the passes inside it)
    for name in ("chunked_poses", "chunked_registration", "_frames", "_set_up"):
        if hasattr(identify_module, name):
            timed(identify_module, name)
    warm_up()
    model, q, P, R = campaign(n, seed=1)
    spent.clear()
    anew[0] = 0
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.thread_time()
    cal = identify(model, q, P, R, robust=False)
    total = time.thread_time() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    return {
        "poses": n,
        "iterations": cal.iterations,
        "cpu_us_per_pose": total / n * 1e6,
        "user_us_per_pose": (r1.ru_utime - r0.ru_utime) / n * 1e6,
        "system_us_per_pose": (r1.ru_stime - r0.ru_stime) / n * 1e6,
        "page_faults": r1.ru_minflt - r0.ru_minflt,
        "passes": {k: {"calls": v[0], "us_per_pose": v[1] / n * 1e6} for k, v in spent.items()},
        "gradient_passes": anew[0],
    }


def chunk_stages(repeats: int = 15, inner: int = 10) -> dict[str, float]:
    """One chunk's stages, us of CPU per pose, the least of `repeats` runs of `inner` calls."""
    n = CHUNK_POSES
    model, q, P, R = campaign(n, seed=1)
    x = np.full(len(model.parameters), 1e-5)
    terms = joint_terms(model.structure, q)
    row_w = np.ones((n, 6))
    p = len(model.parameters)
    w = np.ascontiguousarray(row_w.T)
    buf = np.empty((p, 6, n))
    ev = model.evaluate(q, x, jacobian=True, terms=terms)
    Jwt = model.evaluate(q, x, jacobian=True, terms=terms, out=buf, row_weights=w).jacobian
    Jwt = Jwt.transpose(2, 1, 0).reshape(p, -1)
    u = np.ones(6 * n)
    uu = np.ones((6, n))
    has_times = "times" in inspect.signature(model.evaluate).parameters  # (since branch tgrad)

    def cpu(f) -> float:
        f()
        best = float("inf")
        for _ in range(repeats):
            t0 = time.thread_time()
            for _ in range(inner):
                f()
            best = min(best, (time.thread_time() - t0) / inner)
        return best / n * 1e6

    stages = {
        "evaluation, poses": cpu(lambda: model.evaluate(q, x, terms=terms)),
        "evaluation, with the Jacobian": cpu(
            lambda: model.evaluate(q, x, jacobian=True, terms=terms)
        ),
        "evaluation, weighted Jacobian into memory": cpu(
            lambda: model.evaluate(q, x, jacobian=True, terms=terms, out=buf, row_weights=w)
        ),
        "residuals": cpu(lambda: fit_residuals(ev.poses, P, R)),
        "normal matrix (BLAS)": cpu(lambda: Jwt @ Jwt.T),
        "gradient product (BLAS)": cpu(lambda: Jwt @ u),
    }
    if has_times:  # a gradient's pass: every chunk's J^T u, no Jacobian written
        stages["evaluation, J^T u (no Jacobian)"] = cpu(
            lambda: model.evaluate(q, x, jacobian=True, terms=terms, times=uu)
        )
    return stages


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=100_000)
    ap.add_argument("--out", default="benchmarks/results/bench_scale_stages.json")
    args = ap.parse_args()
    start = machine()
    with threadpool_limits(limits=1, user_api="blas"):
        limit = limit_us()
        fit = fit_by_pass(args.poses)
        stages = chunk_stages()
    p = fit["passes"]
    lin, grad = p["linearize"]["calls"], fit["gradient_passes"]
    registration = p.get("chunked_poses", p.get("chunked_registration", {"calls": 0}))
    res = p["residual"]["calls"] + registration["calls"]
    chunks = -(-args.poses // CHUNK_POSES)
    n_par = len(campaign(1)[0].parameters)
    kept = min(chunks, getattr(normal_equations, "KEEP_BYTES", 0) // (6 * CHUNK_POSES * n_par * 8))
    per_lin = (
        stages["evaluation, weighted Jacobian into memory"] + stages["residuals"]
        + stages["normal matrix (BLAS)"] + stages["gradient product (BLAS)"]
    )  # fmt: skip
    per_grad = (  # the product for every chunk, the Jacobian evaluated anew for those not kept
        stages["gradient product (BLAS)"]
        + (chunks - kept) / chunks * stages["evaluation, weighted Jacobian into memory"]
    )  # fmt: skip
    if "evaluation, J^T u (no Jacobian)" in stages:  # every chunk's J^T u in one pass
        per_grad = stages["evaluation, J^T u (no Jacobian)"]
    floor = lin * per_lin + res * (stages["evaluation, poses"] + stages["residuals"])
    floor += grad * per_grad
    out = write_result(
        args.out,
        "bench_scale_stages",
        start,
        {
            "keep_bytes": getattr(normal_equations, "KEEP_BYTES", None),  # (None: before it)
            "arithmetic_limit_us_per_pose": limit,
            "fit": fit,
            "chunk_stages_us_per_pose": stages,
            "floor_of_the_passes_us_per_pose": floor,
            "gradient_passes": grad,
            "kept_chunks": [kept, chunks],
        },
    )
    n = args.poses
    print(f"fit of {n:,} poses, {fit['iterations']} iterations: CPU {fit['cpu_us_per_pose']:.2f} "
          f"us/pose = {fit['cpu_us_per_pose'] / limit:.1f}x the limit of {limit:.2f} us "
          f"(user {fit['user_us_per_pose']:.2f}, system {fit['system_us_per_pose']:.2f}; "
          f"{fit['page_faults']} page faults)")  # fmt: skip
    print("| pass | calls | CPU us per pose |")
    print("|---|---:|---:|")
    for k, v in p.items():
        print(f"| {k} | {v['calls']} | {v['us_per_pose']:.2f} |")
    print()
    print(f"| one chunk's stage ({CHUNK_POSES} poses) | CPU us per pose |")
    print("|---|---:|")
    for k, v in stages.items():
        print(f"| {k} | {v:.3f} |")
    print()
    print(f"floor of the fit's passes ({lin} linearizations, {res} pose passes, {grad} "
          f"gradients, {kept} of {chunks} chunks kept) from the stages: {floor:.2f} us/pose = "
          f"{floor / limit:.1f}x the limit; 5x is {5 * limit:.2f} us")  # fmt: skip
    print(f"(load {start['load_average'][0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
          f"end, {start['date']}; wrote {out})")  # fmt: skip


if __name__ == "__main__":
    main()

"""Whether a change to the fit's code keeps its results bit for bit: the chunked fit of
`campaign(n, seed=1)` (benchmarks/campaigns.py) on the compiled kernels, its parameters,
covariance, residuals, base and tool frames, iterations and every history row, saved to a
file by one checkout and compared, array by array and bit by bit, by another.

    python benchmarks/fit_bits.py --save FILE.npz [--sizes 20000,100000]    (on main)
    python benchmarks/fit_bits.py --against FILE.npz                        (on the branch)

(A checkout's own code runs where `PYTHONPATH` names it first.) Exit status 1 when anything
differs.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
from campaigns import campaign, warm_up  # benchmarks/campaigns.py
from threadpoolctl import threadpool_limits

from calib.fit.identify import identify
from calib.robot import chain_batch


def outputs(n: int) -> dict[str, np.ndarray]:
    """The fit's outputs at n poses, by name (prefixed with n)."""
    cal = identify(*campaign(n, seed=1), robust=False)
    history = np.array([dataclasses.astuple(it) for it in cal.history], dtype=float)
    got = {
        "x": cal.x, "cov": cal.cov, "residuals": cal.residuals, "base_T": cal.base_T,
        "tool_T": cal.tool_T, "iterations": np.array(cal.iterations), "history": history,
    }  # fmt: skip
    return {f"{n}_{k}": np.asarray(v) for k, v in got.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    which = ap.add_mutually_exclusive_group(required=True)
    which.add_argument("--save", help="write the outputs to this .npz file")
    which.add_argument("--against", help="compare the outputs with this .npz file")
    ap.add_argument("--sizes", default="20000,100000")
    args = ap.parse_args()
    chain_batch.use_kernels()
    with threadpool_limits(limits=1, user_api="blas"):
        warm_up()
        got: dict[str, np.ndarray] = {}
        for n in (int(s) for s in args.sizes.split(",")):
            got |= outputs(n)
    if args.save:
        np.savez(args.save, **got)
        print(f"wrote {len(got)} arrays to {args.save}")
        return
    saved = np.load(args.against)
    differ = 0
    for name in sorted(set(saved.files) | set(got)):
        a, b = saved.get(name), got.get(name)
        same = a is not None and b is not None and a.shape == b.shape
        same = same and a.tobytes() == b.tobytes()
        differ += not same
        print(f"{name:20s} {'bit for bit' if same else 'DIFFERS'}")
    print("all bit for bit" if not differ else f"{differ} arrays differ")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()

"""The synthetic campaign the fit benchmarks share (`bench_fit.py`, `bench_scale.py`): n noisy
poses of the Smart H4 under `parallelogram+compliance` with +-1 mm / mrad errors, a tracker
3 m away turned any way, 0.05 mm / 0.01 deg noise.

Made in pieces of 10,000 poses, so that making a million poses does not need more memory than
fitting them; up to 10,000 poses the draws are those of one piece (noise of the positions,
then of the rotations), so the 90-pose fit of `bench_fit.py` is the one it always timed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from calib.fit.models import Model, make_model
from calib.robot.description import load_robot
from calib.robot.kinematics import evaluate
from calib.robot.sampling import random_configurations
from calib.robot.transforms import matrix_from_rotvec, transform_from_rt

SIGMA_POS, SIGMA_ROT = 0.05e-3, math.radians(0.01)
PIECE = 10_000  # poses made at a time
# The arithmetic of a fit of this campaign per pose (issue 29: ~4.5 Mflop for the 90-pose
# fit, its Jacobians and normal equations), against which the time per pose is judged
FLOP_PER_POSE = 4.5e6 / 90


def blas_rate(rows: int = 12_288, columns: int = 37, repeats: int = 20) -> float:
    """The machine's one-thread BLAS speed [flop/s] on the fit's own product, a normal matrix
    J^T J of a chunk's Jacobian (rows x columns), the best of `repeats`."""
    import time

    from threadpoolctl import threadpool_limits

    J = np.random.default_rng(0).normal(size=(columns, rows))
    best = math.inf
    with threadpool_limits(limits=1, user_api="blas"):
        for _ in range(repeats):
            t0 = time.perf_counter()
            J @ J.T
            best = min(best, time.perf_counter() - t0)
    return 2.0 * rows * columns * columns / best


def limit_us() -> float:
    """The arithmetic limit now [us per pose]: FLOP_PER_POSE at the one-thread BLAS speed
    (`blas_rate`), which moves within minutes on this machine (benchmarks/bench_scale.py)."""
    return FLOP_PER_POSE / blas_rate() * 1e6


def machine() -> dict:
    """Platform, CPU count, load average (1, 5, 15 min) and the date, for every result."""
    import datetime as dt
    import os
    import platform

    return {
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def write_result(path: str, benchmark: str, start: dict, fields: dict) -> Path:
    """A benchmark's result as JSON at `path` (its folder made): its name, the date, the machine
    at its start (`machine()`) with the load at its end, then `fields`; the path written."""
    import datetime as dt
    import json
    import os

    result = {
        "benchmark": benchmark,
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": {**start, "load_average_end": os.getloadavg()},
        **fields,
    }
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    return out


def campaign(n: int, seed: int = 0) -> tuple[Model, np.ndarray, np.ndarray, np.ndarray]:
    """The model, joints q (n, 6) [rad], measured positions (n, 3) [m] and rotations
    (n, 3, 3) of n poses."""
    robot = load_robot()
    model = make_model("parallelogram+compliance", robot)
    rng = np.random.default_rng(seed)
    s = model.structure
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in s.candidates}
    base_T = transform_from_rt(matrix_from_rotvec([0.1, -0.2, 2.0]), [3.0, 1.5, -0.4])
    tool_T = transform_from_rt(matrix_from_rotvec([0.0, 0.3, 0.0]), [0.1, 0.0, 0.15])
    q = random_configurations(robot, n, rng)
    P = np.empty((n, 3))
    R = np.empty((n, 3, 3))
    for start in range(0, n, PIECE):
        sl = slice(start, start + PIECE)
        true = evaluate(s, q[sl], errors, base_T=base_T, tool_T=tool_T).poses
        k = true.shape[0]
        P[sl] = true[:, :3, 3] + rng.normal(scale=SIGMA_POS, size=(k, 3))
        R[sl] = matrix_from_rotvec(rng.normal(scale=SIGMA_ROT, size=(k, 3))) @ true[:, :3, :3]
    return model, q, P, R


def warm_up() -> None:
    """A small fit by chunks (with no Jacobian kept, in code that keeps them), then a small
    whole one: every kernel a large fit calls is loaded (from numba's cache) before a timed
    fit (a kernel's first call in a process loads it: 5 to 10 ms; a fit by chunks calls some
    that a whole one does not)."""
    from calib.fit import normal_equations
    from calib.fit.identify import identify

    keep = getattr(normal_equations, "KEEP_BYTES", None)  # (none since branch tgrad)
    if keep is not None:
        normal_equations.KEEP_BYTES = 0  # type: ignore[attr-defined]
    try:
        identify(*campaign(200, seed=9), chunk=64, robust=False)
    finally:
        if keep is not None:
            normal_equations.KEEP_BYTES = keep  # type: ignore[attr-defined]
    identify(*campaign(200, seed=9), robust=False)


def first_linearization(n: int = 100_000, seed: int = 1) -> tuple:
    """The chunks (`ChunkedNormals`), model and x of the first linearization of a fit of n
    poses of this campaign: where `bench_chunk_glue` and `bench_pass_evaluator` time a fit's
    passes one by one."""
    from calib.fit import normal_equations
    from calib.fit.identify import identify

    kept = {}
    linearize = normal_equations.ChunkedNormals.linearize

    def keep(self, model, x):
        kept.setdefault("at", (self, model, np.array(x)))
        return linearize(self, model, x)

    normal_equations.ChunkedNormals.linearize = keep  # type: ignore[method-assign]
    try:
        identify(*campaign(n, seed=seed), robust=False)
    finally:
        normal_equations.ChunkedNormals.linearize = linearize  # type: ignore[method-assign]
    return kept["at"]

"""The compiled helpers of the fit's hot path (numba, issue 29) that the one-pass evaluation
(`calib.robot.kernels_pose`) and the fit's residuals call: a link's constant part
(`_link_matrix`), the base frame and its screws (`base_frame`) and the pose residuals
(`pose_residuals`).

Each computes what the numpy code beside it computes, formula for formula; tests/test_kernels.py
holds them to separately written numpy (the residuals to
`calib.robot.transforms.rotvec_from_matrix`, the base frame to
`calib.robot.kinematics._base_transform`), tests/test_fused.py and tests/test_fast_path.py the
whole evaluation and three fits to the numpy path and to the outputs saved before (1e-12
relative).

The component-major kernels that were here (the chain's frames, the planar four-bar, the
screws and their combination, one pass over the chunk each) are retired (issue 29, branch
kernelsplit): the one pass does their work for a chain with a planar loop or none, and what
it does not do (a spatial loop, `Evaluation.frames`) runs on the numpy code
(`calib.robot.chain_batch`, `calib.robot.jacobian`), which a fit of a spatial loop spends
little of its time in (its closure's Newton solve and derivatives are numpy either way). They
cost the suite and every fresh install about 8 s of compilation.

numba is imported only by this module and `calib.robot.kernels_pose`, and those only where
`calib.robot.chain_batch.use_kernels` has run (a process that fits many times, or a fit of
50,000 poses or more): `h4 --help`, the parsers and a command on a small file never load it,
and run the numpy code instead (`calib.robot.chain_batch.compiled`). The kernels are compiled
once per machine and cached (`cache=True`, in `__pycache__` beside this file, or numba's user
cache where that is read-only); benchmarks/bench_fit.py reports the compile and the cached
load.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _link_matrix(d, a, alpha, beta, CT):
    """The link's constant part CT (4, 4): frame i + 1's columns = CT @ [x', y', z, o] of the
    turned frame; column j < 3 combines x', y', z by column j of Rx(alpha) Ry(beta), the origin
    is o + a x' + d z."""
    # Rx(alpha) Ry(beta) = [[cb, 0, sb], [sa sb, ca, -sa cb], [-ca sb, sa, ca cb]], transposed
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    CT[:] = 0.0
    CT[0, 0], CT[0, 1], CT[0, 2] = cb, sa * sb, -ca * sb
    CT[1, 1], CT[1, 2] = ca, sa
    CT[2, 0], CT[2, 1], CT[2, 2] = sb, -sa * cb, ca * cb
    CT[3, 0], CT[3, 2], CT[3, 3] = a, d, 1.0


@njit(cache=True)
def pose_residuals(poses: np.ndarray, positions: np.ndarray, rotations: np.ndarray,
                   out: np.ndarray) -> int:  # fmt: skip
    """`calib.fit.rigid.pose_residuals` into out (N, 6): [rotation vector of R_meas R_pred^T;
    measured minus predicted position] (`calib.robot.transforms.rotvec_from_matrix`'s
    formula); the number of poses whose rotation is beyond 3 rad, which the caller takes
    through the quaternion as rotvec_from_matrix does (their rows here are not that)."""
    n = poses.shape[0]
    far = 0
    for k in range(n):
        d00, d11, d22 = (
            _dot(rotations, poses, k, 0, 0),
            _dot(rotations, poses, k, 1, 1),
            _dot(rotations, poses, k, 2, 2),
        )
        w0 = _dot(rotations, poses, k, 2, 1) - _dot(rotations, poses, k, 1, 2)
        w1 = _dot(rotations, poses, k, 0, 2) - _dot(rotations, poses, k, 2, 0)
        w2 = _dot(rotations, poses, k, 1, 0) - _dot(rotations, poses, k, 0, 1)
        sin2 = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)  # 2 sin(theta)
        cos2 = d00 + d11 + d22 - 1.0  # 2 cos(theta)
        theta = math.atan2(sin2, cos2)
        f = 0.5 + theta**2 / 12 if sin2 <= 1e-12 else theta / sin2
        far += theta > 3.0
        out[k, 0], out[k, 1], out[k, 2] = w0 * f, w1 * f, w2 * f
        for i in range(3):
            out[k, 3 + i] = positions[k, i] - poses[k, i, 3]
    return far


@njit(inline="always")
def _dot(Rm, Rp, k, i, j):
    """(R_meas R_pred^T)[i, j] of pose k. Inlined: called with constant i and j, a compiled
    function of its own was specialised on each pair (9 compilations, 2.3 s of a cold
    compile's CPU)."""
    return Rm[k, i, 0] * Rp[k, j, 0] + Rm[k, i, 1] * Rp[k, j, 1] + Rm[k, i, 2] * Rp[k, j, 2]


@njit(cache=True)
def base_frame(T: np.ndarray, e: np.ndarray, B: np.ndarray, screws: np.ndarray) -> None:
    """`calib.robot.kinematics._base_transform`: T Tx(a0) Ty(b0) Rx(alpha0) Ry(beta0)
    Rz(theta0) Tz(d0) into B (4, 4), e = (a, b, alpha, beta, theta, d) [m, rad], and the base
    parameters' screws into screws (6, 7) (`calib.robot.jacobian._combine`'s base rows:
    [axis; point; 1] for a rotation, [axis; 0; 0] for a translation), in that order."""
    ca, sa = math.cos(e[2]), math.sin(e[2])
    cb, sb = math.cos(e[3]), math.sin(e[3])
    ct, st = math.cos(e[4]), math.sin(e[4])
    screws[:] = 0.0
    B[:] = 0.0
    B[3, 3] = 1.0
    for r in range(3):
        x0, y0, z0 = T[r, 0], T[r, 1], T[r, 2]
        o = T[r, 3] + x0 * e[0] + y0 * e[1]
        ya, za = ca * y0 + sa * z0, -sa * y0 + ca * z0  # after Rx(alpha)
        xb, zb = cb * x0 - sb * za, sb * x0 + cb * za  # after Ry(beta)
        B[r, 0], B[r, 1], B[r, 2] = ct * xb + st * ya, -st * xb + ct * ya, zb
        B[r, 3] = o + zb * e[5]
        screws[0, r], screws[1, r] = x0, y0  # a, b: translations along x0, y0
        screws[2, r], screws[3, r], screws[4, r] = x0, ya, zb  # alpha, beta, theta about o
        screws[5, r] = zb  # d along the turned z
        for i in (2, 3, 4):
            screws[i, 3 + r] = o
    for i in (2, 3, 4):
        screws[i, 6] = 1.0

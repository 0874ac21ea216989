"""The fit's hot path compiled (numba, issue 29): the chain's frames, the planar four-bar and
the chain's screws for all poses at once, each one call instead of a few numpy calls per link.

Each kernel computes what the numpy code it replaced computed, formula for formula, on the
same component-major arrays (`calib.robot.chain_batch`); tests/test_kernels.py holds them to
separately written numpy (the four-bar to `calib.robot.four_bar.solve_closure`, the residuals
to `calib.robot.transforms.rotvec_from_matrix`, the base frame to
`calib.robot.kinematics._base_transform`), tests/test_fast_path.py the whole evaluation and
three fits to the outputs saved before (1e-12 relative).

At 90 poses the numpy versions were Python-bound (a few microseconds of call overhead per
link and per step, tens of calls per evaluation); at 100,000 each numpy call made a pass over
memory. Here each kernel is one pass, pose by pose.

numba is imported only by this module, and this module only by
`calib.robot.chain_batch.use_kernels` (a process that fits many times, or a fit of 50,000
poses or more): `h4 --help`, the parsers and a command on a small file never load it, and run
the numpy code instead (`calib.robot.chain_batch.compiled`). The kernels are compiled once per
machine and cached (`cache=True`, in `__pycache__` beside this file, or numba's user cache
where that is read-only); benchmarks/bench_fit.py reports the compile and the cached load.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def chain(B: np.ndarray, cos: np.ndarray, sin: np.ndarray, values: np.ndarray, G: np.ndarray,
          Gr: np.ndarray) -> None:  # fmt: skip
    """The frames G (L + 1, 4, 3, N) and turned frames Gr (L, 4, 3, N) of a chain from the
    base frame B (4, 4), the joint angles' cosines and sines (L, N) and the links' d, a,
    alpha, beta, values (4, L); cos, sin and values may have more rows or columns (the
    upper arm's, after the chain's), which are not read (`calib.robot.chain_batch` describes
    the layout and the two steps of a link)."""
    L, n = Gr.shape[0], Gr.shape[3]
    for j in range(4):
        for r in range(3):
            v = B[r, j]
            for k in range(n):
                G[0, j, r, k] = v
    CT = np.empty((4, 4))
    for i in range(L):
        _link_matrix(values[0, i], values[1, i], values[2, i], values[3, i], CT)
        _step(G[i], cos[i], sin[i], CT, Gr[i], G[i + 1])


@njit(cache=True)
def step(G_i: np.ndarray, cos: np.ndarray, sin: np.ndarray, values: np.ndarray,
         Gr_i: np.ndarray, G_next: np.ndarray) -> None:  # fmt: skip
    """One link of `chain`: frame G_i (4, 3, N) turned by the joint (cosines and
    sines (N,)) into Gr_i, then by the link's d, a, alpha, beta (values (4,)) into G_next."""
    CT = np.empty((4, 4))
    _link_matrix(values[0], values[1], values[2], values[3], CT)
    _step(G_i, cos, sin, CT, Gr_i, G_next)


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
def _step(G_i, cos, sin, CT, Gr_i, G_next):
    n = cos.shape[0]
    c00, c01, c02, c03 = CT[0, 0], CT[0, 1], CT[0, 2], CT[0, 3]
    c10, c11, c12, c13 = CT[1, 0], CT[1, 1], CT[1, 2], CT[1, 3]
    c20, c21, c22, c23 = CT[2, 0], CT[2, 1], CT[2, 2], CT[2, 3]
    c30, c31, c32, c33 = CT[3, 0], CT[3, 1], CT[3, 2], CT[3, 3]
    for r in range(3):
        for k in range(n):
            c, s = cos[k], sin[k]
            x, y = G_i[0, r, k], G_i[1, r, k]
            xp = c * x + s * y
            yp = c * y - s * x
            z, o = G_i[2, r, k], G_i[3, r, k]
            Gr_i[0, r, k], Gr_i[1, r, k], Gr_i[2, r, k], Gr_i[3, r, k] = xp, yp, z, o
            G_next[0, r, k] = c00 * xp + c01 * yp + c02 * z + c03 * o
            G_next[1, r, k] = c10 * xp + c11 * yp + c12 * z + c13 * o
            G_next[2, r, k] = c20 * xp + c21 * yp + c22 * z + c23 * o
            G_next[3, r, k] = c30 * xp + c31 * yp + c32 * z + c33 * o


@njit(cache=True)
def planar_closure(phi_u: np.ndarray, phi_c: np.ndarray, a_u: float, a_c: float, a_cp: float,
                   a_l: float, min_sin: float, want: bool, th_cp: np.ndarray, th_l: np.ndarray,
                   derivs: np.ndarray) -> int:  # fmt: skip
    """`calib.robot.four_bar.solve_closure`'s arithmetic into th_cp, th_l (N,) and, with
    `want`, derivs (6, N, 2) (its derivative keys' order): 0, or 1 when some pose is within
    min_sin of folding flat, 2 when the lengths cannot close at some pose (then the caller
    raises solve_closure's error).

    The cosines and sines of the loop's angles are taken once per pose (those of phi_u, phi_c
    and the two atan2's; issue 29: this kernel took 22 transcendental calls per pose, now 9) and the
    ones of their differences made from them by the angle-difference formulas, equal to
    solve_closure's to rounding."""
    n = phi_u.shape[0]
    two_pi = 2 * math.pi
    for k in range(n):
        pu, pc = phi_u[k], phi_c[k]
        cu, su, cc, sc = math.cos(pu), math.sin(pu), math.cos(pc), math.sin(pc)
        sg = su * cc - cu * sc  # sin(pu - pc)
        if abs(sg) < min_sin:
            return 1
        Dx = a_u * cu - a_c * cc
        Dy = a_u * su - a_c * sc
        Ln = math.hypot(Dx, Dy)
        cosb = (Ln**2 + a_cp**2 - a_l**2) / (2 * Ln * a_cp)
        if not abs(cosb) <= 1.0:
            return 2
        branch = -1.0 if sg > 0 else 1.0
        psi3 = math.atan2(Dy, Dx) + branch * math.acos(cosb)
        sinb = branch * math.sqrt((1.0 - cosb) * (1.0 + cosb))
        c3, s3 = (Dx * cosb - Dy * sinb) / Ln, (Dy * cosb + Dx * sinb) / Ln  # of psi3
        Ex = Dx - a_cp * c3
        Ey = Dy - a_cp * s3
        psi4 = math.atan2(Ey, Ex)
        th_l[k] = (psi4 - psi3 + math.pi) % two_pi - math.pi
        th_cp[k] = (psi3 - pc + math.pi) % two_pi - math.pi
        if want:
            En = math.hypot(Ex, Ey)
            c4, s4 = Ex / En, Ey / En  # of psi4
            _closure_derivatives(k, cu, su, cc, sc, c3, s3, c4, s4, a_u, a_c, a_cp, a_l, derivs)
    return 0


@njit(cache=True)
def _closure_derivatives(k, cu, su, cc, sc, c3, s3, c4, s4, a_u, a_c, a_cp, a_l, out):
    """solve_closure's implicit-function derivatives at pose k into out (6, N, 2), from the
    cosines and sines of phi_u, phi_c, psi3, psi4."""
    s0, c0 = s4 * cc - c4 * sc, c4 * cc + s4 * sc  # psi4 - pc
    s1, c1 = s3 * cc - c3 * sc, c3 * cc + s3 * sc  # psi3 - pc
    s2, c2 = s4 * cu - c4 * su, c4 * cu + s4 * su  # psi4 - pu
    s3u, c3u = s3 * cu - c3 * su, c3 * cu + s3 * su  # psi3 - pu
    s43, c43 = s4 * c3 - c4 * s3, c4 * c3 + s4 * s3  # psi4 - psi3
    q3, q4 = a_cp * s43, a_l * s43
    d3 = (-a_c * s0 / q3, a_u * s2 / q3, -c0 / q3, -c43 / q3, -1.0 / q3, c2 / q3)
    d4 = (a_c * s1 / q4, -a_u * s3u / q4, c1 / q4, 1.0 / q4, c43 / q4, -c3u / q4)
    for i in range(6):
        out[i, k, 0] = d3[i]
        out[i, k, 1] = d4[i] - d3[i]
    out[0, k, 0] -= 1.0


@njit(cache=True)
def screws(G: np.ndarray, Gr: np.ndarray, p: np.ndarray, cols: np.ndarray) -> None:
    """The chain's screws (`calib.robot.jacobian._chain_screws`) into cols (5, 6, L, N): for
    each chain link l and pose k, the screws of theta, alpha, beta, d, a (COL_KINDS' order)
    at the probe point p (N, 3), from the frames G (L + 1, 4, 3, N) and the turned frames Gr
    (L, 4, 3, N)."""
    L, n = Gr.shape[0], Gr.shape[3]
    pt = np.empty((3, n))  # the probe points component-major
    for r in range(3):
        for k in range(n):
            pt[r, k] = p[k, r]
    for i in range(L):
        # theta about z before the link, through the origin before it; alpha about the turned
        # x and beta about the y after the link, both through the origin after it; d along
        # z, a along the turned x
        _screw(G[i, 2], G[i, 3], pt, cols[0, :, i])
        _screw(Gr[i, 0], G[i + 1, 3], pt, cols[1, :, i])
        _screw(G[i + 1, 1], G[i + 1, 3], pt, cols[2, :, i])
        for r in range(3):
            for k in range(n):
                cols[3, r, i, k] = 0.0
                cols[4, r, i, k] = 0.0
                cols[3, 3 + r, i, k] = G[i, 2, r, k]
                cols[4, 3 + r, i, k] = Gr[i, 0, r, k]


@njit(cache=True)
def _screw(axis, origin, pt, out):
    """out (6, N) = [axis; axis x (pt - origin)], axis and origin (3, N), pt (3, N)."""
    for k in range(pt.shape[1]):
        a0, a1, a2 = axis[0, k], axis[1, k], axis[2, k]
        b0, b1, b2 = pt[0, k] - origin[0, k], pt[1, k] - origin[1, k], pt[2, k] - origin[2, k]
        out[0, k], out[1, k], out[2, k] = a0, a1, a2
        out[3, k] = a1 * b2 - a2 * b1
        out[4, k] = a2 * b0 - a0 * b2
        out[5, k] = a0 * b1 - a1 * b0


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


@njit(cache=True)
def _dot(Rm, Rp, k, i, j):
    """(R_meas R_pred^T)[i, j] of pose k."""
    return Rm[k, i, 0] * Rp[k, j, 0] + Rm[k, i, 1] * Rp[k, j, 1] + Rm[k, i, 2] * Rp[k, j, 2]


@njit(cache=True)
def combine(cols: np.ndarray, base: np.ndarray, p: np.ndarray, D: np.ndarray, basis: np.ndarray,
            terms: np.ndarray, starts: np.ndarray, w: np.ndarray,
            Jt: np.ndarray) -> None:  # fmt: skip
    """The Jacobian's columns as sums of screws times per-pose factors, written into Jt
    (P, 6, N) (any contents on entry), a column at a time: column j is the sum, in the
    table's order, of its rows starts[j]:starts[j + 1] of terms (T, 4) (column j, screw s,
    factors f1, f2; sorted by column), each f1 f2 times screw s at every pose, then times the
    row weights w (6, N) when w has rows (the weighted Jacobian; w (0, N): unweighted).

    A screw s < 5 L is the chain's cols[s // L, :, s % L] (`screws`); s = 5 L + b the base's
    b: base (6, 7) row b = [axis (3); point (3); 1 if it turns about the point else 0], the
    screw [axis; axis x (p - point)] or [0; axis] at the probe points p (N, 3). A factor
    f < 2 K is the closure's derivative D[f // 2, :, f % 2] (D (K, N, 2)); f >= 2 K the row
    f - 2 K of basis (B, N) (compliance and gravity bases); -1 is 1."""
    L, n = cols.shape[2], cols.shape[3]
    K2 = 2 * D.shape[0]
    v = np.empty(n)
    screw = np.empty((6, n))
    for j in range(Jt.shape[0]):
        Jt[j] = 0.0
        for t in range(starts[j], starts[j + 1]):
            s, f1, f2 = terms[t, 1], terms[t, 2], terms[t, 3]
            v[:] = 1.0
            _times_factor(v, D, basis, K2, f1)
            _times_factor(v, D, basis, K2, f2)
            if s < 5 * L:
                kind, link = s // L, s % L
                for r in range(6):
                    for k in range(n):
                        Jt[j, r, k] += v[k] * cols[kind, r, link, k]
            else:
                _base_screws(base[s - 5 * L], p, screw)
                for r in range(6):
                    for k in range(n):
                        Jt[j, r, k] += v[k] * screw[r, k]
        if w.shape[0]:
            for r in range(6):
                for k in range(n):
                    Jt[j, r, k] *= w[r, k]


@njit(cache=True)
def _times_factor(v, D, basis, K2, f):
    """v *= factor f at every pose (`combine`); f = -1: nothing."""
    n = v.shape[0]
    if f < 0:
        return
    if f < K2:
        col = f % 2
        row = f // 2
        for k in range(n):
            v[k] *= D[row, k, col]
    else:
        for k in range(n):
            v[k] *= basis[f - K2, k]


@njit(cache=True)
def _base_screws(b, p, out):
    """A base screw at every probe point p (N, 3) into out (6, N): [axis; axis x (p - point)]
    (b[6] = 1) or [0; axis] (b[6] = 0), b = [axis; point; flag]."""
    a0, a1, a2 = b[0], b[1], b[2]
    for k in range(p.shape[0]):
        if b[6] == 0.0:
            out[0, k] = out[1, k] = out[2, k] = 0.0
            out[3, k], out[4, k], out[5, k] = a0, a1, a2
            continue
        q0, q1, q2 = p[k, 0] - b[3], p[k, 1] - b[4], p[k, 2] - b[5]
        out[0, k], out[1, k], out[2, k] = a0, a1, a2
        out[3, k] = a1 * q2 - a2 * q1
        out[4, k] = a2 * q0 - a0 * q2
        out[5, k] = a0 * q1 - a1 * q0


@njit(cache=True)
def base_frame(T: np.ndarray, e: np.ndarray, B: np.ndarray, screws: np.ndarray) -> None:
    """`calib.robot.kinematics._base_transform`: T Tx(a0) Ty(b0) Rx(alpha0) Ry(beta0)
    Rz(theta0) Tz(d0) into B (4, 4), e = (a, b, alpha, beta, theta, d) [m, rad], and the base
    parameters' screws into screws (6, 7) (`combine`'s base rows: [axis; point; 1] for a
    rotation, [axis; 0; 0] for a translation), in that order."""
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

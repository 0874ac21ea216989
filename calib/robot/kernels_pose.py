"""One compiled pass over the poses for a whole evaluation (issue 29, branch evalfast): the
joint angles' cosines and sines, the planar four-bar, the chain's frames, the probe pose and,
when asked, the Jacobian's columns (weighted or not) written parameter-major into the fit's
memory, or instead J^T u for a vector u of its rows without the Jacobian written (branch
tgrad: the chunked fit's gradients of residuals from elsewhere), TILE poses at a time, the
tile's frames, loop derivatives and screws in small arrays that stay in the first caches.

The component-major kernels of `calib.robot.kernels` (chain, planar_closure, screws, combine)
each made a pass over the chunk's (..., N) arrays, about 13 MB of intermediates at 2,048
poses, glued by a few dozen numpy calls. This kernel computes the same formulas in the same
order (the frames, the screws and each column's sum of terms are theirs, operation for
operation), so the Jacobian is theirs to rounding of the poses. What it does differently, each
equal to rounding: the passive angles' cosines and sines are the loop's own (psi3 - phi_c and
psi4 - psi3 by the difference formulas, 4 transcendental calls per pose fewer) and the angles
atan2 of them (planar_closure's acos, 2 atan2 and 2 remainders replaced by 2 atan2); the
four-bar takes the cosines and sines of the upper arm's and the crank's angles from the
chain's (4 fewer); the probe pose is summed in a fixed order rather than by BLAS. On the
Smart H4's compliance model: 4 transcendental calls per pose (the two deflected links' cosines
and sines) and 3 square roots instead of 17 calls; the 2 atan2 of the passive angles are taken
only where they are read (`passive_angles`), and the loop's two lengths are square roots of
sums of squares, not hypot (equal to rounding: the lengths are of the order of a metre, far
from where hypot's care against overflow matters; each hypot took 8 ns, a tenth of a pass of
poses for the two).

The helpers are inlined into the one kernel (`inline="always"`): numba compiled them as
separate functions in 13 s from an empty cache, inlined in 8 s (loaded machine), and they run
faster inlined. numba is imported only here and in `calib.robot.kernels`, both loaded only
where `calib.robot.chain_batch.compiled` says; `calib.robot.fused` builds the kernel's tables.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from calib.robot.kernels import _link_matrix, base_frame

TURNED, DIRECT, COUPLER, LEVER, CONSTANT = 0, 1, 2, 3, 4  # how a row of `evaluate`'s angles
# is had


POSES, JACOBIAN, TIMES = 0, 1, 2  # `evaluate`'s modes: the poses alone, the Jacobian, J^T u
TILE = 256  # poses at a time: a tile's frames and screws stay in the second cache (32 took
# 5 % more CPU per pose in a 100,000-pose fit: the tiles' fixed work, issue 29)


@njit(cache=True, error_model="numpy")
def evaluate(rows: np.ndarray, C: np.ndarray, S: np.ndarray, rot: np.ndarray, A: np.ndarray,
             loop: np.ndarray, values: np.ndarray, base_T: np.ndarray, base_e: np.ndarray,
             tool_T: np.ndarray, terms: np.ndarray, starts: np.ndarray, basis: np.ndarray,
             w: np.ndarray, mode: int, poses: np.ndarray, passive: np.ndarray,
             Jt: np.ndarray, u: np.ndarray, g: np.ndarray) -> int:  # fmt: skip
    """Poses into `poses` (N, 16: each pose's 4 x 4 matrix row by row), the passive angles'
    cosines and sines (4, N) (coupler, lever: `passive_angles` takes the angles, when read)
    into `passive` and, with mode JACOBIAN, the Jacobian into Jt (6 P,
    N: row 6 j + i is row i of column j, `calib.robot.jacobian._combine`'s (P, 6, N) memory)
    as _combine writes it, times the row weights w (6, N; ones: unweighted); with mode TIMES,
    instead of the Jacobian J^T u into g (P,), u (6, N) a vector of its rows (`_dot`,
    `_times`: the Jacobian is not written; the same terms, summed in another order); 0, or the
    four-bar's status (1 a pose folded flat, 2 a loop that cannot close), and then the
    caller evaluates anew on the numpy code (`calib.robot.four_bar.solve_closure`), which
    names the pose. (The component-major kernels this pass's formulas come from were retired
    from `calib.robot.kernels`, issue 29, branch kernelsplit.)

    rows (R, 2): for each row of the chain's angles (`Structure._link_names`: the chain's L
    links, then the upper arm where there is a loop) how its cosine and sine are had: (TURNED,
    j) row j of the commanded angles' C, S (k, N) turned by rot[j] = (cos t, sin t) of the
    theta error t; (CONSTANT, j) the same of a link whose commanded angle is the same at
    every pose (`calib.robot.kinematics.joint_terms` repeats one pose's cosine and sine along
    its row), turned once per tile from the row's first pose, the same numbers as at every
    pose without reading the row; (DIRECT, j) taken of the angle A[j] (N,); COUPLER, LEVER:
    the loop's.
    loop (8,): a_u, a_c, a_cp, a_l, min_sin, then the rows of the upper arm and the crank and
    1 where there is a loop (0: none). values (4, R): the links' d, a, alpha, beta; base_T
    (4, 4) and base_e (6,) the base frame and its errors (`calib.robot.kernels.base_frame`);
    tool_T (4, 4). terms, starts, basis: `combine`'s; its closure derivatives are in the
    order phi_u, phi_c, a_u, a_c, a_cp, a_l.

    The poses are taken TILE at a time, each stage over the tile's poses (component-major
    within the tile, as the kernels of `calib.robot.kernels` over the chunk). The tile's
    arrays are two-dimensional (a row per component, a column per pose of the tile), which
    numba compiles in a fraction of the time of the same code on four-dimensional arrays."""
    R, n = rows.shape[0], poses.shape[0]
    want = mode != POSES
    L = R - (1 if loop[7] else 0)
    K2 = 12 if loop[7] else 0  # the loop's 6 derivatives, 2 passive angles each
    CT = np.empty((R, 4, 4))
    for i in range(R):
        _link_matrix(values[0, i], values[1, i], values[2, i], values[3, i], CT[i])
    B, base = np.empty((4, 4)), np.empty((6, 7))
    base_frame(base_T, base_e, B, base)
    W = max(1, min(TILE, n))  # the tiles' width: a small evaluation's arrays no wider
    trig = np.empty((2 * R, W))  # row 2 i the cosines of angle row i, 2 i + 1 the sines
    # the tile's frames: row 12 i + 3 column + component of frame i before chain link i,
    # and from row FR = 12 (L + 1) the same of frame i turned by link i's joint
    F = np.empty((12 * (2 * L + 1), W))
    # the tile's screws (`_screws`), 6 rows each (mode TIMES: one at a time, then its product)
    cols = np.empty((6 * (5 * L + 6) if mode == JACOBIAN else 6, W))
    fac = np.empty((K2 + basis.shape[0] + 1, W))  # the tile's factors (`_factors`)
    acc, v, p = np.empty((6, W)), np.empty(W), np.empty((3, W))
    # J^T u's work (mode TIMES): each screw's product with u at the tile's poses, and each
    # column's sums over the poses so far by the pose's place in its tile
    dots = np.empty((5 * L + 6 if mode == TIMES else 0, W))
    G = np.zeros((starts.shape[0] - 1 if mode == TIMES else 0, W))
    table = np.empty((terms.shape[0], 3), dtype=np.int64)  # the terms as rows of cols, fac
    used = np.zeros(5 * L + 6, dtype=np.bool_)  # the screws a term uses (the others not made)
    for e in range(terms.shape[0]):
        table[e, 0] = terms[e, 1]
        used[terms[e, 1]] = True
        for c in range(2):
            f = terms[e, 2 + c]
            table[e, 1 + c] = fac.shape[0] - 1 if f < 0 else f
    for j in range(4):
        for r in range(3):
            for t in range(W):
                F[3 * j + r, t] = B[r, j]
    for k0 in range(0, n, TILE):
        m = min(TILE, n - k0)
        _trig(rows, C, S, rot, A, k0, m, trig)
        if loop[7]:
            for t in range(m):
                status = _four_bar(t, k0, trig, loop, rows, want, passive, fac)
                if status:
                    return status
        for i in range(L):
            _link(F, 12 * (L + 1), i, trig, CT, m)
        _poses(F, L, tool_T, poses, k0, m)
        if want:
            _screws(F, 12 * (L + 1), L, base, poses, k0, m, p, used, mode, u, cols, dots)
            _factors(k0, m, basis, fac)
            if mode == JACOBIAN:
                _columns(k0, m, cols, fac, table, starts, w, Jt, acc, v)
            else:
                _times(k0, m, fac, table, starts, dots, G)
    for j in range(G.shape[0]):
        total = 0.0
        for t in range(W):  # (a narrower tile only leaves out zeros: the same sums)
            total += G[j, t]
        g[j] = total
    return 0


@njit(cache=True, error_model="numpy")
def passive_angles(trig: np.ndarray, out: np.ndarray) -> None:
    """The passive angles (2, N) (coupler, lever; in (-pi, pi]) into out from their cosines
    and sines (4, N) as `evaluate` writes them: atan2 of each, taken only when an evaluation's
    passive angles are read (`calib.robot.fused._loop_angles`; a fit never reads them, and the
    two atan2 were a sixth of a pass of poses, issue 29)."""
    for k in range(trig.shape[1]):
        out[0, k] = math.atan2(trig[1, k], trig[0, k])
        out[1, k] = math.atan2(trig[3, k], trig[2, k])


@njit(inline="always")
def _trig(rows, C, S, rot, A, k0, m, trig):
    """The cosines and sines of the tile's driven rows into trig (2 R, TILE) (the loop's
    rows come from `_four_bar`)."""
    for i in range(rows.shape[0]):
        how, j = rows[i, 0], rows[i, 1]
        if how == TURNED:
            ct, st = rot[j, 0], rot[j, 1]
            for t in range(m):
                c, s = C[j, k0 + t], S[j, k0 + t]
                trig[2 * i, t] = c * ct - s * st
                trig[2 * i + 1, t] = s * ct + c * st
        elif how == CONSTANT:
            ct, st = rot[j, 0], rot[j, 1]
            c, s = C[j, 0], S[j, 0]
            tc, ts = c * ct - s * st, s * ct + c * st
            for t in range(m):
                trig[2 * i, t] = tc
                trig[2 * i + 1, t] = ts
        elif how == DIRECT:
            for t in range(m):
                a = A[j, k0 + t]
                trig[2 * i, t] = math.cos(a)
                trig[2 * i + 1, t] = math.sin(a)


@njit(inline="always")
def _four_bar(t, k0, trig, loop, rows, want, passive, fac):
    """`calib.robot.kernels.planar_closure` at the tile's pose t from the upper arm's and the
    crank's cosines and sines (angle rows loop[5], loop[6]): the passive angles' cosines and
    sines into passive[:, k0 + t] (coupler, lever; their angles, `passive_angles`, are
    planar_closure's to rounding without its acos, atan2 and remainders) and into trig's
    COUPLER and LEVER rows, with `want` the derivatives into fac[:12, t] (2 i + 0
    and 2 i + 1 those of the coupler's and lever's angles by the i-th of phi_u, phi_c, a_u,
    a_c, a_cp, a_l); its status."""
    a_u, a_c, a_cp, a_l, min_sin = loop[0], loop[1], loop[2], loop[3], loop[4]
    iu, ic = 2 * int(loop[5]), 2 * int(loop[6])
    cu, su, cc, sc = trig[iu, t], trig[iu + 1, t], trig[ic, t], trig[ic + 1, t]
    sg = su * cc - cu * sc  # sin(pu - pc)
    if abs(sg) < min_sin:
        return 1
    Dx = a_u * cu - a_c * cc
    Dy = a_u * su - a_c * sc
    Ln = math.sqrt(Dx * Dx + Dy * Dy)  # (not hypot: 8 ns a call here, issue 29)
    cosb = (Ln**2 + a_cp**2 - a_l**2) / (2 * Ln * a_cp)
    if not abs(cosb) <= 1.0:
        return 2
    branch = -1.0 if sg > 0 else 1.0
    sinb = branch * math.sqrt((1.0 - cosb) * (1.0 + cosb))
    c3, s3 = (Dx * cosb - Dy * sinb) / Ln, (Dy * cosb + Dx * sinb) / Ln  # of psi3
    Ex = Dx - a_cp * c3
    Ey = Dy - a_cp * s3
    En = math.sqrt(Ex * Ex + Ey * Ey)
    c4, s4 = Ex / En, Ey / En  # of psi4
    cp_c, cp_s = c3 * cc + s3 * sc, s3 * cc - c3 * sc  # the coupler's angle psi3 - pc
    l_c, l_s = c4 * c3 + s4 * s3, s4 * c3 - c4 * s3  # the lever's, psi4 - psi3
    k = k0 + t
    passive[0, k], passive[1, k], passive[2, k], passive[3, k] = cp_c, cp_s, l_c, l_s
    for i in range(rows.shape[0]):
        if rows[i, 0] == COUPLER:
            trig[2 * i, t], trig[2 * i + 1, t] = cp_c, cp_s
        elif rows[i, 0] == LEVER:
            trig[2 * i, t], trig[2 * i + 1, t] = l_c, l_s
    if want:
        # `calib.robot.kernels._closure_derivatives`' formulas, in fac's order phi_u, phi_c,
        # a_u, a_c, a_cp, a_l (planar_closure's is phi_c, phi_u, a_c, a_cp, a_l, a_u)
        s0, c0 = s4 * cc - c4 * sc, c4 * cc + s4 * sc  # psi4 - pc
        s1, c1 = s3 * cc - c3 * sc, c3 * cc + s3 * sc  # psi3 - pc
        s2, c2 = s4 * cu - c4 * su, c4 * cu + s4 * su  # psi4 - pu
        s3u, c3u = s3 * cu - c3 * su, c3 * cu + s3 * su  # psi3 - pu
        s43, c43 = s4 * c3 - c4 * s3, c4 * c3 + s4 * s3  # psi4 - psi3
        q3, q4 = a_cp * s43, a_l * s43
        d3 = -a_c * s0 / q3
        fac[2, t], fac[3, t] = d3 - 1.0, a_c * s1 / q4 - d3
        d3 = a_u * s2 / q3
        fac[0, t], fac[1, t] = d3, -a_u * s3u / q4 - d3
        d3 = -c0 / q3
        fac[6, t], fac[7, t] = d3, c1 / q4 - d3
        d3 = -c43 / q3
        fac[8, t], fac[9, t] = d3, 1.0 / q4 - d3
        d3 = -1.0 / q3
        fac[10, t], fac[11, t] = d3, c43 / q4 - d3
        d3 = c2 / q3
        fac[4, t], fac[5, t] = d3, -c3u / q4 - d3
    return 0


@njit(inline="always")
def _link(F, FR, i, trig, CT, m):
    """Chain link i over the tile (`calib.robot.kernels._step`'s formulas): frame i turned by
    the joint into the turned frames (from row FR), then by the link's constant part CT[i]
    into frame i + 1."""
    c00, c01, c02, c03 = CT[i, 0, 0], CT[i, 0, 1], CT[i, 0, 2], CT[i, 0, 3]
    c10, c11, c12, c13 = CT[i, 1, 0], CT[i, 1, 1], CT[i, 1, 2], CT[i, 1, 3]
    c20, c21, c22, c23 = CT[i, 2, 0], CT[i, 2, 1], CT[i, 2, 2], CT[i, 2, 3]
    c30, c31, c32, c33 = CT[i, 3, 0], CT[i, 3, 1], CT[i, 3, 2], CT[i, 3, 3]
    f, g, h = 12 * i, 12 * (i + 1), FR + 12 * i
    for r in range(3):
        for t in range(m):
            c, s = trig[2 * i, t], trig[2 * i + 1, t]
            x, y = F[f + r, t], F[f + 3 + r, t]
            xp = c * x + s * y
            yp = c * y - s * x
            z, o = F[f + 6 + r, t], F[f + 9 + r, t]
            F[h + r, t], F[h + 3 + r, t], F[h + 6 + r, t], F[h + 9 + r, t] = xp, yp, z, o
            F[g + r, t] = c00 * xp + c01 * yp + c02 * z + c03 * o
            F[g + 3 + r, t] = c10 * xp + c11 * yp + c12 * z + c13 * o
            F[g + 6 + r, t] = c20 * xp + c21 * yp + c22 * z + c23 * o
            F[g + 9 + r, t] = c30 * xp + c31 * yp + c32 * z + c33 * o


@njit(inline="always")
def _poses(F, L, tool_T, poses, k0, m):
    """The tile's probe poses (rows of 16) from the last frame and the tool frame: column c of
    the first three rows is the combination of the frame's columns by column c of tool_T."""
    f = 12 * L
    for t in range(m):
        k = k0 + t
        for r in range(3):
            for c in range(4):
                poses[k, 4 * r + c] = (
                    tool_T[0, c] * F[f + r, t] + tool_T[1, c] * F[f + 3 + r, t]
                    + tool_T[2, c] * F[f + 6 + r, t] + tool_T[3, c] * F[f + 9 + r, t]
                )  # fmt: skip
        poses[k, 12] = poses[k, 13] = poses[k, 14] = 0.0
        poses[k, 15] = 1.0


@njit(inline="always")
def _screws(F, FR, L, base, poses, k0, m, p, used, mode, u, cols, dots):
    """The tile's screws that a term uses (used[s]) into cols (6 (5 L + 6), TILE), screw s =
    kind L + link the chain's in rows 6 s to 6 s + 5 (`calib.robot.kernels.screws`'
    formulas: theta about z through the origin before the link, alpha about the turned x
    (frames from row FR) and beta about y through the origin after it, d along z, a along the
    turned x), s = 5 L + b the base's b (`combine`'s encoding), at the probe points (copied
    into p (3, TILE)); with mode TIMES each screw into cols' first 6 rows and its product
    with u into dots[s] (`_dot`)."""
    for t in range(m):
        p[0, t], p[1, t], p[2, t] = poses[k0 + t, 3], poses[k0 + t, 7], poses[k0 + t, 11]
    for s in range(5 * L + 6):
        if not used[s]:
            continue
        r = 6 * s if mode == JACOBIAN else 0
        if s >= 5 * L:  # `calib.robot.kernels._base_screws`
            _base_screw(base, s - 5 * L, p, m, cols, r)
        else:
            kind, i = s // L, s % L
            f, g = 12 * i, 12 * (i + 1)
            if kind == 0:  # theta: z before the link, through the origin before it
                ia, io = f + 6, f + 9
            elif kind == 1:  # alpha: the turned x, through the origin after the link
                ia, io = FR + f, g + 9
            elif kind == 2:  # beta: y after the link, through the origin after it
                ia, io = g + 3, g + 9
            else:  # d along z, a along the turned x
                ia, io = (f + 6 if kind == 3 else FR + f), -1
            _screw(F, ia, io, p, m, cols, r)
        if mode == TIMES:
            _dot(cols, u, k0, m, dots, s)


@njit(inline="always")
def _base_screw(base, b, p, m, cols, s):
    """cols[s:s + 6] over the tile: the base's screw b (`calib.robot.kernels._base_screws`)."""
    a0, a1, a2 = base[b, 0], base[b, 1], base[b, 2]
    o0, o1, o2 = base[b, 3], base[b, 4], base[b, 5]
    turns = base[b, 6] != 0.0
    for t in range(m):
        q0, q1, q2 = p[0, t] - o0, p[1, t] - o1, p[2, t] - o2
        if turns:
            cols[s, t], cols[s + 1, t], cols[s + 2, t] = a0, a1, a2
            cols[s + 3, t] = a1 * q2 - a2 * q1
            cols[s + 4, t] = a2 * q0 - a0 * q2
            cols[s + 5, t] = a0 * q1 - a1 * q0
        else:
            cols[s, t] = cols[s + 1, t] = cols[s + 2, t] = 0.0
            cols[s + 3, t], cols[s + 4, t], cols[s + 5, t] = a0, a1, a2


@njit(inline="always")
def _screw(F, ia, io, p, m, cols, s):
    """cols[s:s + 6] over the tile: [axis; axis x (p - origin)], the axis rows ia to ia + 2
    of F and the origin rows io to io + 2; io < 0: [0; axis] (a translation)."""
    for t in range(m):
        a0, a1, a2 = F[ia, t], F[ia + 1, t], F[ia + 2, t]
        if io < 0:
            cols[s, t] = cols[s + 1, t] = cols[s + 2, t] = 0.0
            cols[s + 3, t], cols[s + 4, t], cols[s + 5, t] = a0, a1, a2
            continue
        b0, b1, b2 = p[0, t] - F[io, t], p[1, t] - F[io + 1, t], p[2, t] - F[io + 2, t]
        cols[s, t], cols[s + 1, t], cols[s + 2, t] = a0, a1, a2
        cols[s + 3, t] = a1 * b2 - a2 * b1
        cols[s + 4, t] = a2 * b0 - a0 * b2
        cols[s + 5, t] = a0 * b1 - a1 * b0


@njit(inline="always")
def _dot(cols, u, k0, m, dots, s):
    """The screw in cols' first 6 rows times u at the tile's poses into dots[s]."""
    for t in range(m):
        k = k0 + t
        dots[s, t] = (
            cols[0, t] * u[0, k] + cols[1, t] * u[1, k] + cols[2, t] * u[2, k]
            + cols[3, t] * u[3, k] + cols[4, t] * u[4, k] + cols[5, t] * u[5, k]
        )  # fmt: skip


@njit(inline="always")
def _factors(k0, m, basis, fac):
    """The tile's factors into fac (K2 + B + 1, TILE): rows 0 to K2 - 1 the closure's
    derivatives (written by `_four_bar`), then the basis rows, then 1."""
    K2, nb = fac.shape[0] - basis.shape[0] - 1, basis.shape[0]
    for b in range(nb):
        for t in range(m):
            fac[K2 + b, t] = basis[b, k0 + t]
    for t in range(m):
        fac[K2 + nb, t] = 1.0


@njit(inline="always")
def _columns(k0, m, cols, fac, table, starts, w, Jt, acc, v):
    """Every column of the Jacobian over the tile into Jt[:, k0:k0 + m]:
    `calib.robot.kernels.combine`'s sums, term by term in the table's order (table (T, 3):
    screw, factor rows of fac), then times the row weights (ones for the unweighted
    Jacobian: the same numbers)."""
    for j in range(starts.shape[0] - 1):
        for r in range(6):
            for t in range(m):
                acc[r, t] = 0.0
        for e in range(starts[j], starts[j + 1]):
            s, f1, f2 = 6 * table[e, 0], table[e, 1], table[e, 2]
            for t in range(m):
                v[t] = fac[f1, t] * fac[f2, t]
            for r in range(6):
                for t in range(m):
                    acc[r, t] += v[t] * cols[s + r, t]
        for r in range(6):
            for t in range(m):
                Jt[6 * j + r, k0 + t] = acc[r, t] * w[r, k0 + t]


@njit(inline="always")
def _times(k0, m, fac, table, starts, dots, G):
    """The tile's share of J^T u into G (P, TILE): each column's terms (each screw's product
    with u, `_dot`, times the term's factors, in the table's order, as `_columns` sums the
    screws) added to the column's sum at the pose's place in its tile (the sum over the poses
    is G's rows summed, after the last tile). The Jacobian's 6 P numbers per pose are never
    written."""
    for j in range(starts.shape[0] - 1):
        for e in range(starts[j], starts[j + 1]):
            s, f1, f2 = table[e, 0], table[e, 1], table[e, 2]
            for t in range(m):
                G[j, t] += fac[f1, t] * fac[f2, t] * dots[s, t]

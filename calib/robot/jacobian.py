"""The analytic Jacobian of `calib.robot.kinematics.evaluate`: its columns as a table of
screw-times-factor terms per structure and column list (`_jacobian_terms`), the screws of the
chain, the base's, and the derivatives through the closures (planar four-bar and spatial);
the terms are summed by `_combine`. Split from calib.robot.kinematics (issue 27, phase 2);
`evaluate` calls `_jacobian` here. numpy on either path: the compiled path
(`calib.robot.chain_batch.compiled`) sums the same table in its one pass
(`calib.robot.kernels_pose`) and comes here only for a spatial loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from calib.errors import CalibError
from calib.robot.description import KINDS
from calib.robot.structure import BASE_KINDS, Structure

if TYPE_CHECKING:  # evaluate's frames, which it passes in (kinematics imports this module)
    from calib.robot.kinematics import _ChainFrames


COL_KINDS = ("theta", "alpha", "beta", "d", "a")  # the order of evaluate()'s screw array


def _cross_into(out: np.ndarray, a: np.ndarray, b: np.ndarray, axis: int = -1) -> None:
    """out = a x b over `axis` (the components' axis of all three, broadcasting elsewhere),
    without np.cross's axis handling (much faster here)."""
    lead = (slice(None),) * (axis % out.ndim) if axis >= 0 else (Ellipsis,)
    tail = (slice(None),) * (-axis - 1) if axis < 0 else ()
    a0, a1, a2 = (a[(*lead, k, *tail)] for k in range(3))
    b0, b1, b2 = (b[(*lead, k, *tail)] for k in range(3))
    o0, o1, o2 = (out[(*lead, k, *tail)] for k in range(3))
    np.multiply(a1, b2, out=o0)
    o0 -= a2 * b1
    np.multiply(a2, b0, out=o1)
    o1 -= a0 * b2
    np.multiply(a0, b1, out=o2)
    o2 -= a1 * b0


def _jacobian_terms(
    structure: Structure, names: tuple[str, ...], closure_keys: tuple[str, ...]
) -> np.ndarray:
    """The Jacobian's columns as `_combine`'s terms (T, 4): (column, screw,
    factor, factor) rows, cached per structure, column list and closure keys. Eq. 9's
    columns are a chain screw (kind, link) each; a gain's (compliance, gravity) is its
    link's angle column times its basis; a base parameter's its base screw; a parameter of
    the loop adds the passive angles' share, the coupler's and the lever's theta screws
    times the closure's derivatives (closure_keys: their parameters, in their order)."""
    cache = structure._plans
    key = (names, closure_keys)
    if key in cache:
        return cache[key]
    index = structure.index()
    passive = {cl.name for cl in structure.all_links() if cl.source == "passive"}
    rows_of_gain = {t.gain: i for i, t in enumerate(structure.compliance)}  # the last wins
    links_of_gain = {t.gain: t.link for t in structure.compliance}
    gcols = structure._gravity_columns
    slot, L, K2 = structure._slot, len(structure.chain), 2 * len(closure_keys)
    theta = COL_KINDS.index("theta") * L
    closure = {k: 2 * i for i, k in enumerate(closure_keys)}
    cz = structure.closure
    loop: set[str] = set()
    if cz is not None:
        for name in (cz.upper_arm.name, cz.crank, cz.coupler, cz.lever):
            loop |= {f"{k}_{name}" for k in KINDS}

    def through(j: int, pname: str, f: int) -> list[tuple[int, int, int, int]]:
        if pname not in closure or cz is None:
            return []
        d = closure[pname]
        return [(j, theta + slot[cz.coupler], d, f), (j, theta + slot[cz.lever], d + 1, f)]

    def angle(j: int, link: str, f: int) -> list[tuple[int, int, int, int]]:
        """d pose / d (link's total joint angle), times basis row f, through the closure."""
        own = [(j, theta + slot[link], f, -1)] if link in slot else []
        return own + through(j, structure.keys[link]["theta"], f)

    terms: list[tuple[int, int, int, int]] = []
    for j, pname in enumerate(names):
        if pname not in index:
            raise CalibError(f"unknown parameter {pname!r} for the {structure.kind} structure")
        kind, _, link = pname.rpartition("_")
        if pname in rows_of_gain:
            terms += angle(j, links_of_gain[pname], K2 + rows_of_gain[pname])
        elif pname in gcols:
            assert structure.gravity is not None
            gk = gcols[pname]
            terms += angle(j, structure.gravity.links[gk], K2 + len(structure.compliance) + gk)
        elif link == "0" and structure.base:
            terms.append((j, 5 * L + BASE_KINDS.index(kind), -1, -1))
        else:
            if not ((kind == "theta" and link in passive) or link not in slot):
                terms.append((j, COL_KINDS.index(kind) * L + slot[link], -1, -1))
            if pname in loop:
                terms += through(j, pname, -1)
    table = np.array(terms, dtype=np.int64).reshape(-1, 4)
    assert np.all(np.diff(table[:, 0]) >= 0)  # by column: `combine` sums a column at a time
    cache[key] = table
    return table


def _spatial_closure_derivatives(
    structure: Structure,
    frames: Mapping[str, np.ndarray],
    prev: Mapping[str, np.ndarray],
    angles: dict[str, np.ndarray],
) -> dict[str, np.ndarray]:
    """Passive-angle derivatives (N, 2) by parameter name for the spatial closure.

    The closure r = [x2 . (o4' - o2), y2 . (o4' - o2)] = 0 (frame 4' on the z axis of frame 2)
    is invariant under motions of the whole arm, so only the loop's own parameters enter:
    d theta = -(dr/d theta)^-1 dr/dp (implicit-function theorem), with the parameter screws of
    the crank, coupler and lever moving o4', and those of the upper arm moving frame 2.
    """
    cz = structure.closure
    assert cz is not None
    ua = cz.upper_arm.name
    F2, F4 = frames[ua], frames[cz.lever]
    x2, y2, o2 = F2[:, :3, 0], F2[:, :3, 1], F2[:, :3, 3]
    o4 = F4[:, :3, 3]
    rel = o4 - o2
    n = o4.shape[0]

    def chain_screw(kind: str, name: str) -> tuple[np.ndarray, np.ndarray | None]:
        Fp, Fi = prev[name], frames[name]
        th = angles[name][:, None]
        xp = Fp[:, :3, 0] * np.cos(th) + Fp[:, :3, 1] * np.sin(th)
        return {
            "theta": (Fp[:, :3, 2], Fp[:, :3, 3]),
            "d": (Fp[:, :3, 2], None),
            "a": (xp, None),
            "alpha": (xp, Fi[:, :3, 3]),
            "beta": (Fi[:, :3, 1], Fi[:, :3, 3]),
        }[kind]

    def point_velocity(axis: np.ndarray, point: np.ndarray | None, at: np.ndarray) -> np.ndarray:
        if point is None:
            return axis
        out = np.empty((n, 3))
        _cross_into(out, axis, at - point)
        return out

    def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.einsum("ni,ni->n", a, b)

    # dr / d(passive angles)
    v3 = point_velocity(*chain_screw("theta", cz.coupler), o4)
    v4 = point_velocity(*chain_screw("theta", cz.lever), o4)
    M = np.empty((n, 2, 2))
    M[:, 0, 0], M[:, 0, 1] = dot(x2, v3), dot(x2, v4)
    M[:, 1, 0], M[:, 1, 1] = dot(y2, v3), dot(y2, v4)
    det = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    out: dict[str, np.ndarray] = {}
    keys = structure.keys
    for name in (cz.crank, cz.coupler, cz.lever):
        for kind in KINDS:
            if kind == "theta" and name != cz.crank:
                continue  # passive offsets have no meaning
            v = point_velocity(*chain_screw(kind, name), o4)
            out[keys[name][kind]] = _solve2(M, det, dot(x2, v), dot(y2, v))
    # the upper arm moves frame 2 (x2, y2, o2)
    for kind in KINDS:
        axis, point = chain_screw(kind, ua)
        if point is None:  # translation of frame 2
            r0, r1 = -dot(x2, axis), -dot(y2, axis)
        else:
            w = axis
            dx2, dy2 = np.empty((n, 3)), np.empty((n, 3))
            _cross_into(dx2, w, x2)
            _cross_into(dy2, w, y2)
            do2 = point_velocity(w, point, o2)
            r0 = dot(dx2, rel) - dot(x2, do2)
            r1 = dot(dy2, rel) - dot(y2, do2)
        out[keys[ua][kind]] = _solve2(M, det, r0, r1)
    return out


def _solve2(M: np.ndarray, det: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """-(M^-1 b) for per-pose 2x2 M, as (N, 2)."""
    out = np.empty((M.shape[0], 2))
    out[:, 0] = -(M[:, 1, 1] * b0 - M[:, 0, 1] * b1) / det
    out[:, 1] = -(-M[:, 1, 0] * b0 + M[:, 0, 0] * b1) / det
    return out


def _chain_screws(chain: _ChainFrames, p: np.ndarray) -> np.ndarray:
    """Eq. 9 at the current frames for every chain link at once, component-major:
    (len(COL_KINDS), 6, L, N), [k, :, l] the screw (6, N) of kind COL_KINDS[k] of chain link l
    at the probe point p (N, 3): theta [z; z x (p - o)] with z and o before the link, alpha
    [x'; x' x (p - o')] and beta [y'; y' x (p - o')] with x' the joint-turned x, y' and o'
    after it, d [0; z], a [0; x']. Each component of each screw is a contiguous row of N
    values, so that every product runs over L * N numbers at once."""
    L = chain.Gr.shape[0]
    n = chain.G.shape[-1]
    # G[j, i]: component i of column j (x, y, z axes, origin) of every frame, (L + 1, N): views
    G = chain.G.transpose(1, 2, 0, 3)
    # The rotations [axis; axis x (p - point)] first, so that one cross product serves all
    # three, then the translations [0; axis]. Xp: the x axis after the joint rotation (the
    # axis of a and alpha), from the chain's turned frames.
    cols = np.empty((len(COL_KINDS), 6, L, n))
    Xp = cols[1, :3]
    Xp[...] = chain.Gr.transpose(1, 2, 0, 3)[0]
    Z = cols[0, :3]
    Z[...] = G[2, :, :-1]
    cols[2, :3] = G[1, :, 1:]  # y after the link
    pc = p.T[:, None, :]  # (3, 1, N)
    lever = np.empty((3, 3, L, n))
    np.subtract(pc, G[3, :, :-1], out=lever[0])  # from the origin before the link
    np.subtract(pc, G[3, :, 1:], out=lever[1])  # from the origin after it
    lever[2] = lever[1]
    _cross_into(cols[:3, 3:], cols[:3, :3], lever, axis=1)
    cols[3:, :3] = 0.0
    cols[3, 3:] = Z
    cols[4, 3:] = Xp
    return cols


def _jacobian(
    structure: Structure,
    jacobian: tuple[str, ...],
    angles: dict[str, np.ndarray],
    chain: _ChainFrames,
    p: np.ndarray,
    closure_d: dict[str, np.ndarray],
    basis: dict[str, tuple[str, np.ndarray]],
    grav_Y: np.ndarray | None,
    out: np.ndarray | None = None,
    row_weights: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 6, len(jacobian)): the chain's screws (Eq. 9, `_chain_screws`), the base screws,
    and their combinations (`_jacobian_terms`): the gains' columns through their joint
    angles, the passive angles' share through the closure (closure_d: their derivatives
    (N, 2) by parameter name), summed by `_combine`.
    out: (len(jacobian), 6, N) memory to write it in (None: fresh); row_weights: (6, N)
    weights of its rows at each pose, which it is multiplied by (None: unweighted)."""
    n = p.shape[0]
    cols = _chain_screws(chain, p)
    terms = _jacobian_terms(structure, tuple(jacobian), tuple(closure_d))
    starts = np.searchsorted(terms[:, 0], np.arange(len(jacobian) + 1))
    D = np.stack(list(closure_d.values())) if closure_d else np.empty((0, n, 2))
    B = basis_rows(structure, basis, grav_Y, n)
    w = np.empty((0, n)) if row_weights is None else np.ascontiguousarray(row_weights)
    # J is written and kept parameter-major, (P, 6, N) in memory, each row a contiguous run of
    # N poses; the (N, 6, P) result is its transposed view (the normal equations read it as
    # the (P, 6 N) matrix it is, calib.fit.gauss_newton.dense_normals)
    Jt = np.empty((len(jacobian), 6, n)) if out is None else out
    _combine(cols, chain.base_screws, p, D, B, terms, starts, w, Jt)
    return Jt.transpose(2, 1, 0)


def basis_rows(
    structure: Structure,
    basis: dict[str, tuple[str, np.ndarray]],
    grav_Y: np.ndarray | None,
    n: int,
) -> np.ndarray:
    """(B, N) the factors `_jacobian_terms`' rows refer to, in its order: each compliance
    term's f (by gain), then the gravity regressor's columns (grav_Y (N, C), None: none)."""
    rows = [basis[t.gain][1] for t in structure.compliance]
    if grav_Y is not None:
        rows += list(grav_Y.T)
    return np.array(rows) if rows else np.empty((0, n))


def _combine(
    cols: np.ndarray,
    base: np.ndarray,
    p: np.ndarray,
    D: np.ndarray,
    basis: np.ndarray,
    terms: np.ndarray,
    starts: np.ndarray,
    w: np.ndarray,
    Jt: np.ndarray,
) -> None:
    """The Jacobian's columns as sums of screws times per-pose factors, written into Jt
    (P, 6, N) (any contents on entry), a term at a time: column j is the sum, in the table's
    order, of its rows starts[j]:starts[j + 1] of terms (T, 4) (column j, screw s, factors
    f1, f2; sorted by column), each f1 f2 times screw s at every pose, then times the row
    weights w (6, N) when w has rows (the weighted Jacobian; w (0, N): unweighted).

    A screw s < 5 L is the chain's cols[s // L, :, s % L] (`_chain_screws`); s = 5 L + b the
    base's b: base (6, 7) row b = [axis (3); point (3); 1 if it turns about the point else
    0], the screw [axis; axis x (p - point)] or [0; axis] at the probe points p (N, 3). A
    factor f < 2 K is the closure's derivative D[f // 2, :, f % 2] (D (K, N, 2)); f >= 2 K
    the row f - 2 K of basis (B, N) (compliance and gravity bases); -1 is 1."""
    L, n = cols.shape[2], cols.shape[3]
    factors = np.concatenate([D.transpose(0, 2, 1).reshape(-1, n), basis, np.ones((1, n))])
    screws = np.empty((len(base), 6, n))
    for b, row in enumerate(base):
        screws[b, :3] = row[:3, None]
        if row[6]:
            _cross_into(screws[b, 3:], row[:3, None], (p - row[3:6]).T, axis=0)
        else:
            screws[b, :3] = 0.0
            screws[b, 3:] = row[:3, None]
    Jt[...] = 0.0
    v, term = np.empty(n), np.empty((6, n))
    for j, s, f1, f2 in terms.tolist():
        screw = cols[s // L, :, s % L] if s < 5 * L else screws[s - 5 * L]
        if f1 < 0 and f2 < 0:  # factors of 1 (the last row): the screw itself, exactly
            Jt[j] += screw
            continue
        np.multiply(factors[f1], factors[f2], out=v)
        np.multiply(v, screw, out=term)
        Jt[j] += term
    if len(w):
        Jt *= w

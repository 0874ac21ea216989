"""The analytic Jacobian of `calib.robot.kinematics.evaluate`: the plan of columns per parameter
set (`_JacobianPlan`), the screws of the chain, the base columns and the derivatives through
the closures (planar four-bar and spatial). Split from calib.robot.kinematics (issue 27,
phase 2); `evaluate` calls `_jacobian` here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from calib.errors import CalibError
from calib.robot.description import KINDS
from calib.robot.structure import Structure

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


@dataclass(frozen=True)
class _JacobianPlan:
    """Where each requested column comes from (cached per structure and column list)."""

    direct_j: list[int]  # columns that are a chain screw of cols[k, :, l] ...
    direct_k: list[int]
    direct_l: list[int]
    zero_j: list[int]  # columns with no effect (passive offsets, off-chain d/alpha/beta)
    other: list[tuple[int, str]]  # compliance, gravity and base columns
    closure: list[tuple[int, str]]  # columns that also act through the loop closure

    @cached_property
    def _direct_rows(self) -> dict[tuple[int, ...], list[tuple[list[int], np.ndarray]]]:
        return {}

    def direct_rows(self, shape: tuple[int, ...]) -> list[tuple[list[int], np.ndarray]]:
        """The direct columns kind by kind: (their columns j, the rows of their screws in the
        screws (K, 6, L, N) as (K * 6 * L, N), six per column), for screws of `shape`."""
        cached = self._direct_rows.get(shape)
        if cached is None:
            L = shape[2]
            cached = []
            for k in sorted(set(self.direct_k)):
                sel = [i for i, kk in enumerate(self.direct_k) if kk == k]
                links = np.array([self.direct_l[i] for i in sel])
                idx = ((k * 6 + np.arange(6)) * L + links[:, None]).ravel()
                cached.append(([self.direct_j[i] for i in sel], idx))
            self._direct_rows[shape] = cached
        return cached


def _jacobian_plan(
    structure: Structure, names: tuple[str, ...], slot: dict[str, int]
) -> _JacobianPlan:
    cache = structure._plans
    key = tuple(names)
    if key in cache:
        return cache[key]
    index = structure.index()
    passive = {cl.name for cl in structure.all_links() if cl.source == "passive"}
    gains = {t.gain for t in structure.compliance}
    gcols = structure._gravity_columns
    loop: set[str] = set()
    cz = structure.closure
    if cz is not None:
        for name in (cz.upper_arm.name, cz.crank, cz.coupler, cz.lever):
            loop |= {f"{k}_{name}" for k in KINDS}
    plan = _JacobianPlan([], [], [], [], [], [])
    for j, pname in enumerate(names):
        if pname not in index:
            raise CalibError(f"unknown parameter {pname!r} for the {structure.kind} structure")
        kind, _, link = pname.rpartition("_")
        if pname in gains or pname in gcols or (link == "0" and structure.base):
            plan.other.append((j, pname))
            continue
        if pname in loop:
            plan.closure.append((j, pname))
        if (kind == "theta" and link in passive) or link not in slot:
            plan.zero_j.append(j)
        else:
            plan.direct_j.append(j)
            plan.direct_k.append(COL_KINDS.index(kind))
            plan.direct_l.append(slot[link])
    cache[key] = plan
    return plan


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
    at the probe point p (N, 3). Each component of each screw is a contiguous row of N values,
    so every product below runs over L * N numbers at once (with the components last, each
    numpy loop would run over 3)."""
    from calib.robot import kernels  # numba, loaded with the first evaluation

    L, n = chain.Gr.shape[0], chain.G.shape[-1]
    cols = np.empty((len(COL_KINDS), 6, L, n))
    kernels.screws(chain.G, chain.Gr, p, cols)
    return cols


def _base_column(
    axis: np.ndarray, point: np.ndarray | None, p: np.ndarray, out: np.ndarray
) -> None:
    """One base screw (6, N) into `out`: [0; axis] for a translation, [axis; axis x (p - o)]
    for a rotation about an axis through o; p (N, 3)."""
    if point is None:
        out[:3] = 0.0
        out[3:] = axis[:, None]
    else:
        out[:3] = axis[:, None]
        x, y, z = axis.tolist()
        S = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])  # skew(axis)
        np.matmul(S, (p - point).T, out=out[3:])  # axis x (p - point), one product


def _jacobian(
    structure: Structure,
    jacobian: tuple[str, ...],
    angles: dict[str, np.ndarray],
    chain: _ChainFrames,
    p: np.ndarray,
    closure_d: dict[str, np.ndarray],
    basis: dict[str, tuple[str, np.ndarray]],
    grav_Y: np.ndarray | None,
) -> np.ndarray:
    """(N, 6, len(jacobian)): the chain's screws (Eq. 9) gathered by the plan, the gains'
    columns through their joint angles, the base screws, and the passive angles' share through
    the closure (closure_d: their derivatives (N, 2) by parameter name), written column by
    column from the screws' component-major rows (`_jacobian_columns`)."""
    # the screws and the closure's share before J, so that their work is not on top of J
    cols = _chain_screws(chain, p)
    through = _through_closure(structure, cols, closure_d)
    # J is written and kept parameter-major, (P, 6, N) in memory, each row a contiguous run of
    # N poses; the (N, 6, P) result is its transposed view (the normal equations read it as
    # the (P, 6 N) matrix it is, calib.fit.gauss_newton.dense_normals)
    Jt = np.empty((len(jacobian), 6, p.shape[0]))
    J = Jt.transpose(2, 1, 0)
    _jacobian_columns(structure, jacobian, cols, through, p, chain, closure_d, basis, grav_Y, J)
    return J


def _through_closure(
    structure: Structure, cols: np.ndarray, closure_d: dict[str, np.ndarray]
) -> np.ndarray:
    """The passive angles' share (len(closure_d), 6, N) of every parameter that enters the
    closure, in closure_d's order, in one product: (coupler's theta screw) d coupler / d p +
    (lever's) d lever / d p; cols: the chain's screws (`_chain_screws`)."""
    n = cols.shape[-1]
    cz = structure.closure
    if not closure_d or cz is None:
        return np.empty((0, 6, n))
    slot = structure._slot
    theta_k = COL_KINDS.index("theta")
    D = np.stack(list(closure_d.values()))  # (keys, N, 2)
    c3, c4 = cols[theta_k, :, slot[cz.coupler]], cols[theta_k, :, slot[cz.lever]]
    return c3 * D[:, None, :, 0] + c4 * D[:, None, :, 1]


def _jacobian_columns(
    structure: Structure,
    jacobian: tuple[str, ...],
    cols: np.ndarray,
    through: np.ndarray,
    p: np.ndarray,
    chain: _ChainFrames,
    closure_d: dict[str, np.ndarray],
    basis: dict[str, tuple[str, np.ndarray]],
    grav_Y: np.ndarray | None,
    J: np.ndarray,
) -> None:
    """`_jacobian`'s columns into J (N, 6, len(jacobian)) from the chain's screws `cols`
    (`_chain_screws`) and the closure's share `through` (`_through_closure`), written through
    J's transposed view (len(jacobian), 6, N), in which the
    screws' rows are (no second Jacobian-sized array)."""
    n = p.shape[0]
    slot = structure._slot
    theta_k = COL_KINDS.index("theta")
    on_chain = slot
    zero6 = np.zeros((6, n))
    gcols = structure._gravity_columns

    closure_keys = {key: i for i, key in enumerate(closure_d)}

    angle_columns: dict[str, np.ndarray] = {}

    def angle_column(name: str) -> np.ndarray:
        """d pose / d (total joint angle of link `name`), through the closure if it enters it."""
        if name in angle_columns:
            return angle_columns[name]
        key = structure.keys[name]["theta"]
        col = cols[theta_k, :, slot[name]] if name in on_chain else zero6
        if key in closure_keys:
            col = col + through[closure_keys[key]]
        angle_columns[name] = col
        return col

    plan = _jacobian_plan(structure, jacobian, slot)
    Jc = J.transpose(2, 1, 0)
    rows = cols.reshape(-1, n)  # (K * 6 * L, N): row (k * 6 + r) * L + l
    for js, idx in plan.direct_rows(cols.shape):  # Eq. 9 columns, kind by kind (a gather of
        Jc[js] = np.take(rows, idx, axis=0).reshape(len(js), 6, n)  # all: a third of J more)
    Jc[plan.zero_j] = 0.0
    for j, pname in plan.other:
        if pname in basis:
            link, f = basis[pname]
            np.multiply(angle_column(link), f, out=Jc[j])
        elif pname in gcols:
            assert structure.gravity is not None and grav_Y is not None
            gk = gcols[pname]
            np.multiply(angle_column(structure.gravity.links[gk]), grav_Y[:, gk], out=Jc[j])
        else:
            axis, point = chain.base_axes[pname.rpartition("_")[0]]
            _base_column(axis, point, p, Jc[j])
    shared = [(j, closure_keys[pname]) for j, pname in plan.closure if pname in closure_keys]
    if shared:
        Jc[[j for j, _ in shared]] += through[[k for _, k in shared]]

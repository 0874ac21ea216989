"""The rows of a fit to reflector targets: `Rows` (one measured point or frame each, with its
configuration and target), `make_rows`, the gauge that fixes the nest's free frame
(`Gauge`, `choose_gauge`) and the first guesses of the targets' offsets and the tool
(`register_targets`, `tool_from_offsets`). Split from calib.fit.targets (issue 27, phase 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from calib.errors import CalibError
from calib.robot.transforms import (
    kabsch,
    transform_from_rt,
)

# components of each target's offset fixed by the SMR nest's gauge, by rank of its name
NEST_FIXED = ((True, True, True), (False, True, True), (False, False, True))


@dataclass(frozen=True)
class Rows:
    """What identify_targets fits: measurement rows, each of one target at one configuration.

    q (N, n) [rad]; positions (N, 3) [m]; rotations (N, 3, 3) (I where none); has_orientation
    (N,); target (N,) index into `names` (sorted); sigma (N, 6) [rad x3; m x3] per row and
    axis; labels: how messages name each row."""

    q: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    has_orientation: np.ndarray
    target: np.ndarray
    names: tuple[str, ...]
    sigma: np.ndarray
    labels: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def subset(self, idx: np.ndarray) -> Rows:
        return replace(
            self,
            q=self.q[idx],
            positions=self.positions[idx],
            rotations=self.rotations[idx],
            has_orientation=self.has_orientation[idx],
            target=self.target[idx],
            sigma=self.sigma[idx],
            labels=tuple(self.labels[i] for i in idx),
        )


def make_rows(
    q: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray | None = None,
    *,
    has_orientation: np.ndarray | None = None,
    target: list[str] | None = None,
    sigma: np.ndarray | None = None,
    sigma_pos: float = 5e-5,
    sigma_rot: float = math.radians(0.01),
    labels: list[str] | None = None,
) -> Rows:
    """Rows from arrays: target names per row (None: one probe), sigma (N, 6) or (N, 3)
    positions only, or the scalar defaults."""
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    P = np.asarray(positions, dtype=float)
    R = np.tile(np.eye(3), (n, 1, 1)) if rotations is None else np.asarray(rotations, float)
    h = (
        np.full(n, rotations is not None)
        if has_orientation is None
        else np.asarray(has_orientation, dtype=bool)
    )
    names_per_row = ["probe"] * n if target is None else [str(t) for t in target]
    names = tuple(sorted(set(names_per_row)))
    lookup = {nm: i for i, nm in enumerate(names)}
    idx = np.array([lookup[t] for t in names_per_row], dtype=int)
    s = np.empty((n, 6))
    s[:, :3] = sigma_rot
    s[:, 3:] = sigma_pos
    if sigma is not None:
        sig = np.asarray(sigma, dtype=float)
        if sig.shape == (n, 3):
            s[:, 3:] = sig
        elif sig.shape == (n, 6):
            s[:] = sig
        else:
            raise CalibError(f"sigma must have shape ({n}, 3) or ({n}, 6), got {sig.shape}")
    if not np.all((s > 0) & np.isfinite(s)):
        bad = int(np.flatnonzero(~np.all((s > 0) & np.isfinite(s), axis=1))[0])
        raise CalibError(f"{labels[bad] if labels else f'row {bad}'}: sigma must be positive")
    lab = tuple(labels) if labels is not None else tuple(f"pose {i}" for i in range(n))
    return Rows(q, P, R, h, idx, names, s, lab)


@dataclass(frozen=True)
class Gauge:
    """How the probe frame is fixed: `kind` "probe" (a 6-DoF target's frame) or "nest" (the
    SMRs'), `frame` the defining targets in order, `free` (T, 3) which offset components
    are parameters, `turns` (T,) which targets have a rotation of their own (the 6-DoF probes
    other than the frame's)."""

    kind: str
    frame: tuple[int, ...]
    free: np.ndarray
    turns: np.ndarray


def choose_gauge(rows: Rows, flange_offsets: np.ndarray | None = None) -> Gauge:
    """The gauge of the module docstring. flange_offsets (T, 3), when known, lets a target
    collinear with the first two be skipped for the third."""
    T = len(rows.names)
    six = orientation_targets(rows)
    free = np.ones((T, 3), dtype=bool)
    turns = np.zeros(T, dtype=bool)
    if six:  # the first 6-DoF probe's frame; every other one its full frame in it
        free[six[0]] = False
        turns[six[1:]] = True
        return Gauge("probe", (six[0],), free, turns)
    frame = [0]
    if T >= 2:
        frame.append(1)
    if T >= 3:
        third = 2
        if flange_offsets is not None:
            u = flange_offsets
            ex = u[1] - u[0]
            for k in range(2, T):
                if np.linalg.norm(np.cross(ex, u[k] - u[0])) > 1e-3 * float(ex @ ex):
                    third = k
                    break
            else:
                third = -1
        if third >= 0:
            frame.append(third)
    for rank, t in enumerate(frame):
        free[t] = ~np.array(NEST_FIXED[rank])
    return Gauge("nest", tuple(frame), free, turns)


def orientation_targets(rows: Rows) -> list[int]:
    """The targets (indices into rows.names) with an orientation in some row: 6-DoF probes."""
    return [
        t for t in range(len(rows.names)) if bool(np.any(rows.has_orientation[rows.target == t]))
    ]


def register_targets(
    flange: np.ndarray,
    rows: Rows,
    iterations: int = 50,
    tolerance: float = 1e-9,
    known: tuple[int, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """base_T and every target's offset u_t (T, 3) in the flange frame from positions alone:
    p_row ~ R_B (pF + RF u_t) + t_B. flange: (N, 4, 4) nominal flange poses of the rows.
    known: (target index, its offset (3,) [m]) as far as one target's offset is known (the
    probe frame's origin, FitOptions.tool_position): where the positions leave the offsets'
    and the base's translation undetermined (a flange the loops keep level), the solution
    with that target's offset nearest it."""
    RF, pF = flange[:, :3, :3], flange[:, :3, 3]
    T = len(rows.names)
    u = np.zeros((T, 3))
    B = kabsch(pF, rows.positions)
    for _ in range(iterations):
        previous = B
        t_B, u = _linear_offsets(B[:3, :3], RF, pF, rows.positions, rows.target, T, known)
        B = kabsch(pF + np.einsum("nij,nj->ni", RF, u[rows.target]), rows.positions)
        if np.abs(B - previous).max() < tolerance:
            break
    t_B, u = _linear_offsets(B[:3, :3], RF, pF, rows.positions, rows.target, T, known)
    return transform_from_rt(B[:3, :3], t_B), u


def _linear_offsets(
    R_B: np.ndarray,
    RF: np.ndarray,
    pF: np.ndarray,
    P: np.ndarray,
    target: np.ndarray,
    T: int,
    known: tuple[int, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares for t_B (3,) and u (T, 3) given R_B: rows [I, R_B RF_i] per target (a
    `known` target's offset moved to the right-hand side)."""
    n = P.shape[0]
    A = np.zeros((3 * n, 3 + 3 * T))
    A[:, :3] = np.tile(np.eye(3), (n, 1))
    # row i's block [R_B RF_i] in its target's columns: A as (n, 3, 1 + T, 3) blocks
    A.reshape(n, 3, 1 + T, 3)[np.arange(n), :, 1 + np.asarray(target), :] = R_B @ RF
    b = (P - pF @ R_B.T).reshape(-1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    if known is not None:  # move along the null space to the known offset
        k, u_k = known
        cols = slice(3 + 3 * k, 6 + 3 * k)
        _, sv, Vt = np.linalg.svd(A, full_matrices=False)
        V = Vt[sv < 1e-10 * sv[0]].T
        if V.shape[1]:
            c = np.linalg.lstsq(V[cols], np.asarray(u_k, float) - sol[cols], rcond=None)[0]
            sol = sol + V @ c
    return sol[:3], sol[3:].reshape(T, 3)


def tool_from_offsets(
    u: np.ndarray, gauge: Gauge, R_probe: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """tool_T (flange from probe frame) and the offsets o (T, 3) in it, from the flange-frame
    offsets u (T, 3): the gauge's frame. R_probe: a 6-DoF probe's rotation in the flange."""
    if gauge.kind == "probe":
        g = gauge.frame[0]
        R = np.eye(3) if R_probe is None else R_probe
        origin = u[g]
    else:
        origin = u[gauge.frame[0]]
        R = np.eye(3)
        if len(gauge.frame) >= 2:
            ex = u[gauge.frame[1]] - origin
            ex = ex / np.linalg.norm(ex)
            if len(gauge.frame) >= 3:
                ez = np.cross(ex, u[gauge.frame[2]] - origin)
            else:  # any perpendicular: the one closest to the flange's z
                ez = np.array([0.0, 0.0, 1.0]) - ex[2] * ex
                if np.linalg.norm(ez) < 1e-6:
                    ez = np.array([1.0, 0.0, 0.0]) - ex[0] * ex
            ez = ez / np.linalg.norm(ez)
            R = np.column_stack([ex, np.cross(ez, ex), ez])
    o = (u - origin) @ R
    o[~gauge.free] = 0.0
    return transform_from_rt(R, origin), o

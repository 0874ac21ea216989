"""`calib.robot.kinematics.evaluate` as one compiled pass over the poses
(`calib.robot.kernels_pose.evaluate`), where the kernels are in use
(`calib.robot.chain_batch.compiled`) and the structure is a chain with a planar loop or none:
the tables of that kernel, built once per structure (`plan`), its call (`run`), and the
evaluation's frames made only when read (`Deferred`; kinematics makes them on the numpy
code, `calib.robot.chain_batch`: a fit never reads them). kinematics calls this module, never
the other way round.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING

import numpy as np

from calib.robot.structure import BASE_KINDS, Structure

if TYPE_CHECKING:  # kinematics imports this module
    from calib.robot.kinematics import JointTerms

TURNED, DIRECT, COUPLER, LEVER = 0, 1, 2, 3  # `calib.robot.kernels_pose`'s row kinds
_BASE_NAMES = tuple(f"{k}_0" for k in BASE_KINDS)


def applies(structure: object) -> bool:
    """Whether `evaluate` here evaluates `structure`: a chain (`Structure`) whose loop, if any,
    is planar."""
    return type(structure) is Structure and (
        structure.closure is None or structure.closure_kind == "planar"
    )


class _Plan:
    """What the kernel takes of a structure, for joint terms with turned rows or without."""

    def __init__(self, structure: Structure, turned: np.ndarray | None) -> None:
        names = structure._link_names
        theta_keys = {name: key for _, name, key in structure._driven}
        cz = structure.closure
        passive = {} if cz is None else {cz.coupler: COUPLER, cz.lever: LEVER}
        turned_at = {} if turned is None else {int(i): j for j, i in enumerate(turned)}
        rows: list[tuple[int, int]] = []
        self.direct: list[str] = []  # the driven links whose cosines the kernel takes
        self.turned_keys: list[str] = []  # the theta errors of the turned links, in C's order
        for i, name in enumerate(names):
            if name in passive:
                rows.append((passive[name], 0))
            elif i in turned_at:
                rows.append((TURNED, turned_at[i]))
                self.turned_keys.append(theta_keys[name])
            else:
                rows.append((DIRECT, len(self.direct)))
                self.direct.append(name)
        self.rows = np.array(rows, dtype=np.int64)
        self.needed = frozenset(self.direct)  # the driven angles the kernel takes
        self.loop = np.zeros(8)
        self.closure_keys: tuple[str, ...] = ()
        if cz is not None:
            k = structure.keys
            ua, crank = cz.upper_arm.name, cz.crank
            self.loop_keys = [k[name]["a"] for name in (ua, crank, cz.coupler, cz.lever)]
            links = (cz.upper_arm, *(structure._by_name[x] for x in (crank, cz.coupler, cz.lever)))
            self.nominal_a = [cl.link.value("a") for cl in links]
            self.loop[4] = max(math.sin(cz.margin), 1e-9)
            self.loop[5], self.loop[6], self.loop[7] = names.index(ua), names.index(crank), 1.0
            self.closure_keys = (
                k[ua]["theta"], k[crank]["theta"], k[ua]["a"], k[crank]["a"],
                k[cz.coupler]["a"], k[cz.lever]["a"],
            )  # fmt: skip
        self.columns: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray]] = {}


def plan(structure: Structure, turned: Callable[[], np.ndarray] | None) -> _Plan:
    """The structure's plan for joint terms that turn the rows `turned()` gives
    (`calib.robot.kinematics._turned_rows`), or for none (None); made once, kept on the
    structure."""
    got = structure._fused.get(turned is not None)
    if not isinstance(got, _Plan):
        got = structure._fused[turned is not None] = _Plan(
            structure, None if turned is None else turned()
        )
    return got


def _columns(
    structure: Structure, plan: _Plan, names: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray]:
    got = plan.columns.get(names)
    if got is None:
        from calib.robot.jacobian import _jacobian_terms

        terms = _jacobian_terms(structure, names, plan.closure_keys)
        starts = np.searchsorted(terms[:, 0], np.arange(len(names) + 1)).astype(np.int64)
        got = plan.columns[names] = (np.ascontiguousarray(terms), starts)
    return got


def run(
    structure: Structure,
    plan: _Plan,
    n: int,
    angles: dict[str, np.ndarray],
    e: dict[str, float],
    terms: JointTerms | None,
    values: np.ndarray,
    base_T: np.ndarray,
    tool_T: np.ndarray,
    jacobian: tuple[str, ...] | None,
    basis: dict[str, tuple[str, np.ndarray]],
    grav_Y: np.ndarray | None,
    out: np.ndarray | None,
    row_weights: np.ndarray | None,
    times: np.ndarray | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray | None, np.ndarray | None] | None:
    """The poses (N, 4, 4), passive angles by name, Jacobian (N, 6, P) or None and J^T
    times (P,) or None of `calib.robot.kinematics.evaluate` at n poses from its stages'
    inputs: the driven angles of the links the plan takes the cosines of (`_Plan.needed`),
    the joint terms, the links' values (`_link_values`); with `times` (6, N) J^T times
    instead of the Jacobian (which is then None); or None where the four-bar finds a pose
    folded flat or a loop that cannot close (the caller's numpy code then raises the error
    that names the pose), or where `out` is not contiguous memory."""
    from calib.robot import kernels_pose
    from calib.robot.jacobian import basis_rows

    if out is not None and not out.flags.c_contiguous:
        return None
    if terms is not None and terms.trig is not None and plan.turned_keys:
        C, S = terms.trig[1], terms.trig[2]
        t = np.array([e.get(key, 0.0) for key in plan.turned_keys])
        rot = np.ascontiguousarray(np.stack([np.cos(t), np.sin(t)], axis=1).reshape(-1, 2))
    else:
        C = S = np.empty((0, n))
        rot = np.empty((0, 2))
    A = np.array([angles[name] for name in plan.direct]).reshape(len(plan.direct), n)
    loop = plan.loop
    if structure.closure is not None:
        loop = loop.copy()
        loop[:4] = [a + e.get(key, 0.0) for a, key in zip(plan.nominal_a, plan.loop_keys)]
    base_e = np.array([e.get(k, 0.0) for k in _BASE_NAMES])
    mode, u, g = kernels_pose.POSES, np.empty((6, 0)), np.empty(0)
    if jacobian is not None and times is not None:
        mode, u, g = kernels_pose.TIMES, np.ascontiguousarray(times), np.empty(len(jacobian))
        table, starts = _columns(structure, plan, tuple(jacobian))
        B = basis_rows(structure, basis, grav_Y, n)
        w, Jt = np.empty((0, n)), np.empty((0, 6, n))
    elif jacobian is not None:
        mode = kernels_pose.JACOBIAN
        table, starts, B, w, Jt = _jacobian_inputs(
            structure, plan, jacobian, basis, grav_Y, out, row_weights, n
        )  # fmt: skip
    else:
        table, starts = np.empty((0, 4), np.int64), np.zeros(1, np.int64)
        B, w, Jt = np.empty((0, n)), np.empty((0, n)), np.empty((0, 6, n))
    poses, passive = np.empty((n, 4, 4)), np.empty((2, n))
    status = kernels_pose.evaluate(
        plan.rows, C, S, rot, A, loop, values, np.ascontiguousarray(base_T), base_e,
        np.ascontiguousarray(tool_T), table, starts, B, w, mode, poses.reshape(n, 16),
        passive, Jt.reshape(Jt.shape[0] * 6, n), u, g,
    )  # fmt: skip
    if status:
        return None
    cz = structure.closure
    loop_angles = {} if cz is None else {cz.coupler: passive[0], cz.lever: passive[1]}
    J = Jt.transpose(2, 1, 0) if mode == kernels_pose.JACOBIAN else None
    return poses, loop_angles, J, g if mode == kernels_pose.TIMES else None


def _jacobian_inputs(
    structure: Structure, plan: _Plan, jacobian: tuple[str, ...],
    basis: dict[str, tuple[str, np.ndarray]], grav_Y: np.ndarray | None,
    out: np.ndarray | None, row_weights: np.ndarray | None, n: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The kernel's Jacobian inputs: `calib.robot.jacobian._combine`'s terms and starts, its
    basis rows (the compliance terms' factors, then the gravity regressor's columns), the row
    weights (6, N; ones for the unweighted Jacobian, the same numbers) and the memory Jt (P,
    6, N) it writes in."""
    from calib.robot.jacobian import basis_rows

    table, starts = _columns(structure, plan, tuple(jacobian))
    B = basis_rows(structure, basis, grav_Y, n)
    w = np.ones((6, n)) if row_weights is None else np.ascontiguousarray(row_weights)
    Jt = np.empty((len(jacobian), 6, n)) if out is None else out
    return table, starts, B, w, Jt


class Deferred(Mapping[str, np.ndarray]):
    """`Evaluation.frames` (name -> (N, 4, 4)) evaluated on the numpy code when first read
    (`make`): their names are known before."""

    def __init__(self, structure: Structure, make: Callable[[], Mapping[str, np.ndarray]]) -> None:
        cz = structure.closure
        self._names = ["0", *(cl.name for cl in structure.chain)]
        if cz is not None:
            self._names.append(cz.upper_arm.name)
        self._make = make
        self._got: Mapping[str, np.ndarray] | None = None

    def _all(self) -> Mapping[str, np.ndarray]:
        if self._got is None:
            self._got = self._make()
        return self._got

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._names:
            raise KeyError(key)
        return self._all()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

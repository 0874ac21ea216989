"""`calib.robot.kinematics.evaluate` as one compiled pass over the poses
(`calib.robot.kernels_pose.evaluate`), where the kernels are in use
(`calib.robot.chain_batch.compiled`) and the structure is a chain with a planar loop or none:
the tables of that kernel, built once per structure (`plan`), its call (`run`), and the
evaluation's frames and passive angles made only when read (`Deferred`: kinematics makes the
frames on the numpy code, `calib.robot.chain_batch`; `_loop_angles`: the angles of the
kernel's cosines and sines; a fit reads neither). kinematics calls this module, never the
other way round.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from calib.robot.structure import BASE_KINDS, ChainLink, Structure, link_values

if TYPE_CHECKING:  # kinematics imports this module
    from calib.robot.kinematics import JointTerms

TURNED, DIRECT, COUPLER, LEVER, CONSTANT = 0, 1, 2, 3, 4  # `kernels_pose`'s row kinds
_BASE_NAMES = tuple(f"{k}_0" for k in BASE_KINDS)
FIXED_KEPT = 4  # parameter vectors whose `Fixed` a plan keeps (a fit's passes alternate 2 or 3)
_NONE = (np.empty((6, 0)), np.empty(0), np.empty((0, 4), np.int64), np.zeros(1, np.int64))


class Fixed(NamedTuple):
    """The kernel's inputs that depend on the parameters alone, not on the poses: the links'
    values (4, R) (`calib.robot.structure.link_values`), each turned row's (cos t, sin t) of
    its theta error t (k, 2), the loop's lengths and rows (8,), the base's errors (6,)."""

    values: np.ndarray
    rot: np.ndarray
    loop: np.ndarray
    base_e: np.ndarray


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
        # (link, name, theta's name) of each of them, in that order (`Structure._driven`'s)
        self.direct_links: list[tuple[ChainLink, str, str]] = []
        driven = {d[1]: d for d in structure._driven}
        self.turned_keys: list[str] = []  # the theta errors of the turned links, in C's order
        for i, name in enumerate(names):
            if name in passive:
                rows.append((passive[name], 0))
            elif i in turned_at:  # (CONSTANT: a commanded angle without a joint, the same at
                # every pose: `kinematics._commanded_trig` repeats one pose's cosine and sine)
                rows.append((TURNED if driven[name][0].coeffs else CONSTANT, turned_at[i]))
                self.turned_keys.append(theta_keys[name])
            else:
                rows.append((DIRECT, len(self.direct)))
                self.direct.append(name)
                self.direct_links.append(driven[name])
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
        self.frame_names = ("0", *(cl.name for cl in structure.chain)) + (
            () if cz is None else (cz.upper_arm.name,)
        )  # `Deferred`'s
        self.kept: dict[tuple[tuple[str, ...], bytes], Fixed] = {}

    def fixed(self, structure: Structure, e: dict[str, float]) -> Fixed:
        """The kernel's parameter-only inputs at errors e (`Fixed`), made once per parameter
        vector: kept for the last FIXED_KEPT vectors by their names and their values' bits
        (-0.0 is not 0.0 there), since a fit's chunks are evaluated at the same vector."""
        try:
            key = (tuple(e), np.fromiter(e.values(), float, len(e)).tobytes())
        except (TypeError, ValueError):  # values that are not numbers: made anew, not kept
            return self._make_fixed(structure, e)
        got = self.kept.get(key)
        if got is None:
            got = self._make_fixed(structure, e)
            if len(self.kept) >= FIXED_KEPT:  # (one call: atomic where threads share the plan)
                self.kept.clear()
            self.kept[key] = got
        return got

    def _make_fixed(self, structure: Structure, e: dict[str, float]) -> Fixed:
        t = np.array([e.get(key, 0.0) for key in self.turned_keys])
        rot = np.ascontiguousarray(np.stack([np.cos(t), np.sin(t)], axis=1).reshape(-1, 2))
        loop = self.loop
        if structure.closure is not None:
            loop = loop.copy()
            loop[:4] = [a + e.get(key, 0.0) for a, key in zip(self.nominal_a, self.loop_keys)]
        base_e = np.array([e.get(k, 0.0) for k in _BASE_NAMES])
        return Fixed(link_values(structure, e), rot, loop, base_e)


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


class Prepared(NamedTuple):
    """What `run` takes of one parameter vector, pair of frames and list of Jacobian columns,
    whatever the poses (`prepare`): the plan, the parameters' share, the frames as contiguous
    memory, the columns' names (None: no Jacobian), their term table and starts."""

    plan: _Plan
    fixed: Fixed
    base_T: np.ndarray
    tool_T: np.ndarray
    jacobian: tuple[str, ...] | None
    table: np.ndarray
    starts: np.ndarray


def prepare(
    structure: Structure, turned: Callable[[], np.ndarray] | None, e: dict[str, float],
    base_T: np.ndarray, tool_T: np.ndarray, jacobian: tuple[str, ...] | None,
) -> Prepared:  # fmt: skip
    """`run`'s inputs at errors e that no pose changes, for joint terms that turn the rows
    `turned()` gives or for none (`plan`): made once per pass of a chunked fit over its
    chunks (`calib.robot.kinematics.Evaluator`), once per call of `evaluate`."""
    p = plan(structure, turned)
    table, starts = (_NONE[2], _NONE[3]) if jacobian is None else _columns(structure, p, jacobian)
    return Prepared(
        p, p.fixed(structure, e), np.ascontiguousarray(base_T), np.ascontiguousarray(tool_T),
        jacobian, table, starts,
    )  # fmt: skip


def run(
    structure: Structure,
    prep: Prepared,
    A: np.ndarray,
    terms: JointTerms | None,
    basis: dict[str, tuple[str, np.ndarray]],
    grav_Y: np.ndarray | None,
    out: np.ndarray | None,
    row_weights: np.ndarray | None,
    times: np.ndarray | None = None,
) -> tuple[np.ndarray, Deferred, np.ndarray | None, np.ndarray | None] | None:
    """The poses (N, 4, 4), passive angles by name (`_loop_angles`), Jacobian (N, 6, P) or
    None and J^T times (P,) or None of `calib.robot.kinematics.evaluate` at N poses from its
    stages' inputs: the angles A (k, N) of the links the plan takes the cosines of
    (`_Plan.direct`), what no pose changes (`prepare`: the parameters' share, the frames, the
    columns), the joint terms; with `times` (6, N) J^T times instead of the Jacobian (which
    is then None); or None where the four-bar finds a pose
    folded flat or a loop that cannot close (the caller's numpy code then raises the error
    that names the pose), or where `out` is not contiguous memory."""
    from calib.robot import kernels_pose

    if out is not None and not out.flags.c_contiguous:
        return None
    n = A.shape[1]
    plan, fixed, jacobian = prep.plan, prep.fixed, prep.jacobian
    if terms is not None and terms.trig is not None and plan.turned_keys:
        C, S, rot = terms.trig[1], terms.trig[2], fixed.rot
    else:
        C = S = np.empty((0, n))
        rot = np.empty((0, 2))
    u, g, table, starts = _NONE[0], _NONE[1], prep.table, prep.starts
    if jacobian is None:
        mode, B, w, Jt = kernels_pose.POSES, np.empty((0, n)), np.empty((0, n)), np.empty((0, 6, n))
    else:
        B = _basis(structure, terms, basis, grav_Y, n)
        if times is not None:
            mode, u, g = kernels_pose.TIMES, np.ascontiguousarray(times), np.empty(len(jacobian))
            w, Jt = np.empty((0, n)), np.empty((0, 6, n))
        else:
            mode = kernels_pose.JACOBIAN
            w = np.ones((6, n)) if row_weights is None else np.ascontiguousarray(row_weights)
            Jt = np.empty((len(jacobian), 6, n)) if out is None else out
    poses, passive = np.empty((n, 4, 4)), np.empty((4, n))
    status = kernels_pose.evaluate(
        plan.rows, C, S, rot, A, fixed.loop, fixed.values, prep.base_T, fixed.base_e,
        prep.tool_T, table, starts, B, w, mode, poses.reshape(n, 16), passive,
        Jt.reshape(Jt.shape[0] * 6, n), u, g,
    )  # fmt: skip
    if status:
        return None
    cz = structure.closure
    loop_angles = _loop_angles(() if cz is None else (cz.coupler, cz.lever), passive)
    J = Jt.transpose(2, 1, 0) if mode == kernels_pose.JACOBIAN else None
    return poses, loop_angles, J, g if mode == kernels_pose.TIMES else None


def _basis(
    structure: Structure, terms: JointTerms | None, basis: dict[str, tuple[str, np.ndarray]],
    grav_Y: np.ndarray | None, n: int,
) -> np.ndarray:  # fmt: skip
    """The kernel's basis rows (`calib.robot.jacobian.basis_rows`: the compliance terms'
    factors, then the gravity regressor's columns): the joint terms' stacked factors
    (`JointTerms.basis`, made once per chunk) where there is no regressor, else stacked here.
    (Where two terms share a gain, basis_rows has the last one's f in both rows, the stacked
    factors each term's own: the kernel reads only the last one's row, `_jacobian_terms`.)"""
    if grav_Y is None and terms is not None and terms.basis is not None:
        return terms.basis
    from calib.robot.jacobian import basis_rows

    return basis_rows(structure, basis, grav_Y, n)


def _loop_angles(names: tuple[str, ...], trig: np.ndarray) -> Deferred:
    """`Evaluation.passive` of the compiled pass: the loop's coupler and lever angles (names,
    none without a loop) [rad], taken of the kernel's cosines and sines `trig` (4, N) when
    first read (`kernels_pose.passive_angles`, the atan2 the kernel no longer calls)."""

    def angles() -> dict[str, np.ndarray]:
        from calib.robot import kernels_pose

        out = np.empty((2, trig.shape[1]))
        kernels_pose.passive_angles(trig, out)
        return dict(zip(names, out, strict=True))

    return Deferred(names, angles)


class Deferred(Mapping[str, np.ndarray]):
    """Arrays by name made when first read (`make`), their names known before:
    `Evaluation.frames` (name -> (N, 4, 4), on the numpy code) and the compiled pass's passive
    angles (`_loop_angles`)."""

    def __init__(
        self, names: tuple[str, ...], make: Callable[[], Mapping[str, np.ndarray]]
    ) -> None:
        self._names = names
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

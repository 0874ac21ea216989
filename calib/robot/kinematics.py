"""Forward kinematics and its exact parameter Jacobian, vectorised over N poses.

A `Structure` is the kinematic skeleton a model sees: a chain of DH/Hayati links (Eq. 7) from
the measurement frame to the probe, where each link's joint angle is an actuated variable, a
linear combination of them (the serial model's virtual joint 3), a constant, or a passive angle
from the planar four-bar closure of the parallelogram (Sec. 2.2, Appendix A1).

Every candidate error parameter of the structure (5 per link, 6 of the base, the compliance
gains) has a Jacobian column. The columns are Eq. 9 evaluated at the current (not the nominal)
frames, and the passive-angle sensitivities come from the implicit-function theorem on the exact
closure at the current lengths and angles; at zero error they reduce to the paper's Eq. 16-19.
So the Jacobian is the exact derivative of the exact model, which is what the finite-difference
tests check and what keeps Gauss-Newton quadratic.

Pose vector convention (Eq. 8): rows [rotation (3); position (3)], both in the measurement
frame; the rotation row is the small rotation w with R' = (I + [w]x) R.

The structures live in calib.robot.structure, the Jacobian's columns in calib.robot.jacobian
(`evaluate` calls its `_jacobian`); this module is `evaluate` and its stages.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from calib.errors import CalibError
from calib.robot import chain_batch, fused
from calib.robot.four_bar import LinkValues, solve_closure, solve_spatial_closure
from calib.robot.jacobian import _cross_into, _jacobian, _spatial_closure_derivatives
from calib.robot.structure import BASE_KINDS, ChainLink, Structure, link_values

# moved to calib.robot.structure (issue 27, phase 2), importable from here for one release
from calib.robot.structure import Closure as Closure
from calib.robot.structure import ComplianceTerm as ComplianceTerm
from calib.robot.structure import DeflectionModel as DeflectionModel
from calib.robot.structure import parallelogram_structure as parallelogram_structure
from calib.robot.structure import serial_structure as serial_structure
from calib.robot.structure import transmission_terms as transmission_terms
from calib.robot.structure import weight_carrying_links as weight_carrying_links


@dataclass(frozen=True)
class Evaluation:
    """Forward kinematics of a structure at N poses.

    poses: (N, 4, 4) probe in the measurement frame. frames: name -> (N, 4, 4) link frames
    (including "0", the base, and the upper arm). passive: name -> (N,) passive angles [rad].
    jacobian: (N, 6, P) for the requested parameter names, rows [rotation; position].
    times: J^T u (P,) where `evaluate` was given u (`times`; the jacobian is then None).
    """

    poses: np.ndarray
    frames: Mapping[str, np.ndarray]
    passive: Mapping[str, np.ndarray]
    jacobian: np.ndarray | None
    times: np.ndarray | None = None


def reframe(
    poses: np.ndarray, jacobian: np.ndarray, base_T: np.ndarray, tool_T: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Poses and Jacobian evaluated with identity base and tool frames, re-expressed for
    `base_T @ pose @ tool_T`: the twists rotate with the base frame and the probe point moves
    by the tool offset. (N, 4, 4), (N, 6, P) -> the same shapes."""
    R_B = base_T[:3, :3]
    r = poses[:, :3, :3] @ tool_T[:3, 3]  # flange-to-probe offset in the base frame, (N, 3)
    w = jacobian[:, :3, :]  # (N, 3, P): each component a contiguous (N, P) row block
    v = np.empty_like(w)  # w x r + v
    _cross_into(v, w, r[:, :, None], axis=1)
    v += jacobian[:, 3:, :]
    J = np.empty_like(jacobian)
    np.matmul(R_B, w, out=J[:, :3, :])
    np.matmul(R_B, v, out=J[:, 3:, :])
    return base_T @ poses @ tool_T, J


def _base_transform(T: np.ndarray, e: dict[str, float]) -> tuple[np.ndarray, dict[str, tuple]]:
    """base_T Tx(a0) Ty(b0) Rx(alpha0) Ry(beta0) Rz(theta0) Tz(d0) and the axes for the
    Jacobian: each base parameter's (direction, point or None)."""
    from calib.robot.transforms import rot_x, rot_y, rot_z

    R0 = T[:3, :3]
    o = T[:3, 3] + R0[:, 0] * e["a"] + R0[:, 1] * e["b"]
    Ra = R0 @ rot_x(e["alpha"])
    Rb = Ra @ rot_y(e["beta"])
    out = np.eye(4)
    out[:3, :3] = Rb @ rot_z(e["theta"])
    out[:3, 3] = o + Rb[:, 2] * e["d"]
    axes = {
        "a": (R0[:, 0], None),
        "b": (R0[:, 1], None),
        "alpha": (R0[:, 0], o),
        "beta": (Ra[:, 1], o),
        "theta": (Rb[:, 2], o),
        "d": (Rb[:, 2], None),
    }
    return out, axes


class JointTerms(NamedTuple):
    """What an evaluation takes from the joints q (N, n_joints) [rad] alone, whatever the
    parameters: each driven link's commanded angle (N,) [rad] (the joint map's angle plus the
    nominal theta, before theta errors and deflections) and each compliance term's basis f
    (N,), in `structure.compliance` order. A fit evaluates the same poses at every iteration:
    `joint_terms` computes these once and `evaluate(..., terms=)` takes them instead of q's
    products and cosines anew (with the same numbers, so the same results)."""

    q: np.ndarray
    commanded: dict[str, np.ndarray]
    factors: tuple[np.ndarray, ...]
    # the cosines and sines (k, N) of the commanded angles of the chain's links (rows (k,) of
    # `Structure._link_names`) whose angle is the commanded one plus a constant, their theta
    # error (no deflection): `evaluate` turns them by it with one rotation instead of taking
    # the cosine and sine of the sum at every pose (issue 29); None: taken anew
    trig: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    # the factors stacked (K, N), which `factors` are the rows of (the compiled pass's basis
    # rows, `calib.robot.fused._basis`: stacked once per chunk); None where there are none
    basis: np.ndarray | None = None


def joint_terms(structure: Structure, q: npt.ArrayLike) -> JointTerms:
    """The parameter-independent terms of `evaluate` at joints q (N, n_joints) [rad]."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    driven = [cl for cl in structure.all_links() if cl.source != "passive"]
    commanded = {cl.name: _commanded(cl, q) for cl in driven}
    trig = None
    if isinstance(structure, Structure):  # a double loop's structure has its own kinematics
        rows = _turned_rows(structure)
        fixed = {cl.name for cl in driven if not cl.coeffs}
        names = [structure._link_names[i] for i in rows]
        trig = (rows, *_commanded_trig(names, commanded, fixed, q.shape[0]))
    basis = np.empty((len(structure.compliance), q.shape[0])) if structure.compliance else None
    factors = _compliance_factors(structure, q, basis)
    return JointTerms(q, commanded, factors, trig, basis)


def _commanded_trig(
    names: list[str], commanded: dict[str, np.ndarray], fixed: set[str], n: int
) -> tuple[np.ndarray, np.ndarray]:
    """The cosines and sines (k, N) of the commanded angles of the links `names`; those of
    the `fixed` links (a constant angle: the Smart H4's links 3 and 7, 4 of its 12
    transcendental calls per pose here) taken of one pose's angle and repeated, the same
    numbers as of every pose's (issue 29)."""
    cos, sin = np.empty((len(names), n)), np.empty((len(names), n))
    varying = [j for j, m in enumerate(names) if m not in fixed]
    constant = [j for j, m in enumerate(names) if m in fixed]
    for rows, first in ((varying, n), (constant, 1)):
        if rows:
            th = np.array([commanded[names[j]][:first] for j in rows])
            cos[rows], sin[rows] = np.cos(th), np.sin(th)
    return cos, sin


def _turned_rows(structure: Structure) -> np.ndarray:
    """The rows of `Structure._link_names` whose joint angle is the commanded one plus the
    link's theta error alone: driven links without a compliance or gravity deflection."""
    deflected = {t.link for t in structure.compliance}
    if structure.gravity is not None:
        deflected |= set(structure.gravity.links)
    driven = {name for _, name, _ in structure._driven}
    names = structure._link_names
    return np.array([i for i, n in enumerate(names) if n in driven and n not in deflected], int)


def _angle_trig(
    structure: Structure, angles: dict[str, np.ndarray], e: dict[str, float],
    terms: JointTerms | None,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The cosines and sines (L, N) of the chain's joint angles (`Structure._link_names`'
    order). The links of `terms.trig` turn their commanded angle's cosine and sine by their
    theta error t: cos(c + t) = cos c cos t - sin c sin t, sin(c + t) = sin c cos t + cos c sin
    t (the cosine of the sum to rounding); the others (passive, deflected) are taken at every
    pose."""
    names = structure._link_names
    trig = None if terms is None else terms.trig
    if trig is None:
        th = np.array([angles[name] for name in names])
        return np.cos(th), np.sin(th)
    rows, C, S = trig
    n = C.shape[1] if C.size else len(angles[names[0]])
    cos, sin = np.empty((len(names), n)), np.empty((len(names), n))
    direct = [i for i in range(len(names)) if i not in set(rows.tolist())]
    if direct:
        th = np.array([angles[names[i]] for i in direct])
        cos[direct], sin[direct] = np.cos(th), np.sin(th)
    if len(rows):
        theta_keys = {name: key for _, name, key in structure._driven}
        t = np.array([e.get(theta_keys[names[i]], 0.0) for i in rows])
        ct, st = np.cos(t)[:, None], np.sin(t)[:, None]
        cos[rows] = C * ct - S * st
        sin[rows] = S * ct + C * st
    return cos, sin


def _commanded(cl: ChainLink, q: np.ndarray) -> np.ndarray:
    """Link `cl`'s commanded angle (N,) [rad]: through the joint map, plus its nominal theta."""
    if cl.coeffs:
        angle = q @ np.asarray(cl.coeffs)
        angle += cl.link.theta + cl.offset
        return angle
    return np.full(q.shape[0], cl.link.theta)


def compliance_factor(
    term: ComplianceTerm, q: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """A compliance term's f(c . q + c0) (N,) at joints q (N, n_joints) [rad], f its cos or
    sin (a double loop's deflection terms have the same fields); out: (N,) memory it is
    written in (None: fresh)."""
    arg = q @ np.asarray(term.coeffs) + term.offset
    return np.cos(arg, out=out) if term.func == "cos" else np.sin(arg, out=out)


def _compliance_factors(
    structure: Structure, q: np.ndarray, out: np.ndarray | None = None
) -> tuple[np.ndarray, ...]:
    """Each compliance term's f(c . q + c0) (N,), in `structure.compliance` order; out: (K, N)
    memory whose rows they are written in (`JointTerms.basis`), None: fresh."""
    rows = [None] * len(structure.compliance) if out is None else list(out)
    return tuple(compliance_factor(t, q, row) for t, row in zip(structure.compliance, rows))


def _deflections(
    structure: Structure,
    q: np.ndarray,
    e: dict[str, float],
    need_gravity_basis: bool = False,
    factors: tuple[np.ndarray, ...] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, tuple[str, np.ndarray]], np.ndarray | None]:
    """Joint deflections by link (N,) [rad] from the compliance terms and the gravity model,
    the compliance bases by gain (link, f (N,)), and the gravity regressor (N, C) when it was
    computed (asked for, or some gravity parameter is non-zero). factors: the compliance
    terms' f at q (`JointTerms.factors`), None: computed here."""
    deflection: dict[str, np.ndarray] = {}
    basis: dict[str, tuple[str, np.ndarray]] = {}
    if factors is None:
        factors = _compliance_factors(structure, q)
    for term, f in zip(structure.compliance, factors):
        basis[term.gain] = (term.link, f)
        deflection[term.link] = deflection.get(term.link, 0.0) + e.get(term.gain, 0.0) * f
    Y = None
    g = structure.gravity
    if g is not None:
        x = np.array([e.get(name, 0.0) for name in g.gains])
        if need_gravity_basis or np.any(x):
            Y = g.basis(q)
            for link, cols in structure._gravity_by_link.items():
                deflection[link] = deflection.get(link, 0.0) + Y[:, cols] @ x[cols]
    return deflection, basis, Y


def joint_deflections(
    structure: Structure, q: npt.ArrayLike, errors: dict[str, float] | None = None
) -> dict[str, np.ndarray]:
    """Deflection (N,) [rad] added to each compliant link's joint angle at joints q (N, n)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    return _deflections(structure, q, errors or {})[0]


def evaluate(
    structure: Structure,
    q: npt.ArrayLike,
    errors: dict[str, float] | None = None,
    *,
    base_T: np.ndarray | None = None,
    tool_T: np.ndarray | None = None,
    jacobian: tuple[str, ...] | None = None,
    terms: JointTerms | None = None,
    out: np.ndarray | None = None,
    row_weights: np.ndarray | None = None,
    times: np.ndarray | None = None,
) -> Evaluation:
    """Probe poses of `structure` at joint values q (N, n_joints) [rad].

    errors: deviations from nominal by parameter name (SI); names not given are 0.
    base_T: measurement-from-robot-base transform before the base parameters (4x4);
    tool_T: last-frame-from-probe transform (4x4). jacobian: parameter names for the columns.
    terms: `joint_terms(structure, q)` of this very q, for evaluations of the same poses at
    many parameter vectors (None: computed here). out: (P, 6, N) memory the Jacobian is
    written in, parameter-major (the result's jacobian is its (N, 6, P) view; None: fresh
    memory); row_weights: (6, N) weights the Jacobian's rows at each pose are multiplied by
    (the fit's weighted Jacobian, written in one pass; None: unweighted). times: (6, N) u,
    with `jacobian`: the result has J^T u (`Evaluation.times`, the sum over poses and rows of
    J times u) of the unweighted J (u carries the weights) and no Jacobian; on the one
    compiled pass the Jacobian is not written (out unused), elsewhere it is, then multiplied.

    The stages: the joints' deflections (`_deflections`), the driven links' angles
    (`_driven_angles`), the loop's passive angles (`_close_loop`), the frames of the chain
    (`_chain_frames`), then, if asked, the Jacobian (`_jacobian`). (An `Evaluator` of these
    errors, frames and columns, called once.)
    """
    return Evaluator(structure, errors, base_T, tool_T, jacobian)(
        q, terms, out=out, row_weights=row_weights, times=times
    )


class Evaluator:
    """`evaluate` of `structure` at one parameter vector, pair of frames and list of columns,
    for many sets of poses: a chunked fit's pass over its chunks (issue 29). What no pose
    changes is made once (the parameters' check, the frames, the compiled pass's parameter
    share and the Jacobian's term table: `fused.prepare`); each call `(q, terms, out=,
    row_weights=, times=)` is `evaluate(structure, q, errors, base_T=, tool_T=, jacobian=,
    terms=, out=, row_weights=, times=)`, the same numbers."""

    def __init__(
        self, structure: Structure, errors: dict[str, float] | None,
        base_T: np.ndarray | None, tool_T: np.ndarray | None, jacobian: tuple[str, ...] | None,
    ) -> None:  # fmt: skip
        self.structure, self.errors, self.jacobian = structure, errors, jacobian
        self.given = (base_T, tool_T)  # (as given: a structure that evaluates itself takes them)
        self.own = getattr(structure, "evaluate_own", None)
        if self.own is not None:  # a structure that closes its loops itself (double_loop)
            return
        self.e = errors or {}
        _check_parameters(structure, self.e)
        self.base_T = np.eye(4) if base_T is None else np.asarray(base_T, dtype=float)
        self.tool_T = np.eye(4) if tool_T is None else np.asarray(tool_T, dtype=float)
        gcols = structure._gravity_columns
        self.need_gravity = jacobian is not None and not gcols.keys().isdisjoint(jacobian)
        self.compiled = chain_batch.compiled() and fused.applies(structure)
        self._prepared: dict[bool, fused.Prepared] = {}  # by whether the terms turn rows

    def _prepare(self, turned: bool) -> fused.Prepared:
        got = self._prepared.get(turned)
        if got is None:
            s, cols = self.structure, None if self.jacobian is None else tuple(self.jacobian)
            rows = (lambda: _turned_rows(s)) if turned else None
            got = fused.prepare(s, rows, self.e, self.base_T, self.tool_T, cols)
            self._prepared[turned] = got
        return got

    def __call__(
        self, q: npt.ArrayLike, terms: JointTerms | None = None, *,
        out: np.ndarray | None = None, row_weights: np.ndarray | None = None,
        times: np.ndarray | None = None,
    ) -> Evaluation:  # fmt: skip
        """The evaluation at joints q; terms, out, row_weights, times as `evaluate`'s."""
        if times is not None:
            row_weights = None  # J^T u of the unweighted Jacobian: u carries the weights
        structure, jacobian = self.structure, self.jacobian
        if self.own is not None:
            base_T, tool_T = self.given
            ev = self.own(q, self.errors, base_T=base_T, tool_T=tool_T, jacobian=jacobian)
            return _with_times(_written(ev, out, row_weights), times)
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if terms is not None and terms.q is not q:
            raise CalibError("evaluate: terms are joint_terms() of other joints than q")
        e, base_T, tool_T, want = self.e, self.base_T, self.tool_T, jacobian is not None
        factors, commanded = (None, None) if terms is None else (terms.factors, terms.commanded)
        deflection, basis, grav_Y = _deflections(structure, q, e, self.need_gravity, factors)
        if self.compiled:  # one compiled pass
            prep = self._prepare(terms is not None and terms.trig is not None)
            ev = _one_pass(
                structure, prep, q, e, deflection, commanded, terms, basis, grav_Y, out,
                row_weights, times,
            )  # fmt: skip
            if ev is not None:
                return ev
        angles = _driven_angles(structure, q, e, deflection, commanded)
        passive, closure_d = _close_loop(structure, angles, e, want)
        angles.update(passive)
        trig = _angle_trig(structure, angles, e, terms)
        chain = _chain_frames(structure, angles, e, base_T, trig)
        poses = chain_batch.poses(chain.G[-1], tool_T)
        if jacobian is None:
            return Evaluation(poses, chain.frames, passive, None)
        if structure.closure is not None and structure.closure_kind == "spatial":
            closure_d = _spatial_closure_derivatives(structure, chain.frames, chain.prev, angles)
        J = _jacobian(
            structure, jacobian, angles, chain, poses[:, :3, 3], closure_d, basis, grav_Y,
            out, row_weights,
        )  # fmt: skip
        return _with_times(Evaluation(poses, chain.frames, passive, J), times)


def _with_times(ev: Evaluation, u: np.ndarray | None) -> Evaluation:
    """ev with J^T u for `times` u (6, N) in place of its Jacobian (the numpy code's: the
    Jacobian evaluated, then multiplied); ev where u is None."""
    if u is None or ev.jacobian is None:
        return ev
    Jt = ev.jacobian.transpose(2, 1, 0)
    g = Jt.reshape(Jt.shape[0], -1) @ np.asarray(u, dtype=float).reshape(-1)
    return replace(ev, jacobian=None, times=g)


def _one_pass(
    structure: Structure,
    prep: fused.Prepared,
    q: np.ndarray,
    e: dict[str, float],
    deflection: dict[str, np.ndarray],
    commanded: dict[str, np.ndarray] | None,
    terms: JointTerms | None,
    basis: dict[str, tuple[str, np.ndarray]],
    grav_Y: np.ndarray | None,
    out: np.ndarray | None,
    row_weights: np.ndarray | None,
    times: np.ndarray | None = None,
) -> Evaluation | None:
    """`evaluate` after its deflections, as one compiled pass (`calib.robot.fused`): the
    driven angles of the links whose cosines it takes, then its call with what no pose
    changes (`fused.prepare`: the parameters' share, made once per parameter vector,
    `fused._Plan.fixed`); the frames made on numpy code when first read. None where it hands
    back (`fused.run`)."""
    plan = prep.plan
    A = _direct_angles(plan.direct_links, q, e, deflection, commanded)
    got = fused.run(structure, prep, A, terms, basis, grav_Y, out, row_weights, times)
    if got is None:
        return None
    poses, passive, J, g = got

    def frames() -> Mapping[str, np.ndarray]:
        every = {**_driven_angles(structure, q, e, deflection, commanded), **passive}
        trig = _angle_trig(structure, every, e, terms)
        return _chain_frames(structure, every, e, prep.base_T, trig).frames

    return Evaluation(poses, fused.Deferred(plan.frame_names, frames), passive, J, g)


def _direct_angles(
    links: list[tuple[ChainLink, str, str]],
    q: np.ndarray,
    e: dict[str, float],
    deflection: dict[str, np.ndarray],
    commanded: dict[str, np.ndarray] | None,
) -> np.ndarray:
    """(k, N) the total joint angles of the driven links `links` ((link, name, theta's
    name)), written row by row: `_driven_angles`' sums, in its order, with the same numbers."""
    A = np.empty((len(links), q.shape[0]))
    for j, (cl, name, theta_key) in enumerate(links):
        angle = _commanded(cl, q) if commanded is None else commanded[name]
        np.add(angle, e.get(theta_key, 0.0), out=A[j])
        np.add(A[j], deflection.get(name, 0.0), out=A[j])
    return A


def _written(ev: Evaluation, out: np.ndarray | None, row_weights: np.ndarray | None) -> Evaluation:
    """ev with its Jacobian written in out and weighted as `evaluate` says (for a structure
    that evaluates itself)."""
    if ev.jacobian is None or (out is None and row_weights is None):
        return ev
    Jt = ev.jacobian.transpose(2, 1, 0)
    dest = np.empty(Jt.shape) if out is None else out
    if row_weights is None:
        dest[...] = Jt
    else:
        np.multiply(Jt, row_weights, out=dest)
    return replace(ev, jacobian=dest.transpose(2, 1, 0))


def _check_parameters(structure: Structure, e: dict[str, float]) -> None:
    """CalibError naming the first parameter of `e` that `structure` does not have."""
    index = structure.index()
    if e.keys() <= index.keys():  # (a set comparison in C: the common case at once)
        return
    unknown = [k for k in e if k not in index]
    if unknown:
        raise CalibError(
            f"unknown parameter {unknown[0]!r} for the {structure.kind} structure "
            f"(parameters: {', '.join(structure.candidates)})"
        )


def _value(structure: Structure, e: dict[str, float], cl: ChainLink, kind: str) -> float:
    """Link `cl`'s DH value of `kind` with its error from `e` [m or rad]."""
    return cl.link.value(kind) + e.get(structure.keys[cl.name][kind], 0.0)


def _dab(structure: Structure, e: dict[str, float], cl: ChainLink) -> LinkValues:
    """Link `cl`'s (d, a, alpha, beta) with errors."""
    return (
        _value(structure, e, cl, "d"),
        _value(structure, e, cl, "a"),
        _value(structure, e, cl, "alpha"),
        _value(structure, e, cl, "beta"),
    )


def _driven_angles(
    structure: Structure,
    q: np.ndarray,
    e: dict[str, float],
    deflection: dict[str, np.ndarray],
    commanded: dict[str, np.ndarray] | None = None,
    only: frozenset[str] | None = None,
) -> dict[str, np.ndarray]:
    """Total joint angle (N,) [rad] of every link but the loop's passive ones (or of the
    links named in `only`): the commanded angle through the joint map (theta, offset;
    `JointTerms.commanded` where given), plus the theta error and the deflection."""
    angles: dict[str, np.ndarray] = {}
    for cl, name, theta_key in structure._driven:
        if only is not None and name not in only:
            continue
        angle = _commanded(cl, q) if commanded is None else commanded[name]
        angles[name] = angle + e.get(theta_key, 0.0) + deflection.get(name, 0.0)
    return angles


def _close_loop(
    structure: Structure, angles: dict[str, np.ndarray], e: dict[str, float], want: bool
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The passive angles of the loop (coupler, lever -> (N,) [rad]; none without a loop) and,
    for the planar closure when the Jacobian is wanted, their derivatives (N, 2) by parameter
    name (the spatial closure's come later, from the frames). On the numpy code
    (`calib.robot.four_bar`) on either path: the compiled path closes a planar loop in its
    one pass (`calib.robot.kernels_pose`) and hands a loop it cannot close back to here,
    where `solve_closure` names the pose."""
    cz = structure.closure
    if cz is None:
        return {}, {}
    links = structure._by_name
    ua, crank = cz.upper_arm, links[cz.crank]
    coupler, lever = links[cz.coupler], links[cz.lever]
    closure_d: dict[str, np.ndarray] = {}
    if structure.closure_kind == "spatial":
        sc = solve_spatial_closure(
            angles[ua.name],
            angles[cz.crank],
            _dab(structure, e, ua),
            _dab(structure, e, crank),
            _dab(structure, e, coupler),
            _dab(structure, e, lever),
            cz.margin,
        )
        th_cp, th_l = sc.coupler, sc.lever
    else:
        th_cp, th_l, planar_d = solve_closure(
            angles[ua.name],
            angles[cz.crank],
            _value(structure, e, ua, "a"),
            _value(structure, e, crank, "a"),
            _value(structure, e, coupler, "a"),
            _value(structure, e, lever, "a"),
            cz.margin,
            want,
        )
        if want:  # passive-angle derivatives by parameter name
            k = structure.keys
            closure_d = {
                k[ua.name]["theta"]: planar_d["phi_u"],
                k[cz.crank]["theta"]: planar_d["phi_c"],
                k[ua.name]["a"]: planar_d["a_u"],
                k[cz.crank]["a"]: planar_d["a_c"],
                k[cz.coupler]["a"]: planar_d["a_cp"],
                k[cz.lever]["a"]: planar_d["a_l"],
            }
    return {cz.coupler: th_cp, cz.lever: th_l}, closure_d


@dataclass(frozen=True)
class _ChainFrames:
    """G (L + 1, 4, 3, N): the frames component-major (`calib.robot.chain_batch`), G[i] the
    frame before chain link i, G[L] the flange; Gr (L, 4, 3, N): frame i turned by link i's
    joint; frames: by link name (and "0"), the frame (N, 4, 4) after it; prev: the frame
    before it (both made when read); base_screws: (6, 7) each base parameter's screw,
    [axis; point; 1] for a rotation, [axis; 0; 0] for a translation
    (`calib.robot.kernels.base_frame`)."""

    G: np.ndarray
    Gr: np.ndarray
    frames: Mapping[str, np.ndarray]
    prev: Mapping[str, np.ndarray]
    base_screws: np.ndarray


def _base_screws(axes: dict[str, tuple]) -> np.ndarray:
    """`_base_transform`'s axes as `calib.robot.kernels.base_frame` writes them: (6, 7), a row
    per base kind (BASE_KINDS order), [axis; point; 1] about an axis through the point,
    [axis; 0; 0] for a translation."""
    out = np.zeros((len(BASE_KINDS), 7))
    for i, kind in enumerate(BASE_KINDS):
        axis, point = axes[kind]
        out[i, :3] = axis
        if point is not None:
            out[i, 3:6] = point
            out[i, 6] = 1.0
    return out


def _chain_frames(
    structure: Structure,
    angles: dict[str, np.ndarray],
    e: dict[str, float],
    base_T: np.ndarray,
    trig: tuple[np.ndarray, np.ndarray] | None = None,
) -> _ChainFrames:
    """The frames of the chain (and of the upper arm, off the chain, where there is a loop)
    after the base transform with its errors, for all poses at once (`calib.robot.chain_batch`,
    numpy on either path: the compiled one makes a fit's frames in its one pass and these
    only for a spatial loop and `Evaluation.frames`); trig: the joint angles' cosines and
    sines (`_angle_trig`), None: taken here."""
    cz = structure.closure
    if trig is None:
        th = np.array([angles[name] for name in structure._link_names])
        trig = np.cos(th), np.sin(th)
    cos, sin = trig
    values = link_values(structure, e)
    L = len(structure.chain)
    B, axes = _base_transform(base_T, {k: e.get(f"{k}_0", 0.0) for k in BASE_KINDS})
    base_screws = _base_screws(axes)
    CT = chain_batch.link_matrices(*values)
    G, Gr = chain_batch.chain(B, cos[:L], sin[:L], CT[:L])
    soa: dict[str, np.ndarray] = {"0": G[0]}
    prev: dict[str, np.ndarray] = {}
    for i, cl in enumerate(structure.chain):
        prev[cl.name] = G[i]
        soa[cl.name] = G[i + 1]
    if cz is not None:
        k = structure._slot[cz.crank]
        ua = np.empty_like(G[0])
        chain_batch.step(G[k], cos[L], sin[L], CT[L], np.empty_like(G[0]), ua,
                         np.empty((2, 2, *G.shape[2:])))  # fmt: skip
        prev[cz.upper_arm.name] = G[k]
        soa[cz.upper_arm.name] = ua
    soa_frames, prev_frames = chain_batch.LazyFrames(soa), chain_batch.LazyFrames(prev)
    return _ChainFrames(G, Gr, soa_frames, prev_frames, base_screws)

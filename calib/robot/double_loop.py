"""Robots with loops beyond the parallelogram: a 4-axis palletizer's drive and levelling loops.

A palletizer (robots/abb_irb460.toml) has the Smart H4's drive parallelogram (`[parallelogram]`)
and further planar four-bars (`[[loops]]`) that keep its wrist plate at a constant angle, so
that the flange stays horizontal. The loops form a tree of links in the arm plane: every link
hangs from a parent (the previous link of the chain, a loop's crank for its coupler, the
coupler for its lever, the crank's parent for the parallelogram's upper arm, or the link a
description names with `parent`); the loops close in order, each on angles that the links
before it (and the earlier closures) fix.

The closure is the paper's planar one (Appendix A1, `calib.robot.four_bar.solve_closure`),
loop after loop: each loop's inputs are the absolute angles psi (about the axis of joint 2,
from x of the frame after link 1) of its upper arm and its crank. Their derivatives are carried
forward (forward-mode, one row per candidate parameter) through the closures, so the Jacobian
is the exact derivative of this model: the screws of the flange path's links (Eq. 9 at the
current frames), each joint angle's screw times that angle's total derivative (one for an
actuated or fixed link's own theta, the closures' share for a passive link), and the base's.

`double_loop_structure` is the exact double-loop model; `equivalent_serial_structure` is the
same robot as a plain 5-row chain (the catalogues' form): the lower arm, a virtual joint to the
forearm (ax3 - ax2, as `_loop_as_serial` for the H4), a coupled row that turns the wrist plate
back by the forearm's angle (-ax3), the housing and axis 4. It is a `Structure` of
`calib.robot.kinematics` and evaluates there.

Pose vector convention as `calib.robot.kinematics`: Jacobian rows [rotation (3); position (3)].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

from calib.errors import CalibError
from calib.robot.description import KINDS, Link, Robot
from calib.robot.four_bar import solve_closure
from calib.robot.kinematics import Evaluation, compliance_factor
from calib.robot.kinematics import _base_transform as kinematics_base
from calib.robot.structure import ComplianceTerm
from calib.robot.transforms import dh_transforms

if TYPE_CHECKING:
    from calib.robot.structure import Structure

BASE_KINDS = ("a", "b", "alpha", "beta", "theta", "d")
Source = Literal["actuated", "passive", "fixed"]


@dataclass(frozen=True)
class TreeLink:
    """A link of the tree: nominal geometry, where its angle comes from, and its parent.

    Actuated: angle = theta + offset + coeffs . q (the joint map); fixed: theta; passive: the
    closure's. parent: the link whose end frame this one starts from ("0": the base)."""

    link: Link
    source: Source
    parent: str
    coeffs: tuple[float, ...] = ()
    offset: float = 0.0

    @property
    def name(self) -> str:
        return self.link.name


@dataclass(frozen=True)
class PlanarLoop:
    """One four-bar: the end of `lever` meets the end of `upper_arm`."""

    name: str
    upper_arm: str
    crank: str
    coupler: str
    lever: str
    margin: float  # [rad]


@dataclass(frozen=True)
class DoubleLoopStructure:
    """The exact model of a robot with several loops: the flange's path (`chain`, base to
    flange or tool frame), the links off it (`off`), the loops in closing order, base and tool.

    candidates: every error parameter (the base's six, five per link of the tree)."""

    robot: Robot
    chain: tuple[TreeLink, ...]
    off: tuple[TreeLink, ...]
    loops: tuple[PlanarLoop, ...]
    base: bool
    tool: bool
    root: str = ""  # the arm plane's link (the crank's parent): psi is measured from its x
    kind: Literal["parallelogram"] = "parallelogram"
    compliance: tuple[ComplianceTerm, ...] = ()
    gravity: None = None
    closure: None = None
    closure_kind: Literal["planar"] = "planar"
    candidates: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        names = [f"{k}_0" for k in BASE_KINDS] if self.base else []
        for tl in self.all_links():
            names += [f"{k}_{tl.name}" for k in KINDS]
        names += [t.gain for t in self.compliance]
        object.__setattr__(self, "candidates", tuple(names))

    def all_links(self) -> tuple[TreeLink, ...]:
        """The tree's links: the path, then the links off it."""
        return self.chain + self.off

    def index(self) -> dict[str, int]:
        return self._index

    @cached_property
    def _index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.candidates)}

    @cached_property
    def by_name(self) -> dict[str, TreeLink]:
        return {tl.name: tl for tl in self.all_links()}

    @cached_property
    def keys(self) -> dict[str, dict[str, str]]:
        """Parameter names by link and kind: `keys["w"]["a"] == "a_w"`."""
        return {tl.name: {k: f"{k}_{tl.name}" for k in KINDS} for tl in self.all_links()}

    def nominal_value(self, name: str) -> float:
        """The nominal value of a parameter (0 for the base's)."""
        kind, _, link = name.rpartition("_")
        if link == "0" or any(t.gain == name for t in self.compliance):
            return 0.0
        if link in self.by_name and kind in KINDS:
            return self.by_name[link].link.value(kind)
        raise CalibError(f"no parameter {name!r}")

    def evaluate_own(
        self,
        q: npt.ArrayLike,
        errors: dict[str, float] | None = None,
        *,
        base_T: np.ndarray | None = None,
        tool_T: np.ndarray | None = None,
        jacobian: tuple[str, ...] | None = None,
    ) -> Evaluation:
        """`calib.robot.kinematics.evaluate` of this structure (`evaluate_double_loop`)."""
        return evaluate_double_loop(
            self, q, errors, base_T=base_T, tool_T=tool_T, jacobian=jacobian
        )

    def passive_links(self) -> tuple[str, ...]:
        return tuple(n for lp in self.loops for n in (lp.coupler, lp.lever))


def _parents(robot: Robot) -> dict[str, str]:
    """The parent of every link of the tree (see the module's docstring)."""
    p = robot.loop
    out: dict[str, str] = {}
    prev = "0"
    for name in robot.chain:
        out[name] = prev
        prev = name
    out[p.upper_arm] = out[p.crank]
    for lk in robot.links:
        if lk.parent is not None:
            out[lk.name] = lk.parent
    for lp in robot.extra_loops:
        out.setdefault(lp.coupler, lp.crank)
        out.setdefault(lp.lever, lp.coupler)
    missing = [lk.name for lk in robot.links if lk.name not in out]
    if missing:
        raise CalibError(f"{robot.path}: link {missing[0]!r} has no place in the tree (parent)")
    return out


def _tree_link(robot: Robot, link: Link, parent: str) -> TreeLink:
    if link.joint == "actuated":
        assert link.variable is not None
        coeffs, offset = robot.drive(link.variable)
        return TreeLink(link, "actuated", parent, coeffs, offset)
    return TreeLink(link, link.joint, parent)


def double_loop_structure(
    robot: Robot, *, base: bool = True, tool: bool = True, compliance: int = 0
) -> DoubleLoopStructure:
    """The exact model of a robot with `[[loops]]`: every loop closed in the plane (the
    parallelogram first, then `[[loops]]` in order).

    compliance: 0 none; 3 the paper's form (Eq. 22): G1 cos of the upper arm's angle added to
    it, G2 cos + G3 sin of the crank's added to the crank's; 4 the statics of a levelled arm
    (`gravity_form`): G4 sin of the upper arm's angle as well."""
    if not robot.extra_loops:
        raise CalibError(f"{robot.path}: robot {robot.name} has no [[loops]] beyond its loop")
    parents = _parents(robot)
    path = robot.chain_links(tool)
    chain = []
    prev = "0"
    for lk in path:
        chain.append(_tree_link(robot, lk, prev))
        prev = lk.name
    on = {tl.name for tl in chain}
    off = tuple(_tree_link(robot, lk, parents[lk.name]) for lk in robot.links if lk.name not in on)
    p = robot.loop
    loops = (
        PlanarLoop("parallelogram", p.upper_arm, p.crank, p.coupler, p.lever, p.singularity_margin),
        *(
            PlanarLoop(lp.name, lp.upper_arm, lp.crank, lp.coupler, lp.lever, lp.singularity_margin)
            for lp in robot.extra_loops
        ),
    )
    if compliance not in (0, 3, 4):
        raise CalibError(f"compliance must be 0, 3 or 4 gains, got {compliance}")
    terms = _gravity_terms(robot, compliance)
    return DoubleLoopStructure(
        robot, tuple(chain), off, loops, base, tool, root=parents[p.crank], compliance=terms
    )


def _gravity_terms(robot: Robot, gains: int) -> tuple[ComplianceTerm, ...]:
    """The deflections of the parallelogram's upper arm and crank (the joints that carry the
    weight; `double_loop_structure`'s compliance)."""
    if not gains:
        return ()
    p = robot.loop
    out = []
    for link, funcs in ((p.upper_arm, (("G1", "cos"), ("G4", "sin"))),
                        (p.crank, (("G2", "cos"), ("G3", "sin")))):  # fmt: skip
        lk = robot.link(link)
        assert lk.variable is not None
        coeffs, offset = robot.drive(lk.variable)
        for gain, func in funcs:
            if gain == "G4" and gains < 4:
                continue
            out.append(ComplianceTerm(gain, link, func, coeffs, offset + lk.theta))  # type: ignore[arg-type]
    return tuple(sorted(out, key=lambda t: t.gain))


DoubleLoopEvaluation = Evaluation  # the same fields: poses, frames, passive, jacobian


def _value(s: DoubleLoopStructure, e: dict[str, float], name: str, kind: str) -> float:
    return s.by_name[name].link.value(kind) + e.get(s.keys[name][kind], 0.0)


class _Planar:
    """The joint angles of the tree and, when asked, their derivatives (N, P) by the
    candidates: the driven angles first, then each loop's passive angles in turn."""

    def __init__(self, s: DoubleLoopStructure, q: np.ndarray, e: dict[str, float], want: bool):
        self.s, self.e, self.want = s, e, want
        self.n = q.shape[0]
        self.P = len(s.candidates)
        self.theta: dict[str, np.ndarray] = {}
        self.dtheta: dict[str, np.ndarray] = {}
        self._psi: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}
        for tl in s.all_links():
            if tl.source == "passive":
                continue
            angle = tl.link.theta + e.get(s.keys[tl.name]["theta"], 0.0)
            if tl.source == "actuated":
                angle = q @ np.asarray(tl.coeffs) + tl.offset + angle
            self.theta[tl.name] = np.broadcast_to(np.asarray(angle, float), (self.n,)).copy()
            if want:
                d = np.zeros((self.n, self.P))
                d[:, s.index()[s.keys[tl.name]["theta"]]] = 1.0
                self.dtheta[tl.name] = d
        for t in s.compliance:
            f = compliance_factor(t, q)
            self.theta[t.link] = self.theta[t.link] + e.get(t.gain, 0.0) * f
            if want:
                self.dtheta[t.link][:, s.index()[t.gain]] += f
        for lp in s.loops:
            self._close(lp)

    def psi(self, name: str) -> tuple[np.ndarray, np.ndarray | None]:
        """The absolute angle (N,) of link `name`'s end frame in the arm plane, and its
        derivative (N, P)."""
        if name in self._psi:
            return self._psi[name]
        if name == self.s.root:
            out: tuple[np.ndarray, np.ndarray | None] = (
                np.zeros(self.n),
                np.zeros((self.n, self.P)) if self.want else None,
            )
        else:
            parent = self.s.by_name[name].parent
            if parent == "0":
                raise CalibError(f"link {name!r} is not in the arm plane (below {self.s.root!r})")
            if name not in self.theta:
                raise CalibError(f"loop link {name!r} is used before its loop closes it")
            pp, dp = self.psi(parent)
            out = (pp + self.theta[name], None if dp is None else dp + self.dtheta[name])
        self._psi[name] = out
        return out

    def _close(self, lp: PlanarLoop) -> None:
        s, e = self.s, self.e
        pu, dpu = self.psi(lp.upper_arm)
        pc, dpc = self.psi(lp.crank)
        lengths = {r: _value(s, e, getattr(lp, r), "a") for r in ("upper_arm", "crank",
                                                                   "coupler", "lever")}  # fmt: skip
        th_cp, th_l, d = solve_closure(
            pu, pc, lengths["upper_arm"], lengths["crank"], lengths["coupler"], lengths["lever"],
            lp.margin, want_derivatives=self.want,
        )  # fmt: skip
        self.theta[lp.coupler], self.theta[lp.lever] = th_cp, th_l
        if not self.want:
            return
        assert dpu is not None and dpc is not None
        ix = s.index()
        for k, name in ((0, lp.coupler), (1, lp.lever)):
            D = d["phi_u"][:, k, None] * dpu + d["phi_c"][:, k, None] * dpc
            for role, key in (("upper_arm", "a_u"), ("crank", "a_c"), ("coupler", "a_cp"),
                              ("lever", "a_l")):  # fmt: skip
                D[:, ix[s.keys[getattr(lp, role)]["a"]]] += d[key][:, k]
            self.dtheta[name] = D


def _base_transform(T: np.ndarray, e: dict[str, float]) -> tuple[np.ndarray, dict[str, tuple]]:
    """base_T Tx(a0) Ty(b0) Rx(alpha0) Ry(beta0) Rz(theta0) Tz(d0) (Eq. 21) and each base
    parameter's (direction, point or None) for its screw: the open chains' base
    (calib.robot.kinematics) with this model's `KIND_0` names."""
    return kinematics_base(T, {k: e.get(f"{k}_0", 0.0) for k in BASE_KINDS})


def _screw(axis: np.ndarray, point: np.ndarray | None, p: np.ndarray) -> np.ndarray:
    """(N, 6): [0; axis] for a translation, [axis; axis x (p - point)] for a rotation; axis
    and point (N, 3) or (3,), p (N, 3)."""
    axis = np.broadcast_to(axis, p.shape)
    out = np.zeros((p.shape[0], 6))
    if point is None:
        out[:, 3:] = axis
    else:
        out[:, :3] = axis
        out[:, 3:] = np.cross(axis, p - point)
    return out


def evaluate_double_loop(
    structure: DoubleLoopStructure,
    q: npt.ArrayLike,
    errors: dict[str, float] | None = None,
    *,
    base_T: np.ndarray | None = None,
    tool_T: np.ndarray | None = None,
    jacobian: tuple[str, ...] | None = None,
) -> DoubleLoopEvaluation:
    """Probe poses of `structure` at joints q (N, n_joints) [rad], as
    `calib.robot.kinematics.evaluate`: errors by parameter name (SI), base_T and tool_T 4x4,
    jacobian the parameter names of its columns."""
    s = structure
    q = np.atleast_2d(np.asarray(q, dtype=float))
    e = dict(errors or {})
    unknown = [k for k in e if k not in s.index()]
    if unknown:
        raise CalibError(
            f"unknown parameter {unknown[0]!r} for the double-loop structure "
            f"(parameters: {', '.join(s.candidates)})"
        )
    want = jacobian is not None
    pl = _Planar(s, q, e, want)
    B, base_axes = _base_transform(np.eye(4) if base_T is None else np.asarray(base_T, float), e)
    n = q.shape[0]
    frames: dict[str, np.ndarray] = {"0": np.broadcast_to(B, (n, 4, 4)).copy()}
    local: dict[str, np.ndarray] = {}

    def frame(name: str) -> np.ndarray:
        if name not in frames:
            tl = s.by_name[name]
            A = dh_transforms(pl.theta[name], *(_value(s, e, name, k) for k in KINDS[1:]))
            local[name] = A
            frames[name] = frame(tl.parent) @ A
        return frames[name]

    for tl in s.all_links():
        frame(tl.name)
    flange = frames[s.chain[-1].name]
    poses = flange if tool_T is None else flange @ np.asarray(tool_T, float)
    passive = {name: pl.theta[name] for name in s.passive_links()}
    if jacobian is None:
        return DoubleLoopEvaluation(poses, frames, passive, None)
    return DoubleLoopEvaluation(
        poses, frames, passive, _jacobian(s, jacobian, pl, frames, base_axes, poses[:, :3, 3])
    )


def _jacobian(
    s: DoubleLoopStructure,
    names: tuple[str, ...],
    pl: _Planar,
    frames: dict[str, np.ndarray],
    base_axes: dict[str, tuple],
    p: np.ndarray,
) -> np.ndarray:
    """(N, 6, len(names)): each path link's angle screw times that angle's total derivative,
    the path links' d, a, alpha, beta screws, the base's screws; off-path links act only
    through the closures (their out-of-plane errors not at all: the planar closure)."""
    ix = s.index()
    cols = []
    for name in names:
        if name not in ix:
            raise CalibError(f"unknown parameter {name!r} for the double-loop structure")
        cols.append(ix[name])
    n = p.shape[0]
    Jall = np.zeros((n, 6, len(s.candidates)))
    for tl in s.chain:
        Fp, Fi = frames[tl.parent], frames[tl.name]
        z, o = Fp[:, :3, 2], Fp[:, :3, 3]
        th = pl.theta[tl.name][:, None]
        xp = Fp[:, :3, 0] * np.cos(th) + Fp[:, :3, 1] * np.sin(th)
        S_theta = _screw(z, o, p)
        Jall += S_theta[:, :, None] * pl.dtheta[tl.name][:, None, :]
        k = s.keys[tl.name]
        Jall[:, :, ix[k["d"]]] += _screw(z, None, p)
        Jall[:, :, ix[k["a"]]] += _screw(xp, None, p)
        Jall[:, :, ix[k["alpha"]]] += _screw(xp, Fi[:, :3, 3], p)
        Jall[:, :, ix[k["beta"]]] += _screw(Fi[:, :3, 1], Fi[:, :3, 3], p)
    if s.base:
        for kind, (axis, point) in base_axes.items():
            Jall[:, :, ix[f"{kind}_0"]] = _screw(axis, point, p)
    return Jall[:, :, cols]


def equivalent_serial_structure(
    robot: Robot, *, base: bool = True, tool: bool = True, compliance: bool = False
) -> Structure:
    """The robot as a plain serial chain (the catalogues' 5-row chain): link 1, the upper arm,
    the virtual joint to the forearm (as `_loop_as_serial`: pi + crank - upper + forearm's
    theta), then each further path link; a passive path link (the levelled wrist plate) becomes
    a joint coupled to the others: its nominal angle in the parallelogram tree is the levelling
    loops' output, linear in the joints (the wrist plate turns back by the forearm's angle), so
    its coefficients and offset are read from the nominal closure at two configurations."""
    from calib.robot.structure import ChainLink, Structure, _loop_as_serial

    s = _loop_as_serial(robot, base=base, tool=tool, compliance=compliance)
    p = robot.loop
    dl = double_loop_structure(robot, base=False, tool=tool)
    chain = list(s.chain)
    for k, cl in enumerate(chain):
        if cl.link.joint != "passive" or cl.name in (p.coupler, p.lever):
            continue
        coeffs, offset = _linear_passive(robot, dl, cl.name)
        virtual = replace(cl.link, joint="actuated", theta=offset)
        chain[k] = ChainLink(virtual, "actuated", coeffs, 0.0)
    return Structure(robot, "serial", tuple(chain), None, s.compliance, base, tool)


def _linear_passive(
    robot: Robot, dl: DoubleLoopStructure, name: str
) -> tuple[tuple[float, ...], float]:
    """The nominal angle of passive link `name` as coeffs . q + offset: exact for a chain of
    parallelograms (their outputs are sums of their inputs' angles); checked at random
    configurations, CalibError if it is not linear."""
    from calib.robot.sampling import random_configurations

    q = random_configurations(robot, 8, np.random.default_rng(0))
    th = _Planar(dl, q, {}, want=False).theta[name]
    A = np.column_stack([q, np.ones(len(q))])
    sol, *_ = np.linalg.lstsq(A, th, rcond=None)
    wrapped = (A @ sol - th + math.pi) % (2 * math.pi) - math.pi
    if np.abs(wrapped).max() > 1e-9:
        raise CalibError(f"{robot.path}: passive link {name!r} is not linear in the joints")
    coeffs = tuple(round(float(c), 12) for c in sol[:-1])
    return coeffs, float(sol[-1])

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
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from calib.errors import CalibError
from calib.robot import chain_batch
from calib.robot.description import KINDS, Link, Robot
from calib.robot.four_bar import LinkValues, solve_closure, solve_spatial_closure

BASE_KINDS = ("a", "b", "alpha", "beta", "theta", "d")
COL_KINDS = ("theta", "alpha", "beta", "d", "a")  # the order of evaluate()'s screw array
Source = Literal["actuated", "passive", "fixed"]


@dataclass(frozen=True)
class ChainLink:
    """A link of a structure: nominal geometry and where its joint angle comes from.

    For `actuated` links the joint angle is `link.theta + offset + coeffs . q` (coeffs over the
    robot's joints: the joint map's sign and couplings, or a combination for a virtual joint;
    offset: the joint map's); `fixed` is `link.theta`; `passive` angles come from the closure.
    """

    link: Link
    source: Source
    coeffs: tuple[float, ...] = ()
    offset: float = 0.0

    @property
    def name(self) -> str:
        return self.link.name


@dataclass(frozen=True)
class Closure:
    """The planar loop: upper arm (off the chain), crank, coupler and lever (on the chain)."""

    upper_arm: ChainLink
    crank: str
    coupler: str
    lever: str
    margin: float  # [rad]


@dataclass(frozen=True)
class ComplianceTerm:
    """A joint deflection `G * f(c . q + c0)`, f = cos or sin, added to link `link`'s angle."""

    gain: str
    link: str
    func: Literal["cos", "sin"]
    coeffs: tuple[float, ...]
    offset: float


class DeflectionModel(Protocol):
    """Joint deflections linear in their parameters, a sibling of the ComplianceTerm list for
    bases that are not a single cos/sin (Model 5's gravity regressor, `calib.robot.gravity`).

    gains: the parameter names, one per column; links: the link whose total joint angle each
    column deflects (as ComplianceTerm.link); basis(q): (N, len(gains)) regressor at joints q
    (N, n_joints) [rad], independent of the parameters, so the deflection of link L is
    sum over its columns k of e[gains[k]] * basis[:, k] and its Jacobian column is
    (angle column of L) x basis[:, k].
    """

    @property
    def gains(self) -> tuple[str, ...]: ...

    @property
    def links(self) -> tuple[str, ...]: ...

    def basis(self, q: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Structure:
    """What a model computes with: chain, optional closure, compliance terms, base and tool,
    and optionally a `DeflectionModel` (gravity) whose gains are candidates too."""

    robot: Robot
    kind: Literal["serial", "parallelogram"]
    chain: tuple[ChainLink, ...]
    closure: Closure | None
    compliance: tuple[ComplianceTerm, ...]
    base: bool
    tool: bool
    closure_kind: Literal["planar", "spatial"] = "planar"
    gravity: DeflectionModel | None = None
    candidates: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        names: list[str] = []
        if self.base:
            names += [f"{k}_0" for k in BASE_KINDS]
        links = list(self.chain)
        if self.closure is not None:
            links.insert([c.name for c in links].index(self.closure.crank), self.closure.upper_arm)
        for cl in links:
            names += [f"{k}_{cl.name}" for k in KINDS]
        names += [t.gain for t in self.compliance]
        if self.gravity is not None:
            names += list(self.gravity.gains)
        object.__setattr__(self, "candidates", tuple(dict.fromkeys(names)))

    def index(self) -> dict[str, int]:
        return self._index

    @cached_property
    def _index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.candidates)}

    @cached_property
    def _gravity_columns(self) -> dict[str, int]:
        return {} if self.gravity is None else {g: k for k, g in enumerate(self.gravity.gains)}

    @cached_property
    def _gravity_by_link(self) -> dict[str, np.ndarray]:
        if self.gravity is None:
            return {}
        links = self.gravity.links
        return {lk: np.flatnonzero([x == lk for x in links]) for lk in dict.fromkeys(links)}

    @cached_property
    def _plans(self) -> dict[tuple[str, ...], _JacobianPlan]:
        return {}

    @cached_property
    def _links_all(self) -> tuple[ChainLink, ...]:
        """The chain's links, then the upper arm (off the chain) where there is a loop: the
        order of `_chain_frames`' angles and link values."""
        return self.all_links()

    @cached_property
    def _driven(self) -> tuple[tuple[ChainLink, str, str], ...]:
        """(link, name, name of its theta parameter) of every link but the passive ones."""
        return tuple(
            (cl, cl.name, f"theta_{cl.name}") for cl in self.all_links() if cl.source != "passive"
        )

    @cached_property
    def _link_names(self) -> tuple[str, ...]:
        return tuple(cl.name for cl in self._links_all)

    @cached_property
    def _by_name(self) -> dict[str, ChainLink]:
        return {cl.name: cl for cl in self.chain}

    @cached_property
    def _slot(self) -> dict[str, int]:
        return {cl.name: k for k, cl in enumerate(self.chain)}

    @cached_property
    def _link_table(self) -> tuple[np.ndarray, list[str]]:
        """The nominal (4, L) d, a, alpha, beta of `_links_all` and their parameter names, in
        the same (kind-major) order."""
        kinds = ("d", "a", "alpha", "beta")
        links = self._links_all
        nominal = np.array([[cl.link.value(k) for cl in links] for k in kinds])
        return nominal, [f"{k}_{cl.name}" for k in kinds for cl in links]

    @cached_property
    def keys(self) -> dict[str, dict[str, str]]:
        """Parameter names by link and kind: `keys["2p"]["a"] == "a_2p"`."""
        return {cl.name: {k: f"{k}_{cl.name}" for k in KINDS} for cl in self.all_links()}

    def nominal_value(self, name: str) -> float:
        """The nominal value of a parameter (0 for base offsets and compliance gains)."""
        kind, _, link = name.rpartition("_")
        if not kind or link == "0" or name.startswith("G") or name in self._gravity_columns:
            return 0.0
        if any(t.gain == name for t in self.compliance):  # transmission terms
            return 0.0
        for cl in self.all_links():
            if cl.name == link:
                return cl.link.value(kind)
        raise CalibError(f"no parameter {name!r}")

    def all_links(self) -> tuple[ChainLink, ...]:
        extra = (self.closure.upper_arm,) if self.closure is not None else ()
        return self.chain + extra


TRANSMISSION_PREFIX = "TE"


def transmission_terms(chain: tuple[ChainLink, ...], harmonics: int) -> tuple[ComplianceTerm, ...]:
    """The transmission-error option: each link driven by a single joint variable gets
    `TE{h}c_{link} cos(h v) + TE{h}s_{link} sin(h v)`, h = 1..harmonics, added to its angle;
    v = coeffs . q + offset is the joint's own (controller, joint-mapped) angle, so the terms
    are the Fourier series of a periodic error of the joint with its own angle (gear and
    encoder eccentricity). Links driven by a combination (the serial model's virtual joint)
    get none."""
    out: list[ComplianceTerm] = []
    for cl in chain:
        if cl.source != "actuated" or sum(1 for c in cl.coeffs if c) != 1:
            continue
        for h in range(1, harmonics + 1):
            c = tuple(h * x for x in cl.coeffs)
            o = h * cl.offset
            for func, tag in (("cos", "c"), ("sin", "s")):
                gain = f"{TRANSMISSION_PREFIX}{h}{tag}_{cl.name}"
                out.append(ComplianceTerm(gain, cl.name, func, c, o))  # type: ignore[arg-type]
    return tuple(out)


def _coeffs(robot: Robot, **weights: float) -> tuple[float, ...]:
    return tuple(float(weights.get(j, 0.0)) for j in robot.joints)


def _driven(robot: Robot, link: Link) -> ChainLink:
    """An actuated link driven through the robot's joint map."""
    assert link.variable is not None
    coeffs, offset = robot.drive(link.variable)
    return ChainLink(link, "actuated", coeffs, offset)


def parallelogram_structure(
    robot: Robot,
    *,
    base: bool = True,
    tool: bool = True,
    compliance: bool = False,
    closure: Literal["planar", "spatial"] = "planar",
    gravity: DeflectionModel | None = None,
    transmission: int = 0,
) -> Structure:
    """The paper's branch 1-2'-3'-4'-3-4-5-6(-7) with the exact loop closure (Eq. 2).

    closure: "planar", the paper's four-bar in the loop's plane (lengths a and angles theta
    only); or "spatial", the testbed's physical closure (frame 4' on the joint-3 axis of
    frame 2, `calib.robot.spatial_closure`), which also sees the loop's out-of-plane errors.
    gravity: deflections of the loop's joints from a gravity model (Model 5, `calib.robot.gravity`).
    """
    if closure not in ("planar", "spatial"):
        raise CalibError(f"unknown closure {closure!r} (closures: planar, spatial)")
    p = robot.loop
    chain = []
    for link in robot.chain_links(tool):
        if link.joint == "actuated":
            chain.append(_driven(robot, link))
        elif link.joint == "passive":
            chain.append(ChainLink(link, "passive"))
        else:
            chain.append(ChainLink(link, "fixed"))
    upper = robot.link(p.upper_arm)
    crank = robot.link(p.crank)
    assert upper.variable is not None and crank.variable is not None
    terms: tuple[ComplianceTerm, ...] = ()
    upper_cl, crank_cl = _driven(robot, upper), _driven(robot, crank)
    if compliance:
        cu, ou = upper_cl.coeffs, upper.theta + upper_cl.offset
        cc, oc = crank_cl.coeffs, crank.theta + crank_cl.offset
        terms = (
            ComplianceTerm("G1", upper.name, "cos", cu, ou),
            ComplianceTerm("G2", crank.name, "cos", cc, oc),
            ComplianceTerm("G3", crank.name, "sin", cc, oc),
        )
    if transmission:
        terms += transmission_terms((upper_cl, *chain), transmission)
    loop = Closure(
        upper_arm=upper_cl,
        crank=p.crank,
        coupler=p.coupler,
        lever=p.lever,
        margin=p.singularity_margin,
    )
    return Structure(
        robot,
        "parallelogram",
        tuple(chain),
        loop,
        terms,
        base,
        tool,
        closure_kind=closure,
        gravity=gravity,
    )


def serial_structure(
    robot: Robot,
    *,
    base: bool = True,
    tool: bool = True,
    compliance: bool = False,
    transmission: int = 0,
    gravity: DeflectionModel | None = None,
) -> Structure:
    """The robot as a plain serial chain (Eq. 3). A robot without a loop is its chain, each
    actuated link driven through the joint map; a parallelogram robot becomes the upper arm,
    then a virtual joint from the upper arm to the forearm (`_loop_as_serial`). gravity: the
    joints' deflections from a plain chain's statics (`serial+gravity`,
    `calib.robot.gravity.serial_gravity_model`; a plain arm only)."""
    if robot.parallelogram is not None:
        if gravity is not None:
            raise CalibError(f"{robot.path}: a loop robot's statics is not a plain chain's")
        s = _loop_as_serial(robot, base=base, tool=tool, compliance=compliance)
        if not transmission:
            return s
        terms_t = s.compliance + transmission_terms(s.chain, transmission)
        return Structure(robot, "serial", s.chain, None, terms_t, base, tool)
    chain = tuple(
        _driven(robot, link) if link.joint == "actuated" else ChainLink(link, "fixed")
        for link in robot.chain_links(tool)
    )
    terms: tuple[ComplianceTerm, ...] = ()
    if compliance:
        # the joints that carry the arm's weight: the shoulder (joint 2) with cos of its angle,
        # the elbow (joint 3) with cos and sin of the forearm's angle in the arm plane
        # (theta_2 + theta_3): the first two actuated links with axes parallel to each other
        # after the base joint
        shoulder, elbow = weight_carrying_links(robot)
        s_cl = next(c for c in chain if c.name == shoulder)
        e_cl = next(c for c in chain if c.name == elbow)
        # the elbow turns about the shoulder link's z after its alpha/beta: the same direction
        # as the shoulder's axis (alpha 0, the shipped chains) adds its angle, the opposite
        # one (alpha 180 deg, e.g. `h4 describe` on a URDF whose joint 3 turns about -y)
        # subtracts it
        turn = _axis_direction(s_cl.link)
        cs = s_cl.coeffs
        ce = tuple(a + turn * b for a, b in zip(s_cl.coeffs, e_cl.coeffs))
        os_ = s_cl.link.theta + s_cl.offset
        oe = os_ + turn * (e_cl.link.theta + e_cl.offset)
        terms = (
            ComplianceTerm("G1", shoulder, "cos", cs, os_),
            ComplianceTerm("G2", elbow, "cos", ce, oe),
            ComplianceTerm("G3", elbow, "sin", ce, oe),
        )
    if transmission:
        terms += transmission_terms(chain, transmission)
    return Structure(robot, "serial", chain, None, terms, base, tool, gravity=gravity)


def _axis_direction(link: Link) -> float:
    """+1 when the next joint's axis (z after the link's Rx(alpha) Ry(beta)) points as the
    link's own axis, -1 when against it: the sign with which the next joint's angle adds to
    this one's in their common plane (the axes are parallel where this matters)."""
    return 1.0 if math.cos(link.alpha) * math.cos(link.beta) >= 0.0 else -1.0


def weight_carrying_links(robot: Robot) -> tuple[str, str]:
    """The shoulder and elbow of a plain serial chain: the second and third actuated links
    (joints 2 and 3 of a 6-axis arm), which carry the arm's weight."""
    actuated = [n for n in robot.chain if robot.link(n).joint == "actuated"]
    if len(actuated) < 3:
        raise CalibError(f"{robot.path}: compliance needs at least 3 actuated joints")
    return actuated[1], actuated[2]


def _loop_as_serial(
    robot: Robot, *, base: bool = True, tool: bool = True, compliance: bool = False
) -> Structure:
    """A parallelogram robot as a plain serial chain (Eq. 3): the upper arm, then a virtual
    joint from the upper arm to the forearm whose angle is pi + q_crank - q_upper +
    theta_forearm (nominal frames 2 and 4' coincide and the lever is anti-parallel to the
    crank), q_crank and q_upper the chain angles the joint map gives."""
    p = robot.loop
    upper = robot.link(p.upper_arm)
    crank = robot.link(p.crank)
    upper_cl, crank_cl = _driven(robot, upper), _driven(robot, crank)
    ou, oc = upper_cl.offset, crank_cl.offset
    links = robot.chain_links(tool)
    names = [lk.name for lk in links]
    first_after = names.index(p.lever) + 1  # the forearm link, rigid with the lever
    forearm = links[first_after]
    virtual = Link(
        name=forearm.name,
        joint="actuated",
        theta=math.pi + crank.theta - upper.theta + forearm.theta + (oc - ou),
        d=forearm.d,
        a=forearm.a,
        alpha=forearm.alpha,
        beta=forearm.beta,
    )
    vc = tuple(c - u for c, u in zip(crank_cl.coeffs, upper_cl.coeffs))
    chain: list[ChainLink] = []
    for link in links[: names.index(p.crank)]:
        chain.append(_driven(robot, link))
    chain.append(upper_cl)
    chain.append(ChainLink(virtual, "actuated", vc))
    for link in links[first_after + 1 :]:
        if link.joint == "actuated":
            chain.append(_driven(robot, link))
        else:
            chain.append(ChainLink(link, "fixed"))
    terms: tuple[ComplianceTerm, ...] = ()
    if compliance:
        # As a serial-robot calibration would: joint 2 with cos of its angle, joint 3 with
        # cos and sin of the forearm's absolute angle in the arm plane (theta_2 + theta_3).
        cu = upper_cl.coeffs
        cf = crank_cl.coeffs  # theta_2 + theta_3 = crank + const
        o2 = upper.theta + ou
        terms = (
            ComplianceTerm("G1", upper.name, "cos", cu, o2),
            ComplianceTerm("G2", virtual.name, "cos", cf, o2 + virtual.theta),
            ComplianceTerm("G3", virtual.name, "sin", cf, o2 + virtual.theta),
        )
    return Structure(robot, "serial", tuple(chain), None, terms, base, tool)


@dataclass(frozen=True)
class Evaluation:
    """Forward kinematics of a structure at N poses.

    poses: (N, 4, 4) probe in the measurement frame. frames: name -> (N, 4, 4) link frames
    (including "0", the base, and the upper arm). passive: name -> (N,) passive angles [rad].
    jacobian: (N, 6, P) for the requested parameter names, rows [rotation; position].
    """

    poses: np.ndarray
    frames: Mapping[str, np.ndarray]
    passive: dict[str, np.ndarray]
    jacobian: np.ndarray | None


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


def joint_terms(structure: Structure, q: npt.ArrayLike) -> JointTerms:
    """The parameter-independent terms of `evaluate` at joints q (N, n_joints) [rad]."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    commanded = {
        cl.name: _commanded(cl, q) for cl in structure.all_links() if cl.source != "passive"
    }
    return JointTerms(q, commanded, _compliance_factors(structure, q))


def _commanded(cl: ChainLink, q: np.ndarray) -> np.ndarray:
    """Link `cl`'s commanded angle (N,) [rad]: through the joint map, plus its nominal theta."""
    if cl.coeffs:
        angle = q @ np.asarray(cl.coeffs)
        angle += cl.link.theta + cl.offset
        return angle
    return np.full(q.shape[0], cl.link.theta)


def _compliance_factors(structure: Structure, q: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each compliance term's f(c . q + c0) (N,), in `structure.compliance` order."""
    factors = []
    for term in structure.compliance:
        arg = q @ np.asarray(term.coeffs) + term.offset
        factors.append(np.cos(arg) if term.func == "cos" else np.sin(arg))
    return tuple(factors)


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
) -> Evaluation:
    """Probe poses of `structure` at joint values q (N, n_joints) [rad].

    errors: deviations from nominal by parameter name (SI); names not given are 0.
    base_T: measurement-from-robot-base transform before the base parameters (4x4);
    tool_T: last-frame-from-probe transform (4x4). jacobian: parameter names for the columns.
    terms: `joint_terms(structure, q)` of this very q, for evaluations of the same poses at
    many parameter vectors (None: computed here).

    The stages: the joints' deflections (`_deflections`), the driven links' angles
    (`_driven_angles`), the loop's passive angles (`_close_loop`), the frames of the chain
    (`_chain_frames`), then, if asked, the Jacobian (`_jacobian`).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if terms is not None and terms.q is not q:
        raise CalibError("evaluate: terms are joint_terms() of other joints than q")
    e = errors or {}
    _check_parameters(structure, e)
    base_T = np.eye(4) if base_T is None else np.asarray(base_T, dtype=float)
    tool_T = np.eye(4) if tool_T is None else np.asarray(tool_T, dtype=float)
    want = jacobian is not None
    gcols = structure._gravity_columns
    need_gravity = want and any(name in gcols for name in jacobian or ())
    factors, commanded = (None, None) if terms is None else (terms.factors, terms.commanded)
    deflection, basis, grav_Y = _deflections(structure, q, e, need_gravity, factors)
    angles = _driven_angles(structure, q, e, deflection, commanded)
    passive, closure_d = _close_loop(structure, angles, e, want)
    angles.update(passive)
    chain = _chain_frames(structure, angles, e, base_T)
    poses = chain_batch.poses(chain.G[-1], tool_T)
    if jacobian is None:
        return Evaluation(poses, chain.frames, passive, None)
    if structure.closure is not None and structure.closure_kind == "spatial":
        closure_d = _spatial_closure_derivatives(structure, chain.frames, chain.prev, angles)
    J = _jacobian(structure, jacobian, angles, chain, poses[:, :3, 3], closure_d, basis, grav_Y)
    return Evaluation(poses, chain.frames, passive, J)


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
) -> dict[str, np.ndarray]:
    """Total joint angle (N,) [rad] of every link but the loop's passive ones: the commanded
    angle through the joint map (theta, offset; `JointTerms.commanded` where given), plus the
    theta error and the deflection."""
    angles: dict[str, np.ndarray] = {}
    for cl, name, theta_key in structure._driven:
        angle = _commanded(cl, q) if commanded is None else commanded[name]
        angles[name] = angle + e.get(theta_key, 0.0) + deflection.get(name, 0.0)
    return angles


def _close_loop(
    structure: Structure, angles: dict[str, np.ndarray], e: dict[str, float], want: bool
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The passive angles of the loop (coupler, lever -> (N,) [rad]; none without a loop) and,
    for the planar closure when the Jacobian is wanted, their derivatives (N, 2) by parameter
    name (the spatial closure's come later, from the frames)."""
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
            want_derivatives=want,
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
    before it (both made when read); base_axes: each base parameter's (direction, point or
    None)."""

    G: np.ndarray
    Gr: np.ndarray
    frames: Mapping[str, np.ndarray]
    prev: Mapping[str, np.ndarray]
    base_axes: dict[str, tuple]


def _link_values(structure: Structure, e: dict[str, float]) -> np.ndarray:
    """(4, L) d, a, alpha, beta of the chain's links (and the upper arm last) with errors."""
    nominal, keys = structure._link_table
    return nominal + np.array([e.get(k, 0.0) for k in keys]).reshape(nominal.shape)


def _chain_frames(
    structure: Structure, angles: dict[str, np.ndarray], e: dict[str, float], base_T: np.ndarray
) -> _ChainFrames:
    """The frames of the chain (and of the upper arm, off the chain, where there is a loop)
    after the base transform with its errors, for all poses at once (`calib.robot.chain_batch`)."""
    base_err = {k: e.get(f"{k}_0", 0.0) for k in BASE_KINDS}
    B, base_axes = _base_transform(base_T, base_err)
    cz = structure.closure
    th = np.array([angles[name] for name in structure._link_names])
    cos, sin = np.cos(th), np.sin(th)
    CT = chain_batch.link_matrices(*_link_values(structure, e))
    L = len(structure.chain)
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
    return _ChainFrames(G, Gr, chain_batch.LazyFrames(soa), chain_batch.LazyFrames(prev), base_axes)


def _chain_screws(chain: _ChainFrames, p: np.ndarray) -> np.ndarray:
    """Eq. 9 at the current frames for every chain link at once, component-major:
    (len(COL_KINDS), 6, L, N), [k, :, l] the screw (6, N) of kind COL_KINDS[k] of chain link l
    at the probe point p (N, 3). Each component of each screw is a contiguous row of N values,
    so every product below runs over L * N numbers at once (with the components last, each
    numpy loop would run over 3)."""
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

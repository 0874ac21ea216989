"""The robot as the kinematics evaluates it: the chain of links (`ChainLink`), the closures of
its loops (`Closure`), the compliance terms, and the `Structure` built from a description
(`parallelogram_structure` for the Smart H4's four-bar, `serial_structure` for plain arms).
Split from calib.robot.kinematics (issue 27, phase 2), which evaluates it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal, Protocol

import numpy as np

from calib.errors import CalibError
from calib.robot.description import KINDS, Link, Robot

BASE_KINDS = ("a", "b", "alpha", "beta", "theta", "d")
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
    def _plans(self) -> dict[tuple[tuple[str, ...], tuple[str, ...]], np.ndarray]:
        return {}

    @cached_property
    def _fused(self) -> dict[bool, object]:
        """`calib.robot.fused`'s tables of this structure, by whether joint terms turn rows."""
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


def link_values(structure: Structure, e: dict[str, float]) -> np.ndarray:
    """(4, L) d, a, alpha, beta of the chain's links (and the upper arm last) with errors e
    (`Structure._link_table`'s order)."""
    nominal, keys = structure._link_table
    return nominal + np.array([e.get(k, 0.0) for k in keys]).reshape(nominal.shape)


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
    if robot.extra_loops:  # a palletizer: every loop closes there
        raise CalibError(
            f"{robot.path}: robot {robot.name} has [[loops]]: its loop model is "
            "calib.robot.double_loop.double_loop_structure"
        )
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
        if robot.extra_loops:  # a palletizer: its levelled wrist plate is a coupled joint
            raise CalibError(
                f"{robot.path}: robot {robot.name} has [[loops]]: its serial chain is "
                "calib.robot.double_loop.equivalent_serial_structure"
            )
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

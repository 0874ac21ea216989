"""A robot description derived from a URDF (`h4 describe`), and a description checked against one.

Reading (`read_urdf`): the stdlib XML parser; joints with their origin (xyz, fixed-axis rpy;
an rpy angle within `RIGHT_ANGLE_SNAP_RAD` of a multiple of 90 deg is read as that multiple, a
truncated pi), axis, type and limits. `serial_chain` walks from the base link (the root, or
`--base`) to the tip link (the only leaf, or `--tip`), folding fixed joints into the origins; it
refuses a prismatic or other non-revolute joint, a revolute joint without an `<axis>`, a branch
without a tip, a loop (a link that is the child of two joints), and a chain of other than 6 or
7 joints.

Derivation (`derive_links`), all at the URDF's zero joints, in the base link's frame: each
revolute joint is a line (its origin, its signed axis). Frame k-1 (z along joint k's axis, the
base frame before joint 1) is carried to frame k (z along joint k+1's axis) by one link
`Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta)`: the common normal (DH: beta = 0) where the axes are
not parallel; Hayati's construction (d = 0: the origin where axis k+1 crosses the x-y plane of
frame k-1, alpha and beta turning z onto it) where they are parallel within `PARALLEL_DEG`.
The z axes are the URDF's signed axes, so each chain angle equals the URDF joint value (the
joint map is the identity). Where the base frame's z is not joint 1's axis (KUKA's axis 1 is
-z), a fixed link `base` carries the base to frame 0; the last link carries frame N-1 to the tip
link's frame along the tip's z line, and what remains (a turn about and a shift along z) is a
fixed link after it, unless it folds into the last link exactly.

Check (`check_description`): at random URDF joints within the limits, the description's chain
angles set to them (its controller joints solved from its joint map), each joint's axis line
and the flange against the URDF chain; the first joint whose axis disagrees is named.
"""

from __future__ import annotations

import datetime
import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import CalibError
from calib.robot.description import Robot

PARALLEL_DEG = 1.0  # consecutive axes closer than this to parallel get Hayati's beta
TOLERANCE_M = 1e-9  # `h4 describe --check`: 1e-6 mm
# An <origin rpy> angle this close to a multiple of 90 deg is that multiple: URDFs write pi to 4-9
# digits (ROS-I motoman's `rpy="3.1415926 -1.570796 0"`), else a 30 nm link and a spare offset.
RIGHT_ANGLE_SNAP_RAD = 1e-5
README_SECTION = "docs/own-robot.md"


class UrdfError(CalibError):
    """A URDF that `h4 describe` cannot turn into a description; element: the joint or link
    at fault (None when the file itself is)."""

    def __init__(self, message: str, *, path: str, element: str | None = None) -> None:
        super().__init__(message, path=path)
        self.element = element


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: origin (4x4 in the parent link), unit axis (None where absent)."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray | None
    limits: tuple[float, float] | None  # [rad]


@dataclass(frozen=True)
class Urdf:
    path: str
    name: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]


@dataclass(frozen=True)
class SerialChain:
    """The revolute joints from base to tip: `joints`, and the fixed transform before each
    (`before[k]`, from the previous joint's child frame) and after the last (`after`)."""

    base: str
    tip: str
    joints: tuple[UrdfJoint, ...]
    before: tuple[np.ndarray, ...]
    after: np.ndarray

    def frames(self, q: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Each revolute joint's frame (before its rotation) and the tip, at joint values q."""
        T = np.eye(4)
        out = []
        for pre, joint, qi in zip(self.before, self.joints, q):
            T = T @ pre
            out.append(T)
            R = np.eye(4)
            R[:3, :3] = _rodrigues(joint.axis, float(qi))  # type: ignore[arg-type]
            T = T @ R
        return out, T @ self.after


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _right_angle(v: float) -> float:
    """v [rad], or the multiple of pi/2 within RIGHT_ANGLE_SNAP_RAD of it (a truncated pi)."""
    k = round(v / (math.pi / 2))
    return k * math.pi / 2 if abs(v - k * math.pi / 2) < RIGHT_ANGLE_SNAP_RAD else v


def _numbers(text: str | None, n: int, path: str, where: str) -> list[float]:
    if text is None:
        return [0.0] * n
    try:
        v = [float(x) for x in text.split()]
    except ValueError:
        v = []
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise UrdfError(
            f"{path}: {where}: expected {n} numbers, got {text!r}", path=path, element=where
        )
    return v


def _joint(el: ET.Element, path: str) -> UrdfJoint:
    name = el.get("name") or "?"
    where = f"joint {name!r}"
    kind = el.get("type") or ""
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise UrdfError(
            f"{path}: {where}: needs <parent link=...> and <child link=...>",
            path=path,
            element=name,
        )
    T = np.eye(4)
    origin = el.find("origin")
    if origin is not None:
        T[:3, 3] = _numbers(origin.get("xyz"), 3, path, f"{where} <origin xyz>")
        rpy = _numbers(origin.get("rpy"), 3, path, f"{where} <origin rpy>")
        T[:3, :3] = _rpy(*[_right_angle(v) for v in rpy])
    axis = None
    ax = el.find("axis")
    if ax is not None:
        a = np.array(_numbers(ax.get("xyz"), 3, path, f"{where} <axis xyz>"))
        if np.linalg.norm(a) < 1e-12:
            raise UrdfError(f"{path}: {where}: <axis xyz> is zero", path=path, element=name)
        axis = a / np.linalg.norm(a)
    limits = None
    lim = el.find("limit")
    if lim is not None and lim.get("lower") is not None and lim.get("upper") is not None:
        lo = _numbers(lim.get("lower"), 1, path, f"{where} <limit lower>")[0]
        hi = _numbers(lim.get("upper"), 1, path, f"{where} <limit upper>")[0]
        if not lo < hi:
            raise UrdfError(
                f"{path}: {where}: <limit> lower {lo} is not below upper {hi}",
                path=path,
                element=name,
            )
        limits = (lo, hi)
    return UrdfJoint(name, kind, str(parent.get("link")), str(child.get("link")), T, axis, limits)


def _end_links(urdf: Urdf, link: str) -> list[str]:
    """The links below `link` that no joint continues (depth first; cycles refused before)."""
    below = [j.child for j in urdf.joints if j.parent == link]
    return [end for child in below for end in _end_links(urdf, child)] if below else [link]


def read_urdf(path: str | Path) -> Urdf:
    """The links and joints of a URDF file; UrdfError (one line) for a file that is not one."""
    p = str(path)
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise UrdfError(f"{p}: not valid XML: {exc}", path=p) from None
    if root.tag != "robot":
        raise UrdfError(f"{p}: not a URDF (the root element is <{root.tag}>, not <robot>)", path=p)
    links = tuple(str(el.get("name")) for el in root.findall("link"))
    joints = tuple(_joint(el, p) for el in root.findall("joint"))
    for j in joints:
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in links:
                raise UrdfError(
                    f"{p}: joint {j.name!r}: {role} link {link!r} is not a <link>",
                    path=p,
                    element=j.name,
                )
    return Urdf(p, str(root.get("name", Path(p).stem)), links, joints)


def serial_chain(urdf: Urdf, base: str | None = None, tip: str | None = None) -> SerialChain:
    """The path from base to tip, checked (see the module docstring)."""
    p = urdf.path
    parent_of: dict[str, UrdfJoint] = {}
    for j in urdf.joints:
        if j.child in parent_of:
            other = parent_of[j.child].name
            raise UrdfError(
                f"{p}: link {j.child!r} is the child of joints {other!r} and {j.name!r}: "
                "a closed loop, not a serial chain",
                path=p,
                element=j.child,
            )
        parent_of[j.child] = j
    _check_acyclic(parent_of, p)
    for name in (base, tip):
        if name is not None and name not in urdf.links:
            raise UrdfError(
                f"{p}: no link {name!r} (links: {', '.join(urdf.links)})", path=p, element=name
            )
    if base is None:
        roots = [lk for lk in urdf.links if lk not in parent_of]
        if len(roots) != 1:
            raise UrdfError(
                f"{p}: {len(roots)} root links ({', '.join(roots)}): give --base", path=p
            )
        base = roots[0]
    if tip is None:
        tip = base
        while True:
            children = [j for j in urdf.joints if j.parent == tip]
            if not children:
                break
            if len(children) > 1:
                names = ", ".join(j.child for j in children)
                ends = f"the links that end a branch: {', '.join(_end_links(urdf, tip))}"
                why = f"give --tip LINK, the chain's last link ({ends}; in ROS-I's URDFs, tool0)"
                raise UrdfError(f"{p}: link {tip!r} branches ({names}): {why}", path=p, element=tip)
            tip = children[0].child
    path_joints: list[UrdfJoint] = []
    link = tip
    while link != base:
        if link not in parent_of:
            raise UrdfError(
                f"{p}: link {tip!r} does not hang below link {base!r}", path=p, element=tip
            )
        path_joints.append(parent_of[link])
        link = parent_of[link].parent
    path_joints.reverse()
    return _fold_fixed(urdf, base, tip, path_joints)


def _check_acyclic(parent_of: dict[str, UrdfJoint], p: str) -> None:
    """A UrdfError naming the joints of a cycle (a link its own ancestor: a joint from a link
    to itself, or a ring of joints no root reaches), which would make every walk up or down
    the tree endless."""
    done: set[str] = set()
    for start in parent_of:
        seen: list[str] = []
        link = start
        while link in parent_of and link not in done and link not in seen:
            seen.append(link)
            link = parent_of[link].parent
        if link in seen:
            ring = seen[seen.index(link) :]
            names = ", ".join(repr(parent_of[lk].name) for lk in reversed(ring))
            raise UrdfError(
                f"{p}: joints {names} form a cycle (link {link!r} is its own ancestor): a "
                "URDF is a tree",
                path=p,
                element=link,
            )
        done.update(seen)


def _fold_fixed(urdf: Urdf, base: str, tip: str, path: list[UrdfJoint]) -> SerialChain:
    p = urdf.path
    joints, before = [], []
    pending = np.eye(4)
    for j in path:
        if j.kind == "fixed":
            pending = pending @ j.origin
            continue
        if j.kind not in ("revolute", "continuous"):
            raise UrdfError(
                f"{p}: joint {j.name!r} is {j.kind}: h4 describe takes revolute joints only",
                path=p,
                element=j.name,
            )
        if j.axis is None:
            raise UrdfError(
                f"{p}: joint {j.name!r} has no <axis>: write the axis it turns about",
                path=p,
                element=j.name,
            )
        joints.append(j)
        before.append(pending @ j.origin)
        pending = np.eye(4)
    if len(joints) not in (6, 7):
        raise UrdfError(
            f"{p}: {len(joints)} revolute joints from {base!r} to {tip!r}: "
            "h4 describe takes 6 or 7",
            path=p,
        )
    return SerialChain(base, tip, tuple(joints), tuple(before), pending)


# --- derivation --------------------------------------------------------------------------


@dataclass(frozen=True)
class DerivedLink:
    name: str
    joint: str  # actuated or fixed
    theta: float
    d: float
    a: float
    alpha: float
    beta: float
    note: str  # where the link comes from, for the file's comment

    def transform(self, q: float = 0.0) -> np.ndarray:
        return _link_T(self.theta + q, self.d, self.a, self.alpha, self.beta)


def _link_T(theta: float, d: float, a: float, alpha: float, beta: float) -> np.ndarray:
    ct, st, ca, sa, cb, sb = (
        math.cos(theta),
        math.sin(theta),
        math.cos(alpha),
        math.sin(alpha),
        math.cos(beta),
        math.sin(beta),
    )
    Rz = np.array([[ct, -st, 0, 0], [st, ct, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    Tz = np.eye(4)
    Tz[2, 3] = d
    Tx = np.eye(4)
    Tx[0, 3] = a
    Rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1.0]])
    Ry = np.array([[cb, 0, sb, 0], [0, 1, 0, 0], [-sb, 0, cb, 0], [0, 0, 0, 1.0]])
    return Rz @ Tz @ Tx @ Rx @ Ry


def _to_line(F: np.ndarray, point: np.ndarray, axis: np.ndarray) -> tuple[float, ...]:
    """(theta, d, a, alpha, beta) of the link from frame F (z: the current axis) to a frame
    whose z is the line (point, axis) in world coordinates: the common normal, or Hayati's
    construction where the two are parallel within PARALLEL_DEG."""
    Rt = F[:3, :3].T
    p = Rt @ (point - F[:3, 3])
    u = Rt @ axis
    if math.sqrt(u[0] ** 2 + u[1] ** 2) < math.sin(math.radians(PARALLEL_DEG)):
        o = p - u * (p[2] / u[2])  # where the line crosses z = 0
        a = math.hypot(o[0], o[1])
        theta = math.atan2(o[1], o[0]) if a > 1e-12 else 0.0
        c, s = math.cos(theta), math.sin(theta)
        v = np.array([c * u[0] + s * u[1], -s * u[0] + c * u[1], u[2]])
        beta = math.asin(max(-1.0, min(1.0, float(v[0]))))
        alpha = math.atan2(-v[1], v[2])
        return theta, 0.0, a, alpha, beta
    # closest points of the z axis (t e_z) and the line (p + s u)
    w = np.cross(np.array([0.0, 0.0, 1.0]), u)
    n = w / np.linalg.norm(w)
    t = float(np.cross(p, u) @ w) / float(w @ w)
    c_pt = np.array([0.0, 0.0, t])
    s_par = float((c_pt - p) @ u)  # foot of c on the line; x along the normal to it
    o = p + s_par * u
    dist = float(np.linalg.norm(o - c_pt))
    if dist <= 1e-12 and (n[0] < -1e-12 or (abs(n[0]) <= 1e-12 and n[1] < 0)):
        n = -n  # intersecting axes: the normal's sign is free; keep theta within +-90 deg
    x = (o - c_pt) / dist if dist > 1e-12 else n
    theta = math.atan2(x[1], x[0])
    alpha = math.atan2(float(np.cross([0.0, 0.0, 1.0], u) @ x), float(u[2]))
    return theta, t, dist, alpha, 0.0


def _clean(v: float, digits: int = 12) -> float:
    """v rounded (a length to 1e-12 m, an angle in degrees to 1e-10 deg) without a -0.0."""
    r = round(v, digits)
    return 0.0 if r == 0 else r


def derive_links(chain: SerialChain) -> list[DerivedLink]:
    """The description's chain (see the module docstring): `base` where needed, `1`..`N`, and a
    fixed link after the last where the tip is not reached by it."""
    frames, T_tip = chain.frames(np.zeros(len(chain.joints)))
    lines = [(F[:3, 3], F[:3, :3] @ j.axis) for F, j in zip(frames, chain.joints)]
    links: list[DerivedLink] = []
    F = np.eye(4)

    def add(name: str, joint: str, values: tuple[float, ...], note: str) -> None:
        nonlocal F
        theta, d, a, alpha, beta = values
        lk = DerivedLink(name, joint, theta, d, a, alpha, beta, note)
        links.append(lk)
        F = F @ lk.transform()

    point, axis = lines[0]
    if not (np.allclose(axis, [0, 0, 1], atol=1e-12) and np.allclose(point[:2], 0, atol=1e-12)):
        add(
            "base",
            "fixed",
            _to_line(F, point, axis),
            f"base {chain.base} -> axis of {chain.joints[0].name}",
        )
    for k, joint in enumerate(chain.joints):
        if k + 1 < len(lines):
            point, axis = lines[k + 1]
            add(
                str(k + 1),
                "actuated",
                _to_line(F, point, axis),
                f"{joint.name}: to the axis of {chain.joints[k + 1].name}",
            )
        else:
            add(
                str(k + 1),
                "actuated",
                _to_line(F, T_tip[:3, 3], T_tip[:3, 2]),
                f"{joint.name}: to the z line of {chain.tip}",
            )
    rest = np.linalg.inv(F) @ T_tip  # a turn about z and a shift along it
    phi, delta = math.atan2(rest[1, 0], rest[0, 0]), float(rest[2, 3])
    last = links[-1]
    s = math.cos(last.alpha)  # +-1: Rx(alpha) Rz(phi) Tz(delta) = Rz(s phi) Tz(s delta) Rx(alpha)
    if abs(abs(s) - 1) < 1e-15 and abs(last.beta) < 1e-12 and abs(last.a) < 1e-12:
        s = round(s)
        theta = math.remainder(last.theta + s * phi, 2 * math.pi)
        links[-1] = DerivedLink(
            last.name, last.joint, theta, last.d + s * delta, 0.0, last.alpha, 0.0, last.note
        )
    elif abs(phi) > 1e-12 or abs(delta) > 1e-12:
        add(str(len(chain.joints) + 1), "fixed", (phi, delta, 0.0, 0.0, 0.0), f"to {chain.tip}")
    _check_reaches(chain, links, T_tip)
    return links


def _check_reaches(chain: SerialChain, links: list[DerivedLink], T_tip: np.ndarray) -> None:
    """The links as they will be written (rounded) carry the base to the tip at zero joints."""
    F = np.eye(4)
    for lk in links:
        F = F @ _link_T(
            math.radians(_clean(math.degrees(lk.theta), 10)),
            _clean(lk.d),
            _clean(lk.a),
            math.radians(_clean(math.degrees(lk.alpha), 10)),
            math.radians(_clean(math.degrees(lk.beta), 10)),
        )
    if np.abs(F - T_tip).max() > TOLERANCE_M:
        raise CalibError(f"{chain.base} -> {chain.tip}: the derived links miss the tip (a bug)")


def _deg(v: float) -> str:
    return repr(_clean(math.degrees(v), 10))


def description_text(chain: SerialChain, urdf: Urdf, name: str, today: str | None = None) -> str:
    """The TOML description of `chain` (see the module docstring), with its provenance."""
    links = derive_links(chain)
    today = today or datetime.date.today().isoformat()
    n = len(chain.joints)
    src = Path(urdf.path).name
    out = [
        f"# {name}: derived by `h4 describe` from the URDF {urdf.path} on {today}",
        f"# (robot {urdf.name!r}, chain {chain.base} -> {chain.tip}).",
        "#",
        "# The chain angles q1..qN are the URDF's joint values (the joint map is the identity):",
        "# " + ", ".join(f"q{k + 1} = {j.name}" for k, j in enumerate(chain.joints)) + ".",
        "# Before calibrating data from the robot's controller, set [joint_map] below to the",
        "# controller's convention (sign, offset_deg, coupling per joint; see the docstring of",
        f"# calib/robot/description.py and {README_SECTION}), and check the result with",
        "# `h4 describe --check` against this URDF and a few poses on the real robot. [limits]",
        "# are then the controller's values: restate them where the map moves a zero or a sign.",
        "",
        "[robot]",
        f"name = {json.dumps(name)}",  # a JSON string is a TOML basic string
        f"title = {json.dumps(f'{urdf.name} (from its URDF)')}",
        f"source = {json.dumps(f'URDF {src}, h4 describe {today}')}",
        "chain = [" + ", ".join(f'"{lk.name}"' for lk in links) + "]",
        "",
    ]
    for lk in links:
        out += [
            f"[[links]]  # {lk.note}",
            f'name = "{lk.name}"',
            f'joint = "{lk.joint}"',
            f"theta_deg = {_deg(lk.theta)}",
            f"d_m = {_clean(lk.d)!r}",
            f"a_m = {_clean(lk.a)!r}",
            f"alpha_deg = {_deg(lk.alpha)}",
            f"beta_deg = {_deg(lk.beta)}",
            "",
        ]
    last_alpha = links[-1].alpha
    out += [
        "# The controller's joint values -> the chain's angles: the identity until you set it,",
        "# e.g. q3 = { sign = -1, offset_deg = 90.0, coupling = { q2 = -1.0 } }",
        "[joint_map]",
        "",
        "# The virtual tool frame 7 (To & Webb Sec. 2.4): alpha_6 + alpha_7 = the last link's",
        "# alpha, so that the nominal frame 7 is the flange.",
        "[tool_frame]",
        f"alpha_6_deg = {_deg(last_alpha - math.pi / 2)}",
        "theta_deg = 0.0",
        "d_m = 0.0",
        "a_m = 0.0",
        "alpha_deg = 90.0",
        "",
        "# From the URDF's <limit> (a continuous joint: +-180), in the chain angles.",
        "[limits]",
    ]
    home = []
    for k, j in enumerate(chain.joints):
        lo, hi = j.limits if j.limits is not None else (-math.pi, math.pi)
        out.append(f"q{k + 1} = [{_deg(lo)}, {_deg(hi)}]  # {j.name}")
        home.append(0.0 if lo <= 0.0 <= hi else (lo + hi) / 2)
    out += [
        "",
        "[home]",
        "q_deg = [" + ", ".join(_deg(h) for h in home) + "]",
        "",
        f"# No [models]: the {n}-joint chain's parameter lists are derived from it.",
    ]
    return "\n".join(out) + "\n"


# --- check -------------------------------------------------------------------------------


@dataclass(frozen=True)
class CheckResult:
    """The largest misfits over the sampled joints: flange position [m] and orientation
    [rad], and per URDF joint its axis line's (the larger of the angle [rad] between the lines
    and the distance of the URDF joint's origin from the description's axis [m]: a wrong link
    or joint value shows at the joints after it, a wrong last one at the flange); `first_bad`
    the first joint whose axis disagrees beyond TOLERANCE_M (None: all agree);
    `constant_flange_turn` [rad]:
    where only the flange's orientation disagrees and by the same rotation at every sample (a
    different flange frame convention), its angle, else None."""

    position: float
    orientation: float
    joints: tuple[tuple[str, float], ...]
    first_bad: str | None
    n: int
    constant_flange_turn: float | None = None

    @property
    def ok(self) -> bool:
        small = self.position < TOLERANCE_M and self.orientation < TOLERANCE_M
        return small and self.first_bad is None


def _actuated(robot: Robot) -> list[str]:
    return [n for n in robot.chain if robot.link(n).joint == "actuated"]


def _controller_joints(robot: Robot, chain_angles: np.ndarray) -> np.ndarray:
    """The controller's joint values whose joint map gives `chain_angles` (M, N) (the links'
    theta offsets not included): the map's linear system solved."""
    rows, offsets = [], []
    for name in _actuated(robot):
        c, off = robot.drive(str(robot.link(name).variable))
        rows.append(c)
        offsets.append(off)
    C = np.array(rows, float)
    if C.shape[0] != C.shape[1] or abs(np.linalg.det(C)) < 1e-12:
        raise CalibError(f"{robot.path}: [joint_map] cannot be inverted to set the chain angles")
    return np.linalg.solve(C, (chain_angles - np.array(offsets)).T).T


_TERM = re.compile(r"^(?:(\d+(?:\.\d*)?(?:[eE][+-]?\d+)?)\*?)?([A-Za-z_]\w*)?$")


def parse_urdf_joints(
    text: str, joints: tuple[str, ...], n_urdf: int
) -> tuple[np.ndarray, np.ndarray]:
    """`--urdf-joints "q1, q2, q3 + q2, -q4, q5 - 90, q6"`: each URDF joint's value (in chain
    order) as a linear combination of the controller's joints, constants in degrees. Returns
    (A, b [rad]) with u = A q + b; CalibError naming the item for anything else."""
    items = [t.replace(" ", "") for t in text.split(",")]
    if len(items) != n_urdf:
        raise CalibError(f"--urdf-joints: {len(items)} expressions for {n_urdf} URDF joints")
    A = np.zeros((n_urdf, len(joints)))
    b = np.zeros(n_urdf)
    for k, item in enumerate(items):
        terms = re.findall(r"[+-]?[^+-]+", item) if item else []
        if not terms or "".join(terms) != item:
            raise CalibError(f"--urdf-joints: item {k + 1} {item!r} is not a sum of joints")
        for term in terms:
            sign = -1.0 if term[0] == "-" else 1.0
            m = _TERM.match(term.lstrip("+-"))
            if m is None or not (m.group(1) or m.group(2)):
                raise CalibError(f"--urdf-joints: item {k + 1}: {term!r} is not NUMBER*JOINT")
            coef = sign * float(m.group(1) or 1.0)
            if m.group(2) is None:
                b[k] += math.radians(coef)
            elif m.group(2) not in joints:
                raise CalibError(
                    f"--urdf-joints: item {k + 1}: no joint {m.group(2)!r} "
                    f"(joints: {', '.join(joints)})"
                )
            else:
                A[k, joints.index(m.group(2))] += coef
    return A, b


def check_description(
    robot: Robot,
    chain: SerialChain,
    n: int = 200,
    seed: int = 0,
    urdf_joints: tuple[np.ndarray, np.ndarray] | None = None,
) -> CheckResult:
    """Compare `robot` with the URDF chain at n random joints: without `urdf_joints`, URDF
    joints within the URDF's limits and the description's chain angles set equal to them;
    with it ((A, b) of `parse_urdf_joints`), controller joints q within the description's
    limits and the URDF fed A q + b."""
    nj = len(chain.joints)
    n_act = len(_actuated(robot))
    if robot.has_loop or n_act != nj:
        raise CalibError(
            f"{robot.path}: {n_act} actuated chain links, the URDF chain "
            f"{chain.base} -> {chain.tip} has {nj} joints"
        )
    rng = np.random.default_rng(seed)
    if urdf_joints is None:
        lo = np.array([j.limits[0] if j.limits else -math.pi for j in chain.joints])
        hi = np.array([j.limits[1] if j.limits else math.pi for j in chain.joints])
        u = rng.uniform(lo, hi, size=(n, nj))
        q = _controller_joints(robot, u)
    else:
        q = rng.uniform(robot.lower, robot.upper, size=(n, len(robot.joints)))
        u = q @ urdf_joints[0].T + urdf_joints[1]
    return _compare(robot, chain, q, u)


def _compare(robot: Robot, chain: SerialChain, q: np.ndarray, u: np.ndarray) -> CheckResult:
    # the nominal chain as the serial model computes it (no base or tool frame), from the
    # kinematics itself: calib.robot imports nothing of calib.fit
    from calib.robot.kinematics import evaluate
    from calib.robot.structure import serial_structure

    ev = evaluate(serial_structure(robot, base=False, tool=False), q)
    before: list[str | None] = []
    prev = None
    for name in robot.chain:
        if robot.link(name).joint == "actuated":
            before.append(prev)
        prev = name
    flange = ev.frames[robot.chain[-1]]
    pos = rot = spread = 0.0
    first_turn = None
    worst = [0.0] * len(chain.joints)
    for i in range(q.shape[0]):
        U, tip = chain.frames(u[i])
        pos = max(pos, float(np.linalg.norm(flange[i, :3, 3] - tip[:3, 3])))
        R = flange[i, :3, :3].T @ tip[:3, :3]
        rot = max(rot, _angle(R))
        first_turn = R if first_turn is None else first_turn
        spread = max(spread, _angle(first_turn.T @ R))
        for k, (F, joint) in enumerate(zip(U, chain.joints)):
            prev_link = before[k]
            D = ev.frames[prev_link][i] if prev_link is not None else np.eye(4)
            axis = F[:3, :3] @ joint.axis
            z = D[:3, 2]
            off = F[:3, 3] - D[:3, 3]
            dist = float(np.linalg.norm(off - (off @ z) * z))
            # the axis line, either way round (a joint map's sign may turn it about -z)
            angle = math.atan2(float(np.linalg.norm(np.cross(z, axis))), abs(float(z @ axis)))
            worst[k] = max(worst[k], angle, dist)
    names = tuple((j.name, w) for j, w in zip(chain.joints, worst))
    bad = next((name for name, w in names if w >= TOLERANCE_M), None)
    turn = None
    if bad is None and pos < TOLERANCE_M and rot >= TOLERANCE_M and spread < TOLERANCE_M:
        turn = rot
    return CheckResult(pos, rot, names, bad, q.shape[0], turn)


def _angle(R: np.ndarray) -> float:
    """The rotation angle of R [rad], accurate near zero."""
    return 2 * math.asin(min(1.0, float(np.linalg.norm(R - np.eye(3))) / 8**0.5))

"""Robot descriptions as data: a TOML file loaded into frozen dataclasses.

Nothing about a particular robot lives in the math: the Smart H4 is `robots/smart_h4.toml`, and
another parallelogram robot is another file of the same shape. Inside, every value is SI
(metres, radians); the file carries degrees, with the unit in the key (`alpha_deg`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from calib.errors import CalibError

ROBOTS_DIR = Path(__file__).parent / "robots"

JointKind = Literal["actuated", "passive", "fixed"]
KINDS = ("theta", "d", "a", "alpha", "beta")


@dataclass(frozen=True)
class Link:
    """One DH/Hayati link: T = Rz(theta + q) Tz(d) Tx(a) Rx(alpha) Ry(beta).

    `theta` is the constant offset [rad] added to the joint variable; for a fixed joint it is
    the whole angle; for a passive joint the loop closure gives the angle and `theta` is unused.
    """

    name: str
    joint: JointKind
    theta: float = 0.0
    d: float = 0.0
    a: float = 0.0
    alpha: float = 0.0
    beta: float = 0.0
    variable: str | None = None  # the joint variable of an actuated link, e.g. "q2p"

    def value(self, kind: str) -> float:
        return float(getattr(self, kind))


@dataclass(frozen=True)
class Parallelogram:
    """Which links form the planar loop, all rotating about axes parallel to z of the frame
    before the crank. Frame `upper_arm` and frame `lever` coincide when the loop is closed."""

    upper_arm: str
    crank: str
    coupler: str
    lever: str
    singularity_margin: float  # [rad]: |sin(q_upper - q_crank)| below sin(margin) is refused


@dataclass(frozen=True)
class Robot:
    """A serial robot whose forearm is driven through a parallelogram.

    `links` holds every link by name (those on `chain` and the upper arm); `chain` is the
    paper's branch from the base to the flange; `tool_link` is the virtual tool frame 7 and
    `tool_alpha_last` the angle the last chain link takes when frame 7 is used.
    """

    name: str
    title: str
    source: str
    joints: tuple[str, ...]
    links: tuple[Link, ...]
    chain: tuple[str, ...]
    parallelogram: Parallelogram
    tool_link: Link
    tool_alpha_last: float
    limits: tuple[tuple[float, float], ...]  # per joint [rad]
    gamma_limits: tuple[float, float]  # loop angle q_upper - q_crank [rad]
    home: tuple[float, ...]  # [rad]
    model_parameters: tuple[tuple[str, tuple[str, ...]], ...] = ()  # identifiable sets
    path: str = ""

    def parameter_list(self, structure: str) -> tuple[str, ...]:
        """The identifiable parameters of `structure` ("serial" or "parallelogram")."""
        for name, names in self.model_parameters:
            if name == structure:
                return names
        raise CalibError(f"{self.path}: [models] has no {structure!r} parameter list")

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        if name == self.tool_link.name:
            return self.tool_link
        valid = ", ".join([lk.name for lk in self.links] + [self.tool_link.name])
        raise CalibError(f"robot {self.name}: no link {name!r} (links: {valid})")

    def chain_links(self, tool: bool) -> tuple[Link, ...]:
        """The links from the base to the flange (tool=False, Table I's flange) or to the
        virtual tool frame 7 (tool=True: the last link's alpha changes, frame 7 follows)."""
        links = [self.link(n) for n in self.chain]
        if tool:
            links[-1] = replace(links[-1], alpha=self.tool_alpha_last)
            links.append(self.tool_link)
        return tuple(links)

    def joint_index(self, variable: str) -> int:
        try:
            return self.joints.index(variable)
        except ValueError:
            raise CalibError(
                f"robot {self.name}: no joint {variable!r} (joints: {', '.join(self.joints)})"
            ) from None

    @property
    def lower(self) -> np.ndarray:
        return np.array([lo for lo, _ in self.limits])

    @property
    def upper(self) -> np.ndarray:
        return np.array([hi for _, hi in self.limits])

    def all_link_names(self, tool: bool = True) -> tuple[str, ...]:
        """Chain links plus the upper arm, in chain order (the upper arm before the crank)."""
        names = list(self.chain)
        names.insert(names.index(self.parallelogram.crank), self.parallelogram.upper_arm)
        if tool:
            names.append(self.tool_link.name)
        return tuple(names)


def _deg(table: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise CalibError(f"{where}: missing {key}")
        return default
    value = table[key]
    if not isinstance(value, int | float) or not math.isfinite(value):
        raise CalibError(f"{where}: {key} must be a finite number, got {value!r}")
    return math.radians(value) if key.endswith("_deg") else float(value)


def _link(table: dict[str, Any], where: str) -> Link:
    name = str(table.get("name", ""))
    joint = table.get("joint", "fixed")
    if joint not in ("actuated", "passive", "fixed"):
        raise CalibError(f"{where}: joint must be actuated, passive or fixed, got {joint!r}")
    variable = table.get("variable")
    if joint == "actuated" and not variable:
        raise CalibError(f"{where}: an actuated link needs a variable")
    return Link(
        name=name,
        joint=joint,
        theta=_deg(table, "theta_deg", where, 0.0),
        d=_deg(table, "d_m", where, 0.0),
        a=_deg(table, "a_m", where, 0.0),
        alpha=_deg(table, "alpha_deg", where, 0.0),
        beta=_deg(table, "beta_deg", where, 0.0),
        variable=variable,
    )


def load_robot(name_or_path: str | Path = "smart_h4") -> Robot:
    """Load a robot description by name (a file in `calib/robots/`) or by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = ROBOTS_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in ROBOTS_DIR.glob("*.toml")))
        raise CalibError(f"{path}: no such robot description (known robots: {known})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CalibError(f"{path}: not valid TOML: {exc}") from None
    return robot_from_dict(data, str(path))


def robot_from_dict(data: dict[str, Any], where: str = "robot") -> Robot:
    """Build a Robot from the parsed TOML tables (also used for descriptions in PARAMS.json)."""
    try:
        head = data["robot"]
        links = tuple(
            _link(t, f"{where}: links[{i}] ({t.get('name', '?')})")
            for i, t in enumerate(data["links"])
        )
        para = data["parallelogram"]
        tool = data["tool_frame"]
        limits = data["limits"]
    except KeyError as exc:
        raise CalibError(f"{where}: missing table or key {exc.args[0]!r}") from None
    joints = tuple(head["joints"])
    names = [lk.name for lk in links]
    for ref in list(head["chain"]) + [para[k] for k in ("upper_arm", "crank", "coupler", "lever")]:
        if ref not in names:
            raise CalibError(f"{where}: link {ref!r} is named but not described")
    for lk in links:
        if lk.variable is not None and lk.variable not in joints:
            raise CalibError(f"{where}: link {lk.name} uses unknown joint {lk.variable!r}")
    lim = []
    for j in joints:
        if j not in limits:
            raise CalibError(f"{where}: limits has no entry for joint {j}")
        lo, hi = (math.radians(v) for v in limits[j])
        if not lo < hi:
            raise CalibError(f"{where}: limits.{j} must be [lower, upper] with lower < upper")
        lim.append((lo, hi))
    glo, ghi = (math.radians(v) for v in limits.get("gamma", [1.0, 179.0]))
    home = tuple(math.radians(v) for v in data.get("home", {}).get("q_deg", [0.0] * len(joints)))
    tool_where = f"{where}: tool_frame"
    return Robot(
        name=str(head["name"]),
        title=str(head.get("title", head["name"])),
        source=str(head.get("source", "")),
        joints=joints,
        links=links,
        chain=tuple(head["chain"]),
        parallelogram=Parallelogram(
            upper_arm=para["upper_arm"],
            crank=para["crank"],
            coupler=para["coupler"],
            lever=para["lever"],
            singularity_margin=math.radians(para.get("singularity_margin_deg", 5.0)),
        ),
        tool_link=Link(
            name=str(int(head["chain"][-1]) + 1) if head["chain"][-1].isdigit() else "tool",
            joint="fixed",
            theta=_deg(tool, "theta_deg", tool_where, 0.0),
            d=_deg(tool, "d_m", tool_where, 0.0),
            a=_deg(tool, "a_m", tool_where, 0.0),
            alpha=_deg(tool, "alpha_deg", tool_where, 0.0),
            beta=_deg(tool, "beta_deg", tool_where, 0.0),
        ),
        tool_alpha_last=_deg(tool, "alpha_6_deg", tool_where),
        limits=tuple(lim),
        gamma_limits=(glo, ghi),
        home=home,
        model_parameters=tuple(
            (str(k), tuple(str(n) for n in v)) for k, v in data.get("models", {}).items()
        ),
        path=where,
    )


def robot_to_dict(robot: Robot) -> dict[str, Any]:
    """The TOML tables of a robot (degrees at the edge), for PARAMS.json and new descriptions."""

    def link_table(lk: Link) -> dict[str, Any]:
        t: dict[str, Any] = {"name": lk.name, "joint": lk.joint}
        if lk.variable:
            t["variable"] = lk.variable
        t.update(
            theta_deg=math.degrees(lk.theta),
            d_m=lk.d,
            a_m=lk.a,
            alpha_deg=math.degrees(lk.alpha),
            beta_deg=math.degrees(lk.beta),
        )
        return t

    p = robot.parallelogram
    limits: dict[str, list[float]] = {
        j: [math.degrees(lo), math.degrees(hi)] for j, (lo, hi) in zip(robot.joints, robot.limits)
    }
    limits["gamma"] = [math.degrees(v) for v in robot.gamma_limits]
    tool = link_table(robot.tool_link)
    return {
        "robot": {
            "name": robot.name,
            "title": robot.title,
            "source": robot.source,
            "joints": list(robot.joints),
            "chain": list(robot.chain),
        },
        "links": [link_table(lk) for lk in robot.links],
        "parallelogram": {
            "upper_arm": p.upper_arm,
            "crank": p.crank,
            "coupler": p.coupler,
            "lever": p.lever,
            "singularity_margin_deg": math.degrees(p.singularity_margin),
        },
        "tool_frame": {
            "alpha_6_deg": math.degrees(robot.tool_alpha_last),
            **{k: v for k, v in tool.items() if k.endswith(("_deg", "_m"))},
        },
        "limits": limits,
        "home": {"q_deg": [math.degrees(v) for v in robot.home]},
        "models": {k: list(v) for k, v in robot.model_parameters},
    }

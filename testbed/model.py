"""The true robot in MuJoCo: one mapping from DH/Hayati parameters to body frames (MjSpec).

`build_spec(robot, errors, physics)` writes the whole model: the kinematic tree is the paper's
branch 1 -> 2' -> 3' -> 4' -> forearm -> 4 -> 5 -> 6 -> flange -> probe, the upper arm 2 is its
own branch from link 1 ending in a pin on an axial slide along the joint-3 axis (z of frame 2),
and a `connect` equality (site semantics) holds the pin at the origin of frame 4'. Every body
pose comes from `link_transforms`, so the committed nominal XML (`write_nominal_xml`) and every
perturbed robot are the same code with different numbers.

Body frames: body `link_<L>` carries the joint of link L (about its z axis, through its origin)
and sits at frame L-1; its children sit at frame L = Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta)
(Eq. 7, theta = the constant offset plus its error; the joint adds the variable). The world
frame is the robot's nominal base frame; the base errors place body `base` (Eq. 21).

This module describes what is built (`Layout`, `Physics`, `TrueRobot`, `link_transforms`,
`planar_passive`); the building itself (`build_spec`, `build_true_robot`, the XML files) is
testbed.model_build (split in issue 27, phase 2).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from calib.errors import SingularConfigurationError
from calib.robot.description import Link, Robot, load_robot
from calib.robot.four_bar import solve_closure
from calib.robot.transforms import dh_transforms, rot_x, rot_y, rot_z
from testbed import effects as fx
from testbed.parameters import TestbedError

MJCF_ROOT = Path(__file__).resolve().parent.parent / "mjcf"
SLIDE_JOINT = "pin_slide"


@dataclass(frozen=True)
class Layout:
    """MuJoCo names of a robot's joints, all from its description: joint `joint_<link>` turns
    body `link_<link>`. actuated: in robot.joints order (the link each variable drives);
    passive: the loop's coupler and lever; springs: the joints that carry the arm's weight
    (the loop's upper arm and crank, or a plain arm's shoulder and elbow); free: what the
    statics solves for (springs, passive, the loop's pin slide); held: the other actuated
    joints, held at their commands by position servos."""

    actuated: tuple[str, ...]
    passive: tuple[str, ...]
    springs: tuple[str, ...]
    free: tuple[str, ...]
    held: tuple[str, ...]
    folder: Path
    xml: Path


def layout(robot: Robot) -> Layout:
    """The MuJoCo names and files of `robot` (mjcf/<robot name>/<description stem>.xml)."""
    from calib.robot.structure import weight_carrying_links

    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    actuated = tuple(f"joint_{by_var[v]}" for v in robot.joints)
    p = robot.parallelogram
    if p is not None:
        passive: tuple[str, ...] = (f"joint_{p.coupler}", f"joint_{p.lever}")
        springs: tuple[str, ...] = (f"joint_{p.upper_arm}", f"joint_{p.crank}")
        free = springs + passive + (SLIDE_JOINT,)
    else:
        passive = ()
        springs = tuple(f"joint_{n}" for n in weight_carrying_links(robot))
        free = springs
    held = tuple(j for j in actuated if j not in springs)
    folder = MJCF_ROOT / robot.name
    if folder.resolve().parent != MJCF_ROOT.resolve():  # load_robot refuses such names
        raise TestbedError(f"{robot.path}: robot name {robot.name!r} is not a folder name")
    stem = Path(robot.path).stem if robot.path.endswith(".toml") else robot.name
    return Layout(actuated, passive, springs, free, held, folder, folder / f"{stem}.xml")


def joint_values(robot: Robot, q: np.ndarray) -> np.ndarray:
    """MuJoCo hinge values (N, n) of the actuated joints at controller joints q (N, n): the
    joint map's sign, offset and couplings (each link's theta is in its body's placement)."""
    if not robot.joint_map:
        return q
    C = np.array([robot.drive(v)[0] for v in robot.joints])
    o = np.array([robot.drive(v)[1] for v in robot.joints])
    return np.atleast_2d(q) @ C.T + o


_DEFAULT = layout(load_robot())
MJCF_DIR = _DEFAULT.folder  # the default robot's (the Smart H4's) files
ROBOT_XML = _DEFAULT.xml
# The default robot's MuJoCo names (see Layout; other robots: layout(robot)).
ACTUATED_JOINTS = _DEFAULT.actuated
PASSIVE_JOINTS = _DEFAULT.passive
FREE_JOINTS = _DEFAULT.free
HELD_JOINTS = _DEFAULT.held


@dataclass(frozen=True)
class Physics:
    """Masses, stiffnesses and payload of the true robot: assumptions, not in the paper.

    Masses [kg] of the moving parts of a 2.2 m, 60 kg-payload arm of this class (order of a
    Comau Smart H4 of about 1 t); each rigid part is a uniform rod between its joints, so its
    centre of mass is mid-way (README, "Assumptions"). Stiffness [Nm/rad] of joints 2 and 2'
    (gearbox and motor stiffness, as springs about the commanded angles) tuned so that gravity
    moves the tool by about 1 mm at the median configuration.
    """

    gravity: bool = True
    payload_kg: float = 5.0  # TMAC probe and L-bracket at the probe frame
    waist_kg: float = 250.0  # link 1 (held: does not enter the statics)
    upper_arm_kg: float = 150.0  # link 2
    crank_kg: float = 30.0  # link 2'
    counterweight_kg: float = 150.0  # at the end of link 2' (Sec. 4, G2 = Pw lw - P4 l4)
    coupler_kg: float = 40.0  # link 3'
    lever_kg: float = 20.0  # link 4'
    forearm_kg: float = 80.0  # elbow housing (frame 4' to frame 3) with the wrist motors
    wrist_kg: tuple[float, float, float] = (60.0, 40.0, 5.0)  # links 4, 5 (tubes), 6 (flange)
    stiffness_2: float = 1.5e6  # joint 2 [Nm/rad]
    stiffness_2p: float = 1.5e6  # joint 2' [Nm/rad]
    # A plain serial arm (no loop) instead: masses by link [kg] and the stiffness of its
    # weight-carrying joints by link [Nm/rad], from its description's [testbed] table.
    link_kg: tuple[tuple[str, float], ...] = ()
    spring_stiffness: tuple[tuple[str, float], ...] = ()
    # Unmodelled effects (testbed.effects), all off unless asked for.
    effects: fx.Effects = field(default_factory=fx.Effects)

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("link_kg", "spring_stiffness"):
            if not d[k]:
                del d[k]
            else:
                d[k] = dict(d[k])
        del d["effects"]
        if self.effects.any():
            d["effects"] = self.effects.to_dict()
        return d


def physics_for(robot: Robot, **overrides: object) -> Physics:
    """The Physics of `robot`'s true twin: its description's `[testbed]` table (keys: the
    fields of Physics; `link_kg` and `spring_stiffness` as tables by link name) over the
    defaults, then `overrides` (e.g. gravity=False)."""
    import dataclasses
    import json

    table = json.loads(robot.testbed_json) if robot.testbed_json else {}
    names = {f.name for f in dataclasses.fields(Physics)} - {"effects"}
    kw: dict[str, object] = {}
    for key, value in table.items():
        if key not in names:
            raise TestbedError(
                f"{robot.path}: [testbed] {key}: unknown key (keys: {', '.join(sorted(names))})"
            )
        if key in ("link_kg", "spring_stiffness"):
            kw[key] = _by_link(robot, key, value)
        elif key == "wrist_kg":
            kw[key] = tuple(float(v) for v in value)
        else:
            kw[key] = value
    kw.update(overrides)
    return dataclasses.replace(Physics(), **kw)  # type: ignore[arg-type]


def _by_link(robot: Robot, key: str, value: object) -> tuple[tuple[str, float], ...]:
    """A [testbed] table by link name (`link_kg`, `spring_stiffness`), every name a link of
    the robot and, for springs, a joint that carries the weight: a misspelt name would
    otherwise leave that link at the default mass or stiffness without a word."""
    from calib.robot.structure import weight_carrying_links

    if not isinstance(value, dict):
        raise TestbedError(f"{robot.path}: [testbed] {key}: must be a table by link name")
    links = robot.all_link_names(tool=False)
    if key == "spring_stiffness":
        p = robot.parallelogram
        links = (p.upper_arm, p.crank) if p is not None else tuple(weight_carrying_links(robot))
    out = []
    for name, v in value.items():
        if str(name) not in links:
            what = "joints that carry the weight" if key == "spring_stiffness" else "links"
            raise TestbedError(
                f"{robot.path}: [testbed] {key}.{name}: no such link ({what}: {', '.join(links)})"
            )
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
            raise TestbedError(
                f"{robot.path}: [testbed] {key}.{name}: must be a number >= 0, got {v!r}"
            )
        out.append((str(name), float(v)))
    missing = [n for n in robot.chain if n not in value]
    if key == "link_kg" and not robot.has_loop and missing:  # a plain arm's masses: all or none
        raise TestbedError(
            f"{robot.path}: [testbed] link_kg: missing link {missing[0]!r} (a plain arm's "
            f"table gives every link on the chain a mass: {', '.join(robot.chain)})"
        )
    return tuple(out)


@dataclass(frozen=True)
class TrueRobot:
    """A compiled true robot: the MuJoCo model, its spec, and what it was built from."""

    robot: Robot
    errors: dict[str, float]
    physics: Physics
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    tool_T: np.ndarray  # flange (frame 7) from probe, 4x4 [m]
    ids: dict[str, int] = field(default_factory=dict)
    # a robot with [[loops]]: its testbed.double_loop_model.DoubleLoopTwin (testbed.double_loop_sim)
    twin: Any = None

    def qposadr(self, joint: str) -> int:
        return int(self.model.jnt_qposadr[self.model.joint(joint).id])

    def dofadr(self, joint: str) -> int:
        return int(self.model.jnt_dofadr[self.model.joint(joint).id])


def default_tool_T() -> np.ndarray:
    """The L-bracket at the flange: 150 mm out along the flange axis, 100 mm sideways, the
    probe turned 90 deg about the flange y axis (it faces sideways, as a TMAC on a bracket
    does), plus a 5 deg twist so that no axis of the probe is parallel to one of the flange."""
    T = np.eye(4)
    T[:3, :3] = rot_y(math.pi / 2) @ rot_z(math.radians(5.0))
    T[:3, 3] = [0.100, 0.0, 0.150]
    return T


def link_transforms(robot: Robot, errors: Mapping[str, float]) -> dict[str, np.ndarray]:
    """THE mapping: the constant part Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta) of every link
    (nominal + error, tool convention of Sec. 2.4), and "0" = BASE of Eq. 21. Name -> 4x4."""
    e = dict(errors)

    def link_T(lk: Link) -> np.ndarray:
        n = lk.name
        return dh_transforms(
            np.array([lk.theta + e.get(f"theta_{n}", 0.0)]),
            lk.d + e.get(f"d_{n}", 0.0),
            lk.a + e.get(f"a_{n}", 0.0),
            lk.alpha + e.get(f"alpha_{n}", 0.0),
            lk.beta + e.get(f"beta_{n}", 0.0),
        )[0]

    out = {lk.name: link_T(lk) for lk in robot.chain_links(tool=True)}
    if robot.parallelogram is not None:
        out[robot.parallelogram.upper_arm] = link_T(robot.link(robot.parallelogram.upper_arm))
    B = np.eye(4)
    B[:3, 3] = [e.get("a_0", 0.0), e.get("b_0", 0.0), 0.0]
    R = rot_x(e.get("alpha_0", 0.0)) @ rot_y(e.get("beta_0", 0.0)) @ rot_z(e.get("theta_0", 0.0))
    B[:3, :3] = R
    B[:3, 3] += R[:, 2] * e.get("d_0", 0.0)
    out["0"] = B
    return out


def _reach(nominal: dict[str, np.ndarray]) -> float:
    return float(sum(np.linalg.norm(T[:3, 3]) for name, T in nominal.items() if name != "0"))


def _home_config(robot: Robot, errors: Mapping[str, float]) -> dict[str, float]:
    """MuJoCo joint values at robot.home: actuated as commanded, passive from the planar
    closure (minus their constant offsets), slide 0."""
    q = np.asarray(robot.home)[None, :]
    lay = layout(robot)
    out = {jn: float(v) for jn, v in zip(lay.actuated, joint_values(robot, q)[0], strict=True)}
    if robot.parallelogram is None:
        return out
    passive = planar_passive(robot, errors, q)
    for jn, v in zip(lay.passive, passive, strict=True):
        out[jn] = float(v[0])
    out[SLIDE_JOINT] = 0.0
    return out


def planar_passive(robot: Robot, errors: Mapping[str, float], q: np.ndarray) -> tuple:
    """The MuJoCo passive joint values (coupler, lever) from calib's planar closure (the start
    of the equilibrium Newton); raises TestbedError if the loop cannot close."""
    p = robot.loop
    e = errors

    def val(name: str, kind: str) -> float:
        return robot.link(name).value(kind) + e.get(f"{kind}_{name}", 0.0)

    v = joint_values(robot, q)
    iu = robot.joint_index(robot.link(p.upper_arm).variable or "")
    ic = robot.joint_index(robot.link(p.crank).variable or "")
    try:
        th_cp, th_l, _ = solve_closure(
            v[:, iu] + val(p.upper_arm, "theta"),
            v[:, ic] + val(p.crank, "theta"),
            val(p.upper_arm, "a"),
            val(p.crank, "a"),
            val(p.coupler, "a"),
            val(p.lever, "a"),
            p.singularity_margin,
        )
    except SingularConfigurationError as exc:
        raise TestbedError(str(exc)) from None
    return th_cp - val(p.coupler, "theta"), th_l - val(p.lever, "theta")


if __name__ == "__main__":  # `python -m testbed.model` (the files' headers name it): the builder's
    import importlib  # (as __main__ this is no import of testbed.model, so no circle)

    raise SystemExit(importlib.import_module("testbed.model_build").main())

"""Building the true robot's MuJoCo model from a description and its errors: the spec of a
parallelogram robot (`build_spec`) and of a plain serial arm (`_build_serial_spec`), their
inertials, compliance springs, joint ranges and servos, `build_true_robot`, and the MJCF
files written from them (`nominal_xml`, `scene_xml`, `write_nominal_xml`; `python -m
testbed.model_build`). Split from testbed.model (issue 27, phase 2), which describes what is
built (`Layout`, `Physics`, `TrueRobot`, the link transforms).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from calib.robot.description import JointMap, Robot, load_robot
from calib.robot.transforms import quat_from_matrix
from testbed import effects as fx
from testbed.model import (
    Layout,
    Physics,
    TrueRobot,
    _home_config,
    _reach,
    default_tool_T,
    joint_values,
    layout,
    link_transforms,
    physics_for,
)
from testbed.parameters import TestbedError, check_errors

# A link whose nominal frame offset is shorter than this is drawn and weighed as a point: MuJoCo
# refuses a capsule between points this close ("fromto points too close"), and a URDF's
# truncated pi (`rpy="3.1415926 -1.570796 0"`) leaves offsets of tens of nanometres.
MIN_ROD_M = 1e-6


def compile_spec(spec: mujoco.MjSpec, robot: Robot) -> mujoco.MjModel:
    """`spec.compile()`, MuJoCo's refusal (a ValueError) as a one-line TestbedError naming the
    description, so that a twin MuJoCo cannot build is an error line, not a traceback."""
    try:
        return spec.compile()
    except ValueError as exc:
        where = robot.path or robot.name
        text = " ".join(str(exc).split())
        raise TestbedError(
            f"{where}: MuJoCo cannot build the twin of this description: {text}"
        ) from None


def _pose(T: np.ndarray) -> tuple[list[float], list[float]]:
    return [float(v) for v in T[:3, 3]], [float(v) for v in quat_from_matrix(T[:3, :3])]


def _rod_inertial(body: mujoco.MjsBody, mass: float, p0, p1, radius: float) -> None:
    """Uniform solid rod from p0 to p1 (body frame) of the given mass: explicit inertial."""
    _add_inertial(body, [_rod_part(mass, p0, p1, radius)])


def _add_inertial(body: mujoco.MjsBody, parts: list[tuple[float, np.ndarray, np.ndarray]]) -> None:
    """Several point masses with rotational inertia tensors (about their own centres) merged."""
    m = sum(p[0] for p in parts)
    c = np.sum([p[0] * p[1] for p in parts], axis=0) / m
    II = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        r = ci - c
        II += Ii + mi * (r @ r * np.eye(3) - np.outer(r, r))
    body.explicitinertial = True
    body.mass = float(m)
    body.ipos = c.tolist()
    body.fullinertia = [II[0, 0], II[1, 1], II[2, 2], II[0, 1], II[0, 2], II[1, 2]]


def _rod_part(mass: float, p0, p1, radius: float) -> tuple[float, np.ndarray, np.ndarray]:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    L = float(np.linalg.norm(axis))
    u = axis / L if L > 0 else np.array([0.0, 0.0, 1.0])
    i_ax = 0.5 * mass * radius**2
    i_perp = mass * (3 * radius**2 + L**2) / 12.0
    return mass, 0.5 * (p0 + p1), i_perp * np.eye(3) + (i_ax - i_perp) * np.outer(u, u)


def _box_part(mass: float, c, half) -> tuple[float, np.ndarray, np.ndarray]:
    h = np.asarray(half, float)
    Ii = mass / 3.0 * np.diag([h[1] ** 2 + h[2] ** 2, h[0] ** 2 + h[2] ** 2, h[0] ** 2 + h[1] ** 2])
    return mass, np.asarray(c, float), Ii


def _new_spec(robot: Robot, physics: Physics, lay: Layout) -> tuple[mujoco.MjSpec, Any, Any]:
    """An empty spec with the options every twin shares (radians, implicit-fast integrator,
    gravity as `physics` says) and its main default class with the `visual` class (geoms
    that neither collide nor weigh); returns the spec, the main class and the visual class."""
    s = mujoco.MjSpec()
    s.modelname = robot.name
    s.compiler.degree = False
    s.compiler.autolimits = True
    s.option.timestep = 0.002
    s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    s.option.gravity = [0.0, 0.0, -9.81 if physics.gravity else 0.0]
    main = s.add_default(lay.xml.stem, s.default)
    main.joint.damping = [2.0e3, 0.0, 0.0]
    main.joint.armature = 5.0
    main.geom.rgba = [0.95, 0.45, 0.1, 1.0]  # Comau orange
    vis = s.add_default("visual", main)
    vis.geom.contype = 0
    vis.geom.conaffinity = 0
    vis.geom.group = 2
    vis.geom.density = 0.0
    return s, main, vis


def build_spec(
    robot: Robot | None = None,
    errors: Mapping[str, float] | None = None,
    physics: Physics | None = None,
    tool_T: np.ndarray | None = None,
) -> mujoco.MjSpec:
    """The MjSpec of a true robot: nominal `robot` plus `errors` (interfaces.md names, SI)."""
    robot = robot or load_robot()
    if robot.extra_loops:  # a palletizer's twin is its own (issue 28)
        raise TestbedError(
            f"{robot.path}: robot {robot.name} has [[loops]]: its twin is "
            "testbed.double_loop_model (h4 run table4 --robot " + robot.name + "); this "
            "command does not take it yet"
        )
    errors = check_errors(robot, errors or {})
    physics = physics or Physics()
    tool_T = default_tool_T() if tool_T is None else np.asarray(tool_T, float)
    fx.check_effects(robot, physics.effects)
    if robot.parallelogram is None:
        return _build_serial_spec(robot, errors, physics, tool_T)
    T = link_transforms(robot, errors)
    nominal = link_transforms(robot, {})
    p = robot.parallelogram
    lay = layout(robot)
    first = robot.chain[0]

    s, main, vis = _new_spec(robot, physics, lay)
    col = s.add_default("collision", main)
    col.geom.group = 3
    col.geom.density = 0.0
    wrist = s.add_default("wrist", main)
    wrist.joint.armature = 1.0
    wrist.joint.damping = [200.0, 0.0, 0.0]
    passive = s.add_default("passive", main)
    passive.joint.armature = 0.0
    passive.joint.damping = [50.0, 0.0, 0.0]
    held = s.add_default("held", main)
    held.actuator.set_to_position(kp=1.0e6, dampratio=1.0)
    held_wrist = s.add_default("held_wrist", main)
    held_wrist.actuator.set_to_position(kp=1.0e5, dampratio=1.0)

    def rod(body, p0, p1, r, rgba=None, collision=True):
        kw = {} if rgba is None else {"rgba": rgba}
        body.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*p0, *p1],
                      size=[r, 0, 0], **kw)  # fmt: skip
        if collision:
            body.add_geom(default=col, type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*p0, *p1],
                          size=[r, 0, 0])  # fmt: skip

    def child(parent, name, Tc, joint_type=mujoco.mjtJoint.mjJNT_HINGE, joint=None, cls=main):
        pos, quat = _pose(Tc)
        b = parent.add_body(name=name, pos=pos, quat=quat)
        if joint is not None:
            b.add_joint(default=cls, name=joint, type=joint_type, axis=[0, 0, 1])
        return b

    def origin(Tn: np.ndarray) -> list[float]:
        return [float(v) for v in Tn[:3, 3]]

    wb = s.worldbody
    base = child(wb, "base", T["0"])
    base.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.45, 0.15, 0],
                  pos=[0, 0, 0.15], rgba=[0.3, 0.3, 0.3, 1])  # fmt: skip
    l1 = child(base, f"link_{first}", np.eye(4), joint=f"joint_{first}")
    o1 = origin(nominal[first])
    rod(l1, [0, 0, 0.3], o1, 0.25)
    _rod_inertial(l1, physics.waist_kg, [0, 0, 0.3], o1, 0.25)

    # Upper arm: its own branch, ending in the closure pin on a slide along z of frame 2.
    l2 = child(l1, f"link_{p.upper_arm}", T[first], joint=f"joint_{p.upper_arm}")
    o2 = origin(nominal[p.upper_arm])
    rod(l2, [0, 0, 0.25], [o2[0], o2[1], 0.25], 0.12)
    bends = fx.bending_of(physics.effects)
    pin_parent, pin_T = l2, T[p.upper_arm]
    if p.upper_arm in bends:
        pin_parent, pin_T = _bent(l2, p.upper_arm, o2, bends, physics.upper_arm_kg, 0.12, pin_T)
    else:
        _rod_inertial(l2, physics.upper_arm_kg, [0, 0, 0], o2, 0.12)
    pin = child(pin_parent, "pin", pin_T, mujoco.mjtJoint.mjJNT_SLIDE, joint="pin_slide")
    pin.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0],
                 rgba=[0.2, 0.2, 0.9, 1])  # fmt: skip
    pin.add_site(name="pin_site")
    _rod_inertial(pin, 0.1, [0, 0, -0.01], [0, 0, 0.01], 0.02)

    # The paper's branch: crank 2' (coaxial with joint 2), coupler 3', lever 4' + forearm.
    l2p = child(l1, f"link_{p.crank}", T[first], joint=f"joint_{p.crank}")
    o2p = origin(nominal[p.crank])
    rod(l2p, [0, 0, -0.25], [o2p[0], o2p[1], -0.25], 0.08)
    cw = [o2p[0], o2p[1], -0.25]
    l2p.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.15, 0.15, 0.1], pos=cw,
                 rgba=[0.3, 0.3, 0.3, 1])  # fmt: skip
    _add_inertial(l2p, [
        _rod_part(physics.crank_kg, [0, 0, 0], o2p, 0.08),
        _box_part(physics.counterweight_kg, [o2p[0], o2p[1], 0.0], [0.15, 0.15, 0.1]),
    ])  # fmt: skip
    l3p = child(l2p, f"link_{p.coupler}", T[p.crank], joint=f"joint_{p.coupler}", cls=passive)
    o3p = origin(nominal[p.coupler])
    rod(l3p, [0, 0, -0.25], [o3p[0], o3p[1], -0.25], 0.05)
    _rod_inertial(l3p, physics.coupler_kg, [0, 0, 0], o3p, 0.05)
    l4p = child(l3p, f"link_{p.lever}", T[p.coupler], joint=f"joint_{p.lever}", cls=passive)
    o4p = origin(nominal[p.lever])
    rod(l4p, [0, 0, -0.25], [o4p[0], o4p[1], -0.25], 0.06)
    _rod_inertial(l4p, physics.lever_kg, [0, 0, 0], o4p, 0.06)

    forearm = child(l4p, "forearm", T[p.lever])
    forearm.add_site(name="frame_4p_site")
    # Forearm geometry from the nominal frames 3 and 4 (rigid with the lever: no joint).
    names = [lk.name for lk in robot.chain_links(tool=True)]
    after_lever = names[names.index(p.lever) + 1 :]  # "3", "4", "5", "6", "7"
    f3n = nominal[after_lever[0]]
    _add_inertial(forearm, [_rod_part(physics.forearm_kg, [0, 0, 0], f3n[:3, 3], 0.2)])
    rod(forearm, [0, 0, 0], f3n[:3, 3], 0.14)

    # Wrist: links 4, 5, 6 (held), then the flange (frame 7 of Sec. 2.4) and the probe.
    wrist_joints = tuple(f"joint_{n}" for n in after_lever[1:4])
    parent, prevT = forearm, T[after_lever[0]]
    for k, (lname, jname) in enumerate(zip(after_lever[1:4], wrist_joints, strict=True)):
        b = child(parent, f"link_{lname}", prevT, joint=jname, cls=wrist)
        on = origin(nominal[lname])
        if np.linalg.norm(on) > MIN_ROD_M:
            rod(b, [0, 0, 0], on, 0.09 - 0.02 * k, collision=k < 2)
        parent, prevT = b, T[lname]
        if lname in bends:
            parent, prevT = _bent(b, lname, on, bends, physics.wrist_kg[k], 0.08, prevT)
        else:
            _rod_inertial(b, physics.wrist_kg[k], [0, 0, 0], on if any(on) else [0, 0, 0.05], 0.08)
    flange = child(parent, "flange", prevT @ T[after_lever[4]])
    flange.add_site(name="flange_site")
    flange.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.06, 0.01, 0],
                    rgba=[0.3, 0.3, 0.3, 1])  # fmt: skip
    probe = child(flange, "probe", tool_T)
    probe.add_site(name="probe_site", size=[0.01, 0, 0])
    tp = tool_T[:3, 3]
    tR = tool_T[:3, :3]
    # The L-bracket, drawn in the probe frame: up the flange axis, then across to the probe.
    corner = tR.T @ (np.array([0.0, 0.0, tp[2]]) - tp)
    flange_o = tR.T @ (-tp)
    flange.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                    fromto=[0, 0, 0, 0, 0, float(tp[2])], size=[0.015, 0, 0],
                    rgba=[0.6, 0.6, 0.6, 1])  # fmt: skip
    probe.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                   fromto=[*corner.tolist(), 0, 0, 0], size=[0.015, 0, 0],
                   rgba=[0.6, 0.6, 0.6, 1])  # fmt: skip
    probe.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.04, 0.04, 0.03],
                   rgba=[0.1, 0.1, 0.1, 1])  # fmt: skip
    del flange_o
    payload = max(physics.payload_kg, 1e-3)
    _add_inertial(probe, [_box_part(payload, [0, 0, 0], [0.04, 0.04, 0.03])])

    # Contacts between neighbours (and links that share a joint axis) are off.
    b1_, bu, bc = f"link_{first}", f"link_{p.upper_arm}", f"link_{p.crank}"
    bcp, bl = f"link_{p.coupler}", f"link_{p.lever}"
    w4, w5, w6 = (f"link_{n}" for n in after_lever[1:4])
    for b1, b2 in [
        ("base", b1_), (b1_, bu), (b1_, bc), (bu, bc),
        (bu, bcp), (bu, bl), (bu, "forearm"),
        (bc, bcp), (bcp, bl), (bl, "forearm"),
        (bcp, "forearm"), ("forearm", w4), (w4, w5),
        (w5, w6), ("forearm", w5),
    ]:  # fmt: skip
        s.add_exclude(bodyname1=b1, bodyname2=b2)

    # Springs about the commanded angles (springref = home; the testbed sets it per pose).
    home = dict(zip(lay.actuated, joint_values(robot, np.array([robot.home]))[0], strict=True))
    j2 = s.joint(lay.springs[0])
    j2.stiffness = [physics.stiffness_2, 0.0, 0.0]
    j2.springref = home[lay.springs[0]]
    j2p = s.joint(lay.springs[1])
    j2p.stiffness = [physics.stiffness_2p, 0.0, 0.0]
    j2p.springref = home[lay.springs[1]]
    _compliance_springs(s, physics, home)

    # The loop closure: the pin (end of the upper arm, free to slide along the joint-3 axis)
    # is held at the origin of frame 4' on the forearm.
    eq = s.add_equality(name="parallelogram_closure", type=mujoco.mjtEq.mjEQ_CONNECT,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, name1="pin_site",
                        name2="frame_4p_site")  # fmt: skip
    eq.solref = [0.004, 1.0]
    eq.solimp = [0.99, 0.999, 0.001, 0.5, 2.0]

    _joint_ranges_and_servos(s, robot, lay, held, held_wrist)

    # Home keyframe.
    try:
        qhome = _home_config(robot, errors)
    except TestbedError as exc:
        raise TestbedError(
            "error set: the parallelogram 2-2'-3'-4' cannot close at the home configuration "
            f"({str(exc).removeprefix('pose 0: ')})"
        ) from None
    m = compile_spec(s, robot)
    qpos = np.zeros(m.nq)
    for jn, v in qhome.items():
        qpos[m.jnt_qposadr[m.joint(jn).id]] = v
    ctrl = [qhome[a.target] for a in s.actuators]
    s.add_key(name="home", qpos=qpos.tolist(), ctrl=ctrl)
    return s


def _compliance_springs(s: mujoco.MjSpec, physics: Physics, home: dict[str, float]) -> None:
    """The effects' springs at the held joints (`testbed.effects`, compliance): stiffness about
    the commanded angle (springref = home; the statics sets the reference per pose)."""
    for link, k_c in physics.effects.compliance:
        jc = s.joint(f"joint_{link}")
        jc.stiffness = [k_c, 0.0, 0.0]
        jc.springref = home[f"joint_{link}"]


def _bent(
    body: mujoco.MjsBody,
    link: str,
    end: list[float],
    bends: dict[str, tuple[float, float]],
    mass: float,
    radius: float,
    child_T: np.ndarray,
) -> tuple[mujoco.MjsBody, np.ndarray]:
    """Link `link` as a beam (testbed.effects.add_bend): its rod's mass split at the hinges,
    the part beyond them on the new body; returns that body and the pose `child_T` (of the
    link's child in `body`) re-expressed in it."""
    e = np.asarray(end, float)
    bend, Tb = fx.add_bend(body, link, e, bends[link])
    _rod_inertial(body, fx.BEND_AT * mass, [0, 0, 0], fx.BEND_AT * e, radius)
    _rod_inertial(bend, (1 - fx.BEND_AT) * mass, [0, 0, 0], (1 - fx.BEND_AT) * e, radius)
    out = child_T.copy()
    out[:3, 3] -= Tb[:3, 3]
    return bend, out


def serial_link_radius(robot: Robot, name: str) -> float:
    """The radius [m] a plain arm's twin draws link `name`'s rod with: 5 % of the arm's reach
    (the sum of its nominal link offsets) for the first link, thinner along the chain (60 %
    less at the last). The `field` preset's bending takes its tube section from it."""
    links = robot.chain_links(tool=True)
    k = [lk.name for lk in links].index(name)
    r0 = 0.05 * _nominal_reach(robot)
    return r0 * (1.0 - 0.6 * k / max(len(links) - 2, 1))


@lru_cache(maxsize=16)
def _nominal_reach(robot: Robot) -> float:
    """The sum of the nominal link offsets [m] (a campaign with thermal growth builds a twin
    per pose, each asking it once per link)."""
    return _reach(link_transforms(robot, {}))


def _build_serial_spec(
    robot: Robot, errors: Mapping[str, float], physics: Physics, tool_T: np.ndarray
) -> mujoco.MjSpec:
    """The MjSpec of a plain serial arm: base -> link_1 -> ... -> link_N -> flange -> probe,
    body `link_<L>` at frame L-1 with joint `joint_<L>` about its z, its children at frame L
    (`link_transforms`, the same mapping as the loop robots'). Each link a uniform rod from its
    joint to the next frame's origin, of the mass `physics.link_kg` gives it; springs about the
    commanded angles on the weight-carrying joints (`Layout.springs`); the other joints held by
    position servos. The physics' effects (`testbed.effects`) as for the loop robots: springs
    at the compliant held joints, bending links split at a third of their tube."""
    T = link_transforms(robot, errors)
    nominal = link_transforms(robot, {})
    lay = layout(robot)
    r0 = serial_link_radius(robot, robot.chain[0])

    s, main, vis = _new_spec(robot, physics, lay)
    held = s.add_default("held", main)
    held.actuator.set_to_position(kp=1.0e6, dampratio=1.0)
    held_wrist = s.add_default("held_wrist", main)
    held_wrist.actuator.set_to_position(kp=1.0e5, dampratio=1.0)

    def child(parent, name, Tc, joint=None):
        pos, quat = _pose(Tc)
        b = parent.add_body(name=name, pos=pos, quat=quat)
        if joint is not None:
            b.add_joint(default=main, name=joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        return b

    masses = dict(physics.link_kg)
    bends = fx.bending_of(physics.effects)
    base = child(s.worldbody, "base", T["0"])
    base.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[2 * r0, r0, 0],
                  pos=[0, 0, r0], rgba=[0.3, 0.3, 0.3, 1])  # fmt: skip
    parent, prevT = base, np.eye(4)
    links = robot.chain_links(tool=True)
    for lk in links[:-1]:
        joint = f"joint_{lk.name}" if lk.joint == "actuated" else None
        b = child(parent, f"link_{lk.name}", prevT, joint=joint)
        end = [float(v) for v in nominal[lk.name][:3, 3]]
        r = serial_link_radius(robot, lk.name)
        if np.linalg.norm(end) > MIN_ROD_M:
            b.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *end],
                       size=[r, 0, 0])  # fmt: skip
        mass = max(masses.get(lk.name, 1.0), 1e-3)
        parent, prevT = b, T[lk.name]
        if lk.name in bends:  # the link as a beam (testbed.effects.add_bend)
            parent, prevT = _bent(b, lk.name, end, bends, mass, r, prevT)
        else:
            rod_end = end if np.linalg.norm(end) > MIN_ROD_M else [0.0, 0.0, r]
            _rod_inertial(b, mass, [0, 0, 0], rod_end, r)
    flange = child(parent, "flange", prevT @ T[links[-1].name])
    flange.add_site(name="flange_site")
    probe = child(flange, "probe", tool_T)
    probe.add_site(name="probe_site", size=[0.1 * r0, 0, 0])
    probe.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.4 * r0] * 3,
                   rgba=[0.1, 0.1, 0.1, 1])  # fmt: skip
    _add_inertial(probe, [_box_part(max(physics.payload_kg, 1e-3), [0, 0, 0], [0.4 * r0] * 3)])

    home = dict(zip(lay.actuated, joint_values(robot, np.array([robot.home]))[0], strict=True))
    stiff = dict(physics.spring_stiffness)
    defaults = (physics.stiffness_2, physics.stiffness_2p)
    for jn, k_default in zip(lay.springs, defaults, strict=True):
        j = s.joint(jn)
        j.stiffness = [float(stiff.get(jn.removeprefix("joint_"), k_default)), 0.0, 0.0]
        j.springref = home[jn]
    _compliance_springs(s, physics, home)
    _joint_ranges_and_servos(s, robot, lay, held, held_wrist)
    m = compile_spec(s, robot)
    qpos = np.zeros(m.nq)
    for jn, v in home.items():
        qpos[m.jnt_qposadr[m.joint(jn).id]] = v
    s.add_key(name="home", qpos=qpos.tolist(), ctrl=[home[a.target] for a in s.actuators])
    return s


def _joint_ranges_and_servos(
    s: mujoco.MjSpec,
    robot: Robot,
    lay: Layout,
    held: mujoco.MjsDefault,
    held_wrist: mujoco.MjsDefault,
) -> None:
    """Joint ranges (the limits where the joint map is the identity: MuJoCo's joint is then the
    controller's) and the position servos of the held joints (the first, heavier, one stiffer)."""
    lower, upper = robot.lower, robot.upper
    for j, var in enumerate(robot.joints):
        jn = lay.actuated[j]
        identity = robot.map_of(var) == JointMap(var)
        lo, hi = (float(lower[j]), float(upper[j])) if identity else (-1e3, 1e3)
        if identity:
            s.joint(jn).range = [lo, hi]
        if jn in lay.held:
            cls = held if jn == lay.actuated[0] else held_wrist
            s.add_actuator(name=jn.replace("joint", "actuator"), default=cls, target=jn,
                           trntype=mujoco.mjtTrn.mjTRN_JOINT, ctrlrange=[lo, hi])  # fmt: skip


def build_true_robot(
    robot: Robot | None = None,
    errors: Mapping[str, float] | None = None,
    physics: Physics | None = None,
    tool_T: np.ndarray | None = None,
) -> TrueRobot:
    """Compile a true robot (nominal + errors). Raises TestbedError for unknown parameter names
    or an error set whose loop cannot close at the home configuration."""
    robot = robot or load_robot()
    errs = check_errors(robot, errors or {})
    physics = physics or Physics()
    tool = default_tool_T() if tool_T is None else np.asarray(tool_T, float)
    if robot.has_double_loop:  # a palletizer: its twin closes every loop (issue 28)
        from testbed.double_loop_sim import build_double_loop_true_robot

        return build_double_loop_true_robot(robot, errs, physics, tool)
    spec = build_spec(robot, errs, physics, tool)
    model = compile_spec(spec, robot)
    sites = ("pin_site", "frame_4p_site") if robot.has_loop else ()
    ids = {name: model.site(name).id for name in (*sites, "probe_site", "flange_site")}
    return TrueRobot(robot, errs, physics, spec, model, tool, ids)


def xml_header(robot: Robot) -> str:
    lay = layout(robot)
    stem = lay.xml.stem
    return f"""<!--
  {robot.title}: the nominal true robot of the testbed.
  Source: {robot.source}.
  GENERATED by `python -m testbed.model {stem}` from calib/robots/{stem}.toml through
  testbed.model.build_spec; do not edit by hand (tests/test_testbed_model.py and
  tests/test_testbed_robots.py check it is up to date). Numbers are printed to 6 significant
  digits; the testbed builds its robots through MjSpec at full precision. Provenance of every
  number: README.md beside this file.
-->
"""


CLOSURE_COMMENT = """\
    <!-- Closes the parallelogram 2-2'-3'-4': the pin at the end of the upper arm (frame 2,
         free to slide along the joint-3 axis z2) is held at the origin of frame 4' on the
         forearm. Site semantics: a body-anchored connect would take its anchor from qpos0,
         where the loop is folded. The slide leaves 3 equations for 3 unknowns whatever the
         out-of-plane errors, where a revolute parallelogram or a plain connect would be
         over-constrained once the axes are not exactly parallel. -->
"""


def nominal_xml(robot: Robot | None = None) -> str:
    """The text of mjcf/<robot>/<robot>.xml: the nominal robot with its twin's masses and
    springs (`physics_for`: the description's [testbed] table), generated."""
    robot = robot or load_robot()
    if robot.has_double_loop:  # a palletizer's twin is its own (issue 28)
        from testbed.double_loop_model import nominal_twin_xml

        return nominal_twin_xml(robot)
    xml = build_spec(robot, physics=physics_for(robot)).to_xml()
    xml = xml.replace("  <equality>\n", "  <equality>\n" + CLOSURE_COMMENT, 1)
    return xml_header(robot) + xml


def scene_xml(robot: Robot) -> str:
    """A scene for a robot without a hand-written one: the robot, a floor, a light and a
    tracker on its tripod, sized from the robot's reach."""
    lay = layout(robot)
    reach = _reach(link_transforms(robot, {}))
    d = 2.0 * reach
    return f"""<!--
  Scene for the {robot.title} testbed robot: the robot, a floor, a light and a laser tracker on
  its tripod (drawn {d:.3g} m in front of the robot; the simulated tracker of testbed.tracker
  may be placed elsewhere). GENERATED by `python -m testbed.model {lay.xml.stem}`. View it with
    python -m mujoco.viewer --mjcf mjcf/{robot.name}/scene.xml
-->
<mujoco model="{robot.name} scene">
  <include file="{lay.xml.name}"/>

  <statistic center="{0.4 * reach:.3g} 0 {0.4 * reach:.3g}" extent="{1.5 * reach:.3g}"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20"/>
  </visual>

  <worldbody>
    <light pos="0 0 {3 * reach:.3g}" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" type="plane" rgba="0.2 0.3 0.4 1"/>
    <body name="tracker" pos="{d:.3g} {-0.25 * d:.3g} 0">
      <geom type="cylinder" size="0.03 0.7" pos="0 0 0.7" rgba="0.2 0.2 0.2 1" contype="0"
        conaffinity="0"/>
      <geom type="box" size="0.12 0.1 0.15" pos="0 0 1.55" rgba="0.85 0.85 0.8 1" contype="0"
        conaffinity="0"/>
      <site name="tracker_site" pos="0 0 1.55" size="0.02"/>
    </body>
  </worldbody>
</mujoco>
"""


def write_nominal_xml(robot: Robot | None = None, folder: Path | None = None) -> Path:
    """Write the robot's generated XML (and, where there is none, its generated scene) into
    `folder` (default: the robot's folder of the repository's mjcf/, layout(robot).folder)."""
    from calib.data.dataset import atomic_write_text

    robot = robot or load_robot()
    lay = layout(robot)
    text = scene_xml(robot)
    if folder is None:
        folder = lay.folder
    else:  # the scene's comment names where it is viewed from
        text = text.replace(f"mjcf/{robot.name}/", f"{folder}/")
    xml = folder / lay.xml.name
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(xml, nominal_xml(robot))
    scene = folder / "scene.xml"
    if not scene.exists() or "GENERATED" in scene.read_text():
        atomic_write_text(scene, text)
    return xml


SHIPPED = Path(__file__).resolve().parent.parent / "calib" / "robots"


def _shipped(robot: Robot) -> bool:
    """Whether a description is one of calib/robots/ (its twin lives in the repository)."""
    return Path(robot.path).resolve().parent == SHIPPED


def main(argv: list[str] | None = None) -> int:
    """`python -m testbed.model ROBOT... [--out DIR]`: write each robot's MuJoCo twin (XML and
    scene). A shipped robot's go to the repository's mjcf/<name>/ (where the tests read them);
    a description of your own needs --out, so nothing lands in the repository unasked."""
    import argparse
    import sys

    from calib.errors import CalibError

    ap = argparse.ArgumentParser(
        prog="python -m testbed.model",
        description="Write the MuJoCo twin (ROBOT.xml and scene.xml) of robot descriptions.",
    )
    ap.add_argument(
        "robots", nargs="*", default=["smart_h4"], help="names in calib/robots/ or TOML paths"
    )
    ap.add_argument(
        "--out", type=Path, help="folder to write into (default: mjcf/<name>/, shipped robots only)"
    )
    args = ap.parse_args(argv)
    try:
        for name in args.robots:
            robot = load_robot(name)
            if args.out is None and not _shipped(robot):
                raise CalibError(
                    f"{name}: not a description of calib/robots/: give --out DIR (the twin is "
                    f"written there, not into the repository's mjcf/{robot.name}/)"
                )
            xml = write_nominal_xml(robot, args.out)
            print(f"wrote {xml} and {xml.with_name('scene.xml')}")
            print(f"view it with: python -m mujoco.viewer --mjcf {xml.with_name('scene.xml')}")
    except CalibError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0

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
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from calib.description import Link, Robot, load_robot
from calib.errors import SingularConfigurationError
from calib.kinematics import solve_closure
from calib.transforms import dh_transforms, quat_from_matrix, rot_x, rot_y, rot_z
from testbed.parameters import TestbedError, check_errors

MJCF_DIR = Path(__file__).resolve().parent.parent / "mjcf" / "comau_smart_h4"
ROBOT_XML = MJCF_DIR / "smart_h4.xml"

# MuJoCo names of the joints that carry the paper's variables, in robot.joints order.
ACTUATED_JOINTS = ("joint_1", "joint_2", "joint_2p", "joint_4", "joint_5", "joint_6")
PASSIVE_JOINTS = ("joint_3p", "joint_4p")
SLIDE_JOINT = "pin_slide"
# The degrees of freedom the statics solves for; the others are held at their commands.
FREE_JOINTS = ("joint_2", "joint_2p", "joint_3p", "joint_4p", "pin_slide")
HELD_JOINTS = ("joint_1", "joint_4", "joint_5", "joint_6")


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

    def to_dict(self) -> dict:
        return asdict(self)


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
    out[robot.parallelogram.upper_arm] = link_T(robot.link(robot.parallelogram.upper_arm))
    B = np.eye(4)
    B[:3, 3] = [e.get("a_0", 0.0), e.get("b_0", 0.0), 0.0]
    R = rot_x(e.get("alpha_0", 0.0)) @ rot_y(e.get("beta_0", 0.0)) @ rot_z(e.get("theta_0", 0.0))
    B[:3, :3] = R
    B[:3, 3] += R[:, 2] * e.get("d_0", 0.0)
    out["0"] = B
    return out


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


def build_spec(
    robot: Robot | None = None,
    errors: Mapping[str, float] | None = None,
    physics: Physics | None = None,
    tool_T: np.ndarray | None = None,
) -> mujoco.MjSpec:
    """The MjSpec of a true robot: nominal `robot` plus `errors` (interfaces.md names, SI)."""
    robot = robot or load_robot()
    errors = check_errors(robot, errors or {})
    physics = physics or Physics()
    tool_T = default_tool_T() if tool_T is None else np.asarray(tool_T, float)
    T = link_transforms(robot, errors)
    nominal = link_transforms(robot, {})
    p = robot.parallelogram

    s = mujoco.MjSpec()
    s.modelname = "comau_smart_h4"
    s.compiler.degree = False
    s.compiler.autolimits = True
    s.option.timestep = 0.002
    s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    s.option.gravity = [0.0, 0.0, -9.81 if physics.gravity else 0.0]

    main = s.add_default("smart_h4", s.default)
    main.joint.damping = [2.0e3, 0.0, 0.0]
    main.joint.armature = 5.0
    main.geom.rgba = [0.95, 0.45, 0.1, 1.0]  # Comau orange
    vis = s.add_default("visual", main)
    vis.geom.contype = 0
    vis.geom.conaffinity = 0
    vis.geom.group = 2
    vis.geom.density = 0.0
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
    l1 = child(base, "link_1", np.eye(4), joint="joint_1")
    o1 = origin(nominal["1"])
    rod(l1, [0, 0, 0.3], o1, 0.25)
    _rod_inertial(l1, physics.waist_kg, [0, 0, 0.3], o1, 0.25)

    # Upper arm: its own branch, ending in the closure pin on a slide along z of frame 2.
    l2 = child(l1, f"link_{p.upper_arm}", T["1"], joint="joint_2")
    o2 = origin(nominal[p.upper_arm])
    rod(l2, [0, 0, 0.25], [o2[0], o2[1], 0.25], 0.12)
    _rod_inertial(l2, physics.upper_arm_kg, [0, 0, 0], o2, 0.12)
    pin = child(l2, "pin", T[p.upper_arm], mujoco.mjtJoint.mjJNT_SLIDE, joint="pin_slide")
    pin.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0],
                 rgba=[0.2, 0.2, 0.9, 1])  # fmt: skip
    pin.add_site(name="pin_site")
    _rod_inertial(pin, 0.1, [0, 0, -0.01], [0, 0, 0.01], 0.02)

    # The paper's branch: crank 2' (coaxial with joint 2), coupler 3', lever 4' + forearm.
    l2p = child(l1, f"link_{p.crank}", T["1"], joint="joint_2p")
    o2p = origin(nominal[p.crank])
    rod(l2p, [0, 0, -0.25], [o2p[0], o2p[1], -0.25], 0.08)
    cw = [o2p[0], o2p[1], -0.25]
    l2p.add_geom(default=vis, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.15, 0.15, 0.1], pos=cw,
                 rgba=[0.3, 0.3, 0.3, 1])  # fmt: skip
    _add_inertial(l2p, [
        _rod_part(physics.crank_kg, [0, 0, 0], o2p, 0.08),
        _box_part(physics.counterweight_kg, [o2p[0], o2p[1], 0.0], [0.15, 0.15, 0.1]),
    ])  # fmt: skip
    l3p = child(l2p, f"link_{p.coupler}", T[p.crank], joint="joint_3p", cls=passive)
    o3p = origin(nominal[p.coupler])
    rod(l3p, [0, 0, -0.25], [o3p[0], o3p[1], -0.25], 0.05)
    _rod_inertial(l3p, physics.coupler_kg, [0, 0, 0], o3p, 0.05)
    l4p = child(l3p, f"link_{p.lever}", T[p.coupler], joint="joint_4p", cls=passive)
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
    wrist_joints = ("joint_4", "joint_5", "joint_6")
    parent, prevT = forearm, T[after_lever[0]]
    for k, (lname, jname) in enumerate(zip(after_lever[1:4], wrist_joints, strict=True)):
        b = child(parent, f"link_{lname}", prevT, joint=jname, cls=wrist)
        on = origin(nominal[lname])
        if np.linalg.norm(on) > 1e-9:
            rod(b, [0, 0, 0], on, 0.09 - 0.02 * k, collision=k < 2)
        _rod_inertial(b, physics.wrist_kg[k], [0, 0, 0], on if any(on) else [0, 0, 0.05], 0.08)
        parent, prevT = b, T[lname]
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
    for b1, b2 in [
        ("base", "link_1"), ("link_1", "link_2"), ("link_1", "link_2p"), ("link_2", "link_2p"),
        ("link_2", "link_3p"), ("link_2", "link_4p"), ("link_2", "forearm"),
        ("link_2p", "link_3p"), ("link_3p", "link_4p"), ("link_4p", "forearm"),
        ("link_3p", "forearm"), ("forearm", "link_4"), ("link_4", "link_5"),
        ("link_5", "link_6"), ("forearm", "link_5"),
    ]:  # fmt: skip
        s.add_exclude(bodyname1=b1, bodyname2=b2)

    # Springs about the commanded angles (springref = home; the testbed sets it per pose).
    home = dict(zip(robot.joints, robot.home, strict=True))
    upper_var = robot.link(p.upper_arm).variable or ""
    crank_var = robot.link(p.crank).variable or ""
    j2 = s.joint("joint_2")
    j2.stiffness = [physics.stiffness_2, 0.0, 0.0]
    j2.springref = home[upper_var]
    j2p = s.joint("joint_2p")
    j2p.stiffness = [physics.stiffness_2p, 0.0, 0.0]
    j2p.springref = home[crank_var]

    # The loop closure: the pin (end of the upper arm, free to slide along the joint-3 axis)
    # is held at the origin of frame 4' on the forearm.
    eq = s.add_equality(name="parallelogram_closure", type=mujoco.mjtEq.mjEQ_CONNECT,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, name1="pin_site",
                        name2="frame_4p_site")  # fmt: skip
    eq.solref = [0.004, 1.0]
    eq.solimp = [0.99, 0.999, 0.001, 0.5, 2.0]

    lower, upper = robot.lower, robot.upper
    for j, var in enumerate(robot.joints):
        jn = ACTUATED_JOINTS[j]
        s.joint(jn).range = [float(lower[j]), float(upper[j])]
        if jn in HELD_JOINTS:
            cls = held if jn == "joint_1" else held_wrist
            s.add_actuator(name=jn.replace("joint", "actuator"), default=cls, target=jn,
                           trntype=mujoco.mjtTrn.mjTRN_JOINT,
                           ctrlrange=[float(lower[j]), float(upper[j])])  # fmt: skip
        del var

    # Home keyframe.
    try:
        qhome = _home_config(robot, errors)
    except TestbedError as exc:
        raise TestbedError(
            "error set: the parallelogram 2-2'-3'-4' cannot close at the home configuration "
            f"({str(exc).removeprefix('pose 0: ')})"
        ) from None
    m = s.compile()
    qpos = np.zeros(m.nq)
    for jn, v in qhome.items():
        qpos[m.jnt_qposadr[m.joint(jn).id]] = v
    ctrl = [qhome[a.target] for a in s.actuators]
    s.add_key(name="home", qpos=qpos.tolist(), ctrl=ctrl)
    return s


def _home_config(robot: Robot, errors: Mapping[str, float]) -> dict[str, float]:
    """MuJoCo joint values at robot.home: actuated as commanded, passive from the planar
    closure (minus their constant offsets), slide 0."""
    q = np.asarray(robot.home)[None, :]
    out = {jn: float(v) for jn, v in zip(ACTUATED_JOINTS, robot.home, strict=True)}
    passive = planar_passive(robot, errors, q)
    for jn, v in zip(PASSIVE_JOINTS, passive, strict=True):
        out[jn] = float(v[0])
    out[SLIDE_JOINT] = 0.0
    return out


def planar_passive(robot: Robot, errors: Mapping[str, float], q: np.ndarray) -> tuple:
    """The MuJoCo passive joint values (coupler, lever) from calib's planar closure (the start
    of the equilibrium Newton); raises TestbedError if the loop cannot close."""
    p = robot.parallelogram
    e = errors

    def val(name: str, kind: str) -> float:
        return robot.link(name).value(kind) + e.get(f"{kind}_{name}", 0.0)

    iu = robot.joint_index(robot.link(p.upper_arm).variable or "")
    ic = robot.joint_index(robot.link(p.crank).variable or "")
    try:
        th_cp, th_l, _ = solve_closure(
            q[:, iu] + val(p.upper_arm, "theta"),
            q[:, ic] + val(p.crank, "theta"),
            val(p.upper_arm, "a"),
            val(p.crank, "a"),
            val(p.coupler, "a"),
            val(p.lever, "a"),
            p.singularity_margin,
        )
    except SingularConfigurationError as exc:
        raise TestbedError(str(exc)) from None
    return th_cp - val(p.coupler, "theta"), th_l - val(p.lever, "theta")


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
    spec = build_spec(robot, errs, physics, tool)
    model = spec.compile()
    ids = {
        "pin_site": model.site("pin_site").id,
        "frame_4p_site": model.site("frame_4p_site").id,
        "probe_site": model.site("probe_site").id,
        "flange_site": model.site("flange_site").id,
    }
    return TrueRobot(robot, errs, physics, spec, model, tool, ids)


XML_HEADER = """<!--
  Comau Smart H4 (To & Webb, Robotica 30 (2012) 963-971): the nominal true robot of the testbed.
  GENERATED by `python -m testbed.model` from calib/robots/smart_h4.toml through
  testbed.model.build_spec; do not edit by hand (tests/test_testbed_model.py checks it is
  up to date). Numbers are printed to 6 significant digits; the testbed builds its robots
  through MjSpec at full precision. Provenance of every number: README.md.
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
    """The text of mjcf/comau_smart_h4/smart_h4.xml: the nominal robot, generated."""
    xml = build_spec(robot or load_robot()).to_xml()
    xml = xml.replace("  <equality>\n", "  <equality>\n" + CLOSURE_COMMENT, 1)
    return XML_HEADER + xml


def write_nominal_xml(path: Path = ROBOT_XML) -> None:
    from calib.dataset import atomic_write_text

    atomic_write_text(path, nominal_xml())


if __name__ == "__main__":
    write_nominal_xml()
    print(f"wrote {ROBOT_XML}")

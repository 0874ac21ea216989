"""The calibrated robot as URDF (issue 15): exact for a plain serial arm, the ideal
parallelogram (mimic joints) for a loop, with the largest error of that approximation stated.

Joints are records (`UrdfJoint`): an origin (full 6-D, written as xyz + fixed-axis rpy at full
precision), a type, an axis sign, a mimic. The
same records are written as XML (`urdf_text`) and chained here (`urdf_poses`) to measure the
approximation; tests chain the written file with a forward model of their own.

Plain arm, and the serial model (`serial`) of a loop robot: the model's chain
(`calib.use.export.serial_chain`: for a loop robot the upper arm then the model's virtual joint,
e.g. q2p - q2 on the Smart H4); root `base_link` (the robot's base frame), link `tracker` (the
measurement frame), `link_<L>` after each joint, `flange`, `probe`. Joint `joint_<L>` turns
link L by its chain angle; how its value comes from the controller's joints is stated in the
header (`chain_rules`): a joint driven by one controller joint with coefficient +-1 carries that
joint's value (the sign on the axis, the joint map's offset in the origin), another joint
driven by the same one alone is a `mimic` of it, and a joint driven by several (the virtual
joint) is set by the user to the stated combination (a URDF joint follows one other at most).

Loop robot: the chain runs base -> link 1 -> the upper arm -> joint `joint_<lever>` -> the
forearm -> the wrist: the loop's lever joint moved to the end of the upper arm (frame 2 and
frame 4' coincide when the loop is closed), its value the crank's chain angle minus the upper
arm's (`urdf_joint_values`), its origin taken from the calibrated loop at the home
configuration. The crank and the coupler hang off as `mimic` joints of it (the ideal
parallelogram: coupler parallel to the upper arm). Where the identified loop is not an exact
parallelogram the forearm's angle differs from the ideal one: `approximation_error` samples
the workspace and the header states the largest difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.robot.description import Link, Robot
from calib.robot.sampling import random_configurations
from calib.robot.transforms import dh_transforms, rot_z, rotvec_from_matrix, rpy_from_matrix
from calib.use.export import SerialChain, calibrated_robot, serial_chain

SAMPLES = 2000  # configurations the approximation error is measured at
SAMPLE_SEED = 0


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    kind: str  # "revolute" or "fixed"
    parent: str
    child: str
    origin: np.ndarray  # 4x4, child's frame at zero joint value in the parent's
    sign: float = 1.0  # axis = (0, 0, sign)
    mimic: tuple[str, float, float] | None = None  # (joint, multiplier, offset)
    limits: tuple[float, float] | None = None


def _const(lk: Link, extra: float = 0.0) -> np.ndarray:
    return dh_transforms(np.array([lk.theta + extra]), lk.d, lk.a, lk.alpha, lk.beta)[0]


def _lever_value_map(robot: Robot) -> tuple[np.ndarray, float]:
    """(coefficients over the controller joints, offset): the loop joint's URDF value, the
    crank's chain angle minus the upper arm's (without their thetas)."""
    p = robot.loop
    cu, ou = robot.drive(robot.link(p.upper_arm).variable or "")
    cc, oc = robot.drive(robot.link(p.crank).variable or "")
    return np.array(cc) - np.array(cu), oc - ou


def urdf_joints(cal: Calibration) -> list[UrdfJoint]:
    """The URDF's joints, root first (a serial model: `chain_joints`). Raises CalibError for
    what a URDF cannot hold: a compliance or gravity model's gains (named), a coupled joint on
    a loop robot's chain outside the loop."""
    robot, base, gains = calibrated_robot(cal)
    if gains:
        loop = cal.model.structure.kind != "serial"
        rigid = "parallelogram" if loop else "serial"
        twin = " or --format mjcf (a twin with joint stiffness and masses, gravity on)"
        raise CalibError(
            f"urdf: model {cal.model.name} has terms a URDF cannot hold (a URDF has no joint "
            f"compliance or gravity), it would leave out {', '.join(sorted(gains))}: for a "
            f"URDF calibrate the rigid model of the same data (h4 calibrate --model {rigid}); "
            f"to keep the gains, --format table{twin if loop else ''}"
        )
    if cal.model.structure.kind == "serial":
        return chain_joints(cal, serial_chain(cal))[0]
    p = robot.loop
    crank = robot.link(p.crank).variable
    for var in robot.joints:
        if var != crank and robot.map_of(var).coupling:
            raise CalibError(f"urdf: joint {var} is coupled to another; URDF has no such joint")
    lims = dict(zip(robot.joints, zip(robot.lower, robot.upper, strict=True), strict=True))
    out = [UrdfJoint("tracker_frame", "fixed", "base_link", "tracker", np.linalg.inv(base))]
    links = list(robot.chain_links(tool=True))
    parent, pending = "base_link", np.eye(4)

    def actuated(lk: Link) -> None:
        nonlocal parent, pending
        assert lk.variable is not None
        m = robot.map_of(lk.variable)
        child = f"link_{lk.name}"
        out.append(UrdfJoint(f"joint_{lk.name}", "revolute", parent, child, pending, m.sign,
                             None, lims[lk.variable]))  # fmt: skip
        parent, pending = child, _const(lk, m.offset)

    # the loop robot's parallelogram model
    actuated(links[0])  # link 1
    actuated(robot.link(p.upper_arm))
    upper = parent
    q_ref = np.array([robot.home])
    ev = cal.model.evaluate(q_ref, cal.x, base_T=cal.base_T, tool_T=cal.tool_T).frames
    c, o = _lever_value_map(robot)
    v_ref = float(c @ q_ref[0] + o)
    F2, F4p = ev[p.upper_arm][0], ev[p.lever][0]
    origin = pending @ np.linalg.inv(F2) @ F4p @ _rz(-v_ref)  # link 2 = F2 pending^-1
    lever = f"link_{p.lever}"
    out.append(UrdfJoint(f"joint_{p.lever}", "revolute", upper, lever, origin))
    # the crank about the upper arm's axis, the coupler parallel to the upper arm
    ou = robot.map_of(robot.link(p.upper_arm).variable or "").offset
    out.append(UrdfJoint(f"joint_{p.crank}", "revolute", f"link_{p.upper_arm}",
                         f"link_{p.crank}", np.eye(4), 1.0,
                         (f"joint_{p.lever}", 1.0, ou)))  # fmt: skip
    cp = robot.link(p.coupler)
    R = np.linalg.inv(ev[p.crank][0]) @ ev[p.coupler][0] @ np.linalg.inv(_const(cp, -cp.theta))
    hinge_cp = math.atan2(R[1, 0], R[0, 0])  # the whole angle: the coupler has no children
    out.append(UrdfJoint(f"joint_{p.coupler}", "revolute", f"link_{p.crank}",
                         f"link_{p.coupler}", _const(robot.link(p.crank)), 1.0,
                         (f"joint_{p.lever}", -1.0, hinge_cp + v_ref)))  # fmt: skip
    parent, pending = lever, np.eye(4)
    rest = links[links.index(robot.link(p.lever)) + 1 : -1]
    for lk in rest:
        if lk.variable is not None:
            actuated(lk)
        else:
            child = f"link_{lk.name}"
            out.append(UrdfJoint(f"joint_{lk.name}", "fixed", parent, child, pending))
            parent, pending = child, _const(lk)
    out.append(UrdfJoint("flange_frame", "fixed", parent, "flange", pending @ _const(links[-1])))
    out.append(UrdfJoint("probe_frame", "fixed", "flange", "probe", cal.tool_T))
    return out


@dataclass(frozen=True)
class ChainRule:
    """How a chain URDF joint's value comes from the controller's joints q: `coeffs . q`;
    `how` is `controller` (it carries one controller joint), `mimic` (of `of`) or `user`."""

    joint: str
    coeffs: tuple[float, ...]
    how: str
    of: str = ""

    def text(self, joints: tuple[str, ...]) -> str:
        terms = " ".join(f"{c:+.17g}*{j}" for c, j in zip(self.coeffs, joints, strict=True) if c)
        note = {
            "controller": "",
            "mimic": f"   (mimic of {self.of})",
            "user": "   (set by the user: a URDF joint follows one other joint at most)",
        }[self.how]
        return f"    {self.joint} = {terms}{note}"


def chain_rules(chain: SerialChain) -> tuple[ChainRule, ...]:
    """The URDF value of each chain joint from the controller's joints (module docstring)."""
    carriers: dict[int, str] = {}
    out = []
    n = len(chain.controller)
    for j in chain.joints:
        single = j.single()
        if single is not None and abs(single[1]) == 1.0 and single[0] not in carriers:
            carriers[single[0]] = j.name
            e = [0.0] * n
            e[single[0]] = 1.0
            out.append(ChainRule(j.name, tuple(e), "controller"))
        elif single is not None and single[0] in carriers:
            out.append(ChainRule(j.name, j.coeffs, "mimic", carriers[single[0]]))
        else:
            out.append(ChainRule(j.name, j.coeffs, "user"))
    return tuple(out)


def chain_joints(
    cal: Calibration, chain: SerialChain
) -> tuple[list[UrdfJoint], tuple[ChainRule, ...]]:
    """The URDF joints of a serial model's chain and the rules of their values."""
    robot = chain.robot
    rules = {r.joint: r for r in chain_rules(chain)}
    by_name = {j.name: j for j in chain.joints}
    lims = dict(zip(robot.joints, zip(robot.lower, robot.upper, strict=True), strict=True))
    ctrl = cal.model.robot
    out = [UrdfJoint("tracker_frame", "fixed", "base_link", "tracker", np.linalg.inv(chain.base))]
    parent, pending = "base_link", np.eye(4)
    links = list(robot.chain_links(tool=True))
    for lk in links[:-1]:
        child = f"link_{lk.name}"
        if lk.variable is None:
            out.append(UrdfJoint(f"joint_{lk.name}", "fixed", parent, child, pending))
        else:
            r, cj = rules[lk.variable], by_name[lk.variable]
            sign, mimic, lim = 1.0, None, lims[lk.variable]
            if r.how == "controller":
                i = r.coeffs.index(1.0)
                sign = cj.coeffs[i]
                lim = (float(ctrl.lower[i]), float(ctrl.upper[i]))
            elif r.how == "mimic":
                single = cj.single()
                assert single is not None
                mimic = (r.of, single[1], 0.0)
            out.append(UrdfJoint(lk.variable, "revolute", parent, child, pending, sign, mimic, lim))
        parent, pending = child, _const(lk)
    out.append(UrdfJoint("flange_frame", "fixed", parent, "flange", pending @ _const(links[-1])))
    out.append(UrdfJoint("probe_frame", "fixed", "flange", "probe", cal.tool_T))
    return out, tuple(rules.values())


def chain_values(rules: tuple[ChainRule, ...], q: np.ndarray) -> dict[str, np.ndarray]:
    """URDF values (N,) of the chain's non-mimic joints at controller joints q (N, n) [rad]."""
    q = np.atleast_2d(q)
    return {r.joint: q @ np.asarray(r.coeffs) for r in rules if r.how != "mimic"}


def _rz(angle: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(angle)
    return T


def urdf_joint_values(robot: Robot, q: np.ndarray) -> dict[str, np.ndarray]:
    """URDF values (N,) of the actuated joints at controller joints q (N, n) [rad]: a plain
    arm's are the controller's; a loop robot's crank joint is replaced by the lever joint."""
    q = np.atleast_2d(q)
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    p = robot.parallelogram
    out = {}
    for j, var in enumerate(robot.joints):
        if p is not None and by_var[var] == p.crank:
            c, o = _lever_value_map(robot)
            out[f"joint_{p.lever}"] = q @ c + o
        else:
            out[f"joint_{by_var[var]}"] = q[:, j]
    return out


def urdf_poses(joints: list[UrdfJoint], values: dict[str, np.ndarray], link: str) -> np.ndarray:
    """(N, 4, 4) pose of `link` in the root link from the joint records."""
    by_child = {j.child: j for j in joints}
    n = len(next(iter(values.values())))
    T = np.tile(np.eye(4), (n, 1, 1))
    while link in by_child:
        j = by_child[link]
        A = np.tile(j.origin, (n, 1, 1))
        if j.kind == "revolute":
            v = values[j.mimic[0]] * j.mimic[1] + j.mimic[2] if j.mimic else values[j.name]
            R = np.tile(np.eye(4), (n, 1, 1))
            c, s = np.cos(j.sign * v), np.sin(j.sign * v)
            R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1] = c, -s, s, c
            A = A @ R
        T = A @ T
        link = j.parent
    return T


def approximation_error(cal: Calibration, joints: list[UrdfJoint]) -> tuple[float, float, int]:
    """Largest position [m] and orientation [rad] difference between the URDF's probe (in
    `tracker`) and the calibration's at SAMPLES configurations of calib.robot.sampling's workspace
    sample (seed SAMPLE_SEED), and the sample size."""
    robot = cal.model.robot
    q = random_configurations(robot, SAMPLES, np.random.default_rng(SAMPLE_SEED))
    values = urdf_joint_values(robot, q)
    got = np.linalg.inv(urdf_poses(joints, values, "tracker")) @ urdf_poses(joints, values, "probe")
    want = cal.predict(q)
    pos = float(np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1).max())
    dR = np.swapaxes(want[:, :3, :3], 1, 2) @ got[:, :3, :3]
    return pos, float(np.linalg.norm(rotvec_from_matrix(dR), axis=1).max()), len(q)


def _origin(T: np.ndarray) -> str:
    xyz = " ".join(repr(float(v)) for v in T[:3, 3])
    rpy = " ".join(repr(float(v)) for v in rpy_from_matrix(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _joint_xml(j: UrdfJoint) -> list[str]:
    """A joint; its origin as xyz and fixed-axis rpy (which reproduce the 4x4 to rounding even
    at pitch ±90 deg, tested)."""
    parent, T = j.parent, j.origin
    tail = ""
    if j.kind == "revolute":
        tail = f'<axis xyz="0 0 {j.sign:g}"/>'
        lo, hi = j.limits if j.limits else (-2 * math.pi, 2 * math.pi)
        tail += f'<limit lower="{float(lo)!r}" upper="{float(hi)!r}" effort="0" velocity="0"/>'
        if j.mimic:
            tail += (
                f'<mimic joint="{j.mimic[0]}" multiplier="{j.mimic[1]!r}" '
                f'offset="{float(j.mimic[2])!r}"/>'
            )
    return [
        f'  <joint name="{j.name}" type="{j.kind}"><parent link="{parent}"/>'
        f'<child link="{j.child}"/>{_origin(T)}{tail}</joint>'
    ]


def urdf_text(cal: Calibration, source: str = "") -> str:
    """The URDF file (see the module docstring); a loop robot's header states the largest
    error of the ideal parallelogram over the sampled workspace."""
    robot = cal.model.robot
    if robot.has_double_loop and cal.model.structure.kind != "serial":
        raise CalibError(
            f"urdf: robot {robot.name} has loops beyond its parallelogram ("
            + ", ".join(lp.name for lp in robot.extra_loops)
            + ") and a URDF is a tree of joints, without closed loops: use --format mjcf (every "
            "loop closed by an equality constraint), --format table, or a URDF of the serial "
            "model (h4 calibrate --model serial: the equivalent open chain)"
        )
    joints = urdf_joints(cal)
    head = [
        f"  {robot.title}: calibrated with model {cal.model.name}"
        + (f" ({source})" if source else "")
        + ".",
        "  GENERATED by `h4 export PARAMS.json` (format urdf). Joint values in rad; link",
        "  `tracker` is the measurement frame, link `probe` the probe frame.",
    ]
    if cal.model.structure.kind == "serial":
        chain = serial_chain(cal)
        _, rules = chain_joints(cal, chain)
        head += [
            "  Exact: the probe's pose in `tracker` equals the calibration's prediction at the",
            "  controller joints mapped by the joint map below"
            + (
                " (a serial model of a loop robot: this is\n  its plain chain; a joint driven by "
                "several controller joints is the model's virtual joint,\n  no hinge of the "
                "real robot)."
                if robot.has_loop
                else "."
            ),
            f"  Joint map, this file's joints from the controller's ({', '.join(robot.joints)})"
            " [rad]:",
            *(r.text(robot.joints) for r in rules),
        ]
    else:
        pos, rot, n = approximation_error(cal, joints)
        p = robot.loop
        c, o = _lever_value_map(robot)
        terms = " ".join(f"{k:+g}*{v}" for k, v in zip(c, robot.joints, strict=True) if k)
        head += [
            f"  Loop: joint_{p.lever} = {terms}{'' if o == 0 else f' {o:+.12g}'} (controller"
            " joints); the",
            f"  crank (joint_{p.crank}) and coupler (joint_{p.coupler}) are mimic joints of the "
            "ideal parallelogram.",
            f"  approximation_error_mm = {pos * 1e3:.9g}",
            f"  approximation_error_deg = {math.degrees(rot):.9g}",
            f"  (largest over {n} configurations of "
            "calib.robot.sampling.random_configurations, seed "
            f"{SAMPLE_SEED}, against the calibration's prediction)",
        ]
    out = ['<?xml version="1.0"?>', "<!--", *head, "-->", f'<robot name="{robot.name}_calibrated">']
    links = ["base_link"] + [j.child for j in joints]
    lines: list[str] = []
    for j in joints:
        lines += _joint_xml(j)
    out += [f'  <link name="{n}"/>' for n in links] + lines + ["</robot>"]
    return "\n".join(out) + "\n"

"""The calibrated robot as an MJCF digital twin, built by the testbed's own MjSpec builder.

`calibrated_spec(cal)` folds the identified deviations into the description
(`calib.export.calibrated_robot`) and builds it with `testbed.model.build_spec`, gravity off:
the joints named as the description names them (`joint_<link>`), the loop closed by the
builder's equality, the probe frame at the calibration's tool frame (site `probe`), and a site
`tracker` at the measurement frame (world = the robot's base frame). A loop robot's
parallelogram+compliance model becomes joint stiffness with gravity on (`compliance_physics`):
in a parallelogram whose wrist and probe weigh nothing, the generalized gravity forces on the
upper arm's and crank's angles have exactly the model's form G1 cos(th_u), G2 cos(th_c) +
G3 sin(th_c), so a point mass on the crank fixing the crank's phase and stiffnesses fixing
the sizes reproduce it. A plain
arm's compliance form and the gravity model's terms are refused with what they leave out.

The builder closes a loop spatially; a calibration with the planar closure is reproduced to the
difference between the two closures, which `write_mjcf` measures (`twin_difference`) and states
in the header. The serial model of a loop robot (an ideal parallelogram) is refused.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from calib.description import Robot
from calib.errors import CalibError
from calib.export import calibrated_robot
from calib.identify import Calibration
from calib.transforms import invert_transforms, quat_from_matrix, rotvec_from_matrix
from testbed.model import Physics, build_spec, layout, physics_for, scene_xml

Balance = tuple[float, float, float] | None  # (kg, x, y [m]): a point mass on the crank


def twin_inputs(
    cal: Calibration,
) -> tuple[Robot, np.ndarray, dict[str, float], Physics, Balance]:
    """What the twin is built from: the calibrated description, the measurement-from-base
    frame, the errors it still carries (the deflected joints' offset deviations) and its
    Physics (rigid: gravity off; parallelogram+compliance: `compliance_physics`)."""
    robot, base, gains = calibrated_robot(cal)
    s = cal.model.structure
    if robot.has_loop and s.kind == "serial":
        raise CalibError(
            f"mjcf: model {cal.model.name} of loop robot {robot.name}: the builder closes the "
            "real loop, not the serial model's ideal one (export a parallelogram model, or "
            "--format table)"
        )
    compliance = {k: v for k, v in gains.items() if k in COMPLIANCE_GAINS}
    errors = {k: v for k, v in gains.items() if k.startswith("theta_")}
    left = sorted(set(gains) - set(compliance) - set(errors))
    if left or (compliance and not robot.has_loop):
        what = left or sorted(compliance)
        why = (
            "the gravity model's terms"
            if left
            else "a plain arm's compliance form (joint 2 deflected by its own angle only) is "
            "not the statics of any mass distribution"
        )
        raise CalibError(
            f"mjcf: model {cal.model.name}: the twin would leave out {', '.join(what)} ({why}); "
            "export a rigid model, or --format table"
        )
    balance: Balance = None
    if compliance:
        physics, balance, _ = compliance_physics(robot, errors, compliance, cal.tool_T)
    else:
        physics = physics_for(robot, gravity=False)
    return robot, base, errors, physics, balance


def twin_spec(
    robot: Robot, errors: dict[str, float], physics: Physics, tool_T: np.ndarray, balance: Balance
) -> mujoco.MjSpec:
    """build_spec, plus the balance mass (a small sphere) on the crank's body."""
    spec = build_spec(robot, errors, physics, tool_T)
    if balance is not None:
        mass, x, y = balance
        b = spec.body(f"link_{robot.loop.crank}").add_body(name="compliance_balance", pos=[x, y, 0])
        b.explicitinertial = True
        b.mass = mass
        b.ipos = [0.0, 0.0, 0.0]
        b.inertia = [1e-6, 1e-6, 1e-6]
    return spec


def twin_true_robot(
    robot: Robot, errors: dict[str, float], physics: Physics, tool_T: np.ndarray, balance: Balance
):
    """The twin as a testbed TrueRobot (for the testbed's statics)."""
    from testbed.model import TrueRobot

    spec = twin_spec(robot, errors, physics, tool_T, balance)
    m = spec.compile()
    sites = ("pin_site", "frame_4p_site") if robot.has_loop else ()
    ids = {name: m.site(name).id for name in (*sites, "probe_site", "flange_site")}
    return TrueRobot(robot, errors, physics, spec, m, tool_T, ids)


def calibrated_spec(cal: Calibration) -> mujoco.MjSpec:
    robot, base, errors, physics, balance = twin_inputs(cal)
    spec = twin_spec(robot, errors, physics, cal.tool_T, balance)
    spec.modelname = f"{cal.model.robot.name}_calibrated"
    probe = spec.body("probe")
    probe.add_site(name="probe", size=[0.005, 0, 0])
    tracker = invert_transforms(base)
    spec.worldbody.add_site(
        name="tracker",
        pos=[float(v) for v in tracker[:3, 3]],
        quat=[float(v) for v in quat_from_matrix(tracker[:3, :3])],
        size=[0.02, 0, 0],
    )
    return spec


def write_mjcf(cal: Calibration, out: str | Path, source: str = "") -> list[Path]:
    """Write OUT (the twin) and scene.xml beside it (`testbed.model.scene_xml`, including OUT),
    as one group (all or none). Returns the files written; nothing is written if the twin
    does not compile."""
    from calib.outputs import write_group

    texts = mjcf_texts(cal, out, source)
    write_group(texts)
    return list(texts)


def mjcf_texts(cal: Calibration, out: str | Path, source: str = "") -> dict[Path, str]:
    """The twin's XML at OUT and its scene.xml beside it, by path (nothing written)."""
    out = Path(out)
    spec = calibrated_spec(cal)
    try:
        spec.compile()
    except ValueError as exc:
        raise CalibError(f"mjcf: the calibrated twin does not compile: {exc}") from None
    robot = cal.model.robot
    closure = cal.model.structure.closure_kind if robot.has_loop else "none"
    pos, rot, n = twin_difference(cal)
    springs = ", ".join(layout(robot).springs)
    comp = any(k in COMPLIANCE_GAINS for k in cal.model.parameters)
    gravity = (
        f"gravity on; the compliance is the stiffness of {springs}, springs about their\n"
        "  springref: set it to the commanded angle (as the testbed does) for the statics, and\n"
        "  the wrist and probe are weightless (their weight is not in the model's form).\n"
        if comp
        else "gravity off.\n"
    )
    note = (
        "  The loop is closed spatially; this calibration used the planar closure.\n"
        if closure == "planar"
        else ""
    ) + (
        f"  The twin's probe differs from the calibration's prediction by at most\n"
        f"  {pos * 1e3:.3g} mm and {math.degrees(rot):.3g} deg over {n} configurations "
        "(calib.sampling.random_configurations, seed 0).\n"
    )
    header = (
        f"<!--\n  {robot.title}: calibrated twin, model {cal.model.name}"
        + (f" ({source})" if source else "")
        + ".\n  GENERATED by `h4 export` (format mjcf) through testbed.model.build_spec;\n  "
        + gravity
        + "  Site `probe`: the probe frame; site `tracker`: the measurement frame "
        "(PARAMS.json's predictions\n  are the probe's pose relative to it).\n" + note + "-->\n"
    )
    scene = scene_xml(robot).replace(
        f'<include file="{layout(robot).xml.name}"/>', f'<include file="{out.name}"/>'
    )
    scene_path = out.with_name("scene.xml")
    if scene_path.resolve() == out.resolve():
        raise CalibError(f"{out}: the twin cannot be called scene.xml (the scene goes there)")
    return {out: header + full_precision_xml(spec), scene_path: scene}


def twin_difference(cal: Calibration, n: int = 200) -> tuple[float, float, int]:
    """Largest position [m] and orientation [rad] difference between the twin's probe (the
    testbed's statics, springs about the commanded angles: the loop closed by the builder's
    equality, gravity on for a compliance model) and the calibration's prediction at n random
    configurations."""
    from calib.sampling import random_configurations
    from testbed.equilibrium import EquilibriumSolver

    robot, base, errors, physics, balance = twin_inputs(cal)
    true = twin_true_robot(robot, errors, physics, cal.tool_T, balance)
    q = random_configurations(robot, n, np.random.default_rng(0))
    got = base @ EquilibriumSolver(true).solve(q).probe_T
    want = cal.predict(q)
    dR = np.swapaxes(want[:, :3, :3], 1, 2) @ got[:, :3, :3]
    pos = float(np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1).max())
    return pos, float(np.linalg.norm(rotvec_from_matrix(dR), axis=1).max()), n


def full_precision_xml(spec: mujoco.MjSpec) -> str:
    """spec.to_xml() with every body's and site's pos and quat at full precision (MuJoCo
    writes 6 significant digits, micrometres on a metre arm): repr of the spec's doubles."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(spec.to_xml())
    for tag, get in (("body", spec.body), ("site", spec.site)):
        for el in root.iter(tag):
            name = el.get("name")
            if not name:
                continue
            obj = get(name)
            el.set("pos", " ".join(repr(float(v)) for v in obj.pos))
            el.set("quat", " ".join(repr(float(v)) for v in obj.quat))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def twin_probe_in_tracker(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """(4, 4) pose of site `probe` relative to site `tracker` after mj_kinematics."""

    def pose(name: str) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = data.site(name).xmat.reshape(3, 3)
        T[:3, 3] = data.site(name).xpos
        return T

    return np.linalg.inv(pose("tracker")) @ pose("probe")


# ------------------------------------------------------------------------------------------
# Compliance as joint stiffness (a loop robot's parallelogram+compliance model)

COMPLIANCE_GAINS = ("G1", "G2", "G3")
_WEIGHTLESS = 1e-6  # kg: the wrist and the probe in the twin (their weight breaks the form)


def _chain_angles(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The compliance terms' angles: chain angles of the upper arm and crank (+ their theta)."""
    p = robot.loop
    out = []
    for name in (p.upper_arm, p.crank):
        c, o = robot.drive(robot.link(name).variable or "")
        out.append(q @ np.array(c) + o + robot.link(name).theta)
    return out[0], out[1]


def gravity_amplitudes(
    robot: Robot,
    errors: dict[str, float],
    physics: Physics,
    tool_T: np.ndarray,
    balance: Balance = None,
    n: int = 12,
) -> tuple[np.ndarray, float]:
    """(A_u, A_c, B_c) of the twin's generalized gravity forces on the upper arm's and the
    crank's chain angles, Q_u = A_u cos(th_u), Q_c = A_c cos(th_c) + B_c sin(th_c) [Nm]
    (the loop closed, gravity as physics says), from central differences of the potential,
    and the largest relative residual of that form over the n sample configurations."""
    from calib.sampling import random_configurations
    from testbed.equilibrium import EquilibriumSolver

    true = twin_true_robot(robot, errors, replace(physics, gravity=False), tool_T, balance)
    solver = EquilibriumSolver(true)
    m = true.model
    d = mujoco.MjData(m)
    g = 9.81 if physics.gravity else 0.0
    q = random_configurations(robot, n, np.random.default_rng(1))
    C = np.array([robot.drive(v)[0] for v in robot.joints])
    p = robot.loop
    idx = [robot.joint_index(robot.link(k).variable or "") for k in (p.upper_arm, p.crank)]
    h = 1e-5

    def potential(qq: np.ndarray) -> np.ndarray:
        qpos = solver.solve(qq).qpos
        V = np.empty(len(qq))
        for i, row in enumerate(qpos):
            d.qpos[:] = row
            mujoco.mj_kinematics(m, d)
            V[i] = g * float(m.body_mass @ d.xipos[:, 2])
        return V

    Q = []
    for k in idx:  # move one chain angle by h, the others still (through the joint map)
        e = np.zeros(len(robot.joints))
        e[k] = h
        dq = np.linalg.solve(C, e)
        Q.append(-(potential(q + dq) - potential(q - dq)) / (2 * h))
    th_u, th_c = _chain_angles(robot, q)
    A_u = float(np.linalg.lstsq(np.cos(th_u)[:, None], Q[0], rcond=None)[0][0])
    AB = np.linalg.lstsq(np.stack([np.cos(th_c), np.sin(th_c)], axis=1), Q[1], rcond=None)[0]
    fit_u = A_u * np.cos(th_u)
    fit_c = AB[0] * np.cos(th_c) + AB[1] * np.sin(th_c)
    resid = max(
        float(np.abs(fit_u - Q[0]).max() / max(np.abs(Q[0]).max(), 1e-12)),
        float(np.abs(fit_c - Q[1]).max() / max(np.abs(Q[1]).max(), 1e-12)),
    )
    return np.array([A_u, AB[0], AB[1]]), resid


def compliance_physics(
    robot: Robot, errors: dict[str, float], gains: dict[str, float], tool_T: np.ndarray
) -> tuple[Physics, Balance, float]:
    """The twin's Physics and balance mass whose statics has the calibration's deflections:
    wrist and probe weightless; the crank's stiffness the testbed's, a point mass on the crank
    (mass and place in the loop's plane) making its generalized gravity force k (G2, G3); the
    upper arm's stiffness A_u / G1. Also the form's residual (gravity_amplitudes). CalibError
    if G1 would need a negative stiffness (a deflection against gravity)."""
    G1, G2, G3 = (gains.get(k, 0.0) for k in COMPLIANCE_GAINS)
    base = replace(
        physics_for(robot, gravity=True),
        wrist_kg=(_WEIGHTLESS,) * 3,
        payload_kg=_WEIGHTLESS,
    )
    r = max(abs(robot.link(robot.loop.crank).a), 0.1)
    v0, _ = gravity_amplitudes(robot, errors, base, tool_T)
    vx, _ = gravity_amplitudes(robot, errors, base, tool_T, (1.0, r, 0.0))
    vy, _ = gravity_amplitudes(robot, errors, base, tool_T, (1.0, 0.0, r))
    k_c = base.stiffness_2p
    need = k_c * np.array([G2, G3]) - v0[1:]
    mx, my = np.linalg.solve(np.stack([vx[1:] - v0[1:], vy[1:] - v0[1:]], axis=1), need)
    mass = float(np.hypot(mx, my))  # kg at radius r: mx, my are kg at (r, 0) and (0, r)
    balance: Balance = (mass, r * mx / mass, r * my / mass) if mass > 1e-9 else None
    v, resid = gravity_amplitudes(robot, errors, base, tool_T, balance)
    k_u = v[0] / G1 if G1 else math.inf
    if not k_u > 0:
        raise CalibError(
            f"mjcf: G1 = {G1:.3g} rad deflects the upper arm against gravity; no positive "
            "joint stiffness gives it"
        )
    big = 1e12  # a gain of 0: a joint that does not deflect
    return replace(base, stiffness_2=min(k_u, big), stiffness_2p=k_c), balance, resid

"""The calibrated robot as an MJCF digital twin, built by the testbed's own MjSpec builder.

`calibrated_spec(cal)` folds the identified deviations into the description
(`calib.use.export.calibrated_robot`) and builds it with `testbed.model_build.build_spec`,
gravity off:
the joints named as the description names them (`joint_<link>`), the loop closed by the
builder's equality, the probe frame at the calibration's tool frame (site `probe`), and a site
`tracker` at the measurement frame (world = the robot's base frame).

What each model becomes (`twin_for`):
- rigid models: the geometry, gravity off.
- a serial model (`serial`) of a loop robot: what the model is, a plain serial chain
  (`calib.use.export.serial_chain`) whose joints are the model's chain angles; its virtual joint
  (e.g. `joint_3 = q2p - q2`) is no hinge of the real robot. The header states the joint map.
- a loop robot's parallelogram+compliance model (Model 4): joint stiffness with gravity on
  (`compliance_physics`): in a parallelogram whose wrist and probe weigh nothing, the
  generalized gravity forces on the upper arm's and crank's angles have exactly the model's
  form G1 cos(th_u), G2 cos(th_c) + G3 sin(th_c), so a point mass on the crank
  (`compliance_balance`) fixing the crank's phase and stiffnesses fixing the sizes reproduce it.
- the parallelogram+gravity model (Model 5, `calib.robot.gravity`): the testbed's stiffnesses, the
  links weightless, and one point mass per body frame of the model (`gravity_mass_<link>`),
  placed so that the twin's gravity deflections are the model's (a least-squares fit of the
  masses' moments through the twin's own regressor); the constant part of the twin's
  deflection goes into the deflected joints' offsets (`gravity_physics`).
- a serial compliance form (`serial+compliance`, plain arm or loop robot): refused, it is not
  the statics of any MJCF (`SERIAL_COMPLIANCE_PROOF`).
- a plain chain's statics (`serial+gravity`): refused, as Model 5's `+joints`: its per-joint
  terms are fitted independently, a twin's masses are shared by every joint they hang from.

The builder closes a loop spatially; a calibration with the planar closure is reproduced to the
difference between the two closures, which `write_mjcf` measures (`twin_difference`) and states
in the header, as it does the first-order error of Model 5's regressor (micrometres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.robot.description import Robot
from calib.robot.transforms import (
    dh_transforms,
    invert_transforms,
    quat_from_matrix,
    rotvec_from_matrix,
)
from calib.use.export import SerialChain, calibrated_robot, joint_map_lines, serial_chain
from testbed.model import Physics, TrueRobot, layout, physics_for
from testbed.model_build import build_spec, scene_xml
from testbed.parameters import TestbedError

# A point mass the twin adds: (the MuJoCo body it rides on, its own body's name, mass [kg],
# position in the parent body [m]).
PointMass = tuple[str, str, float, tuple[float, float, float]]

SERIAL_COMPLIANCE_PROOF = """\
Why a serial compliance form (G1 cos(th2) on the shoulder, G2 cos(phi) + G3 sin(phi) on the
elbow, phi = th2 + th3 the forearm's angle) is no MJCF's statics. MJCF's passive and actuator
forces at rest come from potentials or from scalars of a transmission's own length (joint and
tendon springs, actuators' bias), so their stiffness about the commanded angles is a symmetric
matrix K; gravity's generalized forces tau = (tau2, tau3) on the shoulder and elbow of any mass
distribution satisfy tau2 - tau3 = h(th2) (moving the shoulder with phi fixed only translates
what is beyond the elbow; tested on MuJoCo's own forces). The model asks
K (G1 cos th2, G2 cos phi + G3 sin phi) = tau for all th2, phi. Its second row,
k12 G1 cos th2 + k22 (G2 cos phi + G3 sin phi) = tau3(phi), needs k12 G1 = 0; the first minus
the second, (k11 - k12) G1 cos th2 + (k12 - k22)(G2 cos phi + G3 sin phi) = h(th2), needs
k12 = k22 when (G2, G3) != 0; so G1 k22 = 0: possible only with G1 = 0 or G2 = G3 = 0."""


@dataclass(frozen=True)
class Twin:
    """What a twin is built from: `robot` the description the builder builds (a serial
    model's plain chain: `chain`), the measurement-from-base frame, the errors it still
    carries (the deflected joints' offset deviations), its Physics and the point masses it
    adds; `kind` names the realisation (`rigid`, `chain`, `compliance`, `gravity`)."""

    robot: Robot
    base: np.ndarray
    errors: dict[str, float]
    physics: Physics
    kind: str
    masses: tuple[PointMass, ...] = ()
    chain: SerialChain | None = None

    def commands(self, q: np.ndarray) -> np.ndarray:
        """The twin's joint variables at controller joints q (N, n) [rad] (a chain's map)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        return q if self.chain is None else self.chain.values(q)


def _gain_groups(cal: Calibration, gains: dict[str, float]) -> dict[str, list[str]]:
    s = cal.model.structure
    grav = set(s.gravity.gains) if s.gravity is not None else set()
    out: dict[str, list[str]] = {"compliance": [], "gravity": [], "theta": [], "other": []}
    for k in gains:
        if k in COMPLIANCE_GAINS:
            out["compliance"].append(k)
        elif k in grav:
            out["gravity"].append(k)
        elif k.startswith("theta_"):
            out["theta"].append(k)
        else:
            out["other"].append(k)
    return out


def twin_for(cal: Calibration) -> Twin:
    """The twin of a calibration (module docstring), or a CalibError naming what it would
    leave out and why."""
    robot, base, gains = calibrated_robot(cal)
    s = cal.model.structure
    groups = _gain_groups(cal, gains)
    name = cal.model.name

    rigid = "serial" if s.kind == "serial" else "parallelogram"

    def refuse(what: list[str], why: str) -> CalibError:
        return CalibError(
            f"mjcf: model {name}: the twin would leave out {', '.join(sorted(what))} ({why}); "
            f"for a twin calibrate the rigid model of the same data (h4 calibrate --model "
            f"{rigid}); to keep these terms, --format table (a URDF cannot hold them either)"
        )

    if groups["other"]:
        raise refuse(groups["other"], "no MJCF element has these terms")
    if groups["compliance"] and s.kind == "serial":
        raise refuse(
            groups["compliance"],
            "a serial compliance form is not the statics of any masses and springs unless "
            "G1 = 0 or G2 = G3 = 0, proved in testbed.export_mjcf.SERIAL_COMPLIANCE_PROOF",
        )
    if groups["compliance"] and groups["gravity"]:
        raise refuse(groups["compliance"], "the twin realises the gravity terms or G1-G3, not both")
    if groups["gravity"] and s.kind == "serial":
        raise refuse(
            groups["gravity"][:3] + ["..."],
            "serial+gravity identifies each joint's gravity terms independently, and a twin's "
            "mass deflects every joint it hangs from in the ratio of their stiffnesses, so no "
            "masses and springs give them in general",
        )
    errors = {k: gains[k] for k in groups["theta"]}
    if s.kind == "serial" and robot.has_loop:
        chain = serial_chain(cal)
        return Twin(chain.robot, base, errors, physics_for(chain.robot, gravity=False),
                    "chain", chain=chain)  # fmt: skip
    if groups["compliance"]:
        compliance = {k: gains[k] for k in groups["compliance"]}
        physics, masses, _ = compliance_physics(robot, errors, compliance, cal.tool_T)
        return Twin(robot, base, errors, physics, "compliance", masses)
    if groups["gravity"]:
        assert s.gravity is not None
        physics, masses, errors = gravity_physics(cal, robot, errors, gains)
        return Twin(robot, base, errors, physics, "gravity", masses)
    return Twin(robot, base, errors, physics_for(robot, gravity=False), "rigid")


def twin_spec(twin: Twin, tool_T: np.ndarray) -> mujoco.MjSpec:
    """build_spec, plus the twin's point masses (small spheres of inertia)."""
    return _with_masses(build_spec(twin.robot, twin.errors, twin.physics, tool_T), twin.masses)


def _with_masses(spec: mujoco.MjSpec, masses: tuple[PointMass, ...]) -> mujoco.MjSpec:
    for parent, name, mass, pos in masses:
        b = spec.body(parent).add_body(name=name, pos=[float(v) for v in pos])
        b.explicitinertial = True
        b.mass = float(mass)
        b.ipos = [0.0, 0.0, 0.0]
        b.inertia = [1e-6, 1e-6, 1e-6]
    return spec


def _true_robot(robot: Robot, errors, physics: Physics, tool_T, masses) -> TrueRobot:
    spec = _with_masses(build_spec(robot, errors, physics, tool_T), masses)
    m = spec.compile()
    sites = ("pin_site", "frame_4p_site") if robot.has_loop else ()
    ids = {name: m.site(name).id for name in (*sites, "probe_site", "flange_site")}
    return TrueRobot(robot, errors, physics, spec, m, tool_T, ids)


def twin_true_robot(twin: Twin, tool_T: np.ndarray) -> TrueRobot:
    """The twin as a testbed TrueRobot (for the testbed's statics)."""
    return _true_robot(twin.robot, twin.errors, twin.physics, tool_T, twin.masses)


def calibrated_spec(cal: Calibration, twin: Twin | None = None) -> mujoco.MjSpec:
    twin = twin or twin_for(cal)
    spec = twin_spec(twin, cal.tool_T)
    spec.modelname = f"{cal.model.robot.name}_calibrated"
    probe = spec.body("probe")
    probe.add_site(name="probe", size=[0.005, 0, 0])
    tracker = invert_transforms(twin.base)
    spec.worldbody.add_site(
        name="tracker",
        pos=[float(v) for v in tracker[:3, 3]],
        quat=[float(v) for v in quat_from_matrix(tracker[:3, :3])],
        size=[0.02, 0, 0],
    )
    return spec


def write_mjcf(cal: Calibration, out: str | Path, source: str = "") -> list[Path]:
    """Write OUT (the twin) and scene.xml beside it (`testbed.model_build.scene_xml`, with OUT),
    as one group (all or none). Returns the files written; nothing is written if the twin
    does not compile."""
    from calib.data.outputs import write_group

    texts = mjcf_texts(cal, out, source)
    write_group(texts)
    return list(texts)


def _wrap(text: str) -> str:
    """Header prose wrapped at 96 columns, indented two spaces, ending in a newline."""
    import textwrap

    return textwrap.fill(text, 96, initial_indent="  ", subsequent_indent="  ") + "\n"


def _physics_note(twin: Twin) -> str:
    springs = ", ".join(layout(twin.robot).springs)
    statics = (
        "springs about their springref: set it to the commanded angle (as the testbed does) "
        "for the statics"
    )
    if twin.kind == "compliance":
        return _wrap(
            f"Gravity on; the compliance is the stiffness of {springs}, {statics}; the wrist and "
            "probe are weightless (their weight is not in the model's form)."
        )
    if twin.kind == "gravity":
        bodies = ", ".join(name for _, name, _, _ in twin.masses)
        return _wrap(
            f"Gravity on; the gravity model's terms are the point masses {bodies} (the links "
            f"weigh nothing) and the stiffness of {springs}, {statics}. The masses are fitted "
            "so that the twin's deflections are the model's; their constant part is in the "
            "joints' offsets."
        )
    return "  Gravity off.\n"


def _chain_note(twin: Twin) -> str:
    if twin.chain is None:
        return ""
    lines = joint_map_lines(twin.chain)
    return (
        "  A serial model: this is its plain serial chain, whose joints are the model's chain\n"
        "  angles (a joint driven by several controller joints is the model's virtual joint, no\n"
        "  hinge of the real robot). Joint map, hinge values from the controller's joints\n"
        f"  ({', '.join(twin.chain.controller)}) [rad]:\n" + "\n".join(lines) + "\n"
    )


def mjcf_texts(cal: Calibration, out: str | Path, source: str = "") -> dict[Path, str]:
    """The twin's XML at OUT and its scene.xml beside it, by path (nothing written)."""
    out = Path(out)
    if cal.model.robot.has_double_loop and cal.model.structure.kind != "serial":
        return _double_loop_texts(cal, out, source)
    twin = twin_for(cal)
    spec = calibrated_spec(cal, twin)
    try:
        spec.compile()
    except ValueError as exc:
        raise CalibError(f"mjcf: the calibrated twin does not compile: {exc}") from None
    robot = cal.model.robot
    closure = cal.model.structure.closure_kind if robot.has_loop and twin.chain is None else "none"
    try:
        pos, rot, n = twin_difference(cal, twin=twin)
    except TestbedError as exc:
        raise CalibError(f"mjcf: model {cal.model.name}: the twin's statics: {exc}") from None
    size = deflection_size(cal, n) if twin.physics.gravity else 0.0
    note = (
        "  The loop is closed spatially; this calibration used the planar closure.\n"
        if closure == "planar"
        else ""
    ) + _wrap(
        f"The twin's probe differs from the calibration's prediction by at most "
        f"{pos * 1e3:.3g} mm and {math.degrees(rot):.3g} deg over {n} configurations "
        "(calib.robot.sampling.random_configurations, seed 0"
        + (
            f"; the twin's static equilibrium: {pos / size:.2%} of the {size * 1e3:.3g} mm the "
            "model's deflection terms move the probe by"
            if size > 0
            else ""
        )
        + ")."
    )
    header = (
        f"<!--\n  {robot.title}: calibrated twin, model {cal.model.name}"
        + (f" ({source})" if source else "")
        + ".\n  GENERATED by `h4 export` (format mjcf) through testbed.model.build_spec.\n"
        + _physics_note(twin)
        + _chain_note(twin)
        + "  Site `probe`: the probe frame; site `tracker`: the measurement frame "
        "(PARAMS.json's predictions\n  are the probe's pose relative to it).\n" + note + "-->\n"
    )
    scene = scene_xml(twin.robot).replace(
        f'<include file="{layout(twin.robot).xml.name}"/>', f'<include file="{out.name}"/>'
    )
    scene_path = out.with_name("scene.xml")
    if scene_path.resolve() == out.resolve():
        raise CalibError(f"{out}: the twin cannot be called scene.xml (the scene goes there)")
    return {out: header + full_precision_xml(spec), scene_path: scene}


def _double_loop_texts(cal: Calibration, out: Path, source: str) -> dict[Path, str]:
    """mjcf_texts of a robot with [[loops]] (testbed.export_double_loop)."""
    from testbed.export_double_loop import double_loop_mjcf_parts

    header, spec, scene = double_loop_mjcf_parts(cal, out, source)
    scene_path = out.with_name("scene.xml")
    if scene_path.resolve() == out.resolve():
        raise CalibError(f"{out}: the twin cannot be called scene.xml (the scene goes there)")
    return {out: header + full_precision_xml(spec), scene_path: scene}


def twin_difference(
    cal: Calibration, n: int = 200, twin: Twin | None = None
) -> tuple[float, float, int]:
    """Largest position [m] and orientation [rad] difference between the twin's probe (the
    testbed's statics, springs about the commanded angles: the loop closed by the builder's
    equality, gravity on for a compliance or gravity model) and the calibration's prediction
    at n random configurations of the controller's joints (a chain twin's joints by its map)."""
    from calib.robot.sampling import random_configurations
    from testbed.equilibrium import EquilibriumSolver

    twin = twin or twin_for(cal)
    true = twin_true_robot(twin, cal.tool_T)
    q = random_configurations(cal.model.robot, n, np.random.default_rng(0))
    got = twin.base @ EquilibriumSolver(true).solve(twin.commands(q)).probe_T
    want = cal.predict(q)
    dR = np.swapaxes(want[:, :3, :3], 1, 2) @ got[:, :3, :3]
    pos = float(np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1).max())
    return pos, float(np.linalg.norm(rotvec_from_matrix(dR), axis=1).max()), n


def deflection_size(cal: Calibration, n: int = 200) -> float:
    """The largest probe move [m] the calibration's deflection terms (compliance or gravity
    gains) make in its prediction, at the n configurations of `twin_difference`."""
    from calib.robot.sampling import random_configurations

    s = cal.model.structure
    terms = {t.gain for t in s.compliance} | set(s.gravity.gains if s.gravity else ())
    q = random_configurations(cal.model.robot, n, np.random.default_rng(0))
    x0 = np.where([name in terms for name in cal.model.parameters], 0.0, cal.x)
    rigid = cal.model.evaluate(q, x0, base_T=cal.base_T, tool_T=cal.tool_T).poses
    return float(np.linalg.norm(cal.predict(q)[:, :3, 3] - rigid[:, :3, 3], axis=1).max())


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
    masses: tuple[PointMass, ...] = (),
    n: int = 12,
) -> tuple[np.ndarray, float]:
    """(A_u, A_c, B_c) of the twin's generalized gravity forces on the upper arm's and the
    crank's chain angles, Q_u = A_u cos(th_u), Q_c = A_c cos(th_c) + B_c sin(th_c) [Nm]
    (the loop closed, gravity as physics says), from central differences of the potential,
    and the largest relative residual of that form over the n sample configurations."""
    from calib.robot.sampling import random_configurations
    from testbed.equilibrium import EquilibriumSolver

    true = _true_robot(robot, errors, replace(physics, gravity=False), tool_T, masses)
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


def _balance(robot: Robot, kg: float, x: float, y: float) -> tuple[PointMass, ...]:
    """A point mass of kg at (x, y) in the crank's body (`compliance_balance`)."""
    return ((f"link_{robot.loop.crank}", "compliance_balance", kg, (x, y, 0.0)),)


def compliance_physics(
    robot: Robot, errors: dict[str, float], gains: dict[str, float], tool_T: np.ndarray
) -> tuple[Physics, tuple[PointMass, ...], float]:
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
    vx, _ = gravity_amplitudes(robot, errors, base, tool_T, _balance(robot, 1.0, r, 0.0))
    vy, _ = gravity_amplitudes(robot, errors, base, tool_T, _balance(robot, 1.0, 0.0, r))
    k_c = base.stiffness_2p
    need = k_c * np.array([G2, G3]) - v0[1:]
    mx, my = np.linalg.solve(np.stack([vx[1:] - v0[1:], vy[1:] - v0[1:]], axis=1), need)
    mass = float(np.hypot(mx, my))  # kg at radius r: mx, my are kg at (r, 0) and (0, r)
    masses = _balance(robot, mass, r * mx / mass, r * my / mass) if mass > 1e-9 else ()
    v, resid = gravity_amplitudes(robot, errors, base, tool_T, masses)
    k_u = v[0] / G1 if G1 else math.inf
    if not k_u > 0:
        raise CalibError(
            f"mjcf: G1 = {G1:.3g} rad deflects the upper arm against gravity; no positive "
            "joint stiffness gives it"
        )
    big = 1e12  # a gain of 0: a joint that does not deflect
    return replace(base, stiffness_2=min(k_u, big), stiffness_2p=k_c), masses, resid


# ------------------------------------------------------------------------------------------
# Model 5's gravity terms as masses (a loop robot's parallelogram+gravity model)


def _frame_in_body(robot: Robot, errors: dict[str, float], link: str) -> np.ndarray:
    """Frame `link` (calib's, the link's own alpha: Table I's flange for the last) in MuJoCo's
    body `link_<link>`, which sits at the frame before it and turns with the joint:
    Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta) with the twin's errors."""
    lk = robot.link(link)
    e = errors.get(f"theta_{link}", 0.0)
    return dh_transforms(np.array([lk.theta + e]), lk.d, lk.a, lk.alpha, lk.beta)[0]


def twin_bodies(
    model: mujoco.MjModel, robot: Robot, errors: dict[str, float], frames: tuple[str, ...]
) -> dict[str, list[tuple[float, np.ndarray]]]:
    """The compiled twin's masses by the calib body frame they ride on: frame -> [(mass [kg],
    centre of mass in that frame (3,) [m])], each MuJoCo body assigned to the nearest
    `link_<L>` at or above it (bodies on other frames, e.g. the waist, are left out: they do
    not move with the loop's joints). From MuJoCo's model fields at qpos0 (the relation of a
    body to its frame does not depend on the joints)."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    out: dict[str, list[tuple[float, np.ndarray]]] = {f: [] for f in frames}
    names = {f"link_{f}": f for f in frames}
    for b in range(1, model.nbody):
        a = b
        while a > 0 and model.body(a).name not in names:
            a = int(model.body_parentid[a])
        if a == 0 or model.body_mass[b] == 0.0:
            continue
        f = names[model.body(a).name]
        body_T = np.eye(4)
        body_T[:3, :3] = d.xmat[a].reshape(3, 3)
        body_T[:3, 3] = d.xpos[a]
        F = body_T @ _frame_in_body(robot, errors, f)
        r = F[:3, :3].T @ (d.xipos[b] - F[:3, 3])
        out[f].append((float(model.body_mass[b]), r))
    return out


GRAVITY_FIT_POSES = 300  # configurations the twin's masses are fitted at (seed 2)


def gravity_physics(
    cal: Calibration, robot: Robot, errors: dict[str, float], gains: dict[str, float]
) -> tuple[Physics, tuple[PointMass, ...], dict[str, float]]:
    """The twin's Physics, point masses and errors realising Model 5's identified terms.

    Model 5's deflection of joint j is Y_j(q) . p_j (`calib.robot.gravity`: p_j = g (m_f, mu_f) /
    k_j reduced to the identified set, Y from the NOMINAL kinematics). The twin has the testbed's
    stiffnesses, its links weightless, and one point mass per body frame. Its deflections are,
    to first order, Y'_j(q) . p'_j with Y' the regressor of the twin's own (calibrated)
    geometry and p' its masses' values (`twin_bodies`, `parameters_from_bodies`): linear in the
    masses' first moments. Those moments (every component of every body frame: in the twin's
    geometry the columns the nominal one makes dependent are not quite, and their freedom takes
    up the difference) and a constant per joint (taken off the joint's offset deviation) are
    the least-squares fit of the twin's deflections to the model's at GRAVITY_FIT_POSES
    configurations. Fitting through the twin's own regressor keeps the geometric deviations'
    effect on gross torques out of the net deflection. Each mass is chosen so it sits about
    half a link length from where a mass weighs nothing extra. What is left is second order
    (the regressor at commanded, not deflected, joints): about 0.2 % of the deflection on the
    shipped loop robots. Raises CalibError for what masses and two springs cannot give:
    deflections of other joints (`+joints`: `_joints_evidence`), or a fit worse than 5 %."""
    from calib.robot.gravity import (
        STANDARD_GRAVITY,
        GravityModel,
        parameters_from_bodies,
        regressor,
    )
    from calib.robot.sampling import random_configurations

    gm = cal.model.structure.gravity
    assert isinstance(gm, GravityModel)
    springs = tuple(n.removeprefix("joint_") for n in layout(robot).springs)
    extra = [j for j, (kept, _) in gm.reduction.items() if j not in springs and kept]
    if extra:
        raise CalibError(
            f"mjcf: model {cal.model.name}: the twin would leave out the gravity deflections "
            f"of joints {', '.join(extra)} ({_joints_evidence(gm, springs[1], extra[-1], gains)})"
            "; export parallelogram+gravity without +joints, or --format table"
        )
    # every moment of every body frame: in the twin's geometry the columns the nominal one
    # makes dependent are not quite, and their freedom takes up the difference
    pairs = list(dict.fromkeys((c.frame, c.component) for c in gm.columns if c.component != "m"))
    physics = replace(
        physics_for(robot, gravity=True),
        upper_arm_kg=_WEIGHTLESS, crank_kg=_WEIGHTLESS, counterweight_kg=_WEIGHTLESS,
        coupler_kg=_WEIGHTLESS, lever_kg=_WEIGHTLESS, forearm_kg=_WEIGHTLESS,
        wrist_kg=(_WEIGHTLESS,) * 3, payload_kg=_WEIGHTLESS,
    )  # fmt: skip
    k = {springs[0]: physics.stiffness_2, springs[1]: physics.stiffness_2p}
    frames = tuple(dict.fromkeys(f for f, _ in pairs))
    joints = tuple(gm.reduction)
    q = random_configurations(cal.model.robot, GRAVITY_FIT_POSES, np.random.default_rng(2))
    x = np.array([gains.get(c.name, 0.0) for c in gm.columns])
    Y = gm.basis(q)
    want = {j: Y[:, idx] @ x[idx] for j, idx in _columns_by_joint(gm).items()}
    # the twin's own geometry, its deflected joints' offsets included
    own = replace(robot, links=tuple(
        replace(lk, theta=lk.theta + errors.get(f"theta_{lk.name}", 0.0)) for lk in robot.links
    ))  # fmt: skip
    Yt = regressor(own, gm.columns, q)
    compiled = build_spec(robot, errors, physics, cal.tool_T).compile()
    bodies0 = twin_bodies(compiled, robot, errors, tuple({c.frame for c in gm.columns}))

    def deflections(extra: dict[str, tuple[float, np.ndarray]]) -> dict[str, np.ndarray]:
        """The twin's deflections (first order) with point masses (kg, moment) added."""
        b = {f: list(v) for f, v in bodies0.items()}
        for f, (m, mu) in extra.items():
            b[f].append((m, mu / m))
        pv = parameters_from_bodies(gm, b, k, STANDARD_GRAVITY)
        xv = np.array([pv[c.name] for c in gm.columns])
        return {j: Yt[:, idx] @ xv[idx] for j, idx in _columns_by_joint(gm).items()}

    def fit(mass: dict[str, float]) -> tuple[dict[str, np.ndarray], dict[str, float], float]:
        """Moments, per-joint constants and the relative residual of the fit, masses fixed."""
        zero = {f: (mass[f], np.zeros(3)) for f in frames}
        d0 = deflections(zero)
        cols_u = []
        for f, comp in pairs:
            mu = np.zeros(3)
            mu["xyz".index(comp[1])] = 1.0
            d = deflections({**zero, f: (mass[f], mu)})
            cols_u.append(np.concatenate([d[j] - d0[j] for j in joints]))
        n = len(q)
        consts = [np.concatenate([np.ones(n) * (i == a) for i in range(len(joints))])
                  for a in range(len(joints))]  # fmt: skip
        A = np.column_stack(cols_u + consts)
        b = np.concatenate([want[j] - d0[j] for j in joints])
        sol, *_ = np.linalg.lstsq(A, b, rcond=None)
        resid = float(np.abs(A @ sol - b).max() / max(np.abs(b).max(), 1e-300))
        out = {f: np.zeros(3) for f in frames}
        for (f, comp), v in zip(pairs, sol, strict=False):
            out[f]["xyz".index(comp[1])] = v
        return out, dict(zip(joints, sol[len(pairs) :].tolist(), strict=True)), resid

    reach = {f: max(abs(robot.link(f).a), abs(robot.link(f).d), 0.2) for f in frames}
    # the moments wanted of masses too light to weigh, then masses that give them half a link
    # length out from where a mass weighs nothing extra (the moments are refitted: a mass at a
    # frame's origin is a moment of the frame before it)
    mu, _, _ = fit({f: _WEIGHTLESS for f in frames})
    mass = {f: max(float(np.linalg.norm(mu[f])) / (0.5 * reach[f]), 0.1) for f in frames}
    mu, const, resid = fit(mass)
    if resid > 0.05:
        raise CalibError(
            f"mjcf: model {cal.model.name}: point masses on the identified frames reproduce the "
            f"identified gravity deflections only to {resid:.1%}"
        )
    errors = {**errors}
    for j in joints:  # the model's constant is the offset deviation; the twin's deflection has c
        errors[f"theta_{j}"] = errors.get(f"theta_{j}", 0.0) - const[j]
    masses = []
    for f in frames:
        at = _frame_in_body(robot, errors, f) @ np.array([*(mu[f] / mass[f]), 1.0])
        masses.append((f"link_{f}", f"gravity_mass_{f}", mass[f], (at[0], at[1], at[2])))
    return physics, tuple(masses), errors


def _joints_evidence(gm, crank: str, last: str, gains: dict[str, float]) -> str:
    """Why Model 5 +joints has no twin, with this calibration's numbers.

    A twin's masses are shared by every joint they hang from: the bodies beyond the last joint
    (frame `last`) deflect it and the crank, to first order, by g mu . Y_last / k_last and
    g mu . Y_crank / k_crank with the same first moment mu. Where the reduction folds nothing
    into those four columns (the rows of `K{last}_mx_{last}` etc. are the identity, checked
    here), the model's identified values must then be mu's components over the stiffnesses:
    K{last}_c_{last} / K{crank}_c_{last} = k_crank / k_last, one positive number for c = mx and
    my. The model fits the joints' terms independently, so identified values need not have
    that structure (on the testbed's Smart H4: about -8.8 and +8.2)."""
    names = [f"K{j}_{c}_{last}" for j in (last, crank) for c in ("mx", "my")]
    general = "a twin's mass moment deflects every joint it hangs from in the ratio of their "
    general += "stiffnesses, which the model's independent per-joint terms need not respect"

    def identity_row(name: str) -> bool:
        j = name[1:].split("_")[0]
        kept, C = gm.reduction[j]
        if name not in kept:
            return False
        row = C[kept.index(name) + 1]
        others = np.delete(row, gm.gains.index(name))
        return abs(row[gm.gains.index(name)] - 1.0) < 1e-9 and not np.any(others)

    if not all(identity_row(n) for n in names):
        return general
    r = [gains.get(names[i], 0.0) / gains.get(names[i + 2], math.nan) for i in (0, 1)]
    return (
        f"{general}: {names[0]}/{names[2]} and {names[1]}/{names[3]} must be one positive "
        f"number, k_{crank}/k_{last}; identified: {r[0]:.3g} and {r[1]:.3g}"
    )


def _columns_by_joint(gm) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for i, c in enumerate(gm.columns):
        out.setdefault(c.joint, []).append(i)
    return out

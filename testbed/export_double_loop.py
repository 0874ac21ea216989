"""`h4 export --format mjcf` of a robot with `[[loops]]` (a palletizer): its calibrated twin.

The twin is `testbed.double_loop_model.build_double_loop_twin` of the calibrated description
(`calib.use.export.calibrated_robot`, the identified deviations folded into the link values),
gravity off: a body `link_<L>` per link of the description's tree with its hinge `joint_<L>`
(actuated and passive links), and every loop closed by a `connect` equality between the site
`pin_<loop>` (a pin at the end of its upper arm, sliding along the hinges' axis) and the site
`end_<lever>`, as the testbed's twin closes them. Site `probe` is the calibration's probe
frame, site `tracker` the measurement frame (world = the robot's base).

The identified tilts of the flange path's loop links (d, alpha, beta of the crank, coupler,
forearm and wrist plate) are in the twin: the pin's slide takes the loop's third equation, so
tilted hinges do not over-constrain it (as the Smart H4 twin's pin). The twin then closes each
loop spatially where the double-loop model closes it in the plane: they differ at second order
in the tilts (57 nm at 0.1 mrad, 10 um at 1 mrad of every tilt). The loops' links off the path
have no out-of-plane parameter in the model (its planar closure ignores them); were one given,
it is left out (`planar_loops`), and `double_loop_difference` measures what the twin's probe
differs by, which the header states.

The compliance and gravity forms (G1-G3, G1-G4: deflections of the drive loop's upper arm and
crank, gains times the cosine and sine of each one's own angle) become springs and masses
(`deflection_masses`): gravity on, every link and the probe weightless, the twin's springs
(SPRING) at the two deflected hinges about their commands, and one point mass on each of those
two bodies (`deflection_mass_<link>`), placed so that its weight's moment about the hinge is
the spring times the model's deflection at every angle. A mass riding on the hinge's own body
has a potential that depends on that hinge alone, so the form holds exactly whatever the
calibrated loops' lengths, and the loops carry no load (their soft equalities close exactly at
rest). What is left is second order: the twin's spring balances the weight at the deflected
angle, the model's deflection is the weight at the commanded one, so the two differ by at most
the gain times the deflection (|G| of a milliradian: a thousandth of the deflection); the
header states what the twin's statics measure.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.robot.description import Robot
from calib.robot.structure import ComplianceTerm
from calib.robot.transforms import invert_transforms, quat_from_matrix
from testbed.double_loop_model import (
    DoubleLoopTwin,
    build_double_loop_twin,
    closed_poses,
    static_poses,
)
from testbed.model import joint_values
from testbed.parameters import OUT_OF_PLANE, loop_links

DIFFERENCE_POSES = 100  # configurations the header's difference is measured at (seed 0)
SPRING_STEPS = 25  # a deflected hinge's period in the file's time steps (its armature)
WEIGHTLESS_KG = 1e-6  # a link or the probe in a deflection twin (MuJoCo needs a mass > 0)


def planar_loops(robot: Robot, nominal: Robot) -> tuple[Robot, list[str]]:
    """The calibrated description `robot` with the out-of-plane values (d, alpha, beta) of its
    loop links off the flange's path at those of the `nominal` one (the model's planar
    closure ignores them), and what was left out ("alpha_r1 = 0.0123 deg"...)."""
    loop = set(loop_links(robot)) - set(robot.chain)  # the path's tilts: the pins' slides
    left: list[str] = []
    links = []
    for lk in robot.links:
        if lk.name in loop:
            base = nominal.link(lk.name)
            values = {k: base.value(k) for k in OUT_OF_PLANE}
            for k, v in values.items():
                dv = lk.value(k) - v
                if dv != 0.0:
                    unit = ("mm", 1e3) if k == "d" else ("deg", math.degrees(1.0))
                    left.append(f"{k}_{lk.name} = {dv * unit[1]:.3g} {unit[0]}")
            lk = replace(lk, **values)  # type: ignore[arg-type]
        links.append(lk)
    return replace(robot, links=tuple(links)), left


def double_loop_twin(cal: Calibration) -> tuple[DoubleLoopTwin, np.ndarray, list[str]]:
    """The calibrated twin, the measurement-from-base frame, and what it leaves out. A model
    with deflection terms gets its springs and masses (`deflection_masses`), gravity on."""
    from calib.use.export import calibrated_robot

    s = cal.model.structure
    if s.kind == "serial":
        raise CalibError("a serial model's twin is its chain (testbed.export_mjcf.twin_for)")
    robot, base, gains = calibrated_robot(cal)
    terms = {t.gain for t in s.compliance}
    deflected = {t.link for t in s.compliance}
    offsets = {k: v for k, v in gains.items() if k.startswith("theta_") and k[6:] in deflected}
    other = sorted(set(gains) - terms - set(offsets))
    if other:
        raise CalibError(
            f"mjcf: model {cal.model.name}: the twin would leave out {', '.join(other)} (no "
            "MJCF element of the double-loop twin has these terms); to keep them, --format table"
        )
    robot, left = planar_loops(robot, cal.model.robot)
    if not terms:
        twin = build_double_loop_twin(robot, {}, gravity=False, tool_T=cal.tool_T, slides=True)
        return twin, base, left
    twin = build_double_loop_twin(
        robot, offsets, gravity=True, tool_T=cal.tool_T, payload_kg=WEIGHTLESS_KG, slides=True
    )
    return deflection_masses(twin, s.compliance, gains), base, left


def _hinge_phase(robot: Robot, t: ComplianceTerm) -> float:
    """The deflection term's angle minus the twin's hinge value (its joint map's): the link's
    nominal theta, which the hinge leaves to the body's placement."""
    lk = robot.link(t.link)
    assert lk.variable is not None
    return t.offset - robot.drive(lk.variable)[1]


def deflection_masses(
    twin: DoubleLoopTwin,
    terms: tuple[ComplianceTerm, ...],
    gains: dict[str, float],
) -> DoubleLoopTwin:
    """The twin with every body weightless and, on each deflected link's body, a point mass
    `deflection_mass_<link>` whose weight's moment about the hinge (angle h) is k (Gc cos(h +
    phi) + Gs sin(h + phi)), k the hinge's stiffness: its spring then deflects by the model's
    G cos + G sin of the link's angle (module docstring). The mass sits at the link's length
    from the axis (0.1 m at least), in the hinge's plane. CalibError for a deflected link
    that is no spring of the twin."""
    m0 = twin.model
    d = mujoco.MjData(m0)
    mujoco.mj_kinematics(m0, d)  # every hinge at 0: each body at its parent's end frame
    spec = twin.spec
    home = dict(
        zip(twin.actuated, joint_values(twin.robot, np.array([twin.robot.home]))[0], strict=True)
    )
    for body in spec.bodies:
        if body.name.startswith(("link_", "pin_")) or body.name == "probe":
            body.mass = WEIGHTLESS_KG
    for link in dict.fromkeys(t.link for t in terms):
        joint = f"joint_{link}"
        if joint not in twin.springs:
            raise CalibError(f"mjcf: link {link!r} deflects but is no spring of the twin")
        k = float(m0.jnt_stiffness[m0.joint(joint).id])
        js = spec.joint(joint)
        js.springref = float(home[joint])  # the testbed's: the command
        # MuJoCo integrates a spring explicitly: an armature that keeps the hinge's period at
        # SPRING_STEPS steps whatever the mass, and critical damping (neither moves the rest)
        js.armature = k * (SPRING_STEPS * m0.opt.timestep / (2 * math.pi)) ** 2
        js.damping = [2.0 * math.sqrt(k * js.armature), 0.0, 0.0]
        body = m0.body(f"link_{link}").id
        gx, gy, _ = d.xmat[body].reshape(3, 3).T @ m0.opt.gravity  # in the hinge's frame
        a = b = 0.0  # the wanted moment k (a cos h + b sin h)
        for t in (t for t in terms if t.link == link):
            g, phi = gains.get(t.gain, 0.0), _hinge_phase(twin.robot, t)
            if t.func == "cos":
                a, b = a + g * math.cos(phi), b - g * math.sin(phi)
            else:
                a, b = a + g * math.sin(phi), b + g * math.cos(phi)
        # a mass m at (x, y) in the body: moment m (gy x - gx y) cos h - m (gx x + gy y) sin h
        mx, my = np.linalg.solve([[gy, -gx], [-gx, -gy]], [k * a, k * b])
        moment = float(np.hypot(mx, my))
        if moment == 0.0:
            continue
        r = max(abs(twin.robot.link(link).a), 0.1)
        mass = spec.body(f"link_{link}").add_body(
            name=f"deflection_mass_{link}",
            pos=[float(mx) * r / moment, float(my) * r / moment, 0.0],
        )
        mass.explicitinertial = True
        mass.mass = moment / r
        mass.ipos = [0.0, 0.0, 0.0]
        mass.inertia = [1e-6, 1e-6, 1e-6]
    return replace(twin, model=spec.compile())


def double_loop_difference(
    cal: Calibration, twin: DoubleLoopTwin, base: np.ndarray, n: int = DIFFERENCE_POSES
) -> tuple[float, float]:
    """Largest position [m] and orientation [rad] difference between the twin's probe (its
    loops closed by MuJoCo's kinematics; with gravity, its static equilibrium, springs about
    the commands: `static_poses`) and the calibration's prediction, in the measurement frame,
    at n random configurations."""
    from calib.robot.sampling import random_configurations
    from calib.robot.transforms import rotvec_from_matrix

    q = random_configurations(cal.model.robot, n, np.random.default_rng(0))
    probe = static_poses(twin, q)[0] if _weighs(twin) else closed_poses(twin, q)[0]
    got = base @ probe
    want = cal.predict(q)
    pos = float(np.abs(got[:, :3, 3] - want[:, :3, 3]).max())
    R = np.einsum("nji,njk->nik", got[:, :3, :3], want[:, :3, :3])
    rot = float(np.linalg.norm(rotvec_from_matrix(R), axis=-1).max())
    return pos, rot


def _weighs(twin: DoubleLoopTwin) -> bool:
    return bool(twin.model.opt.gravity[2] != 0.0)


def deflection_size(cal: Calibration, n: int = DIFFERENCE_POSES) -> float:
    """The largest probe move [m] the calibration's deflection terms make in its prediction,
    at the configurations of `double_loop_difference`."""
    from calib.robot.sampling import random_configurations

    terms = {t.gain for t in cal.model.structure.compliance}
    q = random_configurations(cal.model.robot, n, np.random.default_rng(0))
    x0 = np.where([name in terms for name in cal.model.parameters], 0.0, cal.x)
    rigid = cal.model.evaluate(q, x0, base_T=cal.base_T, tool_T=cal.tool_T).poses
    return float(
        np.linalg.norm(cal.predict_parametric(q)[:, :3, 3] - rigid[:, :3, 3], axis=1).max()
    )


def _physics_note(twin: DoubleLoopTwin) -> str:
    if not _weighs(twin):
        return "Gravity off."
    m = twin.model
    springs = ", ".join(
        f"{j} {float(m.jnt_stiffness[m.joint(j).id]):.6g} Nm/rad" for j in twin.springs
    )
    masses = ", ".join(
        f"{m.body(b).name} {float(m.body_mass[b]):.6g} kg"
        for b in range(m.nbody)
        if m.body(b).name.startswith("deflection_mass_")
    )
    return (
        "Gravity on: the calibration's deflection terms are the springs "
        f"({springs}) about their springref, which is the commanded angle (set qpos_spring "
        "to each pose's command for the statics), and the point masses "
        f"{masses or '(none: zero gains)'} on those hinges' bodies, whose weight's moment is "
        "the spring times the model's deflection. The links and the probe weigh nothing "
        "(1e-6 kg), so the loops carry no load and their soft equalities close exactly at "
        "rest; the masses are no estimate of the robot's."
    )


def _joint_map(robot: Robot) -> list[str]:
    out = []
    for lk in robot.links:
        if lk.variable is None:
            continue
        coeffs, offset = robot.drive(lk.variable)
        terms = " ".join(f"{c:+.17g}*{j}" for c, j in zip(coeffs, robot.joints) if c)
        out.append(f"    joint_{lk.name} = {terms}" + (f" {offset:+.17g}" if offset else ""))
    return out


def double_loop_mjcf_parts(
    cal: Calibration, out: Path, source: str = ""
) -> tuple[str, mujoco.MjSpec, str]:
    """The twin's header comment, its MjSpec (compiled once: it builds) and the text of its
    scene.xml, which includes OUT (testbed.export_mjcf.mjcf_texts writes them)."""
    from testbed.model_build import scene_xml

    twin, base, left = double_loop_twin(cal)
    spec = twin.spec
    spec.modelname = f"{cal.model.robot.name}_calibrated"
    spec.body("probe").add_site(name="probe", size=[0.005, 0, 0])
    tracker = invert_transforms(base)
    spec.worldbody.add_site(
        name="tracker",
        pos=[float(v) for v in tracker[:3, 3]],
        quat=[float(v) for v in quat_from_matrix(tracker[:3, :3])],
        size=[0.02, 0, 0],
    )
    spec.compile()
    weighs = _weighs(twin)
    pos, rot = double_loop_difference(cal, twin, base)
    robot = twin.robot
    loops = "; ".join(
        f"{lp.name}: {lp.upper_arm}, {lp.crank}, {lp.coupler}, {lp.lever}"
        for lp in twin.structure.loops
    )
    header = [
        f"<!--\n  {robot.title}: calibrated twin, model {cal.model.name}"
        + (f" ({source})" if source else "")
        + ".",
        "  GENERATED by `h4 export` (format mjcf) through testbed.double_loop_model.",
        _wrap(_physics_note(twin)),
        _wrap(
            "Loops (upper arm, crank, coupler, lever), each closed by the connect equality "
            f"closure_<loop> of site pin_<loop> (on the upper arm's end, sliding along the "
            f"hinges' axis: slide_<loop>) on end_<lever>: {loops}. The loops close spatially "
            "(the calibration's closure is planar: second order in the path's tilts). The "
            "equalities are soft (solref); for the kinematics close them exactly (Newton on the "
            "passive hinges and slides, as testbed.double_loop_model.closed_poses does) or let "
            "the model come to rest. Joint map, hinge values from the controller's joints "
            f"({', '.join(robot.joints)}) [rad]:"
        ),
        *_joint_map(robot),
        _wrap(
            "Site `probe`: the probe frame; site `tracker`: the measurement frame "
            "(PARAMS.json's predictions are the probe's pose relative to it)."
        ),
    ]
    if left:
        header.append(_wrap("Left out (off the flange's path): " + ", ".join(left) + "."))
    size = deflection_size(cal) if weighs else 0.0
    statics = (
        f" The twin's static equilibrium misses by {pos / size:.2%} of the {size * 1e3:.3g} mm "
        "the model's deflection terms move the probe by."
        if size > 0
        else ""
    )
    header.append(
        _wrap(
            "The twin's probe differs from the calibration's prediction by at most "
            f"{pos * 1e3:.3g} mm and {math.degrees(rot):.3g} deg over {DIFFERENCE_POSES} "
            f"configurations (calib.robot.sampling.random_configurations, seed 0).{statics}"
        )
        + "\n-->\n"
    )
    return "\n".join(header), spec, _include(scene_xml(robot), out.name)


def _wrap(text: str) -> str:
    """Header prose wrapped at 96 columns, indented two spaces (no final newline)."""
    import textwrap

    return textwrap.fill(text, 96, initial_indent="  ", subsequent_indent="  ")


def _include(scene: str, name: str) -> str:
    """The scene's include line pointed at the twin's file."""
    import re

    return re.sub(r'<include file="[^"]*"/>', f'<include file="{name}"/>', scene, count=1)

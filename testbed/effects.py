"""Unmodelled effects of the true robot: physics no calibration model in calib/ contains.

Each effect is an option of `Effects` (a field of `testbed.model.Physics`), with a physical
size, and every option is off by default, so that a robot built without them is exactly the
testbed robot of before (same MuJoCo model, same statics, same numbers):

- `compliance`: springs at joints that are otherwise held at their commands (joint 1's
  torsion, the wrist joints), stiffness [Nm/rad] by link name, about the commanded angle; the
  statics solves for them as for the springs of joints 2 and 2'.
- `bending`: a link as an elastic beam, two bodies joined at a third of the link's length by
  two hinges about the axes perpendicular to the link, each of stiffness k = 4 EI / (3 L)
  (EI [N m^2] by link, L its length). A cantilever of length L loaded at its tip by a force F
  has tip deflection F L^3 / (3 EI) and tip rotation F L^2 / (2 EI); the hinge at L / 3 with
  that k gives both exactly (a tip moment: the deflection exactly, the rotation 3/4 of it).
  The part of the link beyond the hinge carries that part of its mass.
- `transmission`: a periodic error of each joint's angle with its own angle, first and second
  harmonic: Delta = A1 cos(theta + phi1) + A2 cos(2 theta + phi2) [rad], theta the joint's
  commanded (hinge) angle, as gear and encoder eccentricity give it.
- `backlash`: a dead band b [rad] per joint: the output sits b / 2 to the side the load takes
  it (the sign of the gravity torque on the gear, where that torque exceeds
  `backlash_torque_Nm`), else b / 2 behind the approach direction (the sign of the joint's last
  move, which the campaign records: `approach_directions`).
- `thermal_strain`: every link length (the a and d of each link) grows by thermal_strain x
  t / duration_s over the campaign (a linear warm-up), t the pose's time stamp
  (`campaign_times`: poses measured at a steady rate over duration_s).

`solve_equilibrium` is the statics with the effects: the joint offsets (transmission,
backlash) shift the commanded hinge values (the springs' references too), and thermal growth
builds the robot at each pose's lengths. `field_effects` is the `field` preset, for loop
robots and plain arms through the same builders and statics (sizes, sources and which of them
are verified: mjcf/comau_smart_h4/README.md and mjcf/abb_irb120/README.md, "Unmodelled
effects").
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from calib.robot.description import Robot
from testbed.parameters import TestbedError

if TYPE_CHECKING:
    import mujoco

    from testbed.equilibrium import Equilibrium
    from testbed.model import TrueRobot

BEND_AT = 1.0 / 3.0  # where along the link the bending hinges sit (from its joint)
EFFECT_NAMES = ("compliance", "bending", "transmission", "backlash", "thermal")


@dataclass(frozen=True)
class Effects:
    """The unmodelled effects of a true robot (module docstring); all off by default.

    compliance: (link, stiffness [Nm/rad]); bending: (link, EI_a, EI_b [N m^2]) about the
    first and second bending axis (`bend_axes`); transmission: (link, A1 [rad], phi1 [rad],
    A2 [rad], phi2 [rad]); backlash: (link, band [rad]); thermal_strain: relative growth of
    every length at the end of the campaign; duration_s: the campaign's length [s]."""

    compliance: tuple[tuple[str, float], ...] = ()
    bending: tuple[tuple[str, float, float], ...] = ()
    transmission: tuple[tuple[str, float, float, float, float], ...] = ()
    backlash: tuple[tuple[str, float], ...] = ()
    backlash_torque_Nm: float = 5.0
    thermal_strain: float = 0.0
    duration_s: float = 3600.0

    def any(self) -> bool:
        return bool(
            self.compliance
            or self.bending
            or self.transmission
            or self.backlash
            or self.thermal_strain
        )

    def only(self, name: str) -> Effects:
        """These effects with all but one (an EFFECT_NAMES entry) switched off."""
        if name not in EFFECT_NAMES:
            raise TestbedError(f"unknown effect {name!r} (effects: {', '.join(EFFECT_NAMES)})")
        keep = {"thermal": "thermal_strain"}.get(name, name)
        off = {k: v for k, v in asdict(Effects()).items() if k in _SWITCHES and k != keep}
        return replace(self, **off)

    def to_dict(self) -> dict[str, Any]:
        return {
            "compliance_Nm_per_rad": dict(self.compliance),
            "bending_EI_Nm2": {k: [a, b] for k, a, b in self.bending},
            "transmission_rad": {k: [a1, p1, a2, p2] for k, a1, p1, a2, p2 in self.transmission},
            "backlash_rad": dict(self.backlash),
            "backlash_torque_Nm": self.backlash_torque_Nm,
            "thermal_strain": self.thermal_strain,
            "duration_s": self.duration_s,
        }


_SWITCHES = ("compliance", "bending", "transmission", "backlash", "thermal_strain")


def check_effects(robot: Robot, effects: Effects) -> None:
    """Every link named exists and can carry the effect; sizes finite and non-negative where
    they are magnitudes. Raises TestbedError naming the effect and the link."""
    actuated = {lk.name for lk in robot.links if lk.joint == "actuated"}
    springs = set(spring_links(robot))
    groups: list[tuple[str, tuple[tuple, ...], set[str]]] = [
        ("compliance", effects.compliance, actuated - springs),
        ("transmission", effects.transmission, actuated),
        ("backlash", effects.backlash, actuated),
        ("bending", effects.bending, set(bendable_links(robot))),
    ]
    for what, entries, allowed in groups:
        for entry in entries:
            link = entry[0]
            if link not in allowed:
                raise TestbedError(
                    f"effects: {what}: link {link!r} cannot carry it "
                    f"(links: {', '.join(sorted(allowed))})"
                )
            if not all(math.isfinite(float(v)) for v in entry[1:]):
                raise TestbedError(f"effects: {what}: link {link}: values must be finite")
    for what, entries in (("compliance", effects.compliance), ("bending", effects.bending)):
        for entry in entries:
            if min(entry[1:]) <= 0:
                raise TestbedError(f"effects: {what}: link {entry[0]}: stiffness must be > 0")
    for link, band in effects.backlash:
        if band < 0:
            raise TestbedError(f"effects: backlash: link {link}: band must be >= 0")
    if not (math.isfinite(effects.thermal_strain) and effects.duration_s > 0):
        raise TestbedError("effects: thermal_strain must be finite and duration_s > 0")


def spring_links(robot: Robot) -> tuple[str, str]:
    """The links whose joints already carry the testbed's springs (`testbed.model.Layout`):
    the loop's upper arm and crank, or a plain arm's shoulder and elbow."""
    from calib.robot.kinematics import weight_carrying_links

    p = robot.parallelogram
    return (p.upper_arm, p.crank) if p is not None else weight_carrying_links(robot)


def bendable_links(robot: Robot) -> tuple[str, ...]:
    """The links the builders can make beams of: a loop robot's upper arm and the actuated
    links after its lever (the wrist), a plain arm's chain links; each with a tube of
    non-zero length (hypot(a, d))."""
    names = [lk.name for lk in robot.chain_links(tool=False)]
    p = robot.parallelogram
    if p is not None:
        after = names[names.index(p.lever) + 1 :]
        names = [p.upper_arm] + [n for n in after if robot.link(n).joint == "actuated"]
    return tuple(n for n in names if math.hypot(robot.link(n).a, robot.link(n).d) > 0)


# ---------------------------------------------------------------------------- the builder


def bend_axes(end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two bending axes of a link whose tube runs from its joint to `end` (body frame):
    a = the joint axis z made perpendicular to the tube (x where the tube is along z), b = tube
    x a."""
    u = end / np.linalg.norm(end)
    z = np.array([0.0, 0.0, 1.0])
    ref = z if abs(u @ z) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = ref - (ref @ u) * u
    a /= np.linalg.norm(a)
    return a, np.cross(u, a)


def bend_stiffness(EI: float, length: float) -> float:
    """The hinge stiffness [Nm/rad] at a third of a beam's length (module docstring)."""
    return 4.0 * EI / (3.0 * length)


def bend_joint_names(link: str) -> tuple[str, str]:
    return f"bend_{link}_a", f"bend_{link}_b"


def add_bend(
    body: mujoco.MjsBody, link: str, end: np.ndarray, EI: tuple[float, float]
) -> tuple[mujoco.MjsBody, np.ndarray]:
    """Insert link `link`'s bending body into `body` (the link's body, tube from its origin to
    `end`): at BEND_AT of the tube, two hinges about `bend_axes` with `bend_stiffness`.
    Returns the new body and its pose in `body` (4x4; the link's children go below it)."""
    import mujoco

    end = np.asarray(end, float)
    L = float(np.linalg.norm(end))
    T = np.eye(4)
    T[:3, 3] = BEND_AT * end
    b = body.add_body(name=f"bend_{link}", pos=T[:3, 3].tolist())
    for jn, axis, ei in zip(bend_joint_names(link), bend_axes(end), EI, strict=True):
        j = b.add_joint(name=jn, type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis.tolist())
        j.stiffness = [bend_stiffness(ei, L), 0.0, 0.0]
        j.springref = 0.0
    return b, T


def bending_of(effects: Effects) -> dict[str, tuple[float, float]]:
    return {k: (a, b) for k, a, b in effects.bending}


def extra_free_joints(effects: Effects) -> tuple[str, ...]:
    """The MuJoCo joints the effects add to the statics' unknowns: the compliant joints, then
    the bending hinges."""
    out = [f"joint_{k}" for k, _ in effects.compliance]
    for k, _, _ in effects.bending:
        out += list(bend_joint_names(k))
    return tuple(out)


# ---------------------------------------------------------------------------- the campaign


def campaign_times(n: int, effects: Effects) -> np.ndarray:
    """Time stamps [s] of n poses measured at a steady rate over the campaign."""
    return np.arange(n) * (effects.duration_s / max(n, 1))


def approach_directions(robot: Robot, q: np.ndarray) -> np.ndarray:
    """(N, n) +1 / -1: the sign of each joint's last move, the campaign visiting the
    configurations in order from robot.home (a joint that does not move keeps its last sign,
    +1 at the start)."""
    q = np.atleast_2d(q)
    prev = np.vstack([np.asarray(robot.home)[None, :], q[:-1]])
    d = np.sign(q - prev)
    out = np.ones_like(q)
    last = np.ones(q.shape[1])
    for i in range(q.shape[0]):
        last = np.where(d[i] != 0, d[i], last)
        out[i] = last
    return out


def transmission_offsets(effects: Effects, layout_actuated: tuple[str, ...], v: np.ndarray):
    """(N, n) the transmission errors [rad] of the actuated hinges at commanded hinge values v."""
    out = np.zeros_like(v)
    for link, a1, p1, a2, p2 in effects.transmission:
        j = layout_actuated.index(f"joint_{link}")
        th = v[:, j]
        out[:, j] = a1 * np.cos(th + p1) + a2 * np.cos(2 * th + p2)
    return out


def backlash_offsets(
    effects: Effects, layout_actuated: tuple[str, ...], load: np.ndarray, approach: np.ndarray
) -> np.ndarray:
    """(N, n) the backlash offsets [rad]: b / 2 towards the load where |load| exceeds
    backlash_torque_Nm, else b / 2 behind the approach direction. load: (N, n) the torque
    the gear carries [Nm], positive where it turns the joint positively."""
    out = np.zeros_like(load)
    for link, band in effects.backlash:
        j = layout_actuated.index(f"joint_{link}")
        loaded = np.abs(load[:, j]) > effects.backlash_torque_Nm
        side = np.where(loaded, np.sign(load[:, j]), -approach[:, j])
        out[:, j] = 0.5 * band * side
    return out


def thermal_errors(robot: Robot, errors: dict[str, float], strain: float) -> dict[str, float]:
    """The error set with every link's a and d grown by `strain` of its nominal value."""
    out = dict(errors)
    for lk in robot.links:
        for kind in ("a", "d"):
            nominal = lk.value(kind)
            if nominal:
                key = f"{kind}_{lk.name}"
                out[key] = out.get(key, 0.0) + strain * nominal
    return out


def joint_loads(true: TrueRobot, eq: Equilibrium, v: np.ndarray) -> np.ndarray:
    """(N, n) the torque each actuated joint's gear carries at an equilibrium [Nm], positive
    where it would turn the joint positively: a spring's k (x - reference), a held joint's
    gravity torque -qfrc_bias."""
    m = true.model
    from testbed.model import layout

    lay = layout(true.robot)
    free = set(lay.springs) | {f"joint_{k}" for k, _ in true.physics.effects.compliance}
    out = np.empty_like(v)
    assert eq.actuated_bias is not None
    for j, jn in enumerate(lay.actuated):
        if jn in free:
            k = float(m.jnt_stiffness[m.joint(jn).id])
            out[:, j] = k * (eq.qpos[:, true.qposadr(jn)] - v[:, j])
        else:
            out[:, j] = -eq.actuated_bias[:, j]
    return out


def solve_equilibrium(
    true: TrueRobot,
    q: np.ndarray,
    time_s: np.ndarray | None = None,
    approach: np.ndarray | None = None,
) -> Equilibrium:
    """The statics of `true` at commanded joints q (N, n) with its physics' effects: with none,
    exactly `EquilibriumSolver(true).solve(q)`. time_s: (N,) the poses' time stamps (thermal
    growth; default `campaign_times`); approach: (N, n) approach directions (backlash; default
    `approach_directions`)."""
    from testbed.equilibrium import EquilibriumSolver, check_configurations, concatenate
    from testbed.model import build_true_robot, layout

    eff = true.physics.effects
    if not eff.any():
        return EquilibriumSolver(true).solve(q)
    q = check_configurations(true, q)
    robot = true.robot
    n = q.shape[0]
    t = campaign_times(n, eff) if time_s is None else np.asarray(time_s, float)
    s = approach_directions(robot, q) if approach is None else np.asarray(approach, float)
    actuated = layout(robot).actuated
    if eff.thermal_strain:
        strains = eff.thermal_strain * t / eff.duration_s
        groups = [np.flatnonzero(strains == x) for x in np.unique(strains)]
        parts = []
        for idx in groups:
            grown = thermal_errors(robot, true.errors, float(strains[idx[0]]))
            hot = build_true_robot(robot, grown, true.physics, true.tool_T)
            parts.append((idx, _solve_offsets(hot, q[idx], s[idx], actuated)))
        return concatenate(n, parts)
    return _solve_offsets(true, q, s, actuated)


def _solve_offsets(
    true: TrueRobot, q: np.ndarray, approach: np.ndarray, actuated: tuple[str, ...]
) -> Equilibrium:
    """One robot's statics with the transmission errors and (a second solve, at the loads of
    the first) the backlash offsets."""
    from testbed.equilibrium import EquilibriumSolver
    from testbed.model import joint_values

    eff = true.physics.effects
    solver = EquilibriumSolver(true)
    v = joint_values(true.robot, q)
    offsets = transmission_offsets(eff, actuated, v)
    eq = solver.solve(q, check=False, offsets=offsets)
    if not eff.backlash:
        return eq
    load = joint_loads(true, eq, v + offsets)
    offsets = offsets + backlash_offsets(eff, actuated, load, approach)
    return solver.solve(q, check=False, offsets=offsets)


# ---------------------------------------------------------------------------- the field preset

# Sizes of the `field` preset. Sources, and which of them are verified: the MJCF READMEs
# (mjcf/comau_smart_h4/README.md and mjcf/abb_irb120/README.md, "Unmodelled effects").
FIELD: dict[str, Any] = {
    # joint stiffness of the joints the testbed otherwise holds rigidly, as multiples of the
    # robot's own shoulder spring (the H4: 1.5e6 Nm/rad, so joint 1 3.0e6 and the wrist 5.0e5
    # Nm/rad): the first (base) joint a main axis like the shoulder, the wrist about a third
    # of one. The ratios are a choice; the sizes agree within 2x with the per-joint figures
    # that could be read: Harmonic Drive CHA-50/58 actuators 2.5e5-7.1e5 Nm/rad (verified),
    # a KUKA KR500 from modal tests 2.3e6 at joint 1, 0.2e6-3.0e6 at the wrist (an unreviewed
    # project file). Dumas, Caro, Garnier, Furet 2011 (KUKA KR240-2) still NOT VERIFIED; a
    # generic 6.6e6 per joint quoted from Klimchik's thesis NOT VERIFIED (mjcf README).
    "k_base_per_shoulder": 2.0,
    "k_wrist_per_shoulder": 1.0 / 3.0,
    # the H4's upper arm: a hollow cast-iron box 300 x 200 mm, 12 mm wall, E = 170 GPa
    # (an assumption from the arm's size, not from a source)
    "upper_arm_EI": (
        170e9 * (0.2 * 0.3**3 - 0.176 * 0.276**3) / 12.0,
        170e9 * (0.3 * 0.2**3 - 0.276 * 0.176**3) / 12.0,
    ),
    # the H4's forearm tube: cast aluminium, 250 mm diameter, 12 mm wall, E = 70 GPa (an
    # assumption from the arm's size, not from a source)
    "forearm_EI": (70e9 * math.pi / 64.0 * (0.25**4 - 0.226**4),) * 2,
    # a plain arm's upper arm and forearm: cast-aluminium tubes (E = 70 GPa) of the diameter
    # its twin draws them with (testbed.model.serial_link_radius), wall a tenth of it (an
    # assumption, not from a source: links stiffer than the joints, as Dumas et al. assume)
    "tube_wall_per_diameter": 0.1,
    "tube_E_Pa": 70e9,
    # transmission error amplitudes of the first and second harmonic [rad]: within the
    # 2.9e-4 rad (1 arcmin) peak to peak per output turn that Harmonic Drive's CSF/CSG
    # catalogue gives and the < 0.5-2 arcmin of its CHA actuators (verified; the split into
    # these two harmonics is a choice; RV reducers' tables NOT VERIFIED)
    "transmission": (30e-6, 10e-6),
    # backlash band [rad], taken up by a gravity torque above 5 Nm: a choice, NOT VERIFIED
    # against a robot, 7x inside the verified < 1 arcmin (2.9e-4 rad) lost motion of Harmonic
    # Drive's CHA actuators
    "backlash": 40e-6,
    # length growth over a one-hour campaign (about 2.6 K on steel, 11.5e-6 / K; the warm-up
    # drift literature cited is NOT VERIFIED: no robot's um or um/K figure was found)
    "thermal_strain": 3.0e-5,
    "duration_s": 3600.0,
}


def tube_EI(diameter: float) -> float:
    """EI [N m^2] of FIELD's cast-aluminium tube of that outer diameter [m]."""
    D = diameter
    d = D * (1.0 - 2.0 * FIELD["tube_wall_per_diameter"])
    return float(FIELD["tube_E_Pa"] * math.pi / 64.0 * (D**4 - d**4))


def upper_arm_and_forearm(robot: Robot) -> tuple[str, str]:
    """The links that bend in the `field` preset: the upper arm (the loop's, or a plain arm's
    shoulder link), and the forearm: the first actuated link whose tube has a length after
    the lever (a loop) or after the elbow (a plain arm)."""
    p = robot.parallelogram
    upper, after_of = (p.upper_arm, p.lever) if p is not None else spring_links(robot)
    names = [lk.name for lk in robot.chain_links(tool=False)]
    after = [n for n in names[names.index(after_of) + 1 :] if robot.link(n).joint == "actuated"]
    forearm = next((n for n in after if n in bendable_links(robot)), None)
    if forearm is None:
        raise TestbedError(f"{robot.path}: no forearm link with a length after link {after_of}")
    return upper, forearm


def shoulder_stiffness(robot: Robot) -> float:
    """The stiffness [Nm/rad] of the robot's shoulder spring in its testbed twin
    (`testbed.model.physics_for`: the description's [testbed] table over the defaults)."""
    from testbed.model import physics_for

    physics = physics_for(robot)
    if robot.parallelogram is not None:
        return float(physics.stiffness_2)
    shoulder = spring_links(robot)[0]
    return float(dict(physics.spring_stiffness).get(shoulder, physics.stiffness_2))


def field_effects(robot: Robot, rng: np.random.Generator) -> Effects:
    """The `field` preset: every effect at FIELD's sizes, the transmission errors' phases
    uniform from rng. Loop robots and plain arms alike: compliance at every actuated joint
    without a spring (FIELD's multiples of the shoulder spring), bending of the upper arm and
    forearm (the H4's sections on a loop robot, FIELD's tube on a plain arm), transmission
    errors and backlash at every joint, thermal growth."""
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable}
    actuated = [by_var[v] for v in robot.joints]
    a1, a2 = FIELD["transmission"]
    phases = rng.uniform(-math.pi, math.pi, (len(actuated), 2))
    transmission = tuple(
        (n, a1, float(p1), a2, float(p2)) for n, (p1, p2) in zip(actuated, phases, strict=True)
    )
    backlash = tuple((n, float(FIELD["backlash"])) for n in actuated)
    k_shoulder = shoulder_stiffness(robot)
    springs = spring_links(robot)
    held = [n for n in actuated if n not in springs]
    ratios = [FIELD["k_base_per_shoulder"]] + [FIELD["k_wrist_per_shoulder"]] * (len(held) - 1)
    compliance = tuple((n, float(r * k_shoulder)) for n, r in zip(held, ratios, strict=True))
    upper, forearm = upper_arm_and_forearm(robot)
    if robot.parallelogram is not None:
        ei_upper, ei_forearm = FIELD["upper_arm_EI"], FIELD["forearm_EI"]
    else:
        from testbed.model import serial_link_radius

        ei_upper = (tube_EI(2.0 * serial_link_radius(robot, upper)),) * 2
        ei_forearm = (tube_EI(2.0 * serial_link_radius(robot, forearm)),) * 2
    bending = (
        (upper, float(ei_upper[0]), float(ei_upper[1])),
        (forearm, float(ei_forearm[0]), float(ei_forearm[1])),
    )
    return Effects(
        compliance=compliance,
        bending=bending,
        transmission=transmission,
        backlash=backlash,
        thermal_strain=float(FIELD["thermal_strain"]),
        duration_s=float(FIELD["duration_s"]),
    )

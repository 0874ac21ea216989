"""The `field` preset of the unmodelled effects (`testbed.effects`): every effect on at a
field robot's sizes, for loop robots and plain arms through the same builders and statics
(sizes, sources and which of them are verified: mjcf/comau_smart_h4/README.md and
mjcf/abb_irb120/README.md, "Unmodelled effects"). Apart from `testbed.effects` because its
sizes come from the robot's testbed twin (`testbed.model`), which imports the effects.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from calib.robot.description import Robot
from testbed.effects import Effects, bendable_links, spring_links
from testbed.parameters import TestbedError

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
    # its twin draws them with (testbed.model_build.serial_link_radius), wall a tenth of it (an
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
        from testbed.model_build import serial_link_radius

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

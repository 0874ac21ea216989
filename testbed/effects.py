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

This module describes the effects and builds their parts of the model; it imports neither
the model nor the statics, which import it. `testbed.effects_statics.solve_equilibrium` is the
statics with the effects, `testbed.effects_field.field_effects` the `field` preset.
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
    from calib.robot.structure import weight_carrying_links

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

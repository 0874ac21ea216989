"""Error sets: which parameter names a true robot accepts, and the seeded presets.

An error set is a dict from interfaces.md parameter names (`a_2p`, `theta_1`, `b_0`, ...) to
deviations from the nominal description, in SI (metres, radians). The testbed accepts every
DH/Hayati parameter of every link on the paper's chain, the upper arm `2` and the virtual tool
frame `7`, and the six base parameters. The compliance gains `G1, G2, G3` are model outputs, not
physical errors: the testbed's compliance comes from its springs and masses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from calib.errors import CalibError
from calib.robot.description import KINDS, Robot
from testbed.simulate_options import PRESETS

BASE_KINDS = ("a", "b", "alpha", "beta", "theta", "d")
OUT_OF_PLANE = ("d", "alpha", "beta")  # a planar loop's link: what its plane does not hold


class TestbedError(CalibError):
    """Bad input to the testbed (unknown parameter, pose out of limits, loop that cannot close,
    equilibrium that does not converge); the message is one line naming what is wrong."""

    __test__ = False  # not a pytest test class, whatever its name


def parameter_names(robot: Robot) -> tuple[str, ...]:
    """Every parameter a true robot can carry an error in, base first, in chain order (a
    robot with `[[loops]]`: every link of its tree, `calib.robot.double_loop`)."""
    if robot.has_double_loop:
        from calib.robot.double_loop import double_loop_structure

        return double_loop_structure(robot).candidates
    names = [f"{k}_0" for k in BASE_KINDS]
    for link in robot.all_link_names(tool=True):
        names += [f"{k}_{link}" for k in KINDS]
    return tuple(names)


def check_errors(robot: Robot, errors: Mapping[str, float], where: str = "error set") -> dict:
    """Validate names and values; return a plain {name: float} dict. Raises TestbedError."""
    valid = set(parameter_names(robot))
    out: dict[str, float] = {}
    for name, value in errors.items():
        if name not in valid:
            raise TestbedError(
                f"{where}: unknown parameter {name!r} (valid: {', '.join(parameter_names(robot))})"
            )
        # a JSON number only: true would be read as 1 (a metre) and "0.001" parsed, silently
        if isinstance(value, bool | np.bool_) or not isinstance(
            value, int | float | np.integer | np.floating
        ):
            raise TestbedError(f"{where}: {name} must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise TestbedError(f"{where}: {name} must be finite, got {value!r}")
        out[name] = v
    return out


def loop_links(robot: Robot) -> tuple[str, ...]:
    """The links of every loop: the parallelogram's, then each of `[[loops]]`'."""
    p = robot.parallelogram
    if p is None:
        return ()
    out = [p.upper_arm, p.crank, p.coupler, p.lever]
    for lp in robot.extra_loops:
        out += [n for n in (lp.upper_arm, lp.crank, lp.coupler, lp.lever) if n not in out]
    return tuple(out)


def paper_errors(robot: Robot, rng: np.random.Generator, magnitude: float = 4e-3) -> dict:
    """Sec. 3 of the paper: uniform in +-4e-3 (m or rad) on every parameter of the 8-link chain
    and of the upper arm. No base or tool errors (Table III has none). The theta of a passive
    link is left out: the closure sets that angle, so an offset there means nothing."""
    passive = {lk.name for lk in robot.links if lk.joint == "passive"}
    names = []
    for link in robot.all_link_names(tool=False):
        names += [f"{k}_{link}" for k in KINDS if not (k == "theta" and link in passive)]
    return {
        n: float(v)
        for n, v in zip(names, rng.uniform(-magnitude, magnitude, len(names)), strict=True)
    }


# Standard deviations of the `realistic` preset, each with its reason.
REALISTIC_SIGMA = {
    # Table V (Model 4 on the real H4): the parallelogram's identified length errors are about
    # 1 mm and its angle errors about 0.02 deg.
    "loop_length": 1.0e-3,
    "loop_angle": math.radians(0.02),
    # Other links of a machined and assembled arm of this size: a few tenths of a mm in the
    # lengths, a few hundredths of a degree in the twists (the same order as Table V), and joint
    # zero offsets of a few hundredths of a degree (encoder mastering).
    "length": 0.3e-3,
    "angle": math.radians(0.02),
    "offset": math.radians(0.03),
    # Base: the robot's base frame against its nominal mounting: 1 mm, 0.05 deg.
    "base_length": 1.0e-3,
    "base_angle": math.radians(0.05),
    # TOOL (frame 7, the flange against the nominal): 0.2 mm, 0.02 deg.
    "tool_length": 0.2e-3,
    "tool_angle": math.radians(0.02),
}


def realistic_errors(robot: Robot, rng: np.random.Generator) -> dict:
    """Gaussian errors with the magnitudes of REALISTIC_SIGMA, on every parameter (base,
    chain, upper arm, tool frame 7) except the thetas of passive links."""
    s = REALISTIC_SIGMA
    passive = {lk.name for lk in robot.links if lk.joint == "passive"}
    loop = set(loop_links(robot))
    tool = robot.tool_link.name
    out: dict[str, float] = {}
    for kind in BASE_KINDS:
        sig = s["base_length"] if kind in ("a", "b", "d") else s["base_angle"]
        out[f"{kind}_0"] = float(rng.normal(0.0, sig))
    for link in robot.all_link_names(tool=True):
        for kind in KINDS:
            if kind == "theta" and link in passive:
                continue
            linear = kind in ("d", "a")
            if link == tool:
                sig = s["tool_length"] if linear else s["tool_angle"]
            elif link in loop:
                sig = s["loop_length"] if linear else s["loop_angle"]
            elif kind == "theta":
                sig = s["offset"]
            else:
                sig = s["length"] if linear else s["angle"]
            out[f"{kind}_{link}"] = float(rng.normal(0.0, sig))
    # theta_0 and d_0 fold into theta_1 and d_1 (Eq. 21); keep them zero so the truth is unique.
    out["theta_0"] = 0.0
    out["d_0"] = 0.0
    return out


def error_preset(robot: Robot, name: str, seed: int | np.random.Generator = 0) -> dict:
    """A seeded error set by preset name: `realistic` (default elsewhere) or `paper`; `field`
    is `realistic`'s errors with the unmodelled effects on (`testbed.effects_field.field_effects`,
    which `testbed.simulate.simulate` adds to the physics)."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if robot.extra_loops:  # a [[loops]] robot's twin carries its own (testbed.double_loop_model)
        if name != "realistic":
            raise TestbedError(
                f"{robot.path}: robot {robot.name} has [[loops]]: its twin takes the error "
                f"preset realistic only, not {name!r}"
            )
        return double_loop_errors(robot, rng)
    if name == "paper":
        return paper_errors(robot, rng)
    if name in ("realistic", "field"):
        return realistic_errors(robot, rng)
    raise TestbedError(f"unknown error preset {name!r} (presets: {', '.join(PRESETS)})")


def double_loop_errors(robot: Robot, rng: np.random.Generator) -> dict[str, float]:
    """The `realistic` preset of a robot with `[[loops]]` (`testbed.parameters.error_preset`):
    seeded errors of REALISTIC_SIGMA's sizes on every parameter the twin carries: the loops'
    links in-plane only (theta, a), no theta of a passive link, theta_0 = d_0 = 0."""
    from calib.robot.double_loop import double_loop_structure

    s = double_loop_structure(robot)
    loop = {n for lp in s.loops for n in (lp.upper_arm, lp.crank, lp.coupler, lp.lever)}
    tool = robot.tool_link.name
    sig = REALISTIC_SIGMA
    out: dict[str, float] = {}
    for name in s.candidates:
        kind, _, link = name.rpartition("_")
        linear = kind in ("a", "b", "d")
        if link == "0":
            if kind in ("theta", "d"):
                continue
            sigma = sig["base_length"] if linear else sig["base_angle"]
        elif link in loop:
            if kind not in ("theta", "a") or (link in s.passive_links() and kind == "theta"):
                continue
            sigma = sig["loop_length"] if linear else sig["loop_angle"]
        elif link == tool:
            sigma = sig["tool_length"] if linear else sig["tool_angle"]
        elif kind == "theta":
            sigma = sig["offset"]
        else:
            sigma = sig["length"] if linear else sig["angle"]
        out[name] = float(rng.normal(0.0, sigma))
    return out


def planar_loop_only(robot: Robot, errors: Mapping[str, float]) -> dict:
    """The same error set with the out-of-plane errors (d, alpha, beta) of the loop links
    removed: what the paper's planar closure describes exactly."""
    loop = set(loop_links(robot))
    out = {}
    for name, v in errors.items():
        kind, _, link = name.rpartition("_")
        if link in loop and kind in OUT_OF_PLANE:
            continue
        out[name] = v
    return out

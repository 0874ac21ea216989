"""Random joint configurations within limits and away from the parallelogram singularity.

The one place that knows the loop angle (`gamma_of`) and the joint and loop limits
(`within_limits`): every other module asks here.
"""

from __future__ import annotations

import numpy as np

from calib.description import Robot
from calib.errors import CalibError


def chain_angle(robot: Robot, link: str, q: np.ndarray) -> np.ndarray:
    """The joint angle (N,) [rad] of actuated link `link` at controller joints q (N, n): its
    theta plus the joint map's sign, offset and couplings."""
    lk = robot.link(link)
    if lk.variable is None:
        raise CalibError(f"{robot.path}: link {link!r} is not actuated")
    coeffs, offset = robot.drive(lk.variable)
    return q @ np.asarray(coeffs) + offset + lk.theta


def gamma_of(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The loop angle (N,) [rad]: the upper arm's chain angle minus the crank's (theta offsets
    and joint map included)."""
    p = robot.loop
    q = np.atleast_2d(q)
    return chain_angle(robot, p.upper_arm, q) - chain_angle(robot, p.crank, q)


def within_limits(robot: Robot, q: np.ndarray, *, loop: bool = True) -> np.ndarray:
    """(N,) bool: each configuration within the joint limits and, for a robot with a loop and
    `loop`, with the loop angle strictly inside the gamma limits."""
    q = np.atleast_2d(q)
    ok = np.all((q >= robot.lower) & (q <= robot.upper), axis=1)
    if loop and robot.has_loop:
        g = gamma_of(robot, q)
        ok &= (g > robot.gamma_limits[0]) & (g < robot.gamma_limits[1])
    return ok


def random_configurations(
    robot: Robot, n: int, rng: np.random.Generator, max_tries: int = 100
) -> np.ndarray:
    """n configurations (n, n_joints) [rad], uniform within the joint limits, with the loop
    angle (if there is a loop) inside the robot's gamma limits (far from folding flat)."""
    if n < 1:
        raise CalibError(f"number of configurations must be at least 1, got {n}")
    out: list[np.ndarray] = []
    have = 0
    for _ in range(max_tries):
        q = rng.uniform(robot.lower, robot.upper, size=(max(2 * n, 16), len(robot.joints)))
        if robot.has_loop:
            g = gamma_of(robot, q)
            q = q[(g > robot.gamma_limits[0]) & (g < robot.gamma_limits[1])]
        out.append(q)
        have += q.shape[0]
        if have >= n:
            return np.concatenate(out)[:n]
    raise CalibError("could not sample configurations within the joint and loop limits")

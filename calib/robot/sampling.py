"""Random joint configurations within limits and away from the parallelogram singularity.

The one place that knows the loop angle (`gamma_of`) and the joint and loop limits
(`within_limits`): every other module asks here.
"""

from __future__ import annotations

import numpy as np

from calib.errors import CalibError
from calib.robot.description import Robot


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


def crank_for_gamma(robot: Robot, q: np.ndarray, gamma: np.ndarray | float) -> int:
    """Set, in place, the crank's joint of each configuration q (N, n) so that the loop angle
    is `gamma` (N,) [rad]; returns the crank's column. The crank's joint map must give its
    own joint a sign of 1 (couplings to other joints allowed)."""
    p = robot.loop
    crank = robot.link(p.crank)
    assert crank.variable is not None
    ic = robot.joint_index(crank.variable)
    coeffs, offset = robot.drive(crank.variable)
    if coeffs[ic] != 1.0:
        raise CalibError(f"{robot.path}: [joint_map] {crank.variable}: the crank needs sign 1")
    # gamma = upper - (q_c + rest_c + offset_c + theta_c): solve for q_c
    rest = q @ np.asarray(coeffs) - q[:, ic]
    q[:, ic] = chain_angle(robot, p.upper_arm, q) - gamma - rest - offset - crank.theta
    return ic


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

"""Random joint configurations within limits and away from the parallelogram singularity."""

from __future__ import annotations

import numpy as np

from calib.description import Robot
from calib.errors import CalibError


def gamma_of(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The loop angle q_upper - q_crank (plus nominal offsets) [rad], (N,)."""
    p = robot.parallelogram
    up, cr = robot.link(p.upper_arm), robot.link(p.crank)
    assert up.variable is not None and cr.variable is not None
    return (
        q[:, robot.joint_index(up.variable)]
        + up.theta
        - q[:, robot.joint_index(cr.variable)]
        - cr.theta
    )


def random_configurations(
    robot: Robot, n: int, rng: np.random.Generator, max_tries: int = 100
) -> np.ndarray:
    """n configurations (n, 6) [rad], uniform within the joint limits, with the loop angle
    inside the robot's gamma limits (far from folding flat)."""
    if n < 1:
        raise CalibError(f"number of configurations must be at least 1, got {n}")
    out: list[np.ndarray] = []
    have = 0
    for _ in range(max_tries):
        q = rng.uniform(robot.lower, robot.upper, size=(max(2 * n, 16), len(robot.joints)))
        g = gamma_of(robot, q)
        q = q[(g > robot.gamma_limits[0]) & (g < robot.gamma_limits[1])]
        out.append(q)
        have += q.shape[0]
        if have >= n:
            return np.concatenate(out)[:n]
    raise CalibError("could not sample configurations within the joint and loop limits")

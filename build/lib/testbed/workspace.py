"""Random calibration configurations: within the joint limits, away from the parallelogram
singularity and the wrist singularity, with the probe above the floor and facing the tracker."""

from __future__ import annotations

import math

import numpy as np

from calib.description import Robot
from calib.kinematics import evaluate, parallelogram_structure
from testbed.parameters import TestbedError


def sample_configurations(
    robot: Robot,
    n: int,
    rng: np.random.Generator,
    tracker_position: np.ndarray | None = None,
    tool_T: np.ndarray | None = None,
    *,
    facing_deg: float = 60.0,
    limit_margin_deg: float = 2.0,
    gamma_margin_deg: float = 5.0,
    wrist_margin_deg: float = 10.0,
    min_height: float = 0.3,
    max_tries: int = 200,
) -> np.ndarray:
    """n configurations (n, 6) [rad], uniform in the joint limits shrunk by limit_margin_deg,
    with the loop angle inside robot.gamma_limits shrunk by gamma_margin_deg, |q5| at least
    wrist_margin_deg from the wrist singularity, the probe (nominal kinematics, probe z axis =
    its facing direction) at least min_height above the base plane and, if tracker_position
    is given, within facing_deg of the line of sight to the tracker."""
    if n < 1:
        raise TestbedError(f"number of poses must be at least 1, got {n}")
    structure = parallelogram_structure(robot, base=False, tool=True)
    lo = robot.lower + math.radians(limit_margin_deg)
    hi = robot.upper - math.radians(limit_margin_deg)
    p = robot.parallelogram
    iu = robot.joint_index(robot.link(p.upper_arm).variable or "")
    ic = robot.joint_index(robot.link(p.crank).variable or "")
    i5 = robot.joint_index("q5") if "q5" in robot.joints else None
    glo = robot.gamma_limits[0] + math.radians(gamma_margin_deg)
    ghi = robot.gamma_limits[1] - math.radians(gamma_margin_deg)
    out: list[np.ndarray] = []
    got = 0
    for _ in range(max_tries):
        q = rng.uniform(lo, hi, (max(4 * n, 256), len(robot.joints)))
        # The crank from the loop angle, so that gamma is uniform in its allowed range.
        q[:, ic] = q[:, iu] - rng.uniform(glo, ghi, q.shape[0])
        ok = (q[:, ic] >= lo[ic]) & (q[:, ic] <= hi[ic])
        if i5 is not None:
            ok &= np.abs(q[:, i5]) > math.radians(wrist_margin_deg)
        q = q[ok]
        if q.shape[0] == 0:
            continue
        T = evaluate(structure, q, tool_T=tool_T).poses
        ok = T[:, 2, 3] > min_height
        if tracker_position is not None:
            los = np.asarray(tracker_position)[None, :] - T[:, :3, 3]
            los /= np.linalg.norm(los, axis=1, keepdims=True)
            ok &= np.einsum("ni,ni->n", T[:, :3, 2], los) > math.cos(math.radians(facing_deg))
        out.append(q[ok])
        got += int(ok.sum())
        if got >= n:
            return np.concatenate(out)[:n]
    raise TestbedError(
        f"could not sample {n} configurations facing the tracker ({got} found); "
        "move the tracker or relax facing_deg"
    )

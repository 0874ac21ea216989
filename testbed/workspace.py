"""Random calibration configurations: within the joint limits, away from the parallelogram
singularity and the wrist singularity, with the probe above the floor and facing the tracker."""

from __future__ import annotations

import math

import numpy as np

from calib.robot.description import Robot
from calib.robot.double_loop import DoubleLoopStructure, double_loop_structure
from calib.robot.kinematics import evaluate
from calib.robot.sampling import chain_angle, crank_for_gamma
from calib.robot.structure import Structure, parallelogram_structure, serial_structure
from testbed.parameters import TestbedError


def nominal_structure(robot: Robot) -> Structure | DoubleLoopStructure:
    """The robot's exact nominal model: every loop closed (`[[loops]]` too), else its chain."""
    if robot.extra_loops:
        return double_loop_structure(robot, base=False, tool=True)
    if robot.parallelogram is not None:
        return parallelogram_structure(robot, base=False, tool=True)
    return serial_structure(robot, base=False, tool=True)


def nominal_poses(
    structure: Structure | DoubleLoopStructure, q: np.ndarray, tool_T: np.ndarray | None
) -> np.ndarray:
    """Probe poses (N, 4, 4) [m] of a `nominal_structure` at joints q (N, n) [rad]."""
    if isinstance(structure, DoubleLoopStructure):
        return structure.evaluate_own(q, tool_T=tool_T).poses
    return evaluate(structure, q, tool_T=tool_T).poses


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
    """n configurations (n, n_joints) [rad], uniform in the joint limits shrunk by
    limit_margin_deg, with the loop angle (if there is a loop) inside robot.gamma_limits shrunk
    by gamma_margin_deg, the wrist's bending joint (the last actuated link but one, the H4's
    and a 6-axis arm's joint 5) at least wrist_margin_deg from the singularity where axes 4
    and 6 line up, the probe (nominal kinematics, probe z axis = its facing direction) at
    least min_height above the base plane and, if tracker_position is given, within facing_deg
    of the line of sight to the tracker."""
    if n < 1:
        raise TestbedError(f"number of poses must be at least 1, got {n}")
    p = robot.parallelogram
    structure = nominal_structure(robot)
    lo = robot.lower + math.radians(limit_margin_deg)
    hi = robot.upper - math.radians(limit_margin_deg)
    actuated = [name for name in robot.chain if robot.link(name).joint == "actuated"]
    wrist = actuated[-2] if len(actuated) >= 5 else None
    out: list[np.ndarray] = []
    got = 0
    for _ in range(max_tries):
        q = rng.uniform(lo, hi, (max(4 * n, 256), len(robot.joints)))
        ok = np.ones(q.shape[0], dtype=bool)
        if p is not None:
            # The crank from the loop angle, so that gamma is uniform in its allowed range.
            glo = robot.gamma_limits[0] + math.radians(gamma_margin_deg)
            ghi = robot.gamma_limits[1] - math.radians(gamma_margin_deg)
            ic = crank_for_gamma(robot, q, rng.uniform(glo, ghi, q.shape[0]))
            ok &= (q[:, ic] >= lo[ic]) & (q[:, ic] <= hi[ic])
        if wrist is not None:
            ok &= np.abs(np.sin(chain_angle(robot, wrist, q))) > math.sin(
                math.radians(wrist_margin_deg)
            )
        q = q[ok]
        if q.shape[0] == 0:
            continue
        T = nominal_poses(structure, q, tool_T)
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

"""The statics of the true robot with its unmodelled effects (`testbed.effects`).

`solve_equilibrium` is the statics with the effects: the joint offsets (transmission,
backlash) shift the commanded hinge values (the springs' references too), and thermal growth
builds the robot at each pose's lengths. With no effect on, it is exactly
`EquilibriumSolver(true).solve(q)`. Apart from `testbed.effects` because it solves with the
model and the equilibrium solver, which both import the effects' description.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from testbed.effects import (
    approach_directions,
    backlash_offsets,
    campaign_times,
    thermal_errors,
    transmission_offsets,
)

if TYPE_CHECKING:
    from testbed.equilibrium import Equilibrium
    from testbed.model import TrueRobot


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
    from testbed.model import layout
    from testbed.model_build import build_true_robot

    if true.twin is not None:  # a robot with [[loops]] (testbed.double_loop_sim)
        from testbed.double_loop_sim import double_loop_equilibrium

        return double_loop_equilibrium(true, check_configurations(true, q))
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

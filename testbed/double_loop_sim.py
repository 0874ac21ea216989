"""The generic testbed's true robot and statics for a robot with `[[loops]]` (a palletizer).

`h4 simulate` (testbed.simulate) builds every true robot with `testbed.model_build.
build_true_robot` and solves its statics with `testbed.effects_statics.solve_equilibrium`; for a
robot whose description has `[[loops]]` both come here: the true robot is the double-loop twin
(`testbed.double_loop_model`: every loop closed by a connect equality), wrapped in the same
`TrueRobot`, and its statics are the twin's (`static_poses` with gravity, `closed_poses`
without), returned as the same `Equilibrium`. Everything after that (the tracker, several
SMRs and 6-DoF probes, the files) is the open chains' code.

What the twin cannot carry is refused in one line: errors out of a loop's plane on a loop's
link (its hinged loops would be over-constrained; the presets leave them out,
`testbed.parameters.error_preset`), and the unmodelled effects (`--preset field`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from calib.robot.description import Robot
from testbed.double_loop_model import build_double_loop_twin, closed_poses, static_poses
from testbed.equilibrium import Equilibrium
from testbed.model import Physics, TrueRobot
from testbed.parameters import OUT_OF_PLANE, TestbedError, loop_links


def check_in_plane(robot: Robot, errors: Mapping[str, float], where: str = "error set") -> None:
    """TestbedError naming the first error the twin's hinged loops cannot carry: a d, alpha or
    beta of a loop's link (a loop is planar: its hinges stay parallel)."""
    loop = set(loop_links(robot))
    for name, v in errors.items():
        kind, _, link = name.rpartition("_")
        if link in loop and kind in OUT_OF_PLANE and v != 0.0:
            raise TestbedError(
                f"{where}: {name}: the {robot.name} twin's loops are planar hinges, so a loop "
                f"link ({link}) carries in-plane errors only (theta, a)"
            )


def build_double_loop_true_robot(
    robot: Robot, errors: dict[str, float], physics: Physics, tool_T: np.ndarray
) -> TrueRobot:
    """The twin of `robot` plus `errors` as a TrueRobot (`twin` holds the DoubleLoopTwin)."""
    if physics.effects.any():
        raise TestbedError(
            f"robot {robot.name} has [[loops]]: its twin has no unmodelled effects yet (use "
            "--preset realistic or paper)"
        )
    check_in_plane(robot, errors)
    twin = build_double_loop_twin(
        robot, errors, gravity=physics.gravity, tool_T=tool_T, payload_kg=physics.payload_kg
    )
    ids = {name: twin.model.site(name).id for name in ("probe_site", "flange_site")}
    return TrueRobot(robot, dict(errors), physics, twin.spec, twin.model, tool_T, ids, twin=twin)


def double_loop_equilibrium(true: TrueRobot, q: np.ndarray) -> Equilibrium:
    """The statics of a double-loop true robot at commanded joints q (N, n) [rad]: with gravity
    the twin's static equilibrium (springs at the parallelogram's joints, loops rigid in the
    plane), without it the loops closed by MuJoCo's kinematics. `deflection`: the springs'
    (zero without gravity); `passive`: the loops' couplers' and levers' hinges; no slide."""
    twin = true.twin
    assert twin is not None
    q = np.atleast_2d(np.asarray(q, float))
    n = q.shape[0]
    info: dict[str, np.ndarray] = {}
    if true.physics.gravity:
        probe, deflection = static_poses(twin, q, info=info)
        closure, force = info["closure"], info["force"]
    else:
        probe, closure = closed_poses(twin, q, info=info)
        deflection, force = np.zeros((n, len(twin.springs))), np.zeros(n)
    m = twin.model
    passive = [int(m.jnt_qposadr[m.joint(j).id]) for j in twin.passive]
    flange = probe @ np.linalg.inv(true.tool_T)
    return Equilibrium(
        q=q,
        qpos=info["qpos"],
        probe_T=probe,
        flange_T=flange,
        deflection=deflection,
        passive=info["qpos"][:, passive],
        slide=np.zeros(n),
        gravity_torque=np.zeros((n, 0)),
        multiplier=np.zeros((n, 0)),
        closure_violation=closure,
        force_residual=force,
        iterations=int(info["iterations"].max(initial=0)),
    )

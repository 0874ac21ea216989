"""One campaign and one true robot to command, for any robot: the experiments' twin.

`twin_campaign` gives an experiment what it needs of the testbed whatever the robot's loops:
the seeded true robot (the `realistic` preset's errors, gravity on), a tracker, the measured
and noise-free probe poses of N configurations, and `reach(q)`, where the true robot's probe
goes (tracker frame) when commanded with joints q, with the MuJoCo joint values for drawing.

- A robot described by its chain and at most the parallelogram: `testbed.simulate.simulate`
  and the static equilibrium of its twin (`testbed.equilibrium.EquilibriumSolver`), as the
  experiments always did.
- A robot with `[[loops]]` (a palletizer): its own twin (`testbed.double_loop_model`: every
  loop closed by a connect equality, springs where the arm's weight is carried), the seeded
  errors of `testbed.parameters.double_loop_errors`, the statics solved exactly
  (`static_poses`), configurations facing the tracker (`testbed.workspace`).

Which one is read from the description (its `[[loops]]`), never from a robot's name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from calib.fit.evaluation import pose_error_stats
from calib.robot.description import Robot
from testbed.double_loop_model import DoubleLoopSolver
from testbed.model import Physics
from testbed.tracker import Tracker, place_tracker
from testbed.workspace import sample_configurations

Reach = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class TwinCampaign:
    """q (N, n) [rad]; measured and true probe poses (N, 4, 4) in the tracker frame; the
    tracker; the true robot's errors, probe offset and MuJoCo model; `reach`; `physics` (the
    `Physics` of a chain-and-parallelogram twin, None for a `[[loops]]` twin, whose masses
    and springs are its own: `testbed.double_loop_model`); `qpos` (N, nq) of the campaign."""

    robot: Robot
    q: np.ndarray
    measured: np.ndarray
    true: np.ndarray
    tracker: Tracker
    errors: dict[str, float]
    tool_T: np.ndarray
    model: mujoco.MjModel
    reach: Reach
    physics: Physics | None
    qpos: np.ndarray
    source: Any = None  # the Simulation or the double-loop twin

    @property
    def base_T(self) -> np.ndarray:
        return self.tracker.base_T


def twin_campaign(
    robot: Robot,
    n: int,
    seed: int,
    *,
    noise_mm: float,
    noise_deg: float,
    physics: Physics | None = None,
) -> TwinCampaign:
    """The seeded campaign of `n` configurations of `robot` (see the module's docstring)."""
    if robot.extra_loops:
        return _double_loop_campaign(robot, n, seed, noise_mm, noise_deg)
    from testbed.equilibrium import EquilibriumSolver
    from testbed.simulate import simulate

    sim = simulate(
        robot=robot, n_poses=n, seed=seed, preset="realistic", physics=physics,
        noise_mm=noise_mm, noise_deg=noise_deg, validation_fraction=0.0,
    )  # fmt: skip
    solver = EquilibriumSolver(sim.true)

    def reach(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eq = solver.solve(q)
        return sim.tracker.base_T @ eq.probe_T, eq.qpos

    return TwinCampaign(
        robot, sim.q, sim.measurement.poses, sim.measurement.true, sim.tracker,
        dict(sim.true.errors), sim.true.tool_T, sim.true.model, reach, sim.true.physics,
        sim.equilibrium.qpos, sim,
    )  # fmt: skip


def _double_loop_campaign(
    robot: Robot, n: int, seed: int, noise_mm: float, noise_deg: float
) -> TwinCampaign:
    """A `[[loops]]` robot's campaign: the streams of `palletizer.pallet_campaign` and of the
    environment (errors, tracker, configurations, noise), n configurations."""
    from testbed.double_loop_model import build_double_loop_twin, static_poses
    from testbed.parameters import double_loop_errors

    rng_err, rng_tracker, rng_q, rng_noise = np.random.default_rng(seed).spawn(4)
    errors = double_loop_errors(robot, rng_err)
    twin = build_double_loop_twin(robot, errors, gravity=True)
    tracker = place_tracker(rng_tracker, noise_mm=noise_mm, noise_deg=noise_deg)
    # facing the tracker, as `simulate` samples every other robot's
    q = sample_configurations(robot, n, rng_q, tracker.position, twin.tool_T)

    solver = DoubleLoopSolver(twin)

    def reach(qq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = solver.solve(qq)
        return tracker.base_T @ r.probe_T, r.qpos

    out: list[np.ndarray] = []
    probe, _ = static_poses(twin, q, qpos_out=out)
    m = tracker.measure(probe, rng_noise)  # as pallet_campaign's
    qpos = out[0]
    return TwinCampaign(
        robot, q, m.poses, m.true, tracker, errors, twin.tool_T, twin.model, reach, None, qpos,
        twin,
    )  # fmt: skip


@dataclass(frozen=True)
class StudiedCampaign:
    """table4's campaign of a robot and every model fitted on it: joints q (N, n), the
    calibration and validation rows (N,) bool, the tracker's base_T, the true robot's MuJoCo
    model and a `solve(q)` of where it goes, the fits (`campaign.ModelResult` by name,
    "nominal" first) and the true robot itself."""

    q: np.ndarray
    cal: np.ndarray
    val: np.ndarray
    base_T: np.ndarray
    model: mujoco.MjModel
    solver: Any
    results: dict[str, Any]
    true: Any = None  # the true robot: testbed.model.TrueRobot or a DoubleLoopTwin


def studied_campaign(seed: int, robot: Robot) -> StudiedCampaign:
    """The campaign and fits of `h4 run table4 --robot NAME` (without the noise floors where
    table4's own study computes them apart): `testbed.experiments.campaign` for a robot with
    at most the parallelogram, `testbed.experiments.palletizer` for one with `[[loops]]`."""
    from testbed.experiments import campaign

    if not robot.extra_loops:
        from testbed.equilibrium import EquilibriumSolver

        camp = campaign.campaign(seed, robot=robot)
        res = campaign.study(camp, floors=False, robot=robot)
        return StudiedCampaign(
            camp.q, camp.cal, camp.val, camp.sim.tracker.base_T, camp.sim.true.model,
            EquilibriumSolver(camp.sim.true), res, camp.sim.true,
        )  # fmt: skip
    from testbed.experiments import palletizer

    pc = palletizer.pallet_campaign(robot, seed)
    results = {}
    mc, mv, tv = pc.measured[pc.cal], pc.measured[pc.val], pc.true[pc.val]
    for name in ("nominal", *palletizer.MODELS):
        cal = palletizer.fit(name, pc, robot)
        pred = cal.predict(pc.q[pc.val])
        results[name] = campaign.ModelResult(
            name, cal,
            pose_error_stats(cal.predict(pc.q[pc.cal]), mc[:, :3, 3], mc[:, :3, :3]),
            pose_error_stats(pred, mv[:, :3, 3], mv[:, :3, :3]),
            pose_error_stats(pred, tv[:, :3, 3], tv[:, :3, :3]),
            None,
        )  # fmt: skip
    assert pc.base_T is not None
    return StudiedCampaign(
        pc.q, pc.cal, pc.val, pc.base_T, pc.twin.model, DoubleLoopSolver(pc.twin), results,
        pc.twin,
    )  # fmt: skip


def fit_tool_T(robot: Robot, tool_T: np.ndarray) -> np.ndarray | None:
    """The probe offset a fit of `robot` is given: the adapter's drawing (`tool_T`) where the
    description's `[[loops]]` keep the flange level (its height then merges with the base's,
    and the registration alone puts the probe at the flange: docs/palletizers.md); None (the
    registration's) for every other robot, as the experiments always fitted them."""
    return np.asarray(tool_T, float) if robot.extra_loops else None

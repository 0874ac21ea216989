"""The paper's kinematic simulation (Sec. 3): Table III and Fig. 5.

Truth = nominal + Table III's input errors, passive angles from the exact four-bar, no noise, no
base or tool frames (Table I's flange, alpha_6 = 0): 28 parameters. The configurations are
random within the joint limits (the paper does not list its own).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from calib.fit.calibration import Calibration
from calib.fit.evaluation import pose_error_stats, public_stats
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.description import load_robot
from calib.robot.kinematics import evaluate
from calib.robot.sampling import random_configurations
from testbed import paper
from testbed.equilibrium import solve_equilibrium
from testbed.experiments.runner import RunContext, paper_robot_only, register
from testbed.model import physics_for
from testbed.model_build import build_true_robot
from testbed.recording import (
    frame_scene,
    legend_markdown,
    log_bars,
    log_convergence,
    log_legend_points,
    log_markdown,
    log_mujoco_robot,
    log_points,
    robot_colors,
)

N_POSES = 90


def table3_fit(seed: int, n_poses: int = N_POSES) -> tuple[Calibration, dict[str, Any]]:
    """Fit the parallelogram model (no base, no tool) to the Table III simulation."""
    robot = load_robot()
    rng = np.random.default_rng(seed)
    q = random_configurations(robot, n_poses, rng)
    model = make_model("parallelogram", robot, base=False, tool=False)
    truth = {k: v * 1e-3 for k, v in paper.TABLE3_INPUT.items()}
    ev = evaluate(model.structure, q, truth)
    cal = identify(model, q, ev.poses[:, :3, 3], ev.poses[:, :3, :3])
    nominal = evaluate(model.structure, q)
    info = {
        "q": q,
        "truth_poses": ev.poses,
        "frames": ev.frames,
        "nominal_error": public_stats(
            pose_error_stats(nominal.poses, ev.poses[:, :3, 3], ev.poses[:, :3, :3])
        ),
        "residual": public_stats(
            pose_error_stats(cal.predict(q), ev.poses[:, :3, 3], ev.poses[:, :3, :3])
        ),
    }
    return cal, info


PROBE_COLOR = (255, 255, 255)


def _record_robot(ctx: RunContext, q: np.ndarray, poses: np.ndarray) -> str:
    """The Table III truth drawn from the testbed's MJCF geometry (the same robot built with
    Table III's input errors, gravity off, with the testbed's probe bracket on the flange,
    which the paper's simulation does not have: its frames end at the flange) at each configuration
    on the `pose` timeline (pose 0 also on `iteration`), and the flange positions of every
    configuration; returns the colour legend (markdown)."""
    robot = load_robot()
    truth = {k: v * 1e-3 for k, v in paper.TABLE3_INPUT.items()}
    true = build_true_robot(robot, truth, physics_for(robot, gravity=False))
    eq = solve_equilibrium(true, q)
    log_mujoco_robot(ctx.rec, "robot/true/geometry", true.model, eq.qpos, also_on=("iteration",))
    log_points(ctx.rec, "robot/flange_positions", poses[:, :3, 3], PROBE_COLOR, 0.012)
    eye = frame_scene(poses[:, :3, 3], np.array([1.0, -1.0, 0.0]))
    log_legend_points(
        ctx.rec,
        "robot/legend",
        eye["legend_at"],
        [("flange position of every configuration", PROBE_COLOR)],
        step=float(eye["step"]),
    )
    entries = [("flange position of every configuration", PROBE_COLOR, "`robot/flange_positions`")]
    entries += [
        ("the robot (the testbed's MJCF geometry in its colours) at the current pose", c,
         "`robot/true/geometry`")
        for c in robot_colors(true.model)
    ]  # fmt: skip
    return legend_markdown("What each colour is (robot tab)", entries) + (
        "\n\nThe robot follows the `pose` timeline (one configuration per step); on the "
        "`iteration` timeline it stays at pose 0."
    )


def _table3_rows(cal: Calibration) -> list[dict[str, Any]]:
    rows = []
    for name, value in cal.parameters.items():
        rows.append(
            {
                "parameter": name,
                "input": paper.TABLE3_INPUT.get(name, 0.0),
                "identified": value * 1e3,
                "paper": paper.TABLE3_IDENTIFIED[name],
                "difference": value * 1e3 - paper.TABLE3_IDENTIFIED[name],
                "std": math.sqrt(cal.cov[i, i]) * 1e3
                if (i := cal.model.parameters.index(name)) >= 0
                else 0.0,
                "stands_for": paper.TABLE3_NOTES.get(name, ""),
            }
        )
    return rows


@register(
    "table3",
    "Table III: identified loop and chain errors in the paper's simulation",
    paper_only=True,
)
def table3(ctx: RunContext) -> None:
    paper_robot_only(ctx)
    ctx.progress(f"fitting the parallelogram model to {N_POSES} simulated poses")
    cal, info = table3_fit(ctx.seed)
    rows = _table3_rows(cal)
    ctx.results = {
        "model": cal.model.name,
        "parameters": len(cal.model.parameters),
        "poses": N_POSES,
        "iterations": cal.iterations,
        "converged": cal.converged,
        "paper_iterations": paper.TABLE3_ITERATIONS,
        "nominal_error": info["nominal_error"],
        "residual": info["residual"],
        "paper_residual_mm": paper.TABLE3_RESIDUAL_MM,
        "table": rows,
        "units": "table values in 1e-3 m and 1e-3 rad",
    }
    res = info["residual"]["position_mm"]
    lines = [
        "# Table III: the paper's kinematic simulation",
        "",
        f"Seed {ctx.seed}; {N_POSES} random configurations; truth = nominal + Table III's input "
        "errors with the exact four-bar; no noise; 28 parameters (no base or tool).",
        "",
        f"- nominal error: mean {info['nominal_error']['position_mm']['mean']:.3f} mm "
        "(the paper: about 11 mm)",
        f"- converged: {cal.converged} after {cal.iterations} iterations "
        f"(the paper: {paper.TABLE3_ITERATIONS} in Table III, 5 in Fig. 5)",
        f"- mean position residual: {res['mean']:.2e} mm "
        f"(the paper: {paper.TABLE3_RESIDUAL_MM} mm)",
        "",
        "| parameter | input | identified | paper | identified − paper | stands for |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['parameter']} | {r['input']:g} | {r['identified']:.4f} | {r['paper']:.4f} | "
            f"{r['difference']:+.4f} | {r['stands_for']} |"
        )
    lines += [
        "",
        "Units: 1e-3 m and 1e-3 rad. d_3 comes out about 0.25 below the printed value: the "
        "alpha_4p · a_3 offset lands in d_3 (see paper-notes).",
    ]
    ctx.summary = lines
    names = [r["parameter"] for r in rows]
    log_bars(ctx.rec, "parameters/identified_minus_paper_1e-3", names,
             np.array([r["difference"] for r in rows]))  # fmt: skip
    log_bars(ctx.rec, "parameters/identified_1e-3", names,
             np.array([r["identified"] for r in rows]))  # fmt: skip
    log_convergence(ctx.rec, "convergence/parallelogram", cal.history)
    log_markdown(ctx.rec, "legend/colours", _record_robot(ctx, info["q"], info["truth_poses"]))
    log_markdown(ctx.rec, "summary", "\n".join(lines))
    ctx.rec.send_blueprint(
        rrb.Blueprint(
            rrb.Horizontal(
                rrb.Tabs(
                    rrb.Vertical(
                        rrb.BarChartView(
                            origin="parameters/identified_minus_paper_1e-3",
                            name="identified - paper [1e-3 m, 1e-3 rad]",
                        ),
                        rrb.TextDocumentView(
                            origin="parameters/identified_minus_paper_1e-3_legend",
                            name="bars",
                        ),
                        name="parameters",
                    ),
                    rrb.TimeSeriesView(origin="convergence", name="convergence (iteration)"),
                    rrb.Spatial3DView(
                        origin="robot", name="robot (timeline: pose; pose 0 on iteration)"
                    ),
                ),
                rrb.Tabs(
                    rrb.TextDocumentView(origin="summary", name="summary"),
                    rrb.TextDocumentView(origin="legend/colours", name="colours"),
                ),
                column_shares=[1, 1],
            ),
            rrb.TimePanel(timeline="iteration"),
            collapse_panels=True,
        )
    )


@register("fig5", "Fig. 5: convergence of Gauss-Newton on the paper's simulation", paper_only=True)
def fig5(ctx: RunContext) -> None:
    paper_robot_only(ctx)
    ctx.progress("fitting and recording the convergence history")
    cal, _ = table3_fit(ctx.seed)
    hist = [
        {
            "iteration": h.iteration,
            "mean_position_mm": h.mean_position * 1e3,
            "rms_position_mm": h.rms_position * 1e3,
            "cost": h.cost,
            "damping": h.damping,
        }
        for h in cal.history
    ]
    ctx.results = {
        "model": cal.model.name,
        "iterations": cal.iterations,
        "converged": cal.converged,
        "history": hist,
        "paper_iterations": paper.FIG5_ITERATIONS,
    }
    lines = [
        "# Fig. 5: convergence on the paper's simulation",
        "",
        f"Seed {ctx.seed}. Gauss-Newton with the exact closure and the analytic Jacobian "
        f"converged after {cal.iterations} iterations (the paper: 5 for the proposed model, "
        "over 400 for Marie et al.'s).",
        "",
        "| iteration | mean position error [mm] | cost |",
        "|---:|---:|---:|",
    ]
    lines += [f"| {h['iteration']} | {h['mean_position_mm']:.3e} | {h['cost']:.3e} |" for h in hist]
    ctx.summary = lines
    log_convergence(ctx.rec, "convergence/parallelogram", cal.history)
    log_markdown(ctx.rec, "summary", "\n".join(lines))
    ctx.rec.send_blueprint(
        rrb.Blueprint(
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="convergence", name="Gauss-Newton per iteration"),
                rrb.TextDocumentView(origin="summary", name="summary"),
            ),
            rrb.TimePanel(timeline="iteration"),
            collapse_panels=True,
        )
    )

"""The recording of `h4 run table4` (recording.rrd): the scene (tracker, line of sight, the
measured, true and predicted probes with their error arrows), the error distributions, the
convergence, the legends and the blueprint. Split from testbed.experiments.table4 (issue 27,
phase 2), whose summary and results stay there.
The models' display names (`_label`, `_short`) are here too, for the summary as well.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from calib.fit import models as calib_models
from calib.robot.description import Robot
from calib.robot.transforms import invert_transforms
from testbed.experiments.campaign import (
    Campaign,
    ModelResult,
)
from testbed.experiments.runner import RunContext
from testbed.recording import (
    UNIT_GROUPS,
    common_magnification,
    convergence_series,
    entity_name,
    error_bins,
    frame_scene,
    legend_markdown,
    log_error_histogram,
    log_error_vectors,
    log_grouped_bars,
    log_legend_points,
    log_markdown,
    log_mujoco_robot,
    log_parameter_bars,
    log_per_pose,
    log_points,
    log_scale_bar,
    model_color,
    visual_geoms,
)


def _label(name: str) -> str:
    number = {n: i + 1 for i, n in enumerate(calib_models.MODELS)}
    return f"{number[name]} {name}" if name in number else name


def _short(name: str) -> str:
    """`parallelogram+compliance` -> `4 parallelogram+C` (tab titles)."""
    return _label(name).replace("compliance", "C").replace("gravity", "G")


def _record_table4(
    ctx: RunContext,
    camp: Campaign,
    res: dict[str, ModelResult],
    refs: dict[str, dict[str, float]],
    summary: str,
    robot: Robot | None = None,
) -> None:
    """The recording (entity paths in testbed.recording's docstring). Only Fig. 8, the robot
    and the tracker's line of sight are on a timeline (`pose`); everything else is static,
    so nothing blanks whatever the viewer's timeline."""
    rec = ctx.rec
    n_cal = int(camp.cal.sum())
    base_from_tracker = invert_transforms(camp.sim.tracker.base_T)
    log_mujoco_robot(rec, "robot/geometry", camp.sim.true.model, camp.sim.equilibrium.qpos)
    tracker = camp.sim.tracker.position
    measured = (base_from_tracker @ camp.measured)[:, :3, 3]
    true = (base_from_tracker @ camp.true)[:, :3, 3]
    log_points(rec, "tracker", tracker[None, :], TRACKER_COLOR, 0.1, ["laser tracker"])
    _log_line_of_sight(rec, "tracker/line_of_sight", tracker, measured)
    log_points(rec, "probe/measured", measured, MEASURED_COLOR, 0.012)
    log_points(rec, "probe/true", true, TRUE_COLOR, 0.006)
    preds = {
        n: (base_from_tracker @ r.calibration.predict(camp.q))[:, :3, 3] for n, r in res.items()
    }
    scale = common_magnification({n: p - true for n, p in preds.items()}, target=ARROW_TARGET)
    eye = frame_scene(np.vstack([true, tracker[None, :]]), tracker)
    corner = eye["legend_at"]
    log_scale_bar(rec, "legend/scale_bar", corner - [0.0, 0.0, 5.5 * eye["step"]], scale)
    arrows: dict[str, str] = {}
    groups: dict[str, list[str]] = {}
    fig8_max = 0.0
    for name, r in res.items():
        color, ent = model_color(name), entity_name(name)
        log_points(rec, f"probe/predicted/{ent}", preds[name], color, 0.008)
        arrows[name] = log_error_vectors(
            rec, f"error_vectors/{ent}", true, preds[name] - true, color, scale=scale
        )
        log_legend_points(
            rec, f"legend/points/{ent}", corner, _legend_3d(name, scale), step=float(eye["step"])
        )
        err = np.linalg.norm(
            camp.measured[:, :3, 3] - r.calibration.predict(camp.q)[:, :3, 3], axis=1
        )
        log_per_pose(rec, f"pose_error_mm/{ent}", err * 1e3, _label(name), color)
        if name != "nominal":
            fig8_max = max(fig8_max, float(err.max()) * 1e3)
        if name in refs:
            # gravity mass moments (Model 5) have no simple true value: geometry and G only
            names = [n for n in r.calibration.model.parameters if n in refs[name]]
            diff = np.array([r.calibration.parameters[n] - refs[name][n] for n in names])
            groups[name] = log_parameter_bars(
                rec,
                f"parameters/{ent}/identified_minus_true",
                names,
                diff,
                f"{_label(name)}: identified − true (bars numbered as in the charts above)",
                color,
            )
    _record_distributions(rec, camp, res)
    _record_convergence(rec, res)
    model = camp.sim.true.model
    robot_rgb = sorted(
        {
            tuple(int(c) for c in np.clip(model.geom_rgba[g, :3] * 255, 0, 255))
            for g in visual_geoms(model)
        }
    )
    log_markdown(rec, "legend/colours", _legend_text(list(res), scale, robot_rgb))
    log_markdown(rec, "summary", summary)
    rec.send_blueprint(
        table4_blueprint(
            list(res),
            groups,
            arrows,
            n_cal,
            len(camp.q),
            fig8_max,
            eye=(tuple(eye["position"]), tuple(eye["target"])),
        )
    )


TRACKER_COLOR = (255, 200, 0)
ARROW_TARGET = 0.3  # [m]: the mean arrow of the least accurate calibrated model
MEASURED_COLOR = (255, 255, 255)
TRUE_COLOR = (255, 80, 200)


def _log_line_of_sight(rec, path: str, tracker: np.ndarray, probes: np.ndarray) -> None:
    """The tracker's beam to the probe of each pose, on the `pose` timeline."""
    for i, p in enumerate(probes):
        rec.set_time("pose", sequence=i)
        rec.log(path, rr.LineStrips3D([[tracker, p]], radii=0.004, colors=[TRACKER_COLOR]))
    rec.reset_time()


def _legend_3d(name: str, scale: int) -> list[tuple[str, tuple[int, int, int]]]:
    return [
        ("laser tracker (its beam: the current pose)", TRACKER_COLOR),
        ("probe as measured", MEASURED_COLOR),
        ("probe, true (no noise)", TRUE_COLOR),
        (f"{_label(name)}: predicted probe; arrows true -> predicted x{scale}", model_color(name)),
    ]


def _legend_text(models: list[str], scale: int, robot_rgb: list[tuple[int, ...]]) -> str:
    entries: list[tuple[str, Sequence[int], str]] = [
        ("laser tracker and its beam to the current pose", TRACKER_COLOR, "`tracker`"),
        ("probe positions as the tracker measured them", MEASURED_COLOR, "`probe/measured`"),
        ("probe positions without noise (only the testbed knows)", TRUE_COLOR, "`probe/true`"),
    ]
    entries += [
        (
            f"{_label(n)}",
            model_color(n),
            f"probes, arrows, Fig. 8, bars (`{entity_name(n)}`)",
        )
        for n in models
    ]
    entries += [
        ("the true robot (its MJCF's geom colours)", c, "`robot/geometry`") for c in robot_rgb
    ]
    return "\n".join(
        [
            legend_markdown("What each colour is", entries),
            "",
            f"**Arrows**: from the true probe position to the one the model predicts, magnified "
            f"x{scale} in every model's tab (the same scale, so a model half as wrong draws "
            f"arrows half as long): 1 mm of error is {scale * 0.1:g} cm on screen. The white "
            "arrow in the scene is that 1 mm.",
            "",
            "**Robot**: the true robot, drawn from the MuJoCo testbed's MJCF geometry in its own "
            "colours, at the pose the `pose` timeline selects (Fig. 8's cursor is the same "
            "pose; the tracker's beam goes to that pose's probe).",
            "",
            "**Error distribution**: the held-out validation poses' position error against the "
            "truth [mm], on a log10 axis (−1 = 0.1 mm, 0 = 1 mm, 1 = 10 mm); grey: before "
            "calibration (nominal), colour: after. Bar heights are fractions of the poses.",
        ]
    )


def _record_distributions(rec, camp: Campaign, res: dict[str, ModelResult]) -> None:
    """Per model, the held-out validation errors against the truth before (nominal) and
    after calibration, as histograms on a log10 [mm] axis: `error_distribution/<model>/...`."""
    tv = camp.true[camp.val][:, :3, 3]
    errs = {
        n: np.linalg.norm(r.calibration.predict(camp.q[camp.val])[:, :3, 3] - tv, axis=1) * 1e3
        for n, r in res.items()
    }
    edges = error_bins(list(errs.values()))
    before = (errs["nominal"], model_color("nominal"))
    for name in res:
        if name == "nominal":
            continue
        ent = entity_name(name)
        log_error_histogram(
            rec,
            {
                f"error_distribution/{ent}/before_nominal": before,
                f"error_distribution/{ent}/after": (errs[name], model_color(name)),
            },
            edges,
        )


def _record_convergence(rec, res: dict[str, ModelResult]) -> None:
    """Gauss-Newton per iteration, all models side by side: `convergence/<model>/log10_cost`
    and `.../log10_mean_position_mm` (static bar charts over the iteration number)."""
    per = {
        n: convergence_series(r.calibration.history)
        for n, r in res.items()
        if n != "nominal" and r.calibration.history
    }
    for series in ("log10_cost", "log10_mean_position_mm"):
        log_grouped_bars(
            rec,
            {
                f"convergence/{entity_name(n)}/{series}": (*s[series], model_color(n))
                for n, s in per.items()
            },
            spacing=1.0,
        )


def table4_blueprint(
    models: list[str],
    parameter_groups: dict[str, list[str]],
    arrows: dict[str, str],
    n_cal: int,
    n_poses: int,
    fig8_max: float,
    active_3d: str = "parallelogram+compliance",
    active_right: int = 0,
    eye: tuple[tuple[float, ...], tuple[float, ...]] = ((9.0, -6.0, 5.0), (1.0, 0.0, 1.5)),
) -> rrb.Blueprint:
    """Left: one 3D tab per model (the robot's MJCF geometry and the tracker's beam on the
    `pose` timeline, measured, true and predicted probe positions, error vectors at one scale
    for all models, a legend) over Fig. 8; right: summary, colours, error distributions,
    convergence and one parameter tab per model (bars by unit, a table naming them)."""
    position, target = eye
    views_3d = [
        rrb.Spatial3DView(
            origin="/",
            contents=[
                "robot/**",
                "tracker/**",
                "probe/measured",
                "probe/true",
                f"probe/predicted/{entity_name(n)}",
                f"{arrows[n]}",
                f"legend/points/{entity_name(n)}",
                "legend/scale_bar",
            ],
            name=f"{_short(n)}: errors {arrows[n].rsplit('/', 1)[-1]}",
            eye_controls=rrb.EyeControls3D(position=position, look_target=target, eye_up=(0, 0, 1)),
        )
        for n in models
    ]
    parameter_tabs = [
        rrb.Vertical(
            rrb.Horizontal(
                *[
                    rrb.BarChartView(
                        origin=f"parameters/{entity_name(n)}/identified_minus_true/{g}",
                        name=f"{g} [{UNIT_GROUPS[g][1]}]",
                        plot_legend=rrb.PlotLegend(visible=False),
                    )
                    for g in groups
                ]
            ),
            rrb.TextDocumentView(
                origin=f"parameters/{entity_name(n)}/identified_minus_true/table",
                name=f"{n}: identified − true, by name and unit",
            ),
            row_shares=[1, 2],
            name=f"parameters: {_short(n)}",
        )
        for n, groups in parameter_groups.items()
    ]
    calibrated = [n for n in models if n != "nominal"]
    distributions = rrb.Grid(
        *[
            rrb.BarChartView(
                origin=f"error_distribution/{entity_name(n)}",
                name=f"{_short(n)}: log10 error [mm]",
                plot_legend=rrb.PlotLegend(visible=False),
            )
            for n in calibrated
        ],
        name="error distribution",
    )
    convergence = rrb.Vertical(
        *[
            rrb.BarChartView(
                origin="convergence",
                contents=[f"$origin/{entity_name(n)}/{series}" for n in calibrated],
                name=f"{title} per Gauss-Newton iteration (0 = start), models side by side",
                plot_legend=rrb.PlotLegend(visible=False),
            )
            for series, title in (
                ("log10_mean_position_mm", "log10 mean position residual [mm]"),
                ("log10_cost", "log10 cost"),
            )
        ],
        name="Gauss-Newton",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Tabs(
                    *views_3d,
                    active_tab=models.index(active_3d) if active_3d in models else 0,
                ),
                rrb.TimeSeriesView(
                    origin="pose_error_mm",
                    contents=["$origin/**", "- $origin/nominal"],
                    name=f"Fig. 8: position error per pose [mm] against the measurements "
                    f"(calibration 0-{n_cal - 1}, validation {n_cal}-{n_poses - 1}; "
                    "nominal left out)",
                    axis_y=rrb.ScalarAxis(range=(0.0, 1.7 * fig8_max)),
                    plot_legend=rrb.PlotLegend(corner="RightTop"),
                ),
                row_shares=[3, 2],
            ),
            rrb.Tabs(
                rrb.TextDocumentView(origin="summary", name="summary"),
                rrb.TextDocumentView(origin="legend/colours", name="colours"),
                distributions,
                convergence,
                *parameter_tabs,
                active_tab=active_right,
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="pose", play_state="paused", state="collapsed"),
        collapse_panels=True,
    )

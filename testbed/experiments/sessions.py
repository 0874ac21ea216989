"""`h4 run sessions` (issue 30): how much of a calibration survives a new set-up.

For each seed, one robot of the testbed is measured twice (`testbed.simulate`, `session`): in
session 1 (the calibration's set-up) and in session 2 (the tracker placed elsewhere, the probe
mounted again by 3 mm and 0.5 deg, every length grown by another day's thermal strain, other
configurations). Every model, nominal included (the nominal robot with its frames registered,
where a fit starts), is fitted on session 1's calibration rows, then scored on

- `own`: session 1's validation rows, in the calibration's own frames;
- `later`: session 2's validation rows, base and tool registered on session 2's calibration
  rows with the robot's parameters kept (`calib.fit.registration`, `h4 evaluate --register
  base,tool`),

each against the noise-free poses (`_true`, what only the testbed knows) and the measurements
(what a user sees). The statistics are over the seeds: the mean of the per-seed means, their
smallest and largest.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun.blueprint as rrb

from calib.data.dataset import Dataset
from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.fit.evaluation import pose_error_stats
from calib.fit.fit_dataset import identify_dataset, registered_nominal_dataset
from calib.fit.identify import FitOptions
from calib.fit.models import make_model, models_for
from calib.fit.registration import register_dataset
from testbed.experiments.runner import RunContext, register, robot_option
from testbed.parameters import PRESETS
from testbed.recording import legend_markdown, log_grouped_bars, log_markdown
from testbed.simulate import SESSION_DAY_STRAIN, SESSION_MOUNT_DEG, SESSION_MOUNT_MM, simulate

SEEDS = 5
N_POSES = 90
FRAMES = ("base", "tool")
COLOURS = {"own": (90, 160, 230), "later": (230, 120, 60)}
LABELS = {"own": "in the calibration's own session", "later": "after a new set-up"}


def _datasets(sim: Any) -> tuple[Dataset, Dataset, np.ndarray]:
    """The calibration rows, the validation rows and their noise-free poses (N, 4, 4)."""
    m = sim.measurement
    val = np.array([s == "validation" for s in sim.split])

    def rows(mask: np.ndarray) -> Dataset:
        idx = np.flatnonzero(mask)
        return Dataset(
            sim.q[idx], m.poses[idx, :3, 3], m.poses[idx, :3, :3], np.ones(len(idx), bool),
            {"pose_id": [str(i) for i in idx]}, path="the testbed's session",
        )  # fmt: skip

    return rows(~val), rows(val), m.true[val]


def _means(cal: Calibration, data: Dataset, true: np.ndarray) -> dict[str, float]:
    """Mean position [mm] and orientation [deg] errors against the truth and the measurements."""
    pred = cal.predict(data.q)
    t = pose_error_stats(pred, true[:, :3, 3], true[:, :3, :3])
    m = pose_error_stats(pred, data.positions, data.rotations)
    return {
        "position_mm_true": t["position_mm"]["mean"],
        "orientation_deg_true": t["orientation_deg"]["mean"],
        "position_mm": m["position_mm"]["mean"],
    }


def one_seed(
    seed: int, robot: Any, n_poses: int, names: tuple[str, ...], preset: str = "realistic"
) -> dict[str, Any]:
    """Per model: its errors `own` and `later` (module docstring) for one seed's robot."""
    kw = dict(robot=robot, n_poses=n_poses, seed=seed, validation_fraction=0.5, preset=preset)
    cal1, val1, true1 = _datasets(simulate(**kw))
    cal2, val2, true2 = _datasets(simulate(session=2, **kw))
    out: dict[str, Any] = {}
    for name in ("nominal", *names):
        exact = "parallelogram" if robot.has_loop else "serial"  # the nominal's structure
        model = make_model(exact if name == "nominal" else name, robot)
        if name == "nominal":
            cal = registered_nominal_dataset(model, cal1, FitOptions())
        else:
            cal = identify_dataset(model, cal1)
        later = register_dataset(cal, cal2, FRAMES)
        out[name] = {
            "own": _means(cal, val1, true1),
            "later": _means(later.calibration, val2, true2),
            "registration_dof": later.dof,
        }
    return out


def _over_seeds(per_seed: list[dict[str, Any]], names: tuple[str, ...]) -> dict[str, Any]:
    """Per model and case: mean, min and max over the seeds of each figure, and later / own."""
    out: dict[str, Any] = {}
    for name in ("nominal", *names):
        entry: dict[str, Any] = {}
        for case in ("own", "later"):
            entry[case] = {
                key: {
                    "mean": float(np.mean(v)), "min": float(np.min(v)), "max": float(np.max(v)),
                }
                for key in per_seed[0][name][case]
                for v in [[s[name][case][key] for s in per_seed]]
            }  # fmt: skip
        own = entry["own"]["position_mm_true"]["mean"]
        entry["later_over_own"] = entry["later"]["position_mm_true"]["mean"] / own
        out[name] = entry
    nominal_later = out["nominal"]["later"]["position_mm_true"]["mean"]
    for name in names:
        out[name]["later_over_nominal_later"] = (
            out[name]["later"]["position_mm_true"]["mean"] / nominal_later
        )
    return out


def run(
    seeds: list[int],
    robot: Any = None,
    n_poses: int = N_POSES,
    progress: Any = None,
    preset: str = "realistic",
) -> dict[str, Any]:
    """results.json: the models, the seeds, each seed's errors and their statistics."""
    from calib.robot.description import load_robot

    robot = robot or load_robot()
    names = models_for(robot)
    per_seed = []
    for k, seed in enumerate(seeds):
        if progress is not None:
            progress(
                f"seed {seed} ({k + 1} of {len(seeds)}): two sessions, {len(names) + 1} models"
            )
        per_seed.append(one_seed(seed, robot, n_poses, names, preset))
    return {
        "models": ["nominal", *names],
        "preset": preset,
        "seeds": list(seeds),
        "n_poses": n_poses,
        "registered": list(FRAMES),
        "session_2": {
            "tracker": "placed anew (5-6 m away, any yaw, tilt up to 2 deg)",
            "probe_mount_mm": SESSION_MOUNT_MM,
            "probe_mount_deg": SESSION_MOUNT_DEG,
            "day_strain_max": SESSION_DAY_STRAIN,
        },
        "per_seed": per_seed,
        "statistics": _over_seeds(per_seed, names),
    }


def _summary(res: dict[str, Any]) -> list[str]:
    s = res["statistics"]
    lines = [
        f"# Sessions: a calibration verified after a new set-up ({len(res['seeds'])} seeds)",
        "",
        f"Each model fitted on session 1 ({res['n_poses']} configurations, half held out) and "
        "scored against the truth on held-out configurations: in session 1, and in a session "
        f"2 (the tracker elsewhere, the probe mounted again by {SESSION_MOUNT_MM:g} mm and "
        f"{SESSION_MOUNT_DEG:g} deg, another day's thermal growth up to "
        f"{SESSION_DAY_STRAIN:g}) with base and tool registered on session 2's calibration "
        "rows, the robot's parameters kept (`h4 evaluate --register base,tool`). Mean over "
        "the seeds of the mean position error [mm] against the truth (smallest - largest "
        "seed); the nominal robot is registered the same way.",
        "",
        "| model | own session [mm] | after a new set-up [mm] | later / own | later / nominal |",
        "|---|---|---|---|---|",
    ]
    for m in res["models"]:
        e = s[m]
        cells = []
        for case in ("own", "later"):
            v = e[case]["position_mm_true"]
            cells.append(f"{v['mean']:.4f} ({v['min']:.4f} - {v['max']:.4f})")
        vs = e.get("later_over_nominal_later")
        lines.append(
            f"| {m} | {cells[0]} | {cells[1]} | {e['later_over_own']:.2f} | "
            + ("1" if vs is None else f"{vs:.3f}")
            + " |"
        )
    ratios = [s[m]["later_over_own"] for m in res["models"][1:]]
    lines += [
        "",
        f"After the new set-up the calibrated models keep their error within a factor "
        f"{min(ratios):.2f} - {max(ratios):.2f} of their own session's: what the set-up "
        "changes (the frames) the registration takes, and what it leaves (the day's thermal "
        "growth, the registration's noise from "
        f"{res['n_poses'] // 2} configurations) is small on this testbed"
        + (f" (preset `{res['preset']}`)." if res.get("preset") else "."),
        "The nominal robot's error is its geometry, which no registration removes. Real "
        "campaigns lose more (issue 30: 9-26% gain over the registered nominal robot on a "
        "public FANUC campaign): whatever changes there between sessions is not in this "
        "testbed.",
    ]
    return lines


@register(
    "sessions",
    "each model's held-out error in its own session and after a new set-up (issue 30)",
    options=("robot", "seeds", "n_poses", "preset"),
)
def sessions(ctx: RunContext) -> None:
    robot = robot_option(ctx)
    n_seeds = ctx.option("seeds", SEEDS, int, 1)
    n_poses = ctx.option("n_poses", N_POSES, int, 20)
    preset = ctx.option("preset", "realistic", str)
    if preset not in PRESETS:
        raise CalibError(f"experiment sessions: --option preset={preset}: one of {PRESETS}")
    seeds = [ctx.seed + k for k in range(n_seeds)]
    res = run(seeds, robot, n_poses, ctx.progress, preset)
    ctx.results.update(res)
    ctx.summary.extend(_summary(res))
    _record(ctx, res)


def _record(ctx: RunContext, res: dict[str, Any]) -> None:
    """The recording (static): `held_out_position_mm/own` and `/later` one bar chart, x the
    model's number (0 nominal), the two cases side by side; `calibrated_mm` the same without
    the nominal robot (whose millimetres flatten the others); `legend` and `summary`."""
    models = res["models"]
    x = np.arange(len(models), dtype=float)
    s = res["statistics"]
    for root, keep in (("held_out_position_mm", models), ("calibrated_mm", models[1:])):
        log_grouped_bars(
            ctx.rec,
            {
                f"{root}/{case}": (
                    x[len(models) - len(keep) :],
                    [s[m][case]["position_mm_true"]["mean"] for m in keep],
                    COLOURS[case],
                )
                for case in ("own", "later")
            },
            spacing=1.0,
        )
    key = ", ".join(f"{k} {m}" for k, m in enumerate(models))
    legend = legend_markdown(
        "What each colour is", [(LABELS[c], COLOURS[c], "bars") for c in ("own", "later")]
    )
    text = (
        f"{legend}\n\n**Bars**: the mean held-out position error against the truth [mm], mean "
        f"over {len(res['seeds'])} seeds, per model (x: {key}); at each model its own session "
        "and after a new set-up (base and tool registered, the robot kept) side by side."
    )
    log_markdown(ctx.rec, "legend", text)
    log_markdown(ctx.rec, "summary", "\n".join(ctx.summary))
    short = key.replace("compliance", "C").replace("gravity", "G")
    ctx.rec.send_blueprint(
        rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.BarChartView(
                        origin="held_out_position_mm",
                        name=f"held-out position error vs truth [mm] (x: {short})",
                        plot_legend=rrb.PlotLegend(corner="RightTop"),
                    ),
                    rrb.BarChartView(
                        origin="calibrated_mm",
                        name="the calibrated models alone (x 1-5), own session and later [mm]",
                        plot_legend=rrb.PlotLegend(corner="RightTop"),
                    ),
                ),
                rrb.Tabs(
                    rrb.TextDocumentView(origin="summary", name="summary"),
                    rrb.TextDocumentView(origin="legend", name="colours"),
                ),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )
    )

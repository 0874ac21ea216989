"""`h4 run targets` (issue 14): the same configurations of the testbed measured three ways —
one SMR, three SMRs on a nest, the 6-DoF probe — each calibrated with every model, and each
model's held-out error against the truth (the testbed's noise-free probe poses).

The nest's frame is the probe frame (testbed.tracker.NEST_OFFSETS), so the three campaigns
predict the same frame and compare directly; one SMR sits at the probe frame's origin and
cannot see the tool's orientation (its orientation error is not reported). Noise per point:
the probe's position noise (`noise_mm`) plus `noise_ppm` um/m of distance (default 0, like for
like with the probe's constant noise).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun.blueprint as rrb

from calib.data.dataset import Dataset
from calib.fit.evaluation import pose_error_stats, public_stats
from calib.fit.fit_dataset import identify_dataset
from calib.fit.models import make_model, models_for
from testbed.experiments.runner import RunContext, register
from testbed.recording import (
    frame_scene,
    geom_archetypes,
    legend_markdown,
    log_grouped_bars,
    log_legend_points,
    log_markdown,
    log_points,
    robot_colors,
    visual_geoms,
)
from testbed.simulate import Simulation, simulate, target_names

CAMPAIGNS = {"smr1": 1, "smr3": 3, "probe6dof": 0}
CAMPAIGN_LABELS = {"smr1": "one SMR", "smr3": "three SMRs", "probe6dof": "6-DoF probe"}
# campaigns in colours no target uses: the bars of campaign `smr3` must not read as target smr3
CAMPAIGN_COLOURS = {"smr1": (160, 120, 220), "smr3": (230, 120, 180), "probe6dof": (170, 170, 170)}
TARGET_COLOURS = ((230, 80, 60), (60, 160, 230), (90, 200, 90), (220, 190, 60))
TRACKER_COLOUR = (255, 200, 0)
N_POSES = 120


def _dataset(sim: Simulation) -> Dataset:
    """The campaign's calibration rows as a Dataset (as `h4 calibrate` would read them)."""
    cal = np.array([s == "calibration" for s in sim.split])
    if sim.points is None:
        m = sim.measurement
        idx = np.flatnonzero(cal)
        return Dataset(
            sim.q[idx], m.poses[idx, :3, 3], m.poses[idx, :3, :3],
            np.ones(len(idx), dtype=bool), {"pose_id": [str(i) for i in idx]},
        )  # fmt: skip
    pm = sim.points
    assert sim.offsets is not None
    keep = cal[pm.config]
    names = target_names(len(sim.offsets))
    n = int(keep.sum())
    return Dataset(
        sim.q[pm.config[keep]], pm.points[keep], np.tile(np.eye(3), (n, 1, 1)),
        np.zeros(n, dtype=bool),
        {
            "pose_id": [str(i) for i in pm.config[keep]],
            "target": [names[t] for t in pm.target[keep]],
            "sigma_mm": [repr(float(1e3 * s)) for s in pm.sigma[keep]],
        },
    )  # fmt: skip


def run(
    seed: int, n_poses: int = N_POSES, noise_ppm: float = 0.0, models: tuple[str, ...] = ()
) -> dict[str, Any]:
    """results.json: per campaign and model the held-out probe error against the truth."""
    kw = dict(n_poses=n_poses, seed=seed, validation_fraction=0.5, noise_ppm=noise_ppm)
    sims = {name: simulate(targets=k, **kw) for name, k in CAMPAIGNS.items()}  # type: ignore[arg-type]
    first = sims["probe6dof"]
    robot = first.true.robot
    names = models or models_for(robot)
    val = np.array([s == "validation" for s in first.split])
    q_val = first.q[val]
    true = first.measurement.true[val]
    out: dict[str, Any] = {"models": list(names), "campaigns": {}, "n_poses": n_poses,
                           "noise_ppm": noise_ppm}  # fmt: skip
    for campaign, sim in sims.items():
        assert np.array_equal(sim.q, first.q)  # the same configurations
        data = _dataset(sim)
        res: dict[str, Any] = {"rows": len(data)}
        for name in names:
            cal = identify_dataset(make_model(name, robot), data)
            pred = cal.predict(q_val)
            stats = public_stats(pose_error_stats(pred, true[:, :3, 3], true[:, :3, :3]))
            if campaign == "smr1":
                stats["orientation_deg"] = {"mean": None, "std": None, "max": None}
            res[name] = {
                "validation_true": stats,
                "dropped": [n for n, _ in cal.dropped],
                "targets": {t.name: t.to_dict() for t in cal.targets},
            }
        out["campaigns"][campaign] = res
    pm = sims["smr3"].points
    assert pm is not None
    base_inv = np.linalg.inv(first.tracker.base_T)
    out_points = {  # the measured points in the robot's base frame, by target (recording)
        name: (pm.points[pm.target == t] @ base_inv[:3, :3].T + base_inv[:3, 3]).tolist()
        for t, name in enumerate(target_names(3))
    }
    out["_points"] = out_points
    out["_tracker"] = first.tracker.position.tolist()  # base frame [m] (recording)
    out["_robot"] = (first.true.model, first.equilibrium.qpos[0])  # drawn at configuration 0
    out["smr3_over_probe"] = {
        n: out["campaigns"]["smr3"][n]["validation_true"]["position_mm"]["mean"]
        / out["campaigns"]["probe6dof"][n]["validation_true"]["position_mm"]["mean"]
        for n in names
    }
    return out


def _summary(res: dict[str, Any], seed: int) -> list[str]:
    lines = [
        f"# Targets: one SMR, three SMRs, the 6-DoF probe (seed {seed})",
        "",
        f"The same {res['n_poses']} configurations of the Smart H4 testbed (half held out), "
        "measured as one reflector, three reflectors on a nest, and the 6-DoF probe; "
        "held-out error of the predicted probe pose against the truth, mean "
        "(position mm / orientation deg).",
        "",
        "| model | " + " | ".join(res["campaigns"]) + " | 3 SMRs / probe |",
        "|---|" + "---|" * (len(res["campaigns"]) + 1),
    ]
    for m in res["models"]:
        cells = []
        for c in res["campaigns"].values():
            s = c[m]["validation_true"]
            o = s["orientation_deg"]["mean"]
            cells.append(f"{s['position_mm']['mean']:.4f}" + ("" if o is None else f" / {o:.5f}"))
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {res['smr3_over_probe'][m]:.3f} |")
    return lines


@register(
    "targets",
    "one SMR, three SMRs and the 6-DoF probe on the same configurations, each model",
    options=("n_poses", "noise_ppm"),
)
def targets(ctx: RunContext) -> None:
    ctx.progress("simulating three campaigns and calibrating every model on each")
    res = run(
        ctx.seed,
        int(ctx.options.get("n_poses", N_POSES)),
        float(ctx.options.get("noise_ppm", 0.0)),
    )
    points = res.pop("_points")
    tracker = np.array(res.pop("_tracker"))
    model, qpos = res.pop("_robot")
    ctx.results.update(res)
    ctx.summary.extend(_summary(res, ctx.seed))
    _record(ctx, res, {n: np.array(p) for n, p in points.items()}, tracker, (model, qpos))


def _log_robot(rec: Any, model: Any, qpos: np.ndarray) -> tuple[int, int, int]:
    """The true robot drawn static from its MJCF's own geoms at one configuration (`robot/
    geometry/<kind>`, the base frame); its colour drawn on most geoms, for the legend."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    geoms = visual_geoms(model)
    for kind, arche in geom_archetypes(model, data, geoms).items():
        rec.log(f"robot/geometry/{kind}", arche, static=True)
    rgb = [tuple(int(v) for v in np.clip(model.geom_rgba[g, :3] * 255, 0, 255)) for g in geoms]
    return max(robot_colors(model), key=rgb.count)


def _record(
    ctx: RunContext,
    res: dict[str, Any],
    points: dict[str, np.ndarray],
    tracker: np.ndarray,
    robot: tuple[Any, np.ndarray],
) -> None:
    """The recording (all static): `robot/geometry` the true robot at the first configuration
    (its MJCF's geoms); `measured/smr3/<target>` the three SMRs' measured points in the base
    frame [m], each target its own colour; `tracker` (its one label is the legend's);
    `legend/points` a labelled dot per colour of the 3D view; `held_out_position_mm/<campaign
    label>` one bar chart, x = the model's number (1 = the first of `models`), the campaigns
    side by side, each named in words (the chart's legend shows the entity's name);
    `legend/colours` and `summary` as markdown."""
    rec = ctx.rec
    entries: list[tuple[str, tuple[int, int, int]]] = []
    robot_colour = _log_robot(rec, *robot)
    entries.append(("the robot, at the first configuration", robot_colour))
    for (name, p), colour in zip(points.items(), TARGET_COLOURS):  # each target its own colour
        log_points(rec, f"measured/smr3/{name}", p, colour, 0.015)
        entries.append((f"{name}: its measured points ({len(p)})", colour))
    log_points(rec, "tracker", tracker[None, :], TRACKER_COLOUR, 0.08)
    entries.append(("laser tracker", TRACKER_COLOUR))
    eye = frame_scene(np.vstack([*points.values(), tracker[None, :], np.zeros((1, 3))]), tracker)
    log_legend_points(rec, "legend/points", eye["legend_at"], entries, step=float(eye["step"]))
    models = res["models"]
    x = np.arange(1, len(models) + 1, dtype=float)
    log_grouped_bars(
        rec,
        {
            f"held_out_position_mm/{c}": (
                x,
                [res["campaigns"][c][m]["validation_true"]["position_mm"]["mean"] for m in models],
                CAMPAIGN_COLOURS[c],
            )
            for c in res["campaigns"]
        },
        spacing=1.0,
    )
    log_markdown(rec, "legend/colours", _legend_text(models, list(points), robot_colour))
    log_markdown(rec, "summary", "\n".join(ctx.summary))
    rec.send_blueprint(_blueprint(models, eye))


CAMPAIGN_COLOUR_WORDS = {"smr1": "purple", "smr3": "pink", "probe6dof": "grey"}


def _model_key(models: list[str], short: bool = False) -> str:
    """`1 serial, 2 parallelogram, ...`; short: `compliance` as C, `gravity` as G (titles)."""

    def name(m: str) -> str:
        return m.replace("compliance", "C").replace("gravity", "G") if short else m

    return ", ".join(f"{k} {name(m)}" for k, m in enumerate(models, 1))


def _legend_text(models: list[str], targets: list[str], robot: tuple[int, int, int]) -> str:
    entries: list[tuple[str, Any, str]] = [
        (f"{CAMPAIGN_LABELS[c]} (`{c}`)", CAMPAIGN_COLOURS[c], "bars") for c in CAMPAIGN_LABELS
    ]
    entries += [
        (f"three SMRs: target `{t}`'s measured points", c, "3D")
        for t, c in zip(targets, TARGET_COLOURS)
    ]
    entries.append(("laser tracker", TRACKER_COLOUR, "3D"))
    entries.append(("the robot (its MJCF geometry) at the first configuration", robot, "3D"))
    return "\n".join(
        [
            legend_markdown("What each colour is", entries),
            "",
            "**Bars**: the mean held-out position error of the predicted probe frame against "
            "the truth [mm], per model; at each model the three campaigns stand side by side "
            "(one SMR, three SMRs, the 6-DoF probe). x is the model's number: "
            f"{_model_key(models)}.",
            "",
            "**3D**: the points the tracker measured on the three SMRs of the nest, in the "
            "robot's base frame [m], each target its own colour, the tracker, and the robot "
            "(the testbed's MJCF geometry) at the first configuration.",
        ]
    )


def _blueprint(models: list[str], eye: dict[str, np.ndarray]) -> rrb.Blueprint:
    """Left: the 3D view over the chart; right: summary and colours."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="/",
                    contents=["robot/**", "measured/**", "tracker", "legend/points"],
                    name="three SMRs: measured points by target, the robot and the tracker [m]",
                    eye_controls=rrb.EyeControls3D(
                        position=tuple(eye["position"]),
                        look_target=tuple(eye["target"]),
                        eye_up=(0, 0, 1),
                    ),
                ),
                rrb.BarChartView(
                    origin="held_out_position_mm",
                    name="held-out position error [mm] per model: "
                    + ", ".join(
                        f"{CAMPAIGN_LABELS[c]} {CAMPAIGN_COLOUR_WORDS[c]}" for c in CAMPAIGN_LABELS
                    )
                    + f" (x: {_model_key(models, short=True)})",
                    # rerun's legend would name the bars by entity path: the title names them
                    plot_legend=rrb.PlotLegend(visible=False),
                ),
                row_shares=[3, 2],
            ),
            rrb.Tabs(
                rrb.TextDocumentView(origin="summary", name="summary"),
                rrb.TextDocumentView(origin="legend/colours", name="colours"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )

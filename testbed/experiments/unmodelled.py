"""Table IV with a truth the models do not contain (issue 17): each unmodelled effect of the
`field` preset alone (`testbed.effects`), then all together, on the same seeded robot,
tracker and configurations as `table4`. Per effect and model: the validation error against
the truth, the model's noise-only floor (table4's FLOOR_DEFINITION) and their ratio; which
model absorbs what (the increase over the rigid robot's error), and which effect dominates
what is left (the effect whose alone-row is furthest above the floor, per model).

The campaigns and fits are table4's (`testbed.experiments.campaign`: `campaign`, `study`); only
the physics differs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from calib.fit.evaluation import public_stats
from calib.robot.description import load_robot
from testbed import paper
from testbed.effects import EFFECT_NAMES, Effects
from testbed.effects_field import field_effects
from testbed.experiments.campaign import (
    FLOOR_DEFINITION,
    NOISE_DEG,
    NOISE_MM,
    ModelResult,
    campaign,
    model_names,
    study,
)
from testbed.experiments.runner import RunContext, register, robot_option
from testbed.experiments.table4_recording import _label
from testbed.model import physics_for
from testbed.recording import (
    entity_name,
    legend_markdown,
    log_markdown,
    log_per_pose,
    model_color,
)

VARIANTS = ("rigid", *EFFECT_NAMES, "all")
# The cheap model terms (calib.fit.models OPTIONS): Model 5 with the wrist's gravity deflections,
# with harmonic transmission errors, and with both (a robot without a loop: Model 1's
# transmission option).
ADDED_TERMS = (
    "parallelogram+gravity+joints",
    "parallelogram+gravity+transmission",
    "parallelogram+gravity+joints+transmission",
)
SERIAL_ADDED_TERMS = ("serial+transmission",)


def added_terms(robot) -> tuple[str, ...]:
    return ADDED_TERMS if robot.has_loop else SERIAL_ADDED_TERMS


def variant_effects(robot, seed: int):
    """name -> Effects: none (`rigid`, table4's robot), each effect of `field` alone, `all`."""
    full = field_effects(robot, np.random.default_rng(seed).spawn(5)[4])
    out = {"rigid": Effects(), "all": full}
    for name in EFFECT_NAMES:
        out[name] = full.only(name)
    return {k: out[k] for k in VARIANTS}


def dominant(rows: dict[str, dict[str, ModelResult]], model: str) -> str:
    """The effect whose alone-campaign leaves `model` furthest above its rigid error."""
    base = rows["rigid"][model].mean()
    return max(EFFECT_NAMES, key=lambda e: rows[e][model].mean() - base)


@register(
    "unmodelled",
    "Table IV with each unmodelled effect of the `field` preset alone and all together",
    options=("robot",),
)
def unmodelled(ctx: RunContext) -> None:
    robot = robot_option(ctx)
    names = model_names(robot)
    extra = added_terms(robot)
    rows: dict[str, dict[str, ModelResult]] = {}
    camps = {}
    for variant, eff in variant_effects(robot, ctx.seed).items():
        ctx.progress(f"{variant}: simulating and fitting nominal and {len(names)} models")
        camp = campaign(ctx.seed, dataclasses.replace(physics_for(robot), effects=eff), robot=robot)
        camps[variant] = camp
        rows[variant] = study(camp, names=names + extra, robot=robot)
    real = paper_residuals(robot, names)
    ctx.results = _results(ctx.seed, rows, names, extra)
    if real:
        ctx.results["paper_table4_residual_mm"] = real
    ctx.summary = _summary(ctx.seed, rows, names, robot.title, extra, real)
    _record(ctx, camps, rows, names, extra)


def paper_residuals(robot, names) -> dict[str, float]:
    """The real robot's calibration residual per model (the paper's Table IV, mean position
    error [mm] on its 90 calibration configurations), for the paper's robot only: the one
    measured number of what a real H4 leaves that its models do not contain."""
    if robot.name != load_robot().name:
        return {}
    return {n: paper.TABLE4[n][0] for n in names if n in paper.TABLE4}


def _pick(rows, keep) -> dict[str, dict[str, ModelResult]]:
    return {v: {n: r for n, r in res.items() if n in keep} for v, res in rows.items()}


def _results(seed: int, rows, names, extra) -> dict[str, Any]:
    out = _tables(seed, _pick(rows, ("nominal", *names)), names)
    out["added_terms"] = {
        "models": list(extra),
        **{
            k: v
            for k, v in _tables(seed, _pick(rows, extra), extra).items()
            if k in ("validation_true_mm", "noise_floor_mm", "ratio_to_floor")
        },
        "dominant_effect": {n: dominant(rows, n) for n in extra},
        "parameters": {
            n: len(next(iter(rows.values()))[n].calibration.model.parameters) for n in extra
        },
    }
    return out


def _tables(seed: int, rows, names) -> dict[str, Any]:
    return {
        "seed": seed,
        "tracker_noise": {"mm": NOISE_MM, "deg": NOISE_DEG},
        "models": list(names),
        "variants": list(VARIANTS),
        "validation_true_mm": {v: {n: r.mean() for n, r in res.items()} for v, res in rows.items()},
        "noise_floor_mm": {
            v: {n: r.mean("floor") for n, r in res.items() if r.floor is not None}
            for v, res in rows.items()
        },
        "ratio_to_floor": {
            v: {n: r.mean() / r.mean("floor") for n, r in res.items() if r.floor is not None}
            for v, res in rows.items()
        },
        "calibration_residual_mm": {
            v: {n: r.on_calibration["position_mm"]["mean"] for n, r in res.items()}
            for v, res in rows.items()
        },
        "validation_true": {
            v: {n: public_stats(r.validation_true) for n, r in res.items()}
            for v, res in rows.items()
        },
        "dominant_effect": {n: dominant(rows, n) for n in names},
        "floor_definition": FLOOR_DEFINITION,
    }


def _summary(seed: int, rows, names, title: str, extra, real=None) -> list[str]:
    lines = [
        f"# Unmodelled effects: Table IV of {title} with a truth the models do not contain",
        "",
        f"Seed {seed}; table4's campaign (90 + 90 configurations, tracker {NOISE_MM} mm, "
        f"{NOISE_DEG} deg) with each effect of the `field` preset alone, then all.",
        "",
        "## Validation error against the truth [mm] (× the model's noise-only floor)",
        "",
        "| effect | " + " | ".join(_label(n) for n in names) + " |",
        "|---|" + "---:|" * len(names),
    ]
    for v, res in rows.items():
        cells = [
            f"{res[n].mean():.4f} ({res[n].mean() / res[n].mean('floor'):.2f}×)" for n in names
        ]
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Calibration residual against the measurements [mm] (what a user sees)",
        "",
        "| effect | " + " | ".join(_label(n) for n in names) + " |",
        "|---|" + "---:|" * len(names),
    ]
    for v, res in rows.items():
        cells = [f"{res[n].on_calibration['position_mm']['mean']:.4f}" for n in names]
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    if real:
        cells = [f"{real[n]:.2f}" if n in real else "—" for n in names]
        lines += [
            "| **real robot** (the paper's Table IV) | " + " | ".join(cells) + " |",
            "",
            "The last row is the real robot's: the same models fitted to 90 measured "
            "configurations (Leica tracker with a TMAC probe, 0.05 mm, 0.01°). What the real "
            "robot leaves beyond the paper's best model is the one measured number of its "
            "unmodelled effects; compare it with the `all` row's Model 4.",
        ]
    lines += ["", "## What each effect adds over the rigid robot, and what dominates", ""]
    for n in names:
        base = rows["rigid"][n].mean()
        adds = ", ".join(f"{e} {rows[e][n].mean() - base:+.4f}" for e in EFFECT_NAMES)
        lines.append(f"- {_label(n)}: {adds} mm; dominant: **{dominant(rows, n)}**.")
    lines += [
        "",
        "## Added model terms (calib's options): validation error against the truth [mm] (× floor)",
        "",
        "| effect | " + " | ".join([_label(names[-1]), *extra]) + " |",
        "|---|" + "---:|" * (len(extra) + 1),
    ]
    for v, res in rows.items():
        cells = [
            f"{r.mean():.4f} ({r.mean() / r.mean('floor'):.2f}×)"
            for r in (res[n] for n in (names[-1], *extra))
        ]
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    lines += ["", f"**Noise-only floor.** {FLOOR_DEFINITION}"]
    return lines


# Colours of the added-term models (the five models keep recording.MODEL_COLORS'): named
# colours of recording.COLOR_NAMES, so that the legend panel can name them in words.
ADDED_COLORS: dict[str, tuple[int, int, int]] = {
    "parallelogram+gravity+joints": (255, 80, 200),
    "parallelogram+gravity+transmission": (255, 200, 0),
    "parallelogram+gravity+joints+transmission": (255, 255, 255),
    "serial+transmission": (255, 80, 200),
}


def _color(model: str) -> tuple[int, int, int]:
    return ADDED_COLORS.get(model, model_color(model))


def _record(ctx: RunContext, camps, rows, names, extra) -> None:
    """Per effect and model: the validation error against the truth per configuration (the
    `pose` timeline, validation configurations in campaign order), and the configurations'
    joint angles [deg] on the same timeline, to read the errors against. The plots carry no
    legend over their data: a colour panel names every line, and each joint has its own
    plot."""
    rec = ctx.rec
    first = next(iter(camps.values()))
    qv = np.degrees(first.q[first.val])
    joints = list(first.sim.true.robot.joints)
    for j, joint in enumerate(joints):
        log_per_pose(rec, f"configuration/{joint}_deg", qv[:, j], joint, (150, 150, 150))
    for v, res in rows.items():
        camp = camps[v]
        tv = camp.true[camp.val]
        for n in (*names, *extra):
            pred = res[n].calibration.predict(camp.q[camp.val])
            err = np.linalg.norm(pred[:, :3, 3] - tv[:, :3, 3], axis=1) * 1e3
            log_per_pose(rec, f"error_mm/{v}/{entity_name(n)}", err, f"{v}: {n}", _color(n))
    log_markdown(rec, "legend", _legend(names, extra))
    log_markdown(rec, "summary", "\n".join(ctx.summary))
    rec.send_blueprint(unmodelled_blueprint(list(rows), names, extra, joints))


def base_model(names, extra) -> str:
    """The model the added terms are options of: the longest of `names` that every added-term
    name extends (`parallelogram+gravity`, or a plain arm's `serial`)."""
    bases = [n for n in names if all(e.startswith(n + "+") for e in extra)]
    return max(bases, key=len) if bases else names[-1]


def _legend(names, extra) -> str:
    """The colour panel: each model's line colour in words, and what the plots show."""
    base = _label(base_model(names, extra))
    entries = [(_label(n), model_color(n), "upper plot of each tab") for n in names]
    entries += [(n, _color(n), f"lower plot, with {base}") for n in extra]
    return "\n".join(
        [
            legend_markdown("What each line is", entries),
            "",
            "One tab per effect of the `field` preset (alone), `all` for all of them, `rigid` "
            "for none (table4's robot). Each line: a model's position error against the true "
            "probe [mm] at each of the 90 held-out validation configurations (the `pose` "
            f"timeline, campaign order); upper plot Table IV's models, lower plot {base} with "
            "its added model terms. The tab `joint angles` has each joint's angle at the same "
            "configurations, to read the errors against. Hover over a line for its name.",
        ]
    )


def unmodelled_blueprint(variants, names, extra, joints) -> rrb.Blueprint:
    """Left: a tab per effect (Table IV's models over the base of the added terms with them,
    neither plot with a legend on its data), and a tab of one plot per joint's angle; right:
    the colour panel over the summary."""
    base = base_model(names, extra)

    def plot(v: str, models, title: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(
            origin=f"error_mm/{v}",
            contents=[f"$origin/{entity_name(n)}" for n in models],
            name=f"{v}: {title}, validation error vs truth per configuration [mm]",
            plot_legend=rrb.PlotLegend(visible=False),
        )

    tabs = [
        rrb.Vertical(
            plot(v, names, "Table IV's models"),
            plot(v, (base, *extra), f"{_label(base)} and its added terms"),
            name=v,
        )
        for v in variants
    ]
    angles = rrb.Grid(
        *[
            rrb.TimeSeriesView(
                origin=f"configuration/{joint}_deg",
                name=f"{joint} [deg]",
                plot_legend=rrb.PlotLegend(visible=False),
            )
            for joint in joints
        ],
        name="joint angles",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(*tabs, angles, active_tab=len(tabs) - 1),
            rrb.Vertical(
                rrb.TextDocumentView(origin="legend", name="colours"),
                rrb.TextDocumentView(origin="summary", name="summary"),
                row_shares=[2, 3],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="pose", play_state="paused", state="collapsed"),
        collapse_panels=True,
    )

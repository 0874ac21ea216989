"""Table IV, Fig. 8 and Table V in simulation-in-the-loop: the paper's models against the testbed.

The true robot is the MuJoCo testbed (seeded `realistic` geometric errors, gravity and joint
compliance, a laser tracker with 0.05 mm / 0.01 deg noise). 90 calibration and 90 held-out
validation configurations; each model is fitted on the calibration set and evaluated

- `calibration`: against the noisy measurements it was fitted to (what Table IV reports),
- `validation`: against the noisy measurements of the held-out set (what a user can measure),
- `validation_true`: against the noise-free held-out poses (what only the testbed knows).

The science (campaign, fits, floors, the compliance-off variant) is
`testbed.experiments.campaign`, whose names this module re-exports; here is its
presentation: results.json and summary.md, and the recording (testbed.experiments.table4_recording,
split in issue 27, phase 2).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from calib.fit.calibration import Calibration
from calib.fit.evaluation import public_stats
from calib.robot.description import Robot, load_robot
from testbed import paper
from testbed.experiments.campaign import (
    FLOOR_DEFINITION,
    GRAVITY_MODEL,
    N_CALIBRATION,
    N_VALIDATION,
    NOISE_DEG,
    NOISE_MM,
    PAPER_MODELS,
    Campaign,
    ModelResult,
    campaign,
    compliance_bases,
    compliance_beats_rigid,
    compliance_form_fit,
    compliance_off,
    exact_structure,
    fit,
    model_names,
    must_show,
    noise_floor,
    ratio_to_floor,
    reference_values,
    rigid_model,
    study,
)
from testbed.experiments.runner import RunContext, paper_robot_only, register, robot_option
from testbed.experiments.table4_recording import _label, _record_table4, table4_blueprint
from testbed.recording import (
    entity_name,
    log_bars,
    log_convergence,
    log_markdown,
)

TABLE4_COLUMNS = ("p", "roll", "pitch", "yaw")

__all__ = [  # the campaign science, re-exported for older importers
    "FLOOR_DEFINITION",
    "GRAVITY_MODEL",
    "NOISE_DEG",
    "NOISE_MM",
    "N_CALIBRATION",
    "N_VALIDATION",
    "PAPER_MODELS",
    "Campaign",
    "ModelResult",
    "campaign",
    "compliance_bases",
    "compliance_beats_rigid",
    "compliance_form_fit",
    "compliance_off",
    "exact_structure",
    "fit",
    "model_names",
    "must_show",
    "noise_floor",
    "ratio_to_floor",
    "reference_values",
    "rigid_model",
    "study",
    "table4",
    "table4_blueprint",
    "table4_row",
    "table5",
]


# ---------------------------------------------------------------------------- formatting


def table4_row(stats: dict[str, Any]) -> list[float]:
    """Table IV's columns: mean, std of position [mm]; mean, std of roll, pitch, yaw [deg]."""
    p, r = stats["position_mm"], stats["rpy_deg"]
    row = [p["mean"], p["std"]]
    for k in ("roll", "pitch", "yaw"):
        row += [r[k]["mean"], r[k]["std"]]
    return row


def _fmt_row(values: list[float] | tuple[float, ...]) -> str:
    return " | ".join(f"{v:.2f}" if i < 2 else f"{v:.3f}" for i, v in enumerate(values))


def _table5_unit(name: str) -> tuple[float, str]:
    return (1e3, "mm") if name.split("_")[0] in ("a", "d", "b") else (math.degrees(1.0), "deg")


# ---------------------------------------------------------------------------- experiments


def _main_results(ctx: RunContext, robot: Robot) -> tuple[Campaign, dict[str, ModelResult]]:
    ctx.progress(
        f"simulating {N_CALIBRATION} + {N_VALIDATION} configurations of {robot.title} (seed "
        f"{ctx.seed}; gravity and compliance on; tracker {NOISE_MM} mm, {NOISE_DEG} deg)"
    )
    camp = campaign(ctx.seed, robot=robot)
    ctx.progress(f"fitting nominal and {', '.join(model_names(robot))}, each with its noise floor")
    return camp, study(camp, robot=robot)


@register(
    "table4",
    "Table IV / Fig. 8: Models 1-4 (and 5) on the MuJoCo testbed, with floors",
    options=("robot",),
)
def table4(ctx: RunContext) -> None:
    robot = robot_option(ctx, loops=True)
    if robot.has_double_loop:  # a palletizer's loops: its own twin and models (issue 28)
        from testbed.experiments.palletizer import palletizer_table4

        return palletizer_table4(ctx, robot)
    camp, res = _main_results(ctx, robot)
    names = model_names(robot)
    closures = ("planar", "spatial") if robot.has_loop else ("planar",)
    ctx.progress(f"compliance off: {' and '.join(closures)} closure")
    off = compliance_off(ctx.seed, robot)
    form = compliance_form_fit(camp)
    ctx.progress("reference (true) parameter values and the recording")
    refs = reference_values(camp, {n: r.calibration for n, r in res.items()}, robot)

    def stats_of(which: str, r: dict[str, ModelResult] = res) -> dict[str, Any]:
        return {n: public_stats(getattr(m, which)) for n, m in r.items()}

    floors = {n: public_stats(m.floor) for n, m in res.items() if m.floor is not None}
    ratios = ratio_to_floor(res)
    ctx.results = {
        "seed": ctx.seed,
        "poses": {"calibration": int(camp.cal.sum()), "validation": int(camp.val.sum())},
        "tracker_noise": {"mm": NOISE_MM, "deg": NOISE_DEG},
        "models": list(names),
        "calibration": stats_of("on_calibration"),
        "validation": stats_of("validation"),
        "validation_true": stats_of("validation_true"),
        "noise_floor": floors,
        "ratio_to_floor": ratios,
        "iterations": {n: m.calibration.iterations for n, m in res.items()},
        "converged": {n: m.calibration.converged for n, m in res.items() if n != "nominal"},
        "paper_table4": {n: list(v) for n, v in paper.TABLE4.items()},
        "table4_columns": [
            f"{s} {c}"
            for c in ("p [mm]", "roll [deg]", "pitch [deg]", "yaw [deg]")
            for s in ("mean", "std")
        ],
        "compliance_form": form,
        "compliance_off": {
            cl: {
                "validation_true": stats_of("validation_true", r),
                "noise_floor": {
                    n: public_stats(m.floor) for n, m in r.items() if m.floor is not None
                },
                "ratio_to_floor": ratio_to_floor(r),
            }
            for cl, r in off.items()
        },
        "floor_definition": FLOOR_DEFINITION,
    }
    if robot.name != load_robot().name:  # another robot: name it, and say what it shows
        ctx.results["robot"] = robot.name
        ctx.results["compliance_beats_rigid"] = compliance_beats_rigid(res)
    lines = _table4_summary(ctx.seed, camp, res, off, form, robot)
    if "parallelogram+compliance" in res and "robot" not in ctx.results:  # the paper's robot
        ctx.results["table5"] = _table5_rows(res["parallelogram+compliance"].calibration, refs)
        lines += ["", *_table5_summary(ctx.results["table5"])]
    ctx.results = _results_in_order(ctx.results)
    ctx.summary = lines
    _record_table4(ctx, camp, res, refs, "\n".join(lines), robot)


def _results_in_order(results: dict[str, Any]) -> dict[str, Any]:
    """results.json's keys in their usual order (table5 before floor_definition)."""
    order = ["table5", "floor_definition", "robot", "compliance_beats_rigid"]
    out = {k: v for k, v in results.items() if k not in order}
    out.update({k: results[k] for k in order if k in results})
    return out


def _table5_rows(cal: Calibration, refs: dict[str, dict[str, float]]) -> list[dict[str, Any]]:
    ref = refs.get(cal.model.name, {})
    rows = []
    for name, (pv, ps) in paper.TABLE5.items():
        scale, unit = _table5_unit(name)
        have = name in cal.parameters
        rows.append(
            {
                "parameter": name,
                "unit": unit,
                "identified": cal.parameters[name] * scale if have else None,
                "std": cal.std[name] * scale if have else None,
                "true": ref[name] * scale if have and name in ref else None,
                "paper": pv,
                "paper_std": ps,
                "stands_for": paper.TABLE3_NOTES.get(name, ""),
            }
        )
    return rows


def _table5_summary(rows: list[dict[str, Any]]) -> list[str]:
    def f(v: float | None) -> str:
        return "—" if v is None else f"{v:+.3f}"

    lines = [
        "## Table V: parallelogram parameters identified by Model 4",
        "",
        "Deviations from nominal (mm, degrees). *true*: the identifiable combination of the "
        "testbed's true errors (the same model fitted to noise-free, compliance-off "
        "measurements of the same robot); the paper could not know it.",
        "",
        "| parameter | identified | std | true | identified − true | paper | paper std "
        "| stands for |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    notes = [
        "",
        "The std counts only the tracker noise. Where identified − true is several std (the "
        "loop lengths and d_3 here), the model error of the paper's compliance form (above) "
        "has moved the geometry too.",
    ]
    for r in rows:
        diff = None if r["identified"] is None or r["true"] is None else r["identified"] - r["true"]
        std = "—" if r["std"] is None else f"{r['std']:.3f}"
        note = r["stands_for"] or ("not in Model 4 (Table II)" if r["identified"] is None else "")
        lines.append(
            f"| {r['parameter']} [{r['unit']}] | {f(r['identified'])} | {std} | {f(r['true'])} | "
            f"{f(diff)} | {r['paper']:+.2f} | {r['paper_std']:.3f} | {note} |"
        )
    return lines + notes


def _table4_summary(
    seed: int,
    camp: Campaign,
    res: dict[str, ModelResult],
    off: dict[str, dict[str, ModelResult]],
    form: dict[str, float],
    robot: Robot | None = None,
) -> list[str]:
    n_cal, n_val = int(camp.cal.sum()), int(camp.val.sum())
    robot = robot or load_robot()
    paper_robot = robot.name == load_robot().name
    title = "the paper's models" if paper_robot else f"the models of {robot.title}"
    lines = [
        f"# Table IV in simulation: {title} on the MuJoCo testbed",
        "",
        f"Seed {seed}. True robot: seeded `realistic` geometric errors, gravity and joint "
        f"compliance; tracker noise {NOISE_MM} mm, {NOISE_DEG} deg (1 sigma per axis). "
        f"{n_cal} calibration and {n_val} held-out validation configurations.",
        "",
        "## Residuals on the calibration set (as Table IV reports them)"
        + (", beside the paper's" if paper_robot else ""),
        "",
        "mean/std of the position error [mm] and of the absolute roll, pitch, yaw errors [deg]."
        + (
            " The paper's numbers are from the real robot, ours from the testbed: the ordering "
            "is what should agree, not the values."
            if paper_robot
            else ""
        ),
        "",
        "| model | | mean p | σp | mean θX | σθX | mean θY | σθY | mean θZ | σθZ |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in res.items():
        lines.append(f"| {_label(name)} | sim | {_fmt_row(table4_row(r.on_calibration))} |")
        if name in paper.TABLE4 and paper_robot:
            lines.append(f"| | paper | {_fmt_row(paper.TABLE4[name])} |")
    lines += [
        "",
        "## Held-out validation and the noise-only floor",
        "",
        "Mean position error [mm] on the validation configurations: against the tracker's "
        "noisy measurements (what a user measures), against the noise-free truth (what only "
        "the testbed knows), the noise-only floor of that fit, and their ratio; mean "
        "orientation error [deg] against the truth.",
        "",
        "| model | validation | validation (true) | floor | true / floor "
        "| orientation (true) [deg] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, r in res.items():
        fl = "—" if r.floor is None else f"{r.mean('floor'):.4f}"
        ratio = "—" if r.floor is None else f"{r.mean() / r.mean('floor'):.2f}"
        lines.append(
            f"| {_label(name)} | {r.mean('validation'):.4f} | {r.mean():.4f} | {fl} | {ratio} | "
            f"{r.validation_true['orientation_deg']['mean']:.4f} |"
        )
    if not paper_robot or "parallelogram+compliance" not in res:
        return lines + _generic_summary(res, off)
    m1, m4 = res["serial"].mean(), res["parallelogram+compliance"].mean()
    f4 = res["parallelogram+compliance"].mean("floor")
    lines += [
        "",
        f"**Noise-only floor.** {FLOOR_DEFINITION}",
        "",
        f"**Model 4 stays {m4 / f4:.1f}x above its floor** ({m4:.3f} mm against {f4:.3f} mm; "
        f"Model 1 is {m1 / m4:.1f}x Model 4). The paper's compliance form "
        "G2 cos θ2' + G3 sin θ2' assumes the centre of mass of what joint 2' carries is fixed "
        "in the crank's frame, but the wrist (joints 4-6 and the payload) moves the forearm's "
        "centre of mass. Over these configurations the true deflection of joint 2' is "
        f"{form['joint_2p_rms_urad']:.0f} µrad rms, of which "
        f"{form['joint_2p_residual_rms_urad']:.0f} µrad rms "
        f"({form['joint_2p_torque_residual_rms_Nm']:.0f} Nm rms of a torque up to "
        f"{form['joint_2p_torque_max_Nm']:.0f} Nm) lies outside the span of cos θ2', sin θ2'; "
        "joint 2 fits G1 cos θ2 to "
        f"{form['joint_2_residual_rms_urad']:.1f} of {form['joint_2_rms_urad']:.0f} µrad rms. "
        "On a forearm about 1.5 m long, 60 µrad is about 0.09 mm: most of Model 4's excess.",
        "",
        "## Compliance off (testbed Physics(gravity=False))",
        "",
        "Mean position error [mm] on validation against the truth, and the ratio to each fit's "
        "noise-only floor; the parallelogram models with the paper's planar closure and with "
        "calib's spatial closure (frame 4' on the joint-3 axis, the testbed's own loop).",
        "",
        "| model | planar: true | planar: / floor | spatial: true | spatial: / floor |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in res:
        cells = []
        for cl in ("planar", "spatial"):
            r = off[cl][name]
            cells += [
                f"{r.mean():.4f}",
                "—" if r.floor is None else f"{r.mean() / r.mean('floor'):.2f}",
            ]
        lines.append(f"| {_label(name)} | {' | '.join(cells)} |")
    p, sp = off["planar"], off["spatial"]
    lines += [
        "",
        f"Without compliance Model 2 sits on its floor (planar "
        f"{p['parallelogram'].mean() / p['parallelogram'].mean('floor'):.2f}x, spatial "
        f"{sp['parallelogram'].mean() / sp['parallelogram'].mean('floor'):.2f}x"
        "): the planar closure's second-order error is far below the noise for errors of this "
        "size. Model 4 gains nothing over Model 2 "
        f"({p['parallelogram+compliance'].mean():.4f} against {p['parallelogram'].mean():.4f} mm). "
        "Model 3 does lower Model 1's error "
        f"({p['serial+compliance'].mean():.4f} against {p['serial'].mean():.4f} mm), but not "
        "through compliance: G1 cos θ2 + G2 cos θ2' + G3 sin θ2' act as extra kinematic terms "
        "that absorb part of what the serial chain cannot describe of the parallelogram.",
    ]
    return lines


def _generic_summary(
    res: dict[str, ModelResult], off: dict[str, dict[str, ModelResult]]
) -> list[str]:
    """The compliance comparison and the compliance-off table, for any robot."""
    lines = ["", f"**Noise-only floor.** {FLOOR_DEFINITION}", ""]
    for rigid, better in compliance_beats_rigid(res).items():
        a, b = res[rigid].mean(), res[f"{rigid}+compliance"].mean()
        verdict = "beats" if better else "does NOT beat"
        lines.append(
            f"- {rigid}+compliance {verdict} {rigid}: {b:.4f} against {a:.4f} mm (validation, "
            "true)."
        )
    lines += [
        "",
        "## Compliance off",
        "",
        "| model | " + " | ".join(f"{cl}: true | {cl}: / floor" for cl in off) + " |",
        "|---|" + "---:|---:|" * len(off),
    ]
    for name in res:
        cells = []
        for r in (off[cl][name] for cl in off):
            cells += [
                f"{r.mean():.4f}",
                "—" if r.floor is None else f"{r.mean() / r.mean('floor'):.2f}",
            ]
        lines.append(f"| {_label(name)} | {' | '.join(cells)} |")
    return lines


@register(
    "table5",
    "Table V: Model 4's parallelogram parameters, their std and the true values",
    paper_only=True,
)
def table5(ctx: RunContext) -> None:
    paper_robot_only(ctx)
    robot = load_robot()
    ctx.progress(f"simulating and fitting Model 4 (seed {ctx.seed})")
    camp = campaign(ctx.seed)
    name = "parallelogram+compliance"
    cal = fit(name, camp, robot=robot)
    refs = reference_values(camp, {name: cal}, robot)
    rows = _table5_rows(cal, refs)
    ctx.results = {
        "seed": ctx.seed,
        "model": name,
        "iterations": cal.iterations,
        "converged": cal.converged,
        "table5": rows,
        "units": "mm and degrees; deviations from nominal",
    }
    lines = [f"# Table V in simulation (seed {ctx.seed})", "", *_table5_summary(rows)]
    ctx.summary = lines
    names = [r["parameter"] for r in rows if r["identified"] is not None]
    diff = np.array([r["identified"] - r["true"] for r in rows if r["identified"] is not None])
    log_bars(ctx.rec, "parameters/identified_minus_true_mm_deg", names, diff)
    std = np.array([r["std"] for r in rows if r["identified"] is not None])
    log_bars(ctx.rec, "parameters/std_mm_deg", names, std)
    log_convergence(ctx.rec, f"convergence/{entity_name(name)}", cal.history)
    log_markdown(ctx.rec, "summary", "\n".join(lines))
    ctx.rec.send_blueprint(
        rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.BarChartView(
                        origin="parameters/identified_minus_true_mm_deg",
                        name="identified − true [mm, deg]",
                    ),
                    rrb.BarChartView(origin="parameters/std_mm_deg", name="std [mm, deg]"),
                    rrb.TextDocumentView(
                        origin="parameters/identified_minus_true_mm_deg_legend", name="bars"
                    ),
                ),
                rrb.TextDocumentView(origin="summary", name="summary"),
            ),
            collapse_panels=True,
        )
    )

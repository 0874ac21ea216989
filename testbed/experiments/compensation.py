"""Compensation in the loop: does the calibrated robot move more accurately?

Calibrate every model on the testbed (90 poses, tracker noise 0.05 mm / 0.01 deg, outlier
rejection on), take 200 new target poses in the workspace (the nominal program: the poses the
nominal model, with the registered base and tool frames, gives at 200 new configurations
facing the tracker), and command the testbed's equilibrium with the nominal joints and with the
joints each calibrated model computes (`calib.use.compensation.compensate`). Report the true probe
errors against the targets (what only the testbed knows: no tracker noise), mean/std/max.

The noise-only floor of each model is the one of the experiments issue, evaluated at the new
targets: refit the model to its own predictions at the calibration configurations plus the
campaign's very noise realisation, and take the refit's distance from those noise-free
predictions at the compensated configurations. A compensation error at its floor means the
model has no error left; only the tracker's noise in the calibration remains.

Any robot (`--robot NAME` / `--option robot=NAME`, default the Smart H4): its twin's own
physics (`testbed.model.physics_for`), the models that apply to it (`calib.fit.models.models_for`),
the nominal program from its rigid model; `must_show` reads the compliance-aware model of its
structure (Model 4 with a loop, Model 3 on a plain arm).

The payload case (robots with a loop: it needs a gravity-aware loop model): the robot
calibrated with its probe (`payload_kg`, 5 kg by default) is then given a 60 kg tool (at
the probe frame, as the testbed places its payload): a second testbed with the same errors
and that payload is commanded with Model 5's (and Model 4's) joints compensated for the 60 kg
(`calib.use.compensation.with_payload`, from the testbed's joint stiffnesses) and, naively, as if
it still carried the calibration payload. A `[[loops]]` robot's second twin is its own
(`testbed.double_loop_model`, the 60 kg as its probe's mass), the stiffnesses and the
calibration payload read from the first twin's MuJoCo model. The noise-only floor is the
calibration's (the payload change shifts the parameters by a constant).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from calib.errors import CalibError
from calib.fit import models as calib_models
from calib.fit.calibration import Calibration
from calib.fit.evaluation import pose_error_stats, public_stats
from calib.fit.identify import identify
from calib.robot.description import Robot, load_robot
from calib.use.compensation import compensate
from calib.use.payload import Payload, with_payload
from testbed.equilibrium import EquilibriumSolver
from testbed.experiments.campaign import rigid_model
from testbed.experiments.runner import RunContext, register, robot_option
from testbed.experiments.twins import TwinCampaign, fit_tool_T, twin_campaign
from testbed.model import Physics, layout, physics_for
from testbed.model_build import build_true_robot
from testbed.recording import (
    TRACKER_COLOR,
    common_magnification,
    entity_name,
    frame_scene,
    legend_markdown,
    log_error_vectors,
    log_legend_points,
    log_markdown,
    log_mujoco_robot,
    log_per_pose,
    log_points,
    log_scale_bar,
    model_color,
    robot_colors,
)
from testbed.workspace import sample_configurations

N_CALIBRATION = 90
N_TARGETS = 200
PAYLOAD_TOOL_KG = 60.0  # the payload case: the tool the calibrated robot then carries
PAYLOAD_MODELS = ("parallelogram+compliance", "parallelogram+gravity")  # the payload case's
NOISE_MM = 0.05
ARROW_TARGET = 0.3  # [m]: the mean error arrow of the least accurate calibrated model
NOISE_DEG = 0.01


def _floor(cal: Calibration, q_cal: np.ndarray, meas: np.ndarray, true: np.ndarray,
           q_new: np.ndarray) -> dict[str, Any]:  # fmt: skip
    pred = cal.predict(q_cal)
    positions = pred[:, :3, 3] + (meas[:, :3, 3] - true[:, :3, 3])
    rotations = meas[:, :3, :3] @ np.swapaxes(true[:, :3, :3], -1, -2) @ pred[:, :3, :3]
    refit = identify(
        cal.model, q_cal, positions, rotations, sigma_pos=cal.sigma_pos, sigma_rot=cal.sigma_rot,
        tool_T=fit_tool_T(cal.model.robot, cal.tool_T),
    )  # fmt: skip
    ref = cal.predict(q_new)
    return public_stats(pose_error_stats(refit.predict(q_new), ref[:, :3, 3], ref[:, :3, :3]))


ALIAS = {name: alias for alias, name in calib_models.ALIASES.items()}  # "serial" -> "1"


def physics_from_options(options: dict[str, Any], robot: Robot | None = None) -> Physics:
    """The Physics of `robot`'s twin (default the Smart H4's, `physics_for`) with the options
    `wrist_kg` (a loop robot's three wrist masses [kg], the three links after the forearm) and
    `payload_kg` in place of its own; CalibError naming the option if one is malformed or does
    not apply to the robot."""
    robot = robot or load_robot()
    kw: dict[str, Any] = {}
    given = [k for k in ("payload_kg", "wrist_kg") if k in options]
    if robot.extra_loops and given:
        raise CalibError(
            f"experiment compensation: option {given[0]}: robot {robot.name} has [[loops]]: its "
            f"twin's masses are its own (testbed.double_loop_model), not options ({robot.path})"
        )
    if "payload_kg" in options:
        kw["payload_kg"] = _mass(options["payload_kg"], "payload_kg")
    if "wrist_kg" in options:
        v = options["wrist_kg"]
        parts = v.split(",") if isinstance(v, str) else v
        if not isinstance(parts, list | tuple) or len(parts) != 3:
            raise CalibError(
                f"experiment compensation: option wrist_kg={v!r}: expected three masses [kg] "
                "for the three wrist links after the forearm, e.g. wrist_kg=60,4,1"
            )
        kw["wrist_kg"] = tuple(_mass(x, "wrist_kg") for x in parts)
        if not robot.has_loop:
            raise CalibError(
                f"experiment compensation: option wrist_kg: robot {robot.name} has no loop; "
                f"its twin's link masses are its description's [testbed] link_kg ({robot.path})"
            )
    return dataclasses.replace(physics_for(robot), **kw)


def _mass(value: Any, name: str) -> float:
    try:
        m = float(value)
    except (TypeError, ValueError):
        m = math.nan
    if not (math.isfinite(m) and m >= 0):
        raise CalibError(
            f"experiment compensation: option {name}: {value!r} is not a mass [kg] (>= 0)"
        )
    return m


def run(
    seed: int,
    n_targets: int = N_TARGETS,
    physics: Physics | None = None,
    robot: Robot | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The numbers (results.json) and the arrays for the recording, for `robot` (default the
    Smart H4). physics: the twin's masses and stiffnesses (default: `physics_for(robot)`)."""
    robot = robot or load_robot()
    physics = physics or physics_for(robot)
    camp = twin_campaign(robot, N_CALIBRATION, seed, noise_mm=NOISE_MM, noise_deg=NOISE_DEG,
                         physics=physics)  # fmt: skip
    q_cal, meas, true = camp.q, camp.measured, camp.true
    sp, sr = NOISE_MM * 1e-3, math.radians(NOISE_DEG)
    rng = np.random.default_rng([seed, 6])  # a stream apart from the campaign's
    q_prog = sample_configurations(robot, n_targets, rng, camp.tracker.position, camp.tool_T)
    # the calibrations are given the probe's offset from the flange (the adapter's drawing)
    # where the loops keep the flange level: the registration alone cannot place it
    # (docs/palletizers.md); the nominal program is the registration's, as table4's nominal
    tool_T = fit_tool_T(robot, camp.tool_T)
    nominal = identify(
        calib_models.make_model(rigid_model(robot), robot), q_cal, meas[:, :3, 3], meas[:, :3, :3],
        sigma_pos=sp, sigma_rot=sr, max_iterations=0, robust=False,
    )  # fmt: skip
    targets = nominal.predict(q_prog)

    def reached(q: np.ndarray) -> np.ndarray:
        return camp.reach(q)[0]

    out: dict[str, Any] = {
        "robot": robot.name,
        "n_targets": n_targets,
        "physics": physics.to_dict() if camp.physics is not None else _own_physics(robot),
        "errors": {},
        "floor": {},
        "skipped": {},
        "calibration": {},
    }
    r0, qpos0 = camp.reach(q_prog)  # the nominal program: where the testbed goes uncalibrated
    arrays: dict[str, Any] = {
        "targets": targets,
        "base_T": camp.base_T,
        "reached": {},
        "model": camp.model,
        "qpos": qpos0,
    }
    out["errors"]["nominal"] = public_stats(
        pose_error_stats(r0, targets[:, :3, 3], targets[:, :3, :3])
    )
    arrays["reached"]["nominal"] = (np.ones(n_targets, bool), r0)
    cals: dict[str, tuple[Calibration, dict[str, Any]]] = {}
    for name in calib_models.models_for(robot):
        cal = identify(
            calib_models.make_model(name, robot), q_cal, meas[:, :3, 3], meas[:, :3, :3],
            sigma_pos=sp, sigma_rot=sr, tool_T=tool_T,
        )  # fmt: skip
        comp = compensate(cal, targets, q_prog)
        ok = comp.ok
        r = reached(comp.q[ok])
        out["errors"][name] = public_stats(
            pose_error_stats(r, targets[ok, :3, 3], targets[ok, :3, :3])
        )
        out["floor"][name] = _floor(cal, q_cal, meas, true, comp.q[ok])
        # the model's own position residual at the solved joints (the solve's accuracy)
        out.setdefault("model_residual_at_solution_mm", {})[name] = (
            float(np.nanmax(comp.position_error[ok]) * 1e3) if ok.any() else math.nan
        )
        out["skipped"][name] = [s for s in comp.reasons if s]
        out["calibration"][name] = {
            "parameters": len(cal.x),
            "iterations": cal.iterations,
            "rejected_rows": [x.index for x in cal.robust.rejected] if cal.robust else [],
            "largest_joint_correction_deg": float(
                np.degrees(np.abs(comp.q[ok] - comp.q_nominal[ok]).max())
            ),
        }
        arrays["reached"][name] = (ok, r)
        cals[name] = (cal, out["floor"][name])
    if robot.has_loop and all(name in cals for name in PAYLOAD_MODELS):
        out["payload"] = _payload_case(camp, physics, cals, targets, q_prog, q_cal, meas, true)
    comp_model = rigid_model(robot) + "+compliance"
    k = ALIAS[comp_model]
    e4 = out["errors"][comp_model]["position_mm"]["mean"]
    f4 = out["floor"][comp_model]["position_mm"]["mean"]
    out["must_show"] = {
        f"model {k} mean position error after compensation [mm]": e4,
        f"model {k} noise-only floor [mm]": f4,
        "ratio to floor": e4 / f4,
        "within 2x the floor": bool(e4 <= 2 * f4),
        "nominal mean position error [mm]": out["errors"]["nominal"]["position_mm"]["mean"],
    }
    return out, arrays


def _heavy_twin(
    camp: TwinCampaign, physics: Physics
) -> tuple[Callable[[np.ndarray], np.ndarray], dict[str, float], float]:
    """The campaign's true robot carrying PAYLOAD_TOOL_KG at the probe frame (same errors):
    where its probe goes (tracker frame) at joints q, the stiffness of the joints its weight
    deflects (joint link -> Nm/rad) and the payload it was calibrated with [kg]. A `[[loops]]`
    twin's (its springs and probe mass read from its MuJoCo model), else the testbed's."""
    base_T = camp.tracker.base_T
    if camp.physics is None:  # a [[loops]] twin: its own masses and springs
        from testbed.double_loop_model import DoubleLoopSolver, build_double_loop_twin

        twin = camp.source
        m = twin.model
        heavy = build_double_loop_twin(camp.robot, camp.errors, gravity=True,
                                       tool_T=camp.tool_T, payload_kg=PAYLOAD_TOOL_KG)  # fmt: skip
        loops = DoubleLoopSolver(heavy)
        k = {j.removeprefix("joint_"): float(m.jnt_stiffness[m.joint(j).id]) for j in twin.springs}
        return (
            (lambda q: base_T @ loops.solve(q).probe_T),
            k,
            float(m.body_mass[m.body("probe").id]),
        )
    sim = camp.source
    solver = EquilibriumSolver(build_true_robot(
        sim.true.robot, sim.true.errors, dataclasses.replace(physics, payload_kg=PAYLOAD_TOOL_KG),
        sim.true.tool_T,
    ))  # fmt: skip
    springs = [j.removeprefix("joint_") for j in layout(sim.true.robot).springs]
    stiffness = dict(zip(springs, (physics.stiffness_2, physics.stiffness_2p), strict=True))
    return (lambda q: base_T @ solver.solve(q).probe_T), stiffness, physics.payload_kg


def _payload_case(
    camp: TwinCampaign, physics: Physics, cals: dict[str, tuple[Calibration, dict[str, Any]]],
    targets: np.ndarray, q_prog: np.ndarray, q_cal: np.ndarray, meas: np.ndarray,
    true: np.ndarray,
) -> dict[str, Any]:  # fmt: skip
    """Models 4 and 5 calibrated with the probe, the testbed then carrying PAYLOAD_TOOL_KG:
    true errors with payload-aware and naive compensation, and Model 5's floor there."""
    reach, stiffness, calibration_kg = _heavy_twin(camp, physics)
    out: dict[str, Any] = {"tool_kg": PAYLOAD_TOOL_KG, "calibration_kg": calibration_kg}
    for name in PAYLOAD_MODELS:
        cal, _ = cals[name]
        aware, left = with_payload(
            cal, Payload(PAYLOAD_TOOL_KG), Payload(calibration_kg), stiffness
        )
        row: dict[str, Any] = {"unexpressed_rad": left}
        for case, c in (("aware", aware), ("naive", cal)):
            comp = compensate(c, targets, q_prog)
            ok = comp.ok
            reached = reach(comp.q[ok])
            row[case] = public_stats(pose_error_stats(reached, targets[ok, :3, 3],
                                                      targets[ok, :3, :3]))  # fmt: skip
            if case == "aware":
                row["floor"] = _floor(cal, q_cal, meas, true, comp.q[ok])
        out[name] = row
    m5 = out["parallelogram+gravity"]
    e, f = m5["aware"]["position_mm"]["mean"], m5["floor"]["position_mm"]["mean"]
    out["must_show"] = {
        "model 5 mean position error, payload-aware [mm]": e,
        "model 5 mean position error, naive [mm]": m5["naive"]["position_mm"]["mean"],
        "model 5 noise-only floor [mm]": f,
        "aware ratio to floor": e / f,
        "within 1.5x the floor": bool(e <= 1.5 * f),
    }
    return out


def _own_physics(robot: Robot) -> dict[str, Any]:
    """A `[[loops]]` twin's masses and springs (its own: `testbed.double_loop_model`)."""
    from testbed.double_loop_model import KG_PER_M, PROBE_KG, SPRING

    p = robot.loop
    return {
        "twin": "testbed.double_loop_model",
        "kg_per_m_of_link": KG_PER_M,
        "springs_Nm_per_rad": {p.upper_arm: SPRING, p.crank: SPRING},
        "payload_kg": PROBE_KG,
    }


def _masses(physics: dict[str, Any], robot: Robot) -> str:
    """The twin's masses the summary names: a plain arm's by link, a loop robot's wrist (the
    three links after the forearm, as `testbed.model_build.build_spec` gives them `wrist_kg`)."""
    if "kg_per_m_of_link" in physics:  # a [[loops]] twin's own
        springs = ", ".join(f"{k} {v:.3g}" for k, v in physics["springs_Nm_per_rad"].items())
        return f"{physics['kg_per_m_of_link']:g} kg per metre of link, springs [Nm/rad] {springs}"
    if not robot.has_loop:
        links = ", ".join(f"{n} {m:g}" for n, m in physics.get("link_kg", {}).items())
        return f"link masses [kg] {links or 'the defaults'}"
    names = [lk.name for lk in robot.chain_links(tool=True)]
    wrist = names[names.index(robot.loop.lever) + 2 :][:3]
    return (
        f"wrist masses (links {', '.join(wrist)}) "
        f"{', '.join(f'{m:g}' for m in physics['wrist_kg'])} kg"
    )


def _summary(res: dict[str, Any], seed: int, robot: Robot | None = None) -> list[str]:
    robot = robot or load_robot()
    paper_robot = robot.name == load_robot().name
    comp_model = rigid_model(robot) + "+compliance"
    k = ALIAS[comp_model]
    lines = [
        f"# Compensation in the loop (seed {seed})" + ("" if paper_robot else f": {robot.title}"),
        "",
        f"{N_CALIBRATION} calibration poses, {res['n_targets']} new targets; true probe errors "
        "of the testbed at the commanded joints against the targets (no tracker noise). Testbed "
        f"{_masses(res['physics'], robot)}, payload {res['physics']['payload_kg']:g} kg.",
        "",
        "| model | mean p [mm] | std p | max p | mean o [deg] | std o | max o | floor p [mm] "
        "| skipped |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, st in res["errors"].items():
        p, o = st["position_mm"], st["orientation_deg"]
        fl = res["floor"].get(name)
        lines.append(
            f"| {name} | {p['mean']:.4f} | {p['std']:.4f} | {p['max']:.4f} | {o['mean']:.5f} | "
            f"{o['std']:.5f} | {o['max']:.5f} | "
            + (f"{fl['position_mm']['mean']:.4f}" if fl else "")
            + f" | {len(res['skipped'].get(name, []))} |"
        )
    ms = res["must_show"]
    e4 = ms[f"model {k} mean position error after compensation [mm]"]
    lines += [
        "",
        f"Model {k} after compensation: {e4:.4f}"
        f" mm, {ms['ratio to floor']:.2f}x its noise-only floor "
        f"({ms[f'model {k} noise-only floor [mm]']:.4f} mm); nominal before: "
        f"{ms['nominal mean position error [mm]']:.3f} mm.",
    ]
    if robot.extra_loops:
        n_axes = len(robot.joints)
        lines += [
            "",
            f"The loops keep the flange level: {n_axes} axes set the position and the turn "
            "about the vertical, not the flange's tilt, so the orientation errors are the "
            "tilt the true robot's errors give it (no compensation can remove it).",
        ]
    pl = res.get("payload")
    if pl:
        lines += [
            "",
            f"Payload case: calibrated with {pl['calibration_kg']:g} kg, the testbed then "
            f"carries {pl['tool_kg']:g} kg; mean / max true position error [mm]:",
            "",
            "| model | payload-aware compensation | naive (calibration payload) | floor p [mm] |",
            "|---|---:|---:|---:|",
        ]
        for name in ("parallelogram+compliance", "parallelogram+gravity"):
            row = pl[name]
            a, b = row["aware"]["position_mm"], row["naive"]["position_mm"]
            lines.append(
                f"| {name} | {a['mean']:.4f} / {a['max']:.4f} | {b['mean']:.4f} / "
                f"{b['max']:.4f} | {row['floor']['position_mm']['mean']:.4f} |"
            )
        pm = pl["must_show"]
        lines += [
            "",
            f"Model 5 with the payload-aware compensation: {pm['aware ratio to floor']:.2f}x "
            "its noise-only floor.",
        ]
    elif not robot.has_loop:
        lines += [
            "",
            f"No payload case: {robot.title} has no loop, and a payload change needs a loop "
            "model with gravity-aware deflections (4 or 5, `calib.use.compensation.with_payload`).",
        ]
    return lines


@register(
    "compensation",
    "calibrate, compensate 200 new targets, command the testbed",
    options=("robot", "n_targets", "wrist_kg", "payload_kg"),
)
def compensation(ctx: RunContext) -> None:
    robot = robot_option(ctx, loops=True)
    physics = physics_from_options(ctx.options, robot)
    n_targets = ctx.option("n_targets", N_TARGETS, int, minimum=1)
    ctx.progress(f"calibrating and compensating ({robot.title})")
    res, arrays = run(ctx.seed, n_targets, physics, robot)
    ctx.results.update(res)
    ctx.summary.extend(_summary(res, ctx.seed, robot))
    _record(ctx, arrays)


def _record(ctx: RunContext, arrays: dict[str, Any]) -> None:
    """The recording: the true robot (its MJCF geometry) at each target's nominal joints on
    the `pose` timeline, the tracker, the targets, where each model's compensated joints took
    the testbed with magnified errors (one scale), per-target errors, a legend."""
    rec = ctx.rec
    inv = np.linalg.inv(arrays["base_T"])  # draw in the robot's base frame
    targets = (inv @ arrays["targets"])[:, :3, 3]
    tracker = inv[:3, 3]
    log_mujoco_robot(rec, "robot/geometry", arrays["model"], arrays["qpos"])
    log_points(rec, "tracker", tracker[None, :], TRACKER_COLOR, 0.1, ["laser tracker"])
    log_points(rec, "targets", targets, (255, 255, 255), 0.01)
    arrows: dict[str, str] = {}  # model -> magnification, "x500" (one for all models)
    reached = {n: (ok, (inv @ r)[:, :3, 3]) for n, (ok, r) in arrays["reached"].items()}
    scale = common_magnification(
        {n: p - targets[ok] for n, (ok, p) in reached.items()}, target=ARROW_TARGET
    )
    # a camera back far enough for the narrow 3D view to hold the targets and the tracker
    eye = frame_scene(np.vstack([targets, tracker[None, :]]), tracker, distance=0.9)
    step = float(eye["step"])
    log_scale_bar(rec, "legend/scale_bar", eye["legend_at"] - [0.0, 0.0, 3.5 * step], scale)
    for name, (ok, p) in reached.items():
        ent, color = entity_name(name), model_color(name)
        legend = [
            ("laser tracker", TRACKER_COLOR),
            ("targets", (255, 255, 255)),
            (f"{name}: reached; arrows x{scale}", color),
        ]
        log_legend_points(rec, f"legend/points/{ent}", eye["legend_at"], legend, step=step)
        log_points(rec, f"reached/{ent}", p, color, 0.006)
        arrows[name] = log_error_vectors(
            rec, f"compensation_error/{ent}", targets[ok], p - targets[ok], color, scale=scale
        ).rpartition("/")[2]
        log_per_pose(
            rec, f"target_error_mm/{ent}", np.linalg.norm(p - targets[ok], axis=1) * 1e3,
            name, color,
        )  # fmt: skip
    log_markdown(rec, "summary", "\n".join(ctx.summary))
    entries = [
        ("laser tracker", TRACKER_COLOR, "`tracker`"),
        ("the targets", (255, 255, 255), "`targets`"),
    ]
    entries += [
        (
            n,
            model_color(n),
            f"where the testbed went; arrows target -> reached {arrows[n]}; "
            "its line in the per-target errors",
        )
        for n in arrows
    ]
    entries += [
        ("the true robot (its MJCF's geom colours) at the current target's nominal joints", c,
         "`robot/geometry`")
        for c in robot_colors(arrays["model"])
    ]  # fmt: skip
    log_markdown(
        rec,
        "legend/colours",
        legend_markdown("What each colour is", entries)
        + f"\n\nEvery model's arrows are magnified {arrows[next(iter(arrows))]} (one scale). "
        "The robot follows the `pose` timeline: the cursor of the per-target errors.",
    )
    calibrated_errors_mm = [
        np.linalg.norm(p - targets[ok], axis=1) * 1e3
        for n, (ok, p) in reached.items()
        if n != "nominal" and ok.any()
    ]
    calibrated_max_mm = max((float(e.max()) for e in calibrated_errors_mm), default=1.0)
    rec.send_blueprint(
        _blueprint(arrows, (tuple(eye["position"]), tuple(eye["target"])), calibrated_max_mm)
    )


def _blueprint(
    arrows: dict[str, str],
    eye: tuple[tuple[float, ...], tuple[float, ...]],
    calibrated_max_mm: float,
) -> rrb.Blueprint:
    """One 3D tab per model (the robot, the tracker, targets, where the testbed went,
    magnified errors; a camera `eye` = (position, look target) framing them and the tracker),
    the summary and legend, and the per-target errors of the calibrated models, whose y axis
    reaches 1.7x their largest error (`calibrated_max_mm`) so that the legend in the top
    right corner sits above the data instead of on it."""
    models = list(arrows)
    tabs = [
        rrb.Spatial3DView(
            name=f"{name}: errors {arrows[name]}",
            origin="/",
            contents=[
                "/robot/**",
                "/tracker",
                "/targets",
                f"/reached/{entity_name(name)}",
                f"/compensation_error/{entity_name(name)}/**",
                f"/legend/points/{entity_name(name)}",
                "/legend/scale_bar",
            ],
            eye_controls=rrb.EyeControls3D(position=eye[0], look_target=eye[1], eye_up=(0, 0, 1)),
        )
        for name in models
    ]
    calibrated = [m for m in models if m != "nominal"]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(*tabs, active_tab=len(tabs) - 2 if len(tabs) > 1 else 0),
            rrb.Vertical(
                rrb.Tabs(
                    rrb.TextDocumentView(origin="/summary", name="summary"),
                    rrb.TextDocumentView(origin="/legend/colours", name="colours"),
                ),
                rrb.TimeSeriesView(
                    name="true error per target [mm], calibrated models",
                    origin="/target_error_mm",
                    contents=[f"/target_error_mm/{entity_name(m)}" for m in calibrated],
                    axis_y=rrb.ScalarAxis(range=(0.0, 1.7 * calibrated_max_mm)),
                    plot_legend=rrb.PlotLegend(corner="RightTop"),
                ),
                row_shares=[2, 3],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=True,
    )

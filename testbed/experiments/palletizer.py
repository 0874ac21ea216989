"""Table IV for a robot with loops beyond the parallelogram (a palletizer, issue 28).

`h4 run table4 --robot abb_irb460` comes here (`testbed.experiments.table4.table4`): the true
robot is the palletizer's MuJoCo twin (`testbed.double_loop_model`: every loop closed by a
connect equality, springs at axes 2 and 3, gravity on), with seeded errors of the sizes of the
`realistic` preset (REALISTIC_SIGMA) on every parameter the twin carries (the loops' links in
their plane only: a hinge loop cannot carry a tilt), the static equilibrium solved exactly
(`static_poses`), a laser tracker with 0.05 mm / 0.01 deg noise. 90 calibration and 90
held-out configurations; each model fitted on the first and evaluated on the second, against
the noisy measurements (`validation`) and the noise-free poses (`validation_true`), and each
with its noise-only floor (`testbed.experiments.campaign.FLOOR_DEFINITION`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from calib.fit import models as calib_models
from calib.fit.evaluation import pose_error_stats, public_stats
from calib.fit.identify import Calibration, identify
from calib.robot.description import Robot
from calib.robot.sampling import random_configurations
from testbed.double_loop_model import build_double_loop_twin, static_poses
from testbed.experiments.campaign import (
    FLOOR_DEFINITION,
    N_CALIBRATION,
    N_VALIDATION,
    NOISE_DEG,
    NOISE_MM,
)
from testbed.experiments.runner import RunContext
from testbed.model import default_tool_T
from testbed.parameters import double_loop_errors as true_errors
from testbed.tracker import place_tracker

MODELS = calib_models.MODELS[:5]  # serial, parallelogram, their compliance, the gravity form


@dataclass(frozen=True)
class PalletCampaign:
    """One campaign: joints, noisy and noise-free measured poses (tracker frame), the split,
    the true errors and the springs' deflections."""

    q: np.ndarray
    measured: np.ndarray
    true: np.ndarray
    cal: np.ndarray
    val: np.ndarray
    errors: dict[str, float]
    deflection: np.ndarray
    base_T: np.ndarray | None = None  # the tracker's (tracker from base)
    twin: Any = None  # the true robot (testbed.double_loop_model.DoubleLoopTwin)


def pallet_campaign(robot: Robot, seed: int, gravity: bool = True) -> PalletCampaign:
    """Simulate the campaign (seeded streams: errors, tracker, configurations, noise)."""
    rng_err, rng_tracker, rng_q, rng_noise = np.random.default_rng(seed).spawn(4)
    errors = true_errors(robot, rng_err)
    twin = build_double_loop_twin(robot, errors, gravity=gravity)
    n = N_CALIBRATION + N_VALIDATION
    q = random_configurations(robot, n, rng_q)
    probe, deflection = static_poses(twin, q)
    tracker = place_tracker(rng_tracker, noise_mm=NOISE_MM, noise_deg=NOISE_DEG)
    m = tracker.measure(probe, rng_noise)
    cal = np.arange(n) < N_CALIBRATION
    return PalletCampaign(q, m.poses, m.true, cal, ~cal, errors, deflection, tracker.base_T, twin)


def fit(name: str, camp: PalletCampaign, robot: Robot) -> Calibration:
    """Model `name` fitted on the calibration rows ("nominal": registration only), the probe's
    nominal offset from the flange given (the adapter's drawing, `default_tool_T`): a flange
    the loops keep level cannot tell the probe's height from the base's at first order, and a
    wrong split (the registration's) is seen at second order through the loops' tilts, where
    no parameter of the model can take it (docs/palletizers.md)."""
    model = calib_models.make_model("serial" if name == "nominal" else name, robot)
    m = camp.measured[camp.cal]
    return identify(
        model, camp.q[camp.cal], m[:, :3, 3], m[:, :3, :3],
        tool_T=None if name == "nominal" else default_tool_T(),
        sigma_pos=NOISE_MM * 1e-3, sigma_rot=math.radians(NOISE_DEG),
        max_iterations=0 if name == "nominal" else 50,
    )  # fmt: skip


def noise_floor(calibration: Calibration, camp: PalletCampaign) -> dict[str, Any]:
    """FLOOR_DEFINITION (as `testbed.experiments.campaign.noise_floor`), refitted in the first
    fit's frames (the probe's offset given, as `fit`)."""
    q_cal, q_val = camp.q[camp.cal], camp.q[camp.val]
    pred_cal, pred_val = calibration.predict(q_cal), calibration.predict(q_val)
    meas, true = camp.measured[camp.cal], camp.true[camp.cal]
    positions = pred_cal[:, :3, 3] + (meas[:, :3, 3] - true[:, :3, 3])
    rotations = meas[:, :3, :3] @ np.swapaxes(true[:, :3, :3], -1, -2) @ pred_cal[:, :3, :3]
    refit = identify(
        calibration.model, q_cal, positions, rotations, tool_T=calibration.tool_T,
        sigma_pos=calibration.sigma_pos, sigma_rot=calibration.sigma_rot,
    )  # fmt: skip
    return pose_error_stats(refit.predict(q_val), pred_val[:, :3, 3], pred_val[:, :3, :3])


def study(camp: PalletCampaign, robot: Robot, progress: Any = None) -> dict[str, dict[str, Any]]:
    """Each model's errors (calibration, validation, validation_true) and its noise floor."""
    out: dict[str, dict[str, Any]] = {}
    for name in ("nominal", *MODELS):
        if progress is not None:
            progress(f"fitting {name}")
        cal = fit(name, camp, robot)
        mc, mv, tv = camp.measured[camp.cal], camp.measured[camp.val], camp.true[camp.val]
        pred = cal.predict(camp.q[camp.val])
        out[name] = {
            "calibration": cal,
            "on_calibration": pose_error_stats(
                cal.predict(camp.q[camp.cal]), mc[:, :3, 3], mc[:, :3, :3]
            ),
            "validation": pose_error_stats(pred, mv[:, :3, 3], mv[:, :3, :3]),
            "validation_true": pose_error_stats(pred, tv[:, :3, 3], tv[:, :3, :3]),
            "floor": None if name == "nominal" else noise_floor(cal, camp),
        }
    return out


def _mean(stats: dict[str, Any]) -> float:
    return float(stats["position_mm"]["mean"])


def must_show(res: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Issue 28's numbers: the double loop's held-out error (noise-free) against the serial
    chain's, rigid and with compliance; the gravity form against its noise floor."""
    vt = {n: _mean(r["validation_true"]) for n, r in res.items()}
    floor = {n: _mean(r["floor"]) for n, r in res.items() if r["floor"] is not None}
    g = "parallelogram+gravity"
    return {
        "serial_over_double_loop": vt["serial"] / vt["parallelogram"],
        "serial_compliance_over_double_loop_compliance": vt["serial+compliance"]
        / vt["parallelogram+compliance"],
        "serial_over_double_loop_gravity": vt["serial"] / vt[g],
        "gravity_form_over_floor": vt[g] / floor[g],
    }


def palletizer_table4(ctx: RunContext, robot: Robot) -> None:
    """`h4 run table4 --robot <palletizer>`: results.json, summary.md and the recording."""
    ctx.progress(
        f"simulating {N_CALIBRATION} + {N_VALIDATION} configurations of {robot.title} on its "
        f"double-loop twin (seed {ctx.seed}; gravity on; tracker {NOISE_MM} mm, {NOISE_DEG} deg)"
    )
    camp = pallet_campaign(robot, ctx.seed)
    res = study(camp, robot, ctx.progress)
    shows = must_show(res)

    def stats_of(which: str) -> dict[str, Any]:
        return {n: public_stats(r[which]) for n, r in res.items() if r[which] is not None}

    ctx.results = {
        "seed": ctx.seed,
        "robot": robot.name,
        "poses": {"calibration": int(camp.cal.sum()), "validation": int(camp.val.sum())},
        "tracker_noise": {"mm": NOISE_MM, "deg": NOISE_DEG},
        "models": list(MODELS),
        "parameters": {n: len(res[n]["calibration"].model.parameters) for n in MODELS},
        "calibration": stats_of("on_calibration"),
        "validation": stats_of("validation"),
        "validation_true": stats_of("validation_true"),
        "noise_floor": stats_of("floor"),
        "must_show": shows,
        "deflection_max_urad": [float(v) for v in np.abs(camp.deflection).max(axis=0) * 1e6],
        "iterations": {n: r["calibration"].iterations for n, r in res.items()},
        "floor_definition": FLOOR_DEFINITION,
    }
    ctx.summary = _summary(ctx.seed, robot, res, shows, camp)
    from testbed.experiments.palletizer_recording import record_palletizer

    record_palletizer(ctx, robot, camp, res)


def _summary(
    seed: int, robot: Robot, res: dict[str, dict[str, Any]], shows: dict[str, Any],
    camp: PalletCampaign,
) -> list[str]:  # fmt: skip
    lines = [
        f"# Table IV on the {robot.title} twin (seed {seed})",
        "",
        f"{int(camp.cal.sum())} calibration and {int(camp.val.sum())} held-out configurations; "
        f"tracker noise {NOISE_MM} mm, {NOISE_DEG} deg; gravity on (springs at axes 2 and 3 "
        f"deflect up to {np.abs(camp.deflection).max() * 1e6:.0f} urad).",
        "",
        "| model | parameters | held-out mean p [mm] (noisy) | (noise-free) | noise floor [mm] |",
        "|---|---|---|---|---|",
    ]
    for name, r in res.items():
        floor = "" if r["floor"] is None else f"{_mean(r['floor']):.4f}"
        npar = len(r["calibration"].model.parameters) if name != "nominal" else 0
        lines.append(
            f"| {name} | {npar} | {_mean(r['validation']):.4f} | "
            f"{_mean(r['validation_true']):.4f} | {floor} |"
        )
    lines += [
        "",
        f"- serial / double loop (rigid, noise-free held-out): "
        f"{shows['serial_over_double_loop']:.2f}x",
        f"- serial+compliance / double loop+compliance: "
        f"{shows['serial_compliance_over_double_loop_compliance']:.2f}x",
        f"- serial / double loop+gravity: {shows['serial_over_double_loop_gravity']:.2f}x",
        f"- double loop+gravity / its noise floor: {shows['gravity_form_over_floor']:.3f}",
    ]
    return lines

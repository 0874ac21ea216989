"""ISO 9283 pose accuracy and repeatability on the testbed, before and after calibration.

The test cube (clause 6.2, `calib.use.iso9283.cube_poses`): edges along the base frame's axes,
centred where the workspace is most used (on one of the five calibration-campaign poses
nearest their median probe position: the campaign samples the working volume facing the
tracker), at that pose's orientation, with the largest edge for which every corner and P1-P5
can be reached at that orientation (bisection, the nominal model's inverse kinematics within
the joint limits and away from the loop's singularity); of the five, the largest cube.

Each model (nominal = the nominal geometry with registered base and tool; then every model
of table4 fitted on the same campaign) turns P1-P5 into joints (`calib.use.compensation`); the
testbed's static equilibrium (gravity and compliance on) gives where the robot goes. Each of
`cycles` cycles visits P1 -> P5 in order; every visit is approached from the same side, and the
testbed (static, no backlash) has no approach-direction effect. The robot's own repeatability
is simulated as a Gaussian position scatter per visit whose ISO RP is `repeatability_mm`
(sigma per axis = RP / (2 sqrt(2/pi) + 3 sqrt(3 - 8/pi)), the mean + 3 std of a 3-D
Gaussian's radius); the tracker measures each visit with `tracker_noise_mm` (an ISO
instrument's uncertainty is small against the figures). AP, RP and APa/b/c per pose from
`calib.use.iso9283.pose_figures`, with the command pose the target in the tracker frame.

Beside the figures, what judges them against table4 (README, "ISO 9283 on the testbed"): the
noise-free AP (the true equilibrium at each model's joints against the command), the band in
which the cycles' scatter leaves the AP factor around the noise-free one (`factor_scatter`),
and the noise-free factor over cubes of the same edge placed on every calibration pose
(`placement_study`): a factor over five neighbouring poses is a property of where they are.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.robot.description import Robot
from calib.use.compensation import compensate
from calib.use.iso9283 import (
    POSE_IDS,
    PoseFigures,
    cube_poses,
    figures_table_markdown,
    mean_ap_draws,
    pose_figures,
)
from testbed.experiments.campaign import ModelResult
from testbed.experiments.runner import RunContext, register, robot_option
from testbed.experiments.twins import StudiedCampaign, studied_campaign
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
    log_points,
    log_scale_bar,
    model_color,
    robot_colors,
)
from testbed.tracker import Tracker

CYCLES = 30
REPEATABILITY_MM = 0.03
TRACKER_NOISE_MM = 0.001
TRACKER_NOISE_DEG = 0.0001
DRAWS = 20000  # Monte Carlo draws of the 30 cycles, for the AP factor's expected scatter
FACTOR_BAND = 99.9  # [%] the band of that scatter the AP factor must fall in
# the ISO RP of an isotropic 3-D Gaussian scatter, in units of its per-axis sigma
RP_PER_SIGMA = 2.0 * math.sqrt(2.0 / math.pi) + 3.0 * math.sqrt(3.0 - 8.0 / math.pi)


def _float_option(ctx: RunContext, name: str, default: float) -> float:
    v = ctx.options.get(name, default)
    try:
        f = float(v)
    except (TypeError, ValueError):
        f = math.nan
    if not (math.isfinite(f) and f >= 0):
        raise CalibError(f"experiment iso9283: option {name}={v!r}: expected a number >= 0")
    return f


def _reachable(cal: Calibration, targets: np.ndarray, q_start: np.ndarray) -> np.ndarray | None:
    """Joints reaching every target (tracker frame) with `cal`, or None."""
    comp = compensate(cal, targets, np.repeat(q_start[None, :], len(targets), axis=0))
    return comp.q if bool(comp.ok.all()) else None


def place_cube(
    nominal: Calibration, q: np.ndarray, candidates: int = 5, steps: int = 14
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The test cube (base frame), the probe orientation (3x3, base frame) and the seed joints,
    from the campaign's configurations `q`: centred on one of the `candidates` campaign poses
    nearest the median probe position (the most-used part of the workspace), at that pose's
    orientation, with the largest edge reachable (bisection); the candidate with the largest
    (the first of equals).

    The candidates' bisections run side by side, each step one `compensate` of every live
    candidate's cube (`_cubes_reachable`: its rows are solved independently, so each
    candidate sees what a call of its own would give, in a fraction of the time). A candidate
    whose upper bound is at most another's reached edge is dropped: its final edge stays
    below its upper bound, so it could not be the largest."""
    inv = np.linalg.inv(nominal.base_T)
    poses = inv @ nominal.predict(q)  # the nominal model's probe poses in the base frame
    median = np.median(poses[:, :3, 3], axis=0)
    order = np.argsort(np.linalg.norm(poses[:, :3, 3] - median, axis=1))[:candidates]
    lo = np.zeros(order.size)
    hi = np.full(order.size, float(np.ptp(poses[:, :3, 3], axis=0).min()))
    live = np.ones(order.size, bool)
    for _ in range(steps):
        live &= hi > lo.max()
        k = np.flatnonzero(live)
        mid = 0.5 * (lo[k] + hi[k])
        ok = _cubes_reachable(nominal, poses[order[k]], mid, q[order[k]])
        lo[k[ok]] = mid[ok]
        hi[k[~ok]] = mid[~ok]
    best = int(np.argmax(lo))  # the first of equals, as the candidates are ordered
    if lo[best] <= 0.0:
        raise CalibError("experiment iso9283: no test cube is reachable at the workspace centre")
    k = order[best]
    return cube_poses(poses[k, :3, 3], lo[best]), poses[k, :3, :3], q[k]


def _cubes_reachable(
    nominal: Calibration, poses: np.ndarray, edges: np.ndarray, q0: np.ndarray
) -> np.ndarray:
    """(C,) whether the nominal model reaches every corner and P1-P5 of each cube of edge
    `edges[c]` centred on `poses[c]` (base frame) at its orientation, from joints `q0[c]`:
    one `compensate` of all the cubes' points."""
    T = []
    for pose, edge in zip(poses, edges, strict=True):
        cube = cube_poses(pose[:3, 3], float(edge))
        pts = np.vstack([cube["corners"], cube["poses"]])
        Tc = np.tile(np.eye(4), (len(pts), 1, 1))
        Tc[:, :3, :3] = pose[:3, :3]
        Tc[:, :3, 3] = pts
        T.append(nominal.base_T @ Tc)
    n = len(T[0])  # points per cube
    comp = compensate(nominal, np.concatenate(T), np.repeat(q0, n, axis=0))
    return np.asarray(comp.ok.reshape(len(edges), n).all(axis=1))


def _cycles(
    reached: np.ndarray, cycles: int, sigma: float, tracker: Tracker, rng: np.random.Generator
) -> np.ndarray:
    """(5, cycles, 4, 4) measured poses (tracker frame) of the visits: cycle by cycle, P1..P5,
    each visit the equilibrium pose plus the robot's scatter, then the tracker's noise."""
    out = np.empty((len(reached), cycles, 4, 4))
    for c in range(cycles):
        T = reached.copy()
        T[:, :3, 3] += rng.normal(0.0, sigma, (len(reached), 3))
        out[:, c] = tracker.measure(T, rng).poses
    return out


def run(
    seed: int,
    robot: Robot,
    cycles: int = CYCLES,
    repeatability_mm: float = REPEATABILITY_MM,
    tracker_noise_mm: float = TRACKER_NOISE_MM,
    progress: Any = print,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """results.json's numbers and the recording's arrays."""
    progress(f"campaign and fits of {robot.title} (seed {seed}), as table4")
    camp = studied_campaign(seed, robot)
    res = camp.results
    nominal = res["nominal"].calibration
    progress("placing the test cube")
    cube, R, q0 = place_cube(nominal, camp.q[camp.cal])
    targets = np.tile(np.eye(4), (5, 1, 1))
    targets[:, :3, :3] = R
    targets[:, :3, 3] = cube["poses"]
    base_T = camp.base_T
    command = base_T @ targets  # the command poses in the tracker frame
    solver = camp.solver
    tracker = Tracker(base_T, noise_mm=tracker_noise_mm, noise_deg=TRACKER_NOISE_DEG)
    sigma = 1e-3 * repeatability_mm / RP_PER_SIGMA
    rng = np.random.default_rng([seed, 9283])
    out: dict[str, Any] = {
        "robot": robot.name,
        "cycles": cycles,
        "repeatability_mm": repeatability_mm,
        "tracker_noise_mm": tracker_noise_mm,
        "cube": {
            "centre_mm": (1e3 * cube["corners"].mean(axis=0)).tolist(),
            "edge_mm": float(1e3 * np.ptp(cube["corners"][:, 0])),
            "poses_mm": (1e3 * cube["poses"]).tolist(),
            "frame": "robot base",
        },
        "models": {},
        "mean_AP_mm": {},
        "mean_RP_mm": {},
        "table4_factor": {},
        "noise_free_AP_mm": {},
    }
    arrays: dict[str, Any] = {
        "cube": cube,
        "base_T": base_T,
        "clusters": {},
        "command": command,
        "joints": {},
        "true": camp.true,
    }
    bias: dict[str, np.ndarray] = {}
    for name, r in res.items():
        progress(f"{name}: {cycles} cycles of P1-P5")
        q = _reachable(r.calibration, command, q0)
        if q is None:
            raise CalibError(f"experiment iso9283: model {name} cannot reach P1-P5")
        eq = solver.solve(q)
        # where the robot goes, noise-free, against the command: the AP without any scatter
        bias[name] = (base_T @ eq.probe_T)[:, :3, 3] - command[:, :3, 3]
        meas = _cycles(eq.probe_T, cycles, sigma, tracker, rng)
        figs: dict[str, PoseFigures] = {
            pid: pose_figures(meas[k], command[k], pid) for k, pid in enumerate(POSE_IDS)
        }
        out["models"][name] = {pid: f.to_dict() for pid, f in figs.items()}
        for k, pid in enumerate(POSE_IDS):
            out["models"][name][pid]["noise_free_AP_mm"] = 1e3 * float(
                np.linalg.norm(bias[name][k])
            )
        out["mean_AP_mm"][name] = float(np.mean([1e3 * f.AP for f in figs.values()]))
        out["mean_RP_mm"][name] = float(np.mean([1e3 * f.RP for f in figs.values()]))
        out["noise_free_AP_mm"][name] = 1e3 * float(np.linalg.norm(bias[name], axis=1).mean())
        if name != "nominal":
            out["table4_factor"][name] = res["nominal"].mean() / r.mean()
        arrays["clusters"][name] = (np.linalg.inv(base_T) @ meas.reshape(-1, 4, 4))[:, :3, 3]
        arrays["joints"][name] = q
        arrays.setdefault("calibrations", {})[name] = r.calibration
        arrays.setdefault("qpos", eq.qpos[0])
    arrays["model"] = camp.model
    # the scatter 30 cycles leave on the barycentre: the robot's and the tracker's, per axis
    scatter = math.hypot(sigma, 1e-3 * tracker_noise_mm)
    out["factor_scatter"] = factor_scatter(bias, scatter, cycles, np.random.default_rng([seed, 30]))
    progress("the same factor at other placements of the cube")
    edge = float(np.ptp(cube["corners"][:, 0]))
    chosen = int(np.flatnonzero((camp.q[camp.cal] == q0).all(axis=1))[0])
    out["placements"] = placement_study(res, camp, edge, solver, out["table4_factor"], chosen)
    out["must_show"] = _must_show(out, repeatability_mm)
    return out, arrays


def factor_scatter(
    bias: dict[str, np.ndarray], sigma: float, cycles: int, rng: np.random.Generator
) -> dict[str, dict[str, float]]:
    """Per calibrated model: the noise-free AP factor (nominal / model mean AP with no scatter,
    from `bias`, (5, 3) [m] per model), the standard deviation of the AP factor that `cycles`
    cycles with a scatter `sigma` per axis [m] per visit give (`mean_ap_draws`) and its
    central FACTOR_BAND % interval."""
    ap = {n: mean_ap_draws(b, sigma, cycles, DRAWS, rng) for n, b in bias.items()}
    nf0 = float(np.linalg.norm(bias["nominal"], axis=1).mean())
    out: dict[str, dict[str, float]] = {}
    for n, b in bias.items():
        if n == "nominal":
            continue
        ratio = ap["nominal"] / ap[n]
        out[n] = {
            "noise_free_factor": nf0 / float(np.linalg.norm(b, axis=1).mean()),
            "std": float(ratio.std()),
            "low": float(np.percentile(ratio, 50 - FACTOR_BAND / 2)),
            "high": float(np.percentile(ratio, 50 + FACTOR_BAND / 2)),
        }
    return out


def placement_study(
    res: dict[str, ModelResult],
    camp: StudiedCampaign,
    edge: float,
    solver: Any,
    table4_factor: dict[str, float],
    chosen: int,
) -> dict[str, Any]:
    """How the noise-free AP factor depends on where the cube is: a cube of the same `edge`
    centred on each calibration pose at that pose's orientation (the chosen cube is one of
    them), kept where every model reaches P1-P5; per cube the noise-free mean AP of each
    model (as `run` computes it, without scatter). Per model: the factor's median, 5th and
    95th percentile over the cubes, the fraction of cubes where it reaches table4's factor,
    and the pooled factor (the nominal AP summed over all cubes over the model's); where the
    chosen cube (centred on calibration pose `chosen`) ranks among them (the fraction of cubes
    below it), for the nominal AP and each factor."""
    nominal = res["nominal"].calibration
    q_cal = camp.q[camp.cal]
    n = len(q_cal)
    poses = np.linalg.inv(nominal.base_T) @ nominal.predict(q_cal)  # base frame
    T = np.tile(np.eye(4), (n, 5, 1, 1))
    T[:, :, :3, :3] = poses[:, None, :3, :3]
    T[:, :, :3, 3] = [cube_poses(p, edge)["poses"] for p in poses[:, :3, 3]]
    command = (camp.base_T @ T).reshape(-1, 4, 4)
    start = np.repeat(q_cal, 5, axis=0)
    sols = {name: compensate(r.calibration, command, start) for name, r in res.items()}
    ok = np.all([s.ok.reshape(n, 5).all(axis=1) for s in sols.values()], axis=0)
    rows = np.repeat(ok, 5)
    ap: dict[str, np.ndarray] = {}
    for name, s in sols.items():
        eq = solver.solve(s.q[rows])
        d = (camp.base_T @ eq.probe_T)[:, :3, 3] - command[rows, :3, 3]
        ap[name] = np.linalg.norm(d, axis=1).reshape(-1, 5).mean(axis=1)
    median = np.median(poses[:, :3, 3], axis=0)
    dist = np.linalg.norm(poses[ok, :3, 3] - median, axis=1)
    a0 = ap["nominal"]
    j = int(np.searchsorted(np.flatnonzero(ok), chosen))
    factors: dict[str, dict[str, float]] = {}
    for name, a in ap.items():
        if name == "nominal":
            continue
        f = a0 / a
        factors[name] = {
            "median": float(np.median(f)),
            "p5": float(np.percentile(f, 5)),
            "p95": float(np.percentile(f, 95)),
            "at_least_table4": float(np.mean(f >= table4_factor[name])),
            "pooled": float(a0.sum() / a.sum()),
            "table4": table4_factor[name],
            "chosen_cube_rank": float(np.mean(f < f[j])),
            "chosen_cube_factor": float(f[j]),
        }
    return {
        "cubes": int(ok.sum()),
        "of": n,
        "edge_mm": 1e3 * edge,
        "nominal_AP_mm": {
            "median": 1e3 * float(np.median(a0)),
            "p5": 1e3 * float(np.percentile(a0, 5)),
            "p95": 1e3 * float(np.percentile(a0, 95)),
        },
        "chosen_cube_nominal_AP_rank": float(np.mean(a0 < a0[j])),
        "correlation_distance_from_median_vs_nominal_AP": float(np.corrcoef(dist, a0)[0, 1]),
        "factor": factors,
    }


def _must_show(out: dict[str, Any], repeatability_mm: float) -> dict[str, Any]:
    """The issue's ISO relations as this testbed can state them (README): RP recovers the
    simulated repeatability; the AP factor is the noise-free factor at P1-P5 up to the
    30 cycles' scatter; that factor is a property of the placement, whose spread over
    placements contains table4's factor; and (the issue's wording) AP factor >= table4's."""
    ap0 = out["mean_AP_mm"]["nominal"]
    return {
        "RP / simulated repeatability (mean over poses and models)": float(
            np.mean(list(out["mean_RP_mm"].values())) / repeatability_mm
        ),
        "AP factor within the 99.9% scatter of the cycles around the noise-free factor": {
            n: {
                "AP_factor": ap0 / out["mean_AP_mm"][n],
                **s,
                "z": (ap0 / out["mean_AP_mm"][n] - s["noise_free_factor"]) / s["std"],
                "holds": bool(s["low"] <= ap0 / out["mean_AP_mm"][n] <= s["high"]),
            }
            for n, s in out["factor_scatter"].items()
        },
        "table4 factor within the 5-95% spread of the factor over cube placements": {
            n: bool(f["p5"] <= f["table4"] <= f["p95"])
            for n, f in out["placements"]["factor"].items()
        },
        "AP after calibration below AP before": {
            n: bool(out["mean_AP_mm"][n] < ap0) for n in out["table4_factor"]
        },
        "AP factor (nominal / model) vs table4's validation factor": {
            n: {
                "AP_factor": ap0 / out["mean_AP_mm"][n],
                "table4_factor": f,
                "at_least": bool(ap0 / out["mean_AP_mm"][n] >= f),
            }
            for n, f in out["table4_factor"].items()
        },
    }


def _summary(res: dict[str, Any], seed: int) -> list[str]:
    cube = res["cube"]
    lines = [
        f"# ISO 9283 pose accuracy and repeatability: {res['robot']} (seed {seed})",
        "",
        f"Test cube: edge {cube['edge_mm']:.1f} mm, centre "
        f"({', '.join(f'{v:.1f}' for v in cube['centre_mm'])}) mm in the base frame; "
        f"{res['cycles']} cycles P1 -> P5; simulated robot repeatability (RP) "
        f"{res['repeatability_mm']} mm; tracker noise {res['tracker_noise_mm']} mm.",
        "",
        "| model | mean AP [mm] | noise-free AP [mm] | mean RP [mm] |",
        "|---|---:|---:|---:|",
    ]
    for name, ap in res["mean_AP_mm"].items():
        lines.append(
            f"| {name} | {ap:.4f} | {res['noise_free_AP_mm'][name]:.4f} | "
            f"{res['mean_RP_mm'][name]:.4f} |"
        )
    lines += [
        "",
        "AP factor (nominal AP / model AP) against the noise-free one (and the 99.9 % band "
        "the cycles' scatter leaves around it), table4's validation factor, and the "
        "noise-free factor over cube placements, median (5-95 %):",
        "",
        "| model | AP factor | noise-free (band) | table4 | placements |",
        "|---|---:|---:|---:|---:|",
    ]
    ap0 = res["mean_AP_mm"]["nominal"]
    for name, b in res["factor_scatter"].items():
        p = res["placements"]["factor"][name]
        lines.append(
            f"| {name} | {ap0 / res['mean_AP_mm'][name]:.2f} | "
            f"{b['noise_free_factor']:.2f} ({b['low']:.2f}-{b['high']:.2f}) | "
            f"{res['table4_factor'][name]:.2f} | "
            f"{p['median']:.1f} ({p['p5']:.1f}-{p['p95']:.1f}) |"
        )
    pl = res["placements"]
    lines += [
        "",
        f"Placements: {pl['cubes']} of {pl['of']} cubes of the same edge centred on the "
        "calibration poses (at their orientation) are reachable by every model; the factor "
        "above is noise-free. The chosen cube's nominal AP ranks "
        f"{pl['chosen_cube_nominal_AP_rank']:.2f} among them (fraction of cubes below it).",
    ]
    for name, figs in res["models"].items():
        lines += ["", f"## {name}", "", *_pose_table(figs)]
    return lines


def _pose_table(figs: dict[str, dict[str, Any]]) -> list[str]:
    lines = ["| pose | AP [mm] | RP [mm] | APa [deg] | APb [deg] | APc [deg] |",
             "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for pid, d in figs.items():
        lines.append(
            f"| {pid} | {d['AP_mm']:.4f} | {d['RP_mm']:.4f} | {d['APa_deg']:.5f} | "
            f"{d['APb_deg']:.5f} | {d['APc_deg']:.5f} |"
        )
    return lines


CUBE_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
              (0, 4), (1, 5), (2, 6), (3, 7)]  # fmt: skip


def _record(ctx: RunContext, arrays: dict[str, Any]) -> None:
    """The robot (its MJCF geometry) at P1, the tracker, the cube with P1-P5, and per model the
    attained poses of every cycle and the AP vectors (command -> barycentre), their deviation
    from the command magnified by one factor for every model (sub-millimetre clusters are
    invisible at the cube's scale), with a scale bar and a legend in the 3D view."""
    import rerun as rr

    rec = ctx.rec
    cube = arrays["cube"]
    inv = np.linalg.inv(arrays["base_T"])
    tracker = inv[:3, 3]
    log_mujoco_robot(rec, "robot/geometry", arrays["model"], arrays["qpos"])
    log_points(rec, "tracker", tracker[None, :], TRACKER_COLOR, 0.1, ["laser tracker"])
    c = cube["corners"]
    edges = rr.LineStrips3D(
        [[c[a], c[b]] for a, b in CUBE_EDGES], colors=[(180, 180, 180)], radii=0.002
    )
    rec.log("cube/edges", edges, static=True)
    p = cube["plane"]
    plane = rr.LineStrips3D([[*p, p[0]]], colors=[(120, 120, 255)], radii=0.002)
    rec.log("cube/diagonal_plane", plane, static=True)
    poses = cube["poses"]
    log_points(rec, "cube/poses", poses, (255, 255, 255), 0.004, list(POSE_IDS))
    command = (inv @ arrays["command"])[:, :3, 3]  # = poses, in the base frame the tracker saw
    bary = {n: pts.reshape(5, -1, 3).mean(axis=1) for n, pts in arrays["clusters"].items()}
    edge = float(np.ptp(c[:, 0]))
    scale = common_magnification({n: b - command for n, b in bary.items()}, target=0.25 * edge)
    overview = frame_scene(np.vstack([c, tracker[None, :]]), tracker, distance=1.2)
    close = _close_up(c, tracker)
    step = 0.08 * edge
    log_scale_bar(rec, "legend/scale_bar", close["legend_at"] - [0.0, 0.0, 9 * step], scale, 0.1)
    entries = [
        ("laser tracker", TRACKER_COLOR, "`tracker`"),
        ("the test cube and P1-P5 (the command poses)", (255, 255, 255), "`cube`"),
    ]
    legend_3d = [("laser tracker", TRACKER_COLOR), ("P1-P5, the command poses", (255, 255, 255))]
    for name, pts in arrays["clusters"].items():
        ent, color = entity_name(name), model_color(name)
        around = np.repeat(command, len(pts) // 5, axis=0)
        log_points(rec, f"attained/{ent}", around + scale * (pts - around), color, 0.003)
        log_error_vectors(
            rec, f"ap_vectors/{ent}", command, bary[name] - command, color, scale=scale
        )
        entries.append((name, color, f"attained poses of every cycle and AP arrows, x{scale}"))
        legend_3d.append((f"{name}: attained, AP x{scale}", color))
    log_legend_points(
        rec, "legend/points", close["legend_at"], legend_3d, step=step, radius=0.012 * edge
    )
    entries += [
        ("the true robot (its MJCF's geom colours) at P1, as the nominal model commands it", rgb,
         "`robot/geometry`")
        for rgb in robot_colors(arrays["model"])
    ]  # fmt: skip
    text = legend_markdown("What each colour is", entries) + (
        f"\n\nThe attained poses and the AP arrows (command -> barycentre of the 30 cycles) "
        f"are drawn at the command pose with their deviation magnified x{scale}, the same "
        "factor for every model; the white arrow in the scene is 0.1 mm at that scale."
    )
    log_markdown(rec, "legend/colours", text)
    log_markdown(rec, "summary", "\n".join(ctx.summary))
    rec.send_blueprint(_blueprint(scale, close, overview))


def _close_up(corners: np.ndarray, tracker: np.ndarray) -> dict[str, np.ndarray]:
    """A camera on the cube from the side of the base-tracker line, a little above, and a
    place for the 3D legend beside the cube, on the side away from the robot's base."""
    centre = corners.mean(axis=0)
    out = np.array([centre[0], centre[1], 0.0])
    out /= np.linalg.norm(out) or 1.0
    edge = float(np.ptp(corners[:, 0]))
    d = np.array([tracker[0], tracker[1], 0.0])
    d /= np.linalg.norm(d) or 1.0
    side = np.array([d[1], -d[0], 0.0])
    return {
        "position": centre + 2.6 * edge * (side + np.array([0.0, 0.0, 0.45])),
        "target": centre,
        "legend_at": centre + 1.1 * edge * out + np.array([0.0, 0.0, 0.5 * edge]),
    }


def _blueprint(
    scale: int, close: dict[str, np.ndarray], overview: dict[str, np.ndarray]
) -> rrb.Blueprint:
    """A close-up of the cube (the clusters and AP arrows, the 3D legend) and an overview
    (robot, tracker, cube) as tabs; the summary and the colour legend beside them."""

    def eye(e: dict[str, np.ndarray]) -> rrb.EyeControls3D:
        return rrb.EyeControls3D(
            position=tuple(e["position"]), look_target=tuple(e["target"]), eye_up=(0, 0, 1)
        )

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(
                rrb.Spatial3DView(
                    name=f"the cube: attained poses and AP, deviations x{scale}",
                    origin="/",
                    contents=[
                        "/cube/**",
                        "/attained/**",
                        "/ap_vectors/**",
                        "/legend/**",
                        "/robot/**",
                    ],
                    eye_controls=eye(close),
                ),
                rrb.Spatial3DView(
                    name="overview: robot, tracker, cube",
                    origin="/",
                    contents=["/robot/**", "/tracker", "/cube/**"],
                    eye_controls=eye(overview),
                ),
            ),
            rrb.Vertical(
                rrb.TextDocumentView(origin="/summary", name="summary"),
                rrb.TextDocumentView(origin="/legend/colours", name="legend"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


@register(
    "iso9283",
    "ISO 9283 AP / RP per pose of the standard's cube, before and after each model",
    options=("robot", "cycles", "repeatability_mm", "tracker_noise_mm"),
)
def iso9283(ctx: RunContext) -> None:
    robot = robot_option(ctx, loops=True)
    cycles = int(_float_option(ctx, "cycles", CYCLES))
    if cycles < 2:
        raise CalibError(f"experiment iso9283: option cycles={cycles}: at least 2 (ISO: 30)")
    res, arrays = run(
        ctx.seed,
        robot,
        cycles,
        _float_option(ctx, "repeatability_mm", REPEATABILITY_MM),
        _float_option(ctx, "tracker_noise_mm", TRACKER_NOISE_MM),
        ctx.progress,
    )
    ctx.results.update(res)
    ctx.summary.extend(_summary(res, ctx.seed))
    _record(ctx, arrays)


__all__ = ["figures_table_markdown", "iso9283", "place_cube", "run"]

"""`h4 run pose-selection`: how few configurations a calibration needs, and which ones.

On several seeded true robots (the testbed: `realistic` errors, gravity, compliance, tracker
noise 0.05 mm / 0.01 deg), validation error (mean position error [mm] against the noise-free
truth on held-out configurations) against the number K of calibration configurations, for

- `random`: K drawn at random from a pool of candidates in front of the tracker (`repeats`
  draws per K),
- `optimised`: K chosen from the same pool by `calib.design.selection` (greedy + DETMAX) on the
  criterion model's scaled Jacobian (default Model 4, criterion `validation`),
- `greedy_env`: one `H4Calibration-v0` episode per robot driven by the one-step greedy policy
  (`testbed.env.GreedyPolicy`, fresh candidates each step), its first K measurements.

Each set is fitted with each `fit_models` entry. The answer: for each method, the K at which
its mean curve (over robots) reaches the mean error of 90 random configurations (linear
interpolation on the K grid). `expected_noise_only_mm` is calib.design.selection's `validation`
criterion of the same sets: what the tracker noise alone leaves, model error excluded.

`design_bound`: per robot, the optimal approximate design of the pool for the `validation`
criterion (`calib.design.bound.design_bound`) certifies phi*: no K configurations from the pool,
chosen by any method, have a noise-only expected error below sqrt(phi* / K), so matching the
noise-only error e_90 of 90 random configurations (mean over the draws) needs at least
phi* / e_90^2 of them. Over robots, for the mean curves: (mean sqrt(phi*))^2 / (mean e_90)^2.

Options (ctx.options): robot (a description, default the Smart H4: `--robot NAME`), quick
(2 robots, 2 repeats, fewer K), robots (how many seeded true robots), repeats, pool,
criterion, model (criterion model; default the robot's compliance-aware one: Model 4 with a
loop, Model 3 on a plain arm), fit_models (comma-separated; default that model and Model 5
where it applies).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from calib.blas import single_blas_thread
from calib.design.bound import design_bound
from calib.design.criteria import candidate_set, check_criterion, criterion_value
from calib.design.selection import select_each
from calib.errors import CalibError
from calib.fit.evaluation import pose_error_stats
from calib.fit.identify import identify
from calib.fit.models import canonical_name, make_model, models_for
from calib.robot.description import Robot, load_robot
from testbed.env import GreedyPolicy, H4CalibrationEnv
from testbed.experiments.campaign import GRAVITY_MODEL, rigid_model
from testbed.experiments.runner import RunContext, register, robot_option
from testbed.experiments.twins import TwinCampaign, fit_tool_T, twin_campaign
from testbed.recording import (
    entity_name,
    frame_scene,
    legend_markdown,
    log_grouped_bars,
    log_markdown,
    log_points,
)
from testbed.workspace import nominal_poses, nominal_structure

K_GRID = (10, 15, 20, 25, 30, 40, 50, 60, 75, 90, 105, 120)
K_GRID_QUICK = (15, 30, 45, 60, 90)
REFERENCE_K = 90
METHODS = ("random", "optimised", "greedy_env")
COLORS = {"random": (150, 150, 150), "optimised": (30, 120, 230), "greedy_env": (230, 120, 30)}
N_VALIDATION = 200
BOUND_COLOR = (40, 170, 60)
TRACKER_COLOR = (250, 220, 40)
POOL_COLOR = (210, 210, 210)


def _eye(sim: TwinCampaign) -> rrb.EyeControls3D:
    """A camera framing the pool's probe positions and the tracker (robot base frame)."""
    tracker = sim.tracker.position
    poses = sim.true
    base = np.linalg.inv(sim.tracker.base_T) @ poses
    eye = frame_scene(np.vstack([base[:, :3, 3], tracker[None, :]]), tracker, distance=0.85)
    return rrb.EyeControls3D(
        position=tuple(eye["position"]), look_target=tuple(eye["target"]), eye_up=(0, 0, 1)
    )


def _legend_text() -> str:
    entries = [
        ("random: K drawn at random from the pool", COLORS["random"], "bars, probes"),
        (
            "optimised: calib.design.selection (greedy + DETMAX)",
            COLORS["optimised"],
            "bars, probes",
        ),
        ("greedy_env: the gymnasium environment's policy", COLORS["greedy_env"], "bars, probes"),
        ("bound: no selection from the pool does better", BOUND_COLOR, "noise-only bars"),
        ("laser tracker", TRACKER_COLOR, "3D"),
        ("the candidate pool", POOL_COLOR, "3D, small dots"),
    ]
    return "\n".join(
        [
            legend_markdown("What each colour is", entries),
            "",
            "Bar charts: x is K, the number of calibration configurations; at each K the "
            "methods stand side by side (random, optimised, greedy_env, then the bound). "
            "3D: the probe positions each method chose (arrows: the probe's facing) for one "
            "K of the grid, in the robot's base frame.",
        ]
    )


def _fit_error(fit_model: Any, sim: TwinCampaign, idx: np.ndarray, val: np.ndarray) -> float:
    """Mean validation position error [mm] of fit_model fitted on rows idx; NaN if it fails."""
    P = sim.measured
    return _fit_error_q(fit_model, sim.q[idx], P[idx, :3, 3], P[idx, :3, :3], sim, val)


def _fit_error_q(fit_model: Any, q, positions, rotations, sim: TwinCampaign, val) -> float:
    try:
        cal = identify(
            fit_model,
            q,
            positions,
            rotations,
            sigma_pos=sim.tracker.noise_mm * 1e-3,
            sigma_rot=math.radians(sim.tracker.noise_deg),
            tool_T=fit_tool_T(sim.robot, sim.tool_T),
        )
    except CalibError:
        return math.nan
    T = sim.true[val]
    return float(
        pose_error_stats(cal.predict(sim.q[val]), T[:, :3, 3], T[:, :3, :3])["position_mm"]["mean"]
    )


def k_to_reach(ks: list[int], curve: list[float], level: float) -> float | None:
    """The smallest K (linear interpolation on the grid) where the curve is at or below
    `level` and stays there for every larger K on the grid; None if it never does."""
    c = np.asarray(curve, float)
    ok = np.isfinite(c) & (c <= level)
    for i in range(len(ks)):
        if ok[i:].all():
            if i == 0:
                return float(ks[0])
            k0, k1, c0, c1 = ks[i - 1], ks[i], c[i - 1], c[i]
            if not np.isfinite(c0) or c0 == c1:
                return float(k1)
            return float(k0 + (k1 - k0) * (c0 - level) / (c0 - c1))
    return None


def default_models(robot: Robot) -> tuple[str, list[str]]:
    """The criterion model and the fitted models of `robot` when the options name none: its
    rigid structure's compliance model (Model 4 with a loop, Model 3 on a plain arm), and that
    model and Model 5 where it applies."""
    criterion = rigid_model(robot) + "+compliance"
    return criterion, [criterion] + ([GRAVITY_MODEL] if GRAVITY_MODEL in models_for(robot) else [])


def _options(ctx: RunContext, robot: Robot) -> dict[str, Any]:
    o = ctx.options
    quick = bool(o.get("quick", False))
    crit, fit_default = default_models(robot)
    fits = o.get("fit_models", ",".join(fit_default))
    if isinstance(fits, str):
        fits = [f for f in fits.split(",") if f]
    return {
        "robot": robot.name,
        "quick": quick,
        "robots": ctx.option("robots", 2 if quick else 4, int, minimum=1),
        "repeats": ctx.option("repeats", 2 if quick else 5, int, minimum=1),
        "pool": ctx.option("pool", 600 if quick else 1500, int, minimum=1),
        "criterion": check_criterion(str(o.get("criterion", "validation"))),
        "model": canonical_name(str(o.get("model", crit))),
        "fit_models": [canonical_name(f) for f in fits],
        "k_grid": list(K_GRID_QUICK if quick else K_GRID),
        "greedy_candidates": ctx.option("greedy_candidates", 150 if quick else 300, int, minimum=1),
    }


@register(
    "pose-selection",
    "validation error vs number of configurations: random, optimised, env",
    options=(
        "robot",
        "quick",
        "robots",
        "repeats",
        "pool",
        "criterion",
        "model",
        "fit_models",
        "greedy_candidates",
    ),
)
@single_blas_thread
def pose_selection(ctx: RunContext) -> None:
    robot = robot_option(ctx, loops=True)
    opt = _options(ctx, robot)
    ks: list[int] = opt["k_grid"]
    kmax = max(ks)
    crit_model = make_model(opt["model"], robot)
    fit_models = {n: make_model(n, robot) for n in opt["fit_models"]}
    seeds = [ctx.seed + i for i in range(opt["robots"])]
    # errors[fit][method][robot] -> list over K of lists over repeats
    errors: dict[str, dict[str, list[list[list[float]]]]] = {
        f: {m: [] for m in METHODS} for f in fit_models
    }
    expected: dict[str, list[list[float]]] = {"random": [], "optimised": [], "greedy_env": []}
    chosen: dict[int, dict[str, np.ndarray]] = {}
    selection_info: list[dict[str, Any]] = []
    bounds: list[dict[str, Any]] = []
    sims: dict[int, TwinCampaign] = {}
    for r, seed in enumerate(seeds):
        at = f"robot {r + 1}/{len(seeds)} (seed {seed})"
        ctx.progress(f"{at}: simulating {opt['pool']} + {N_VALIDATION} configurations")
        n_pool = opt["pool"]
        sim = twin_campaign(robot, n_pool + N_VALIDATION, seed, noise_mm=0.05, noise_deg=0.01)
        sims[seed] = sim
        pool = np.arange(n_pool)
        val = np.arange(n_pool, n_pool + N_VALIDATION)
        sp, sr = sim.tracker.noise_mm * 1e-3, math.radians(sim.tracker.noise_deg)
        cands = candidate_set(
            crit_model, sim.q[pool], tool_T=sim.tool_T, sigma_pos=sp, sigma_rot=sr
        )
        ctx.progress(f"{at}: the design bound and the selections for K = {ks[0]}..{kmax}")
        t0 = time.perf_counter()
        b = design_bound(cands)
        bounds.append(
            {
                "seed": seed,
                "n_feasible": int(cands.feasible.sum()),
                "phi_star_lower_mm2": b.lower_bound,
                "design_value_mm2": b.value,
                "gap": b.gap,
                "support": int(b.support.size),
                "iterations": b.iterations,
                "seconds": time.perf_counter() - t0,
            }
        )
        rng = np.random.default_rng([seed, 5])
        sets: dict[str, list[list[np.ndarray]]] = {"random": [], "optimised": []}
        for k, s in zip(ks, select_each(cands, ks, opt["criterion"])):
            sets["random"].append(
                [rng.choice(n_pool, k, replace=False) for _ in range(opt["repeats"])]
            )
            sets["optimised"].append([s.indices])
            selection_info.append(
                {
                    "seed": seed,
                    "k": k,
                    "score": s.score,
                    "greedy_score": s.greedy_score,
                    "exchanges": s.exchanges,
                    "evaluations": s.evaluations,
                }
            )
        # the greedy policy through the environment, on the same robot and tracker
        ctx.progress(f"{at}: the greedy policy, {kmax} steps in the environment")
        env = H4CalibrationEnv(
            robot=robot,
            budget=kmax,
            criterion=opt["criterion"],
            model=opt["model"],
            validate_every=10**9,
            n_validation=10,
        )
        env.reset(seed=seed, options={"robot_seed": seed})
        assert env.true.errors == sim.errors
        policy = GreedyPolicy(opt["greedy_candidates"], seed)
        gq: list[np.ndarray] = []
        gp: list[np.ndarray] = []
        gR: list[np.ndarray] = []
        while len(gq) < kmax:
            _, _, term, trunc, info = env.step(policy(env))
            if info["measured"]:
                gq.append(info["q"])
                gp.append(info["measurement"]["position"])
                gR.append(info["measurement"]["rotation"])
            if term or trunc:
                break
        gq_a, gp_a, gR_a = np.array(gq), np.array(gp), np.array(gR)
        for name in ("random", "optimised"):
            expected[name].append(
                [
                    float(np.mean([criterion_value(cands, i, "validation") for i in per_k]))
                    for per_k in sets[name]
                ]
            )
        g_cands = (
            candidate_set(
                crit_model,
                gq_a,
                tool_T=sim.tool_T,
                sigma_pos=sp,
                sigma_rot=sr,
                validation_q=sim.q[pool],
            )
            if len(gq_a) >= cands.min_configurations
            else None
        )
        expected["greedy_env"].append(
            [
                criterion_value(g_cands, np.arange(min(k, len(gq_a))), "validation")
                if g_cands is not None and k <= len(gq_a)
                else math.nan
                for k in ks
            ]
        )
        ctx.progress(f"{at}: fitting {', '.join(fit_models)} on every selection")
        for fname, fm in fit_models.items():
            for name in ("random", "optimised"):
                errors[fname][name].append(
                    [[_fit_error(fm, sim, pool[i], val) for i in per_k] for per_k in sets[name]]
                )
            errors[fname]["greedy_env"].append(
                [
                    [_fit_error_q(fm, gq_a[:k], gp_a[:k], gR_a[:k], sim, val)]
                    if k <= len(gq_a)
                    else [math.nan]
                    for k in ks
                ]
            )
        k_show = ks.index(45) if 45 in ks else len(ks) // 2
        chosen[seed] = {
            "optimised": sim.q[sets["optimised"][k_show][0]],
            "random": sim.q[sets["random"][k_show][0]],
            "greedy_env": gq_a[: ks[k_show]],
            "pool": sim.q[pool],
        }
    results = _summarise(ctx, opt, ks, errors, expected, seeds, bounds)
    results["selection"] = selection_info
    ctx.results.update(results)
    _record(ctx, robot, ks, results, chosen, sims)


def nanmean_columns(a: Any) -> list[float]:
    """The mean of each column over its finite values, NaN where a column has none (without
    numpy's 'Mean of empty slice' warning, which np.errstate does not silence)."""
    a = np.atleast_2d(np.asarray(a, float))
    ok = np.isfinite(a)
    n = ok.sum(axis=0)
    total = np.where(ok, a, 0.0).sum(axis=0)
    return [float(t / k) if k else math.nan for t, k in zip(total, n)]


def _mean_curve(per_robot: list[list[list[float]]]) -> list[float]:
    """Mean over robots of the mean over repeats, per K (NaN-aware)."""
    a = np.array([[nanmean_columns(np.reshape(v, (-1, 1)))[0] for v in rob] for rob in per_robot])
    return nanmean_columns(a)


def _needed(method: str, k: float | None) -> str:
    if k is None:
        return f"{method} not within the grid"
    return f"{method} {k:.0f} ({k / REFERENCE_K:.2f} x 90)"


def _summarise(ctx, opt, ks, errors, expected, seeds, bounds) -> dict[str, Any]:
    out: dict[str, Any] = {
        "settings": {
            **opt,
            "seeds": seeds,
            "n_validation": N_VALIDATION,
            "reference_k": REFERENCE_K,
        },
        "k": ks,
        "curves_mm": {},
        "per_robot_mm": {},
        "failed_fits": {},
        "configurations_to_match_random_90": {},
        "expected_noise_only_mm": {m: nanmean_columns(v) for m, v in expected.items()},
    }
    ref_i = ks.index(REFERENCE_K) if REFERENCE_K in ks else None
    paper_robot = opt["robot"] == load_robot().name
    lines = [
        "# pose-selection" + ("" if paper_robot else f": {opt['robot']}"),
        "",
        f"{len(seeds)} testbed robots (seeds {seeds[0]}-{seeds[-1]}), pool of {opt['pool']} "
        f"candidates in front of the tracker, {N_VALIDATION} held-out validation configurations; "
        f"criterion `{opt['criterion']}` on model `{opt['model']}`; random: {opt['repeats']} "
        "draws per K. Mean validation position error [mm] against the noise-free truth.",
        "",
    ]
    for fname, per in errors.items():
        curves = {m: _mean_curve(per[m]) for m in METHODS}
        out["curves_mm"][fname] = curves
        out["per_robot_mm"][fname] = {
            m: [
                [float(np.nanmean(v)) if np.isfinite(v).any() else None for v in rob]
                for rob in per[m]
            ]
            for m in METHODS
        }
        out["failed_fits"][fname] = {
            m: int(sum(np.isnan(v).sum() for rob in per[m] for v in map(np.asarray, rob)))
            for m in METHODS
        }
        lines += [
            f"## fitted model `{fname}`",
            "",
            "| K | " + " | ".join(METHODS) + " |",
            "|---|" + "---|" * len(METHODS),
        ]
        for i, k in enumerate(ks):
            lines.append(f"| {k} | " + " | ".join(f"{curves[m][i]:.4f}" for m in METHODS) + " |")
        lines.append("")
        if ref_i is not None:
            level = curves["random"][ref_i]
            need = {m: k_to_reach(ks, curves[m], level) for m in METHODS}
            out["configurations_to_match_random_90"][fname] = {
                "random_90_mm": level,
                **{m: need[m] for m in METHODS if m != "random"},
            }
            lines += [
                f"90 random configurations: {level:.4f} mm. Configurations needed for the "
                "same accuracy: "
                + ", ".join(_needed(m, need[m]) for m in METHODS if m != "random"),
                "",
            ]
    exp = out["expected_noise_only_mm"]
    lb = np.array([b["phi_star_lower_mm2"] for b in bounds])
    bound_curve = [float(np.mean(np.sqrt(lb / k))) for k in ks]
    out["noise_only_bound_mm"] = bound_curve
    lines += [
        "## noise only (calib.design.selection `validation` criterion, model error excluded)",
        "",
        "`bound`: the least any K configurations from the pool can have (optimal approximate "
        "design, `calib.design.bound.design_bound`; greedy_env draws fresh candidates, "
        "outside it).",
        "",
        "| K | " + " | ".join(METHODS) + " | bound |",
        "|---|" + "---|" * (len(METHODS) + 1),
        *[
            f"| {k} | "
            + " | ".join(f"{exp[m][i]:.4f}" for m in METHODS)
            + f" | {bound_curve[i]:.4f} |"
            for i, k in enumerate(ks)
        ],
        "",
    ]
    if ref_i is not None:
        need = {m: k_to_reach(ks, exp[m], exp["random"][ref_i]) for m in METHODS}
        out["expected_configurations_to_match_random_90"] = {
            m: need[m] for m in METHODS if m != "random"
        }
        lines.append(
            "Noise only, configurations for the accuracy of 90 random: "
            + ", ".join(
                f"{m} {need[m]:.0f}" if need[m] else f"{m} -" for m in METHODS if m != "random"
            )
        )
        lines += ["", *_bound_lines(out, ks, ref_i, expected, bounds, need["optimised"])]
    ctx.summary += lines
    return out


def _bound_lines(out, ks, ref_i, expected, bounds, optimised_need) -> list[str]:
    """The design bound against the noise-only error of 90 random configurations: per robot
    and for the mean curves; stores out["design_bound"]."""
    per_robot = []
    for b, rand, opt_curve in zip(bounds, expected["random"], expected["optimised"]):
        e90 = rand[ref_i]
        per_robot.append(
            {
                **b,
                "random_90_expected_mm": e90,
                "min_configurations": b["phi_star_lower_mm2"] / e90**2,
                "optimised_configurations": k_to_reach(ks, opt_curve, e90),
            }
        )
    lb = np.array([b["phi_star_lower_mm2"] for b in bounds])
    e90_mean = float(np.mean([r[ref_i] for r in expected["random"]]))
    k_any = float(np.mean(np.sqrt(lb)) ** 2 / e90_mean**2)
    out["design_bound"] = {
        "min_configurations": k_any,
        "optimised_configurations": optimised_need,
        "random_90_expected_mm": e90_mean,
        "per_robot": per_robot,
    }
    lines = [
        "### lower bound: configurations any selection from the pool needs",
        "",
        f"To match the noise-only error of 90 random configurations ({e90_mean:.4f} mm, mean "
        f"over robots and draws), any selection from the pool needs at least {k_any:.1f} "
        f"({k_any / REFERENCE_K:.2f} x 90); the optimised selection needs "
        + (f"{optimised_need:.0f}." if optimised_need else "more than the grid."),
        "",
        "| robot | feasible | phi* [mm^2] | gap | support | random 90 [mm] | bound K | "
        "optimised K |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in per_robot:
        ko = r["optimised_configurations"]
        lines.append(
            f"| {r['seed']} | {r['n_feasible']} | {r['phi_star_lower_mm2']:.5f} | "
            f"{r['gap']:.1e} | {r['support']} | {r['random_90_expected_mm']:.4f} | "
            f"{r['min_configurations']:.1f} | " + (f"{ko:.0f}" if ko else "-") + " |"
        )
    return [*lines, ""]


def _record(ctx, robot, ks, results, chosen, sims) -> None:
    """Curves as static bar charts over K (the methods side by side at each K, a real K
    axis, readable on any timeline), the chosen configurations in 3D, a colour legend."""
    rec = ctx.rec
    spacing = float(min(np.diff(ks))) if len(ks) > 1 else 1.0
    for fname, curves in results["curves_mm"].items():
        log_grouped_bars(
            rec,
            {f"curves/{entity_name(fname)}/{m}": (ks, curves[m], COLORS[m]) for m in METHODS},
            spacing,
        )
    noise = {
        f"curves/noise_only/{m}": (ks, results["expected_noise_only_mm"][m], COLORS[m])
        for m in METHODS
    }
    noise["curves/noise_only/bound"] = (ks, results["noise_only_bound_mm"], BOUND_COLOR)
    log_grouped_bars(rec, noise, spacing)
    structure = nominal_structure(robot)
    for seed, sets in chosen.items():
        tool = sims[seed].tool_T
        for name, q in sets.items():
            if len(q) == 0:
                continue
            T = nominal_poses(structure, q, tool)
            color = COLORS.get(name, POOL_COLOR)
            path = f"configurations/robot_{seed}/{name}"
            if name == "pool":
                log_points(rec, path, T[:, :3, 3], color, radius=0.006)
                continue
            log_points(rec, f"{path}/probe", T[:, :3, 3], color, radius=0.02)
            rec.log(
                f"{path}/facing",
                rr.Arrows3D(origins=T[:, :3, 3], vectors=0.15 * T[:, :3, 2], colors=[color]),
                static=True,
            )
        log_points(
            rec,
            f"configurations/robot_{seed}/tracker",
            sims[seed].tracker.position[None],
            TRACKER_COLOR,
            radius=0.08,
            labels=["tracker"],
        )
    log_markdown(rec, "summary", "\n".join(ctx.summary))
    log_markdown(rec, "legend/colours", _legend_text())
    first = next(iter(chosen))
    fits = list(results["curves_mm"])
    level = results["configurations_to_match_random_90"]
    rec.send_blueprint(
        rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(
                    *[
                        rrb.BarChartView(
                            origin=f"curves/{entity_name(f)}",
                            name=f"fit {f}: validation error [mm] against K"
                            + (
                                f" (90 random: {level[f]['random_90_mm']:.4f} mm)"
                                if f in level
                                else ""
                            ),
                            plot_legend=rrb.PlotLegend(corner="RightTop"),
                        )
                        for f in fits
                    ],
                    rrb.BarChartView(
                        origin="curves/noise_only",
                        name="expected noise-only error [mm] against K (green: the bound)",
                        plot_legend=rrb.PlotLegend(corner="RightTop"),
                    ),
                ),
                rrb.Tabs(
                    rrb.TextDocumentView(origin="legend/colours", name="colours"),
                    *[
                        rrb.Spatial3DView(
                            origin=f"configurations/robot_{s}",
                            name=f"robot {s}: chosen probe positions",
                            eye_controls=_eye(sims[s]),
                        )
                        for s in chosen
                    ],
                    rrb.TextDocumentView(origin="summary", name="summary"),
                    active_tab=1 + list(chosen).index(first),
                ),
            ),
            collapse_panels=True,
        )
    )

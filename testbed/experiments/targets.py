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

from calib.dataset import Dataset
from calib.evaluation import pose_error_stats, public_stats
from calib.fit_dataset import identify_dataset
from calib.models import make_model, models_for
from testbed.experiments.runner import RunContext, register
from testbed.recording import log_bars, log_markdown, log_points
from testbed.simulate import Simulation, simulate, target_names

CAMPAIGNS = {"smr1": 1, "smr3": 3, "probe6dof": 0}
TARGET_COLOURS = ((230, 80, 60), (60, 160, 230), (90, 200, 90), (220, 190, 60))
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
    ctx.results.update(res)
    ctx.summary.extend(_summary(res, ctx.seed))
    for (name, p), colour in zip(points.items(), TARGET_COLOURS):  # each target its own colour
        log_points(ctx.rec, f"measured/smr3/{name}", np.array(p), colour, 0.006)
    log_markdown(ctx.rec, "summary", "\n".join(ctx.summary))
    for campaign, c in res["campaigns"].items():
        values = [c[m]["validation_true"]["position_mm"]["mean"] for m in res["models"]]
        log_bars(ctx.rec, f"held_out_position_mm/{campaign}", res["models"], np.array(values))

"""Simulated narrow campaigns (issue 31), shared by tests/test_real_campaigns.py and the
numbers of docs/real-campaigns.md (`python -m tests.narrow` prints them).

A campaign: the testbed's ABB IRB 120 with the `field` effects (compliance, bending,
transmission errors, backlash, thermal growth) beside its `realistic` geometric errors, one
reflector, tracker noise 0.01 mm; 216 configurations, joints 1-3 on a 6 x 6 x 6 grid within
+-15 deg of one configuration (one the testbed samples in front of the tracker), the wrist
within +-3 deg of it (held so that the reflector keeps facing the tracker). The whole
workspace: 300 configurations the testbed samples anywhere in the tracker's view, the
reflector there without noise (the truth: the same robot's statics with every effect, at the
campaign's middle time stamp, so its thermal growth is one robot's rather than a second
campaign's timeline; one model build instead of 300). The reference fit:
tests/reference_fit.py on the MuJoCo model's own joint axes (mj_kinematics at the zero
configuration).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from calib.data.dataset import read_dataset
from calib.fit.crossvalidation import CrossValidation, assign_folds, crossvalidate
from calib.fit.identify import FitOptions
from calib.fit.models import make_model
from calib.robot.description import load_robot
from testbed.effects_statics import solve_equilibrium
from testbed.model import joint_values
from testbed.model_build import nominal_xml
from testbed.simulate import simulate, write_simulation
from testbed.workspace import sample_configurations
from tests.reference_fit import fit_reference, screws_from_axes

ROBOT = "abb_irb120"
NOISE_MM = 0.01
HALF_DEG = 15.0
WRIST_DEG = 3.0
FOLDS = 5


@dataclass
class Campaign:
    seed: int
    data: Any  # calib.data.dataset.Dataset
    wide_q: np.ndarray | None  # (M, 6) [rad], anywhere in the tracker's view
    wide_true: np.ndarray | None  # (M, 3) [m] the reflector there, noise-free
    path: Path  # the campaign's dataset file


def grid(centre: np.ndarray, seed: int) -> np.ndarray:
    """(216, 6) joints: 1-3 on the 6 x 6 x 6 grid, the wrist uniform within WRIST_DEG."""
    v = np.radians(np.linspace(-HALF_DEG, HALF_DEG, 6))
    g = np.array(list(itertools.product(v, v, v)))
    w = np.random.default_rng(seed).uniform(-1.0, 1.0, (len(g), 3)) * math.radians(WRIST_DEG)
    return centre + np.concatenate([g, w], axis=1)


def wrist_pattern_grid(centre: np.ndarray) -> np.ndarray:
    """(216, 6) joints: 1-3 on the 6 x 6 x 6 grid (indices i, j, k, values v), the wrist in
    docs/real-campaigns.md's hard pattern: q4 = q5 = s v_k, q6 = s v_k + 3 deg on odd i
    (s = WRIST_DEG / HALF_DEG). The plain fit's valley there is long and curved (issue 31)."""
    v = np.radians(np.linspace(-HALF_DEG, HALF_DEG, 6))
    s, odd = WRIST_DEG / HALF_DEG, math.radians(WRIST_DEG)
    rows = [[v[i], v[j], v[k], s * v[k], s * v[k], s * v[k] + odd * (i % 2)]
            for i, j, k in itertools.product(range(6), repeat=3)]  # fmt: skip
    return centre + np.array(rows)


def campaign(seed: int, folder: Path, pattern: bool = False) -> Campaign:
    """The seed's narrow campaign; `pattern`: the wrist in `wrist_pattern_grid`'s pattern
    rather than random (its workspace rows are then not built: None)."""
    robot = load_robot(ROBOT)
    centre = simulate(n_poses=1, seed=seed, robot=robot, preset="field").q[0]
    margin = math.radians(HALF_DEG + 2.0)
    centre = np.clip(centre, robot.lower + margin, robot.upper - margin)
    q = wrist_pattern_grid(centre) if pattern else grid(centre, seed)
    common = dict(seed=seed, robot=robot, preset="field", targets=1, missing_fraction=0.0,
                  validation_fraction=0.0)  # fmt: skip
    sim = simulate(q=q, noise_mm=NOISE_MM, **common)
    path = folder / f"narrow_{seed}{'_pattern' if pattern else ''}.csv"
    write_simulation(sim, path)
    if pattern:
        return Campaign(seed, read_dataset(path, robot.joint_columns), None, None, path)
    wide_q, wide_true = workspace(sim, seed)
    return Campaign(seed, read_dataset(path, robot.joint_columns), wide_q, wide_true, path)


def workspace(sim: Any, seed: int, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """n configurations the testbed samples in the tracker's view (a stream of the seed's own)
    and the reflector there in the tracker's frame, noise-free: the statics of the campaign's
    true robot with its effects at the campaign's middle time stamp."""
    true, effects = sim.true, sim.true.physics.effects
    q = sample_configurations(true.robot, n, np.random.default_rng([seed, n]),
                              sim.tracker.position, true.tool_T)  # fmt: skip
    eq = solve_equilibrium(true, q, np.full(n, 0.5 * effects.duration_s))
    T = sim.tracker.base_T @ eq.probe_T
    assert sim.offsets is not None
    return eq.q, np.einsum("nij,j->ni", T[:, :3, :3], sim.offsets[0]) + T[:, :3, 3]


def h4_folds(c: Campaign, prior: bool) -> CrossValidation:
    robot = load_robot(ROBOT)
    options = FitOptions(sigma_pos=NOISE_MM * 1e-3, prior=prior)
    return crossvalidate(make_model("serial", robot), c.data, options,
                         (0.05, math.radians(10.0)), k=FOLDS, seed=0)  # fmt: skip


def workspace_mm(cv: CrossValidation, c: Campaign) -> np.ndarray:
    """(folds,) each fold's mean error over the whole workspace [mm]."""
    out = []
    assert c.wide_q is not None and c.wide_true is not None
    for f in cv.folds:
        assert f.calibration is not None
        p = f.calibration.predict_targets(c.wide_q, ["smr1"] * len(c.wide_q))[:, :3, 3]
        out.append(np.linalg.norm(p - c.wide_true, axis=1).mean() * 1e3)
    return np.array(out)


def screws() -> tuple[np.ndarray, np.ndarray]:
    """The nominal IRB 120's joint screws and flange origin at zero, from MuJoCo."""
    m = mujoco.MjModel.from_xml_string(nominal_xml(load_robot(ROBOT)))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    S = screws_from_axes(d.xaxis.copy(), d.xanchor.copy())
    return S, d.site_xpos[m.site("flange_site").id].copy()


def reference_folds(c: Campaign) -> tuple[np.ndarray, np.ndarray]:
    """(folds,) the reference fit's held-out mean [mm] on h4's folds, and its whole-workspace
    mean [mm] (NaN for a campaign without workspace rows)."""
    robot = load_robot(ROBOT)
    S, flange = screws()
    folds = assign_folds(c.data, FOLDS, 0)
    qpos = joint_values(robot, c.data.q)
    wide = joint_values(robot, c.wide_q) if c.wide_q is not None else None
    held, ws = [], []
    for f in range(FOLDS):
        tr, te = folds != f, folds == f
        fit = fit_reference(S, qpos[tr], np.zeros(int(tr.sum()), int), c.data.positions[tr],
                            sigma=(NOISE_MM * 1e-3, 1.0), x_start=flange[None])  # fmt: skip
        p = fit.predict(qpos[te], np.zeros(int(te.sum()), int))
        held.append(np.linalg.norm(p - c.data.positions[te], axis=1).mean() * 1e3)
        if wide is None or c.wide_true is None:
            ws.append(math.nan)
            continue
        pw = fit.predict(wide, np.zeros(len(wide), int))
        ws.append(np.linalg.norm(pw - c.wide_true, axis=1).mean() * 1e3)
    return np.array(held), np.array(ws)


def held_out_mm(cv: CrossValidation) -> np.ndarray:
    return np.array([f.held_out.mean_mm for f in cv.folds if f.held_out is not None])


def main() -> None:  # pragma: no cover - prints the numbers of docs/real-campaigns.md
    import tempfile

    print("| seed | iterations (none / prior) | held-out none | prior | reference | "
          "workspace none | prior | reference |")  # fmt: skip
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(5):
            c = campaign(seed, Path(tmp))
            none, prior = h4_folds(c, False), h4_folds(c, True)
            ref_held, ref_ws = reference_folds(c)
            its = (max(f.iterations or 0 for f in none.folds),
                   max(f.iterations or 0 for f in prior.folds))  # fmt: skip
            print(
                f"| {seed} | {its[0]} / {its[1]} | {held_out_mm(none).mean():.4f} | "
                f"{held_out_mm(prior).mean():.4f} | {ref_held.mean():.4f} | "
                f"{workspace_mm(none, c).mean():.3f} | {workspace_mm(prior, c).mean():.3f} | "
                f"{ref_ws.mean():.3f} |",
                flush=True,
            )


if __name__ == "__main__":  # pragma: no cover
    main()

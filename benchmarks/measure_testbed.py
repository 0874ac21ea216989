"""The testbed's headline numbers, as the README quotes them (one run, printing JSON):

- tool deflection under gravity over 200 configurations (median, 95th percentile, max) [mm];
- the paper's planar closure against the physical one, gravity off, every error type, for
  the `paper` and `realistic` presets over 5 seeds each: max and median at the tool [mm];
- loop-closure violation of the equilibrium [m].

    python benchmarks/measure_testbed.py
"""

from __future__ import annotations

import datetime as dt
import json
import platform

import numpy as np

from calib.robot.description import load_robot
from calib.robot.kinematics import evaluate
from calib.robot.structure import parallelogram_structure
from testbed.equilibrium import solve_equilibrium
from testbed.model import Physics
from testbed.model_build import build_true_robot
from testbed.parameters import error_preset
from testbed.workspace import sample_configurations


def main() -> None:
    robot = load_robot()
    q = sample_configurations(robot, 200, np.random.default_rng(21))
    errors = error_preset(robot, "realistic", 21)
    eq = solve_equilibrium(build_true_robot(robot, errors), q)
    rigid = solve_equilibrium(build_true_robot(robot, errors, Physics(gravity=False)), q)
    d_mm = 1e3 * np.linalg.norm(eq.probe_T[:, :3, 3] - rigid.probe_T[:, :3, 3], axis=1)
    out: dict = {
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": platform.platform(),
        "deflection_mm": {
            "median": float(np.median(d_mm)),
            "p95": float(np.percentile(d_mm, 95)),
            "max": float(d_mm.max()),
        },
        "closure_violation_max_m": float(eq.closure_violation.max()),
        "planar_vs_physical_mm": {},
    }
    planar = parallelogram_structure(robot)
    for preset in ("paper", "realistic"):
        rows = []
        for seed in range(5):
            e = error_preset(robot, preset, seed)
            true = build_true_robot(robot, e, Physics(gravity=False))
            phys = solve_equilibrium(true, q).probe_T
            calc = evaluate(planar, q, e, tool_T=true.tool_T).poses
            dp = 1e3 * np.linalg.norm(phys[:, :3, 3] - calc[:, :3, 3], axis=1)
            rows.append({"seed": seed, "max": float(dp.max()), "median": float(np.median(dp))})
        out["planar_vs_physical_mm"][preset] = rows
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

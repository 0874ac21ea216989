"""Write tests/data/fast_path_reference.npz: poses and Jacobians of `evaluate` on every model of
a loop robot and a plain arm (random joints, parameters, base and tool frames), and three
fits, as the code computed them before the batched chain (`calib.robot.chain_batch`).
tests/test_fast_path.py holds the current code to them within 1e-12 relative.

    python scripts/fast_path_reference.py   # only to re-baseline, after a deliberate change
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

CASES = [  # (robot file stem, model, closure)
    ("smart_h4", "serial", "planar"),
    ("smart_h4", "parallelogram", "planar"),
    ("smart_h4", "serial+compliance", "planar"),
    ("smart_h4", "parallelogram+compliance", "planar"),
    ("smart_h4", "parallelogram+compliance", "spatial"),
    ("smart_h4", "parallelogram+gravity", "planar"),
    ("smart_h4", "parallelogram+compliance+transmission", "planar"),
    ("ur10e", "serial", "planar"),
    ("ur10e", "serial+compliance+transmission", "planar"),
    ("kuka_kr6r900sixx", "serial+gravity", "planar"),
    ("abb_irb4400l", "parallelogram+compliance", "planar"),
]
FITS = [(90, 0), (300, 3), (5000, 4)]  # (poses, seed) of benchmarks/campaigns.py


def main() -> None:
    from campaigns import campaign

    from calib.fit.identify import identify
    from calib.fit.models import make_model
    from calib.robot.description import load_robot
    from calib.robot.sampling import random_configurations
    from calib.robot.transforms import matrix_from_rotvec, transform_from_rt

    root = Path(__file__).resolve().parents[1]
    out: dict[str, np.ndarray] = {}
    for k, (stem, name, closure) in enumerate(CASES):
        robot = load_robot(str(root / "calib" / "robots" / f"{stem}.toml"))
        try:
            model = make_model(name, robot, closure=closure)
        except Exception as exc:  # a model the robot does not have
            print(f"skip {stem} {name}: {exc}")
            continue
        rng = np.random.default_rng(100 + k)
        q = random_configurations(robot, 7, rng)
        x = rng.uniform(-2e-3, 2e-3, len(model.parameters))
        B = transform_from_rt(matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3))
        R_T = matrix_from_rotvec(0.3 * rng.normal(size=3))
        T = transform_from_rt(R_T, 0.1 * rng.normal(size=3))
        ev = model.evaluate(q, x, base_T=B, tool_T=T, jacobian=True)
        key = f"eval{k}"
        out[f"{key}_q"], out[f"{key}_x"], out[f"{key}_B"], out[f"{key}_T"] = q, x, B, T
        out[f"{key}_poses"], out[f"{key}_J"] = ev.poses, ev.jacobian
        out[f"{key}_frames"] = np.stack([ev.frames[n] for n in sorted(ev.frames)])
        out[f"{key}_case"] = np.array([stem, name, closure])
        print(key, stem, name, closure, ev.jacobian.shape)
    for n, seed in FITS:
        model, q, P, R = campaign(n, seed=seed)
        cal = identify(model, q, P, R, robust=False)
        key = f"fit{n}"
        out[f"{key}_x"], out[f"{key}_B"], out[f"{key}_T"] = cal.x, cal.base_T, cal.tool_T
        out[f"{key}_cov"] = cal.cov
        out[f"{key}_cost"] = np.array([h.cost for h in cal.history])
        out[f"{key}_seed"] = np.array([n, seed, cal.iterations])
        print(key, cal.iterations, cal.history[-1].cost)
    np.savez_compressed(root / "tests" / "data" / "fast_path_reference.npz", **out)


if __name__ == "__main__":
    main()

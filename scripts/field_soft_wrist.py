"""What-if behind a sentence of mjcf/comau_smart_h4/README.md ("Unmodelled effects"): the H4's
`field` preset with the wrist joints 4 and 6 as soft as the real FANUC R-2000iC/165F's twist
(2.2e5 Nm/rad each, [Boby-FT]), against `field` as shipped, on table4's seed-0 campaign.
Prints each variant's calibration residual and validation error against the truth [mm] for
Models 2, 4 and 5. Nothing in the testbed changes: the variant is built here.

    python scripts/field_soft_wrist.py        (about a minute)
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from calib.robot.description import load_robot
from testbed.effects_field import field_effects
from testbed.experiments.campaign import campaign, study
from testbed.model import physics_for

SOFT_WRIST_NM_PER_RAD = 2.2e5  # [Boby-FT]: the FANUC's wrist twist 1.09e5 in series, if equal
MODELS = ("parallelogram", "parallelogram+compliance", "parallelogram+gravity")


def main() -> int:
    robot = load_robot()
    field = field_effects(robot, np.random.default_rng(0))
    wrist = [n for n, _ in field.compliance][1:]  # the held joints after the base: 4, 5, 6
    soft = {wrist[0], wrist[-1]}
    variants = {
        "field": field.compliance,
        "field, joints 4 and 6 at 2.2e5": tuple(
            (n, SOFT_WRIST_NM_PER_RAD if n in soft else k) for n, k in field.compliance
        ),
    }
    for label, compliance in variants.items():
        print(f"[field_soft_wrist] {label}: simulating and fitting", file=sys.stderr, flush=True)
        effects = dataclasses.replace(field, compliance=compliance)
        physics = dataclasses.replace(physics_for(robot), effects=effects)
        res = study(campaign(0, physics, robot=robot), names=MODELS, robot=robot)
        for n in MODELS:
            r = res[n]
            print(
                f"{label}: {n}: calibration residual "
                f"{r.on_calibration['position_mm']['mean']:.3f} mm, validation vs truth "
                f"{r.mean():.3f} mm"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

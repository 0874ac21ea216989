"""`h4 identifiability`: which parameters a set of poses identifies, and how well."""

from __future__ import annotations

import argparse
import math
from typing import Any

from calib.cli.common import _rows_text


def _identifiability(args: argparse.Namespace) -> None:
    import numpy as np

    from calib.data.dataset import read_dataset
    from calib.data.outputs import finite_json
    from calib.fit.identifiability import analyse, least_determined
    from calib.fit.models import make_model
    from calib.fit.plausibility import dataset_into_limits
    from calib.robot.description import load_robot

    robot = load_robot(args.robot)
    model = make_model(args.model, robot, closure=args.closure)
    candidates = _joints_only(args.data, robot)
    if candidates is not None:  # candidate configurations, not measurements: full poses
        n, rows_text = len(candidates), f"{len(candidates)} candidate configurations"
        full = np.ones(n, dtype=bool)
        names, a = model.parameters, analyse(model, candidates, has_orientation=full)
    else:
        data = read_dataset(args.data, robot.joint_columns).split("calibration")
        data = dataset_into_limits(robot, data)
        from calib.fit.target_files import has_target_columns, rows_from_dataset
        from calib.fit.targets import analyse_rows

        n, rows_text = len(data), _rows_text(data)
        if has_target_columns(data):  # several targets: their offsets are parameters too
            names, a = analyse_rows(model, rows_from_dataset(data))
        else:  # at the base and tool registered from the measurements, as a fit starts:
            # a probe's offset from the flange decides what positions identify
            from calib.fit.rigid import register

            flange = model.evaluate(data.q, np.zeros(len(model.parameters))).poses
            base_T, tool_T = register(flange, data.positions, data.rotations, data.has_orientation)
            names, a = (
                model.parameters,
                analyse(
                    model, data.q, has_orientation=data.has_orientation,
                    base_T=base_T, tool_T=tool_T,
                ),
            )  # fmt: skip
    result = {
        "model": model.name,
        "poses": n,
        "parameters": len(names),
        "rank": a.rank,
        # JSON has no infinity: a rank-deficient pose set's condition number is null
        "condition_scaled": a.condition if math.isfinite(a.condition) else None,
        "condition_unscaled": (
            a.condition_unscaled if math.isfinite(a.condition_unscaled) else None
        ),
        "O1": a.O1,
        "not_identifiable": list(a.not_identifiable),
        "dependent": {name: list(partners) for name, partners in a.dependent},
        "expected_std": (
            None if a.expected_std is None else dict(zip(names, a.expected_std.tolist()))
        ),
        "poorly_determined": {
            name: {"inflation": factor, "with": list(partners)}
            for name, factor, partners in a.poorly_determined
        },
    }
    if args.json:
        print(finite_json(result))
        return
    offsets = len(names) - len(model.parameters)
    of = f"{len(names)}" + (
        f" ({len(model.parameters)} of the model, {offsets} target offsets)" if offsets else ""
    )
    print(
        f"{model.name} on {rows_text}: rank {a.rank} of {of}; "
        f"condition number {a.condition:.4g} (column-scaled), {a.condition_unscaled:.4g} "
        f"(unscaled); observability index O1 {a.O1:.4g}"
    )
    print(f"  {a.describe()}")
    lengths, angles = least_determined(a)
    if lengths or angles:
        print(
            "  least determined (expected std at the rows' noise, default 0.05 mm, 0.01 deg): "
            + ", ".join(lengths + angles)
        )


def _joints_only(path: str, robot: Any) -> Any:
    """A candidate file's joints [rad] by the joint rule (the robot's `*_deg` columns and no
    measured positions, as `h4 select` takes), or None for a dataset with measurements."""
    from calib.data.dataset import read_joint_table, read_table
    from calib.fit.plausibility import check_loop, joints_into_limits

    header, _ = read_table(path)
    if any(c in header for c in ("x_mm", "x_m", "x")):
        return None
    q, lines = read_joint_table(path, robot.joint_columns)
    check_loop(robot, q, lambda i: f"{path}: row {lines[i]}", path, lines)
    return joints_into_limits(robot, q, path, lines)


def _add_identifiability(sub: Any) -> None:
    p = sub.add_parser(
        "identifiability", help="rank, conditioning and dependent parameters for a pose set"
    )
    p.add_argument(
        "data",
        help="dataset CSV (its joint columns; split=calibration rows if any), or candidate "
        "configurations (the robot's joint columns only: full poses assumed measured)",
    )
    p.add_argument(
        "--model",
        default="parallelogram+compliance",
        help="model whose parameters are analysed (serial, parallelogram, serial+compliance, "
        "parallelogram+compliance, parallelogram+gravity; aliases 1-5)",
    )
    p.add_argument(
        "--robot",
        default="smart_h4",
        help="robot description: a name in calib/robots/ (smart_h4, abb_irb120, ...) or a TOML",
    )
    p.add_argument(
        "--closure",
        default="planar",
        choices=["planar", "spatial"],
        help="loop closure of the parallelogram models (as h4 calibrate --closure)",
    )
    p.add_argument("--json", action="store_true", help="print the analysis as JSON")
    p.set_defaults(func=_identifiability)

"""`h4 check`: the findings about a measurement file before any fit."""

from __future__ import annotations

import argparse
import json
from typing import Any

from calib.cli import campaign


def _check(args: argparse.Namespace) -> int:
    from calib.fit.check import check_dataset
    from calib.fit.models import make_model
    from calib.robot.description import load_robot

    robot = load_robot(args.robot)
    model = make_model(args.model, robot) if args.model else None
    report = check_dataset(args.data, robot, model, args.units)
    campaign.hint_check(report, args.data, robot, args.robot)
    print(json.dumps(report.to_dict()) if args.json else report.text())
    return 0 if report.usable else 2


def _add_check(sub: Any) -> None:
    p = sub.add_parser(
        "check", help="what a dataset holds and what is wrong with it (exit 2: not usable)"
    )
    p.add_argument("data", help="dataset CSV")
    p.add_argument("--robot", default="smart_h4", help="robot description (name or TOML)")
    p.add_argument("--model", help="also the model's identifiability from the file")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument(
        "--units", choices=["m", "mm"], help="positions' unit (default: from the column names)"
    )
    p.set_defaults(func=_check)

"""`h4 select`: the poses worth measuring, chosen from candidates."""

from __future__ import annotations

import argparse
import math
from typing import Any

from calib.cli.common import _robot_input
from calib.errors import CalibError


def _select(args: argparse.Namespace) -> None:
    import csv
    import io

    from calib.data.dataset import read_joint_table, read_table
    from calib.data.outputs import plan_outputs
    from calib.design.selection import select_configurations
    from calib.design.target_selection import is_target_header, select_from_file
    from calib.fit.models import make_model
    from calib.fit.plausibility import joints_into_limits
    from calib.robot.description import load_robot

    plan = plan_outputs(
        {"candidates": args.candidates, "robot description": _robot_input(args.robot)},
        {"chosen configurations": args.out},
    )
    robot = load_robot(args.robot)
    model = make_model(args.model, robot)
    if args.k < 1:
        raise CalibError(f"--k must be at least 1, got {args.k}")
    header, records = read_table(args.candidates)
    if is_target_header(header):  # a target campaign: whole configurations, all their rows
        if args.position_only:
            raise CalibError(f"{args.candidates}: --position-only: the rows of a target file "
                             "say which have an orientation (the quaternion cells)")  # fmt: skip
        chosen = select_from_file(model, args.candidates, args.k, args.criterion)
        sel, pairs, q_read, q = chosen.selection, chosen.rows, chosen.q_read, chosen.q
    else:
        q_read, lines = read_joint_table(args.candidates, robot.joint_columns)
        q = joints_into_limits(robot, q_read, args.candidates, lines)
        sel = select_configurations(
            model, q, args.k, args.criterion, orientation=not args.position_only
        )
        pairs = list(enumerate(sel.indices.tolist()))
    rad = [c not in header for c in robot.joint_columns]  # a target file may give *_rad
    col = [header.index(c.removesuffix("_deg") + "_rad" if r else c)
           for c, r in zip(robot.joint_columns, rad)]  # fmt: skip
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["selection_rank", "candidate_row", *header])
    for rank, i in pairs:
        line, row = records[i]
        cells = list(row)
        for j, c in enumerate(col):  # the representative inside the limits (the joint rule)
            if q[i, j] != q_read[i, j]:
                cells[c] = repr(q[i, j] if rad[j] else math.degrees(q[i, j]))
        w.writerow([rank, line, *cells])
    plan.write({"chosen configurations": buf.getvalue()})
    refused = ", ".join(f"{v} {k}" for k, v in sel.refused.items() if v)
    rows = f" ({len(pairs)} rows)" if len(pairs) != len(sel.indices) else ""
    print(
        f"chose {len(sel.indices)}{rows} of {sel.n_feasible} feasible candidates "
        f"({sel.n_candidates} given{'; refused: ' + refused if refused else ''}) for "
        f"{model.name}: {sel.criterion} = {sel.value:.6g}{CRITERION_MEANS[sel.criterion]} "
        f"after {sel.exchanges} DETMAX "
        f"exchanges; wrote {args.out}"
    )


# what `h4 select`'s value of each criterion is (calib.design.selection's table)
CRITERION_MEANS = {
    "D": " (1/P log det of the scaled information matrix; larger is better)",
    "O1": " (Borm-Menq observability index; larger is better)",
    "O5": " (noise amplification index; larger is better)",
    "validation": " mm (expected RMS position error from the tracker noise alone; smaller is "
    "better)",
}


def _add_select(sub: Any) -> None:
    p = sub.add_parser(
        "select", help="choose the K configurations to measure from a candidate list"
    )
    p.add_argument("candidates", help="CSV with the six *_deg joint columns (other columns kept)")
    p.add_argument("--k", type=int, required=True, help="how many configurations to choose")
    p.add_argument("--model", default="parallelogram+compliance", help="model to design for")
    p.add_argument(
        "--criterion",
        default="D",
        help="D (D-optimal), O1 (observability index), O5 (noise amplification) or validation "
        "(the expected RMS position error in mm the tracker noise leaves over the candidates)",
    )
    p.add_argument(
        "--robot",
        default="smart_h4",
        help="robot description: a name in calib/robots/ (smart_h4, abb_irb120, ...) or a TOML",
    )
    p.add_argument("--position-only", action="store_true", help="the tracker measures positions")
    p.add_argument("--out", required=True, help="CSV of the chosen rows, in the order chosen")
    p.set_defaults(func=_select)

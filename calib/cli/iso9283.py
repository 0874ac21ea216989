"""`h4 iso9283`: the ISO 9283 pose accuracy and repeatability of a measurement file."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from calib.cli.common import (
    _check_robot,
    _in_order,
    add_frame_argument,
    check_frame,
    data_in_tracker,
    frame_line,
)


def _iso9283(args: argparse.Namespace) -> None:
    from calib.data.dataset import read_dataset
    from calib.fit.calibration import load_calibration
    from calib.use.iso9283 import figures_from_dataset, figures_table_markdown

    _in_order("iso9283", "CYCLES.csv PARAMS.json", args.params, args.data)
    check_frame(args.frame)
    cal = load_calibration(args.params)
    _check_robot(args, cal)
    data = data_in_tracker(cal, read_dataset(args.data, cal.model.robot.joint_columns), args.frame)
    frame = (
        frame_line(args.frame, args.data, args.params, "poses") if args.frame != "tracker" else ""
    )
    note = ""
    if args.register:  # issue 30: the frames of the cycles' set-up, the robot kept
        from calib.fit.registration import parse_frames
        from calib.use.iso9283 import figures_registered

        figs, reg = figures_registered(data, cal, parse_frames(args.register))
        where = "" if "split" in data.extra else " (the cycles themselves: AP partly absorbed)"
        note = (
            f"registered {' and '.join(reg.frames)} ({reg.dof} degrees of freedom, the robot "
            f"kept) on {reg.rows} rows{where}: median misfit {1e3 * reg.misfit_after:.3f} mm"
        )
    else:
        from calib.fit.registration import check_same_set_up

        check_same_set_up(cal, data)
        figs = figures_from_dataset(data, cal)
    if args.json:
        from calib.data.outputs import finite_json

        print(finite_json({p: f.to_dict() for p, f in figs.items()}))
        for line in (frame, note):
            if line:
                print(f"h4: {line}", file=sys.stderr)
        return
    print(figures_table_markdown(figs, f"ISO 9283 pose accuracy and repeatability: {data.path}"))
    for line in (frame, note):
        if line:
            print(line)


def _add_iso9283(sub: Any) -> None:
    p = sub.add_parser("iso9283", help="ISO 9283 AP and RP from measured cycles")
    p.add_argument("data", help="dataset CSV with pose_id (P1-P5) and cycle columns")
    p.add_argument(
        "params", help="PARAMS.json: its prediction at the commanded joints is the command pose"
    )
    p.add_argument("--robot", default=None, help="refuse a PARAMS.json of another robot")
    p.add_argument("--json", action="store_true", help="print the figures as JSON (mm, deg)")
    p.add_argument(
        "--register",
        metavar="FRAMES",
        help="the cycles measured in another set-up: fit these frames (base, tool, targets) "
        "on the file's split=calibration rows, the robot's parameters kept; the cycles are "
        "the other rows",
    )
    add_frame_argument(p, "the file's measured poses")
    p.set_defaults(func=_iso9283)

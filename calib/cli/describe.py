"""`h4 describe`: a robot description from a URDF, with what it means."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from calib.errors import CalibError


def _add_describe(sub: Any) -> None:
    p = sub.add_parser(
        "describe",
        help="a robot description from a URDF serial chain, or (--check) one checked against it",
    )
    p.add_argument("files", nargs="+", help="ROBOT.urdf; with --check: ROBOT.toml ROBOT.urdf")
    p.add_argument("--check", action="store_true", help="compare a description with the URDF")
    p.add_argument("--out", help="description TOML to write (not with --check)")
    p.add_argument("--base", help="the URDF link the chain starts at (default: the root)")
    p.add_argument("--tip", help="the URDF link the chain ends at (default: the only leaf)")
    p.add_argument("--name", help="the robot's name in the description (default: --out's stem)")
    p.add_argument("--poses", type=int, default=200, help="--check: random joints to compare")
    p.add_argument(
        "--urdf-joints",
        help='--check: the URDF joints from the controller\'s, e.g. "q1, q2, q3 + q2, q4, q5, q6"',
    )
    p.set_defaults(func=_describe)


def _describe(args: argparse.Namespace) -> int:
    from calib.robot import describe

    if args.check:
        if len(args.files) != 2 or args.out:
            raise CalibError("h4 describe --check ROBOT.toml ROBOT.urdf (and no --out)")
        from calib.robot.description import load_robot

        robot = load_robot(args.files[0])
        chain = describe.serial_chain(describe.read_urdf(args.files[1]), args.base, args.tip)
        urdf_joints = None
        if args.urdf_joints:
            urdf_joints = describe.parse_urdf_joints(
                args.urdf_joints, robot.joints, len(chain.joints)
            )
        res = describe.check_description(robot, chain, n=args.poses, urdf_joints=urdf_joints)
        print(
            f"{args.files[0]} against {args.files[1]} ({chain.base} -> {chain.tip}) at {res.n} "
            f"random joints: flange position {res.position * 1e3:.3g} mm, orientation "
            f"{math.degrees(res.orientation):.3g} deg"
        )
        if res.ok:
            return 0
        if res.first_bad is None and res.constant_flange_turn is not None:
            # every axis and the flange position agree: only the flange frame's convention
            # differs (the shipped ABB, FANUC and KUKA files against ROS-I's tool0), which the
            # calibration's identified tool frame absorbs; said, not refused
            print(
                "note: every joint axis and the flange position agree; the flange frame is "
                f"turned by a constant {math.degrees(res.constant_flange_turn):.6g} deg from "
                f"{chain.tip} (another flange-frame convention: the identified tool frame "
                "absorbs it, exports keep this description's)"
            )
            return 0
        if res.first_bad:
            where = f"first joint whose axis disagrees: {res.first_bad}"
        else:
            where = "every joint axis agrees: the flange frame differs"
        msg = f"h4: error: {args.files[0]}: does not match {args.files[1]} ({where})"
        print(msg, file=sys.stderr)
        return 2
    if len(args.files) != 1 or not args.out:
        raise CalibError("h4 describe ROBOT.urdf --out ROBOT.toml")
    from calib.data.outputs import plan_outputs

    plan = plan_outputs({"URDF": args.files[0]}, {"robot description": args.out})
    urdf = describe.read_urdf(args.files[0])
    chain = describe.serial_chain(urdf, args.base, args.tip)
    from calib.robot.description_checks import robot_name

    name = robot_name(args.name or Path(args.out).stem, "--name")
    text = describe.description_text(chain, urdf, name)
    plan.write({"robot description": text})
    print(
        f"{len(chain.joints)} joints {chain.base} -> {chain.tip}: wrote {args.out} (joint map: "
        "the identity; set it to your controller's convention, docs/own-robot.md)"
    )
    return 0

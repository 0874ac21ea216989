"""`h4 compensate`: the joints that put the calibrated robot at given poses (JOINTS.csv)."""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections.abc import Sequence
from typing import Any

from calib.cli.common import (
    _check_robot,
    _robot_input,
    _triple,
    _warn_outside,
    add_frame_argument,
    check_frame,
    frame_line,
)
from calib.errors import CalibError


def _compensate(args: argparse.Namespace) -> None:
    import numpy as np

    from calib.data.dataset import read_targets
    from calib.data.outputs import plan_outputs
    from calib.fit.calibration import load_calibration
    from calib.fit.models import canonical_name
    from calib.use.compensation import compensate, largest_jump, program_gaps, targets_in_tracker

    check_frame(args.frame)

    plan = plan_outputs(
        {
            "parameters": args.params,
            "targets": args.targets,
            "robot description": _robot_input(args.robot),
        },
        {"joints": args.out},
    )
    cal = load_calibration(args.params)
    _check_robot(args, cal)
    if args.model is not None and canonical_name(args.model) != cal.model.name:
        raise CalibError(
            f"{args.params}: a calibration of model {cal.model.name!r}, not "
            f"{canonical_name(args.model)!r} (--model {args.model})"
        )
    cal, payload_note = _payload_calibration(cal, args)
    targets = read_targets(args.targets, cal.model.robot.joint_columns)
    skipped = [msg for _, msg in targets.bad]
    program = bool(args.program)
    counts_up = not program and _ordered(targets.extra.get("pose_id"))
    labels = [f"{targets.path}: {targets.row_label(i)}" for i in range(len(targets))]
    if len(targets):
        result = compensate(
            cal,
            targets_in_tracker(cal, targets.poses, args.frame),
            targets.q,
            has_orientation=targets.has_orientation,
            labels=labels,
            program=program,
            position_only=args.position_only,
        )
        ok = result.ok
        skipped += [r for r in result.reasons if r]
    else:
        ok = np.zeros(0, bool)
    if args.strict and skipped:
        raise CalibError(f"{skipped[0]} (--strict: nothing written; {len(skipped)} rows failed)")
    if not ok.any():
        raise CalibError(
            f"{args.targets}: no target could be compensated"
            + (f"; first: {skipped[0]}" if skipped else "")
        )
    from calib.data.dataset import dataset_csv

    idx = np.flatnonzero(ok)
    extra: dict[str, Sequence[object]] = {k: [v[i] for i in idx] for k, v in targets.extra.items()}
    extra["target_row"] = [int(targets.rows[i]) for i in idx]
    columns = cal.model.robot.joint_columns
    text = dataset_csv(result.q[idx], None, extra, columns=columns)
    # the nominal solution too, for comparison (h4 simulate --joints reads the *_deg columns)
    lines = text.splitlines()
    lines[0] += "," + ",".join(c.replace("_deg", "_nominal_deg") for c in columns)
    for k, i in enumerate(idx):
        lines[k + 1] += "," + ",".join(repr(math.degrees(v)) for v in result.q_nominal[i])
    plan.write({"joints": "\n".join(lines) + "\n"})
    _warn_outside(cal, result.q[idx], [targets.row_label(int(i)) for i in idx], targets.path)
    near = [i for i in idx if result.start[i] == "the nominal solution"]
    moved = np.degrees(np.abs(result.corrections[near]).max()) if near else 0.0
    print(
        f"{cal.model.name}: compensated {idx.size} of {idx.size + len(skipped)} targets "
        f"(largest joint correction {moved:.4f} deg); wrote {args.out}"
    )
    print(frame_line(args.frame, args.targets, args.params, "targets"))
    if payload_note:
        print(payload_note)
    if counts_up:
        print(
            f"note: {args.targets}: pose_id counts up from row to row; if the rows are an "
            "ordered program (each point continuing from the previous one), give --program"
        )
    elsewhere = [i for i in idx if result.start[i] not in ("", "the nominal solution")]
    if elsewhere:
        print(
            f"{len(elsewhere)} targets solved from another start than the nominal solution "
            f"(another configuration of the arm; first: {labels[elsewhere[0]]}, from "
            f"{result.start[elsewhere[0]]})"
        )
    if cal.correction is not None:
        print(_compensation_correction_line(cal, result, labels, idx))
    free = _free_turn_line(cal, targets, result, idx, args.position_only)
    if free:
        print(free)
    limited = np.flatnonzero(result.orientation_limited)
    if limited.size:
        worst = math.degrees(float(np.max(result.orientation_error[limited])))
        axes = len(cal.model.robot.joint_columns)
        if axes < 6:  # fewer axes than a pose has freedoms: no singularity, the robot's limit
            why = (
                f"{limited.size} targets: position exact, orientation as close as {axes} "
                f"axes allow (a {axes}-axis robot cannot set every turn of the flange)"
            )
        else:
            why = (
                f"{limited.size} targets at or near a singular configuration: position "
                "exact, orientation as close as the wrist allows near the nominal solution"
            )
        print(f"{why} (within {worst:.4g} deg; first: {labels[limited[0]]})")
    if program:
        jump = math.degrees(largest_jump(result.q, ok))
        nominal = math.degrees(largest_jump(result.q_nominal, ok))
        print(
            f"program of {len(targets)} points: largest joint jump between neighbours "
            f"{jump:.4f} deg (nominal program {nominal:.4f} deg)"
        )
        for a, b in program_gaps(ok):
            why = result.reasons[a].removeprefix(f"{labels[a]}: ")
            print(
                f"program gap: {labels[a]} to {targets.row_label(b)} ({b - a + 1} points) "
                f"not solved, the program goes on either side; first: {why}"
            )
    if skipped:
        print(f"skipped {len(skipped)} rows (not in {args.out}):")
        for msg in skipped:
            print(f"  {msg}")
            print(f"h4: warning: skipped {msg}", file=sys.stderr)


def _free_turn_line(cal: Any, targets: Any, result: Any, idx: Any, position_only: bool) -> str:
    """The line on the turns a position leaves free (every robot of more than 3 axes; on a
    4-axis palletizer the turn about the vertical): kept as the nominal solution's for rows
    without an orientation, left free with --position-only; how to ask otherwise."""
    import numpy as np

    from calib.use.joint_solve import orientation_from_nominal

    axes = len(cal.model.robot.joint_columns)
    rows = [int(i) for i in idx if position_only or not targets.has_orientation[i]]
    if axes <= 3 or not rows:
        return ""
    moved = orientation_from_nominal(
        cal.model, cal.x, cal.base_T, cal.tool_T, result.q[rows], result.q_nominal[rows]
    )
    worst = f"{math.degrees(float(np.nanmax(moved))):.3g}" if np.isfinite(moved).any() else "?"
    turns = "the turn" if axes == 4 else f"the {min(axes, 6) - 3} turns"
    what = f"{turns} {axes} axes set beyond a position"
    if position_only:
        return (
            f"{len(rows)} targets solved for their position only (--position-only): {what} "
            f"left free (up to {worst} deg from the nominal solution's orientation); without "
            "--position-only a row without qw,qx,qy,qz keeps that orientation"
        )
    return (
        f"{len(rows)} targets without orientation: {what} kept as the nominal solution's "
        f"(the uncorrected model's orientation at its joints: the probe within {worst} deg of "
        f"it, as close as {axes} axes allow); give the rows qw,qx,qy,qz to ask for another"
    )


def _compensation_correction_line(cal: Any, result: Any, labels: list[str], idx: Any) -> str:
    """compensate's line on the residual correction: applied, and the targets where it was
    reduced or zero (too far from every calibration configuration)."""
    import numpy as np

    if not cal.correction.active or result.outside is None:
        return "residual correction: none (the calibration chose none): the model alone"
    zero = [labels[i] for i in idx if result.zeroed[i]]
    reduced = [labels[i] for i in idx if result.outside[i] and not result.zeroed[i]]
    if not zero and not reduced:
        return f"residual correction applied at all {len(idx)} targets"
    shown = ", ".join((zero + reduced)[:4]) + (" ..." if len(zero + reduced) > 4 else "")
    n_ok = int(np.size(idx)) - len(zero) - len(reduced)
    return (
        f"residual correction applied in full at {n_ok} targets; returned to zero at "
        f"{len(zero)} and reduced at {len(reduced)} (too far from every calibration "
        f"configuration): {shown}"
    )


def _ordered(ids: Sequence[str] | None) -> bool:
    """pose_id values that end in integers increasing from row to row (p1, p2, ...): a
    program, in order."""
    import re

    if not ids or len(ids) < 2:
        return False
    nums = []
    for v in ids:
        m = re.search(r"(\d+)\s*$", v)
        if m is None:
            return False
        nums.append(int(m.group(1)))
    return all(b > a for a, b in itertools.pairwise(nums))


def _payload_calibration(cal: Any, args: argparse.Namespace) -> tuple[Any, str]:
    """The calibration for --payload-kg (and what it says), or as it is without the flag. The
    payload carried during calibration and the joint stiffnesses come from the flags, else from
    PARAMS.json and the robot description."""
    from calib.use.payload import Payload, payload_joints, with_payload

    if args.payload_kg is None:
        options = (
            ("--payload-com-mm", args.payload_com_mm),
            ("--calibration-payload-kg", args.calibration_payload_kg),
            ("--joint-stiffness", args.joint_stiffness),
        )
        given = [flag for flag, v in options if v is not None]
        if given:
            raise CalibError(f"{given[0]} needs --payload-kg")
        return cal, ""
    joints = payload_joints(cal.model)
    calibrated_with, recorded = _calibrated_with(cal, args)
    stiffness, described = _joint_stiffness(cal, args, joints)
    com = _triple(args.payload_com_mm, "--payload-com-mm") if args.payload_com_mm else (0, 0, 0)
    new, left = with_payload(
        cal,
        Payload(args.payload_kg, (1e-3 * com[0], 1e-3 * com[1], 1e-3 * com[2])),
        calibrated_with,
        stiffness,
    )
    note = (
        f"payload {args.payload_kg:g} kg (calibrated with {calibrated_with.mass_kg:g} kg"
        + (f", as {args.params} records" if recorded else "")
        + "): joint deflections recomputed"
        + (f"; stiffness of {described}" if described else "")
        + (f"; the model cannot express {left:.3g} rad RMS of the change" if left > 0 else "")
    )
    return new, note


def _calibrated_with(cal: Any, args: argparse.Namespace) -> tuple[Any, bool]:
    """The payload the robot carried when calibrated: --calibration-payload-kg, else the one
    PARAMS.json records (True); neither is an error."""
    from calib.use.payload import Payload, recorded_payload

    if args.calibration_payload_kg is not None:
        return Payload(args.calibration_payload_kg), False
    recorded = recorded_payload(cal, args.params)
    if recorded is None:
        raise CalibError(
            "--payload-kg needs --calibration-payload-kg (what the robot carried when it was "
            f"calibrated): {args.params} does not record it (h4 calibrate --payload-kg does)"
        )
    return recorded, True


def _joint_stiffness(
    cal: Any, args: argparse.Namespace, joints: Sequence[str]
) -> tuple[dict[str, float], str]:
    """The stiffness [Nm/rad] of each joint link in `joints`: --joint-stiffness, else the robot
    description's (--robot's file, else the one in PARAMS.json), and which came from where."""
    from calib.robot.description import load_robot

    robot = load_robot(args.robot) if args.robot is not None else cal.model.robot
    given = _stiffness_flag(args.joint_stiffness, joints) if args.joint_stiffness else {}
    described = {j: k for j, k in robot.joint_stiffness().items() if j in joints}
    stiffness = {**described, **given}
    missing = [j for j in joints if j not in stiffness]
    if missing:
        raise CalibError(
            f"--payload-kg needs the stiffness of joint link {missing[0]!r} [Nm/rad] (links "
            f"{', '.join(joints)}): stiffness_nm_per_rad in its [[links]] table of "
            f"{robot.path if args.robot else 'the robot description (--robot FILE.toml)'}, "
            f"or --joint-stiffness {missing[0]}=NM_PER_RAD"
        )
    used = [j for j in joints if j in described and j not in given]
    return stiffness, (f"{', '.join(used)} from {robot.path}" if used else "")


def _stiffness_flag(text: str, joints: Sequence[str]) -> dict[str, float]:
    """--joint-stiffness LINK=NM_PER_RAD,...; a link that is not one of `joints` is refused."""
    stiffness = {}
    for part in text.split(","):
        link, _, value = part.partition("=")
        try:
            stiffness[link.strip()] = float(value)
        except ValueError:
            raise CalibError(
                f"--joint-stiffness: {part!r} is not LINK=NM_PER_RAD (e.g. 2=1.5e6,2p=1.5e6)"
            ) from None
        if link.strip() not in joints:
            raise CalibError(
                f"--joint-stiffness: {link.strip()!r} is not a joint link the payload deflects "
                f"(links {', '.join(joints)})"
            )
    return stiffness


def _add_compensate(sub: Any) -> None:
    p = sub.add_parser(
        "compensate",
        help="joint commands that a calibrated model says reach target poses",
        description="Compensated joints for target probe poses: inverse kinematics with the "
        "calibrated model (from the nominal solution, keeping its configuration; at or near a "
        "singular wrist the position exact and the orientation as close as the wrist allows, "
        "the residual reported). Rows that cannot be solved "
        "(malformed, out of reach, singular, outside the limits) are named and skipped; the "
        "others are written. Exit status 0 when at least one row was written.",
    )
    p.add_argument("params", help="PARAMS.json from h4 calibrate")
    p.add_argument(
        "targets",
        help="CSV with the dataset's pose columns x_mm,y_mm,z_mm (or x_m,y_m,z_m)[,qw,qx,qy,qz] "
        "in the frame --frame names; optional *_deg (or *_rad) joint columns (the nominal "
        "program) seed the solve",
    )
    add_frame_argument(p, "the targets' poses")
    p.add_argument(
        "--out", required=True, help="JOINTS.csv to write (*_deg, *_nominal_deg, target_row)"
    )
    p.add_argument("--robot", help="fail unless PARAMS.json is a calibration of this robot")
    p.add_argument("--model", help="fail unless PARAMS.json is a calibration of this model")
    p.add_argument(
        "--strict", action="store_true", help="fail (and write nothing) if any row is skipped"
    )
    p.add_argument(
        "--program",
        action="store_true",
        help="the rows are an ordered program: each point continues from the previous one, "
        "smooth through singular configurations; reports the largest joint jump (wrapped) and "
        "any gap (only with this flag: a file whose pose_id counts up gets a note)",
    )
    p.add_argument(
        "--position-only",
        action="store_true",
        help="solve the positions only (needed to use a position-only calibration with "
        "targets that carry a quaternion)",
    )
    p.add_argument(
        "--payload-kg",
        type=float,
        help="the payload the robot will carry (Models 4, 5 and 6): its joint deflections are "
        "recomputed from the one it carried when calibrated",
    )
    p.add_argument("--payload-com-mm", help="its centre of mass X,Y,Z in the probe frame")
    p.add_argument(
        "--calibration-payload-kg",
        type=float,
        help="the payload carried during calibration (default: the one PARAMS.json records)",
    )
    p.add_argument(
        "--joint-stiffness",
        help="stiffness of the loop's joints, LINK=NM_PER_RAD,... (e.g. 2=1.5e6,2p=1.5e6; "
        "default: the robot description's stiffness_nm_per_rad)",
    )
    p.set_defaults(func=_compensate)

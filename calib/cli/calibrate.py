"""`h4 calibrate`: fit a model to a measurement file and write PARAMS.json beside its reports."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from calib.cli.common import (
    _add_fit_flags,
    _bounds,
    _checked_rows,
    _configurations,
    _fit_options,
    _report_doubts,
    _robot_input,
    _triple,
    level_flange_note,
)
from calib.errors import CalibError


def _side_path(out: str, suffix: str) -> Path:
    """PARAMS.json -> PARAMS<suffix> beside it (e.g. PARAMS.summary.md)."""
    p = Path(out)
    return p.with_name(p.stem + suffix) if p.suffix == ".json" else p.with_name(p.name + suffix)


def _calibrate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from calib.data.dataset import read_dataset
    from calib.data.outputs import plan_outputs
    from calib.fit.coverage import coverage_markdown
    from calib.fit.fit_dataset import calibrate_dataset
    from calib.fit.models import make_model
    from calib.fit.plausibility import refuse_doubtful
    from calib.fit.prior import report_markdown
    from calib.robot.description import load_robot
    from calib.use.export import calibrated_robot_toml, summary_markdown, targets_markdown

    payload = _carried_payload(args)
    robot_path = _side_path(args.out, ".robot.toml")
    summary_path = _side_path(args.out, ".summary.md")
    plan = plan_outputs(
        {"dataset": args.data, "robot description": _robot_input(args.robot)},
        {"parameters": args.out, "robot description": robot_path, "summary": summary_path},
    )
    robot = load_robot(args.robot)
    level_flange_note(args, robot)
    model = make_model(
        args.model, robot, base=not args.no_base, tool=not args.no_tool, closure=args.closure
    )
    data = read_dataset(args.data, robot.joint_columns, args.units).split("calibration")
    data = _checked_rows(data, robot, model)
    cal, found = calibrate_dataset(model, data, _fit_options(args, data), _bounds(args, robot))
    from calib.fit.guard import plain_fits, range_doubts
    from calib.fit.warm_start import start_of

    # the fits without each option start from this one (calib.fit.warm_start)
    plain = plain_fits(model, data, _fit_options(args, data), _bounds(args, robot), start_of(cal))
    found = [*found, *range_doubts(cal, plain, data.q)]
    if args.strict:
        refuse_doubtful(found)
    from calib.provenance import git_commit, versions

    made_by = {"versions": versions(), "git_commit": git_commit()}  # to reproduce it later
    extra = {**cal.extra, "doubtful": [d.message for d in found], **payload, **made_by}
    cal = replace(cal, extra=extra)
    toml_text, mismatch = calibrated_robot_toml(cal, source=str(args.out))
    summary = summary_markdown(cal, f"Calibration of {data.path}: {model.name}")
    summary += coverage_markdown(cal.extra.get("coverage") or {})
    summary += report_markdown(cal.extra.get("prior") or {})
    if payload:
        summary += _payload_line(payload["payload"])
    if cal.targets:
        summary += "\n" + targets_markdown(cal.targets)
    summary += (
        f"\nIdentified robot description: `{robot_path.name}` (predicts like "
        f"`{Path(args.out).name}` to {mismatch * 1e3:.1e} mm).\n"
    )
    if found:
        summary += "\n**Doubtful result** (exit status 3):\n\n" + "".join(
            f"- {d.message}\n" for d in found
        )
    plan.write({"parameters": cal.to_json(), "robot description": toml_text, "summary": summary})
    status = "converged" if cal.converged else "did NOT converge"
    last = cal.history[-1]
    print(
        f"{model.name}: {len(cal.model.parameters)} parameters from {cal.n_poses} "
        + (
            f"rows of {_configurations(data)} configurations, {len(cal.targets)} targets, "
            if cal.targets
            else "configurations, "
        )
        + f"{status} "
        f"in {cal.iterations} iterations; mean position residual "
        f"{last.mean_position * 1e3:.4f} mm; wrote {args.out}, {robot_path}, {summary_path}"
    )
    if cal.correction is not None:
        print(_correction_line(cal.correction))
    if cal.dropped:
        n_pos = int((~data.has_orientation).sum())
        print(
            f"dropped {len(cal.dropped)} parameters the data cannot identify ({n_pos} of "
            f"{len(data)} rows have no orientation): "
            + "; ".join(f"{n} ({why})" for n, why in cal.dropped)
        )
    if cal.robust is not None and cal.robust.rejected:
        print(f"rejected {len(cal.robust.rejected)} outlying rows (--no-robust keeps them):")
        for r in cal.robust.rejected:
            o = "" if r.orientation_deg is None else f", {r.orientation_deg:.4f} deg"
            print(f"  {r.label}: residual {r.position_mm:.3f} mm{o}")
    return _report_doubts(found)


def _correction_line(c: Any) -> str:
    """calibrate's line on the learned residual correction: what the inner cross-validation
    chose, against the model alone."""
    none = c.tried[0].score if c.tried else float("nan")
    if not c.active:
        return (
            f"residual correction: none (inner leave-one-configuration-out: no length scale and "
            f"regularisation lowers the held-out error, {none:.3g} sigma, by "
            f"{100 * 0.02:g}%): predictions are the model's alone"
        )
    best = min(t.score for t in c.tried)
    return (
        f"residual correction: length scale {c.length:g} rad, regularisation {c.rho:.3g} "
        f"(inner leave-one-configuration-out: held-out error {best:.3g} sigma against {none:.3g} "
        f"without); from {len(c.centres)} configurations, zero beyond "
        "3 length scales from them; not writable to a controller"
    )


def _carried_payload(args: argparse.Namespace) -> dict[str, Any]:
    """PARAMS.json's `payload` entry from `h4 calibrate --payload-kg [--payload-com-mm]`: what
    the robot carried while measured ({} without the flag: unknown)."""
    from calib.use.payload import Payload

    if args.payload_kg is None:
        if args.payload_com_mm is not None:
            raise CalibError("--payload-com-mm needs --payload-kg")
        return {}
    if not (math.isfinite(args.payload_kg) and args.payload_kg >= 0):
        raise CalibError(f"--payload-kg must be a mass >= 0 [kg], got {args.payload_kg}")
    com = _triple(args.payload_com_mm, "--payload-com-mm") if args.payload_com_mm else (0, 0, 0)
    com_m = (1e-3 * com[0], 1e-3 * com[1], 1e-3 * com[2])
    return {"payload": Payload(args.payload_kg, com_m).to_dict()}


def _payload_line(entry: dict[str, Any]) -> str:
    com = ", ".join(f"{1e3 * v:.1f}" for v in entry["com_m"])
    return (
        f"\nPayload carried during the measurements: {entry['mass_kg']:g} kg, centre of mass "
        f"({com}) mm in the probe frame (`h4 compensate --payload-kg` starts from it).\n"
    )


def _add_calibrate(sub: Any) -> None:
    p = sub.add_parser("calibrate", help="identify a model from a dataset CSV")
    p.add_argument("data", help="dataset CSV (interfaces.md); rows with split=calibration if any")
    _add_fit_flags(p)
    p.add_argument("--out", required=True, help="PARAMS.json to write")
    p.add_argument(
        "--strict",
        action="store_true",
        help="a doubtful result (exit status 3 otherwise) is an error: exit 2, nothing written",
    )
    p.add_argument(
        "--payload-kg",
        type=float,
        help="the payload the robot carried during the measurements, recorded in PARAMS.json "
        "for h4 compensate --payload-kg (default: not recorded, unknown)",
    )
    p.add_argument("--payload-com-mm", help="its centre of mass X,Y,Z in the probe frame")
    p.set_defaults(func=_calibrate)

"""The `h4` command line (interfaces.md): the calibration commands (calibrate, evaluate, check,
compensate, identifiability, select, export, iso9283, describe), which need nothing of the testbed.

The testbed adds its own commands (simulate, run, sweep, view) and `export --format mjcf` as a
plugin: a function that takes the `Commands` of the parser, named in pyproject.toml under the
entry-point group `h4.commands`. calib names no plugin, so `h4 calibrate` runs where the
testbed or MuJoCo cannot be imported; a plugin that cannot be imported leaves its commands out.

Bad input ends with one line on stderr that names the problem and exit status 2; no traceback,
no partial output file (every file is written to a temporary name and renamed).
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calib import campaign
from calib.errors import CalibError

PLUGIN_GROUP = "h4.commands"  # entry points: functions that add commands to `h4` (pyproject.toml)


@dataclass(frozen=True)
class Exporter:
    """One `h4 export --format`: the files it writes (role -> path, from --out) and their
    texts (calibration, --out, the PARAMS.json they come from -> role -> text)."""

    outputs: Callable[[Path], dict[str, Path]]
    texts: Callable[[Any, str, str], dict[str, str]]


@dataclass
class Commands:
    """What a plugin extends: the parser's subcommands (`sub.add_parser`) and the export formats
    (a format the parser accepts but nobody provides is refused when it is asked for)."""

    sub: Any  # argparse's subparsers action
    exporters: dict[str, Exporter] = field(default_factory=dict)


Plugin = Callable[[Commands], None]


def _side_path(out: str, suffix: str) -> Path:
    """PARAMS.json -> PARAMS<suffix> beside it (e.g. PARAMS.summary.md)."""
    p = Path(out)
    return p.with_name(p.stem + suffix) if p.suffix == ".json" else p.with_name(p.name + suffix)


def _robot_input(name: str | None) -> Path | None:
    """The robot description file a --robot value names, when it is a path (for the overlap
    check of inputs and outputs)."""
    return Path(name) if name is not None and Path(name).suffix else None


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
    model = make_model(
        args.model, robot, base=not args.no_base, tool=not args.no_tool, closure=args.closure
    )
    data = read_dataset(args.data, robot.joint_columns, args.units).split("calibration")
    data = _checked_rows(data, robot, model)
    cal, found = calibrate_dataset(model, data, _fit_options(args), _bounds(args, robot))
    from calib.fit.guard import plain_fits, range_doubts

    plain = plain_fits(model, data, _fit_options(args), _bounds(args, robot))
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


def _checked_rows(data: Any, robot: Any, model: Any) -> Any:
    """The rows a fit takes, as `h4 calibrate` checks them: joints not in radians under
    *_deg names, taken into the limits, measurements against the nominal robot."""
    from calib.fit.check import joint_units_finding
    from calib.fit.plausibility import check_measurements, dataset_into_limits

    radians = joint_units_finding(data, robot)
    if radians is not None:
        raise CalibError(radians.line(data.path))
    data = dataset_into_limits(robot, data)
    check_measurements(model, data)
    return data


def _crossvalidate(args: argparse.Namespace) -> int:
    from calib.data.outputs import finite_json, plan_outputs
    from calib.fit.crossvalidation import crossvalidate, report_markdown
    from calib.fit.models import make_model
    from calib.robot.description import load_robot

    outputs = {}
    if args.out:
        outputs = {"report": Path(args.out) / "crossvalidation.json",
                   "report text": Path(args.out) / "crossvalidation.md"}  # fmt: skip
    plan = plan_outputs({"dataset": args.data, "robot description": _robot_input(args.robot)},
                        outputs)  # fmt: skip
    robot = load_robot(args.robot)
    if "," in args.model:
        return _compare_models(args, robot, plan, outputs)
    model = make_model(
        args.model, robot, base=not args.no_base, tool=not args.no_tool, closure=args.closure
    )
    data, notes = _crossvalidation_rows(args, robot)
    data = _checked_rows(data, robot, model)
    register = _register_frames(args)
    if register:
        notes += (
            f"--register {','.join(register)}: each fold's held-out configurations are scored "
            "in a set-up registered on the other half of them, the calibration and the "
            "baseline alike (the robot's parameters kept)",
        )
    cv = crossvalidate(
        model, data, _fit_options(args), _bounds(args, robot),
        k=None if args.leave_one_out else args.folds, seed=args.seed, in_order=args.in_order,
        progress=_fold_progress, notes=notes, register=register,
    )  # fmt: skip
    if not cv.fitted:
        raise CalibError(f"{data.path}: every fold failed; fold 1: {cv.folds[0].error}")
    order = "in file order" if cv.in_order else f"seed {cv.seed}"
    how = "leave one configuration out" if cv.leave_one_out else f"{cv.k} folds, {order}"
    text = report_markdown(cv, f"Cross-validation of {model.name} on {data.path} ({how})")
    if outputs:
        plan.write({"report": finite_json(cv.to_dict(), indent=2) + "\n", "report text": text})
    print(finite_json(cv.to_dict()) if args.json else text, end="" if not args.json else "\n")
    warnings = [f"fold {f.fold}: {d}" for f in cv.doubtful for d in f.doubts]
    warnings += [f"fold {f.fold} failed: {f.error}" for f in cv.failed]
    return _report_doubts(warnings)


def _register_frames(args: argparse.Namespace) -> tuple[str, ...]:
    """--register's frames (calib.fit.registration.parse_frames), () without it."""
    from calib.fit.registration import parse_frames

    return parse_frames(args.register) if getattr(args, "register", None) else ()


def _compare_models(args: argparse.Namespace, robot: Any, plan: Any, outputs: dict) -> int:
    """`h4 crossvalidate --model A,B,...`: every model on the same folds, one comparison table
    and the model to use (calib.fit.model_choice); exit status as for one model, over all of them
    (2 only when no model fitted any fold)."""
    from calib.data.outputs import finite_json
    from calib.fit.model_choice import compare, comparison_markdown
    from calib.fit.models import make_model

    names = [n.strip() for n in args.model.split(",")]
    if _register_frames(args):
        raise CalibError("--register with several models: cross-validate one model at a time")
    if not all(names):
        raise CalibError(f"--model {args.model!r}: an empty model name in the list")
    models = [
        make_model(n, robot, base=not args.no_base, tool=not args.no_tool, closure=args.closure)
        for n in names
    ]
    data, notes = _crossvalidation_rows(args, robot)
    for model in models:
        data = _checked_rows(data, robot, model)
    c = compare(
        models, data, _fit_options(args), _bounds(args, robot),
        k=None if args.leave_one_out else args.folds, seed=args.seed, in_order=args.in_order,
        progress=_model_fold_progress, notes=notes,
    )  # fmt: skip
    if not any(cv.fitted for cv in c.results):
        first = c.results[0]
        raise CalibError(f"{data.path}: every fold of every model failed; {first.model} fold 1: "
                         f"{first.folds[0].error}")  # fmt: skip
    order = "in file order" if c.in_order else f"seed {c.seed}"
    how = "leave one configuration out" if c.leave_one_out else f"{c.k} folds, {order}"
    text = comparison_markdown(c, f"Models compared by cross-validation on {data.path} ({how})")
    if outputs:
        plan.write({"report": finite_json(c.to_dict(), indent=2) + "\n", "report text": text})
    print(finite_json(c.to_dict()) if args.json else text, end="" if not args.json else "\n")
    warnings = []
    for cv in c.results:
        if not cv.fitted:
            warnings.append(f"{cv.model}: every fold failed; fold 1: {cv.folds[0].error}")
            continue
        warnings += [f"{cv.model}: fold {f.fold}: {d}" for f in cv.doubtful for d in f.doubts]
        warnings += [f"{cv.model}: fold {f.fold} failed: {f.error}" for f in cv.failed]
    return _report_doubts(warnings)


def _model_fold_progress(name: str, result: Any, k: int) -> None:
    """`_fold_progress` with the model named: `h4: serial: fold I/K: ...`."""
    _fold_progress(result, k, f"{name}: ")


def _crossvalidation_rows(args: argparse.Namespace, robot: Any) -> tuple[Any, tuple[str, ...]]:
    """The rows to cross-validate: every row (a split column is ignored, with a note), or
    with --split NAME those of that split only."""
    from calib.data.dataset import read_dataset

    data = read_dataset(args.data, robot.joint_columns, args.units)
    if args.split:
        return data.split(args.split), ()
    if "split" in data.extra:
        return data, (
            f"{data.path}: its split column is ignored: every row is cross-validated "
            "(--split calibration uses those rows only)",
        )
    return data, ()


def _fold_progress(result: Any, k: int, prefix: str = "") -> None:
    """One stderr line per fold as it is done."""
    head = f"h4: {prefix}fold {result.fold}/{k}: {result.held_out_rows} rows held out"
    if result.error is not None:
        print(f"{head}: FAILED: {result.error}", file=sys.stderr, flush=True)
        return
    ratio = "" if result.ratio is None else f", ratio {result.ratio:.3f}"
    print(
        f"{head}: position mean {result.held_out.mean_mm:.4f} mm (nominal "
        f"{result.baseline.mean_mm:.4f} mm{ratio})" + (" doubtful" if result.doubts else ""),
        file=sys.stderr, flush=True,
    )  # fmt: skip


def _fit_options(args: argparse.Namespace) -> Any:
    """The FitOptions of `h4 calibrate`'s flags (--noise-mm, --noise-deg, --no-robust,
    --prior)."""
    from calib.fit.identify import FitOptions

    return FitOptions(
        sigma_pos=_positive(args.noise_mm, "--noise-mm") * 1e-3,
        sigma_rot=math.radians(_positive(args.noise_deg, "--noise-deg")),
        robust=not args.no_robust,
        rejection=args.rejection,
        prior=args.prior != "none",
    )


def _bounds(args: argparse.Namespace, robot: Any) -> tuple[float, float]:
    """The plausible link deviations (m, rad): --max-deviation-mm/-deg, else the robot's."""
    from calib.fit.plausibility import deviation_bounds

    return deviation_bounds(
        robot,
        None if args.max_deviation_mm is None else
        _positive(args.max_deviation_mm, "--max-deviation-mm") * 1e-3,
        None if args.max_deviation_deg is None else
        math.radians(_positive(args.max_deviation_deg, "--max-deviation-deg")),
    )  # fmt: skip


def _carried_payload(args: argparse.Namespace) -> dict[str, Any]:
    """PARAMS.json's `payload` entry from `h4 calibrate --payload-kg [--payload-com-mm]`: what
    the robot carried while measured ({} without the flag: unknown)."""
    from calib.use.compensation import Payload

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


def _report_doubts(found: Sequence[object]) -> int:
    """A warning line per doubt on stderr; exit status 3 if any (DOUBTFUL), else 0."""
    for d in found:
        print(f"h4: warning: doubtful: {getattr(d, 'message', d)}", file=sys.stderr)
    return DOUBTFUL if found else 0


def _warn_outside(cal: Any, q: Any, labels: Any, what: str) -> None:
    """One warning line on stderr naming the rows whose joints leave the ranges the
    calibration covered (calib.fit.coverage); the exit status is not changed."""
    from calib.fit.coverage import outside_warning

    line = outside_warning(cal, q, labels, what)
    if line is not None:
        print(f"h4: warning: {line}", file=sys.stderr)


REGISTER_HELP = (
    "a later set-up: fit these frames to the file, the robot's parameters kept: base, tool "
    "(either or both) or targets (the target offsets only), e.g. base,tool; on its "
    "split=calibration rows when it has a split column (the statistics then on --split, "
    "default validation), else on every row"
)
DOUBTFUL = 3  # exit status of a result the tool doubts (docs/getting-started.md, interfaces.md)


def _check_robot(args: argparse.Namespace, cal: object) -> None:
    """With --robot, refuse a PARAMS.json that calibrates another robot."""
    from calib.robot.description import load_robot

    if getattr(args, "robot", None) is None:
        return
    robot = load_robot(args.robot)
    have = cal.model.robot.name  # type: ignore[attr-defined]
    if robot.name != have:
        raise CalibError(
            f"{args.params}: calibrated for robot {have!r}, not {robot.name!r} "
            f"(--robot {args.robot})"
        )


def _compensate(args: argparse.Namespace) -> None:
    import numpy as np

    from calib.data.dataset import read_targets
    from calib.data.outputs import plan_outputs
    from calib.fit.identify import load_calibration
    from calib.fit.models import canonical_name
    from calib.use.compensation import compensate, largest_jump, program_gaps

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
            targets.poses,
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
    limited = np.flatnonzero(result.orientation_limited)
    if limited.size:
        worst = math.degrees(float(np.max(result.orientation_error[limited])))
        print(
            f"{limited.size} targets at or near a singular configuration: position exact, "
            f"orientation as close as the wrist allows near the nominal solution (within "
            f"{worst:.4g} deg; first: {labels[limited[0]]})"
        )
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
    from calib.use.compensation import Payload, payload_joints, with_payload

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
    from calib.use.compensation import Payload, recorded_payload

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


def _triple(text: str, flag: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(p) for p in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(c) for c in v):
        raise CalibError(f"{flag}: expected three numbers X,Y,Z, got {text!r}")
    return v[0], v[1], v[2]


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
        f"{model.name}: {sel.criterion} = {sel.value:.6g} after {sel.exchanges} DETMAX "
        f"exchanges; wrote {args.out}"
    )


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
        from calib.fit.targets import analyse_rows, has_target_columns, rows_from_dataset

        n, rows_text = len(data), _rows_text(data)
        if has_target_columns(data):  # several targets: their offsets are parameters too
            names, a = analyse_rows(model, rows_from_dataset(data))
        else:  # at the base and tool registered from the measurements, as a fit starts:
            # a probe's offset from the flange decides what positions identify
            from calib.fit.identify import register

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


def _positive(value: float, flag: str) -> float:
    if not (value > 0 and math.isfinite(value)):
        raise CalibError(f"{flag} must be a positive number, got {value}")
    return value


def _in_order(command: str, usage: str, params: str, data: str) -> None:
    """Refuse a PARAMS.json and a dataset given the other way round (evaluate takes PARAMS.json
    first, iso9283 the dataset first, as their contracts say), naming the order, instead of a
    JSON error about a CSV file."""
    if params.lower().endswith(".csv") and data.lower().endswith(".json"):
        raise CalibError(
            f"{params} and {data} are the other way round: the order is h4 {command} {usage}"
        )


def _evaluate(args: argparse.Namespace) -> int:
    from calib.data.dataset import read_dataset
    from calib.data.outputs import finite_json
    from calib.fit.evaluation import error_stats, predicted_errors
    from calib.fit.identify import load_calibration
    from calib.fit.plausibility import dataset_into_limits

    _in_order("evaluate", "PARAMS.json DATA.csv", args.params, args.data)
    cal = load_calibration(args.params)
    _check_robot(args, cal)
    data = read_dataset(args.data, cal.model.robot.joint_columns, args.units)
    if args.split and not args.register:  # --register splits itself: frames, then statistics
        data = data.split(args.split)
    data = dataset_into_limits(cal.model.robot, data)
    _warn_outside(cal, data.q, data.row_label, data.path)
    if args.register:  # issue 30: a later set-up's frames fitted, the robot kept
        return _evaluate_registered(args, cal, data)
    from calib.errors import SingularConfigurationError
    from calib.fit.registration import check_same_set_up

    try:  # by chunks of rows (issue 24): a million rows in bounded memory
        errors = predicted_errors(cal, data, _row_targets(cal, data))
        check_same_set_up(cal, data, misfit=errors.median_position())
    except SingularConfigurationError as exc:
        if exc.pose is None:
            raise
        raise exc.named(f"{data.path}: {data.row_label(exc.pose)}") from None
    stats = error_stats(errors, per_pose=False)
    # a calibration that was doubtful makes its evaluation doubtful too (exit status 3)
    doubtful = [f"{args.params}: {r}" for r in cal.extra.get("doubtful", [])]
    correction = _correction_report(cal, data)
    if correction is not None:
        stats["residual_correction"] = correction
    if args.json:
        print(finite_json(stats))
        return _report_doubts(doubtful)
    p, o = stats["position_mm"], stats["orientation_deg"]
    print(f"{cal.model.name} on {data.path} ({_rows_text(data)})")
    print(f"  position error [mm]:    mean {p['mean']:.4f}  std {p['std']:.4f}  max {p['max']:.4f}")
    print(
        f"  orientation error [deg]: mean {o['mean']:.5f}  std {o['std']:.5f}  max {o['max']:.5f}"
        if o["mean"] is not None
        else "  orientation error [deg]: n/a (no row of the dataset has an orientation)"
    )
    if correction is not None:
        print("  " + correction["text"])
    return _report_doubts(doubtful)


def _evaluate_registered(args: argparse.Namespace, cal: Any, data: Any) -> int:
    """`h4 evaluate --register FRAMES` (calib.fit.registration.evaluate_registered)."""
    from calib.data.outputs import finite_json
    from calib.fit.registration import evaluate_registered, parse_frames

    _row_targets(cal, data)  # a target the calibration does not know, refused by row
    result = evaluate_registered(cal, data, parse_frames(args.register), args.split)
    doubtful = [f"{args.params}: {r}" for r in cal.extra.get("doubtful", [])]
    if not result.registration.converged:
        doubtful.append(f"{data.path}: the registration did not converge")
    if args.json:
        print(finite_json(result.to_dict()))
        return _report_doubts(doubtful)
    p, o = result.stats["position_mm"], result.stats["orientation_deg"]
    print(f"{cal.model.name} on {data.path} ({_rows_text(result.scored)})")
    print(f"  {result.note()}")
    print(f"  position error [mm]:    mean {p['mean']:.4f}  std {p['std']:.4f}  max {p['max']:.4f}")
    if o["mean"] is not None:
        print(
            f"  orientation error [deg]: mean {o['mean']:.5f}  std {o['std']:.5f}  "
            f"max {o['max']:.5f}"
        )
    return _report_doubts(doubtful)


def _correction_report(cal: Any, data: Any) -> dict[str, Any] | None:
    """What a +residual calibration's correction did on `data`'s rows: chosen or not, its
    size and std, the rows where it was reduced or returned to zero (far from every
    calibration configuration); None without a correction."""
    import numpy as np

    from calib.fit.residual import D_INSIDE, D_OUTSIDE

    c = cal.correction
    if c is None:
        return None
    if not c.active:
        text = "residual correction: none (the calibration's inner cross-validation chose none)"
        return {"active": False, "text": text, "outside": [], "zero": []}
    p = c.predict(data.q, std=True)
    size = np.linalg.norm(p.f[:, 3:], axis=1) * 1e3
    std = np.linalg.norm(p.std[:, 3:], axis=1) * 1e3
    outside = [data.row_label(int(i)) for i in np.flatnonzero(p.outside & ~p.zeroed)]
    zero = [data.row_label(int(i)) for i in np.flatnonzero(p.zeroed)]
    text = (
        f"residual correction: position mean {size.mean():.4f} max {size.max():.4f} mm "
        f"(std mean {std.mean():.4f} mm); "
    )
    if not outside and not zero:
        text += f"every row within {D_INSIDE:g} length scales of a calibration configuration"
    else:
        text += (
            f"returned to zero at {len(zero)} rows (over {D_OUTSIDE:g} length scales from every "
            f"calibration configuration), reduced at {len(outside)}: "
            + ", ".join((zero + outside)[:6])
            + (" ..." if len(zero + outside) > 6 else "")
        )
    return {"active": True, "text": text, "position_mm_mean": float(size.mean()),
            "position_mm_max": float(size.max()), "std_mm_mean": float(std.mean()),
            "outside": outside, "zero": zero}  # fmt: skip


def _joints_only(path: str, robot: Any) -> Any:
    """A candidate file's joints [rad] by the joint rule (the robot's `*_deg` columns and no
    measured positions, as `h4 select` takes), or None for a dataset with measurements."""
    from calib.data.dataset import read_joint_table, read_table
    from calib.fit.plausibility import check_loop, joints_into_limits

    header, _ = read_table(path)
    if any(c in header for c in ("x_mm", "x_m", "x")):
        return None
    q, lines = read_joint_table(path, robot.joint_columns)
    check_loop(robot, q, lambda i: f"{path}: row {lines[i]}")
    return joints_into_limits(robot, q, path, lines)


def _rows_text(data: Any) -> str:
    """What a dataset's rows are: `N poses` (one per configuration), or with a target column
    `N rows of C configurations, T targets` (a row is one target at one configuration)."""
    if "target" not in data.extra:
        return f"{len(data)} configurations"
    targets = len({t.strip() for t in data.extra["target"]})
    return f"{len(data)} rows of {_configurations(data)} configurations, {targets} targets"


def _configurations(data: Any) -> int:
    """How many configurations a dataset's rows measure (calib.fit.targets.configuration_keys)."""
    from calib.fit.targets import configuration_keys

    return len(set(configuration_keys(data)))


def _row_targets(cal: Any, data: Any) -> list[str]:
    """The target each row measured: the dataset's target column, or the calibration's one
    target; a row naming a target the calibration does not know is refused by row."""
    known = [t.name for t in cal.targets]
    if "target" in data.extra:
        names = [t.strip() for t in data.extra["target"]]
        for i, t in enumerate(names):
            if known and t not in known:
                raise CalibError(
                    f"{data.path}: {data.row_label(i)}, column target: {t!r} is not a target of "
                    f"the calibration ({', '.join(known)})"
                )
        return names
    if len(known) > 1:
        raise CalibError(
            f"{data.path}: no target column, and the calibration has several targets "
            f"({', '.join(known)})"
        )
    return known * len(data)


def _export(args: argparse.Namespace, formats: dict[str, Exporter]) -> None:
    from calib.data.outputs import plan_outputs
    from calib.fit.identify import load_calibration

    exporter = formats.get(args.format)
    if exporter is None:
        raise CalibError(
            f"--format {args.format} needs the MuJoCo testbed, which cannot be imported here"
        )
    plan = plan_outputs(
        {"parameters": args.params, "robot description": _robot_input(args.robot)},
        exporter.outputs(Path(args.out)),
    )
    cal = load_calibration(args.params)
    _check_robot(args, cal)
    corrected = cal.correction is not None
    if corrected:
        from dataclasses import replace

        cal = replace(cal, correction=None)
    texts = exporter.texts(cal, args.out, args.params)
    if corrected:
        texts = {role: _without_correction(role, t, plan[role]) for role, t in texts.items()}
    plan.write(texts)  # all or none
    written = ", ".join(str(plan[role]) for role in texts)
    print(f"{cal.model.name} of {cal.model.robot.name}: wrote {written}")
    if corrected:
        print(
            f"h4: warning: {args.params}'s residual correction (+residual) cannot be written to "
            f"a controller: {args.format} has the model's parameters alone",
            file=sys.stderr,
        )


def _without_correction(role: str, text: str, path: Path) -> str:
    """An export's text with the plain statement that the residual correction is not in it
    (markdown: a paragraph; XML: a comment after the declaration; TOML: comment lines)."""
    from calib.use.export import CORRECTION_NOT_EXPORTED

    if path.suffix == ".md":
        return text.rstrip() + "\n\n" + CORRECTION_NOT_EXPORTED.replace("\n", " ") + "\n"
    if path.suffix in (".urdf", ".xml"):
        note = "<!-- " + CORRECTION_NOT_EXPORTED.replace("--", "-") + " -->\n"
        if text.startswith("<?xml"):
            head, _, rest = text.partition("\n")
            return head + "\n" + note + rest
        return note + text
    if path.suffix == ".toml":
        return "".join(f"# {line}\n" for line in CORRECTION_NOT_EXPORTED.splitlines()) + text
    return text  # a CSV table: its .md says it


def _urdf_texts(cal: Any, out: str, source: str) -> dict[str, str]:
    from calib.use.urdf import urdf_text

    return {"urdf": urdf_text(cal, source=source)}


def _table_texts(cal: Any, out: str, source: str) -> dict[str, str]:
    from calib.use import export

    return {
        "table": export.parameter_table_csv(cal),
        "table text": export.parameter_table_markdown(cal),
    }


EXPORTERS = {
    "urdf": Exporter(lambda out: {"urdf": out}, _urdf_texts),
    "table": Exporter(
        lambda out: {"table": out.with_suffix(".csv"), "table text": out.with_suffix(".md")},
        _table_texts,
    ),
}


def _iso9283(args: argparse.Namespace) -> None:
    from calib.data.dataset import read_dataset
    from calib.fit.identify import load_calibration
    from calib.use.iso9283 import figures_from_dataset, figures_table_markdown

    _in_order("iso9283", "CYCLES.csv PARAMS.json", args.params, args.data)
    cal = load_calibration(args.params)
    _check_robot(args, cal)
    data = read_dataset(args.data, cal.model.robot.joint_columns)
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
        if note:
            print(f"h4: {note}", file=sys.stderr)
        return
    print(figures_table_markdown(figs, f"ISO 9283 pose accuracy and repeatability: {data.path}"))
    if note:
        print(note)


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


def _add_fit_flags(p: Any) -> None:
    """The flags of a fit, shared by `h4 calibrate` and `h4 crossvalidate`."""
    p.add_argument(
        "--model",
        required=True,
        help="serial, parallelogram, serial+compliance, parallelogram+compliance, "
        "parallelogram+gravity, serial+gravity (aliases 1-6); crossvalidate also takes a "
        "comma-separated list (A,B,...) to compare them on the same folds",
    )
    p.add_argument(
        "--units", choices=["m", "mm"], help="positions' unit (default: from the column names)"
    )
    p.add_argument(
        "--robot",
        default="smart_h4",
        help="robot description: a name in calib/robots/ (smart_h4, abb_irb120, ...) or a TOML",
    )
    p.add_argument("--noise-mm", type=float, default=0.05, help="position std for weighting")
    p.add_argument("--noise-deg", type=float, default=0.01, help="orientation std for weighting")
    p.add_argument(
        "--no-base", action="store_true", help="measurements are in the robot base frame"
    )
    p.add_argument("--no-tool", action="store_true", help="measurements are of the flange itself")
    p.add_argument(
        "--closure",
        default="planar",
        choices=["planar", "spatial"],
        help="loop closure of the parallelogram models: the paper's planar four-bar, or the "
        "spatial one (frame 4' on the joint-3 axis) that also sees out-of-plane loop errors",
    )
    p.add_argument(
        "--no-robust",
        action="store_true",
        help="keep every row (default: reject outlying rows, listed on output and in PARAMS.json)",
    )
    p.add_argument(
        "--rejection",
        choices=["neighbours", "misfit"],
        default="neighbours",
        help="what makes a row an outlier: neighbours (default), fitting worse than the rest AND "
        "disagreeing with the rows near it in joint space or its configuration's other targets; "
        "misfit, fitting worse alone (rejects a sweep's end the model merely fits badly)",
    )
    p.add_argument(
        "--prior",
        choices=["description", "none"],
        default="description",
        help="MAP fit with a Gaussian prior on the chain's link deviations, its sizes from the "
        "description's [plausibility] prior_length_m / prior_angle_deg (default 2 mm, 0.2 deg), "
        "so a direction the data barely determine moves only as far as they pay for; none: "
        "plain least squares (docs/real-campaigns.md)",
    )
    p.add_argument(
        "--max-deviation-mm",
        type=float,
        help="largest plausible identified link length deviation (default: the description's)",
    )
    p.add_argument(
        "--max-deviation-deg",
        type=float,
        help="largest plausible identified link angle deviation (default: the description's)",
    )


def _add_crossvalidate(sub: Any) -> None:
    p = sub.add_parser(
        "crossvalidate",
        help="held-out errors of a calibration from one campaign, against the nominal robot",
        description="K-fold cross-validation by configuration (all rows of a configuration "
        "stay together): each fold fitted on the others as h4 calibrate fits a file, its "
        "held-out rows predicted, and the nominal robot with only base, tool and target "
        "offsets registered on the same training rows as the baseline. Exit status 3 when "
        "any fold's fit is doubtful or failed. Never writes into its input.",
    )
    p.add_argument("data", help="dataset CSV (every row; a split column is ignored)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--folds", type=int, default=5, help="number of folds K (default 5)")
    how.add_argument("--leave-one-out", action="store_true", help="one fold per configuration")
    p.add_argument("--seed", type=int, default=0, help="shuffles the configurations (default 0)")
    p.add_argument(
        "--in-order",
        action="store_true",
        help="no shuffle: configuration i (in file order) goes to fold i mod K (every K-th)",
    )
    p.add_argument("--split", help="only the rows with this split value (e.g. calibration)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--out", help="folder for crossvalidation.json and crossvalidation.md")
    p.add_argument(
        "--register",
        metavar="FRAMES",
        help="score each fold as after a new set-up: these frames (base, tool, targets) "
        "registered on half of its held-out configurations predict the other half, the "
        "calibration and the baseline alike",
    )
    _add_fit_flags(p)
    p.set_defaults(func=_crossvalidate)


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
        help="CSV with the dataset's pose columns x_mm,y_mm,z_mm[,qw,qx,qy,qz] in the "
        "measurement frame; optional *_deg joint columns (the nominal program) seed the solve",
    )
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
        help="D (D-optimal), O1, O5 (noise amplification) or validation (expected error)",
    )
    p.add_argument(
        "--robot",
        default="smart_h4",
        help="robot description: a name in calib/robots/ (smart_h4, abb_irb120, ...) or a TOML",
    )
    p.add_argument("--position-only", action="store_true", help="the tracker measures positions")
    p.add_argument("--out", required=True, help="CSV of the chosen rows, in the order chosen")
    p.set_defaults(func=_select)


def _add_evaluate(sub: Any) -> None:
    p = sub.add_parser("evaluate", help="residuals of a calibrated model on a dataset")
    p.add_argument("params", help="PARAMS.json from h4 calibrate")
    p.add_argument("data", help="dataset CSV")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON")
    p.add_argument("--split", help="only rows with this split value (e.g. validation)")
    p.add_argument("--robot", help="fail unless PARAMS.json is a calibration of this robot")
    p.add_argument(
        "--units", choices=["m", "mm"], help="positions' unit (default: from the column names)"
    )
    p.add_argument("--register", metavar="FRAMES", help=REGISTER_HELP)
    p.set_defaults(func=_evaluate)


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


def _add_export(sub: Any, formats: dict[str, Exporter]) -> None:
    p = sub.add_parser("export", help="the calibrated robot as MJCF, URDF or a parameter table")
    p.add_argument("params", help="PARAMS.json of h4 calibrate")
    p.add_argument(
        "--format",
        required=True,
        choices=["mjcf", "urdf", "table"],
        help="mjcf: a MuJoCo twin (and scene.xml); urdf: a serial chain for ROS; table: the "
        "parameters per link as CSV and Markdown, for a controller (docs/export.md says which "
        "model goes where)",
    )
    p.add_argument("--out", required=True, help="file to write (table: FILE.csv and FILE.md)")
    p.add_argument("--robot", default=None, help="refuse a PARAMS.json of another robot")
    p.set_defaults(func=functools.partial(_export, formats=formats))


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
    p.set_defaults(func=_iso9283)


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


class _VersionAction(argparse.Action):
    """`h4 --version`: the versions are looked up only when asked for (a git call costs time)."""

    def __init__(self, option_strings: Sequence[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        from calib.provenance import version_text

        print(version_text())
        parser.exit()


def build_parser(
    plugins: Sequence[Plugin] = (), settings: campaign.Campaign | None = None
) -> argparse.ArgumentParser:
    """The calibration commands, and those each plugin adds (a plugin that cannot import what it
    needs adds nothing, and the parser's epilog says so); `settings` (an h4.toml) fill the
    options the command line leaves out (calib.campaign)."""
    parser = campaign.CampaignParser(
        prog="h4",
        description="Calibrate parallelogram robots (To & Webb 2012) against a MuJoCo testbed.",
    )
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="print the h4 version, its git commit (from a checkout) and the library versions",
    )
    commands = Commands(parser.add_subparsers(dest="command", required=True), dict(EXPORTERS))
    for add in (_add_calibrate, _add_compensate, _add_identifiability, _add_select, _add_evaluate):
        add(commands.sub)
    _add_crossvalidate(commands.sub)
    _add_check(commands.sub)
    _add_export(commands.sub, commands.exporters)
    _add_iso9283(commands.sub)
    _add_describe(commands.sub)
    campaign.add_init(commands.sub)
    missing = []
    for plugin in plugins:
        try:
            plugin(commands)
        except ImportError as exc:
            missing.append(str(exc))
    if missing:
        parser.epilog = "Commands not available here: " + "; ".join(missing)
    campaign.install(parser, settings or campaign.Campaign())
    return parser


def installed_plugins() -> list[Plugin]:
    """The plugins installed under PLUGIN_GROUP, each imported only when the parser is built (one
    that cannot be imported, the testbed without MuJoCo say, then adds nothing)."""
    from importlib.metadata import entry_points

    return [functools.partial(_load_and_register, ep) for ep in entry_points(group=PLUGIN_GROUP)]


def _load_and_register(entry_point: Any, commands: Commands) -> None:
    """Import a plugin and let it add its commands (an ImportError is build_parser's to note)."""
    entry_point.load()(commands)


def main(argv: Sequence[str] | None = None, plugins: Sequence[Plugin] | None = None) -> int:
    """`h4`: parse `argv` with the calibration commands and those of `plugins` (default: the
    installed ones) and run the command; its CalibError or OSError is one line and status 2."""
    args = None
    try:  # the parser too: building it imports the plugins, which a Ctrl-C may interrupt
        settings = campaign.find_campaign(sys.argv[1:] if argv is None else argv)
        parser = build_parser(installed_plugins() if plugins is None else plugins, settings)
        args = parser.parse_args(argv)
        status = args.func(args)
        campaign.say_default_robot(args, settings)
    except CalibError as exc:
        print(f"h4: error: {campaign.explained(exc, args)}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename is not None else ""
        print(f"h4: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("h4: interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


if __name__ == "__main__":
    sys.exit(main())

"""`h4 crossvalidate`: the held-out error of a fit, fold by fold, and of models compared."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from calib.cli.common import (
    _add_fit_flags,
    _bounds,
    _checked_rows,
    _fit_options,
    _report_doubts,
    _robot_input,
    level_flange_note,
)
from calib.errors import CalibError


def _crossvalidate(args: argparse.Namespace) -> int:
    from calib.data.outputs import finite_json, plan_outputs
    from calib.fit.crossvalidation import crossvalidate, report_markdown
    from calib.fit.models import make_model
    from calib.robot.description import load_robot

    workers = _workers(args)
    outputs = {}
    if args.out:
        outputs = {"report": Path(args.out) / "crossvalidation.json",
                   "report text": Path(args.out) / "crossvalidation.md"}  # fmt: skip
    plan = plan_outputs({"dataset": args.data, "robot description": _robot_input(args.robot)},
                        outputs)  # fmt: skip
    robot = load_robot(args.robot)
    level_flange_note(args, robot)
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
        model, data, _fit_options(args, data), _bounds(args, robot),
        k=None if args.leave_one_out else args.folds, seed=args.seed, in_order=args.in_order,
        progress=_fold_progress, notes=notes, register=register, workers=workers,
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


def _workers(args: argparse.Namespace) -> int | None:
    """--workers N (at least 1; 1: the folds one after the other, as without it)."""
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise CalibError(f"--workers must be at least 1, got {workers}")
    return workers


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
        models, data, _fit_options(args, data), _bounds(args, robot),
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
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="run the folds on N local Dask worker processes (the same results; default: "
        "one after the other)",
    )
    _add_fit_flags(p)
    p.set_defaults(func=_crossvalidate)

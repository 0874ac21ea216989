"""`h4 evaluate`: a calibration's error on a measurement file it was not fitted to."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from calib.cli.common import (
    _check_robot,
    _in_order,
    _report_doubts,
    _rows_text,
    _warn_outside,
    add_frame_argument,
    check_frame,
    data_in_tracker,
    frame_line,
)
from calib.errors import CalibError

REGISTER_HELP = (
    "a later set-up: fit these frames to the file, the robot's parameters kept: base, tool "
    "(either or both) or targets (the target offsets only), e.g. base,tool; on its "
    "split=calibration rows when it has a split column (the statistics then on --split, "
    "default validation), else on every row"
)


def _evaluate(args: argparse.Namespace) -> int:
    from calib.data.dataset import read_dataset
    from calib.data.outputs import finite_json
    from calib.fit.calibration import load_calibration
    from calib.fit.evaluation import error_stats, predicted_errors
    from calib.fit.plausibility import dataset_into_limits

    _in_order("evaluate", "PARAMS.json DATA.csv", args.params, args.data)
    check_frame(args.frame)
    cal = load_calibration(args.params)
    _check_robot(args, cal)
    data = read_dataset(args.data, cal.model.robot.joint_columns, args.units)
    data = data_in_tracker(cal, data, args.frame)
    if args.frame != "tracker":  # on stderr: the statistics (--json) stay one JSON object
        print(f"h4: {frame_line(args.frame, args.data, args.params, 'poses')}", file=sys.stderr)
    if args.split and "split" not in data.extra:
        print(
            f"h4: warning: {data.path} has no split column: --split {args.split} scores every "
            "row, the calibration's own rows included",
            file=sys.stderr,
        )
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
        raise exc.named(
            f"{data.path}: {data.row_label(exc.pose)}", path=str(data.path), row=data.line(exc.pose)
        ) from None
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
    add_frame_argument(p, "the file's measured poses")
    p.set_defaults(func=_evaluate)

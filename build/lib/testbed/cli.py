"""The `h4` command line (interfaces.md): simulate, calibrate, compensate, evaluate, run, view.

Bad input ends with one line on stderr that names the problem and exit status 2; no traceback,
no partial output file (every file is written to a temporary name and renamed).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from calib.errors import CalibError


def _side_path(out: str, suffix: str) -> Path:
    """PARAMS.json -> PARAMS<suffix> beside it (e.g. PARAMS.summary.md)."""
    p = Path(out)
    return p.with_name(p.stem + suffix) if p.suffix == ".json" else p.with_name(p.name + suffix)


def _calibrate(args: argparse.Namespace) -> None:
    from calib.dataset import atomic_write_text, read_dataset
    from calib.description import load_robot
    from calib.export import calibrated_robot_toml, summary_markdown
    from calib.identify import identify_dataset
    from calib.models import make_model

    data = read_dataset(args.data).split("calibration")
    robot = load_robot(args.robot)
    model = make_model(
        args.model, robot, base=not args.no_base, tool=not args.no_tool, closure=args.closure
    )
    cal = identify_dataset(
        model,
        data,
        sigma_pos=_positive(args.noise_mm, "--noise-mm") * 1e-3,
        sigma_rot=math.radians(_positive(args.noise_deg, "--noise-deg")),
        robust=not args.no_robust,
    )
    robot_path = _side_path(args.out, ".robot.toml")
    summary_path = _side_path(args.out, ".summary.md")
    toml_text, mismatch = calibrated_robot_toml(cal, source=str(args.out))
    summary = summary_markdown(cal, f"Calibration of {data.path}: {model.name}")
    summary += (
        f"\nIdentified robot description: `{robot_path.name}` (predicts like "
        f"`{Path(args.out).name}` to {mismatch * 1e3:.1e} mm).\n"
    )
    atomic_write_text(args.out, cal.to_json())
    atomic_write_text(robot_path, toml_text)
    atomic_write_text(summary_path, summary)
    status = "converged" if cal.converged else "did NOT converge"
    last = cal.history[-1]
    print(
        f"{model.name}: {len(cal.model.parameters)} parameters from {cal.n_poses} poses, {status} "
        f"in {cal.iterations} iterations; mean position residual "
        f"{last.mean_position * 1e3:.4f} mm; wrote {args.out}, {robot_path}, {summary_path}"
    )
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


def _compensate(args: argparse.Namespace) -> None:
    import numpy as np

    from calib.compensation import compensate
    from calib.dataset import JOINT_COLUMNS, atomic_write_text, read_targets
    from calib.description import load_robot
    from calib.identify import load_calibration
    from calib.models import canonical_name

    cal = load_calibration(args.params)
    if args.robot is not None:
        robot = load_robot(args.robot)
        if robot.name != cal.model.robot.name:
            raise CalibError(
                f"{args.params}: calibrated for robot {cal.model.robot.name!r}, not "
                f"{robot.name!r} (--robot {args.robot})"
            )
    if args.model is not None and canonical_name(args.model) != cal.model.name:
        raise CalibError(
            f"{args.params}: a calibration of model {cal.model.name!r}, not "
            f"{canonical_name(args.model)!r} (--model {args.model})"
        )
    targets = read_targets(args.targets)
    skipped = [msg for _, msg in targets.bad]
    if len(targets):
        result = compensate(
            cal,
            targets.poses,
            targets.q,
            has_orientation=targets.has_orientation,
            labels=[f"{targets.path}: {targets.row_label(i)}" for i in range(len(targets))],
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
    from calib.dataset import dataset_csv

    idx = np.flatnonzero(ok)
    extra: dict[str, Sequence[object]] = {k: [v[i] for i in idx] for k, v in targets.extra.items()}
    extra["target_row"] = [int(targets.rows[i]) for i in idx]
    text = dataset_csv(result.q[idx], None, extra)
    # the nominal solution too, for comparison (h4 simulate --joints reads the *_deg columns)
    lines = text.splitlines()
    lines[0] += "," + ",".join(c.replace("_deg", "_nominal_deg") for c in JOINT_COLUMNS)
    for k, i in enumerate(idx):
        lines[k + 1] += "," + ",".join(repr(math.degrees(v)) for v in result.q_nominal[i])
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    moved = np.degrees(np.abs(result.q[idx] - result.q_nominal[idx]).max())
    print(
        f"{cal.model.name}: compensated {idx.size} of {idx.size + len(skipped)} targets "
        f"(largest joint correction {moved:.4f} deg); wrote {args.out}"
    )
    if skipped:
        print(f"skipped {len(skipped)} rows (not in {args.out}):")
        for msg in skipped:
            print(f"  {msg}")
            print(f"h4: warning: skipped {msg}", file=sys.stderr)


def _select(args: argparse.Namespace) -> None:
    import csv
    import io

    from calib.dataset import atomic_write_text, read_joints
    from calib.description import load_robot
    from calib.models import make_model
    from calib.selection import select_configurations

    q = read_joints(args.candidates)
    robot = load_robot(args.robot)
    model = make_model(args.model, robot)
    if args.k < 1:
        raise CalibError(f"--k must be at least 1, got {args.k}")
    sel = select_configurations(
        model, q, args.k, args.criterion, orientation=not args.position_only
    )
    with open(args.candidates, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [r for r in reader if any(c.strip() for c in r)]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["selection_rank", "candidate_row", *header])
    for rank, i in enumerate(sel.indices.tolist()):
        w.writerow([rank, i + 2, *rows[i]])
    atomic_write_text(args.out, buf.getvalue())
    refused = ", ".join(f"{v} {k}" for k, v in sel.refused.items() if v)
    print(
        f"chose {len(sel.indices)} of {sel.n_feasible} feasible candidates "
        f"({sel.n_candidates} given{'; refused: ' + refused if refused else ''}) for "
        f"{model.name}: {sel.criterion} = {sel.value:.6g} after {sel.exchanges} DETMAX "
        f"exchanges; wrote {args.out}"
    )


def _identifiability(args: argparse.Namespace) -> None:
    from calib.dataset import read_dataset
    from calib.description import load_robot
    from calib.identifiability import analyse
    from calib.models import make_model

    data = read_dataset(args.data).split("calibration")
    model = make_model(args.model, load_robot(args.robot), closure=args.closure)
    a = analyse(model, data.q, has_orientation=data.has_orientation)
    result = {
        "model": model.name,
        "poses": len(data),
        "parameters": len(model.parameters),
        "rank": a.rank,
        # JSON has no infinity: a rank-deficient pose set's condition number is null
        "condition_scaled": a.condition if math.isfinite(a.condition) else None,
        "condition_unscaled": (
            a.condition_unscaled if math.isfinite(a.condition_unscaled) else None
        ),
        "O1": a.O1,
        "not_identifiable": list(a.not_identifiable),
        "dependent": {name: list(partners) for name, partners in a.dependent},
    }
    if args.json:
        print(json.dumps(result))
        return
    print(
        f"{model.name} on {len(data)} poses: rank {a.rank} of {len(model.parameters)}; "
        f"condition number {a.condition:.4g} (column-scaled), {a.condition_unscaled:.4g} "
        f"(unscaled); observability index O1 {a.O1:.4g}"
    )
    print(f"  {a.describe()}")


def _positive(value: float, flag: str) -> float:
    if not (value > 0 and math.isfinite(value)):
        raise CalibError(f"{flag} must be a positive number, got {value}")
    return value


def _evaluate(args: argparse.Namespace) -> None:
    from calib.dataset import read_dataset
    from calib.evaluation import pose_error_stats, public_stats
    from calib.identify import load_calibration

    cal = load_calibration(args.params)
    data = read_dataset(args.data)
    if args.split:
        data = data.split(args.split)
    from calib.errors import SingularConfigurationError

    try:
        predicted = cal.predict(data.q)
    except SingularConfigurationError as exc:
        msg = str(exc)
        head, _, rest = msg.partition(":")
        if head.startswith("pose "):
            msg = f"{data.path}: {data.row_label(int(head.split()[1]))}:{rest}"
        raise CalibError(msg) from None
    stats = public_stats(
        pose_error_stats(predicted, data.positions, data.rotations, data.has_orientation)
    )
    if args.json:
        print(json.dumps(stats))
        return
    p, o = stats["position_mm"], stats["orientation_deg"]
    print(f"{cal.model.name} on {data.path} ({stats['n']} poses)")
    print(f"  position error [mm]:    mean {p['mean']:.4f}  std {p['std']:.4f}  max {p['max']:.4f}")
    print(
        f"  orientation error [deg]: mean {o['mean']:.5f}  std {o['std']:.5f}  max {o['max']:.5f}"
        if o["mean"] is not None
        else "  orientation error [deg]: n/a (no row of the dataset has an orientation)"
    )


def _run(args: argparse.Namespace) -> None:
    from testbed.experiments import EXPERIMENTS, run_experiment

    if args.list or not args.experiment:
        for name, exp in EXPERIMENTS.items():
            opts = f" [options: {', '.join(exp.options)}]" if exp.options else ""
            print(f"{name:20s} {exp.summary}{opts}")
        return
    options = _options(args.option or [])
    if args.quick:
        options["quick"] = True
    out = run_experiment(args.experiment, seed=args.seed, out=args.out, **options)
    print(f"wrote {out}/results.json, summary.md, recording.rrd")
    print(f"open the recording with: h4 view {out}   (or: rerun {out}/recording.rrd)")


def _options(pairs: list[str]) -> dict[str, object]:
    """`--option key=value` pairs; a value is read as JSON where it parses (3, 0.5, true)."""
    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key.strip():
            raise CalibError(f"--option {pair!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = json.loads(text)
        except json.JSONDecodeError:
            out[key.strip()] = text
    return out


def _view(args: argparse.Namespace) -> None:
    import shutil
    import subprocess
    from pathlib import Path

    path = Path(args.run_dir)
    rrd = path / "recording.rrd" if path.is_dir() else path
    if not rrd.is_file():
        raise CalibError(f"{rrd}: no recording here (run `h4 run EXPERIMENT` first)")
    exe = shutil.which("rerun")
    if exe is None:
        raise CalibError("the rerun viewer is not installed (pip install rerun-sdk)")
    cmd = [exe, str(rrd)]
    if args.web_viewer:
        cmd = [exe, "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(args.port),
               str(rrd)]  # fmt: skip
        print(f"serving the web viewer at http://127.0.0.1:{args.port} (Ctrl-C to stop)")
    subprocess.run(cmd, check=False)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="h4",
        description="Calibrate parallelogram robots (To & Webb 2012) against a MuJoCo testbed.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    try:
        from testbed import simulate
    except ImportError:  # the testbed is optional for calibrating real data
        simulate = None  # type: ignore[assignment]
    if simulate is not None and hasattr(simulate, "add_arguments"):
        p = sub.add_parser("simulate", help="measurements from the MuJoCo testbed")
        simulate.add_arguments(p)
        p.set_defaults(func=simulate.run)

    p = sub.add_parser("calibrate", help="identify a model from a dataset CSV")
    p.add_argument("data", help="dataset CSV (interfaces.md); rows with split=calibration if any")
    p.add_argument(
        "--model",
        required=True,
        help="serial, parallelogram, serial+compliance, parallelogram+compliance, "
        "parallelogram+gravity (aliases 1-5)",
    )
    p.add_argument("--out", required=True, help="PARAMS.json to write")
    p.add_argument("--robot", default="smart_h4", help="robot description name or TOML path")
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
    p.set_defaults(func=_calibrate)

    p = sub.add_parser(
        "compensate",
        help="joint commands that a calibrated model says reach target poses",
        description="Compensated joints for target probe poses: inverse kinematics with the "
        "calibrated model (Newton from the nominal solution). Rows that cannot be solved "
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
    p.set_defaults(func=_compensate)

    p = sub.add_parser(
        "identifiability", help="rank, conditioning and dependent parameters for a pose set"
    )
    p.add_argument("data", help="dataset CSV (its joint columns; split=calibration rows if any)")
    p.add_argument("--model", default="parallelogram+compliance")
    p.add_argument("--robot", default="smart_h4", help="robot description name or TOML path")
    p.add_argument("--closure", default="planar", choices=["planar", "spatial"])
    p.add_argument("--json", action="store_true", help="print the analysis as JSON")
    p.set_defaults(func=_identifiability)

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
    p.add_argument("--robot", default="smart_h4", help="robot description name or TOML path")
    p.add_argument("--position-only", action="store_true", help="the tracker measures positions")
    p.add_argument("--out", required=True, help="CSV of the chosen rows, in the order chosen")
    p.set_defaults(func=_select)

    p = sub.add_parser("evaluate", help="residuals of a calibrated model on a dataset")
    p.add_argument("params", help="PARAMS.json from h4 calibrate")
    p.add_argument("data", help="dataset CSV")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON")
    p.add_argument("--split", help="only rows with this split value (e.g. validation)")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("run", help="a scripted experiment (h4 run --list)")
    p.add_argument("experiment", nargs="?", help="experiment name")
    p.add_argument("--list", action="store_true", help="list the experiments")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="run folder (default runs/<experiment>/<timestamp>)")
    p.add_argument(
        "--quick", action="store_true", help="a smaller run, where the experiment has one"
    )
    p.add_argument(
        "--option",
        action="append",
        metavar="KEY=VALUE",
        help="an experiment option (repeatable), e.g. --option robots=2 (see h4 run --list)",
    )
    p.set_defaults(func=_run)

    p = sub.add_parser("view", help="open a run's recording in the rerun viewer")
    p.add_argument("run_dir", help="a run folder or a .rrd file")
    p.add_argument(
        "--web-viewer",
        action="store_true",
        help="serve the web viewer instead (for a machine without a display)",
    )
    p.add_argument("--port", type=int, default=9090)
    p.set_defaults(func=_view)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except CalibError as exc:
        print(f"h4: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"h4: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("h4: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What every `h4` command shares: the plugin types (`Commands`, `Exporter`), the robot and
fit flags, the doubts' exit status and the small checks of inputs. It imports no command
module (the commands import it), so the package has no circle.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calib.errors import CalibError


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


def _robot_input(name: str | None) -> Path | None:
    """The robot description file a --robot value names, when it is a path (for the overlap
    check of inputs and outputs)."""
    return Path(name) if name is not None and Path(name).suffix else None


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


def _fit_options(args: argparse.Namespace, data: Any = None) -> Any:
    """The FitOptions of `h4 calibrate`'s flags (--noise-mm, --noise-deg, --no-robust,
    --prior, --tool-mm, --tool-quat); `data` the dataset they fit, for the checks that need
    it."""
    import numpy as np

    from calib.fit.identify import FitOptions

    tool_mm, tool_quat = getattr(args, "tool_mm", None), getattr(args, "tool_quat", None)
    if tool_mm is not None and args.no_tool:
        raise CalibError("--tool-mm gives the probe's offset from the flange: not with --no-tool")
    if tool_quat is not None and tool_mm is None:
        raise CalibError("--tool-quat needs --tool-mm (the probe frame's origin in the flange)")
    position = None if tool_mm is None else 1e-3 * np.array(_triple(tool_mm, "--tool-mm"))
    tool_T = None if tool_quat is None else _tool_frame(tool_quat, position)
    extra = getattr(data, "extra", {})
    if tool_T is not None and "target" in extra and not bool(data.has_orientation.any()):
        raise CalibError(
            f"--tool-quat: {data.path} has reflectors alone, whose frame is the nest's own (the "
            "first SMR, x towards the second): give --tool-mm alone (the first SMR's offset)"
        )
    return FitOptions(
        sigma_pos=_positive(args.noise_mm, "--noise-mm") * 1e-3,
        sigma_rot=math.radians(_positive(args.noise_deg, "--noise-deg")),
        robust=not args.no_robust,
        rejection=args.rejection,
        prior=args.prior != "none",
        tool_position=position,
        tool_T=tool_T,
    )


def level_flange_note(args: argparse.Namespace, robot: Any) -> str | None:
    """The note `h4 calibrate` and `crossvalidate` print (stderr) for a robot whose `[[loops]]`
    keep the flange level, fitted without --tool-mm: its measurements cannot tell the probe's
    height from the base's (docs/palletizers.md), so the fit needs the adapter's drawing."""
    if not robot.extra_loops or getattr(args, "tool_mm", None) is not None or args.no_tool:
        return None
    note = (
        f"h4: note: {robot.name}'s [[loops]] keep the flange level, so no measurement tells the "
        "probe's height from the base's: give --tool-mm X,Y,Z (the probe's origin in the "
        "flange frame, from the adapter's drawing); without it the loop models fit several "
        "times worse (docs/palletizers.md)"
    )
    print(note, file=sys.stderr)
    return note


def _tool_frame(text: str, position: Any) -> Any:
    """The flange-from-probe frame (4x4) of --tool-quat QW,QX,QY,QZ and --tool-mm."""
    import numpy as np

    from calib.robot.transforms import matrix_from_quat

    try:
        qv = np.array([float(p) for p in text.split(",")])
    except ValueError:
        qv = np.zeros(0)
    if qv.shape != (4,) or not np.all(np.isfinite(qv)) or np.linalg.norm(qv) < 1e-9:
        raise CalibError(f"--tool-quat: expected a quaternion QW,QX,QY,QZ, got {text!r}")
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat(qv / np.linalg.norm(qv))
    T[:3, 3] = position
    return T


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


def _report_doubts(found: Sequence[object]) -> int:
    """A warning line per doubt on stderr; exit status 3 if any (DOUBTFUL), else 0."""
    for d in found:
        print(f"h4: warning: doubtful: {getattr(d, 'message', d)}", file=sys.stderr)
    return DOUBTFUL if found else 0


def _warn_outside(cal: Any, q: Any, labels: Any, what: str) -> None:
    """One warning line on stderr naming the rows (labels: a list, or row index -> label) whose
    joints leave the ranges the calibration covered (calib.fit.coverage); the exit status is
    not changed."""
    from calib.fit.coverage import outside_warning

    line = outside_warning(cal, q, labels, what)
    if line is not None:
        print(f"h4: warning: {line}", file=sys.stderr)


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


def _triple(text: str, flag: str) -> tuple[float, float, float]:
    try:
        v = tuple(float(p) for p in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(c) for c in v):
        raise CalibError(f"{flag}: expected three numbers X,Y,Z, got {text!r}")
    return v[0], v[1], v[2]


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


def _rows_text(data: Any) -> str:
    """What a dataset's rows are: `N poses` (one per configuration), or with a target column
    `N rows of C configurations, T targets` (a row is one target at one configuration)."""
    if "target" not in data.extra:
        return f"{len(data)} configurations"
    targets = len({t.strip() for t in data.extra["target"]})
    return f"{len(data)} rows of {_configurations(data)} configurations, {targets} targets"


def _configurations(data: Any) -> int:
    """How many configurations a dataset's rows measure
    (calib.fit.target_files.configuration_keys)."""
    from calib.fit.target_files import configuration_keys

    return len(set(configuration_keys(data)))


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
        "--tool-mm",
        metavar="X,Y,Z",
        help="the probe frame's origin in the flange frame [mm], from the adapter's drawing (the "
        "6-DoF probe's, or with SMRs only the first SMR's), instead of registering it; its "
        "rotation is still registered. A palletizer needs it: its level flange cannot tell the "
        "probe's height from the base's (docs/palletizers.md)",
    )
    p.add_argument(
        "--tool-quat",
        metavar="QW,QX,QY,QZ",
        help="with --tool-mm: the probe frame's orientation in the flange frame (the dataset's "
        "quaternion convention): the whole probe frame from the drawing, the fit's start "
        "(a palletizer's fit is then exact where the registration's is not: its tool has fewer "
        "parameters than a registered frame has errors)",
    )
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


# --frame of the commands that read poses with a PARAMS.json (compensate's targets, iso9283's
# cycles, evaluate's measurements): one meaning, one transform
# (calib.use.compensation.targets_in_tracker), one list of the frames (calib.use.frames)


def add_frame_argument(p: Any, whose: str) -> None:
    """--frame {tracker,base} (default tracker) for `whose` poses."""
    from calib.use.frames import DEFAULT_FRAME, FRAMES, frame_help

    p.add_argument(
        "--frame",
        default=DEFAULT_FRAME,
        metavar="{" + ",".join(FRAMES) + "}",
        help=f"the frame of {whose}: "
        + "; or ".join(f"{name}, {frame_help(name)}" for name in FRAMES),
    )


def check_frame(frame: str) -> None:
    """--frame: one of calib.use.frames' frames, else a one-line refusal naming them. The
    commands call it before they read anything; data_in_tracker does not check again."""
    from calib.use.frames import FRAMES, frames_offered

    if frame not in FRAMES:
        raise CalibError(f"--frame {frame!r}: not a target frame; give {frames_offered()}")


def frame_line(frame: str, path: object, params: object, what: str) -> str:
    """The line that says in which frame `what` of `path` were read."""
    if frame == "base":
        return (
            f"{what} of {path} read in the robot base frame (--frame base): moved to "
            f"the tracker frame by base_T of {params}"
        )
    return f"{what} of {path} read in the tracker (measurement) frame (--frame tracker)"


def data_in_tracker(cal: Any, data: Any, frame: str) -> Any:
    """The Dataset `data`, whose poses are given in `frame` (checked by the command: check_frame),
    with its poses in the tracker frame (calib.use.compensation.targets_in_tracker: the one
    transform; rows without an orientation keep the identity the Dataset gives them)."""
    import dataclasses

    from calib.use.compensation import targets_in_tracker

    if frame == "tracker":
        return data
    T = targets_in_tracker(cal, data.poses, frame)
    R = T[:, :3, :3].copy()
    R[~data.has_orientation] = data.rotations[~data.has_orientation]
    return dataclasses.replace(data, positions=T[:, :3, 3].copy(), rotations=R)

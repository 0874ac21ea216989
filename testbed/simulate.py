"""`h4 simulate`: measurements of the MuJoCo true robot by the simulated laser tracker.

Writes DATA.csv (interfaces.md columns plus `pose_id`, `split`) and DATA.truth.json beside it:
`errors` (the true error set, parameter names, SI), `base_T` (tracker-from-base, 4x4 m),
`tool_T` (flange-from-probe, 4x4 m), `true_poses` (noise-free probe poses in the tracker
frame, N x 4 x 4 m, in row order), and what else was used (seed, preset, physics, noise,
equilibrium diagnostics).
"""

from __future__ import annotations

import argparse
import json
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from calib.data.dataset import dataset_csv, read_joint_table
from calib.data.outputs import finite_json, plan_outputs, write_group
from calib.errors import CalibError
from calib.fit.plausibility import joints_into_limits
from calib.robot.description import Robot, load_robot
from testbed.effects import approach_directions, campaign_times
from testbed.effects_field import field_effects
from testbed.effects_statics import solve_equilibrium
from testbed.equilibrium import Equilibrium, check_configurations
from testbed.model import Physics, TrueRobot, default_tool_T, physics_for
from testbed.model_build import build_true_robot
from testbed.parameters import TestbedError, check_errors, error_preset
from testbed.simulate_options import SESSION_MOUNT_DEG, SESSION_MOUNT_MM
from testbed.simulate_options import add_arguments as add_arguments  # h4 simulate's options
from testbed.tracker import (
    NEST_OFFSETS,
    PROBE_FRAMES,
    Measurement,
    PointMeasurement,
    Tracker,
    measure_frames,
    measure_points,
    merge_measurements,
    place_tracker,
    probe_frames,
)
from testbed.workspace import sample_configurations


@dataclass(frozen=True)
class Simulation:
    """Everything one simulated measurement campaign produced."""

    true: TrueRobot
    tracker: Tracker
    q: np.ndarray  # (N, 6) commanded [rad]
    equilibrium: Equilibrium
    measurement: Measurement
    split: list[str]
    # the poses' time stamps [s] and approach directions (N, n) +-1 (testbed.effects)
    time_s: np.ndarray | None = None
    approach: np.ndarray | None = None
    # with targets: the reflectors measured, row by row, and their offsets (T, 3) [m]
    points: PointMeasurement | None = None
    offsets: np.ndarray | None = None
    # with 6-DoF probes among the targets: every target's name and frame (T, 4, 4) in the
    # probe frame (a reflector's rotation I); empty / None: the reflectors smr1.. alone
    names: tuple[str, ...] = ()
    frames: np.ndarray | None = None


def simulate(
    *,
    n_poses: int = 90,
    q: np.ndarray | None = None,
    seed: int = 0,
    errors: dict[str, float] | None = None,
    preset: str = "realistic",
    physics: Physics | None = None,
    noise_mm: float = 0.05,
    noise_deg: float = 0.01,
    outlier_fraction: float = 0.0,
    validation_fraction: float = 0.25,
    robot: Robot | None = None,
    tool_T: np.ndarray | None = None,
    targets: int = 0,
    noise_ppm: float = 0.0,
    missing_fraction: float = 0.1,
    probes: int = 0,
    session: int = 1,
) -> Simulation:
    """Build the true robot (explicit `errors`, else the seeded `preset`), place the tracker,
    sample (or take) configurations, solve the statics and measure. Seeded: independent
    streams for the errors, the tracker, the configurations and the noise.

    targets: 0 for the 6-DoF probe, else that many reflectors of the nest (NEST_OFFSETS) in
    each configuration (a fraction `missing_fraction` out of sight), each point with noise
    noise_mm + noise_ppm um/m times its distance (a stream of its own: the same
    configurations, errors and tracker as the probe's campaign of the same seed).
    probes: that many 6-DoF probes (PROBE_FRAMES, probe1 the probe frame) measured beside the
    reflectors, each out of sight as often, a stream of their own.
    session: 1 the calibration's set-up; 2 and up a later one (`session_set_up`): the same
    true robot (errors and effects of the seed), the tracker placed anew, the probe mounted
    again by a few mm and a fraction of a degree, every length grown by another day's
    thermal strain, other configurations and noise (streams of the seed and the session)."""
    robot = robot or load_robot()
    if isinstance(seed, int | np.integer) and seed < 0:
        raise TestbedError(f"the seed must be a whole number >= 0, got {seed!r}")
    streams = np.random.default_rng(seed).spawn(7)  # the first six as before a seventh
    rng_err, rng_tracker, rng_q, rng_noise, rng_fx, rng_points, rng_probes = streams
    if session < 1:
        raise TestbedError(f"--session must be 1 or more, got {session}")
    rng_mount = None
    if session > 1:  # the same robot; everything of the set-up and the day drawn anew
        later = np.random.default_rng([seed, session]).spawn(6)
        rng_tracker, rng_q, rng_noise, rng_points, rng_probes, rng_mount = later
    if not 0 <= targets <= len(NEST_OFFSETS):
        raise TestbedError(f"--targets must be 0 to {len(NEST_OFFSETS)}, got {targets}")
    if not 0 <= probes <= len(PROBE_FRAMES):
        raise TestbedError(f"--probes must be 0 to {len(PROBE_FRAMES)}, got {probes}")
    errs = (
        check_errors(robot, errors) if errors is not None else error_preset(robot, preset, rng_err)
    )
    tool = default_tool_T() if tool_T is None else np.asarray(tool_T, float)
    physics = physics or physics_for(robot)
    if preset == "field" and not physics.effects.any():
        physics = replace(physics, effects=field_effects(robot, rng_fx))
    if rng_mount is not None:
        tool, errs = session_set_up(robot, tool, errs, rng_mount)
    true = build_true_robot(robot, errs, physics, tool)
    tracker = place_tracker(
        rng_tracker, noise_mm=noise_mm, noise_deg=noise_deg, outlier_fraction=outlier_fraction
    )
    if q is None:
        q = sample_configurations(robot, n_poses, rng_q, tracker.position, tool)
    q = check_configurations(true, q)
    time_s = campaign_times(len(q), physics.effects)
    approach = approach_directions(robot, q)
    eq = solve_equilibrium(true, q, time_s, approach)
    meas = tracker.measure(eq.probe_T, rng_noise)
    n = eq.q.shape[0]
    if not 0.0 <= validation_fraction < 1.0:
        raise TestbedError(f"validation fraction must be in [0, 1), got {validation_fraction}")
    n_val = round(validation_fraction * n)
    split = ["calibration"] * (n - n_val) + ["validation"] * n_val
    if not targets and not probes:
        return Simulation(true, tracker, eq.q, eq, meas, split, time_s, approach)
    offsets = np.array(NEST_OFFSETS[:targets]).reshape(-1, 3)
    if not probes:
        points = measure_points(
            tracker, eq.probe_T, offsets, rng_points, noise_ppm, missing_fraction
        )
        return Simulation(true, tracker, eq.q, eq, meas, split, time_s, approach, points, offsets)
    frames = probe_frames(probes)
    points = measure_frames(tracker, eq.probe_T, frames, rng_probes, noise_ppm, missing_fraction)
    if targets:
        smr = measure_points(tracker, eq.probe_T, offsets, rng_points, noise_ppm, missing_fraction)
        points = merge_measurements(points, smr, probes)
    nest = np.tile(np.eye(4), (targets, 1, 1))
    nest[:, :3, 3] = offsets
    frames = np.concatenate([frames, nest])
    names = tuple(f"probe{i + 1}" for i in range(probes)) + tuple(target_names(targets))
    return Simulation(
        true, tracker, eq.q, eq, meas, split, time_s, approach, points, frames[:, :3, 3],
        names, frames,
    )  # fmt: skip


# A later session (`h4 simulate --session 2`): the probe mounted again, moved by SESSION_MOUNT_MM
# and turned by SESSION_MOUNT_DEG (random directions), and every length grown by a strain
# uniform in +-SESSION_DAY_STRAIN (another day: +-1.7 K on steel at 11.5e-6 / K)
SESSION_DAY_STRAIN = 2.0e-5


def session_set_up(
    robot: Robot, tool_T: np.ndarray, errors: dict[str, float], rng: np.random.Generator
) -> tuple[np.ndarray, dict[str, float]]:
    """A later session's probe mount (tool_T moved in the flange frame) and the day's errors
    (`thermal_errors` of a random strain); the tracker is placed anew by the caller."""
    from calib.robot.transforms import matrix_from_rotvec
    from testbed.effects import thermal_errors

    u, w = rng.normal(size=3), rng.normal(size=3)
    mount = np.eye(4)
    mount[:3, :3] = matrix_from_rotvec(math.radians(SESSION_MOUNT_DEG) * w / np.linalg.norm(w))
    mount[:3, 3] = 1e-3 * SESSION_MOUNT_MM * u / np.linalg.norm(u)
    strain = float(rng.uniform(-SESSION_DAY_STRAIN, SESSION_DAY_STRAIN))
    return np.asarray(tool_T, float) @ mount, thermal_errors(robot, errors, strain)


def target_names(k: int) -> list[str]:
    return [f"smr{i + 1}" for i in range(k)]


def _names(sim: Simulation) -> list[str]:
    assert sim.offsets is not None
    return list(sim.names) if sim.names else target_names(len(sim.offsets))


def truth_dict(sim: Simulation, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    if sim.points is not None:
        assert sim.offsets is not None
        pm = sim.points
        names = _names(sim)
        probe = sim.measurement.true[pm.config]
        true_poses = probe.copy()
        true_poses[:, :3, 3] = pm.true
        if pm.true_rotations is not None:
            true_poses[:, :3, :3] = pm.true_rotations
        frames = (
            {} if sim.frames is None
            else {"target_frames": {nm: f.tolist() for nm, f in zip(names, sim.frames)}}
        )  # fmt: skip
        extra = {
            **(extra or {}),
            **frames,
            "targets": {nm: o.tolist() for nm, o in zip(names, sim.offsets)},
            "target": [names[t] for t in pm.target],
            "true_probe_poses": probe.tolist(),
            "sigma_m": pm.sigma.tolist(),
        }
        return {
            **_truth_common(sim, extra),
            "true_poses": true_poses.tolist(),
            "pose_id": pm.config.tolist(),
            "split": [sim.split[i] for i in pm.config],
            "outlier": pm.outlier.tolist(),
        }
    return _truth_common(sim, extra)


def _truth_common(sim: Simulation, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    eq = sim.equilibrium
    return {
        "errors": sim.true.errors,
        "base_T": sim.tracker.base_T.tolist(),
        "tool_T": sim.true.tool_T.tolist(),
        "true_poses": sim.measurement.true.tolist(),
        "pose_id": list(range(len(sim.q))),
        "split": sim.split,
        "outlier": sim.measurement.outlier.tolist(),
        "physics": sim.true.physics.to_dict(),
        "tracker": {
            "position_in_base_m": sim.tracker.position.tolist(),
            "noise_mm": sim.tracker.noise_mm,
            "noise_deg": sim.tracker.noise_deg,
            "outlier_fraction": sim.tracker.outlier_fraction,
        },
        "equilibrium": {
            "deflection_rad": eq.deflection.tolist(),
            "closure_violation_max_m": float(eq.closure_violation.max()),
            "force_residual_max": float(eq.force_residual.max()),
            "iterations": eq.iterations,
        },
        **(extra or {}),
        **(_effects_truth(sim) if sim.true.physics.effects.any() else {}),
    }


def _effects_truth(sim: Simulation) -> dict[str, Any]:
    """What the effects need of the campaign: each pose's time stamp and approach directions,
    and the hinge offsets (transmission error, backlash) they applied."""
    eq = sim.equilibrium
    assert sim.time_s is not None and sim.approach is not None
    return {
        "time_s": sim.time_s.tolist(),
        "approach": sim.approach.astype(int).tolist(),
        "joint_offsets_rad": None if eq.offsets is None else eq.offsets.tolist(),
    }


def write_simulation(
    sim: Simulation,
    out: str | Path,
    extra: dict[str, Any] | None = None,
    columns: dict[str, list[str]] | None = None,
) -> Path:
    """Write DATA.csv and DATA.truth.json (both whole or not at all); returns the truth path.
    `columns`: other columns of the rows, kept as they are (e.g. a joints file's `pose_id`,
    `cycle`; a `pose_id` or `split` among them replaces the simulated one)."""
    out = Path(out)
    truth_path = truth_path_of(out)
    kept = dict(columns or {})
    first = {"pose_id": kept.pop("pose_id", list(range(len(sim.q))))}
    last = {"split": kept.pop("split", sim.split)}
    csv_text = dataset_csv(
        sim.q,
        sim.measurement.poses,
        extra={**first, **kept, **last},
        columns=sim.true.robot.joint_columns,
    )
    if sim.points is not None:
        csv_text = points_csv(sim)
    truth_text = finite_json(truth_dict(sim, extra), indent=1) + "\n"
    # both or neither; a file that was there before is restored, never deleted
    write_group({out: csv_text, truth_path: truth_text})
    return truth_path


def truth_path_of(out: str | Path) -> Path:
    """DATA.csv -> DATA.truth.json beside it."""
    out = Path(out)
    return out.with_name(out.stem + ".truth.json")


def points_csv(sim: Simulation) -> str:
    """The CSV of a reflector campaign: pose_id, split, target, the joints, x_mm,y_mm,z_mm and
    the tracker's sigma_mm of each point, one row per point. With 6-DoF probes also
    qw,qx,qy,qz (empty on a reflector's row) and sigma_deg (the probes' rows)."""
    assert sim.points is not None and sim.offsets is not None
    pm = sim.points
    names = _names(sim)
    poses = np.tile(np.eye(4), (len(pm.config), 1, 1))
    poses[:, :3, 3] = pm.points
    has = np.zeros(len(pm.config), bool) if pm.has_orientation is None else pm.has_orientation
    if pm.rotations is not None:
        poses[:, :3, :3] = pm.rotations
    text = dataset_csv(
        sim.q[pm.config],
        poses,
        extra={
            "pose_id": pm.config.tolist(),
            "split": [sim.split[i] for i in pm.config],
            "target": [names[t] for t in pm.target],
        },
        orientation=bool(has.any()),
        columns=sim.true.robot.joint_columns,
    )
    lines = text.splitlines()
    if has.any():  # a reflector's row has no orientation: its quaternion cells stay empty
        lines[1:] = [ln if h else ln.rsplit(",", 4)[0] + ",,,," for ln, h in zip(lines[1:], has)]
    if not np.all(pm.sigma > 0):  # a noise-free campaign: no sigma to report
        return "\n".join(lines) + "\n"
    deg = sim.tracker.noise_deg
    rot = has.any() and deg > 0
    out = [lines[0] + ",sigma_mm" + (",sigma_deg" if rot else "")]
    out += [
        f"{line},{float(1e3 * s)!r}" + ((f",{float(deg)!r}" if h else ",") if rot else "")
        for line, s, h in zip(lines[1:], pm.sigma, has)
    ]
    return "\n".join(out) + "\n"


def _read_errors(path: str, robot: Robot) -> dict[str, float]:
    p = Path(path)
    if not p.is_file():
        raise CalibError(f"{p}: no such file")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise CalibError(f"{p}: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise CalibError(f"{p}: not valid JSON: {exc}") from None
    if isinstance(data, dict) and isinstance(data.get("errors"), dict):
        data = data["errors"]
    if not isinstance(data, dict):
        raise CalibError(f'{p}: expected an object of parameter errors (or {{"errors": {{...}}}})')
    return check_errors(robot, data, where=str(p))


# columns of a joints file that a simulation writes anew (the measurement and its std)
MEASURED = {"x_mm", "y_mm", "z_mm", "x_m", "y_m", "z_m", "x", "y", "z", "qw", "qx", "qy", "qz"}


def _other_columns(path: str, robot: Robot, lines: np.ndarray) -> dict[str, list[str]]:
    """The columns of a joints file other than the robot's joints and the measurement, cell by
    cell for the rows read (their file lines `lines`): kept in the simulated dataset."""
    from calib.data.dataset import read_table

    header, records = read_table(path)
    by_line = {line: cells for line, cells in records}
    skip = set(robot.joint_columns) | MEASURED
    keep = [
        (i, h) for i, h in enumerate(header) if h and h not in skip and not h.startswith("sigma")
    ]
    return {
        h: [by_line[int(n)][i] if i < len(by_line[int(n)]) else "" for n in lines] for i, h in keep
    }


def _cycles(
    q: np.ndarray, kept: dict[str, list[str]], cycles: int
) -> tuple[np.ndarray, dict[str, list[str]]]:
    """Every row commanded again in each cycle, cycle by cycle, with a `cycle` column 1..N."""
    n = len(q)
    out = {k: v * cycles for k, v in kept.items()}
    out["cycle"] = [str(c + 1) for c in range(cycles) for _ in range(n)]
    return np.tile(q, (cycles, 1)), out


def statics_line(eq: Equilibrium, loop: bool, gravity: bool = True) -> str:
    """What the testbed's static solve did, in words: the Newton iterations of the equilibrium
    (under gravity and the joint springs, or of the loop's closure alone) and, on a loop robot,
    the largest gap left in the closed parallelogram."""
    its = f"{eq.iterations} Newton iteration" + ("" if eq.iterations == 1 else "s")
    if gravity:
        text = f"the true robot's static equilibrium under gravity and joint springs: {its}"
    elif loop:
        text = f"no gravity: the true robot's loop closed in {its}"
    else:
        text = "no gravity: the true robot stands at its commanded joints"
    if loop:
        gap = float(eq.closure_violation.max())
        text += f"; the largest gap left in the loop {gap:.1e} m" + (
            " (round-off: closed)" if gap < 1e-12 else ""
        )
    return text


def _robot_file(args: argparse.Namespace) -> str | None:
    """The --robot value when it names a file (an input the outputs must not replace)."""
    robot = getattr(args, "robot", None)
    return robot if robot is not None and Path(robot).suffix else None


def run(args: argparse.Namespace) -> None:
    """Run `h4 simulate`; raises CalibError (one line) for bad input."""
    if args.poses is not None and args.poses < 1 and not args.joints:
        raise TestbedError(f"--poses must be at least 1, got {args.poses}")
    for name in ("noise_mm", "noise_deg", "payload_kg", "noise_ppm"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise TestbedError(f"--{name.replace('_', '-')} must be >= 0, got {v}")
    if args.seed < 0:
        raise TestbedError(f"--seed must be a whole number >= 0, got {args.seed}")
    plan_outputs(
        {"joints": args.joints, "errors": args.errors, "robot description": _robot_file(args)},
        {"dataset": args.out, "truth": truth_path_of(args.out)},
    )
    robot = load_robot(args.robot)
    errors = _read_errors(args.errors, robot) if args.errors else None
    q = None
    kept: dict[str, list[str]] = {}
    if args.cycles is not None and (not args.joints or args.cycles < 1):
        raise TestbedError(f"--cycles {args.cycles}: needs --joints and at least 1 cycle")
    if args.joints:  # the one joint rule: a value is taken by whole turns into its limits
        q_read, lines = read_joint_table(args.joints, robot.joint_columns)
        q = joints_into_limits(robot, q_read, args.joints, lines)
        kept = _other_columns(args.joints, robot, lines)
        if args.cycles is not None:
            q, kept = _cycles(q, kept, args.cycles)
    physics = physics_for(robot, gravity=not args.no_gravity)
    if args.payload_kg is not None:
        physics = replace(physics, payload_kg=args.payload_kg)
    try:
        sim = simulate(
            robot=robot,
            n_poses=args.poses or 90,
            q=q,
            seed=args.seed,
            errors=errors,
            preset=args.preset,
            physics=physics,
            noise_mm=args.noise_mm,
            noise_deg=args.noise_deg,
            outlier_fraction=args.outliers,
            validation_fraction=args.validation_fraction,
            targets=args.targets,
            noise_ppm=args.noise_ppm,
            missing_fraction=args.missing,
            probes=args.probes,
            session=args.session,
        )
    except TestbedError as exc:
        if args.errors and str(exc).startswith("error set"):
            raise TestbedError(f"{args.errors}: {exc}") from None
        if args.joints:  # name the file and its row (header = row 1)
            msg = re.sub(r"pose (\d+)", lambda m: f"row {int(m.group(1)) + 2}", str(exc))
            raise TestbedError(f"{args.joints}: {msg.removeprefix('joints: ')}") from None
        raise
    given = ""
    if "split" in kept:  # the joints file's split column replaces the drawn one, everywhere
        sim = replace(sim, split=[c.strip() for c in kept["split"]])
        given = f"; the split column of {args.joints}, not --validation-fraction"
    truth = write_simulation(
        sim,
        args.out,
        extra={
            "seed": args.seed,
            "preset": None if errors is not None else args.preset,
            "errors_file": args.errors,
            "joints_file": args.joints,
            "session": args.session,
            "cycles": args.cycles,
        },
        columns=kept if sim.points is None else None,
    )
    eq = sim.equilibrium
    rows = "" if sim.points is None else f", {len(sim.points.config)} points of {args.targets} SMRs"
    if sim.points is not None and args.probes:
        rows += f" and {args.probes} 6-DoF probes"
    n_val = sum(1 for s in sim.split if s == "validation")
    split = f": {len(sim.q) - n_val} for calibration, {n_val} for validation" if n_val else ""
    split += given
    print(f"wrote {args.out} ({len(sim.q)} configurations{split}{rows}) and {truth}")
    print(f"  {statics_line(eq, robot.has_loop, gravity=not args.no_gravity)}")
    offset = probe_offset_line(sim, robot)
    if offset:
        print(f"  {offset}")


def _mm(v: float) -> str:
    """v [mm] to the micrometre, without trailing zeros or a -0."""
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if float(text) == 0 else text


def probe_offset_line(sim: Simulation, robot: Robot) -> str | None:
    """Where a robot whose `[[loops]]` keep the flange level carries the probe (its 6-DoF
    frame's origin, or the first SMR) in the flange frame [mm]: what `h4 calibrate --tool-mm`
    needs from the adapter's drawing, which the measurements cannot give (docs/palletizers.md);
    None for every other robot."""
    if not robot.extra_loops:
        return None
    T = np.asarray(sim.true.tool_T, float)
    p = T[:3, 3] if sim.offsets is None else (T @ np.append(sim.offsets[0], 1.0))[:3]
    mm = ",".join(_mm(v) for v in 1e3 * p)
    what = "the probe's origin" if sim.offsets is None else "the first SMR"
    return (
        f"{what} in the flange frame: {mm} mm (the level flange hides it from the "
        f"measurements: h4 calibrate --tool-mm {mm})"
    )

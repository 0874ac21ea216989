"""Plausibility before trust: what a command checks before it believes a dataset or a fit.

- `joints_into_limits`: THE joint rule of every command. A revolute joint's value is taken
  modulo 360 deg into its limit range: a value inside stays as it is; one outside is replaced by
  the representative value + k * 360 deg inside the limits (the smallest |k|), and commands carry
  that representative on; a value with no representative inside is refused (JointLimitError),
  with a hint when the values look like radians. So 155.35 and -204.65 deg are the same command
  for a joint limited to [-250, -100].
- `check_measurements`: after a rigid registration of the measurements on the nominal robot,
  the scale of the positions (a units mistake is named with its factor: inches 25.4, metres
  1000, ...) and the quaternion convention (w first as the dataset says, or written x,y,z,w, or
  conjugated: each alternative is tried on the registration and the one that fits is named),
  then, where the positions fit but the orientations do not, the conversion the quaternions
  were made with from three angles (roll-pitch-yaw, intrinsic Euler, yaw-pitch-roll order, a
  rotation vector: `ANGLE_READINGS`), and a refusal when no reading fits.
- `doubts`: what makes a fit doubtful (`Doubt`): not converged, a variance factor far above 1,
  robust rejection at its breakdown or unstable, too few measurement rows per parameter,
  identified deviations beyond what a manufactured robot can have (bounds in the robot
  description's `[plausibility]` table, overridable).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calib.errors import (
    CalibError,
    JointConventionError,
    JointLimitError,
    OrientationMisfitError,
    QuaternionConventionError,
    SingularConfigurationError,
    UnitsError,
)
from calib.fit.coverage import not_converged_text
from calib.robot.description import Robot
from calib.robot.transforms import (
    matrix_from_quat,
    matrix_from_rotvec,
    matrix_from_rpy,
    quat_from_matrix,
    rotvec_from_matrix,
    rpy_from_matrix,
)

TURN = 2.0 * math.pi
LIMIT_TOLERANCE = 1e-9  # [rad] a value this close outside its limit is inside


RADIANS_HINT = (
    "; every joint value given lies within +-6.29 (one turn in radians): they look like "
    "radians, but the *_deg columns are in degrees"
)


def looks_like_radians(q_deg: np.ndarray) -> bool:
    """Whether joint values read as degrees all lie within one turn in radians (|v| <= 2 pi)."""
    return bool(q_deg.size) and bool(np.all(np.abs(q_deg) <= TURN + 1e-9))


def joints_into_limits(
    robot: Robot,
    q: np.ndarray,
    where: str = "joints",
    rows: np.ndarray | None = None,
    radians: bool | None = None,
) -> np.ndarray:
    """The joint rule (module docstring): (N, J) joints [rad] with each value replaced by its
    representative inside the limits; values already inside are returned bit for bit.

    where: the file (or "joints") to name in the error; rows: each row's line in it;
    radians: whether the whole file's joints look like radians (the error's hint), when q is
    one chunk of it (default: q's own)."""
    q = np.asarray(q, dtype=float)
    lo, hi = robot.lower, robot.upper
    wrapped, ok = representatives(robot, q)
    if not ok.all():
        i, j = (int(v) for v in np.argwhere(~ok)[0])
        name = robot.joints[j]
        column = robot.joint_columns[j]
        value = math.degrees(q[i, j])
        limits = (math.degrees(lo[j]), math.degrees(hi[j]))
        if radians is None:
            radians = looks_like_radians(np.degrees(q))
        row = int(rows[i]) if rows is not None else i + 1
        hint = RADIANS_HINT if radians else ""
        raise JointLimitError(
            f"{where}: row {row}: {name} = {value:.4f} deg is outside its limits "
            f"[{limits[0]:.1f}, {limits[1]:.1f}] deg, also after any number of whole turns "
            f"(column {column}){hint}",
            path=where, row=row, joint=name, value_deg=value, limits_deg=limits,
            radians=radians,
        )  # fmt: skip
    return wrapped


def representatives(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The joint rule without refusing: (N, J) joints [rad] with each value moved by the
    fewest whole turns into its limits (values inside returned bit for bit, values with no
    representative inside left as they are), and (N, J) bool, True where a value is inside."""
    q = np.asarray(q, dtype=float)
    lo, hi = robot.lower, robot.upper
    k_low = np.ceil((lo - LIMIT_TOLERANCE - q) / TURN)  # the smallest k with q + k turn >= lo
    k_high = np.floor((hi + LIMIT_TOLERANCE - q) / TURN)
    inside = (q >= lo - LIMIT_TOLERANCE) & (q <= hi + LIMIT_TOLERANCE)
    ok = inside | (k_low <= k_high)
    k = np.where(ok, np.clip(0.0, k_low, k_high), 0.0)
    return np.where(inside, q, q + k * TURN), ok


def check_loop(
    robot: Robot, q: np.ndarray, label: Any = None, path: Any = None, lines: Any = None
) -> None:
    """SingularConfigurationError for the first configuration whose parallelogram is within the
    description's margin of folding flat (whole turns do not change that, so it is named before
    the joint rule); label(i) names row i. The error carries the configuration's index as its
    `pose`, `path` (the file, when given) and `row` (lines[i], the file's line, when given)."""
    p = robot.parallelogram
    if p is None:  # a plain serial arm has no loop to fold
        return
    from calib.robot.sampling import gamma_of

    gamma = gamma_of(robot, q)  # offsets and the joint map included, as the kinematics
    bad = np.flatnonzero(np.abs(np.sin(gamma)) < max(math.sin(p.singularity_margin), 1e-9))
    if bad.size:
        i = int(bad[0])
        detail = (
            f"parallelogram within {math.degrees(p.singularity_margin):.1f} deg of folding flat "
            f"(q_upper - q_crank = {math.degrees(gamma[i]):.3f} deg)"
            + (f"; {bad.size - 1} more poses too" if bad.size > 1 else "")
            + (RADIANS_HINT if looks_like_radians(np.degrees(q)) else "")
        )
        raise SingularConfigurationError(
            f"{label(i) if label else f'pose {i}'}: {detail}",
            pose=i,
            detail=detail,
            path=str(path) if path else None,
            row=None if lines is None else int(lines[i]),
        )


def dataset_into_limits(robot: Robot, data: Any, chunk: int | None = None) -> Any:
    """A calib.data.dataset.Dataset with its joints by the joint rule (the same object if none
    moved), after the loop's singularity (`check_loop`); by chunks of rows
    (calib.data.dataset.rows_per_chunk(chunk)), the refusal that of the whole file."""
    from calib.data.table import spans

    where = data.path or "dataset"
    lines = data.rows if data.rows is not None else np.arange(len(data)) + 1
    check_loop(robot, data.q, lambda i: f"{where}: {data.row_label(i)}", data.path, lines)
    q = None  # a copy of the joints once one of them moves
    for sl in spans(len(data), chunk):
        _, ok = representatives(robot, data.q[sl])
        radians = None if ok.all() else looks_like_radians(np.degrees(data.q))
        part = joints_into_limits(robot, data.q[sl], where, lines[sl], radians)
        if q is None and not np.array_equal(part, data.q[sl]):
            q = data.q.copy()
        if q is not None:
            q[sl] = part
    return data if q is None else replace(data, q=q)


# ---- the measurements against the robot --------------------------------------------------

UNITS = ((25.4, "inches"), (1000.0, "metres"), (10.0, "centimetres"), (304.8, "feet"))
SCALE_RANGE = (0.5, 2.0)  # measured / nominal spread of positions accepted as millimetres
MIN_SPREAD = 0.25  # [m] nominal spread below which the scale cannot be judged
ROTATION_MISFIT_DEG = 2.0  # median orientation misfit after registration that is a mistake


def _spread(p: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


def check_scale(flange: np.ndarray, positions: np.ndarray, where: str = "dataset") -> float:
    """The ratio of the measured positions' spread to the nominal flange positions' spread;
    UnitsError when it is outside SCALE_RANGE, naming the units mistake it matches."""
    nominal = _spread(flange[:, :3, 3])
    if positions.shape[0] < 3 or nominal < MIN_SPREAD:
        return 1.0
    ratio = _spread(positions) / nominal
    if SCALE_RANGE[0] <= ratio <= SCALE_RANGE[1]:
        return ratio
    factor, unit = None, None
    for f, u in UNITS:
        if abs(math.log(ratio * f)) < math.log(1.3):  # positions f times too small
            factor, unit = f, u
    small = ratio < 1
    how = f"{1 / ratio:.3g} times smaller" if small else f"{ratio:.3g} times larger"
    msg = (
        f"{where}: the measured positions spread {how} than the robot's reach over the same "
        f"configurations ({_spread(positions) * 1e3:.4g} mm against {nominal * 1e3:.4g} mm)"
    )
    if unit is not None:
        msg += f": x_mm,y_mm,z_mm look like {unit}; multiply them by {factor:g} to get millimetres"
    else:
        msg += (
            ": x_mm,y_mm,z_mm must be millimetres (if they are, the description is of "
            f"{'a larger' if small else 'a smaller'} robot than the one measured: check --robot)"
        )
    raise UnitsError(msg, path=where, ratio=ratio, factor=factor, unit=unit)


BASE_FRAME_MISFIT = 0.5  # [m] median distance from the nominal flange: not the base frame


def check_base_frame(flange: np.ndarray, positions: np.ndarray, where: str = "dataset") -> None:
    """Without base parameters (--no-base) the measurements must be in the robot base frame:
    CalibError when their median distance from the nominal flange positions exceeds
    BASE_FRAME_MISFIT (a tracker frame metres away, where the fit would wander off)."""
    d = float(np.median(np.linalg.norm(positions - flange[:, :3, 3], axis=1)))
    if d > BASE_FRAME_MISFIT:
        raise CalibError(
            f"{where}: without base parameters (--no-base) the positions must be in the robot "
            f"base frame, but they lie {d * 1e3:.4g} mm (median) from the nominal robot's: "
            "they look like tracker coordinates (leave out --no-base)",
            path=where,
        )


CONVENTIONS = ("qw,qx,qy,qz", "qx,qy,qz,qw", "conjugate", "qx,qy,qz,qw conjugate")


def _reinterpret(rotations: np.ndarray, convention: str) -> np.ndarray:
    """Rotations as they would be had the file's four quaternion cells meant `convention`."""
    c = quat_from_matrix(rotations)  # the cells as read: w, x, y, z
    if convention.startswith("qx,qy,qz,qw"):
        c = c[:, [3, 0, 1, 2]]
    if convention.endswith("conjugate"):
        c = c * np.array([1.0, -1.0, -1.0, -1.0])
    return matrix_from_quat(c)


def _rotation_misfit(base: np.ndarray, flange: np.ndarray, rotations: np.ndarray) -> float:
    """Median angle [deg] of R_meas against R_B R_F R_T, R_B registered from the positions
    and R_T the rotation average. The base rotation must come from the positions: with both
    rotations free, a quaternion written x,y,z,w is indistinguishable from a conjugated one
    (each is the other composed with fixed base and tool rotations)."""
    from calib.data.table import spans
    from calib.robot.transforms import project_to_rotation

    RB = base[:3, :3]
    RT = project_to_rotation(np.einsum("nji,jk,nkl->il", flange[:, :3, :3], RB.T, rotations))
    angles = np.empty(len(rotations))
    for sl in spans(len(rotations)):  # by chunks: three (N, 3, 3) arrays of a big file
        pred = RB @ flange[sl, :3, :3] @ RT
        dR = rotations[sl] @ np.swapaxes(pred, -1, -2)
        angles[sl] = np.linalg.norm(rotvec_from_matrix(dR), axis=1)
    return float(np.degrees(np.median(angles)))


# Conversions of three angles (a, b, c) [rad] into a rotation that a dataset's quaternions may
# have been made with; the first is the usual roll-pitch-yaw (URDF, ROS, pinocchio, FIGAROH).
ANGLE_READINGS = {
    "roll-pitch-yaw (R = Rz(c) Ry(b) Rx(a))": "rpy",
    "intrinsic x-y-z Euler angles (R = Rx(a) Ry(b) Rz(c))": "xyz",
    "yaw-pitch-roll listed in that order (R = Rz(a) Ry(b) Rx(c))": "ypr",
    "a rotation vector (axis times angle)": "rotvec",
}
ORIENTATION_REFUSAL_DEG = 10.0  # median misfit, with the positions fitting, that is a mistake


def _angles_from(kind: str, R: np.ndarray) -> np.ndarray:
    """The three angles that the conversion `kind` (ANGLE_READINGS' values) turns into R."""
    if kind == "rpy":
        return rpy_from_matrix(R)
    if kind == "xyz":  # Rx(a) Ry(b) Rz(c) = (Rz(-c) Ry(-b) Rx(-a))^T
        return -rpy_from_matrix(np.swapaxes(R, -1, -2))
    if kind == "ypr":
        return rpy_from_matrix(R)[..., ::-1]
    return rotvec_from_matrix(R)


def _rotation_of(kind: str, angles: np.ndarray) -> np.ndarray:
    """The rotation the conversion `kind` makes of three angles (the inverse of _angles_from)."""
    if kind == "rpy":
        return matrix_from_rpy(angles)
    if kind == "xyz":
        return np.swapaxes(matrix_from_rpy(-angles), -1, -2)
    if kind == "ypr":
        return matrix_from_rpy(angles[..., ::-1])
    return matrix_from_rotvec(angles)


def _angle_misreadings(rotations: np.ndarray) -> dict[tuple[str, str], np.ndarray]:
    """For each (made as, meant as) pair of ANGLE_READINGS: the rotations had the file's
    quaternions been made from the same three angles by `meant as` instead of `made as`."""
    out = {}
    for made, k_made in ANGLE_READINGS.items():
        angles = _angles_from(k_made, rotations)
        for meant, k_meant in ANGLE_READINGS.items():
            if meant != made:
                out[(made, meant)] = _rotation_of(k_meant, angles)
    return out


def check_quaternions(
    flange: np.ndarray, positions: np.ndarray, rotations: np.ndarray, where: str = "dataset"
) -> dict[str, float]:
    """Median orientation misfit [deg] by quaternion convention (CONVENTIONS), the dataset's
    own first; QuaternionConventionError when it does not fit and another convention does, or
    when the quaternions fit only as if made from their three angles by another conversion
    (ANGLE_READINGS: roll-pitch-yaw, intrinsic Euler, a rotation vector); OrientationMisfitError
    when the positions fit the nominal robot but the orientations miss it by more than
    ORIENTATION_REFUSAL_DEG whatever the reading (not the orientation of the probe frame)."""
    if rotations.shape[0] < 3:
        return {}
    from calib.fit.rigid import register

    base, _ = register(flange, positions)
    misfit = {CONVENTIONS[0]: _rotation_misfit(base, flange, rotations)}
    if misfit[CONVENTIONS[0]] <= ROTATION_MISFIT_DEG:
        return misfit
    for conv in CONVENTIONS[1:]:
        misfit[conv] = _rotation_misfit(base, flange, _reinterpret(rotations, conv))
    best = min(misfit, key=misfit.__getitem__)
    own = misfit[CONVENTIONS[0]]
    if best != CONVENTIONS[0] and misfit[best] <= ROTATION_MISFIT_DEG:
        what = {
            "qx,qy,qz,qw": "written x,y,z,w (w last)",
            "conjugate": "conjugated (the inverse rotation: x,y,z negated)",
            "qx,qy,qz,qw conjugate": "written x,y,z,w and conjugated",
        }[best]
        raise QuaternionConventionError(
            f"{where}: the orientations fit the robot ({misfit[best]:.3g} deg median) only if "
            f"the quaternions are {what}, not as qw,qx,qy,qz with w first ({own:.3g} deg): "
            "rewrite the columns qw,qx,qy,qz",
            path=where, convention=best, misfit_deg=misfit,
        )  # fmt: skip
    position = _position_misfit(flange, positions)
    if position > CONVENTION_MISFIT:
        # the positions do not fit either: not an orientation mistake (the joints may be
        # wrong, or the model); the joint check, the fit and its doubts say the rest
        return misfit
    angles = {
        pair: _rotation_misfit(base, flange, R) for pair, R in _angle_misreadings(rotations).items()
    }
    # two readings may be each other's swap (roll-pitch-yaw and yaw-pitch-roll: either pair
    # fits as well): then the usual one, roll-pitch-yaw, is named as the one meant
    order = list(ANGLE_READINGS)
    (made, meant), fit = min(
        angles.items(), key=lambda kv: (round(kv[1], 6), order.index(kv[0][1]))
    )
    if fit <= ROTATION_MISFIT_DEG:
        misfit[f"{made} -> {meant}"] = fit
        raise QuaternionConventionError(
            f"{where}: the orientations fit the robot ({fit:.3g} deg median) only if the "
            f"quaternions are made from their three source angles as {meant}, not as {made} "
            f"({own:.3g} deg): convert the source's angles again",
            path=where, convention=f"{made} -> {meant}", misfit_deg=misfit,
        )  # fmt: skip
    if own > ORIENTATION_REFUSAL_DEG:
        raise OrientationMisfitError(
            f"{where}: the positions fit the nominal robot ({position * 1e3:.3g} mm median, "
            f"after registration) but the orientations miss it by {own:.3g} deg median in "
            "every quaternion order and angle convention tried: qw,qx,qy,qz must be the "
            "rotation of the probe frame whose origin x_mm,y_mm,z_mm are (check how they were "
            "made, and the sign or zero of the last joints in the description's [joint_map]); "
            "leave the columns qw,qx,qy,qz out to calibrate from the positions alone",
            path=where, misfit_deg=own, position_misfit_mm=position * 1e3,
        )  # fmt: skip
    return misfit


CONVENTION_MISFIT = 0.025  # [m] median position misfit of the nominal robot that is suspect
CONVENTION_GAIN = 10.0  # an alternative reading must fit this many times better


def _position_misfit(
    flange: np.ndarray, positions: np.ndarray, targets: np.ndarray | None = None
) -> float:
    """Median distance [m] of the measured positions from the nominal flange's after a rigid
    registration of the base frame and the tool's offset, one offset per target where
    `targets` (N,) gives each row's target (several reflectors on a nest: one offset for all
    would miss by the nest's size whatever the joints)."""
    if targets is not None:
        from calib.fit.target_rows import make_rows, register_targets

        names = [str(t) for t in targets]
        rows = make_rows(np.zeros((len(names), 1)), positions, target=names)
        base, u = register_targets(flange, rows)
        points = flange[:, :3, 3] + np.einsum("nij,nj->ni", flange[:, :3, :3], u[rows.target])
        pred = points @ base[:3, :3].T + base[:3, 3]
        return float(np.median(np.linalg.norm(positions - pred, axis=1)))
    from calib.fit.rigid import register

    base, tool = register(flange, positions)
    pred = np.einsum("ij,njk,k->ni", base, flange, tool[:, 3])[:, :3]
    return float(np.median(np.linalg.norm(positions - pred, axis=1)))


def _joint_readings(robot: Robot) -> list[tuple[str, str, np.ndarray, float]]:
    """Other readings of one joint column a description mistake amounts to: (joint, how,
    coefficients over the joints, offset [rad]) with q_j replaced by coefficients . q +
    offset: negated, a quarter or half turn off, or coupled to the joint before it by +-1
    (FANUC's J2/J3 interaction forgotten or counted the wrong way)."""
    n = len(robot.joints)
    out = []
    for j, name in enumerate(robot.joints):
        e = np.zeros(n)
        e[j] = 1.0
        out.append((name, f"-{name}", -e, 0.0))
        for deg in (90, -90, 180):
            how = f"{name} {'+' if deg > 0 else '-'} {abs(deg)} deg"
            out.append((name, how, e, math.radians(deg)))
        if j:
            prev = robot.joints[j - 1]
            for s in (1.0, -1.0):
                c = e.copy()
                c[j - 1] = s
                out.append((name, f"{name} {'+' if s > 0 else '-'} {prev}", c, 0.0))
    return out


def check_joint_convention(
    model: Any,
    q: np.ndarray,
    flange: np.ndarray,
    positions: np.ndarray,
    where: str = "dataset",
    targets: np.ndarray | None = None,
) -> float:
    """The median position misfit [m] of the nominal robot after registration (one offset per
    target where `targets` names each row's);
    JointConventionError when it exceeds CONVENTION_MISFIT and reading one joint column
    another way (`_joint_readings`) fits CONVENTION_GAIN times better and within it: the
    joints are the controller's, so the description's joint map (sign, zero, coupling) is what
    to fix. Nothing is refused when no single change explains the misfit."""
    if positions.shape[0] < 8:
        return 0.0
    own = _position_misfit(flange, positions, targets)
    if own <= CONVENTION_MISFIT:
        return own
    x0 = np.zeros(len(model.parameters))
    best: tuple[float, str, str, np.ndarray, float] | None = None
    for joint, how, coeffs, offset in _joint_readings(model.robot):
        j = model.robot.joint_index(joint)
        q2 = q.copy()
        q2[:, j] = q @ coeffs + offset
        try:
            other = _position_misfit(nominal_poses(model, q2, x0), positions, targets)
        except CalibError:
            continue
        if best is None or other < best[0]:
            best = (other, joint, how, coeffs, offset)
    if best is None or best[0] > CONVENTION_MISFIT or best[0] * CONVENTION_GAIN > own:
        return own
    other, joint, how, coeffs, offset = best
    robot = model.robot
    raise JointConventionError(
        f"{where}: the measurements miss the nominal robot by {own * 1e3:.4g} mm (median, "
        f"after registration) but fit it within {other * 1e3:.3g} mm if {joint}_deg is read "
        f"as {how}: the joints are the controller's, so the description's joint map is likely "
        f"wrong; try [joint_map] {joint} = {_suggested_map(robot, joint, coeffs, offset)} in "
        f"{robot.path or robot.name}",
        path=where, joint=joint, change=how, misfit_mm=(own * 1e3, other * 1e3),
    )  # fmt: skip


def _suggested_map(robot: Robot, joint: str, coeffs: np.ndarray, offset: float) -> str:
    """The [joint_map] entry of `joint` that reads its column as `coeffs . q + offset` on top
    of the description's own map, as an inline TOML table."""
    c_old, o_old = robot.drive(joint)
    j = robot.joint_index(joint)
    e = np.zeros(len(robot.joints))
    e[j] = 1.0
    c = np.array(c_old) + c_old[j] * (coeffs - e)
    o = o_old + c_old[j] * offset
    parts = [f"sign = {-1 if c[j] < 0 else 1}"]
    o_deg = (math.degrees(o) + 180.0) % 360.0 - 180.0
    if abs(o_deg) > 1e-9:
        parts.append(f"offset_deg = {o_deg:g}")
    coupling = [f"{k} = {v:g}" for k, v in zip(robot.joints, c) if k != joint and v != 0.0]
    if coupling:
        parts.append(f"coupling = {{ {', '.join(coupling)} }}")
    return "{ " + ", ".join(parts) + " }"


def nominal_poses(model: Any, q: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
    """(N, 4, 4) `model`'s flange poses at q (parameters x, default its nominal robot) by
    chunks of rows (calib.data.dataset.rows_per_chunk): a big file's kinematics in bounded
    memory; SingularConfigurationError naming the pose's index in q."""
    from calib.data.table import rows_per_chunk
    from calib.fit.normal_equations import chunked_poses

    x0 = np.zeros(len(model.parameters)) if x is None else x
    return chunked_poses(model, q, x0, rows_per_chunk())


def check_measurements(model: Any, data: Any) -> float | None:
    """Units and quaternion convention of a Dataset against `model`'s nominal robot (module
    docstring). Configurations the model cannot evaluate are left to the fit to name. Returns
    the nominal robot's median position misfit [m] after registration (None where it was not
    computed: fewer than 8 rows, or a configuration the model cannot evaluate)."""
    where = data.path or "dataset"
    try:
        flange = nominal_poses(model, data.q)
    except SingularConfigurationError:
        return None
    check_scale(flange, data.positions, where)
    if not model.structure.base:
        check_base_frame(flange, data.positions, where)
    targets = data.extra.get("target")
    names = None if targets is None else np.array([t.strip() for t in targets])
    misfit = check_joint_convention(model, data.q, flange, data.positions, where, names)
    m = np.asarray(data.has_orientation, bool)
    if m.all() and m.size >= 3:  # no copies of a big file's arrays
        check_quaternions(flange, data.positions, data.rotations, where)
    elif m.sum() >= 3:
        check_quaternions(flange[m], data.positions[m], data.rotations[m], where)
    return misfit if data.positions.shape[0] >= 8 else None


# ---- doubts about a fit --------------------------------------------------------------------

MAX_VARIANCE_FACTOR = 25.0  # residuals 5x the stated noise
ROBUST_BREAKDOWN = 0.25  # more than this fraction of rows rejected
MIN_ROWS_PER_PARAMETER = 3.0


@dataclass(frozen=True)
class Doubt:
    """A named reason to doubt a fit: code (a short name) and a one-line message."""

    code: str
    message: str


def deviation_bounds(
    robot: Robot, max_length: float | None = None, max_angle: float | None = None
) -> tuple[float, float]:
    """(length [m], angle [rad]) bounds on identified link deviations: the description's
    `[plausibility]` values unless given."""
    length, angle = robot.deviation_bounds
    return (length if max_length is None else max_length, angle if max_angle is None else max_angle)


def implausible_deviations(cal: Any, bounds: tuple[float, float]) -> list[tuple[str, float]]:
    """The link parameters (d, a lengths; theta, alpha, beta angles; not the base frame, the
    tool frame or gains) whose identified deviation exceeds the bound, with their values."""
    robot = cal.model.robot
    links = set(robot.all_link_names(tool=False))
    out = []
    for name, value in cal.parameters.items():
        kind, _, link = name.rpartition("_")
        if link not in links:
            continue
        if kind in ("d", "a") and abs(value) > bounds[0]:
            out.append((name, value))
        elif kind in ("theta", "alpha", "beta") and abs(value) > bounds[1]:
            out.append((name, value))
    return out


def distinct_configurations(q: np.ndarray, targets: Sequence[str] | None = None) -> np.ndarray:
    """(N,) int: which distinct measured configuration each row is, by its joint values (to
    1e-9 rad) and, where the rows have one, its target. Rows of the same joints and target
    measure the same thing again: they average the noise but add nothing about the robot,
    whatever their pose_id says."""
    from calib.data.table import first_seen_ids, row_ids

    keys = np.round(np.asarray(q, float), 9) + 0.0  # -0.0 and 0.0 alike
    if len(keys) == 0:
        return np.empty(0, int)
    columns = [row_ids(keys)]
    if targets is not None:
        columns.append(row_ids(np.array([str(t).strip() for t in targets])))
    return first_seen_ids(np.stack(columns, axis=1))


def _distinct_rows(
    keep: np.ndarray, has_rot: np.ndarray, configurations: np.ndarray | None
) -> tuple[int, int]:
    """(measurement rows, distinct configurations) of the kept rows: 3 per configuration
    (position) and 3 more where one of its rows has an orientation, each configuration once."""
    if configurations is None:
        n = int(keep.sum())
        return 3 * n + 3 * int((has_rot & keep).sum()), n
    c = np.asarray(configurations)
    kept = set(c[keep].tolist())
    rotated = set(c[keep & has_rot].tolist())
    return 3 * len(kept) + 3 * len(rotated), len(kept)


def doubts(
    cal: Any,
    has_orientation: np.ndarray,
    *,
    configurations: np.ndarray | None = None,
    bounds: tuple[float, float] | None = None,
    max_variance_factor: float = MAX_VARIANCE_FACTOR,
    breakdown: float = ROBUST_BREAKDOWN,
    min_rows_per_parameter: float = MIN_ROWS_PER_PARAMETER,
) -> list[Doubt]:
    """Every reason to doubt a Calibration fitted to poses with `has_orientation` (N,).
    `configurations` (N,): distinct_configurations of the poses, so that the same joints
    measured again count once (default: every pose a configuration of its own)."""
    out: list[Doubt] = []
    has_rot = np.asarray(has_orientation, bool)
    n = has_rot.size
    keep = np.ones(n, bool)
    if cal.robust is not None:
        keep[[r.index for r in cal.robust.rejected]] = False
    if not cal.converged:
        out.append(Doubt("not converged", not_converged_text(cal)))
    if cal.variance_factor > max_variance_factor:
        out.append(
            Doubt(
                "variance factor",
                f"variance factor {cal.variance_factor:.4g} (limit {max_variance_factor:g}): "
                f"the residuals are {math.sqrt(cal.variance_factor):.3g} times the stated "
                "noise (a model that does not describe the robot, outliers the rejection did "
                "not catch, or --noise-mm / --noise-deg too small)",
            )
        )
    if cal.robust is not None:
        rejected = int(n - keep.sum())
        if n and rejected > breakdown * n:
            out.append(
                Doubt(
                    "robust breakdown",
                    f"robust rejection at its breakdown: {rejected} of {n} rows rejected "
                    f"({100 * rejected / n:.0f}%, more than {100 * breakdown:.0f}%)",
                )
            )
        if not getattr(cal.robust, "stable", True):
            out.append(
                Doubt(
                    "robust unstable",
                    f"robust rejection unstable: the rejected set still changed after "
                    f"{cal.robust.rounds} refits",
                )
            )
    rows, distinct = _distinct_rows(keep, has_rot, configurations)
    p = len(cal.x)
    if rows < min_rows_per_parameter * p:
        repeats = int(keep.sum()) - distinct
        again = (
            f" ({int(keep.sum())} poses of only {distinct} distinct configurations: the "
            f"{repeats} repeats of the same joints add no information about the robot)"
            if repeats
            else ""
        )
        out.append(
            Doubt(
                "few measurements",
                f"too few measurements: {int(keep.sum())} rows of the CSV give {rows} residuals "
                f"(3 per position, 3 per orientation, a repeated configuration counted once) for "
                f"{p} parameters ({rows / p:.2g} per parameter, fewer than "
                f"{min_rows_per_parameter:g}){again}: the fit can follow the noise and predict "
                "badly elsewhere; measure more configurations",
            )
        )
    b = bounds if bounds is not None else deviation_bounds(cal.model.robot)
    bad = implausible_deviations(cal, b)
    if bad:
        shown = ", ".join(
            f"{k} = {v * 1e3:.4g} mm" if k.rpartition("_")[0] in ("d", "a")
            else f"{k} = {math.degrees(v):.4g} deg"
            for k, v in bad[:4]
        )  # fmt: skip
        out.append(
            Doubt(
                "implausible deviation",
                f"implausible deviations from the nominal robot: {shown}"
                f"{' and more' if len(bad) > 4 else ''} (bounds {b[0] * 1e3:g} mm, "
                f"{math.degrees(b[1]):g} deg: the description's [plausibility], "
                "--max-deviation-mm / --max-deviation-deg)",
            )
        )
    return out


def refuse_doubtful(found: list[Doubt]) -> None:
    """Raise DoubtfulResultError for --strict when there is any doubt."""
    from calib.errors import DoubtfulResultError

    if found:
        raise DoubtfulResultError(
            f"doubtful result (--strict: nothing written): {found[0].message}"
            + (f"; and {len(found) - 1} more" if len(found) > 1 else ""),
            reasons=tuple(d.code for d in found),
        )


__all__ = [
    "CalibError",
    "Doubt",
    "check_measurements",
    "dataset_into_limits",
    "distinct_configurations",
    "doubts",
    "joints_into_limits",
]

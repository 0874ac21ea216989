"""ISO 9283:1998 pose accuracy and repeatability (clauses 7.2.1 and 7.2.2), and its test cube.

For one pose, n attained poses (x_j, y_j, z_j; a_j, b_j, c_j) and the command pose
(x_c, y_c, z_c; a_c, b_c, c_c):

- pose accuracy, position:  AP_P = sqrt((x̄ - x_c)² + (ȳ - y_c)² + (z̄ - z_c)²), with x̄ the
  barycentre (mean) of the attained positions;
- pose accuracy, orientation: AP_a = ā - a_c, AP_b = b̄ - b_c, AP_c = c̄ - c_c;
- pose repeatability, position: RP_l = l̄ + 3 S_l, with l_j = |p_j - p̄|, l̄ their mean and
  S_l = sqrt(Σ (l_j - l̄)² / (n - 1));
- pose repeatability, orientation: RP_a = ±3 S_a, S_a = sqrt(Σ (a_j - ā)² / (n - 1)).

a, b, c are the rotations about the x, y, z axes of the frame the poses are given in
(R = Rz(c) Ry(b) Rx(a), `calib.robot.transforms.rpy_from_matrix`); differences are wrapped to
(-π, π]. Everything in SI (m, rad); the edges convert.

`cube_poses(centre, edge)` places the standard's cube (clause 6.2): P1 at its centre, P2-P5 on
the diagonal plane C1-C2-C7-C8 at 10 % of that plane's diagonal from its corners.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from calib.data.dataset import Dataset
from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.robot.transforms import rpy_from_matrix

if TYPE_CHECKING:
    from calib.fit.registration import Registration

POSE_IDS = ("P1", "P2", "P3", "P4", "P5")
CORNER_FRACTION = 0.10  # P2-P5 from the corners of the diagonal plane, fraction of its diagonal


@dataclass(frozen=True)
class PoseFigures:
    """ISO 9283 figures of one pose [m, rad]: AP (position), AP_abc (orientation, 3) or None,
    RP (position), RP_abc (±, orientation, 3) or None, the barycentre and the cycle count."""

    pose_id: str
    n: int
    AP: float
    AP_xyz: np.ndarray
    RP: float
    AP_abc: np.ndarray | None
    RP_abc: np.ndarray | None
    barycentre: np.ndarray

    def to_dict(self) -> dict[str, object]:
        """Millimetres and degrees, the standard's units, keys with the unit in their name."""
        out: dict[str, object] = {
            "n": self.n,
            "AP_mm": 1e3 * self.AP,
            "APx_mm": 1e3 * float(self.AP_xyz[0]),
            "APy_mm": 1e3 * float(self.AP_xyz[1]),
            "APz_mm": 1e3 * float(self.AP_xyz[2]),
            "RP_mm": 1e3 * self.RP,
        }
        for k, axis in enumerate("abc"):
            out[f"AP{axis}_deg"] = (
                None if self.AP_abc is None else float(np.degrees(self.AP_abc[k]))
            )
            out[f"RP{axis}_deg"] = (
                None if self.RP_abc is None else float(np.degrees(self.RP_abc[k]))
            )
        return out


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to (-pi, pi], as the module docstring states (a difference of
    exactly +180 deg stays +180, not -180)."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def pose_figures(
    attained: np.ndarray,
    command: np.ndarray,
    pose_id: str = "",
    with_orientation: bool = True,
) -> PoseFigures:
    """ISO 9283 AP and RP of one pose: `attained` (n, 4, 4) poses of its n cycles, `command`
    (4, 4) the command pose, in one frame [m]. Orientation figures only if `with_orientation`."""
    attained = np.asarray(attained, dtype=float)
    command = np.asarray(command, dtype=float)
    n = attained.shape[0]
    if n < 2:
        raise CalibError(f"pose {pose_id}: {n} cycle(s); ISO 9283 needs at least 2 (30 normally)")
    p = attained[:, :3, 3]
    bary = p.mean(axis=0)
    ap_xyz = bary - command[:3, 3]
    lengths = np.linalg.norm(p - bary, axis=1)
    rp = float(lengths.mean() + 3.0 * lengths.std(ddof=1))
    ap_abc = rp_abc = None
    if with_orientation:
        c = rpy_from_matrix(command[:3, :3])
        # the attained angles relative to the command's, wrapped, so that a mean never
        # straddles the ±180 deg seam
        d = _wrap(rpy_from_matrix(attained[:, :3, :3]) - c)
        ap_abc = d.mean(axis=0)
        rp_abc = 3.0 * d.std(axis=0, ddof=1)
    return PoseFigures(pose_id, n, float(np.linalg.norm(ap_xyz)), ap_xyz, rp, ap_abc, rp_abc, bary)


def mean_ap_draws(
    bias: np.ndarray, sigma: float, cycles: int, draws: int, rng: np.random.Generator
) -> np.ndarray:
    """(draws,) mean AP over the poses [m] that `cycles` cycles would report, per draw, for
    poses whose attained positions sit at `bias` (P, 3) [m] from their command with an
    isotropic Gaussian scatter of `sigma` per axis [m] (robot and instrument together): the
    barycentre of n such visits is the bias plus a Gaussian of sigma / sqrt(n) per axis, so
    the draws give the scatter of AP (and of a ratio of two models' AP) that 30 cycles leave."""
    bias = np.asarray(bias, dtype=float)
    if cycles < 1 or draws < 1 or not sigma >= 0:
        raise CalibError(f"AP draws: cycles {cycles}, draws {draws}, sigma {sigma}: invalid")
    noise = rng.normal(0.0, sigma / np.sqrt(cycles), (draws, *bias.shape))
    out: np.ndarray = np.linalg.norm(bias + noise, axis=-1).mean(axis=-1)
    return out


def cube_poses(centre: np.ndarray, edge: float) -> dict[str, np.ndarray]:
    """The ISO 9283 test cube (edges along the frame's axes) of edge length `edge` [m] at
    `centre` (3): `corners` (8, 3) C1..C8 (C1-C4 the lower face, C5-C8 the upper, C_k+4 above
    C_k), `plane` (4, 3) the diagonal plane C1-C2-C7-C8, and `poses` (5, 3) P1..P5: P1 at the
    centre, P2..P5 on the plane's diagonals at CORNER_FRACTION of a diagonal from C1, C2, C7,
    C8 in that order (P2 and P4 on one diagonal, P3 and P5 on the other)."""
    if not edge > 0:
        raise CalibError(f"test cube: edge {edge} m, must be positive")
    c = np.asarray(centre, dtype=float)
    h = 0.5 * edge
    lower = [(-h, -h, -h), (h, -h, -h), (h, h, -h), (-h, h, -h)]
    corners = c + np.array(lower + [(x, y, h) for x, y, _ in lower])
    # C1 = (-,-,-), C2 = (+,-,-), C7 = (+,+,+), C8 = (-,+,+): a plane through the cube's centre
    plane = corners[[0, 1, 6, 7]]
    ends = [(plane[0], plane[2]), (plane[1], plane[3])]  # the plane's two diagonals
    poses = [c]
    for start, stop in (ends[0], ends[1], ends[0][::-1], ends[1][::-1]):
        poses.append(start + CORNER_FRACTION * (stop - start))
    return {"corners": corners, "plane": plane, "poses": np.array(poses)}


def group_cycles(
    pose_ids: list[str], cycles: list[str], rows: np.ndarray, where: str
) -> dict[str, np.ndarray]:
    """Row indices of each pose P1..P5, in cycle order, from the `pose_id` and `cycle` cells
    of a dataset (`rows`: the file's line numbers). Every pose must be present and have the same
    cycles as P1, each once; else a CalibError naming the file and the pose, cycle or row."""
    by_pose: dict[str, dict[int, int]] = {p: {} for p in POSE_IDS}
    for k, (pid, cyc) in enumerate(zip(pose_ids, cycles, strict=True)):
        line = int(rows[k])
        pid = pid.strip()
        if pid not in by_pose:
            raise CalibError(
                f"{where}: row {line}, column pose_id: {pid!r} is not one of {', '.join(POSE_IDS)}"
            )
        try:
            c = int(cyc)
        except ValueError:
            raise CalibError(
                f"{where}: row {line}, column cycle: {cyc!r} is not a whole number"
            ) from None
        if c in by_pose[pid]:
            raise CalibError(
                f"{where}: row {line}: pose {pid} cycle {c} again (first at row "
                f"{int(rows[by_pose[pid][c]])})"
            )
        by_pose[pid][c] = k
    missing = [p for p in POSE_IDS if not by_pose[p]]
    if missing:
        raise CalibError(f"{where}: no rows of pose {', '.join(missing)} (ISO 9283 needs P1-P5)")
    ref = set(by_pose["P1"])
    for pid in POSE_IDS:
        have = set(by_pose[pid])
        if have != ref:
            lacking = sorted(ref - have)
            if lacking:
                raise CalibError(f"{where}: pose {pid} misses cycle {lacking[0]} (P1 has it)")
            raise CalibError(
                f"{where}: pose P1 misses cycle {sorted(have - ref)[0]} (pose {pid} has it)"
            )
    return {p: np.array([by_pose[p][c] for c in sorted(ref)]) for p in POSE_IDS}


def figures_from_dataset(data: Dataset, cal: Calibration) -> dict[str, PoseFigures]:
    """ISO 9283 figures of measured cycles: `data` with columns `pose_id` (P1-P5) and `cycle`,
    each pose commanded to the same joints in every cycle; the command pose is `cal`'s
    prediction at those joints (the pose the controller aims at). Orientation figures where
    every row of a pose has an orientation. Bad input: a CalibError naming file, row, column."""
    for col in ("pose_id", "cycle"):
        if col not in data.extra:
            raise CalibError(f"{data.path}: missing column {col} (ISO 9283 needs pose_id, cycle)")
    rows = np.array([data.line(i) for i in range(len(data))], dtype=int)
    groups = group_cycles(data.extra["pose_id"], data.extra["cycle"], rows, data.path)
    out: dict[str, PoseFigures] = {}
    for pid, idx in groups.items():
        if len(idx) < 2:  # pose_figures' refusal, naming the file and the row
            raise CalibError(
                f"{data.path}: row {int(rows[idx[0]])}: pose {pid} has {len(idx)} cycle; "
                "ISO 9283 needs at least 2 (30 normally)"
            )
        q = data.q[idx]
        moved = np.flatnonzero(np.abs(q - q[0]).max(axis=1) > 1e-9)
        if moved.size:
            raise CalibError(
                f"{data.path}: row {int(rows[idx[moved[0]]])}: pose {pid} commanded to other "
                f"joints than in its first cycle (row {int(rows[idx[0]])})"
            )
        command = cal.predict(q[:1])[0]
        out[pid] = pose_figures(
            data.poses[idx], command, pid, bool(np.all(data.has_orientation[idx]))
        )
    return out


def figures_table_markdown(figures: dict[str, PoseFigures], title: str = "") -> str:
    """A Markdown table of the figures per pose (mm, deg)."""
    lines = [f"### {title}", ""] if title else []
    lines += [
        "| pose | n | AP [mm] | RP [mm] | APa [deg] | APb [deg] | APc [deg] |",
        "|---|---|---|---|---|---|---|",
    ]
    for pid, f in figures.items():
        d = f.to_dict()

        def cell(k: str, d: dict[str, object] = d) -> str:
            v = d[k]
            return "—" if v is None else f"{v:.4f}"

        lines.append(
            f"| {pid} | {f.n} | {d['AP_mm']:.4f} | {d['RP_mm']:.4f} | {cell('APa_deg')} | "
            f"{cell('APb_deg')} | {cell('APc_deg')} |"
        )
    return "\n".join(lines) + "\n"


def figures_registered(
    data: Dataset, cal: Calibration, frames: tuple[str, ...]
) -> tuple[dict[str, PoseFigures], Registration]:
    """`h4 iso9283 --register`: the calibration's `frames` registered on the file's
    `split=calibration` rows (configurations measured in the same set-up as the cycles; the
    robot's parameters kept, calib.fit.registration), the figures of the other rows' cycles in
    those frames. A file without a split column: registered on the cycles themselves, which
    then absorb up to the registration's degrees of freedom of the AP (said by the caller)."""
    from calib.fit.registration import register_dataset

    if "split" in data.extra:
        fit_rows = data.split("calibration")
        cycles = data.subset(np.array([s.strip() != "calibration" for s in data.extra["split"]]))
        if not len(cycles):
            raise CalibError(f"{data.path}: every row has split = calibration: no cycles left")
    else:
        fit_rows = cycles = data
    reg = register_dataset(cal, fit_rows, frames)
    return figures_from_dataset(cycles, reg.calibration), reg

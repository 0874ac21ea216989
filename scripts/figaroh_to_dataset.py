"""Convert a FIGAROH calibration CSV into an h4 dataset CSV.

FIGAROH's layout (figaroh `calibration_tools.load_data`, one marker): columns `x1,y1,z1`
(the measured frame's position [m] in the measurement frame), `phix1,phiy1,phiz1` (its
orientation as pinocchio's roll-pitch-yaw [rad]: R = Rz(phiz) Ry(phiy) Rx(phix), the
`pin.rpy.matrixToRpy` of the frame's rotation, which figaroh's `calc_updated_fkm` compares with
them), then one column per joint [rad] named as in the URDF. The h4 dataset wants millimetres,
degrees and a unit quaternion w first (docs/interfaces.md):

    python scripts/figaroh_to_dataset.py calibration.csv --out ur10e.csv --joints \\
        shoulder_pan_joint,shoulder_lift_joint,elbow_joint,wrist_1_joint,wrist_2_joint,wrist_3_joint

`--joints` lists the file's joint columns in the chain's order (they become q1_deg..qN_deg;
default: every column that is not a pose column, in file order). Without `phix1..phiz1` the
rows are position-only. `--validation 3,8` marks those rows (1 = the first data row) as
`split=validation`, the others `calibration`, for a held-out check. Rows keep their order, and
`pose_id` is the row number. Bad input: one line naming the file, row and column, exit 2.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from calib.data.outputs import plan_outputs
from calib.errors import CalibError
from calib.robot.transforms import matrix_from_rpy, quat_from_matrix

POSITION = ("x1", "y1", "z1")
RPY = ("phix1", "phiy1", "phiz1")


def _number(path: Path, line: int, column: str, cell: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise CalibError(f"{path}: row {line}: column {column}: {cell!r} is not a number") from None
    if not math.isfinite(v):
        raise CalibError(f"{path}: row {line}: column {column}: {cell!r} is not finite")
    return v


def read_figaroh(
    path: Path, joints: list[str] | None
) -> tuple[list[str], np.ndarray, np.ndarray | None, np.ndarray]:
    """(joint names, positions (N, 3) [m], rpy (N, 3) [rad] or None, joints (N, J) [rad])."""
    with path.open(newline="", encoding="utf-8-sig") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise CalibError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in POSITION if c not in header]
    if missing:
        raise CalibError(f"{path}: missing column {missing[0]} (FIGAROH layout: x1,y1,z1[,phix1,"
                         "phiy1,phiz1], then the joints in radians)")  # fmt: skip
    has_rpy = [c in header for c in RPY]
    if any(has_rpy) and not all(has_rpy):
        raise CalibError(f"{path}: missing column {RPY[has_rpy.index(False)]} (phix1,phiy1,phiz1 "
                         "come together)")  # fmt: skip
    pose = set(POSITION + (RPY if all(has_rpy) else ()))
    names = joints if joints is not None else [h for h in header if h not in pose]
    for name in names:
        if name not in header:
            raise CalibError(f"{path}: missing joint column {name}")
    col = {h: i for i, h in enumerate(header)}
    data = rows[1:]
    if not data:
        raise CalibError(f"{path}: no data rows")

    def table(columns: tuple[str, ...] | list[str]) -> np.ndarray:
        out = np.empty((len(data), len(columns)))
        for k, row in enumerate(data):
            if len(row) != len(header):
                raise CalibError(f"{path}: row {k + 2}: {len(row)} cells, the header has "
                                 f"{len(header)}")  # fmt: skip
            for j, c in enumerate(columns):
                out[k, j] = _number(path, k + 2, c, row[col[c]])
        return out

    rpy = table(RPY) if all(has_rpy) else None
    return names, table(POSITION), rpy, table(names)


def dataset_text(
    positions: np.ndarray, rpy: np.ndarray | None, q: np.ndarray, validation: set[int]
) -> str:
    """The dataset CSV: pose_id, [split,] x_mm,y_mm,z_mm, [qw,qx,qy,qz,] q1_deg..qN_deg."""
    n, nj = q.shape
    head = ["pose_id"] + (["split"] if validation else []) + ["x_mm", "y_mm", "z_mm"]
    quats = None
    if rpy is not None:
        head += ["qw", "qx", "qy", "qz"]
        quats = quat_from_matrix(matrix_from_rpy(rpy))
    head += [f"q{j + 1}_deg" for j in range(nj)]
    lines = [",".join(head)]
    for i in range(n):
        cells = [str(i + 1)]
        if validation:
            cells.append("validation" if i + 1 in validation else "calibration")
        cells += [repr(float(v)) for v in positions[i] * 1e3]
        if quats is not None:
            cells += [repr(float(v)) for v in quats[i]]
        cells += [repr(float(v)) for v in np.degrees(q[i])]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("figaroh_csv")
    p.add_argument("--out", required=True, help="the h4 dataset CSV to write")
    p.add_argument("--joints", help="the file's joint columns in chain order, comma-separated")
    p.add_argument("--validation", default="", help="rows (1 = first data row) held out")
    args = p.parse_args(argv)
    src = Path(args.figaroh_csv)
    try:
        joints = [j.strip() for j in args.joints.split(",")] if args.joints else None
        names, pos, rpy, q = read_figaroh(src, joints)
        held = {int(v) for v in args.validation.split(",") if v.strip()}
        bad = sorted(v for v in held if not 1 <= v <= len(q))
        if bad:
            raise CalibError(f"--validation: row {bad[0]} is not one of the {len(q)} data rows")
        plan = plan_outputs({"FIGAROH file": src}, {"dataset": args.out})
        plan.write({"dataset": dataset_text(pos, rpy, q, held)})
    except (CalibError, OSError) as exc:
        print(f"figaroh_to_dataset: error: {exc}", file=sys.stderr)
        return 2
    what = "positions and orientations" if rpy is not None else "positions only"
    print(f"{len(q)} rows ({what}; joints {', '.join(names)} -> q1_deg..q{len(names)}_deg): "
          f"wrote {args.out}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Convert Boby & Klimchik's laser-tracker file (N1N2N3Jval.csv) into an h4 dataset CSV.

    git -C LaserTrackerPoseData4KinIdent show HEAD:N1N2N3Jval.csv > N1N2N3Jval.csv
    python scripts/convert_boby_klimchik.py N1N2N3Jval.csv --out fanuc.csv

The source (github.com/RABKKK/LaserTrackerPoseData4KinIdent; R. A. Boby, A. Klimchik,
"Combination of geometric and parametric approaches for kinematic identification of an
industrial robot", Robotics and Computer-Integrated Manufacturing, 2021) has no header and 21
numbers per row: the positions [mm, tracker frame] of the three SMRs N1, N2, N3 on the nest
(columns 1-9), six columns that are zero in every row (10-15), and the controller's joint
values J1..J6 [deg] (16-21) of a FANUC R-2000iC/165F, J3 in FANUC's convention (the forearm
against the horizontal). The output has one row per SMR and configuration: `pose_id` (`c01`..,
the source row), `target` (`smr1`..`smr3` for N1..N3), `x_mm,y_mm,z_mm` and `q1_deg..q6_deg`
as the controller gave them (`calib/robots/fanuc_r2000ic165f.toml` maps them). The data have no
licence: convert a copy for your own use, do not redistribute it.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys

import numpy as np

N_SMR = 3
JOINT_COLUMNS = slice(15, 21)  # the source's 1-based columns 16-21: J1..J6 [deg]
ZERO_COLUMNS = slice(9, 15)
HEADER = ["pose_id", "target", "x_mm", "y_mm", "z_mm"] + [f"q{k}_deg" for k in range(1, 7)]


class SourceError(ValueError):
    """A source file not in the layout above, with the 1-based row where known."""

    def __init__(self, path: str, message: str, row: int | None = None) -> None:
        where = f"{path}" if row is None else f"{path}: row {row}"
        super().__init__(f"{where}: {message}")
        self.path = path
        self.row = row


def read_source(path: str) -> np.ndarray:
    """The (N, 21) numbers of the source file; refuses another layout by row."""
    rows = []
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, start=1):
            if not line.strip():
                continue
            fields = line.replace(",", " ").split()
            if len(fields) != 21:
                raise SourceError(path, f"{len(fields)} numbers, expected 21", number)
            try:
                values = [float(v) for v in fields]
            except ValueError:
                raise SourceError(path, "not a number", number) from None
            if not np.all(np.isfinite(values)):
                raise SourceError(path, "not a finite number", number)
            if any(values[ZERO_COLUMNS]):
                raise SourceError(path, "columns 10-15 are not zero: another layout?", number)
            rows.append(values)
    if not rows:
        raise SourceError(path, "no rows")
    return np.asarray(rows)


def dataset_rows(source: np.ndarray) -> list[list[str]]:
    """One output row per SMR and configuration (numbers as repr: they read back exactly)."""
    out = []
    for k, row in enumerate(source, start=1):
        joints = [repr(float(v)) for v in row[JOINT_COLUMNS]]
        for smr in range(N_SMR):
            xyz = [repr(float(v)) for v in row[3 * smr : 3 * smr + 3]]
            out.append([f"c{k:02d}", f"smr{smr + 1}", *xyz, *joints])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("source", help="N1N2N3Jval.csv")
    ap.add_argument("--out", required=True, help="the h4 dataset CSV to write")
    args = ap.parse_args(argv)
    if os.path.abspath(args.out) == os.path.abspath(args.source):
        print(f"convert: {args.out}: would replace its own input", file=sys.stderr)
        return 2
    try:
        source = read_source(args.source)
    except (OSError, SourceError) as exc:
        print(f"convert: {exc}", file=sys.stderr)
        return 2
    with open(args.out, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(HEADER)
        writer.writerows(dataset_rows(source))
    print(f"{len(source)} configurations, {N_SMR * len(source)} rows: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

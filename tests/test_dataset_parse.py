"""The dataset reader's cells (`calib.data.dataset._cell`, `_parse_rows`; issue 29): a plain
ASCII number is read at once, anything else takes `_number`'s way with its refusals, and the
chunk's arrays are made once from lists. The oracle is Python itself: float() and
math.radians of each cell, computed here, and the refusals' messages written out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.data.dataset import read_dataset
from calib.errors import CalibError
from tests.conftest import write_csv


def test_every_cell_is_pythons_float_bit_for_bit(tmp_path, robot):
    """300 rows of random numbers written with 17 digits, in degrees and millimetres, with a
    quaternion on every other row: each joint is math.radians(float(cell)), each position
    1e-3 * float(cell), each rotation the quaternion over its norm, bit for bit; rows without
    a quaternion have none. Catches a row's numbers or orientation given to another row, a
    unit applied to the wrong columns, and a parse that rounds."""
    rng = np.random.default_rng(3)
    header = [*robot.joint_columns, "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"]
    rows, want_q, want_p, want_w = [], [], [], []
    for k in range(300):
        q = rng.uniform(-170, 170, 6)
        p = rng.uniform(-2000, 2000, 3)
        quat = rng.normal(size=4) if k % 2 else None
        rows.append([repr(float(v)) for v in (*q, *p)]
                    + ([repr(float(v)) for v in quat / np.linalg.norm(quat)] if quat is not None
                       else ["", "", "", ""]))  # fmt: skip
        want_q.append([math.radians(float(c)) for c in rows[-1][:6]])
        want_p.append([1e-3 * float(c) for c in rows[-1][6:9]])
        want_w.append(quat is not None)
    write_csv(tmp_path / "d.csv", header, rows)
    d = read_dataset(tmp_path / "d.csv", robot.joint_columns)
    assert d.q.tolist() == want_q
    assert d.positions.tolist() == want_p
    assert d.has_orientation.tolist() == want_w
    for k in [i for i, turned in enumerate(want_w) if turned]:
        w = [float(c) for c in rows[k][9:]]
        n = math.sqrt(sum(v * v for v in w))
        w = [v / n for v in w]
        x, y, z = w[1], w[2], w[3]
        assert abs(d.rotations[k][0, 0] - (1 - 2 * (y * y + z * z))) < 1e-15
        assert abs(d.rotations[k][1, 0] - 2 * (x * y + w[0] * z)) < 1e-15
    assert np.array_equal(d.rotations[~np.array(want_w)], np.tile(np.eye(3), (150, 1, 1)))


@pytest.mark.parametrize(
    ("cell", "why"),
    [
        ("1_000", "not a number: '1_000'"),
        ("inf", "not a finite number: 'inf'"),
        ("nan", "not a finite number: 'nan'"),
        ("\u0661\u0662", "not a number: '\u0661\u0662'"),  # Arabic-Indic digits: float() takes them
        ("1.5.2", "not a number: '1.5.2'"),
    ],
)
def test_a_cell_float_would_take_or_not_is_refused_naming_the_files_column(
    tmp_path, robot, cell, why
):
    """A bad cell in the second row's x_m column (a file in metres): one line naming the file,
    the row (the file's line 3) and the column as the file spells it, x_m, then why. Catches
    the fast way taking 1_000, inf, nan or other digits that float() reads, and a message
    that names the bare column x."""
    header = [f"q{i}_rad" for i in ("1", "2", "2p", "4", "5", "6")] + ["x_m", "y_m", "z_m"]
    rows = [["0.1"] * 6 + ["1.0", "2.0", "3.0"], ["0.1"] * 6 + [cell, "2.0", "3.0"]]
    path = tmp_path / "m.csv"
    write_csv(path, header, rows)
    with pytest.raises(CalibError) as exc:
        read_dataset(path, robot.joint_columns)
    assert str(exc.value) == f"{path}: row 3, column x_m: {why}"

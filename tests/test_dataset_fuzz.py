"""Fuzzing the dataset reader: random bytes, truncations, shuffled columns, mutated cells.

Property: `read_dataset` either refuses a file with CalibError (never another exception) or
returns exactly what an independent reader of interfaces.md's contract, written here, reads from
it; and it refuses every file that reader calls invalid. So no mutation can give a changed
result unless the file is still a valid dataset. Most cases run in-process; a few go through
`h4 calibrate` (no traceback, one line, the input intact).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

from calib.data.dataset import read_dataset, write_dataset
from calib.errors import CalibError
from tests.conftest import h4_in_process, noisy_campaign

JOINTS = ["q1_deg", "q2_deg", "q2p_deg", "q4_deg", "q5_deg", "q6_deg"]
POS = ["x_mm", "y_mm", "z_mm"]
QUAT = ["qw", "qx", "qy", "qz"]


class Invalid(Exception):
    pass


def _num(cell: str) -> float:
    # float() strips ASCII whitespace only; str.strip() would strip the control characters
    # \x1c-\x1f too, which are no number's padding (a byte spliced into a file)
    s = cell.strip(" \t\n\r\x0b\x0c")
    allowed = set("0123456789+-.eE")
    if not s or not set(s) <= allowed:
        raise Invalid(cell)
    try:
        v = float(s)
    except ValueError:
        raise Invalid(cell) from None
    if not math.isfinite(v):
        raise Invalid(cell)
    return v


def oracle(raw: bytes) -> dict[str, object]:
    """The contract, read independently: UTF-8 (a BOM allowed), comma-separated, unique header
    names, the required columns, every row as long as the header, finite numbers (digits,
    sign, point, exponent only), a quaternion all there or all empty and of norm 1 +- 1e-3,
    split values calibration / validation. Returns joints [deg], positions [mm], quaternions
    (None where empty), the other columns."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise Invalid("encoding") from None
    text = text.removeprefix("\ufeff")
    if "\x00" in text:
        raise Invalid("nul")
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error:
        raise Invalid("csv") from None
    if not rows:
        raise Invalid("empty")
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        raise Invalid("duplicate")
    if not set(JOINTS + POS) <= set(header):
        raise Invalid("missing")
    quat = any(c in header for c in QUAT)
    if quat and not set(QUAT) <= set(header):
        raise Invalid("partial quaternion columns")
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    if not body:
        raise Invalid("no rows")
    others = [h for h in header if h not in JOINTS + POS + QUAT]
    out: dict[str, list] = {"q": [], "p": [], "quat": [], **{h: [] for h in others}}
    for r in body:
        if len(r) != len(header):
            raise Invalid("cells")
        cell = dict(zip(header, r))
        out["q"].append([_num(cell[c]) for c in JOINTS])
        out["p"].append([_num(cell[c]) for c in POS])
        qc = [cell[c].strip() for c in QUAT] if quat else ["", "", "", ""]
        if any(qc):
            if not all(qc):
                raise Invalid("partial quaternion")
            v = [_num(c) for c in qc]
            if abs(math.sqrt(sum(x * x for x in v)) - 1) > 1e-3:
                raise Invalid("norm")
            out["quat"].append(v)
        else:
            out["quat"].append(None)
        for h in others:
            out[h].append(cell[h])
    if "split" in others and not all(
        s.strip() in ("calibration", "validation") for s in out["split"]
    ):
        raise Invalid("split")
    return out


def agree(path: Path, raw: bytes) -> bool:
    """read_dataset and the oracle agree on `raw`; returns whether it was valid."""
    path.write_bytes(raw)
    try:
        expected = oracle(raw)
    except Invalid:
        expected = None
    try:
        d = read_dataset(path)
    except CalibError:
        assert expected is None, f"refused a valid file: {raw[:200]!r}"
        return False
    assert expected is not None, f"accepted an invalid file: {raw[:300]!r}"
    np.testing.assert_array_equal(d.q, np.radians(np.array(expected["q"])))
    np.testing.assert_array_equal(d.positions, 1e-3 * np.array(expected["p"]))
    has = np.array([v is not None for v in expected["quat"]])  # type: ignore[union-attr]
    np.testing.assert_array_equal(d.has_orientation, has)
    for k, v in d.extra.items():
        assert v == expected[k]
    return True


@pytest.fixture(scope="module")
def base(robot) -> bytes:
    import tempfile

    q, _, noisy = noisy_campaign(robot, "parallelogram", n=12)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "D.csv"
        split = ["calibration"] * 8 + ["validation"] * 4
        write_dataset(p, q, noisy, {"pose_id": [f"p{i}" for i in range(12)], "split": split})
        return p.read_bytes()


def _cells(raw: bytes) -> list[list[str]]:
    return list(csv.reader(io.StringIO(raw.decode())))


def _join(rows: list[list[str]]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue().encode()


CELL_MUTATIONS = [
    "", " ", "nan", "inf", "-inf", "1e309", "1_0", "0x10", "1,5", "1;5", "١٢", "½", "1e-400",
    "abc", "-0", "+3", ".5", "5.", "1e3", "\t7\t", '"', "calibration", "validation",
    "Calibration", "calib", "0.70710678", "1.0005", "2", "-1", "\x00", "é",
]  # fmt: skip


def test_fuzz_the_reader_in_process(tmp_path, base):
    """Catches a reader that raises something other than CalibError on a malformed file
    (IndexError, csv.Error, UnicodeDecodeError, ...), accepts an invalid one, or reads a file
    differently from the contract (a duplicated column's last copy, a BOM-renamed column,
    a split value dropped, "1_0" read as 10)."""
    rng = np.random.default_rng(0)
    path = tmp_path / "F.csv"
    rows = _cells(base)
    n_valid = n_cases = 0
    assert agree(path, base)
    for case in range(5000):
        kind = case % 6
        if kind == 0:  # random bytes spliced in
            b = bytearray(base)
            for _ in range(int(rng.integers(1, 4))):
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
            raw = bytes(b)
        elif kind == 1:  # truncation
            raw = base[: int(rng.integers(len(base)))]
        elif kind == 2:  # shuffled columns (header and cells together: still valid)
            perm = rng.permutation(len(rows[0]))
            raw = _join([[r[i] for i in perm] for r in rows])
        elif kind == 3:  # one or two mutated cells
            mutated = [list(r) for r in rows]
            for _ in range(int(rng.integers(1, 3))):
                i = int(rng.integers(len(mutated)))
                j = int(rng.integers(len(mutated[0])))
                mutated[i][j] = CELL_MUTATIONS[int(rng.integers(len(CELL_MUTATIONS)))]
            raw = _join(mutated)
        elif kind == 4:  # a header renamed, duplicated or dropped
            mutated = [list(r) for r in rows]
            j = int(rng.integers(len(mutated[0])))
            op = int(rng.integers(3))
            if op == 0:
                mutated[0][j] = mutated[0][(j + 1) % len(mutated[0])]
            elif op == 1:
                mutated[0][j] = mutated[0][j].upper()
            else:
                mutated = [r[:j] + r[j + 1 :] for r in mutated]
            raw = _join(mutated)
        else:  # encodings, separators, BOM, line endings, blank lines
            op = int(rng.integers(5))
            text = base.decode()
            raw = [
                b"\xef\xbb\xbf" + base,
                text.replace(",", ";").encode(),
                text.encode("utf-16"),
                text.replace("\n", "\r\n").encode(),
                text.replace("\n", "\n\n", 3).encode("latin-1"),
            ][op]
        n_valid += agree(path, raw)
        n_cases += 1
    assert n_cases == 5000 and 500 < n_valid < 4500  # both outcomes are exercised


def test_fuzz_through_the_command_line(tmp_path, base):
    """Catches a traceback, a multi-line error or an input changed by `h4 calibrate` on mutated
    files (a few cases, each a whole fit)."""
    rng = np.random.default_rng(1)
    for k in range(4):
        b = bytearray(base)
        for _ in range(3):
            b[int(rng.integers(len(b)))] = int(rng.integers(256))
        if k == 3:
            b = b[: len(b) // 2]
        path = tmp_path / f"F{k}.csv"
        path.write_bytes(bytes(b))
        res = h4_in_process("calibrate", path, "--model", "2", "--out", tmp_path / f"P{k}.json")
        assert "Traceback" not in res.stderr
        assert res.returncode in (0, 2, 3), res.stderr
        if res.returncode == 2:
            assert len(res.stderr.strip().splitlines()) == 1, res.stderr
            assert not (tmp_path / f"P{k}.json").exists()
        assert path.read_bytes() == bytes(b)


def test_fuzz_duplicated_configurations_are_counted_once(tmp_path, base):
    """Issue 24 #2: rows repeated (whole or with a new pose_id, anywhere in the file) are the
    same configuration. For random repeats of random rows, the distinct configurations
    calib counts (the measurement doubt's and `h4 check`'s) equal the oracle's count of
    distinct joint tuples read independently. Catches counting rows or pose_ids."""
    from calib.fit.plausibility import distinct_configurations

    rng = np.random.default_rng(2)
    rows = _cells(base)
    header, body = rows[0], rows[1:]
    pid = header.index("pose_id")
    path = tmp_path / "F.csv"
    for case in range(200):
        picked = [
            list(body[int(i)]) for i in rng.integers(len(body), size=int(rng.integers(1, 30)))
        ]
        for r in picked:
            if rng.random() < 0.5:
                r[pid] = f"again{case}-{rng.integers(1_000_000)}"
        mixed = [list(r) for r in body] + picked
        order = rng.permutation(len(mixed))
        raw = _join([header] + [mixed[i] for i in order])
        expected = oracle(raw)
        path.write_bytes(raw)
        d = read_dataset(path)
        assert int(distinct_configurations(d.q).max()) + 1 == len({tuple(q) for q in expected["q"]})


PARAM_VALUES = [True, False, "0.001", None, [], {}, float("nan"), float("inf"), -float("inf"),
                1e308, -1e308, 1e3, 7.0, 1e-4, 0, -2e-3]  # fmt: skip


def _params_oracle(key: str, value: object, extent: float) -> bool:
    """Whether a PARAMS.json parameter of that name and value is loadable, by the contract of
    docs/interfaces.md read independently: a JSON number (not a bool), finite, a length at
    most the robot's extent (>= 1 m), an angle at most 2 pi, anything else at most 1."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return False
    kind = key.split("_")[0]
    bound = max(extent, 1.0) if kind in ("d", "a", "b") else (
        2 * math.pi if kind in ("theta", "alpha", "beta") else 1.0)  # fmt: skip
    return abs(value) <= bound


def test_fuzz_hand_edited_params(tmp_path, base):
    """Issue 24 #5: random hand edits of a PARAMS.json's parameters (booleans, strings, null,
    non-finite, absurd and plausible numbers, one to three at a time). load_calibration
    either refuses with CalibError exactly when the oracle calls an edit invalid, or reads
    every parameter as written. Catches `true` read as 1.0, a string parsed, 1e308 or NaN
    loaded, and any other exception."""
    import json

    from calib.cli import main
    from calib.fit.calibration import load_calibration

    data = tmp_path / "D.csv"
    data.write_bytes(base)
    params = tmp_path / "P.json"
    assert main(["calibrate", str(data), "--model", "2", "--out", str(params)]) in (0, 3)
    doc = json.loads(params.read_text())
    names = list(doc["parameters"])
    extent = sum(abs(v) for k, v in doc["nominal"].items() if k.split("_")[0] in ("d", "a", "b"))
    rng = np.random.default_rng(3)
    edited = tmp_path / "E.json"
    n_valid = 0
    for _ in range(300):
        new = json.loads(json.dumps(doc))
        edits = {}
        for _ in range(int(rng.integers(1, 4))):
            key = names[int(rng.integers(len(names)))]
            edits[key] = PARAM_VALUES[int(rng.integers(len(PARAM_VALUES)))]
        new["parameters"].update(edits)
        edited.write_text(json.dumps(new))
        valid = all(_params_oracle(k, v, extent) for k, v in edits.items())
        try:
            cal = load_calibration(str(edited))
        except CalibError:
            assert not valid, edits
            continue
        assert valid, edits
        n_valid += 1
        for k, v in edits.items():
            assert cal.parameters[k] == float(v)  # type: ignore[arg-type]
    assert 20 < n_valid < 280  # both outcomes are exercised

"""The measurement dataset CSV of interfaces.md: read, validate, write.

Columns: the robot's joints in degrees (`Robot.joint_columns`; the Smart H4's
`q1_deg,q2_deg,q2p_deg,q4_deg,q5_deg,q6_deg`, a plain arm's `q1_deg`..`q6_deg`: the
controller's values, which the robot's joint map turns into chain angles), `x_mm,y_mm,z_mm`
(probe position in the tracker frame) and `qw,qx,qy,qz` (probe orientation, unit quaternion,
w first). Other columns are kept as strings. A row whose quaternion cells are empty, or a file
without quaternion columns, carries a position only. Inside, everything is SI.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import os
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.data.table import (
    Interned,
    header_error,
    raise_after,
    read_table,
    rows_per_chunk,
    stream_table,
)
from calib.errors import CalibError, InputFormatError
from calib.robot.transforms import matrix_from_quat, quat_from_matrix, transform_from_rt

JOINT_COLUMNS = ("q1_deg", "q2_deg", "q2p_deg", "q4_deg", "q5_deg", "q6_deg")  # the Smart H4's
POSITION_COLUMNS = ("x_mm", "y_mm", "z_mm")
QUAT_COLUMNS = ("qw", "qx", "qy", "qz")
POSE_COLUMNS = POSITION_COLUMNS + QUAT_COLUMNS


@dataclass(frozen=True)
class Dataset:
    """Measurements at N configurations.

    q: (N, 6) commanded joints [rad]; positions: (N, 3) [m]; rotations: (N, 3, 3), identity where
    `has_orientation` is False; extra: the other columns, by name, as strings; rows: the 1-based
    line number of each row in its file (header = line 1); path: where it was read from.
    """

    q: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    has_orientation: np.ndarray
    extra: dict[str, list[str]] = field(default_factory=dict)
    rows: np.ndarray | None = None
    path: str = ""

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) measured probe poses (rotation = identity where there is none)."""
        return transform_from_rt(self.rotations, self.positions)

    def subset(self, mask: np.ndarray) -> Dataset:
        idx = np.flatnonzero(mask) if mask.dtype == bool else np.asarray(mask)
        return Dataset(
            q=self.q[idx],
            positions=self.positions[idx],
            rotations=self.rotations[idx],
            has_orientation=self.has_orientation[idx],
            extra={k: [v[i] for i in idx] for k, v in self.extra.items()},
            rows=None if self.rows is None else self.rows[idx],
            path=self.path,
        )

    def split(self, name: str) -> Dataset:
        """The rows whose `split` column equals `name`; all rows when there is no such column."""
        if "split" not in self.extra:
            return self
        mask = np.array([s.strip() == name for s in self.extra["split"]])
        if not mask.any():
            raise CalibError(f"{self.path}: no row has split = {name}")
        return self.subset(mask)

    def line(self, i: int) -> int:
        """Row i's line in its file (its 1-based position when the rows are not a file's)."""
        return int(self.rows[i]) if self.rows is not None else i + 1

    def row_label(self, i: int) -> str:
        """How to name row i in a message: its line in the file and its pose_id if any."""
        line = f"row {self.line(i)}"
        if "pose_id" in self.extra:
            line += f" (pose_id {self.extra['pose_id'][i]})"
        return line


def _number(text: str, where: str) -> float:
    if "_" in text or not text.strip().isascii():
        # float() reads "1_000" as 1000 and Arabic-Indic digits: not numbers a file carries
        raise CalibError(f"{where}: not a number: {text!r}")
    try:
        value = float(text)
    except ValueError:
        raise CalibError(f"{where}: not a number: {text!r}") from None
    if not math.isfinite(value):
        raise CalibError(f"{where}: not a finite number: {text!r}")
    return value


def _cell(text: str, path: Path, line: int, column: str) -> float:
    """`_number` of a cell of `path`'s row `line`, column `column`, its message made only for
    a cell it refuses: the plain ASCII number of almost every cell is read at once (100,000
    rows of 13 cells made 1.3 million messages no one read, issue 29); anything else takes
    `_number`'s own way, with its refusals."""
    if text.isascii() and "_" not in text:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if math.isfinite(value):
            return value
    return _number(text, f"{path}: row {line}, column {column}")


SPLIT_VALUES = ("calibration", "validation")


def _read_rows(path: Path) -> tuple[list[str], list[tuple[int, list[str]]]]:
    return read_table(path)


def _check_split(path: Path, values: list[str], lines: Sequence[int] | np.ndarray) -> None:
    """Every `split` cell is one of SPLIT_VALUES: another value would drop its row unseen."""
    for value, line in zip(values, (int(v) for v in lines)):
        if value.strip() not in SPLIT_VALUES:
            others = sorted({v.strip() for v in values if v.strip() not in SPLIT_VALUES})
            raise InputFormatError(
                f"{path}: row {line}: split = {value.strip()!r} is not one of "
                f"{', '.join(SPLIT_VALUES)} (unknown values in the file: "
                f"{', '.join(repr(v) for v in others)})",
                path=str(path), detail="split value", row=line, column="split",
            )  # fmt: skip


def _all_or_none(path: Path, header: list[str], columns: tuple[str, ...], what: str) -> bool:
    """Whether `columns` are there; a partial set is an error naming the first one missing."""
    present = [c in header for c in columns]
    if any(present) and not all(present):
        absent = columns[present.index(False)]
        raise CalibError(f"{path}: missing column {absent} ({what})")
    return all(present)


UNITS = ("m", "mm")


@dataclass(frozen=True)
class Units:
    """How a file's numbers turn into SI: `position` (metres per unit), `joint` (radians per
    unit), and which header name stands for each canonical column (`x_mm`, `q1_deg`, ...)."""

    position: float
    joint: float
    names: dict[str, str]


def resolve_units(
    path: Path, header: list[str], joint_columns: Sequence[str], units: str | None = None
) -> Units:
    """The units of a file from its column names: positions `x_mm,y_mm,z_mm` or
    `x_m,y_m,z_m` (or bare `x,y,z` with `units`), joints `*_deg` or `*_rad`. Refused with one
    line: one file mixing units, two spellings of one column, `units` contradicting a header."""
    if units is not None and units not in UNITS:
        raise CalibError(f"--units must be one of {', '.join(UNITS)}, got {units!r}")
    names: dict[str, str] = {}
    pos_units: dict[str, str] = {}
    for axis in "xyz":
        found = [u for u in ("mm", "m") if f"{axis}_{u}" in header]
        if axis in header:
            found.append("")
        if len(found) > 1:
            cols = ", ".join(f"{axis}_{u}" if u else axis for u in found)
            raise CalibError(f"{path}: mixed units: columns {cols} for one coordinate")
        if found:
            pos_units[axis] = found[0]
            names[f"{axis}_mm"] = f"{axis}_{found[0]}" if found[0] else axis
    kinds = set(pos_units.values())
    if len(kinds) > 1:
        cols = ", ".join(names[f"{a}_mm"] for a in pos_units)
        raise CalibError(f"{path}: mixed units: positions in columns {cols}")
    # no position column at all: the missing column is named later, not a units contradiction
    unit = kinds.pop() if kinds else (units or "mm")
    if unit == "":
        if units is None:
            raise CalibError(
                f"{path}: columns x,y,z carry no unit: give --units m or --units mm "
                "(or name them x_mm,y_mm,z_mm / x_m,y_m,z_m)"
            )
        unit = units
    elif units is not None and units != unit:
        raise CalibError(
            f"{path}: --units {units} but the columns are {names.get('x_mm', 'x_' + unit)}, "
            f"... (positions in {unit})"
        )
    joint_units: dict[str, str] = {}
    for c in joint_columns:
        stem = c.removesuffix("_deg")
        found = [u for u in ("deg", "rad") if f"{stem}_{u}" in header]
        if len(found) > 1:
            raise CalibError(f"{path}: mixed units: columns {stem}_deg and {stem}_rad")
        if found:
            joint_units[stem] = found[0]
            names[c] = f"{stem}_{found[0]}"
    if len(set(joint_units.values())) > 1:
        deg = next(j for j, u in joint_units.items() if u == "deg")
        rad = next(j for j, u in joint_units.items() if u == "rad")
        raise CalibError(f"{path}: mixed units: joint columns {deg}_deg and {rad}_rad")
    jrad = set(joint_units.values()) == {"rad"}
    return Units(1.0 if unit == "m" else 1e-3, 1.0 if jrad else math.pi / 180.0, names)


@dataclass(frozen=True)
class _Layout:
    """Where a dataset file's columns are: its canonical header, the joint columns, the
    units, whether it has quaternions, the other columns."""

    path: Path
    header: list[str]
    joints: tuple[str, ...]
    units: Units
    with_quat: bool
    extra_names: list[str]

    @property
    def col(self) -> dict[str, int]:
        return {h: i for i, h in enumerate(self.header)}


def _layout(path: Path, header: list[str], joints: tuple[str, ...], units: str | None) -> _Layout:
    """The header's checks (a dataset's: units, required columns, a partial quaternion)."""
    error = header_error(path, header)
    if error is not None:
        raise error
    u = resolve_units(path, header, joints, units)
    header = _canonical_header(header, u)
    missing = [c for c in joints + POSITION_COLUMNS if c not in header]
    if missing:
        raise CalibError(
            f"{path}: missing column {missing[0]}{near_miss(missing[0], header, joints)} "
            f"(required: {','.join(joints + POSITION_COLUMNS)}; with orientation "
            f"{','.join(QUAT_COLUMNS)})",
            path=str(path), column=missing[0],
        )  # fmt: skip
    with_quat = _all_or_none(path, header, QUAT_COLUMNS, "the quaternion needs qw,qx,qy,qz")
    extra_names = [h for h in header if h not in joints + POSE_COLUMNS]
    return _Layout(path, header, joints, u, with_quat, extra_names)


def _parse_rows(
    lay: _Layout, records: list[tuple[int, list[str]]], interned: dict[str, Interned]
) -> Dataset:
    """One chunk of a dataset's rows, checked (CalibError naming the file, row and column)."""
    path, JOINT_COLUMNS, u, col = lay.path, lay.joints, lay.units, lay.col
    header = lay.header
    n = len(records)
    turned: list[int] = []  # the rows with an orientation, and their unit quaternions
    quats: list[list[float]] = []
    extra: dict[str, list[str]] = {h: [] for h in lay.extra_names}
    rows = np.empty(n, dtype=int)
    # each row's numbers into lists, the arrays made once (numpy's item assignment per cell
    # and a small array per quaternion: 4 % of the parse, the messages `_cell` no longer makes
    # 23 %); the columns' indices and names in the messages taken once
    numbers = [(col[c], u.names.get(c, c)) for c in (*JOINT_COLUMNS, *POSITION_COLUMNS)]
    values: list[list[float]] = []
    for k, (line, row) in enumerate(records):
        if len(row) != len(header):
            raise CalibError(f"{path}: row {line}: {cell_count(row, header)}")
        rows[k] = line
        values.append([_cell(row[i], path, line, name) for i, name in numbers])
        if lay.with_quat:
            cells = [row[col[c]].strip() for c in QUAT_COLUMNS]
            if any(cells):
                if not all(cells):
                    raise CalibError(f"{path}: row {line}: the quaternion is partly empty")
                qq = [_cell(t, path, line, c) for t, c in zip(cells, QUAT_COLUMNS)]
                norm = math.sqrt(sum(v * v for v in qq))
                if abs(norm - 1.0) > 1e-3:
                    raise CalibError(
                        f"{path}: row {line}: quaternion qw,qx,qy,qz has norm {norm:.6g}, not 1"
                    )
                turned.append(k)
                quats.append([v / norm for v in qq])
        for h in lay.extra_names:
            extra[h].append(interned[h](row[col[h]]))
    table = np.array(values, dtype=float).reshape(n, len(numbers))
    q = np.ascontiguousarray(table[:, : len(JOINT_COLUMNS)])
    pos = np.ascontiguousarray(table[:, len(JOINT_COLUMNS) :])
    if u.joint != 1.0:
        np.radians(q, out=q)  # math.radians' product, element for element
    if u.position != 1.0:
        pos *= 1e-3
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    has_rot = np.zeros(n, dtype=bool)
    if turned:
        quat[turned] = quats
        has_rot[turned] = True
    return Dataset(q, pos, matrix_from_quat(quat), has_rot, extra, rows, str(path))


def read_dataset_chunks(
    path: str | Path,
    columns: Sequence[str] = JOINT_COLUMNS,
    units: str | None = None,
    chunk: int | None = None,
) -> Iterator[Dataset]:
    """read_dataset a chunk of rows at a time (`rows_per_chunk(chunk)` rows, the last chunk
    short), in memory that does not grow with the file. The refusals are read_dataset's, in
    its order: malformed CSV anywhere before the header's mistakes, those before any row's,
    the first bad row's before a `split` value's. A caller that writes or prints nothing
    before the last chunk is therefore refused exactly as on the whole file."""
    path = Path(path)
    joints = tuple(columns)
    header, records = stream_table(path)
    try:
        lay = _layout(path, header, joints, units)
    except CalibError as exc:
        raise_after(exc, records)
    size = rows_per_chunk(chunk)
    interned = {h: Interned() for h in lay.extra_names}
    split_values: list[str] = []
    split_lines: list[np.ndarray] = []
    seen = False
    while True:
        block = list(itertools.islice(records, size))
        if not block:
            break
        seen = True
        try:
            part = _parse_rows(lay, block, interned)
        except CalibError as exc:
            raise_after(exc, records)
        if "split" in part.extra:
            split_values += part.extra["split"]
            split_lines.append(part.rows if part.rows is not None else np.empty(0, int))
        yield part
    if not seen:
        raise CalibError(f"{path}: no data rows")
    if "split" in lay.extra_names:
        _check_split(path, split_values, np.concatenate(split_lines))


def concatenate(parts: list[Dataset]) -> Dataset:
    """The rows of datasets read from one file (read_dataset_chunks), as one Dataset. The
    list is emptied: each field's chunks are freed once joined, so that the memory needed is
    the whole dataset and one field's chunks, not the dataset twice."""
    first = parts[0]
    if len(parts) == 1:
        return first
    names = ("q", "positions", "rotations", "has_orientation", "rows")
    chunks = {k: [getattr(p, k) for p in parts] for k in names}
    extra = {k: [v for p in parts for v in p.extra[k]] for k in first.extra}
    parts.clear()
    joined = {}
    for k in names:
        pieces = chunks.pop(k)
        joined[k] = None if any(c is None for c in pieces) else np.concatenate(pieces)
        del pieces
    return Dataset(**joined, extra=extra, path=first.path)  # type: ignore[arg-type]


def read_dataset(
    path: str | Path,
    columns: Sequence[str] = JOINT_COLUMNS,
    units: str | None = None,
    chunk: int | None = None,
) -> Dataset:
    """Read and check a dataset CSV whose joint columns are `columns` (the robot's
    `joint_columns`, `*_deg`; the file may carry them as `*_rad`), positions `x_mm..` or
    `x_m..` (`resolve_units`; `units` for bare `x,y,z`). Raises CalibError naming the file,
    row and column. Read by chunks (read_dataset_chunks): what stays is the arrays, about 160
    bytes a row, and the other columns' strings."""
    return concatenate(list(read_dataset_chunks(path, columns, units, chunk)))


def _canonical_header(header: list[str], u: Units) -> list[str]:
    """The header with each column's own spelling (`x_m`, `q1_rad`) replaced by the canonical
    name the reader looks up (`x_mm`, `q1_deg`); the units say how to scale."""
    back = {v: k for k, v in u.names.items()}
    return [back.get(h, h) for h in header]


def _fmt(value: float) -> str:
    return repr(float(value))  # shortest string that reads back to the same double


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a file whole or not at all: a temporary file beside it, then a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise _named(exc, path) from None
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise _named(exc, path) from None
        raise


def _named(exc: OSError, path: Path) -> OSError:
    """`exc` naming `path` where it names no file (a full disk's write to a descriptor)."""
    if exc.filename is not None:
        return exc
    return type(exc)(exc.errno, exc.strerror or str(exc), str(path))


def dataset_csv(
    q: np.ndarray,
    poses: np.ndarray | None,
    extra: dict[str, Sequence[object]] | None = None,
    orientation: bool = True,
    columns: Sequence[str] = JOINT_COLUMNS,
) -> str:
    """The CSV text of a dataset: q (N, n) [rad] under the joint `columns`, poses (N, 4, 4)
    [m] or None (joints only)."""

    JOINT_COLUMNS = tuple(columns)
    if q.shape[1] != len(JOINT_COLUMNS):
        raise CalibError(f"{q.shape[1]} joint values per row for columns {JOINT_COLUMNS}")
    extra = extra or {}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    pose_cols: tuple[str, ...] = ()
    if poses is not None:
        pose_cols = POSE_COLUMNS if orientation else POSITION_COLUMNS
    w.writerow(list(extra) + list(JOINT_COLUMNS) + list(pose_cols))
    quats = quat_from_matrix(poses[:, :3, :3]) if poses is not None else None
    for i in range(q.shape[0]):
        cells = [str(v[i]) for v in extra.values()]
        cells += [_fmt(math.degrees(v)) for v in q[i]]
        if poses is not None:
            assert quats is not None
            cells += [_fmt(1e3 * v) for v in poses[i, :3, 3]]
            if orientation:
                cells += [_fmt(v) for v in quats[i]]
        w.writerow(cells)
    return buf.getvalue()


def write_dataset(
    path: str | Path,
    q: np.ndarray,
    poses: np.ndarray | None,
    extra: dict[str, Sequence[object]] | None = None,
    orientation: bool = True,
    columns: Sequence[str] = JOINT_COLUMNS,
) -> None:
    """Write a dataset CSV atomically; numbers are written so that they read back exactly."""
    atomic_write_text(path, dataset_csv(q, poses, extra, orientation, columns))


def read_joints(path: str | Path, columns: Sequence[str] = JOINT_COLUMNS) -> np.ndarray:
    """The joint `columns` (`*_deg`) of a CSV, as (N, n) [rad] (blank rows skipped)."""
    return read_joint_table(path, columns)[0]


def read_joint_table(
    path: str | Path, columns: Sequence[str] = JOINT_COLUMNS
) -> tuple[np.ndarray, np.ndarray]:
    """read_joints, and each row's 1-based line in the file (header = line 1)."""
    joint_columns = tuple(columns)
    path = Path(path)
    header, records = read_table(path)
    missing = [c for c in joint_columns if c not in header]
    if missing:
        raise CalibError(
            f"{path}: missing column {missing[0]}{near_miss(missing[0], header, joint_columns)}",
            path=str(path),
            column=missing[0],
        )
    if not records:
        raise CalibError(f"{path}: no data rows", path=str(path))
    col = {h: i for i, h in enumerate(header)}
    out = []
    for line, row in records:
        if len(row) != len(header):
            raise CalibError(f"{path}: row {line}: {cell_count(row, header)}")
        out.append([math.radians(_number(row[col[c]], f"{path}: row {line}, column {c}"))
                    for c in joint_columns])  # fmt: skip
    return np.array(out), np.array([line for line, _ in records], dtype=int)


@dataclass(frozen=True)
class Targets:
    """Target probe poses read leniently: every row that parses, and the others named.

    poses: (N, 4, 4) [m] in the measurement frame (rotation I where there is none);
    has_orientation: (N,); q: (N, 6) [rad] the nominal program's joints, or None when the file
    has no joint columns; rows: (N,) 1-based lines; extra: other columns as strings;
    bad: (line, message) for every row that did not parse; path.
    """

    poses: np.ndarray
    has_orientation: np.ndarray
    q: np.ndarray | None
    rows: np.ndarray
    extra: dict[str, list[str]]
    bad: tuple[tuple[int, str], ...]
    path: str

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    def row_label(self, i: int) -> str:
        label = f"row {int(self.rows[i])}"
        if "pose_id" in self.extra:
            label += f" (pose_id {self.extra['pose_id'][i]})"
        return label


def read_targets(path: str | Path, columns: Sequence[str] = JOINT_COLUMNS) -> Targets:
    """Read a targets CSV: the dataset's pose columns (`x_mm,y_mm,z_mm` or `x_m,y_m,z_m`,
    optionally `qw,qx,qy,qz`, cells may be empty for a position-only row) and optionally the
    joint columns (the nominal program; `*_deg` or `*_rad`, as `resolve_units` reads a
    dataset's). A malformed row is named in `bad` and skipped; a file without the position
    columns, or mixing units, raises CalibError."""
    JOINT_COLUMNS = tuple(columns)
    path = Path(path)
    header, records = _read_rows(path)
    # bare x,y,z carry no unit and compensate has no --units: they are not position columns
    u = resolve_units(path, [h for h in header if h not in ("x", "y", "z")], JOINT_COLUMNS)
    header = _canonical_header(header, u)
    missing = [c for c in POSITION_COLUMNS if c not in header]
    if missing:
        raise CalibError(
            f"{path}: missing column {missing[0]} (targets need {','.join(POSITION_COLUMNS)} "
            f"or x_m,y_m,z_m, optionally {','.join(QUAT_COLUMNS)} and the joint columns)"
        )
    with_quat = _all_or_none(path, header, QUAT_COLUMNS, "the quaternion needs qw,qx,qy,qz")
    with_joints = _all_or_none(path, header, JOINT_COLUMNS, "joints need every *_deg column")
    if not records:
        raise CalibError(f"{path}: no data rows")
    col = {h: i for i, h in enumerate(header)}
    extra_names = [h for h in header if h not in JOINT_COLUMNS + POSE_COLUMNS]
    poses, has_rot, qs, rows = [], [], [], []
    extra: dict[str, list[str]] = {h: [] for h in extra_names}
    bad: list[tuple[int, str]] = []
    for line, row in records:
        where = f"{path}: row {line}"
        try:
            if len(row) != len(header):
                raise CalibError(f"{where}: {cell_count(row, header)}")
            p = [u.position * _number(row[col[c]], f"{where}, column {u.names.get(c, c)}")
                 for c in POSITION_COLUMNS]  # fmt: skip
            quat, rot = [1.0, 0.0, 0.0, 0.0], False
            if with_quat:
                cells = [row[col[c]].strip() for c in QUAT_COLUMNS]
                if any(cells):
                    if not all(cells):
                        raise CalibError(f"{where}: the quaternion is partly empty")
                    quat = [_number(t, f"{where}, column {c}") for t, c in zip(cells, QUAT_COLUMNS)]
                    norm = math.sqrt(sum(v * v for v in quat))
                    if abs(norm - 1.0) > 1e-3:
                        raise CalibError(
                            f"{where}: quaternion qw,qx,qy,qz has norm {norm:.6g}, not 1"
                        )
                    quat = [v / norm for v in quat]
                    rot = True
            q = None
            if with_joints:
                values = [_number(row[col[c]], f"{where}, column {u.names.get(c, c)}")
                          for c in JOINT_COLUMNS]  # fmt: skip
                q = [math.radians(v) if u.joint != 1.0 else v for v in values]
        except CalibError as exc:
            bad.append((line, str(exc)))
            continue
        poses.append(transform_from_rt(matrix_from_quat(np.array(quat)), np.array(p)))
        has_rot.append(rot)
        qs.append(q)
        rows.append(line)
        for h in extra_names:
            extra[h].append(row[col[h]])
    return Targets(
        poses=np.array(poses).reshape(-1, 4, 4),
        has_orientation=np.array(has_rot, dtype=bool),
        q=np.array(qs, dtype=float).reshape(-1, len(JOINT_COLUMNS)) if with_joints else None,
        rows=np.array(rows, dtype=int),
        extra=extra,
        bad=tuple(bad),
        path=str(path),
    )


def near_miss(column: str, header: Sequence[str], known: Sequence[str] = ()) -> str:
    """The hint `, the file has 'q3deg': misspelt?` when a header cell other than the `known`
    columns (those the reader expects) is close to the missing `column` (difflib's ratio 0.75
    or more; case and spaces ignored), else the empty string."""
    import difflib

    skip = set(known) | set(POSE_COLUMNS)
    folded = {h.strip().lower(): h for h in header if h and h not in skip}
    close = difflib.get_close_matches(column.lower(), list(folded), n=1, cutoff=0.75)
    return f", the file has {folded[close[0]]!r}: misspelt?" if close else ""


def cell_count(row: Sequence[str], header: Sequence[str]) -> str:
    """The text `N cells, the header has M`, with a hint where the row's extra cells are empty
    ones at its end (a trailing comma) or look like decimal commas (`1,5` for 1.5: one number
    in two cells of digits, no decimal point in the row)."""
    text = f"{len(row)} cells, the header has {len(header)}"
    extra = len(row) - len(header)
    if extra <= 0:
        return text
    if not any(c.strip() for c in row[len(header) :]):
        return text + " (a trailing comma?)"
    whole = sum(c.strip().lstrip("+-").isdigit() for c in row)
    if whole >= 2 * extra and not any("." in c for c in row):
        text += " (decimal commas? numbers are written 1.5, not 1,5)"
    return text

"""A CSV table read a row at a time, and the chunks of rows a big file is taken in.

`stream_table` checks the file's encoding a block at a time (a NUL byte, UTF-16, bytes that
are not UTF-8, each named by row) and then yields its rows; a caller that checks the header
or the rows raises its refusal through `raise_after`, which reads the rest of the file first,
so that malformed CSV anywhere is named before them, as when the whole table was read before
anything was checked. `rows_per_chunk` and `spans` say how many rows a reader or an evaluation
takes at a time (H4_ROWS_PER_CHUNK for tests); `row_ids` and `first_seen_ids` group equal
rows of a big array by sorting, not by a dict of a million keys.
"""

from __future__ import annotations

import codecs
import csv
import os
from collections.abc import Iterator
from pathlib import Path
from typing import NoReturn

import numpy as np

from calib.errors import CalibError, InputFormatError

_SEPARATORS = {";": "semicolons", "\t": "tabs", "|": "vertical bars"}


BLOCK_BYTES = 1 << 20  # bytes of a file looked at a time for its encoding
ROWS_PER_CHUNK = 10_000  # rows of a dataset parsed at a time (~11 MB of cells as strings)
CHUNK_ENV = "H4_ROWS_PER_CHUNK"  # overrides ROWS_PER_CHUNK (tests: a 50-row file in chunks)


def rows_per_chunk(size: int | None = None) -> int:
    """Rows a reader or an evaluation takes at a time: `size`, else the environment's
    H4_ROWS_PER_CHUNK, else ROWS_PER_CHUNK. CalibError for anything but a positive count."""
    text = os.environ.get(CHUNK_ENV) if size is None else str(size)
    if text is None:
        return ROWS_PER_CHUNK
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise CalibError(f"{CHUNK_ENV} must be a positive number of rows, got {text!r}")
    return value


def spans(n: int, size: int | None = None) -> Iterator[slice]:
    """Slices of rows_per_chunk(size) rows covering range(n), in order (the last one short)."""
    step = rows_per_chunk(size)
    for start in range(0, n, step):
        yield slice(start, min(start + step, n))


def _line_breaks(data: bytes, end: int, after_cr: bool) -> int:
    """The line breaks in data[:end] as the csv reader counts them (CR LF, a lone CR, a lone
    LF: one each; Excel for Mac writes CR); after_cr: the bytes before `data` ended with a CR
    (a LF first is its pair, counted there)."""
    part = data[:end]
    n = part.count(b"\n") + part.count(b"\r") - part.count(b"\r\n")
    return n - 1 if after_cr and part.startswith(b"\n") else n


def _check_encoding(path: Path) -> None:
    """Refuse a file that is not UTF-8 text (a UTF-8 byte-order mark is accepted), naming the
    encoding it looks like and the row; read a block at a time. A NUL byte anywhere is named
    before an invalid UTF-8 byte anywhere, as the whole file's check did."""
    decoder = codecs.getincrementaldecoder("utf-8")()
    newlines = 0  # line breaks before `block`
    after_cr = False  # the previous block ended with a CR
    bad: tuple[int, int] | None = None  # (line, byte) of the first invalid UTF-8
    with open(path, "rb") as fh:
        block = fh.read(BLOCK_BYTES)
        if block.startswith((b"\xff\xfe", b"\xfe\xff")):
            raise InputFormatError(
                f"{path}: the file is UTF-16 text, not UTF-8: save it as UTF-8",
                path=str(path), detail="encoding",
            )  # fmt: skip
        while True:
            nul = block.find(b"\x00")
            if nul >= 0:
                line = newlines + _line_breaks(block, nul, after_cr) + 1
                raise InputFormatError(
                    f"{path}: row {line}: a NUL byte: not a text file (or UTF-16/32 without its "
                    "mark)",
                    path=str(path), detail="encoding", row=line,
                )  # fmt: skip
            if bad is None:
                pending = decoder.getstate()[0]
                try:
                    decoder.decode(block, final=not block)
                except UnicodeDecodeError as exc:
                    data = pending + block  # what the decoder was given
                    at = newlines + _line_breaks(data, exc.start, after_cr and not pending) + 1
                    bad = (at, data[exc.start])
            if not block:
                break
            newlines += _line_breaks(block, len(block), after_cr)
            after_cr = block.endswith(b"\r")
            block = fh.read(BLOCK_BYTES)
    if bad is not None:
        line, byte = bad
        raise InputFormatError(
            f"{path}: row {line}: not UTF-8 text (byte 0x{byte:02x}; Latin-1 or "
            "Windows-1252?): save the file as UTF-8",
            path=str(path), detail="encoding", row=line,
        )  # fmt: skip


def header_error(path: Path, header: list[str]) -> InputFormatError | None:
    """What is wrong with a header as a table's: the columns separated by something else than
    commas, a duplicated column name (None: nothing)."""
    if len(header) == 1:
        for sep, name in _SEPARATORS.items():
            if sep in header[0]:
                return InputFormatError(
                    f"{path}: the columns are separated by {name} ({sep!r}), not commas: "
                    "save the file as comma-separated values",
                    path=str(path), detail="separator",
                )  # fmt: skip
    seen: dict[str, int] = {}
    for j, h in enumerate(header):
        if h in seen:
            return InputFormatError(
                f"{path}: column {h} appears twice in the header (columns {seen[h] + 1} and "
                f"{j + 1}): which one holds the data is ambiguous",
                path=str(path), detail="duplicate column", column=h,
            )  # fmt: skip
        seen[h] = j
    return None


Records = Iterator[tuple[int, list[str]]]


def stream_table(path: str | Path) -> tuple[list[str], Records]:
    """read_table a row at a time: the header (names stripped, not yet checked: see
    `_header_error`) and an iterator of the non-empty rows with their lines, which raises
    InputFormatError at malformed CSV. The file's encoding is checked first, whole."""
    path = Path(path)
    if not path.is_file():
        raise CalibError(f"{path}: no such file", path=str(path))
    _check_encoding(path)
    fh = open(path, encoding="utf-8-sig", newline="")
    reader = csv.reader(fh)

    def malformed(exc: csv.Error) -> InputFormatError:
        return InputFormatError(
            f"{path}: row {reader.line_num}: malformed CSV: {exc}",
            path=str(path), detail="csv", row=reader.line_num,
        )  # fmt: skip

    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        fh.close()
        raise CalibError(f"{path}: empty file (expected a header row)", path=str(path)) from None
    except csv.Error as exc:
        fh.close()
        raise malformed(exc) from None

    def records() -> Records:
        with fh:
            try:
                for row in reader:
                    if any(c.strip() for c in row):
                        yield reader.line_num, row
            except csv.Error as exc:
                raise malformed(exc) from None

    return header, records()


def raise_after(exc: CalibError, records: Records) -> NoReturn:
    """Raise `exc` once the rest of the table has been read: malformed CSV anywhere in the
    file is named first, as when the whole table was read before anything was checked."""
    for _ in records:
        pass
    raise exc


def read_table(path: str | Path) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """The header (names stripped) and the non-empty rows of a UTF-8 CSV, each row with its
    1-based line number (header = line 1). Refused with InputFormatError: another encoding, a
    file separated by semicolons, tabs or bars, a duplicated column name, malformed CSV."""
    path = Path(path)
    header, stream = stream_table(path)
    records = list(stream)
    error = header_error(path, header)
    if error is not None:
        raise error
    return header, records


class Interned:
    """Shares the string objects of a column's repeated values (a split or target column's
    few values a million times), up to LIMIT distinct values (a pose_id column: no sharing)."""

    LIMIT = 1024

    def __init__(self) -> None:
        self.seen: dict[str, str] = {}

    def __call__(self, value: str) -> str:
        got = self.seen.get(value)
        if got is not None:
            return got
        if len(self.seen) < self.LIMIT:
            self.seen[value] = value
        return value


def row_ids(values: np.ndarray) -> np.ndarray:
    """(N,) int: the same number for rows of `values` (N, ...) that are the same bytes, by
    sorting (not a dict of a million keys); in no particular order (see first_seen_ids)."""
    v = np.ascontiguousarray(values)
    if v.ndim > 1:
        v = v.reshape(len(v), -1).view(np.dtype((np.void, v.dtype.itemsize * v[0].size))).ravel()
    return np.unique(v, return_inverse=True)[1].reshape(-1)


def first_seen_ids(ids: np.ndarray) -> np.ndarray:
    """(N,) int: rows of ids (N, k) numbered 0, 1, ... in the order each first appears."""
    _, first, inverse = np.unique(ids, axis=0, return_index=True, return_inverse=True)
    rank = np.empty(len(first), int)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inverse.reshape(-1)]

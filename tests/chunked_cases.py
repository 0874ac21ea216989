"""The cases of tests/test_chunked_evaluate.py: `h4 evaluate` and `h4 check` commands on the
50-row files of tests/data/chunked/, and bad variants of them, whose output (stdout, stderr,
exit status) the code before chunking printed; `golden.json` holds it.

    python -m tests.chunked_cases   # rewrite golden.json from the code checked out

(only ever from a checkout whose evaluate and check are the ones to compare against: the
golden file was written by main at b1d2224, before the chunked reader).

The files: PARAMS.json, a parallelogram calibration of a 200-configuration simulation;
rows50.csv, its own predictions (with noise) at 50 random configurations, some outside the
joint ranges it covered (the coverage warning), split 3:1; moved50.csv, the same rows in a
tracker set up again (base moved by 3 cm and 2 deg), for --register.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
from pathlib import Path

HERE = Path(__file__).parent / "data" / "chunked"
GOLDEN = HERE / "golden.json"

EVALUATE = {
    "plain": ["evaluate", "PARAMS.json", "rows50.csv"],
    "json": ["evaluate", "PARAMS.json", "rows50.csv", "--json"],
    "split": ["evaluate", "PARAMS.json", "rows50.csv", "--split", "validation", "--json"],
    "moved": ["evaluate", "PARAMS.json", "moved50.csv"],
    "register": ["evaluate", "PARAMS.json", "moved50.csv", "--register", "base,tool"],
    "register json": ["evaluate", "PARAMS.json", "moved50.csv", "--register", "base,tool",
                      "--json"],
    "register in sample": ["evaluate", "PARAMS.json", "moved50.csv", "--register", "base",
                           "--split", "calibration", "--json"],
}  # fmt: skip
CHECK = {
    "check": ["check", "rows50.csv"],
    "check json": ["check", "rows50.csv", "--json"],
    "check model": ["check", "rows50.csv", "--model", "parallelogram", "--json"],
    "check moved": ["check", "moved50.csv"],
}


def _cells(text: str, edits: dict[tuple[int, str], str]) -> str:
    """rows50.csv's text with cells replaced: (line, column) -> new text (line 1 = header)."""
    lines = text.split("\n")
    header = lines[0].split(",")
    for (line, column), value in edits.items():
        cells = lines[line - 1].split(",")
        cells[header.index(column)] = value
        lines[line - 1] = ",".join(cells)
    return "\n".join(lines)


# bad variants of rows50.csv, the mistakes late in the file (in the last chunks of a test's
# small chunks) and earlier mistakes of a kind reported later (the order of the checks)
VARIANTS: dict[str, dict[tuple[int, str], str]] = {
    "bad number late": {(47, "x_mm"): "12.5.3"},
    "split early, number late": {(5, "split"): "valid", (46, "y_mm"): "abc"},
    "split values": {(30, "split"): "valid", (45, "split"): "test", (48, "split"): "valid"},
    "quaternion norm": {(44, "qw"): "0.9"},
    "quaternion partly empty": {(49, "qx"): ""},
    "joint limit late": {(45, "q5_deg"): "200"},
    "loop late": {(45, "q2_deg"): "400"},
    "limit early, loop late": {(9, "q2_deg"): "400", (48, "q2p_deg"): "0", (48, "q2_deg"): "0"},
    "not finite": {(50, "z_mm"): "inf"},
    "underscore": {(41, "q1_deg"): "1_000"},
}
# whole-line mistakes: (line, new text); None removes a cell
LINES: dict[str, tuple[int, str | None]] = {
    "too few cells": (43, None),
}
BYTES: dict[str, tuple[int, bytes]] = {
    "latin-1 late, number early": (46, b"caf\xe9"),
    "nul late": (49, b"\x00"),
}


def variant_bytes(name: str) -> bytes:
    """The bytes of bad variant `name` of rows50.csv."""
    text = (HERE / "rows50.csv").read_text()
    if name in VARIANTS:
        return _cells(text, VARIANTS[name]).encode()
    if name in LINES:
        line, _ = LINES[name]
        lines = text.split("\n")
        lines[line - 1] = lines[line - 1].rsplit(",", 1)[0]
        return "\n".join(lines).encode()
    line, junk = BYTES[name]
    if name.startswith("latin-1"):
        text = _cells(text, {(3, "x_mm"): "abc"})
    lines = text.encode().split(b"\n")
    lines[line - 1] = lines[line - 1].replace(b"calibration", junk).replace(b"validation", junk)
    return b"\n".join(lines)


def variant_names() -> list[str]:
    return [*VARIANTS, *LINES, *BYTES]


def run(argv: list[str]) -> dict[str, object]:
    """calib.cli.main(argv) in this process: its exit status, stdout and stderr, the folder of
    the robot descriptions (named in a finding) written {ROBOTS}, as in any checkout."""
    import calib
    from calib.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    robots = str(Path(calib.__file__).parent / "robots")
    return {
        "status": status,
        "stdout": out.getvalue().replace(robots, "{ROBOTS}"),
        "stderr": err.getvalue().replace(robots, "{ROBOTS}"),
    }


def bad_cases() -> dict[str, list[str]]:
    """A command per bad variant (evaluate, and check where it names rows differently)."""
    cases = {}
    for name in variant_names():
        cases[f"evaluate {name}"] = ["evaluate", "PARAMS.json", f"{name}.csv"]
        cases[f"check {name}"] = ["check", f"{name}.csv", "--json"]
    return cases


def write_golden() -> None:
    import os
    import tempfile

    golden: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for f in ("PARAMS.json", "rows50.csv", "moved50.csv"):
            (Path(tmp) / f).write_bytes((HERE / f).read_bytes())
        for name in variant_names():
            (Path(tmp) / f"{name}.csv").write_bytes(variant_bytes(name))
        os.chdir(tmp)
        for name, argv in {**EVALUATE, **CHECK, **bad_cases()}.items():
            golden[name] = run(argv)
    GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    write_golden()
    sys.exit(0)

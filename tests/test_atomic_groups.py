"""Issue 24 #11: a group of outputs (PARAMS.json, PARAMS.robot.toml, ...) is all-or-none even
when the command is killed between its renames or two commands write it at once, and the
next command finishes (or cleans) what a killed one left, saying so."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from calib.data.outputs import plan_outputs

REPO = Path(__file__).resolve().parents[1]

# A writer of the group {P.json, P.robot.toml} = TEXT, whose os.replace does, at its N-th call
# (1-based), ACTION: "kill" (SIGKILL itself before that rename) or "pause" (after it, until the
# second writer of MARK waits for the folder's lock or has ended: what it saw goes to
# MARK.seen). ACTION "second": that second writer (MARK.started before it writes, MARK.done
# after).
WRITER = """
import hashlib, os, signal, sys, time
from pathlib import Path
from calib.data import group_journal
from calib.data.outputs import write_group
folder, text, n, action = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]
mark = sys.argv[5] if len(sys.argv) > 5 else ""
lock = group_journal.LOCKS / (
    hashlib.sha256(str(folder.resolve()).encode()).hexdigest()[:24] + ".lock")
def second_writer():
    if Path(mark + ".done").exists():
        return "ended"
    if not Path(mark + ".started").exists():
        return ""
    ino = os.stat(lock).st_ino
    with open("/proc/locks") as f:  # a blocked flock: "N: -> FLOCK ADVISORY WRITE pid maj:min:ino"
        return "waiting" if any("->" in ln and f":{ino} " in ln for ln in f) else ""
real, calls = os.replace, []
def replace(src, dst):
    calls.append(dst)
    if len(calls) == n and action == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    real(src, dst)
    if len(calls) == n and action == "pause":
        deadline = time.monotonic() + 120
        while not (seen := second_writer()) and time.monotonic() < deadline:
            time.sleep(0.01)
        Path(mark + ".seen").write_text(seen or "nothing in 120 s")
os.replace = replace
if action == "second":
    Path(mark + ".started").write_text("")
write_group({folder / "P.json": text + " P", folder / "P.robot.toml": text + " R"})
if action == "second":
    Path(mark + ".done").write_text("")
"""


def _writer(
    folder: Path, text: str, n: int, action: str, mark: Path | None = None
) -> subprocess.Popen[str]:
    extra = [str(mark)] if mark else []
    return subprocess.Popen([sys.executable, "-c", WRITER, str(folder), text, str(n), action,
                             *extra], env=dict(os.environ, PYTHONPATH=str(REPO)), text=True,
                            stderr=subprocess.PIPE)  # fmt: skip


def _state(folder: Path) -> tuple[str, str, list[str]]:
    hidden = sorted(p.name for p in folder.iterdir() if p.name.startswith("."))
    return (folder / "P.json").read_text(), (folder / "P.robot.toml").read_text(), hidden


def _old(folder: Path) -> None:
    folder.mkdir()
    (folder / "P.json").write_text("old P")
    (folder / "P.robot.toml").write_text("old R")


def _next_run(folder: Path) -> None:
    plan_outputs({}, {"parameters": folder / "P.json", "robot": folder / "P.robot.toml"})


def test_killed_between_renames_is_finished_by_the_next_run(tmp_path, capsys):
    """SIGKILL after the first of two renames: the files are of two fits side by side (the
    new P.json, the old P.robot.toml), as the issue found. The next command planning outputs
    there completes the renames, says so, and leaves no hidden file. Catches a journal not
    written before the renames, a temporary file not complete on disk, no recovery."""
    folder = tmp_path / "out"
    _old(folder)
    proc = _writer(folder, "new", 2, "kill")
    proc.wait(timeout=120)
    assert proc.returncode == -9, proc.stderr.read() if proc.stderr else ""
    p, r, hidden = _state(folder)
    assert (p, r) == ("new P", "old R")
    assert any(h.startswith(".h4-group-") for h in hidden), hidden
    _next_run(folder)
    err = capsys.readouterr().err
    assert "completed a write that a killed run left half done" in err, err
    assert _state(folder) == ("new P", "new R", [])


def test_killed_before_its_renames_is_cleaned_by_the_next_run(tmp_path, capsys):
    """SIGKILL at the first rename: the old files stand, with the hidden .tmp and .bak files
    the issue found never cleaned. The next run removes them and says so."""
    folder = tmp_path / "out"
    _old(folder)
    proc = _writer(folder, "new", 1, "kill")
    proc.wait(timeout=120)
    p, r, hidden = _state(folder)
    assert (p, r) == ("old P", "old R") and hidden, hidden
    _next_run(folder)
    err = capsys.readouterr().err
    assert "completed a write" in err or "removed" in err, err
    p, r, hidden = _state(folder)
    assert hidden == [] and (p[:3], r[:3]) in (("old", "old"), ("new", "new")), (p, r)


@pytest.mark.skipif(not Path("/proc/locks").exists(), reason="reads Linux's lock table")
def test_two_writers_at_once_leave_one_whole_group(tmp_path):
    """Writer A pauses after its first rename; writer B writes the same group meanwhile.
    Without a lock B's files land between A's renames and the folder ends with A's
    P.robot.toml beside B's P.json; with it, B waits and the group is B's whole. Catches
    the missing lock. A's pause lasts until B waits for the lock (the kernel's lock table
    says so) or has ended, not a fixed time: B's start-up (a Python process importing calib)
    took longer than A's old 1.5 s pause on a loaded machine, and the test then passed
    without the two writes ever overlapping."""
    folder = tmp_path / "out"
    _old(folder)
    mark = tmp_path / "b"
    a = _writer(folder, "A", 1, "pause", mark)
    deadline = time.monotonic() + 120
    while (folder / "P.json").read_text() != "A P" and time.monotonic() < deadline:
        assert a.poll() is None, a.stderr.read() if a.stderr else ""
        time.sleep(0.01)
    b = _writer(folder, "B", 0, "second", mark)
    assert b.wait(timeout=300) == 0, b.stderr.read() if b.stderr else ""
    assert a.wait(timeout=300) == 0, a.stderr.read() if a.stderr else ""
    assert Path(f"{mark}.seen").read_text() == "waiting"  # B came while A was between renames
    p, r, hidden = _state(folder)
    assert (p, r) == ("B P", "B R") and hidden == [], (p, r, hidden)

"""What makes a group of outputs all-or-none across a crash (issue 24 #11), for
calib.data.outputs.write_group:

- every file is on disk (fsync) before the first rename, and the folders after the last;
- a lock per output folder (a file under the system's temporary folder, not in the user's
  folder), so two commands writing the same outputs at once write one after the other, and
  each group stays whole;
- a journal (`.h4-group-*.json` beside the outputs) lists the group's renames before the
  first one and is removed after the last: a command killed between them leaves it, and the
  next command to write (or plan) outputs in that folder finishes the renames (every
  temporary file was complete), so all the files are of that one run again, and says so.
  Temporary and backup files of a command killed before its journal was written (its
  renames never began) are removed, and said too.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

JOURNAL_GLOB = ".h4-group-*.json"
LOCKS = Path(tempfile.gettempdir()) / "h4-locks"


def fsync_folder(folder: Path) -> None:
    """The folder's entries (renames) on disk; a no-op where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def locked(folders: Iterable[Path]) -> Iterator[None]:
    """An exclusive lock on each folder (in a fixed order: no deadlock), released on leaving
    and by the system when the process dies. Without fcntl (Windows) no lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on Linux or macOS
        yield
        return
    LOCKS.mkdir(mode=0o777, exist_ok=True)
    handles = []
    try:
        for folder in sorted({str(Path(f).resolve()) for f in folders}):
            name = hashlib.sha256(folder.encode()).hexdigest()[:24] + ".lock"
            handle = open(LOCKS / name, "a")
            handles.append(handle)
            fcntl.flock(handle, fcntl.LOCK_EX)
        yield
    finally:
        for handle in handles:
            handle.close()


def write_journal(folder: Path, entries: list[dict[str, str | None]]) -> Path:
    """The journal of a group's renames ({"target", "tmp", "backup"} each), on disk."""
    fd, name = tempfile.mkstemp(dir=folder, prefix=".h4-group-", suffix=".json")
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        json.dump({"renames": entries}, fh)
        fh.flush()
        os.fsync(fh.fileno())
    fsync_folder(folder)
    return Path(name)


def recover(folders: Iterable[Path], names: Iterable[str]) -> list[str]:
    """Finish the groups of the journals in `folders` (call it holding their locks) and
    remove the temporary and backup files of the outputs `names` that no journal lists;
    returns what was done, one line each (said by `say`)."""
    notes = []
    folders = sorted({Path(f) for f in folders if Path(f).is_dir()})
    for folder in folders:
        for journal in sorted(folder.glob(JOURNAL_GLOB)):
            notes.append(_finish(journal))
    for folder in folders:
        stray = [
            p
            for name in set(names)
            for suffix in ("tmp", "bak")
            for p in folder.glob(f".{name}.*.{suffix}")
        ]
        for p in stray:
            p.unlink(missing_ok=True)
        if stray:
            shown = ", ".join(sorted(p.name for p in stray)[:3]) + (
                ", ..." if len(stray) > 3 else ""
            )
            notes.append(
                f"{folder}: removed {len(stray)} temporary file"
                f"{'s' if len(stray) != 1 else ''} of a write killed before its renames ({shown})"
            )
    return notes


def _finish(journal: Path) -> str:
    try:
        entries = json.loads(journal.read_text())["renames"]
    except (OSError, ValueError, KeyError, TypeError):
        journal.unlink(missing_ok=True)
        return f"{journal}: removed an unreadable journal of an interrupted write"
    finished = []
    for e in entries:
        tmp, target = Path(str(e["tmp"])), Path(str(e["target"]))
        if tmp.exists():
            os.replace(tmp, target)
            finished.append(target.name)
    for e in entries:
        if e.get("backup"):
            Path(str(e["backup"])).unlink(missing_ok=True)
    for folder in {Path(str(e["target"])).parent for e in entries}:
        fsync_folder(folder)
    journal.unlink(missing_ok=True)
    targets = ", ".join(str(e["target"]) for e in entries)
    how = f"renamed {len(finished)} left" if finished else "every rename had happened"
    return (
        f"{targets}: completed a write that a killed run left half done ({how}): the files "
        "are all of that run"
    )


def say(notes: list[str]) -> None:
    for note in notes:
        print(f"h4: note: {note}", file=sys.stderr)

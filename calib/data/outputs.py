"""What a command reads and writes: refuse any overlap before the work, write outputs as a group.

A command names every input and every output, side files included (`PARAMS.robot.toml`,
`DATA.truth.json`), with what each holds, in an `OutputPlan` before it does any work.
`plan_outputs` refuses an output that is one of the inputs (the same path, a symbolic link to it,
or a hard link), that is another output, or that is a folder. `OutputPlan.write` then writes
the group all or none: every file first to a temporary name beside its target, then each
renamed over its target (an existing output is replaced only by a complete new one). When a
step fails, the outputs already renamed are put back as they were (the file that was there
before, or nothing), and the temporary files and any folder this command created are removed:
the rollback removes only what this command created.

`finite_json` is JSON that is always valid: NaN and infinities become null.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calib.data import group_journal as journal
from calib.errors import OutputOverlapError

PathLike = str | os.PathLike[str]


def _same(a: Path, b: Path) -> bool:
    """Whether two paths name the same file: equal once resolved, or the same inode."""
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


@dataclass(frozen=True)
class OutputPlan:
    """The checked outputs of one command, by role (e.g. "parameters": PARAMS.json)."""

    outputs: dict[str, Path]

    def write(self, texts: Mapping[str, str]) -> None:
        """Write texts[role] to each output, all or none (see the module docstring)."""
        unknown = set(texts) - set(self.outputs)
        if unknown:
            raise KeyError(f"no output planned for {sorted(unknown)}")
        write_group({self.outputs[role]: text for role, text in texts.items()})

    def __getitem__(self, role: str) -> Path:
        return self.outputs[role]


def plan_outputs(
    inputs: Mapping[str, PathLike | None], outputs: Mapping[str, PathLike]
) -> OutputPlan:
    """Check that no output is an input, another output or a folder; raises
    OutputOverlapError naming both paths and what they hold. Roles are the words used in the
    message ("dataset", "robot description"); an input of None is skipped."""
    ins = {role: Path(p) for role, p in inputs.items() if p is not None}
    outs = {role: Path(p) for role, p in outputs.items()}
    seen: list[tuple[str, Path]] = []
    for role, out in outs.items():
        for in_role, inp in ins.items():
            if _same(out, inp):
                raise OutputOverlapError(
                    f"{out}: the {role} output would replace the {in_role} input {inp}; "
                    "nothing written (choose another output name)",
                    output=str(out), output_role=role, other=str(inp), other_role=in_role,
                )  # fmt: skip
        for other_role, other in seen:
            if _same(out, other):
                raise OutputOverlapError(
                    f"{out}: the {role} output and the {other_role} output are the same file; "
                    "nothing written (choose another output name)",
                    output=str(out), output_role=role, other=str(other), other_role=other_role,
                )  # fmt: skip
        if out.is_dir():
            raise OutputOverlapError(
                f"{out}: is a folder, not a file to write the {role} into; nothing written",
                output=str(out), output_role=role, other=str(out), other_role="folder",
            )  # fmt: skip
        seen.append((role, out))
    folders = {out.parent for out in outs.values()}
    with journal.locked(folders):  # a run killed mid-write: finished before this one works
        journal.say(journal.recover(folders, [out.name for out in outs.values()]))
    return OutputPlan(outs)


def _make_parents(path: Path, created: list[Path]) -> None:
    """mkdir -p of path's folder, recording each folder created (outermost first)."""
    missing = []
    parent = path.parent
    while not parent.exists():
        missing.append(parent)
        parent = parent.parent
    for folder in reversed(missing):
        folder.mkdir()
        created.append(folder)


def named(exc: OSError, path: Path) -> OSError:
    """`exc` with the file name it is about: an error of a write to a file descriptor (a
    full disk, say) names no file, and "h4: error: : No space left on device" helps no one."""
    if exc.filename is not None:
        return exc
    return type(exc)(exc.errno, exc.strerror or str(exc), str(path))


def _temporary(path: Path, text: str) -> Path:
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise named(exc, path) from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())  # on disk before any rename (issue 24 #11)
        os.chmod(tmp, 0o644)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise named(exc, path) from None
        raise
    return Path(tmp)


def _backup(path: Path) -> Path:
    """A second name for the file at `path` (a hard link, else a copy) to restore it from."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".bak")
    os.close(fd)
    backup = Path(name)
    backup.unlink()
    try:
        os.link(path, backup)
    except OSError:
        shutil.copy2(path, backup)
    return backup


def write_group(texts: Mapping[Path, str]) -> None:
    """Write every text to its path, all or none, across a crash too (calib.data.
    group_journal: fsync, a lock on the folders, a journal of the renames); see the module
    docstring."""
    folders = {path.parent for path in texts}
    with journal.locked(folders):
        journal.say(journal.recover(folders, [p.name for p in texts]))
        _write_group(texts)


def _write_group(texts: Mapping[Path, str]) -> None:
    created: list[Path] = []
    temps: dict[Path, Path] = {}
    backups: dict[Path, Path] = {}
    done: list[Path] = []
    log: Path | None = None
    try:
        for path in texts:
            _make_parents(path, created)
        for path, text in texts.items():
            temps[path] = _temporary(path, text)
        for path in texts:
            if path.exists():
                backups[path] = _backup(path)
        entries: list[dict[str, str | None]] = [
            {"target": str(p.resolve()), "tmp": str(t.resolve()),
             "backup": str(backups[p].resolve()) if p in backups else None}
            for p, t in temps.items()
        ]  # fmt: skip
        log = journal.write_journal(next(iter(texts)).parent, entries)
        for path, tmp in temps.items():
            os.replace(tmp, path)
            done.append(path)
        for folder in {path.parent for path in texts}:
            journal.fsync_folder(folder)
        log.unlink()
    except BaseException:
        for path in reversed(done):
            if path in backups:
                os.replace(backups.pop(path), path)
            else:
                path.unlink(missing_ok=True)
        for p in [*temps.values(), *backups.values(), *([log] if log else [])]:
            p.unlink(missing_ok=True)
        for folder in reversed(created):
            try:
                folder.rmdir()
            except OSError:
                pass
        raise
    for backup in backups.values():
        backup.unlink(missing_ok=True)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def finite_json(obj: Any, indent: int | None = None) -> str:
    """json.dumps that always gives valid JSON: NaN and +-inf are written as null."""
    return json.dumps(_finite(obj), indent=indent, allow_nan=False)

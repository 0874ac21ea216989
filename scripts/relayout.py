"""Rewrite the module paths of before calib's layout by stage (issue 27) to the new ones.

For a branch written before the move: after `git merge main`, take your side of a conflicted
file that main changed only by the layout (`git checkout --ours -- calib/fit/identify.py` when
merging main into your branch; `--theirs` when merging your branch into main), then
`python scripts/relayout.py FILE...` (no FILE: every tracked file) and `make format`. It
rewrites `calib.identify` -> `calib.fit.identify` in imports and text, `calib/identify.py` ->
`calib/fit/identify.py`, and `from calib import identify` -> `from calib.fit import identify`,
by the table of calib/_moved.py (docs/layout.md); running it twice changes nothing. Names
that moved between modules (docs/layout.md's second table) it leaves to you.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from calib._moved import MOVED  # noqa: E402

SUFFIXES = {".py", ".md", ".toml", ".cfg", ".txt", ".yml", ".yaml"}
# files that name the old paths on purpose (the table, the finder, its tests), left alone
NAMES_THE_OLD_PATHS = {
    "calib/_moved.py",
    "calib/__init__.py",
    "docs/layout.md",
    "tests/test_layout.py",
    "scripts/relayout.py",
}


def rewrite(text: str) -> str:
    new_of = {old.split(".", 1)[1]: new for old, new in MOVED.items()}
    names = "|".join(sorted(new_of, key=len, reverse=True))
    text = re.sub(rf"(?<![\w.])calib\.({names})\b", lambda m: new_of[m[1]], text)
    text = re.sub(
        rf"(?<![\w/])calib/({names})\.py\b",
        lambda m: new_of[m[1]].replace(".", "/") + ".py",
        text,
    )
    return re.sub(
        rf"^(\s*)from calib import ({names})\b",
        lambda m: f"{m[1]}from {new_of[m[2]].rsplit('.', 1)[0]} import {m[2]}",
        text,
        flags=re.M,
    )


def main(argv: list[str]) -> int:
    if argv:
        files = [Path(a) for a in argv]
    else:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
        files = [ROOT / f for f in out.stdout.split() if Path(f).suffix in SUFFIXES]
        files = [f for f in files if str(f.relative_to(ROOT)) not in NAMES_THE_OLD_PATHS]
    for path in files:
        text = path.read_text()
        new = rewrite(text)
        if new != text:
            path.write_text(new)
            print(f"relayout: rewrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

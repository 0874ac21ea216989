"""`make mutate` is not part of `make test`, but a refactor that moves the code a mutation
edits would silently make it STALE; this checks in about a second that every mutation of
scripts/mutate.py still applies to the code."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_mutation_still_applies():
    """Catches a refactor (a function moved to another module, a line rewritten) that leaves
    a mutation pointing at text that is no longer there, so make mutate would stop checking
    it."""
    run = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "mutate.py"), "--stale"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "STALE" not in run.stdout

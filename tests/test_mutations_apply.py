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


def test_baseline_keeps_each_mutations_options_to_its_own_tests():
    """The baseline runs one pytest per set of options: a mutation's `-k fold_equals` must not
    narrow another mutation's tests to that expression, and an option's value is never taken
    for a test file. Catches the union of every mutation's arguments in one run."""
    sys.path.insert(0, str(ROOT / "scripts"))
    import mutate

    assert mutate.split_options(("a.py", "-k", "x", "b.py::t")) == (
        ("a.py", "b.py::t"),
        ("-k", "x"),
    )
    m = [
        mutate.Mutation("a", "", (), ("t1.py", "-k", "x")),
        mutate.Mutation("b", "", (), ("t2.py",)),
        mutate.Mutation("c", "", (), ("t1.py", "t3.py", "-k", "x")),
    ]
    assert mutate.baseline_groups(m) == [("t1.py", "t3.py", "-k", "x"), ("t2.py",)]

"""The sweep's promises of trust round 3 (issue 24): it never writes into a folder that is
not its own, its grid points never collide, its cluster listens on loopback only, and a
--scheduler address is one it can use safely or a one-line refusal."""

from __future__ import annotations

import json
from pathlib import Path

from testbed.cli import main


def test_a_sweep_refuses_a_run_folder_and_leaves_it_untouched(tmp_path, capsys):
    """Issue 24 #1: `h4 run ... --out R; h4 sweep ... --out R` replaced R's summary.md and
    recording.rrd. Now: exit 2, one line naming R, every file of the run byte-identical and
    no sweep file added. Catches a sweep that writes over (or beside) another command's files."""
    import tests.sweep_experiments  # noqa: F401  (registers the probe experiment)

    out = tmp_path / "R"
    assert main(["run", "sweep-probe", "--seed", "0", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    code = main(["sweep", "table3", "--seeds", "0", "--workers", "1", "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "not a sweep folder" in err[0], err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_sweep_folder_of_its_own_is_accepted(tmp_path):
    """The folders a sweep may use: new, empty, holding only runs/ (interrupted before its
    sweep.json) or holding a sweep.json. Catches a check so strict a sweep cannot resume."""
    from testbed.sweep import check_own_folder

    check_own_folder(tmp_path / "new")
    (tmp_path / "empty").mkdir()
    check_own_folder(tmp_path / "empty")
    (tmp_path / "interrupted" / "runs").mkdir(parents=True)
    check_own_folder(tmp_path / "interrupted")
    done = tmp_path / "done"
    (done / "runs").mkdir(parents=True)
    (done / "sweep.json").write_text(json.dumps({"tasks": []}))
    (done / "summary.md").write_text("")
    check_own_folder(done)
    assert Path(done / "sweep.json").exists()

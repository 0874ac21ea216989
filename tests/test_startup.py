"""Start-up (issue 29): building `h4`'s parser imports none of the heavy modules, which only
the command that uses them imports. Checked by what is in sys.modules, not by time (timings
are benchmarks/bench_startup.py's)."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("scipy.stats", "mujoco", "dask", "distributed", "gymnasium", "rerun")

# `h4 ARGS` as the installed script runs it (the plugins from the entry points), then the
# heavy modules it has loaded, printed after argparse's own exit
PROBE = (
    "import sys\n"
    "from calib.entry import main\n"
    "try:\n"
    "    main()\n"
    "except SystemExit:\n"
    "    pass\n"
    "heavy = {heavy}\n"
    "print('LOADED:' + ','.join(sorted(k for k in sys.modules if k.split('.')[0] in heavy\n"
    "                                  or any(k.startswith(h + '.') or k == h for h in heavy))))\n"
)


def _loaded(*args: str) -> tuple[list[str], str]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(heavy=HEAVY), *args],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    line = next(x for x in out.stdout.splitlines() if x.startswith("LOADED:"))
    return [m for m in line.removeprefix("LOADED:").split(",") if m], out.stdout


@pytest.mark.parametrize("args", [("--help",), ("sweep", "--help"), ("simulate", "--help")])
def test_building_the_parser_loads_no_heavy_module(args):
    """`h4 --help`, `h4 sweep --help` and `h4 simulate --help` (the testbed's plugin included)
    load neither scipy.stats, MuJoCo, Dask, gymnasium nor rerun, and `h4 --help` no numpy
    either. Catches a command module importing the library at its top again, the plugin
    importing testbed.sweep (scipy.stats, Dask) or testbed.simulate (MuJoCo) to build its
    parser, and `import testbed` importing gymnasium. The help is really printed (a parser
    that failed to build would load nothing as well)."""
    loaded, stdout = _loaded(*args)
    assert "usage: h4" in stdout
    assert loaded == [], f"h4 {' '.join(args)} loaded {loaded}"
    if args == ("--help",):
        assert "simulate" in stdout and "sweep" in stdout  # the plugin's commands are listed
        code = PROBE.format(heavy=("numpy",))
        out = subprocess.run([sys.executable, "-c", code, "--help"], capture_output=True, text=True)
        assert out.stdout.rstrip().endswith("LOADED:"), out.stdout[-300:]


def test_the_sweep_parser_describes_the_sweep_as_its_module_does():
    """`h4 sweep -h`'s description (testbed.sweep_spec.DESCRIPTION, light to import) is the first
    paragraph of testbed.sweep's docstring, as it was when the parser read that docstring.
    Catches the two drifting apart."""
    from testbed import sweep, sweep_spec

    assert (sweep.__doc__ or "").split("\n\n")[0] == sweep_spec.DESCRIPTION


@pytest.mark.parametrize("first", ["testbed", "gymnasium"])
def test_the_environment_is_registered_whichever_is_imported_first(first):
    """`import testbed` registers H4Calibration-v0 whether gymnasium is imported before or
    after it, without importing gymnasium itself. Catches the deferred registration never
    firing (gymnasium.make would say the environment does not exist) or firing twice."""
    second = "gymnasium" if first == "testbed" else "testbed"
    code = (
        f"import sys, {first}\n"
        "assert ('gymnasium' in sys.modules) == (" + repr(first == "gymnasium") + ")\n"
        f"import {second}, gymnasium\n"
        "spec = gymnasium.spec('H4Calibration-v0')\n"
        "print(spec.entry_point, spec.max_episode_steps, 'mujoco' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["testbed.env:H4CalibrationEnv", "30", "False"]

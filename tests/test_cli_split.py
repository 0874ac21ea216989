"""One `h4`, two halves: calib.cli's calibration commands need nothing of the testbed, and the
testbed adds simulate, run, sweep, view and `export --format mjcf` as the plugin pyproject.toml
names."""

from __future__ import annotations

import argparse
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from calib import cli
from calib.data.dataset import write_dataset
from tests.conftest import noisy_campaign

ROOT = Path(__file__).resolve().parent.parent

# `h4` as installed (calib.cli.main, plugins from the entry points) in a Python where the
# testbed and MuJoCo cannot be imported at all
WITHOUT = (
    "import sys\n"
    "for name in {blocked}:\n"
    "    sys.modules[name] = None  # `import name` raises ImportError\n"
    "from calib.cli import main\n"
    "status = main(sys.argv[1:])\n"
    "assert not any(sys.modules.get(n) for n in {blocked}), 'imported anyway'\n"
    "sys.exit(status)\n"
)


def h4_without_testbed(*args: object, blocked: tuple[str, ...] = ("testbed", "mujoco")):
    return subprocess.run(
        [sys.executable, "-c", WITHOUT.format(blocked=blocked), *map(str, args)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip


def h4_with_testbed(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "testbed.cli", *map(str, args)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, robot) -> Path:
    """40 calibration and 20 validation rows of a known parallelogram truth with tracker noise."""
    q, _, noisy = noisy_campaign(robot, "parallelogram", n=60)
    path = tmp_path_factory.mktemp("split") / "DATA.csv"
    split = ["calibration"] * 40 + ["validation"] * 20
    write_dataset(path, q, noisy, {"pose_id": [f"p{i:02d}" for i in range(60)], "split": split})
    return path


@pytest.fixture(scope="module")
def params(dataset) -> Path:
    """A calibration of the dataset, in-process."""
    out = dataset.with_name("PARAMS.json")
    assert cli.main(["calibrate", str(dataset), "--model", "parallelogram", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_calibration_commands_run_without_testbed_or_mujoco(dataset, tmp_path):
    """check, calibrate and evaluate run where `import testbed` and `import mujoco` fail, and
    print what the full `h4` prints. Catches calib/cli/ importing the testbed (at the top,
    or lazily on the way to a calibration command), a parser that needs testbed.simulate to
    be built, and the split changing a command's output."""
    params = tmp_path / "PARAMS.json"
    check = h4_without_testbed("check", dataset, "--model", "parallelogram")
    assert check.returncode == 0, check.stderr
    cal = h4_without_testbed("calibrate", dataset, "--model", "parallelogram", "--out", params)
    assert cal.returncode == 0, cal.stderr
    assert cal.stdout.startswith("parallelogram: ") and "converged in" in cal.stdout, cal.stdout
    evaluate = h4_without_testbed("evaluate", params, dataset, "--split", "validation")
    assert evaluate.returncode == 0, evaluate.stderr
    assert "position error [mm]" in evaluate.stdout, evaluate.stdout
    for args, alone in (
        (("check", dataset, "--model", "parallelogram"), check),
        (("evaluate", params, dataset, "--split", "validation"), evaluate),
    ):
        full = h4_with_testbed(*args)
        assert (full.returncode, full.stdout, full.stderr) == (0, alone.stdout, alone.stderr)


@pytest.mark.slow
def test_without_testbed_mjcf_export_is_refused_and_urdf_written(params, tmp_path):
    """Without the testbed, `export --format mjcf` is one line and exit 2 with nothing written,
    `--format urdf` works, and `simulate` is not a command. Catches a missing MJCF writer
    surfacing as a traceback (KeyError, ImportError) or a half-written export."""
    out = h4_without_testbed("export", params, "--format", "mjcf", "--out", tmp_path / "twin.xml")
    assert out.returncode == 2
    assert out.stderr.splitlines() == [
        "h4: error: --format mjcf needs the MuJoCo testbed, which cannot be imported here"
    ]
    assert not (tmp_path / "twin.xml").exists() and not (tmp_path / "scene.xml").exists()
    urdf = h4_without_testbed("export", params, "--format", "urdf", "--out", tmp_path / "r.urdf")
    assert urdf.returncode == 0, urdf.stderr
    assert (tmp_path / "r.urdf").read_text().lstrip().startswith("<?xml")
    sim = h4_without_testbed("simulate", "--out", tmp_path / "SIM.csv")
    assert sim.returncode == 2 and "invalid choice: 'simulate'" in sim.stderr


@pytest.mark.slow
def test_testbed_without_mujoco_refuses_the_mjcf_export_in_one_line(params, tmp_path):
    """The testbed imports without MuJoCo (its run, sweep and view stay), but its MJCF writer
    does not: `export --format mjcf` is one line naming MuJoCo, exit 2, nothing written.
    Catches the writer's ImportError escaping as a traceback. (Run through testbed.cli's
    plugin explicitly, so it holds whatever the installed entry points say.)"""
    code = (
        "import sys\n"
        "sys.modules['mujoco'] = None\n"
        "from testbed.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    twin = tmp_path / "twin.xml"
    args = ["export", str(params), "--format", "mjcf", "--out", str(twin)]
    out = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert out.returncode == 2, out.stderr
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("h4: error: --format mjcf needs MuJoCo"), lines
    assert not twin.exists() and not (tmp_path / "scene.xml").exists()


def _commands(parser: argparse.ArgumentParser) -> set[str]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return set(sub.choices)


CALIBRATION = {"calibrate", "compensate", "identifiability", "select", "evaluate", "check"}
CALIBRATION |= {"export", "iso9283", "describe", "crossvalidate", "init"}
TESTBED = {"simulate", "run", "sweep", "view"}


def test_pyproject_wires_one_h4_to_calib_and_the_testbed_plugin():
    """pyproject.toml's `h4` is calib.entry:main (calib.cli.main imported in a try) and its
    `h4.commands` plugin, resolved by name, adds the testbed's commands and the MJCF export.
    Catches the entry point left at testbed.cli:main (then `h4 calibrate` needs the
    testbed), a plugin name that does not resolve, and a plugin that forgets a command."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["scripts"]["h4"] == "calib.entry:main"
    plugins = project["entry-points"][cli.PLUGIN_GROUP]
    assert list(plugins) == ["testbed"]
    module, _, name = plugins["testbed"].partition(":")
    register = getattr(__import__(module, fromlist=[name]), name)
    assert _commands(cli.build_parser()) == CALIBRATION
    formats: dict[str, cli.Exporter] = {}

    def spy(commands: cli.Commands) -> None:
        register(commands)
        formats.update(commands.exporters)

    assert _commands(cli.build_parser([spy])) == CALIBRATION | TESTBED
    assert set(formats) == {"mjcf", "urdf", "table"}


def test_a_plugin_that_cannot_import_leaves_the_calibration_commands(capsys):
    """A plugin whose import fails adds nothing, the help says why, and the calibration
    commands still parse. Catches build_parser letting the plugin's ImportError end `h4`."""

    def broken(commands: cli.Commands) -> None:
        raise ModuleNotFoundError("No module named 'mujoco'", name="mujoco")

    parser = cli.build_parser([broken])
    assert _commands(parser) == CALIBRATION
    assert "No module named 'mujoco'" in (parser.epilog or "")
    args = parser.parse_args(["check", "DATA.csv"])
    assert args.func is not None and args.robot == "smart_h4"


def test_split_on_a_file_without_a_split_column_says_every_row_is_scored(dataset, params, tmp_path):
    """`--split validation` on a file with no split column scores every row (Dataset.split's
    documented fallback), calibration rows included: the user is told, naming the file, so an
    in-sample number is not read as held out; a file that has the column gets no such line."""
    lines = dataset.read_text().splitlines()
    col = lines[0].split(",").index("split")
    plain = tmp_path / "NOSPLIT.csv"
    plain.write_text(
        "\n".join(",".join(c for j, c in enumerate(r.split(",")) if j != col) for r in lines) + "\n"
    )
    from tests.conftest import h4_in_process

    r = h4_in_process("evaluate", params, plain, "--split", "validation")
    assert r.returncode == 0, r.stderr
    assert f"{plain} has no split column" in r.stderr and "calibration's own rows" in r.stderr
    assert "(60 configurations)" in r.stdout, r.stdout
    r = h4_in_process("evaluate", params, dataset, "--split", "validation")
    assert r.returncode == 0, r.stderr
    assert "no split column" not in r.stderr and "(20 configurations)" in r.stdout, r.stdout

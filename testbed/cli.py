"""The testbed's `h4` commands: simulate, run, sweep, view and `export --format mjcf`, added to
calib's command line (calib.cli, which has the calibration commands) by `register`, the plugin
pyproject.toml names under the entry-point group `h4.commands`.

`main` is `h4` with these commands, whatever is installed (the tests, `python -m testbed.cli`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from calib import cli
from calib.errors import CalibError


def register(commands: cli.Commands) -> None:
    """Add the testbed's commands and the MJCF export to `h4`'s parser."""
    _add_simulate(commands.sub)
    _add_run(commands.sub)
    _add_sweep(commands.sub)
    _add_view(commands.sub)
    commands.exporters["mjcf"] = cli.Exporter(
        lambda out: {"twin": out, "scene": out.with_name("scene.xml")}, _mjcf_texts
    )


def _mjcf_texts(cal: Any, out: str, source: str) -> dict[str, str]:
    try:
        from testbed.export_mjcf import mjcf_texts
    except ImportError as exc:  # the testbed imports without MuJoCo, its MJCF writer does not
        raise CalibError(f"--format mjcf needs MuJoCo, which cannot be imported: {exc}") from None

    twin, scene = mjcf_texts(cal, out, source=source).values()
    return {"twin": twin, "scene": scene}


def _add_simulate(sub: Any) -> None:
    if not _importable("mujoco"):  # the testbed is optional for calibrating real data
        return
    from testbed import simulate_options

    p = sub.add_parser("simulate", help="measurements from the MuJoCo testbed")
    simulate_options.add_arguments(p)
    p.set_defaults(func=_simulate)


def _importable(name: str) -> bool:
    """Whether `import name` would find the module, without importing it (MuJoCo takes a
    quarter of a second: `h4 --help` must not pay it, issue 29)."""
    import importlib.util

    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # sys.modules[name] = None (blocked) or no spec
        return False


def _simulate(args: argparse.Namespace) -> None:
    """`h4 simulate`: testbed.simulate (MuJoCo) imported only now."""
    try:
        from testbed import simulate
    except ImportError as exc:
        raise CalibError(f"h4 simulate needs MuJoCo, which cannot be imported: {exc}") from None
    simulate.run(args)


def _run(args: argparse.Namespace) -> None:
    from testbed.experiments import EXPERIMENTS, run_experiment

    if args.list or not args.experiment:
        for name, exp in EXPERIMENTS.items():
            listed = exp.listed_options()
            opts = f" [options: {', '.join(listed)}]" if listed else ""
            only = " (the paper's Smart H4 only)" if exp.paper_only else ""
            print(f"{name:20s} {exp.summary}{only}{opts}")
        return
    options = _options(args.option or [])
    if args.quick:
        options["quick"] = True
    if args.robot is not None:
        options["robot"] = args.robot
    out = run_experiment(args.experiment, seed=args.seed, out=args.out, **options)
    print(f"wrote {out}/results.json, summary.md, recording.rrd")
    print(f"open the recording with: h4 view {out}   (or: rerun {out}/recording.rrd)")


def _options(pairs: list[str]) -> dict[str, object]:
    """`--option key=value` pairs; a value is read as JSON where it parses (3, 0.5, true)."""
    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key.strip():
            raise CalibError(f"--option {pair!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = json.loads(text)
        except json.JSONDecodeError:
            out[key.strip()] = text
    return out


def _view(args: argparse.Namespace) -> None:
    from testbed.view import view

    view(args.run_dir, web=args.web_viewer, web_port=args.web_port, grpc_port=args.grpc_port)


def _add_run(sub: Any) -> None:
    p = sub.add_parser("run", help="a scripted experiment (h4 run --list)")
    p.add_argument("experiment", nargs="?", help="experiment name")
    p.add_argument("--list", action="store_true", help="list the experiments")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the true robot's errors, the poses and noise"
    )
    p.add_argument("--out", help="run folder (default runs/<experiment>/<timestamp>)")
    p.add_argument(
        "--quick", action="store_true", help="a smaller run, where the experiment has one"
    )
    p.add_argument(
        "--option",
        action="append",
        metavar="KEY=VALUE",
        help="an experiment option (repeatable), e.g. --option robots=2 (see h4 run --list)",
    )
    p.add_argument(
        "--robot",
        help="the robot of an experiment that takes one (those whose options in h4 run --list "
        "name robot): a name in calib/robots/ or a TOML path (default the Smart H4)",
    )
    p.set_defaults(func=_run)


def _add_sweep(sub: Any) -> None:
    from testbed import sweep_spec  # neither Dask nor scipy.stats: those when the sweep runs

    p = sub.add_parser(
        "sweep",
        help="an experiment over seeds and a grid of options, on Dask (h4 sweep -h)",
        description=sweep_spec.DESCRIPTION,
    )
    sweep_spec.add_arguments(p)
    p.set_defaults(func=_sweep)


def _sweep(args: argparse.Namespace) -> None:
    from testbed import sweep

    sweep.run(args)


def _add_view(sub: Any) -> None:
    p = sub.add_parser("view", help="open a run's recording in the rerun viewer")
    p.add_argument("run_dir", help="a run folder or a .rrd file")
    p.add_argument(
        "--web-viewer",
        action="store_true",
        help="serve the web viewer instead (for a machine without a display); prints the "
        "address to open and the two ports it uses",
    )
    p.add_argument(
        "--web-port", "--port", type=int, default=9090, help="web viewer's page port (9090)"
    )
    p.add_argument(
        "--grpc-port", type=int, default=9876, help="port the page reads the recording from (9876)"
    )
    p.set_defaults(func=_view)


def main(argv: Sequence[str] | None = None) -> int:
    """`h4` with the testbed's commands (calib.cli.main with this plugin)."""
    return cli.main(argv, plugins=(register,))


if __name__ == "__main__":
    sys.exit(main())

"""The `h4` command line's dispatcher (interfaces.md): the parser, the table of the calibration
commands (calibrate, evaluate, check, compensate, identifiability, select, export, iso9283,
describe; each in its module of calib/cli/), `main` and the plugins; none needs the testbed.

The testbed adds its own commands (simulate, run, sweep, view) and `export --format mjcf` as a
plugin: a function that takes the `Commands` of the parser, named in pyproject.toml under the
entry-point group `h4.commands`. calib names no plugin, so `h4 calibrate` runs where the
testbed or MuJoCo cannot be imported; a plugin that cannot be imported leaves its commands out.

Bad input ends with one line on stderr that names the problem and exit status 2; no traceback,
no partial output file (every file is written to a temporary name and renamed).
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Sequence
from typing import Any

from calib.cli import campaign
from calib.cli.calibrate import _add_calibrate
from calib.cli.check import _add_check
from calib.cli.common import Commands, Plugin
from calib.cli.compensate import _add_compensate
from calib.cli.crossvalidate import _add_crossvalidate
from calib.cli.describe import _add_describe
from calib.cli.evaluate import _add_evaluate
from calib.cli.export import EXPORTERS, _add_export
from calib.cli.identifiability import _add_identifiability
from calib.cli.iso9283 import _add_iso9283
from calib.cli.select import _add_select
from calib.errors import CalibError

PLUGIN_GROUP = "h4.commands"  # entry points: functions that add commands to `h4` (pyproject.toml)


class _VersionAction(argparse.Action):
    """`h4 --version`: the versions are looked up only when asked for (a git call costs time)."""

    def __init__(self, option_strings: Sequence[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> None:
        from calib.provenance import version_text

        print(version_text())
        parser.exit()


def build_parser(
    plugins: Sequence[Plugin] = (), settings: campaign.Campaign | None = None
) -> argparse.ArgumentParser:
    """The calibration commands, and those each plugin adds (a plugin that cannot import what it
    needs adds nothing, and the parser's epilog says so); `settings` (an h4.toml) fill the
    options the command line leaves out (calib.campaign)."""
    parser = campaign.CampaignParser(
        prog="h4",
        description="Calibrate parallelogram robots (To & Webb 2012) against a MuJoCo testbed.",
    )
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="print the h4 version, its git commit (from a checkout) and the library versions",
    )
    commands = Commands(parser.add_subparsers(dest="command", required=True), dict(EXPORTERS))
    for add in (_add_calibrate, _add_compensate, _add_identifiability, _add_select, _add_evaluate):
        add(commands.sub)
    _add_crossvalidate(commands.sub)
    _add_check(commands.sub)
    _add_export(commands.sub, commands.exporters)
    _add_iso9283(commands.sub)
    _add_describe(commands.sub)
    campaign.add_init(commands.sub)
    missing = []
    for plugin in plugins:
        try:
            plugin(commands)
        except ImportError as exc:
            missing.append(str(exc))
    if missing:
        parser.epilog = "Commands not available here: " + "; ".join(missing)
    campaign.install(parser, settings or campaign.Campaign())
    return parser


def installed_plugins() -> list[Plugin]:
    """The plugins installed under PLUGIN_GROUP, each imported only when the parser is built (one
    that cannot be imported, the testbed without MuJoCo say, then adds nothing)."""
    from importlib.metadata import entry_points

    return [functools.partial(_load_and_register, ep) for ep in entry_points(group=PLUGIN_GROUP)]


def _load_and_register(entry_point: Any, commands: Commands) -> None:
    """Import a plugin and let it add its commands (an ImportError is build_parser's to note)."""
    entry_point.load()(commands)


def main(argv: Sequence[str] | None = None, plugins: Sequence[Plugin] | None = None) -> int:
    """`h4`: parse `argv` with the calibration commands and those of `plugins` (default: the
    installed ones) and run the command; its CalibError or OSError is one line and status 2."""
    args = None
    try:  # the parser too: building it imports the plugins, which a Ctrl-C may interrupt
        settings = campaign.find_campaign(sys.argv[1:] if argv is None else argv)
        parser = build_parser(installed_plugins() if plugins is None else plugins, settings)
        args = parser.parse_args(argv)
        status = args.func(args)
        campaign.say_default_robot(args, settings)
    except CalibError as exc:
        print(f"h4: error: {campaign.explained(exc, args)}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename is not None else ""
        print(f"h4: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("h4: interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


if __name__ == "__main__":
    sys.exit(main())

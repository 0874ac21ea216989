"""The `h4` command line (docs/interfaces.md): a small dispatcher (`dispatch`: the parser, the
table of subcommands, `main`, the plugins of the entry-point group `h4.commands`), the helpers
every command shares (`common`, which imports no command), the campaign file h4.toml and the
help's defaults (`campaign`), and one module per command (`calibrate`, `check`, `compensate`,
`crossvalidate`, `describe`, `evaluate`, `export`, `identifiability`, `iso9283`, `select`),
each its `_add_X(sub)` (the parser) and its handler.

Building the parser imports no numpy: each handler imports the library (numpy, scipy,
calib.fit, ...) when its command runs, so `h4 --help` starts at once (issue 29).

May import: calib.robot, calib.data, calib.fit, calib.design, calib.use (every room; nothing
of the library imports the command line: only the `h4` script and the testbed's plugin do).

`main`, `build_parser`, `Commands`, `Exporter`, `installed_plugins` and `PLUGIN_GROUP` are
importable from here (pyproject.toml's script and testbed/cli.py use them).
"""

from calib.cli.common import Commands as Commands
from calib.cli.common import Exporter as Exporter
from calib.cli.common import Plugin as Plugin
from calib.cli.dispatch import PLUGIN_GROUP as PLUGIN_GROUP
from calib.cli.dispatch import build_parser as build_parser
from calib.cli.dispatch import installed_plugins as installed_plugins
from calib.cli.dispatch import main as main

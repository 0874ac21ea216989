"""`h4`'s entry point (pyproject.toml's script): calib.cli.main, imported inside a try, so
that a Ctrl-C while `h4` starts (importing the command line, before main's own try) is
still exit 130 and "h4: interrupted" rather than a traceback (issue 24 #12). It imports
nothing but sys before that."""

from __future__ import annotations

import sys

INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a Ctrl-C


def main() -> int:
    try:
        from calib.cli import main as run
    except KeyboardInterrupt:
        print("h4: interrupted", file=sys.stderr)
        return INTERRUPTED
    return run()

"""`h4`'s entry point (pyproject.toml's script): calib.cli.main, imported inside a try, so
that a Ctrl-C while `h4` starts (importing the command line, before main's own try) is
still exit 130 and "h4: interrupted" rather than a traceback (issue 24 #12). It imports
nothing but sys before that.

It also keeps a Ctrl-C that Python would lose: the KeyboardInterrupt of a signal handled
while a weakref callback or a `__del__` runs (importlib's module locks have such callbacks,
so a Ctrl-C during an import can land in one) is "Exception ignored" on stderr and the
command goes on. `guard_interrupts` has it delivered again to the main thread, where
main's own handler turns it into exit 130."""

from __future__ import annotations

import sys

INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a Ctrl-C


def guard_interrupts() -> None:
    """Install a sys.unraisablehook that raises a swallowed KeyboardInterrupt again in the
    main thread (from a new thread, which runs once the hook has returned); every other
    unraisable exception goes to the hook installed before."""
    previous = sys.unraisablehook

    def hook(unraisable: sys.UnraisableHookArgs) -> None:
        if unraisable.exc_type is not None and issubclass(unraisable.exc_type, KeyboardInterrupt):
            import _thread

            # not threading.Thread: its start() waits for the thread, and the interrupt
            # would land in that wait, inside this hook, and be swallowed again
            _thread.start_new_thread(_thread.interrupt_main, ())
            return
        previous(unraisable)

    sys.unraisablehook = hook


def main() -> int:
    try:
        guard_interrupts()
        from calib.cli import main as run
    except KeyboardInterrupt:
        print("h4: interrupted", file=sys.stderr)
        return INTERRUPTED
    return run()

"""`h4 view`: open a run's recording in the rerun viewer, and say so when that cannot work.

The native viewer needs a display; `--web-viewer` serves the viewer to a browser instead and
needs two local ports: the web page's (`--web-port`, default 9090) and the gRPC port the page
reads the recording from (`--grpc-port`, default 9876). Both are checked before the viewer
starts, and both are printed with the address to open. Any failure of the viewer (no
display, a port taken, the viewer exiting with an error) is one line and a non-zero exit
status.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any
from urllib.parse import quote

from calib.errors import CalibError

WEB_PORT = 9090
GRPC_PORT = 9876


class ViewerError(CalibError):
    """The viewer could not be started or exited with an error; `status` is its exit
    status (None if it never ran)."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


def viewer_executable() -> str | None:
    """$H4_RERUN if set, else the `rerun` next to this Python (the project's own
    environment, so its version matches the recordings), else the first on PATH."""
    chosen = os.environ.get("H4_RERUN")
    if chosen:
        return chosen if Path(chosen).is_file() else shutil.which(chosen)
    own = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if own.is_file() and os.access(own, os.X_OK):
        return str(own)
    return shutil.which("rerun")


def recording_path(run: str | Path) -> Path:
    path = Path(run)
    rrd = path / "recording.rrd" if path.is_dir() else path
    if not rrd.is_file():
        raise ViewerError(f"{rrd}: no recording here (run `h4 run EXPERIMENT` first)")
    return rrd


def has_display(env: dict[str, str] | None = None, platform: str = sys.platform) -> bool:
    """Whether a native window can open: on Linux and the BSDs, DISPLAY or WAYLAND_DISPLAY
    must be set; elsewhere (macOS, Windows) there is always a desktop."""
    env = dict(os.environ) if env is None else env
    if not platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def check_port_free(port: int, option: str, bind: str = "127.0.0.1") -> None:
    """A ViewerError naming the port and its option if something already listens there."""
    if not 0 < port < 65536:
        raise ViewerError(f"{option} {port}: not a port number (1-65535)")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((bind, port))
        except OSError as exc:
            raise ViewerError(
                f"port {port} on {bind} is in use ({exc.strerror}); choose another with "
                f"{option} PORT"
            ) from exc


def web_url(web_port: int, grpc_port: int, bind: str = "127.0.0.1") -> str:
    """The address to open: the web page, told where to read the recording from."""
    source = quote(f"rerun+http://{bind}:{grpc_port}/proxy", safe="")
    return f"http://{bind}:{web_port}/?url={source}"


def viewer_command(
    exe: str, rrd: Path, web: bool, web_port: int, grpc_port: int, bind: str
) -> list[str]:
    if not web:
        return [exe, str(rrd)]
    return [
        exe,
        "--serve-web",
        "--bind",
        bind,
        "--web-viewer-port",
        str(web_port),
        "--port",
        str(grpc_port),
        str(rrd),
    ]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child, before exec
    """The viewer gets SIGTERM when `h4 view` dies, SIGKILL included (Linux's
    PR_SET_PDEATHSIG; elsewhere the signal handlers of run_viewer only)."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    if os.getppid() == 1:  # the parent died before the prctl: do not outlive it
        os._exit(1)


class _Stopped(Exception):
    """SIGTERM or SIGHUP (args[0]) reached `h4 view`: stop the viewer, exit 128 + it."""


def run_viewer(cmd: list[str], log: Any) -> int:
    """Run the viewer until it exits; its status. The viewer dies with `h4 view`: a SIGTERM
    or SIGHUP to h4 stops it (and h4 exits 128 + the signal), a Ctrl-C stops both, and a SIGKILL
    of h4 ends it too (issue 24 #7: it kept serving, and burning CPU, with no parent)."""
    import signal

    def stop(signum: int, frame: Any) -> None:
        raise _Stopped(signum)

    on_linux = sys.platform.startswith("linux")
    proc = subprocess.Popen(cmd, stderr=log, preexec_fn=_die_with_parent if on_linux else None)
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        return proc.wait()
    except (_Stopped, KeyboardInterrupt) as exc:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if isinstance(exc, KeyboardInterrupt):
            raise
        raise SystemExit(128 + int(exc.args[0])) from None  # as a shell reports the signal
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1][:300] if lines else ""


def view(
    run: str | Path,
    web: bool = False,
    web_port: int = WEB_PORT,
    grpc_port: int = GRPC_PORT,
    bind: str = "127.0.0.1",
) -> None:
    """Run the viewer on a run folder's recording until it is closed; ViewerError (one line)
    if it cannot start or exits with an error."""
    rrd = recording_path(run)
    exe = viewer_executable()
    if exe is None:
        raise ViewerError("the rerun viewer is not installed (pip install rerun-sdk)")
    if web:
        if web_port == grpc_port:
            raise ViewerError(f"--web-port and --grpc-port are both {web_port}: give two ports")
        check_port_free(web_port, "--web-port", bind)
        check_port_free(grpc_port, "--grpc-port", bind)
        print(
            f"serving the web viewer: open {web_url(web_port, grpc_port, bind)}\n"
            f"  (web page on port {web_port}, recording over gRPC on port {grpc_port}; "
            "forward both to view from another machine; Ctrl-C to stop)",
            flush=True,
        )
    elif not has_display():
        raise ViewerError(
            "no display (DISPLAY and WAYLAND_DISPLAY are unset): the native viewer cannot open "
            f"a window; serve it to a browser instead: h4 view {run} --web-viewer"
        )
    cmd = viewer_command(exe, rrd, web, web_port, grpc_port, bind)
    # The viewer's own log goes to a file: on failure its last line is what went wrong.
    with tempfile.TemporaryFile(mode="w+") as log:
        status = run_viewer(cmd, log)
        if status in (0, -2, 130):  # closed, or stopped with Ctrl-C
            return
        log.seek(0)
        reason = _last_line(log.read())
    raise ViewerError(
        f"the rerun viewer exited with status {status}"
        + (f": {reason}" if reason else "")
        + ("" if web else f" (without a usable display, try: h4 view {run} --web-viewer)"),
        status=status,
    )

"""Issue 24 #7: `h4 view --web-viewer` ignored SIGTERM and SIGHUP, and after a SIGKILL its
rerun server kept running (and burning CPU) with no parent. The viewer must die with h4."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

SLEEPING_RERUN = """\
#!{python}
import os, sys, time
with open(os.environ["FAKE_RERUN_PID"], "w") as f:
    f.write(str(os.getpid()))
while True:  # a server: runs until it is stopped
    time.sleep(0.1)
"""


def _free_ports(n: int = 2) -> list[int]:
    """n distinct free ports: bound at once, so that the kernel cannot hand out one twice
    (h4 view refuses --web-port equal to --grpc-port)."""
    import contextlib
    import socket

    with contextlib.ExitStack() as stack:
        socks = [stack.enter_context(socket.socket()) for _ in range(n)]
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [int(s.getsockname()[1]) for s in socks]


def _catches(pid: int, *signals: signal.Signals) -> bool:
    """Whether process `pid` has a handler installed for each signal (Linux: the SigCgt mask
    of /proc/PID/status)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    [mask] = [int(ln.split()[1], 16) for ln in status.splitlines() if ln.startswith("SigCgt:")]
    return all(mask >> (int(sig) - 1) & 1 for sig in signals)


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _gone_within(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL],
                         ids=["SIGTERM", "SIGHUP", "SIGKILL"])  # fmt: skip
def test_the_viewer_dies_with_h4_view(tmp_path: Path, sig: signal.Signals) -> None:
    """A viewer that serves until stopped; `h4 view --web-viewer` gets `sig` once it runs
    and h4 has installed its handlers of SIGTERM and SIGHUP (it does so just after starting
    the viewer: a signal sent as soon as the viewer had written its pid could come first on a
    loaded machine, and h4 then died of it, -15, instead of stopping the viewer and exiting
    143): h4 exits (128 + the signal for TERM and HUP), and the viewer is gone within 10 s.
    Catches a viewer left orphaned, and an h4 that waits on for its viewer."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "recording.rrd").write_bytes(b"not read")
    exe = tmp_path / "rerun"
    exe.write_text(SLEEPING_RERUN.format(python=sys.executable))
    exe.chmod(0o755)
    pid_file = tmp_path / "viewer.pid"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(H4_RERUN=str(exe), FAKE_RERUN_PID=str(pid_file))
    web, grpc = _free_ports()
    h4 = subprocess.Popen(
        [sys.executable, "-m", "testbed.cli", "view", str(run), "--web-viewer",
         "--web-port", str(web), "--grpc-port", str(grpc)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    viewer = None
    try:
        deadline = time.monotonic() + 120
        while (not pid_file.exists() or not pid_file.read_text()
               or not _catches(h4.pid, signal.SIGTERM, signal.SIGHUP)):  # fmt: skip
            assert h4.poll() is None and time.monotonic() < deadline, h4.stderr.read()
            time.sleep(0.05)
        viewer = int(pid_file.read_text())
        assert _alive(viewer)
        h4.send_signal(sig)
        code = h4.wait(timeout=30)
        assert code == (-sig if sig == signal.SIGKILL else 128 + sig), h4.stderr.read()
        assert _gone_within(viewer, 10), f"the viewer {viewer} outlived h4 view ({sig.name})"
    finally:
        if h4.poll() is None:
            h4.kill()
        if viewer is not None and _alive(viewer):
            os.kill(viewer, signal.SIGKILL)

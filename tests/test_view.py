"""`h4 view` without a display: it fails with one line and a non-zero status when the viewer
cannot run, and the web viewer's two ports are printed and passed through."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from unittest import mock

import pytest

from tests.conftest import h4_in_process

FAKE_RERUN = """\
#!{python}
import json, os, sys
with open(os.environ["FAKE_RERUN_ARGV"], "w") as f:
    json.dump(sys.argv[1:], f)
status = int(os.environ.get("FAKE_RERUN_STATUS", "0"))
if status:
    print("INFO starting the viewer", file=sys.stderr)
    print("thread 'main' panicked: no suitable graphics adapter", file=sys.stderr)
sys.exit(status)
"""


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    d = tmp_path / "run"
    d.mkdir()
    (d / "recording.rrd").write_bytes(b"not read by the fake viewer")
    return d


@pytest.fixture
def fake_rerun(tmp_path: Path) -> Path:
    exe = tmp_path / "rerun"
    exe.write_text(FAKE_RERUN.format(python=sys.executable))
    exe.chmod(0o755)
    return exe


def h4_view(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """`h4 view ARGS` in-process (the viewer it starts is still a process: the fake), without
    a display unless `env` (added to the environment) names one."""
    with mock.patch.dict(os.environ):  # restored on the way out
        for name in ("DISPLAY", "WAYLAND_DISPLAY"):
            os.environ.pop(name, None)
        os.environ.update(env)
        return h4_in_process("view", *args)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _two_free_ports() -> tuple[int, int]:
    """Two distinct free ports, bound at once (two calls of _free_port may return the same
    one: the kernel can hand out a just-closed port again, and h4 view then refuses them)."""
    with socket.socket() as a, socket.socket() as b:
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        return int(a.getsockname()[1]), int(b.getsockname()[1])


def test_view_without_display_fails_in_one_line_and_names_the_web_viewer(
    run_dir: Path, fake_rerun: Path, tmp_path: Path
) -> None:
    """Catches: exit status 0 when the viewer cannot open a window (the old `check=False`),
    or starting the native viewer anyway (the fake records being called)."""
    argv = tmp_path / "argv.json"
    r = h4_view(str(run_dir), env={"H4_RERUN": str(fake_rerun), "FAKE_RERUN_ARGV": str(argv)})
    assert r.returncode != 0
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "no display" in r.stderr and "--web-viewer" in r.stderr
    assert not argv.exists()


def test_view_exits_non_zero_when_the_viewer_fails(
    run_dir: Path, fake_rerun: Path, tmp_path: Path
) -> None:
    """Catches: the viewer's failure swallowed (status 0), its panic passed through as
    many lines, or the status not named."""
    argv = tmp_path / "argv.json"
    env = {
        "H4_RERUN": str(fake_rerun),
        "FAKE_RERUN_ARGV": str(argv),
        "FAKE_RERUN_STATUS": "101",
        "DISPLAY": ":0",
    }
    r = h4_view(str(run_dir), env=env)
    assert r.returncode != 0
    assert json.loads(argv.read_text()) == [str(run_dir / "recording.rrd")]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "status 101" in lines[0] and "no suitable graphics adapter" in lines[0]


def test_web_viewer_prints_and_uses_both_ports(
    run_dir: Path, fake_rerun: Path, tmp_path: Path
) -> None:
    """Catches: the gRPC port not passed to rerun (it then uses 9876 whatever the option),
    a URL pointing the page at the wrong port, or either port missing from the output."""
    argv = tmp_path / "argv.json"
    web, grpc = _two_free_ports()
    env = {"H4_RERUN": str(fake_rerun), "FAKE_RERUN_ARGV": str(argv)}
    r = h4_view(str(run_dir), "--web-viewer", "--web-port", str(web), "--grpc-port", str(grpc),
                env=env)  # fmt: skip
    assert r.returncode == 0, r.stderr
    args = json.loads(argv.read_text())
    assert args[args.index("--web-viewer-port") + 1] == str(web)
    assert args[args.index("--port") + 1] == str(grpc)
    assert (
        f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy" in r.stdout
    )
    assert f"port {web}" in r.stdout and f"port {grpc}" in r.stdout


@pytest.mark.parametrize("which", ["--web-port", "--grpc-port"])
def test_web_viewer_refuses_a_port_in_use(
    run_dir: Path, fake_rerun: Path, tmp_path: Path, which: str
) -> None:
    """Catches: starting the viewer on a taken port (it would then fail later, or stream into
    another viewer already listening there) instead of naming the port and its option."""
    argv = tmp_path / "argv.json"
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        other = "--grpc-port" if which == "--web-port" else "--web-port"
        env = {"H4_RERUN": str(fake_rerun), "FAKE_RERUN_ARGV": str(argv)}
        r = h4_view(str(run_dir), "--web-viewer", which, str(port), other, str(_free_port()),
                    env=env)  # fmt: skip
    assert r.returncode != 0
    assert f"port {port}" in r.stderr and which in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not argv.exists()


def test_view_of_a_folder_without_recording(tmp_path: Path, fake_rerun: Path) -> None:
    """Catches: a missing recording handed to the viewer (which would open an empty window)."""
    env = {"H4_RERUN": str(fake_rerun), "FAKE_RERUN_ARGV": str(tmp_path / "argv.json")}
    r = h4_view(str(tmp_path), "--web-viewer", env=env)
    assert r.returncode != 0 and "no recording" in r.stderr


SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "screenshot_rrd.py"


def test_screenshot_names_a_missing_vulkan_driver_in_one_line(
    run_dir: Path, tmp_path: Path
) -> None:
    """Catches: the viewer started without a driver (a Rust panic and a Python traceback)
    instead of one line naming the driver and the package that provides it."""
    env = {**os.environ, "VK_ICD_FILENAMES": str(tmp_path / "none.json"), "WGPU_BACKEND": "vulkan"}
    r = subprocess.run(
        [sys.executable, str(SCRIPT), str(run_dir / "recording.rrd"), str(tmp_path / "s.png")],
        capture_output=True, text=True, timeout=60, env=env,
    )  # fmt: skip
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Vulkan" in r.stderr and "mesa-vulkan-drivers" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "s.png").exists()


def test_screenshot_tab_variants_activate_each_tab_once() -> None:
    """Catches: --all-tabs missing tabs of a tab group, numbering them in the blueprint's
    random key order instead of the layout's, or changing other containers."""
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        from screenshot_rrd import tab_variants
    finally:
        sys.path.pop(0)
    bp = {
        "/viewport": {"ViewportBlueprint": {"root_container": "r"}},
        "/container/r": {"ContainerBlueprint": {"container_kind": "Horizontal",
                                                "contents": ["container/a", "container/b"]}},
        "/container/b": {"ContainerBlueprint": {"container_kind": "Tabs", "active_tab": "view/3",
                                                "contents": ["view/3", "container/c"]}},
        "/container/a": {"ContainerBlueprint": {"container_kind": "Tabs", "active_tab": "view/1",
                                                "contents": ["view/1", "view/2"]}},
        "/container/c": {"ContainerBlueprint": {"container_kind": "Vertical",
                                                "contents": ["view/4"]}},
    }  # fmt: skip
    variants = tab_variants(bp)
    assert [child for child, _ in variants] == ["view/1", "view/2", "view/3", "container/c"]
    for child, v in variants:
        active = {
            k: e["ContainerBlueprint"].get("active_tab")
            for k, e in v.items()
            if "ContainerBlueprint" in e
        }
        owner = "/container/a" if child in ("view/1", "view/2") else "/container/b"
        assert active[owner] == child
        other = "/container/b" if owner == "/container/a" else "/container/a"
        assert active[other] == bp[other]["ContainerBlueprint"]["active_tab"]
    assert bp["/container/a"]["ContainerBlueprint"]["active_tab"] == "view/1"  # not mutated


def test_screenshot_refuses_a_port_another_viewer_listens_on(run_dir: Path, tmp_path: Path) -> None:
    """Catches: a --port that another session's viewer already serves; the spawned client
    attached to that viewer and captured the other session's recording without a word."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = subprocess.run(
            [sys.executable, str(SCRIPT), str(run_dir / "recording.rrd"),
             str(tmp_path / "s.png"), "--port", str(port)],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert r.returncode == 2 and f"--port {port}" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "s.png").exists()

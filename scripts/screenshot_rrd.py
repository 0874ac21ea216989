"""Look at a recording as a user would, on a machine without a display.

    PATH=.venv/bin:$PATH python scripts/screenshot_rrd.py RUN/recording.rrd shot.png
        [--all-tabs] [--max-size PIXELS] [--timeout 60] [--port PORT]

Spawns rerun's headless viewer, opens the recording, waits until it has loaded and the picture
has settled (two screenshots in a row the same), and saves a screenshot. With `--all-tabs`,
one screenshot per tab of the recording's blueprint (every tab of every tab group, the others
left as the blueprint has them), named `shot-<n>-<tab>.png`; it prints each file it writes.

Needs a Vulkan driver (Debian/Ubuntu: `apt-get install mesa-vulkan-drivers` gives a software
one); without one it says so in one line and exits with status 2. Any other failure of the
viewer: one line and status 1.
"""

from __future__ import annotations

import argparse
import copy
import glob
import os
import re
import socket
import sys
import time
from pathlib import Path
from typing import Any

ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
NO_VULKAN = (
    "no Vulkan driver found (no ICD file in {dirs}); the headless viewer needs one: on "
    "Debian/Ubuntu `apt-get install mesa-vulkan-drivers` gives a software driver"
)


class ScreenshotError(Exception):
    """A failure to report in one line, with the exit status to use."""

    def __init__(self, message: str, status: int = 1) -> None:
        super().__init__(message)
        self.status = status


def vulkan_drivers(env: dict[str, str] | None = None) -> list[str]:
    """The Vulkan ICD files the loader would find: VK_ICD_FILENAMES / VK_DRIVER_FILES if set
    (only those that exist), else the JSON files of the standard ICD folders."""
    env = dict(os.environ) if env is None else env
    listed = env.get("VK_DRIVER_FILES") or env.get("VK_ICD_FILENAMES")
    if listed:
        return [f for f in listed.split(os.pathsep) if f and Path(f).is_file()]
    return sorted(f for d in ICD_DIRS for f in glob.glob(os.path.join(d, "*.json")))


def check_vulkan() -> None:
    if os.environ.get("WGPU_BACKEND", "vulkan").lower() != "vulkan":
        return  # another backend was asked for: let the viewer try it
    if not vulkan_drivers():
        raise ScreenshotError(NO_VULKAN.format(dirs=", ".join(ICD_DIRS)), status=2)


def _settled(
    viewer: Any, timeout: float, max_size: int | None = None, interval: float = 1.0
) -> bytes:
    """Screenshots until two in a row are the same (the data loaded, the view laid out) or
    `timeout` seconds pass; the last one, at most `max_size` pixels on its longer side."""
    deadline = time.monotonic() + timeout
    last = viewer.take_screenshot(max_size=max_size)
    while time.monotonic() < deadline:
        time.sleep(interval)
        shot = viewer.take_screenshot(max_size=max_size)
        if shot == last:
            return shot
        last = shot
    print(
        f"screenshot_rrd: the picture had not settled after {timeout:.0f} s; saving the last",
        file=sys.stderr,
    )
    return last


def _wait_loaded(viewer: Any, timeout: float) -> None:
    """Until the viewer has the recording open with at least one timeline or view."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        state = viewer.get_state()
        if state.active_recording and (state.views or state.recordings):
            return
        time.sleep(0.5)
    raise ScreenshotError(f"the viewer had not loaded the recording after {timeout:.0f} s")


def _containers_in_order(blueprint: dict[str, Any]) -> list[str]:
    """The container keys depth-first from the viewport's root, in layout order (the keys
    themselves are random ids), then any the tree does not reach."""
    root = blueprint.get("/viewport", {}).get("ViewportBlueprint", {}).get("root_container")
    order: list[str] = []

    def visit(key: str) -> None:
        entry = blueprint.get(key, {}).get("ContainerBlueprint")
        if entry is None or key in order:
            return
        order.append(key)
        for child in entry.get("contents", []):  # `container/<id>` or, from the viewer, `/...`
            if child.lstrip("/").startswith("container/"):
                visit("/" + child.lstrip("/"))

    if root:
        visit(f"/container/{root}")
    rest = [k for k, e in blueprint.items() if isinstance(e, dict) and "ContainerBlueprint" in e]
    return order + [k for k in rest if k not in order]


def tab_variants(blueprint: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """One blueprint per tab of every Tabs container, in layout order: (tab's key, blueprint
    with that tab active and every other container as it was)."""
    out = []
    for key in _containers_in_order(blueprint):
        cont = blueprint[key]["ContainerBlueprint"]
        if cont.get("container_kind") != "Tabs":
            continue
        for child in cont.get("contents", []):
            variant = copy.deepcopy(blueprint)
            variant[key]["ContainerBlueprint"]["active_tab"] = child
            out.append((child, variant))
    return out


def _display_name(child: str, blueprint: dict[str, Any], names: dict[str, str]) -> str:
    """A tab's name as the viewer shows it: a view's display name (from the blueprint, else the
    viewer's state), a container's display name, else the names of the views it holds."""
    key = "/" + child.lstrip("/")  # the blueprint names children `/view/<id>` (or `view/<id>`)
    kind, _, ident = key.lstrip("/").partition("/")
    entry = blueprint.get(key, {})
    if kind == "view":
        return str(entry.get("ViewBlueprint", {}).get("display_name") or names.get(ident, ""))
    cont = entry.get("ContainerBlueprint", {})
    if cont.get("display_name"):
        return str(cont["display_name"])
    inner = [_display_name(c, blueprint, names) for c in cont.get("contents", [])]
    return " + ".join(n for n in inner if n)


def _tab_name(child: str, blueprint: dict[str, Any], names: dict[str, str]) -> str:
    """The tab's name made a file name (never the random id: `tab` when it has no name)."""
    name = _display_name(child, blueprint, names)
    return re.sub(r"[^A-Za-z0-9+.-]+", "_", name).strip("_")[:60] or "tab"


def free_port() -> int:
    """A TCP port nobody listens on now: a fixed default (9931) let a second session's
    screenshot attach to the first session's viewer and capture its recording."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_in_use(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


NOTICE_S = 8.0  # the viewer's start-up notifications (software rasterizer, ...) last this long


def _after_notices(started: float) -> None:
    """Wait until the viewer's start-up notifications are gone: they stand still while shown,
    so two equal screenshots do not tell that they will go (they covered the first shot)."""
    time.sleep(max(0.0, started + NOTICE_S - time.monotonic()))


def capture(
    rrd: Path, png: Path, all_tabs: bool, port: int, timeout: float, max_size: int | None = None
) -> None:
    from rerun.experimental import ViewerClient

    check_vulkan()
    os.environ.setdefault("WGPU_BACKEND", "vulkan")
    started = time.monotonic()
    try:
        viewer = ViewerClient.spawn(headless=True, port=port, hide_welcome_screen=True)
    except Exception as exc:  # the viewer binary failed to start (driver, port, ...)
        raise ScreenshotError(f"the headless viewer did not start: {exc}") from exc
    try:
        viewer.open(str(rrd))
        _wait_loaded(viewer, timeout)
        _after_notices(started)
        if not all_tabs:
            png.write_bytes(_settled(viewer, timeout, max_size))
            print(f"wrote {png}")
            return
        bp = viewer.get_blueprint()
        names = {v.view_id: v.name for v in viewer.get_state().views}
        variants = tab_variants(bp.blueprint)
        if not variants:
            png.write_bytes(_settled(viewer, timeout, max_size))
            print(f"wrote {png} (the blueprint has no tabs)")
            return
        for n, (child, variant) in enumerate(variants):
            viewer.set_blueprint(variant, store_id=bp.store_id)
            out = png.with_name(f"{png.stem}-{n:02d}-{_tab_name(child, bp.blueprint, names)}.png")
            out.write_bytes(_settled(viewer, timeout, max_size))
            print(f"wrote {out}", flush=True)
        viewer.set_blueprint(bp.blueprint, store_id=bp.store_id)
    finally:
        try:
            viewer.quit()
        except RuntimeError:
            pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", help="a recording.rrd")
    ap.add_argument("png", help="the screenshot to write (with --all-tabs: the name's stem)")
    ap.add_argument("--all-tabs", action="store_true", help="one screenshot per blueprint tab")
    ap.add_argument(
        "--port", type=int, help="gRPC port of the headless viewer (default: a free one)"
    )
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for loading")
    ap.add_argument(
        "--max-size", type=int, help="scale the PNG down to at most this many pixels wide/high"
    )
    args = ap.parse_args(argv)
    rrd, png = Path(args.rrd).resolve(), Path(args.png).resolve()
    if not rrd.is_file():
        print(f"screenshot_rrd: {args.rrd}: no such recording", file=sys.stderr)
        return 2
    if args.port is not None and port_in_use(args.port):
        print(
            f"screenshot_rrd: --port {args.port}: another viewer listens there (its recording "
            "would be captured instead); leave --port out to use a free one",
            file=sys.stderr,
        )
        return 2
    port = free_port() if args.port is None else args.port
    try:
        capture(rrd, png, args.all_tabs, port, args.timeout, args.max_size)
    except ScreenshotError as exc:
        print(f"screenshot_rrd: {exc}", file=sys.stderr)
        return exc.status
    except Exception as exc:  # the viewer went away or refused a request: one line, not a trace
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"screenshot_rrd: the viewer failed: {first}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

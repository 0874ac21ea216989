"""Look at a recording as a user would, on a machine without a display.

    PATH=.venv/bin:$PATH python scripts/screenshot_rrd.py RUN/recording.rrd shot.png [--wait 8]

Spawns rerun's headless viewer (needs a Vulkan driver; Debian's mesa-vulkan-drivers gives a
software one), opens the recording, waits for it to load and saves a screenshot.
`rerun --headless --screenshot-to` fires before a larger recording has loaded; this waits.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from rerun.experimental import ViewerClient


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd")
    ap.add_argument("png")
    ap.add_argument("--wait", type=float, default=8.0, help="seconds to let the data load")
    ap.add_argument("--port", type=int, default=9931)
    args = ap.parse_args()
    os.environ.setdefault("WGPU_BACKEND", "vulkan")
    viewer = ViewerClient.spawn(headless=True, port=args.port, hide_welcome_screen=True)
    try:
        viewer.open(str(Path(args.rrd).resolve()))
        time.sleep(args.wait)
        viewer.save_screenshot(str(Path(args.png).resolve()))
    finally:
        viewer.quit()


if __name__ == "__main__":
    main()

"""Render an exported MJCF twin (its scene.xml) offscreen with MuJoCo's own renderer.

    MUJOCO_GL=egl python scripts/render_twin.py twin/scene.xml twin.png [--width 800 --height 600]

The robot is drawn at its `home` keyframe with the `probe` and `tracker` sites shown. Needs an
offscreen OpenGL (EGL with a GPU or Mesa's software EGL; set MUJOCO_GL=egl); says so in one
line if there is none.
"""

from __future__ import annotations

import argparse
import sys


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene")
    ap.add_argument("png")
    ap.add_argument("--width", type=int, default=800)
    ap.add_argument("--height", type=int, default=600)
    args = ap.parse_args()
    import mujoco
    from PIL import Image

    try:
        m = mujoco.MjModel.from_xml_path(args.scene)
    except ValueError as exc:
        print(f"render_twin: {args.scene}: {exc}", file=sys.stderr)
        return 2
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, args.width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, args.height)
    d = mujoco.MjData(m)
    if m.nkey:
        mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    try:
        r = mujoco.Renderer(m, args.height, args.width)
    except Exception as exc:  # no OpenGL context: name it in one line
        print(f"render_twin: no offscreen OpenGL ({type(exc).__name__}: {exc}); try MUJOCO_GL=egl",
              file=sys.stderr)  # fmt: skip
        return 2
    opt = mujoco.MjvOption()
    opt.sitegroup[:] = 1
    import numpy as np

    cam = mujoco.MjvCamera()  # framing the robot's bodies (the scene's extent includes the floor)
    root = (
        m.body_rootid[m.body("base").id]
        if "base" in [m.body(i).name for i in range(m.nbody)]
        else 1
    )
    pts = d.xpos[[i for i in range(1, m.nbody) if m.body_rootid[i] == root]]
    cam.lookat[:] = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    cam.distance = 1.8 * float(np.ptp(pts, axis=0).max())
    cam.azimuth, cam.elevation = 135.0, -20.0
    r.update_scene(d, camera=cam, scene_option=opt)
    Image.fromarray(r.render()).save(args.png)
    print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

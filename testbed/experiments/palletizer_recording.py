"""The recording of `h4 run table4 --robot <palletizer>`: the arm with its loops, the models.

3D, in the arm's plane (turned back by axis 1, so that every configuration is seen from the
side): the twin's links at each campaign configuration (timeline `pose`), the flange's path in
orange and each loop as a closed polygon of its own colour (pivot, crank, coupler, lever, back
along the upper arm), the closing joints as points, the flange's positions of all poses.
Beside it the summary (markdown) and the held-out error of each model (bars).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from calib.robot.description import Robot
from calib.robot.double_loop import double_loop_structure, evaluate_double_loop
from testbed.experiments.runner import RunContext

PATH_RGB = (240, 120, 30)
LOOP_RGB = ((40, 110, 230), (40, 170, 90), (170, 70, 200), (200, 170, 30))


def loop_polygons(robot: Robot, frames: Mapping[str, np.ndarray]) -> list[np.ndarray]:
    """Each loop's closed polygon (N, 6, 3): its pivot (the crank's start), the ends of the
    crank, coupler and lever, the upper arm's start, the pivot again."""
    s = double_loop_structure(robot)
    out = []
    for lp in s.loops:

        def o(name: str) -> np.ndarray:
            return frames[name][:, :3, 3]

        start_c = o(s.by_name[lp.crank].parent)
        start_u = o(s.by_name[lp.upper_arm].parent)
        out.append(np.stack([start_c, o(lp.crank), o(lp.coupler), o(lp.lever), start_u,
                             start_c], axis=1))  # fmt: skip
    return out


def record_palletizer(
    ctx: RunContext, robot: Robot, camp: Any, res: dict[str, dict[str, Any]]
) -> None:
    """The recording (module docstring) into ctx.rec."""
    rec = ctx.rec
    s = double_loop_structure(robot)
    ev = evaluate_double_loop(s, camp.q, camp.errors)
    x_root = ev.frames[s.root][:, :3, 0]  # the arm plane's heading (turned by axis 1)
    heading = np.arctan2(x_root[:, 1], x_root[:, 0])
    c, sn = np.cos(heading), np.sin(heading)
    back = np.zeros((len(camp.q), 4, 4))  # Rz(-heading): the arm's plane onto the x-z plane
    back[:, 0, 0], back[:, 0, 1], back[:, 1, 0], back[:, 1, 1] = c, sn, -sn, c
    back[:, 2, 2] = back[:, 3, 3] = 1.0
    ev = type(ev)(ev.poses, {k: back @ v for k, v in ev.frames.items()}, ev.passive, None)
    path_names = ["0", *(tl.name for tl in s.chain)]
    loops = loop_polygons(robot, ev.frames)
    names = [lp.name for lp in s.loops]
    rec.log("robot/legend", rr.TextDocument(
        "orange: the flange's path; " + ", ".join(
            f"{['blue', 'green', 'purple', 'yellow'][k]}: loop {n}" for k, n in enumerate(names)
        )), static=True)  # fmt: skip
    for i in range(len(camp.q)):
        rec.set_time("pose", sequence=i)
        path = np.array([ev.frames[n][i, :3, 3] for n in path_names])
        rec.log("robot/path", rr.LineStrips3D([path], colors=[PATH_RGB], radii=0.02))
        for k, poly in enumerate(loops):
            rec.log(f"robot/loops/{names[k]}",
                    rr.LineStrips3D([poly[i]], colors=[LOOP_RGB[k % 4]], radii=0.012))  # fmt: skip
        pins = np.array([poly[i, 3] for poly in loops])
        rec.log("robot/closures", rr.Points3D(pins, radii=0.03, colors=[(20, 20, 20)]))
    flange = ev.frames[s.chain[-1].name][:, :3, 3]
    rec.log("robot/flange_positions", rr.Points3D(flange, radii=0.01, colors=[(150, 150, 150)]),
            static=True)  # fmt: skip
    rec.log("summary", rr.TextDocument("\n".join(ctx.summary), media_type=rr.MediaType.MARKDOWN),
            static=True)  # fmt: skip
    models = [n for n in res if n != "nominal"]
    held = [float(res[n]["validation_true"]["position_mm"]["mean"]) for n in models]
    rec.log("held_out_mm", rr.BarChart(held), static=True)
    rec.log("held_out_models", rr.TextDocument(
        "bars, left to right (held-out mean position error, noise-free, mm): "
        + ", ".join(f"{n} {v:.3f}" for n, v in zip(models, held))), static=True)  # fmt: skip
    rec.send_blueprint(
        rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(
                    origin="robot",
                    name=f"{robot.title}: path and loops (arm plane)",
                    eye_controls=rrb.EyeControls3D(
                        position=(1.0, -4.0, 1.4), look_target=(1.0, 0.0, 1.0), eye_up=(0, 0, 1)
                    ),
                ),
                rrb.Vertical(
                    rrb.TextDocumentView(origin="summary", name="summary"),
                    rrb.BarChartView(origin="held_out_mm", name="held-out error [mm]"),
                    rrb.TextDocumentView(origin="held_out_models", name="bars"),
                ),
                column_shares=[3, 2],
            )
        )
    )

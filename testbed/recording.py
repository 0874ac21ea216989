"""Logging helpers for the rerun recordings of experiments.

Entity paths (documented in the README):
- `robot/<label>/links`: the robot as line strips through its frame origins, on the `pose` timeline
- `robot/<label>/frames`: the link frames (axes), on the `pose` timeline
- `convergence/<model>/log10_mean_position_mm`, `.../log10_cost`: Gauss-Newton per `iteration`
- `parameters/<what>`: bar charts over parameters
- `summary`: the run's summary.md as a markdown document
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from calib.identify import Iteration


def log_markdown(rec: rr.RecordingStream, path: str, text: str) -> None:
    rec.log(path, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def log_convergence(rec: rr.RecordingStream, path: str, history: Sequence[Iteration]) -> None:
    """log10 of the mean position residual [mm] and of the cost per Gauss-Newton iteration, on
    the `iteration` timeline (log scale: the residual falls by orders of magnitude)."""
    for h in history:
        rec.set_time("iteration", sequence=h.iteration)
        rec.log(
            f"{path}/log10_mean_position_mm",
            rr.Scalars(np.log10(max(h.mean_position * 1e3, 1e-300))),
        )
        rec.log(f"{path}/log10_cost", rr.Scalars(np.log10(max(h.cost, 1e-300))))
    rec.reset_time()


def log_bars(rec: rr.RecordingStream, path: str, names: Sequence[str], values: np.ndarray) -> None:
    """A bar chart over parameters; the names go into a markdown legend beside it."""
    rec.log(path, rr.BarChart(np.asarray(values, dtype=float)), static=True)
    legend = "\n".join(f"{i}. `{n}`: {v:+.6g}" for i, (n, v) in enumerate(zip(names, values)))
    log_markdown(rec, f"{path}_legend", legend)


def log_robot(
    rec: rr.RecordingStream,
    path: str,
    frames: dict[str, np.ndarray],
    order: Sequence[str],
    upper_arm: str | None = None,
    scale: float = 0.15,
) -> None:
    """The robot at each pose on the `pose` timeline: frame origins joined in chain order
    (the upper arm as its own strip from the frame before the crank), and frame axes."""
    n = next(iter(frames.values())).shape[0]
    for i in range(n):
        rec.set_time("pose", sequence=i)
        chain = np.array([frames[k][i, :3, 3] for k in order])
        strips = [chain]
        if upper_arm is not None and upper_arm in frames:
            strips.append(np.array([frames[order[1]][i, :3, 3], frames[upper_arm][i, :3, 3]]))
        rec.log(f"{path}/links", rr.LineStrips3D(strips, radii=0.02))
        origins = np.array([frames[k][i, :3, 3] for k in order])
        axes = np.array([frames[k][i, :3, :3] for k in order]) * scale
        rec.log(
            f"{path}/frames",
            rr.Arrows3D(
                origins=np.repeat(origins, 3, axis=0),
                vectors=np.concatenate(
                    [axes[:, :, j][:, None, :] for j in range(3)], axis=1
                ).reshape(-1, 3),
                colors=np.tile([[255, 0, 0], [0, 200, 0], [0, 0, 255]], (len(order), 1)),
            ),
        )
    rec.reset_time()

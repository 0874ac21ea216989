"""Logging helpers for the rerun recordings of experiments.

Entity paths (documented in the README). `<model>` is the model name with `+` as `_`
(`nominal`, `serial`, `parallelogram`, `serial_compliance`, `parallelogram_compliance`,
`parallelogram_gravity`). All 3D entities are in the robot's base frame [m], z up.

table3, fig5, table4:
- `robot/<label>/links` (table3) or `robot/links` (table4): the robot as line strips through
  its frame origins (the upper arm as its own strip), one row per pose on the `pose` timeline
- `robot/.../frames`: the link frames (x red, y green, z blue), on `pose`
- `robot/joints` (table4): the frame origins as spheres, on `pose`
- `convergence/<model>/log10_cost`, `.../log10_mean_position_mm`: Gauss-Newton, one row per
  iteration (the start and each accepted step) on the `iteration` timeline
- `parameters/<what>`: bar charts over parameters, with `parameters/<what>_legend` (markdown:
  bar index, parameter name, value)
- `summary`: the run's summary.md as a markdown document

table4 only (static unless said):
- `tracker`: the laser tracker's position
- `probe/measured`, `probe/true`: the probe positions of all poses, as the tracker measured
  them and without noise
- `probe/predicted/<model>`: the probe positions that model predicts
- `error_vectors/<model>/x<k>`: arrows from the true to the predicted probe position,
  magnified k times (k chosen per model so the mean arrow is about 10 cm)
- `pose_error_mm/<model>`: position error against the measurements per pose [mm] (Fig. 8),
  on `pose` (calibration poses first, then validation)
- `convergence_bars/<model>/log10_cost`: log10 cost per iteration as a bar chart
- `parameters/<model>/identified_minus_true_1e-3`: identified minus true parameter values
  [1e-3 m, 1e-3 rad], true = the identifiable combination of the testbed's errors

table5: `parameters/identified_minus_true_mm_deg`, `parameters/std_mm_deg` (with legends),
`convergence/parallelogram_compliance/...`, `summary`.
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
    joint_radius: float | None = None,
) -> None:
    """The robot at each pose on the `pose` timeline: frame origins joined in chain order
    (the upper arm as its own strip from the frame before the crank), and frame axes;
    with `joint_radius`, the frame origins as spheres too (`{path}/joints`)."""
    n = next(iter(frames.values())).shape[0]
    for i in range(n):
        rec.set_time("pose", sequence=i)
        chain = np.array([frames[k][i, :3, 3] for k in order])
        strips = [chain]
        if upper_arm is not None and upper_arm in frames:
            strips.append(np.array([frames[order[1]][i, :3, 3], frames[upper_arm][i, :3, 3]]))
        rec.log(f"{path}/links", rr.LineStrips3D(strips, radii=0.02, colors=[(170, 170, 180)]))
        origins = np.array([frames[k][i, :3, 3] for k in order])
        if joint_radius is not None:
            rec.log(
                f"{path}/joints",
                rr.Points3D(origins, radii=joint_radius, colors=[(90, 90, 100)]),
            )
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


# Colours of the models in every view (nominal grey; the paper's four; gravity beyond it).
MODEL_COLORS: dict[str, tuple[int, int, int]] = {
    "nominal": (150, 150, 150),
    "serial": (230, 85, 13),
    "parallelogram": (49, 130, 189),
    "serial+compliance": (253, 174, 107),
    "parallelogram+compliance": (49, 163, 84),
    "parallelogram+gravity": (117, 107, 177),
}


def entity_name(model: str) -> str:
    """A model name as an entity path part: `serial+compliance` -> `serial_compliance`."""
    return model.replace("+", "_")


def model_color(model: str) -> tuple[int, int, int]:
    return MODEL_COLORS.get(model, (200, 200, 0))


def magnification(mean_length: float, target: float = 0.1) -> int:
    """A round factor (1, 2, 5 x 10^k) that draws an error of `mean_length` [m] about
    `target` [m] long."""
    if not mean_length > 0:
        return 1
    raw = target / mean_length
    k = 10 ** np.floor(np.log10(raw))
    for m in (5, 2, 1):
        if m * k <= raw:
            return max(int(m * k), 1)
    return max(int(k), 1)


def log_points(
    rec: rr.RecordingStream,
    path: str,
    positions: np.ndarray,
    color: Sequence[int],
    radius: float = 0.01,
    labels: Sequence[str] | None = None,
) -> None:
    """Static points (N, 3) [m], e.g. the probe positions of all poses."""
    rec.log(
        path,
        rr.Points3D(positions, radii=radius, colors=[tuple(color)], labels=labels),
        static=True,
    )


def log_error_vectors(
    rec: rr.RecordingStream,
    path: str,
    origins: np.ndarray,
    vectors: np.ndarray,
    color: Sequence[int],
    target: float = 0.1,
) -> str:
    """Static arrows from `origins` (N, 3) along `vectors` (N, 3) [m] magnified by a round factor
    that makes the mean arrow about `target` long; logs under `{path}/x{factor}` and returns
    that entity path."""
    scale = magnification(float(np.mean(np.linalg.norm(vectors, axis=1))), target)
    entity = f"{path}/x{scale}"
    rec.log(
        entity,
        rr.Arrows3D(origins=origins, vectors=vectors * scale, colors=[tuple(color)], radii=0.006),
        static=True,
    )
    return entity


def log_per_pose(
    rec: rr.RecordingStream, path: str, values: np.ndarray, name: str, color: Sequence[int]
) -> None:
    """One scalar per pose (e.g. the position error [mm], Fig. 8) on the `pose` timeline."""
    values = np.asarray(values, dtype=float)
    rec.log(path, rr.SeriesLines(names=name, colors=[tuple(color)], widths=2.0), static=True)
    rec.send_columns(
        path,
        indexes=[rr.TimeColumn("pose", sequence=np.arange(values.size))],
        columns=rr.Scalars.columns(scalars=values),
    )


def log_series_style(rec: rr.RecordingStream, path: str, name: str, color: Sequence[int]) -> None:
    """Legend name and colour of a scalar series."""
    rec.log(path, rr.SeriesLines(names=name, colors=[tuple(color)], widths=2.0), static=True)


def log_convergence_bars(
    rec: rr.RecordingStream, path: str, history: Sequence[Iteration], color: Sequence[int]
) -> None:
    """log10 of the Gauss-Newton cost per iteration as a static bar chart (bar k = iteration
    k), readable whatever timeline the viewer shows."""
    values = np.log10(np.maximum([h.cost for h in history], 1e-300))
    rec.log(path, rr.BarChart(values, color=tuple(color)), static=True)

"""Logging helpers for the rerun recordings of experiments.

Entity paths (documented in docs/experiments.md). `<model>` is the model name with `+` as `_`
(`nominal`, `serial`, `parallelogram`, `serial_compliance`, `parallelogram_compliance`,
`parallelogram_gravity`). All 3D entities are in the robot's base frame [m], z up.

table3, fig5, table5:
- `robot/true/geometry/<kind>` (table3): the Table III robot drawn from the testbed's MJCF
  geometry (built with Table III's errors, gravity off), one row per pose on `pose` (pose 0
  also on `iteration`, so switching timelines does not blank it); `robot/flange_positions`
  the flange of every configuration, `robot/legend` its labelled dot; `legend/colours`
- `convergence/<model>/log10_cost`, `.../log10_mean_position_mm`: Gauss-Newton, one row per
  iteration (the start and each accepted step) on the `iteration` timeline
- `parameters/<what>`: bar charts over parameters, with `parameters/<what>_legend` (markdown:
  bar index, parameter name, value)
- `summary`: the run's summary.md as a markdown document

table4 (static unless said; only `pose` is a timeline, so no view blanks on another):
- `robot/geometry/<kind>` (capsules, cylinders, boxes, spheres): the true robot drawn from its
  MJCF's visual geoms at each equilibrium, on `pose`
- `tracker`: the laser tracker (labelled); `tracker/line_of_sight`: its beam to the current
  pose's probe, on `pose`
- `probe/measured`, `probe/true`: the probe positions of all poses, as the tracker measured
  them and without noise; `probe/predicted/<model>`: those the model predicts
- `error_vectors/<model>/x<k>`: arrows from the true to the predicted probe position,
  magnified k times, one k for every model (`common_magnification`)
- `legend/points/<model>`: labelled dots, one per colour of that model's 3D tab;
  `legend/scale_bar`: 1 mm of error at the arrows' scale; `legend/colours`: markdown legend
- `pose_error_mm/<model>`: position error against the measurements per pose [mm] (Fig. 8),
  on `pose` (calibration poses first, then validation)
- `error_distribution/<model>/before_nominal`, `.../after`: histograms of the validation
  errors against the truth on a log10 [mm] axis
- `convergence/<model>/log10_cost`, `.../log10_mean_position_mm`: bar charts over the
  iteration number, the models side by side
- `parameters/<model>/identified_minus_true/<group>` (lengths [mm], angles [deg], compliance
  [µrad]): identified minus true, true = the identifiable combination of the testbed's
  errors; `.../table`: markdown naming every bar

targets (static): `measured/smr3/<target>` the three SMRs' measured points, each target its own
colour; `tracker`; `legend/points` a labelled dot per colour of the 3D view;
`held_out_position_mm/<campaign>` (`smr1`, `smr3`, `probe6dof`) one bar chart, x = the model's
number, the campaigns side by side; `legend/colours`; `summary`.

compensation: `robot/geometry/<kind>` the true robot at each target's nominal joints, on
`pose`; `tracker` (labelled); `targets`; `reached/<model>` where the testbed went;
`compensation_error/<model>/x<k>` arrows target -> reached, one k for every model;
`target_error_mm/<model>` per target on `pose`; `legend/points/<model>`, `legend/scale_bar`,
`legend/colours`; `summary`.

iso9283 (static): `robot/geometry/<kind>` the robot at P1; `tracker`; `cube/edges`,
`cube/diagonal_plane`, `cube/poses` (P1-P5 labelled); `attained/<model>` every cycle's attained
position and `ap_vectors/<model>/x<k>` command -> barycentre, both with the deviation from the
command magnified k times (one k for every model); `legend/points`, `legend/scale_bar`,
`legend/colours`; `summary`.

pose-selection: `curves/<fit>/<method>`, `curves/noise_only/<method|bound>` as bar charts over
K (a real axis); `configurations/robot_<seed>/...`; `legend/colours`; `summary`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt
import rerun as rr

from calib.fit.gauss_newton import Iteration


class RunRecording(rr.RecordingStream):
    """A run's recording stream, whose blueprints leave no stream of their own behind.

    rerun 0.41's `send_blueprint` logs the blueprint to a new blueprint stream with an
    in-memory sink, and that sink's storage refers back to the stream: a cycle that
    release_recordings cannot free (2 threads left per blueprint sent). Here the blueprint
    stream is disconnected once its blueprint is sent, which breaks the cycle."""

    def send_blueprint(
        self, blueprint: Any, *, make_active: bool = True, make_default: bool = True
    ) -> None:
        import rerun_bindings

        application_id = rr.get_application_id(recording=self)
        if application_id is None:  # a disabled stream (RERUN=off): nothing to send it to
            return
        stream = rr.RecordingStream._from_native(
            rerun_bindings.new_blueprint(
                application_id=application_id,
                make_default=False,
                make_thread_default=False,
                default_enabled=True,
            )
        )
        try:
            stream.set_time("blueprint", sequence=0)
            blueprint.to_blueprint()._log_to_stream(stream)
            storage = stream.memory_recording().storage
            rerun_bindings.send_blueprint(
                storage, make_active, make_default, recording=self.to_native()
            )
        finally:
            stream.disconnect()


def release_recordings() -> None:
    """Free the recording streams (and their blueprints) that nothing refers to any more.

    rerun's Python bindings keep every stream they made until the process ends (rerun issue
    2116), each with a batcher thread and a forwarding thread, and only `rr.init` frees the
    orphaned ones: a table4 run's data stream and the blueprint stream it sent were 4 threads
    left per run (38 in a sweep worker after 8 tasks). Call it once the run has flushed and
    disconnected its stream and dropped every reference to it (a blueprint's stream is freed
    only when sent through RunRecording). rerun's sweep also clears the global recording; one
    this process had set is set again.

    A process forked from one that had streams (a sweep worker forked from a process that had
    recorded) holds copies of them without their threads, which rerun cannot flush ("Fork
    detected during flush"): nothing can be freed there, and the run goes on (its own file is
    complete: flushed and disconnected before). testbed.sweep.local_cluster releases the
    parent's streams before it forks its workers, so that they inherit none it could free."""
    import rerun_bindings

    kept = rr.get_global_data_recording()
    try:
        rerun_bindings.flush_and_cleanup_orphaned_recordings()
    except RuntimeError as exc:
        if "fork" not in str(exc).lower():
            raise
    finally:
        if kept is not None:
            rr.set_global_data_recording(kept)


def _set_pose_time(rec: rr.RecordingStream, i: int, also_on: Sequence[str]) -> None:
    rec.set_time("pose", sequence=i)
    for t in also_on:
        if i == 0:
            rec.set_time(t, sequence=0)
        else:
            rec.disable_timeline(t)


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
    also_on: Sequence[str] = (),
) -> None:
    """The robot at each pose on the `pose` timeline: frame origins joined in chain order
    (the upper arm as its own strip from the frame before the crank), and frame axes;
    with `joint_radius`, the frame origins as spheres too (`{path}/joints`). The first pose
    is also logged at 0 on each timeline of `also_on`, so that switching the viewer to one of
    them shows the robot instead of blanking it."""
    n = next(iter(frames.values())).shape[0]
    for i in range(n):
        _set_pose_time(rec, i, also_on)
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


TRACKER_COLOR = (255, 200, 0)  # the laser tracker in every 3D view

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
    scale: int | None = None,
) -> str:
    """Static arrows from `origins` (N, 3) along `vectors` (N, 3) [m] magnified by `scale`
    (default: a round factor that makes the mean arrow about `target` long; pass one factor,
    `common_magnification`, to compare models); logs under `{path}/x{factor}` and returns
    that entity path."""
    if scale is None:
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


# ---------------------------------------------------------------------------- the robot's geometry

_MJ_KINDS = {"capsules": 3, "cylinders": 5, "spheres": 2, "boxes": 6, "ellipsoids": 4}


def robot_colors(model: mujoco.MjModel) -> list[tuple[int, int, int]]:
    """The distinct RGB colours of the geoms `log_mujoco_robot` draws, for a legend."""
    rgb = np.clip(model.geom_rgba[visual_geoms(model), :3] * 255, 0, 255).astype(int)
    return sorted({(int(r), int(g), int(b)) for r, g, b in rgb})


def visual_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Indices of the geoms drawn: those that collide with nothing (the MJCF's visual class),
    or every geom if the model has none of those; only the kinds `log_mujoco_robot` draws."""
    visual = np.flatnonzero((model.geom_contype == 0) & (model.geom_conaffinity == 0))
    ids = visual if visual.size else np.arange(model.ngeom)
    return np.array([i for i in ids if int(model.geom_type[i]) in _MJ_KINDS.values()], dtype=int)


def _xyzw(mats: np.ndarray) -> np.ndarray:
    """(N, 9) rotation matrices (MuJoCo's row-major xmat) as (N, 4) quaternions x, y, z, w."""
    out = np.empty((len(mats), 4))
    q = np.empty(4)
    for i, m in enumerate(mats):
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(m, dtype=float))
        out[i] = (q[1], q[2], q[3], q[0])
    return out


def geom_archetypes(
    model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray
) -> dict[str, Any]:
    """The geoms at the pose in `data` (after mj_kinematics) as rerun archetypes by kind,
    in the world frame, in the MJCF's own sizes and colours. A MuJoCo capsule or cylinder is
    centred on its position with half-length size[1] along its z axis; rerun's capsule runs
    from its origin along +z, so it starts one half-length back."""
    out: dict[str, Any] = {}
    for kind, code in _MJ_KINDS.items():
        ids = geoms[model.geom_type[geoms] == code]
        if ids.size == 0:
            continue
        pos, mat = data.geom_xpos[ids], data.geom_xmat[ids]
        quat = _xyzw(mat)
        size = model.geom_size[ids]
        colors = np.clip(model.geom_rgba[ids] * 255, 0, 255).astype(np.uint8)
        if kind == "capsules":
            axis = mat.reshape(-1, 3, 3)[:, :, 2]
            out[kind] = rr.Capsules3D(
                lengths=2 * size[:, 1],
                radii=size[:, 0],
                translations=pos - axis * size[:, 1:2],
                quaternions=quat,
                colors=colors,
                fill_mode="solid",
            )
        elif kind == "cylinders":
            out[kind] = rr.Cylinders3D(
                lengths=2 * size[:, 1],
                radii=size[:, 0],
                centers=pos,
                quaternions=quat,
                colors=colors,
                fill_mode="solid",
            )
        elif kind == "spheres":
            out[kind] = rr.Ellipsoids3D(
                half_sizes=np.repeat(size[:, :1], 3, axis=1),
                centers=pos,
                colors=colors,
                fill_mode="solid",
            )
        else:  # boxes, ellipsoids: size is the half extent
            arche = rr.Boxes3D if kind == "boxes" else rr.Ellipsoids3D
            out[kind] = arche(
                half_sizes=size, centers=pos, quaternions=quat, colors=colors, fill_mode="solid"
            )
    return out


def log_mujoco_robot(
    rec: rr.RecordingStream,
    path: str,
    model: mujoco.MjModel,
    qpos: np.ndarray,
    also_on: Sequence[str] = (),
) -> None:
    """The robot drawn from its MJCF's own geoms at each row of `qpos` (N, nq) on the `pose`
    timeline: `{path}/<kind>` for kind in capsules, cylinders, spheres, boxes, ellipsoids
    (those the model has). `also_on`: as in `log_robot`."""
    data = mujoco.MjData(model)
    geoms = visual_geoms(model)
    for i, row in enumerate(np.atleast_2d(qpos)):
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        _set_pose_time(rec, i, also_on)
        for kind, arche in geom_archetypes(model, data, geoms).items():
            rec.log(f"{path}/{kind}", arche)
    rec.reset_time()


# ---------------------------------------------------------------------------- legends and scales


def common_magnification(
    vectors: dict[str, np.ndarray], target: float = 0.1, exclude: Sequence[str] = ("nominal",)
) -> int:
    """One round factor for the error arrows of every model: the one that draws the largest
    mean error among the models not in `exclude` about `target` [m] long. The same factor in
    every tab, so a model half as wrong draws arrows half as long."""
    means = [
        float(np.mean(np.linalg.norm(v, axis=1)))
        for name, v in vectors.items()
        if name not in exclude and len(v)
    ]
    if not means:
        means = [float(np.mean(np.linalg.norm(v, axis=1))) for v in vectors.values() if len(v)]
    return magnification(max(means, default=0.0), target)


def log_scale_bar(
    rec: rr.RecordingStream, path: str, origin: npt.ArrayLike, scale: int, length_mm: float = 1.0
) -> None:
    """A labelled arrow in the 3D scene: what `length_mm` of error looks like at magnification
    `scale` (static)."""
    length = length_mm * 1e-3 * scale
    rec.log(
        path,
        rr.Arrows3D(
            origins=[np.asarray(origin, dtype=float)],
            vectors=[(0.0, 0.0, length)],
            colors=[(255, 255, 255)],
            radii=0.01,
            labels=[f"{length_mm:g} mm error, drawn x{scale} = {length * 100:.3g} cm"],
            show_labels=True,
        ),
        static=True,
    )


def log_legend_points(
    rec: rr.RecordingStream,
    path: str,
    origin: npt.ArrayLike,
    entries: Sequence[tuple[str, Sequence[int]]],
    step: float = 0.35,
    radius: float = 0.06,
) -> None:
    """A column of labelled dots of `radius` [m] in the 3D scene, one per (label, colour),
    going down from `origin` [m] (static): a legend that stays with the 3D view."""
    o = np.asarray(origin, dtype=float)
    rec.log(
        path,
        rr.Points3D(
            [o - [0.0, 0.0, step * i] for i in range(len(entries))],
            radii=radius,
            colors=[tuple(c) for _, c in entries],
            labels=[label for label, _ in entries],
            show_labels=True,
        ),
        static=True,
    )


COLOR_NAMES: dict[tuple[int, int, int], str] = {
    (150, 150, 150): "grey",
    (230, 85, 13): "orange",
    (49, 130, 189): "blue",
    (253, 174, 107): "light orange",
    (49, 163, 84): "green",
    (117, 107, 177): "purple",
    (255, 255, 255): "white",
    (0, 0, 0): "black",
    (255, 80, 200): "pink",
    (255, 200, 0): "yellow",
}


def legend_markdown(title: str, entries: Sequence[tuple[str, Sequence[int], str]]) -> str:
    """A markdown legend: one row per (what, colour, note), naming each colour in words and
    giving its RGB."""
    lines = [f"## {title}", "", "| colour | what | |", "|---|---|---|"]
    for what, color, note in entries:
        rgb = tuple(int(c) for c in color)
        name = COLOR_NAMES.get(rgb, "")  # type: ignore[arg-type]
        lines.append(f"| {name} `{rgb[0]},{rgb[1]},{rgb[2]}` | {what} | {note} |")
    return "\n".join(lines)


def frame_scene(
    points: np.ndarray, tracker: np.ndarray, distance: float = 0.6
) -> dict[str, np.ndarray]:
    """A camera that frames the robot's base, every probe position and the tracker: looking at
    the middle of their bounding box, from the side of the base-tracker line, back far enough
    for the box to fit (`distance` box diagonals; more for a narrow view); and a corner of the
    box for the 3D legend."""
    pts = np.vstack([points, np.zeros((1, 3))])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    d = np.array([tracker[0], tracker[1], 0.0])
    d = d / (np.linalg.norm(d) or 1.0)
    side = np.array([d[1], -d[0], 0.0])
    extent = float(np.linalg.norm(hi - lo))
    position = centre + extent * distance * (side + 0.4 * np.array([0.0, 0.0, 1.0]))
    legend_at = centre - 0.5 * (hi - lo)[0] * d + np.array([0.0, 0.0, hi[2] - centre[2]])
    step = np.array(0.045 * extent)
    return {"position": position, "target": centre, "legend_at": legend_at, "step": step}


# ---------------------------------------------------------------------------- parameters

UNIT_GROUPS: dict[str, tuple[float, str]] = {
    "lengths": (1e3, "mm"),
    "angles": (math.degrees(1.0), "deg"),
    "compliance": (1e6, "µrad"),
    "other": (1.0, "SI"),
}


def unit_group(name: str) -> str:
    """Which unit a parameter is shown in, from calib's naming: `a_*`, `b_*`, `d_*` lengths;
    `alpha_*`, `beta_*`, `theta_*` angles; `G<k>` the compliance gains (joint deflection
    amplitudes [rad]); anything else (e.g. gravity mass moments) `other`, in SI."""
    kind = name.split("_")[0]
    if kind in ("a", "b", "d"):
        return "lengths"
    if kind in ("alpha", "beta", "theta"):
        return "angles"
    if name[:1] == "G" and name[1:].isdigit():
        return "compliance"
    return "other"


def _bar(value: float, largest: float, width: int = 20) -> str:
    n = 0 if largest <= 0 else round(abs(value) / largest * width)
    return ("−" if value < 0 else "+") + "█" * n


def log_parameter_bars(
    rec: rr.RecordingStream,
    path: str,
    names: Sequence[str],
    values_si: np.ndarray,
    what: str,
    color: Sequence[int] | None = None,
) -> list[str]:
    """Parameters grouped by unit: `{path}/<group>` a bar chart in that group's unit (bars in
    the order of the table), and `{path}/table` a markdown table naming every bar with its
    unit, value and a text bar scaled within its group (all static). Returns the groups
    logged, in order."""
    values_si = np.asarray(values_si, dtype=float)
    groups = [g for g in UNIT_GROUPS if any(unit_group(n) == g for n in names)]
    lines = [f"## {what}", ""]
    for g in groups:
        scale, unit = UNIT_GROUPS[g]
        idx = [i for i, n in enumerate(names) if unit_group(n) == g]
        vals = values_si[idx] * scale
        rec.log(
            f"{path}/{g}",
            rr.BarChart(vals, color=None if color is None else tuple(color)),
            static=True,
        )
        largest = float(np.max(np.abs(vals))) if vals.size else 0.0
        lines += [f"### {g} [{unit}]", "", "| bar | parameter | value | |", "|---:|---|---:|---|"]
        lines += [
            f"| {k} | `{names[i]}` | {v:+.4f} | `{_bar(v, largest)}` |"
            for k, (i, v) in enumerate(zip(idx, vals))
        ]
        lines.append("")
    log_markdown(rec, f"{path}/table", "\n".join(lines))
    return groups


# ---------------------------------------------------------------------------- distributions


def error_bins(values_mm: Sequence[np.ndarray], per_decade: int = 5) -> np.ndarray:
    """Bin edges in log10(mm) covering every value in `values_mm` (whole decades, at least
    one), `per_decade` bins per decade."""
    allv = np.concatenate([np.asarray(v, dtype=float).ravel() for v in values_mm])
    allv = allv[np.isfinite(allv) & (allv > 0)]
    if allv.size == 0:
        return np.linspace(-3.0, 0.0, 3 * per_decade + 1)
    lo, hi = np.floor(np.log10(allv.min())), np.ceil(np.log10(allv.max()))
    hi = max(hi, lo + 1)
    return np.linspace(lo, hi, round(float(hi - lo) * per_decade) + 1)


def log_error_histogram(
    rec: rr.RecordingStream,
    series: Mapping[str, tuple[np.ndarray, Sequence[int]]],
    edges: np.ndarray,
) -> None:
    """Static histograms of errors [mm] on a log10 axis (bin centres as abscissa), one bar
    chart per `series` entry (entity path -> (values, colour)), side by side within each bin
    so that neither hides the other. Heights are fractions of that series' values."""
    centres = 0.5 * (edges[1:] + edges[:-1])
    width = float(edges[1] - edges[0])
    k = len(series)
    for j, (path, (values, color)) in enumerate(series.items()):
        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v) & (v > 0)]
        counts, _ = np.histogram(np.log10(v), bins=edges)
        shift = (j - (k - 1) / 2) * width / k
        rec.log(
            path,
            rr.BarChart(
                counts / max(len(v), 1),
                abscissa=centres + shift,
                widths=np.full(centres.size, width / k * 0.9),
                color=tuple(color),
            ),
            static=True,
        )


def log_grouped_bars(
    rec: rr.RecordingStream,
    series: Mapping[str, tuple[npt.ArrayLike, npt.ArrayLike, Sequence[int]]],
    spacing: float,
) -> None:
    """Static bar charts over a real x axis (K configurations, iterations): one chart per
    `series` entry (entity path -> (x, values, colour)), the series side by side around each
    x within `spacing` (the smallest gap between x values). NaN values are left out."""
    k = len(series)
    for j, (path, (x, values, color)) in enumerate(series.items()):
        xs, v = np.asarray(x, dtype=float), np.asarray(values, dtype=float)
        ok = np.isfinite(v)
        shift = (j - (k - 1) / 2) * spacing / k
        rec.log(
            path,
            rr.BarChart(
                v[ok],
                abscissa=xs[ok] + shift,
                widths=np.full(int(ok.sum()), spacing / k * 0.9),
                color=tuple(color),
            ),
            static=True,
        )


def convergence_series(history: Sequence[Iteration]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """log10 of the cost and of the mean position residual [mm] per Gauss-Newton iteration
    (the start is 0): name -> (iterations, values)."""
    it = np.array([h.iteration for h in history], dtype=float)
    return {
        "log10_cost": (it, np.log10(np.maximum([h.cost for h in history], 1e-300))),
        "log10_mean_position_mm": (
            it,
            np.log10(np.maximum([h.mean_position * 1e3 for h in history], 1e-300)),
        ),
    }

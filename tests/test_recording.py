"""Issue 15: what the table4 recording shows, read back from the .rrd (rerun's RrdReader):
one arrow scale for all models, a label for every colour, parameters by name and unit,
before/after error distributions, the robot in its MJCF's geometry; and the targets
recording's labelled points and grouped chart. Rendering is not tested
here (scripts/screenshot_rrd.py does that by eye)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

from calib.fit.models import make_model
from calib.robot.description import load_robot
from testbed.experiments import run_experiment
from testbed.experiments.campaign import campaign, model_names
from testbed.recording import entity_name, log_grouped_bars


def _static(path: Path) -> dict[str, dict[str, Any]]:
    """entity path -> {component column: first row's value} of the static chunks, and
    `{path}@pose0` for the first row of the `pose` timeline."""
    out: dict[str, dict[str, Any]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        key = chunk.entity_path
        if "pose" in chunk.timeline_names:
            poses = batch.column("pose").to_pylist()
            if 0 not in poses:
                continue
            row = poses.index(0)
            key += "@pose0"
        elif chunk.timeline_names:
            continue
        else:
            row = 0
        out.setdefault(key, {}).update(
            {n: batch.column(n)[row].as_py() for n in batch.schema.names if ":" in n}
        )
    return out


def _tensor(entry: dict[str, Any], field: str) -> np.ndarray:
    """A BarChart's values or abscissa (one tensor per row) as an array."""
    return np.asarray(entry[f"BarChart:{field}"][0]["buffer"], dtype=float)


def _bars(entry: dict[str, Any]) -> np.ndarray:
    return _tensor(entry, "values")


@pytest.fixture(scope="module")
def run(table4_run: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """table4's recording and results (conftest's one run of the suite)."""
    return _static(table4_run / "recording.rrd"), json.loads(
        (table4_run / "results.json").read_text()
    )


def test_one_arrow_scale_across_models(run) -> None:
    """Catches: each model's arrows magnified to the same length (the old per-model scale,
    which made every model look equally wrong), and a scale bar or legend stating another
    factor than the arrows use. Oracle: results.json's validation errors against the truth."""
    ents, res = run
    scales = {}
    for name in ("nominal", *model_names()):
        [path] = [p for p in ents if p.startswith(f"/error_vectors/{entity_name(name)}/x")]
        scales[name] = int(path.rsplit("/x", 1)[1])
        vec = np.asarray(ents[path]["Arrows3D:vectors"], dtype=float)
        n_cal = res["poses"]["calibration"]
        mean_mm = np.linalg.norm(vec[n_cal:], axis=1).mean() / scales[name] * 1e3
        expected = res["validation_true"][name]["position_mm"]["mean"]
        assert mean_mm == pytest.approx(expected, rel=1e-6), name
    assert len(set(scales.values())) == 1, scales
    k = scales["nominal"]
    assert f"x{k}" in ents["/legend/scale_bar"]["Arrows3D:labels"][0]
    bar = np.asarray(ents["/legend/scale_bar"]["Arrows3D:vectors"], dtype=float)
    assert np.linalg.norm(bar) == pytest.approx(1e-3 * k)  # 1 mm drawn at the same scale
    assert f"x{k}" in ents["/legend/colours"]["TextDocument:text"][0]


def _colour(entry: dict[str, Any], archetype: str) -> int:
    return int(entry[f"{archetype}:colors"][0])


def test_every_colour_in_a_3d_tab_has_a_label(run) -> None:
    """Catches: a colour drawn in a model's 3D tab (measured, true, predicted probes, the
    tracker) with no labelled entry of that colour in its legend, or labels hidden."""
    ents, _ = run
    shown = {
        "/probe/measured": "Points3D",
        "/probe/true": "Points3D",
        "/tracker": "Points3D",
    }
    for name in ("nominal", *model_names()):
        e = entity_name(name)
        legend = ents[f"/legend/points/{e}"]
        labels, colours = legend["Points3D:labels"], [int(c) for c in legend["Points3D:colors"]]
        assert len(labels) == len(colours) and legend["Points3D:show_labels"][0] is True
        drawn = {p: a for p, a in shown.items()} | {f"/probe/predicted/{e}": "Points3D"}
        for path, arche in drawn.items():
            assert _colour(ents[path], arche) in colours, (name, path)
        assert any(name in lab for lab in labels)
        assert name in ents["/legend/colours"]["TextDocument:text"][0]


def test_parameter_bars_are_named_and_in_their_units(run) -> None:
    """Catches: bars without names (the old 0-36 index with a cut-off list), a unit group
    mixing mm and degrees, or a wrong unit factor. Oracle: Table V's rows in results.json
    (identified and true, mm and degrees, computed by the experiment's own table code)."""
    ents, res = run
    robot = load_robot()
    for name in model_names():
        e = entity_name(name)
        table = ents[f"/parameters/{e}/identified_minus_true/table"]["TextDocument:text"][0]
        sections = dict(re.findall(r"### (\w+) \[[^\]]+\]\n\n(.*?)(?:\n\n|$)", table, re.S))
        geometric = [p for p in make_model(name, robot).parameters if not p.startswith("K")]
        named = re.findall(r"\| `([A-Za-z0-9_]+)` \|", table)
        assert sorted(named) == sorted(geometric), name
        for group, body in sections.items():
            rows = re.findall(r"\| \d+ \| `([A-Za-z0-9_]+)` \| ([-+0-9.]+) \|", body)
            bars = _bars(ents[f"/parameters/{e}/identified_minus_true/{group}"])
            assert len(rows) == bars.size, (name, group)
            np.testing.assert_allclose([float(v) for _, v in rows], bars, atol=1e-4)
    e4 = entity_name("parallelogram+compliance")
    table = ents[f"/parameters/{e4}/identified_minus_true/table"]["TextDocument:text"][0]
    values = {n: float(v) for n, v in re.findall(r"\| `(\w+)` \| ([-+0-9.]+) \|", table)}
    for row in res["table5"]:
        if row["identified"] is None or row["true"] is None:
            continue
        assert values[row["parameter"]] == pytest.approx(
            row["identified"] - row["true"], abs=1e-4
        ), row["parameter"]
    assert "a_2" in values and "### lengths [mm]" in table and "### angles [deg]" in table


def test_error_distributions_hold_every_validation_pose(run) -> None:
    """Catches: bins that miss part of the errors (the fractions then sum below 1), before
    and after swapped, or after-calibration errors not below the nominal ones."""
    ents, res = run
    n_val = res["poses"]["validation"]
    for name in model_names():
        e = entity_name(name)
        parts = {p: ents[f"/error_distribution/{e}/{p}"] for p in ("before_nominal", "after")}
        centre = {}
        for p, entry in parts.items():
            frac = _bars(entry)
            assert frac.sum() == pytest.approx(1.0)
            np.testing.assert_allclose(frac * n_val, np.round(frac * n_val), atol=1e-9)
            x = _tensor(entry, "abscissa")
            centre[p] = float(np.sum(frac * x))
        after_mm = 10 ** centre["after"]
        before_mm = 10 ** centre["before_nominal"]
        assert after_mm < before_mm
        # the log-mean of the histogram sits within a factor 3 of the mean error
        assert 1 / 3 < after_mm / res["validation_true"][name]["position_mm"]["mean"] < 3, name


def test_robot_is_drawn_from_the_mjcf_geoms() -> None:
    """Catches: capsules placed at their centre instead of one end (rerun's capsule starts at
    its origin), quaternions in MuJoCo's w-first order, or geoms left out. Oracle: MuJoCo's
    own geom_xpos / geom_xmat / geom_size at the same configuration."""
    import rerun as rr

    from testbed.recording import geom_archetypes, visual_geoms

    camp = campaign(0, n_calibration=3, n_validation=0)
    model = camp.sim.true.model
    data = mujoco.MjData(model)
    data.qpos[:] = camp.sim.equilibrium.qpos[1]
    mujoco.mj_kinematics(model, data)
    geoms = visual_geoms(model)
    caps = geoms[model.geom_type[geoms] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    assert caps.size >= 5 and all(
        model.geom_contype[i] == 0 and model.geom_group[i] != 3 for i in caps
    )
    arche = geom_archetypes(model, data, geoms)["capsules"]
    assert isinstance(arche, rr.Capsules3D)
    batch = {c.component_descriptor().component: c for c in arche.as_component_batches()}
    start = np.asarray(batch["Capsules3D:translations"].as_arrow_array().to_pylist())
    quat = np.asarray(batch["Capsules3D:quaternions"].as_arrow_array().to_pylist())
    length = np.asarray(batch["Capsules3D:lengths"].as_arrow_array().to_pylist())
    axis = Rotation.from_quat(quat).apply([0.0, 0.0, 1.0])  # scipy: x, y, z, w like rerun
    # rerun stores float32: about 1e-7 m at 1 m
    np.testing.assert_allclose(start + axis * length[:, None] / 2, data.geom_xpos[caps], atol=1e-6)
    np.testing.assert_allclose(axis, data.geom_xmat[caps].reshape(-1, 3, 3)[:, :, 2], atol=1e-6)
    np.testing.assert_allclose(length, 2 * model.geom_size[caps, 1], rtol=1e-6)
    assert math.isfinite(float(start.sum()))


def test_grouped_bars_put_each_series_on_the_real_x_axis(tmp_path: Path) -> None:
    """Catches: K plotted as a bar index (0, 1, 2 ...) instead of its value, series drawn
    on top of each other, or NaN values logged (rerun would draw them as missing bars)."""
    import rerun as rr

    rec = rr.RecordingStream("test_grouped_bars")
    rec.save(str(tmp_path / "r.rrd"))
    ks = [10, 15, 20, 30]
    log_grouped_bars(
        rec,
        {
            "curves/a": (ks, [1.0, 2.0, float("nan"), 4.0], (1, 2, 3)),
            "curves/b": (ks, [5.0, 6.0, 7.0, 8.0], (4, 5, 6)),
        },
        spacing=5.0,
    )
    rec.flush()
    rec.disconnect()
    ents = _static(tmp_path / "r.rrd")
    xa = _tensor(ents["/curves/a"], "abscissa")
    xb = _tensor(ents["/curves/b"], "abscissa")
    np.testing.assert_allclose(xa, [8.75, 13.75, 28.75])
    np.testing.assert_allclose(xb, [11.25, 16.25, 21.25, 31.25])
    np.testing.assert_allclose(_bars(ents["/curves/a"]), [1.0, 2.0, 4.0])


@pytest.fixture(scope="module")
def targets_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], dict[str, Any]]:
    out = run_experiment("targets", seed=0, out=tmp_path_factory.mktemp("tgrec") / "run")
    return _static(out / "recording.rrd"), json.loads((out / "results.json").read_text())


def test_targets_points_have_labelled_legend_and_one_series_per_campaign(targets_run) -> None:
    """Catches: a target's points drawn in a colour no labelled legend dot carries (or two
    targets in one colour), the legend's labels hidden or not naming the target, the chart
    split into one panel per campaign again (bars indexed by model, no campaign series), a
    campaign missing, bars not on the model's number, or a campaign's bars in (nearly) a
    target's colour (campaign `smr3` read as target smr3). Oracle: results.json's held-out
    means and the target names the simulation writes (smr1..smr3)."""
    ents, res = targets_run
    legend = ents["/legend/points"]
    labels = legend["Points3D:labels"]
    colours = [int(c) for c in legend["Points3D:colors"]]
    assert legend["Points3D:show_labels"][0] is True and len(labels) == len(colours)
    drawn = {p: _colour(e, "Points3D") for p, e in ents.items() if p.startswith("/measured/")}
    assert sorted(drawn) == [f"/measured/smr3/smr{k}" for k in (1, 2, 3)]
    assert len(set(drawn.values())) == 3  # each target its own colour
    for path, colour in drawn.items():
        label = labels[colours.index(colour)]
        assert path.rsplit("/", 1)[1] in label, (path, label)
    assert "laser tracker" in labels[colours.index(_colour(ents["/tracker"], "Points3D"))]
    # one label for the tracker (the legend's), and the robot drawn from its MJCF (issue 26)
    assert not ents["/tracker"].get("Points3D:labels")
    assert sum("laser tracker" in str(label) for label in labels) == 1
    assert any(p.startswith("/robot/geometry/") for p in ents)
    chart = {p: e for p, e in ents.items() if p.startswith("/held_out_position_mm/")}
    assert sorted(chart) == sorted(f"/held_out_position_mm/{c}" for c in res["campaigns"])

    def rgb(packed: int) -> np.ndarray:  # rerun packs 0xRRGGBBAA
        return np.array([(packed >> s) & 255 for s in (24, 16, 8)], dtype=float)

    bars = [rgb(int(e["BarChart:color"][0])) for e in chart.values()]
    # far apart in RGB (> 90 of 441), not only unequal: (230, 85, 13) reads as (230, 80, 60)
    assert min(np.linalg.norm(b - rgb(t)) for b in bars for t in drawn.values()) > 90
    models = res["models"]
    for camp_name, c in res["campaigns"].items():
        entry = chart[f"/held_out_position_mm/{camp_name}"]
        expected = [c[m]["validation_true"]["position_mm"]["mean"] for m in models]
        np.testing.assert_allclose(_bars(entry), expected, rtol=1e-6)
        np.testing.assert_allclose(
            np.round(_tensor(entry, "abscissa")), np.arange(1, len(models) + 1)
        )
    text = ents["/legend/colours"]["TextDocument:text"][0]
    assert all(f"{k} {m}" in text for k, m in enumerate(models, 1))


def _pose_rows(path: Path, entity: str) -> int:
    """How many rows `entity` has on the `pose` timeline."""
    return sum(
        c.num_rows
        for c in RrdReader(str(path)).stream().to_chunks()
        if c.entity_path == entity and "pose" in c.timeline_names
    )


def test_compensation_recording_shows_the_tracker_and_the_robot(compensation_run) -> None:
    """Catches: the tracker left out of the compensation recording (it was), drawn in its own
    frame (at the origin) instead of the robot's base frame, or missing from a tab's 3D
    legend; the robot left out or drawn at one pose only instead of at every target; a scale
    bar at another factor than the arrows. Oracles: the campaign's tracker placement
    (`simulate` with the experiment's seed, an independent call) and MuJoCo's own capsule
    count."""
    from testbed.experiments.compensation import N_CALIBRATION, N_TARGETS
    from testbed.recording import TRACKER_COLOR, model_color
    from testbed.simulate import simulate

    rrd = compensation_run / "recording.rrd"
    ents = _static(rrd)
    sim = simulate(n_poses=N_CALIBRATION, seed=0, validation_fraction=0.0)
    tracker = ents["/tracker"]
    np.testing.assert_allclose(
        np.asarray(tracker["Points3D:positions"], float)[0], sim.tracker.position, atol=1e-6
    )
    assert "laser tracker" in tracker["Points3D:labels"][0]
    rgb = _colour(tracker, "Points3D")
    for name in ("nominal", *model_names()):
        legend = ents[f"/legend/points/{entity_name(name)}"]
        colours = [int(c) for c in legend["Points3D:colors"]]
        assert rgb in colours and legend["Points3D:show_labels"][0] is True
        assert "tracker" in legend["Points3D:labels"][colours.index(rgb)]
        own = int.from_bytes(bytes([*model_color(name), 255]), "big")  # rerun's 0xRRGGBBAA
        assert own in colours and own == _colour(ents[f"/reached/{entity_name(name)}"], "Points3D")
    [arrows] = {p.rsplit("/x", 1)[1] for p in ents if p.startswith("/compensation_error/")}
    assert f"x{arrows}" in ents["/legend/scale_bar"]["Arrows3D:labels"][0]
    model = sim.true.model
    caps = ents["/robot/geometry/capsules@pose0"]
    visual = (model.geom_contype == 0) & (model.geom_conaffinity == 0)
    n_caps = int(np.sum(visual & (model.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE)))
    assert len(caps["Capsules3D:lengths"]) == n_caps
    assert _pose_rows(rrd, "/robot/geometry/capsules") == N_TARGETS
    assert tuple(rgb.to_bytes(4, "big")[:3]) == TRACKER_COLOR


@pytest.fixture(scope="module")
def table3_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return run_experiment("table3", seed=0, out=tmp_path_factory.mktemp("t3") / "run")


def test_table3_draws_the_table3_robot_from_its_mjcf(table3_run) -> None:
    """Catches: the stick figure kept (`robot/true/links`), the nominal robot drawn instead of
    the one with Table III's errors (the base capsules move by about a millimetre), the robot
    at another configuration than pose 0, or not at every pose. Oracle: MuJoCo's geom_xpos /
    geom_xmat of the testbed built with Table III's errors, gravity off, at the configuration
    table3 fits (its flange checked against calib's kinematic truth to 0.1 mm first)."""
    from testbed import paper
    from testbed.equilibrium import solve_equilibrium
    from testbed.experiments.paper_sim import N_POSES, table3_fit
    from testbed.model import physics_for
    from testbed.model_build import build_true_robot

    rrd = table3_run / "recording.rrd"
    ents = _static(rrd)
    assert not any(p.startswith("/robot/true/links") for p in ents)
    _, info = table3_fit(0)
    robot = load_robot()
    errors = {k: v * 1e-3 for k, v in paper.TABLE3_INPUT.items()}
    true = build_true_robot(robot, errors, physics_for(robot, gravity=False))
    eq = solve_equilibrium(true, info["q"][:1])
    flange = eq.flange_T[0, :3, 3]
    assert np.linalg.norm(flange - info["truth_poses"][0, :3, 3]) < 1e-4
    model = true.model
    data = mujoco.MjData(model)
    data.qpos[:] = eq.qpos[0]
    mujoco.mj_kinematics(model, data)
    visual = (model.geom_contype == 0) & (model.geom_conaffinity == 0)
    caps = np.flatnonzero(visual & (model.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE))
    entry = ents["/robot/true/geometry/capsules@pose0"]
    start = np.asarray(entry["Capsules3D:translations"], float)
    axis = data.geom_xmat[caps].reshape(-1, 3, 3)[:, :, 2]
    want = data.geom_xpos[caps] - axis * model.geom_size[caps, 1:2]
    np.testing.assert_allclose(start, want, atol=2e-6)
    assert _pose_rows(rrd, "/robot/true/geometry/capsules") == N_POSES
    assert "flange" in ents["/robot/legend"]["Points3D:labels"][0]


@pytest.fixture(scope="module")
def iso_run(iso9283_seed2_run: tuple[Path, dict, dict]) -> tuple[dict[str, Any], dict[str, Any]]:
    """iso9283's recording and results (conftest's one run of the suite, seed 2, which
    test_iso9283 reads too)."""
    out = iso9283_seed2_run[0]
    return _static(out / "recording.rrd"), json.loads((out / "results.json").read_text())


def test_iso9283_recording_draws_ap_at_one_stated_scale(iso_run) -> None:
    """Each model's AP arrows, divided by the scale in their entity path, are the AP of
    results.json pose by pose, starting at P1-P5; the scale bar and the 3D legend state that
    scale; the tracker is drawn, labelled and in the legend. Catches arrows from another
    model's barycentre, a scale per model or one the legend does not state, the clusters
    drawn unmagnified (invisible) or around the wrong pose, the tracker left out."""
    ents, res = iso_run
    poses = np.array(res["cube"]["poses_mm"]) * 1e-3
    scales = set()
    for name, figs in res["models"].items():
        [path] = [p for p in ents if p.startswith(f"/ap_vectors/{entity_name(name)}/x")]
        k = int(path.rsplit("/x", 1)[1])
        scales.add(k)
        e = ents[path]
        np.testing.assert_allclose(np.asarray(e["Arrows3D:origins"], float), poses, atol=1e-6)
        ap = np.linalg.norm(np.asarray(e["Arrows3D:vectors"], float), axis=1) / k * 1e3
        want = [figs[p]["AP_mm"] for p in ("P1", "P2", "P3", "P4", "P5")]
        np.testing.assert_allclose(ap, want, rtol=1e-4, atol=1e-6)
        pts = np.asarray(ents[f"/attained/{entity_name(name)}"]["Points3D:positions"], float)
        spread = np.linalg.norm(pts.reshape(5, -1, 3) - poses[:, None, :], axis=2).max(axis=1)
        assert np.all(spread > 1e-3 * k * 0.01), name  # magnified: RP 0.03 mm x k
    [k] = scales
    assert f"x{k}" in ents["/legend/scale_bar"]["Arrows3D:labels"][0]
    labels = ents["/legend/points"]["Points3D:labels"]
    assert any(f"x{k}" in lab for lab in labels) and any("tracker" in lab for lab in labels)
    assert "laser tracker" in ents["/tracker"]["Points3D:labels"][0]


# ---- review 7: what the table4 recording's entities hold, against each other and results.json


def _timelines(path: Path) -> dict[str, dict[int, dict[str, Any]]]:
    """entity path -> {pose: that row's components} of the chunks on the `pose` timeline."""
    out: dict[str, dict[int, dict[str, Any]]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if "pose" not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        for i, pose in enumerate(batch.column("pose").to_pylist()):
            out.setdefault(chunk.entity_path, {}).setdefault(pose, {}).update(
                {n: batch.column(n)[i].as_py() for n in names}
            )
    return out


@pytest.fixture(scope="module")
def timelines(table4_run: Path) -> dict[str, dict[int, dict[str, Any]]]:
    return _timelines(table4_run / "recording.rrd")


def _positions(entry: dict[str, Any]) -> np.ndarray:
    return np.asarray(entry["Points3D:positions"], dtype=float)


def test_measured_probes_beam_and_arrows_are_in_one_frame(run, timelines) -> None:
    """The measured probes sit by the true ones (the tracker's 0.05 mm noise: all within
    1 mm, in the base frame both); the beam at pose i goes from the tracker to the measured
    probe of pose i; each model's arrows start at the true probe and end, unmagnified, at its
    predicted one. Catches the measured probes left in the tracker's frame (metres away), the
    beam a pose late, arrows from the prediction back to the truth. Oracle: the recorded
    points themselves, each against another entity's."""
    ents, res = run
    measured, true = _positions(ents["/probe/measured"]), _positions(ents["/probe/true"])
    n = res["poses"]["calibration"] + res["poses"]["validation"]
    assert measured.shape == true.shape == (n, 3)
    assert np.linalg.norm(measured - true, axis=1).max() < 1e-3
    tracker = _positions(ents["/tracker"])[0]
    beam = timelines["/tracker/line_of_sight"]
    assert sorted(beam) == list(range(n))
    for i, row in beam.items():
        strip = np.asarray(row["LineStrips3D:strips"][0], dtype=float)
        np.testing.assert_allclose(strip, [tracker, measured[i]], atol=1e-6)
    for name in ("nominal", *model_names()):
        e = entity_name(name)
        [path] = [p for p in ents if p.startswith(f"/error_vectors/{e}/x")]
        k = int(path.rsplit("/x", 1)[1])
        origins = np.asarray(ents[path]["Arrows3D:origins"], dtype=float)
        vectors = np.asarray(ents[path]["Arrows3D:vectors"], dtype=float)
        predicted = _positions(ents[f"/probe/predicted/{e}"])
        np.testing.assert_allclose(origins, true, atol=1e-6)
        np.testing.assert_allclose(origins + vectors / k, predicted, atol=1e-6)


def test_fig8_is_each_poses_error_against_the_measurements_in_mm(run, timelines) -> None:
    """Fig. 8's series of each model: one value a pose, whose means over the calibration and
    the validation poses are results.json's `calibration` and `validation` position means
    (both against the measurements, in mm, as its title says). Catches the series in metres,
    and against the truth (results' validation_true, which differs by the noise). Oracle:
    results.json's statistics, computed by the experiment apart from the recording."""
    _, res = run
    n_cal = res["poses"]["calibration"]
    for name in ("nominal", *model_names()):
        series = timelines[f"/pose_error_mm/{entity_name(name)}"]
        values = np.array([series[i]["Scalars:scalars"][0] for i in sorted(series)])
        assert values.size == n_cal + res["poses"]["validation"], name
        for part, sl in (("calibration", slice(0, n_cal)), ("validation", slice(n_cal, None))):
            want = res[part][name]["position_mm"]["mean"]
            assert values[sl].mean() == pytest.approx(want, rel=1e-5), (name, part)
    # the precondition of telling the two apart: the noise moves the calibrated models' means
    val, true = (res[p]["serial"]["position_mm"]["mean"] for p in ("validation", "validation_true"))
    assert abs(val / true - 1) > 1e-3, (val, true)


def test_error_distributions_are_the_validation_poses_true_errors(run) -> None:
    """Each calibrated model's `after` histogram is the histogram of its validation poses'
    true errors, |predicted - true| of the recorded probes of poses n_cal.. (a value within
    a thousandth of a decade of a bin edge may fall either side: float32). Catches the
    histogram of the calibration poses under the held-out title. Oracle: the recorded
    predicted and true probes, and the split of results.json."""
    ents, res = run
    n_cal = res["poses"]["calibration"]
    true = _positions(ents["/probe/true"])
    for name in model_names():
        e = entity_name(name)
        entry = ents[f"/error_distribution/{e}/after"]
        frac, x = _bars(entry), _tensor(entry, "abscissa")
        width = float(np.diff(x).min())
        err = np.linalg.norm(_positions(ents[f"/probe/predicted/{e}"]) - true, axis=1)[n_cal:]
        log = np.log10(err * 1e3)
        bins = np.floor(x / width).astype(int)  # edges at whole multiples of the width
        counts = np.array([np.sum(np.floor(log / width).astype(int) == b) for b in bins])
        frac_of_log = log / width
        near = int(np.sum(np.abs(frac_of_log - np.round(frac_of_log)) < 1e-3 / width))
        assert counts.sum() == err.size, name
        assert np.abs(counts - frac * err.size).sum() <= 2 * near + 1e-6, (name, counts, frac)


def test_the_3d_legend_gives_each_drawn_colour_its_own_label(run) -> None:
    """In each model's 3D legend, the label of the measured probes has the measured points'
    colour, that of the true probes the true points', that of the tracker the tracker's.
    Catches two colours swapped (both still appear in the legend, under each other's name)."""
    ents, _ = run
    for name in ("nominal", *model_names()):
        legend = ents[f"/legend/points/{entity_name(name)}"]
        by_label = dict(zip(legend["Points3D:labels"], [int(c) for c in legend["Points3D:colors"]]))
        for label, path in (("probe as measured", "/probe/measured"),
                            ("probe, true (no noise)", "/probe/true"),
                            ("laser tracker", "/tracker")):  # fmt: skip
            [colour] = [c for lab, c in by_label.items() if lab.startswith(label)]
            assert colour == _colour(ents[path], "Points3D"), (name, label)


def test_the_legend_states_the_arrow_scale_in_cm_per_mm(run) -> None:
    """The colours legend's '1 mm of error is X cm on screen' is the arrows' factor k: 1 mm
    drawn k times longer is k/10 cm. Catches a factor of ten in the stated length."""
    ents, _ = run
    [path] = [p for p in ents if p.startswith("/error_vectors/nominal/x")]
    k = int(path.rsplit("/x", 1)[1])
    text = ents["/legend/colours"]["TextDocument:text"][0]
    m = re.search(r"1 mm of error is ([0-9.]+) cm on screen", text)
    assert m and float(m.group(1)) * 1e-2 == pytest.approx(k * 1e-3), text


def _views(container: Any) -> list[Any]:
    out = []
    for child in getattr(container, "contents", None) or []:
        if hasattr(child, "origin"):
            out.append(child)
        out += _views(child)
    return out


def test_the_blueprint_titles_name_their_series_and_the_pose_ranges(run, timelines) -> None:
    """table4's blueprint (as the run sends it: its models, n_cal and n_poses): Fig. 8's title
    states the calibration poses as 0..n_cal-1 and the validation ones from n_cal to the
    last pose of the `pose` timeline; of the Gauss-Newton charts, the one showing the mean
    position series says [mm] and the one showing the cost says cost. Catches a caption one
    pose off, the two charts titled each other's series. Oracle: the recorded timeline and
    results.json's split."""
    from testbed.experiments.table4_recording import table4_blueprint

    _, res = run
    n_cal, n_val = res["poses"]["calibration"], res["poses"]["validation"]
    names = ["nominal", *model_names()]
    arrows = {n: f"error_vectors/{entity_name(n)}/x10" for n in names}
    bp = table4_blueprint(names, {}, arrows, n_cal, n_cal + n_val, 1.0)
    views = _views(bp.root_container)
    [fig8] = [v for v in views if str(v.name).startswith("Fig. 8")]
    last = max(timelines["/pose_error_mm/serial"])
    assert f"(calibration 0-{n_cal - 1}, validation {n_cal}-{last};" in str(fig8.name)
    charts = [v for v in views if "Gauss-Newton iteration" in str(v.name)]
    assert len(charts) == 2
    for view in charts:
        contents = str(view.contents)
        if "log10_mean_position_mm" in contents:
            assert "[mm]" in str(view.name) and "cost" not in str(view.name), view.name
        else:
            assert "log10_cost" in contents and "cost" in str(view.name), view.name

"""Review 8: tests for the mutations of scripts/mutate.py's `r8-` entries, in modules no
mutation had named (the unmodelled and targets experiments, testbed.paper, calib.use.frames)
and in the files with the fewest mutations per line. Each oracle is outside the code under
test: numbers typed by hand from the paper's text, hand arithmetic on made-up results, MuJoCo's
own model, the testbed's simulation kwargs as the caller gave them."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from calib.robot.description import load_robot

# ----------------------------------------------------------------------------- testbed.paper
# Typed by hand from To & Webb (2012): Table IV, Table V and the text of Sec. 3 and Sec. 5 (the
# paper's text, /work/shared/paper/to-webb-2012-robotica.txt, is not in the repository).
PAPER_TABLE4 = {
    "nominal": (5.03, 0.66, 2.380, 1.283, 0.787, 0.571, 3.530, 0.917),
    "serial": (1.14, 0.60, 0.015, 0.013, 0.026, 0.020, 0.021, 0.016),
    "parallelogram": (1.08, 0.38, 0.015, 0.011, 0.020, 0.014, 0.020, 0.015),
    "serial+compliance": (0.78, 0.35, 0.015, 0.010, 0.020, 0.010, 0.020, 0.010),
    "parallelogram+compliance": (0.38, 0.18, 0.008, 0.007, 0.008, 0.005, 0.010, 0.007),
}
PAPER_TABLE5 = {
    "theta_2": (-0.05, 0.02), "a_2": (-0.06, 0.02), "alpha_2": (0.02, 0.01),
    "beta_2": (0.01, 0.006), "theta_2p": (-0.56, 0.02), "a_2p": (-1.52, 0.37),
    "a_3p": (-1.12, 0.37), "alpha_3p": (-0.01, 0.004), "beta_3p": (0.01, 0.003),
    "d_3": (-0.98, 0.25), "a_3": (0.34, 0.17), "alpha_3": (-0.02, 0.007),
}  # fmt: skip
# Table III's Model 1 "Error" column where it is largest (identified minus input, 1e-3 units)
PAPER_TABLE3_ERRORS = {"theta_2": -9.54e-3, "a_2p": 8.91e-3, "a_3p": -8.88e-3, "a_3": -5.05e-3}


def test_paper_tables_4_and_5_are_the_papers():
    """Table IV row by row (the text of Sec. 5 says the means again: 5.03, then 1.14, 1.08,
    0.78 and 0.38 mm) and Table V value by value, against a second transcription. Catches a
    digit slip, a mean and std swapped, two rows swapped, a sign or a decade lost."""
    from testbed import paper

    assert paper.TABLE4 == PAPER_TABLE4
    assert [paper.TABLE4[n][0] for n in PAPER_TABLE4] == [5.03, 1.14, 1.08, 0.78, 0.38]
    assert paper.TABLE5 == PAPER_TABLE5


def test_paper_table3_agrees_with_its_own_error_column_and_notes():
    """Table III's columns are linked in the paper itself: Model 1's identified value minus
    the input is its Error column (below 1e-2 everywhere); where a value stands for a group
    (TABLE3_NOTES), the group of the inputs; and the inputs lie in the +-4e-3 the text of
    Sec. 3 gives. Catches an input or identified value with a slipped digit or lost sign."""
    from testbed import paper

    inp, ident = paper.TABLE3_INPUT, paper.TABLE3_IDENTIFIED
    assert all(-4 <= v <= 4 for v in inp.values())
    grouped = {  # the notes' sums, by hand from the inputs
        "theta_2p": inp["theta_2p"] + inp["theta_3"],
        "a_2p": inp["a_2p"] - inp["a_4p"],
        "d_3": inp["d_2p"] + inp["d_3p"] + inp["d_4p"] + inp["d_3"],
    }
    assert grouped == {"theta_2p": -2, "a_2p": 2, "d_3": -2}
    for name, value in ident.items():
        if name in ("alpha_3", "theta_4"):  # the paper's notes there are not plain sums
            continue
        expected = grouped.get(name, inp[name])
        assert abs(value - expected) < 1e-2, (name, value, expected)
    for name, error in PAPER_TABLE3_ERRORS.items():
        assert ident[name] - grouped.get(name, inp[name]) == pytest.approx(error, abs=2e-4)
    assert set(ident) - set(inp) == set()
    assert inp["d_1"] == -4 and inp["alpha_6"] == -4 and inp["a_6"] == 4


def test_paper_iterations_and_residual_are_the_texts():
    """Table III's title says Model 1 after 7 iterations; Sec. 3 says it converged after five,
    with an average residual of 3.4e-5 mm, and the model of Marie et al. took more than 400."""
    from testbed import paper

    assert paper.TABLE3_ITERATIONS == 7
    assert paper.TABLE3_RESIDUAL_MM == 3.4e-5
    assert paper.FIG5_ITERATIONS == {"proposed": 5, "marie_et_al": 400}


# ------------------------------------------------------------------------- calib.use.frames
@pytest.mark.parametrize(
    "argv",
    [
        ["compensate", "P.json", "T.csv", "--out", "J.csv"],
        ["evaluate", "P.json", "D.csv"],
        ["iso9283", "C.csv", "P.json"],
    ],
)
def test_poses_are_read_in_the_tracker_frame_unless_told(argv):
    """docs/interfaces.md and the refusal call tracker the default: each command's parsed
    --frame is tracker when none is given. Catches a default of base."""
    from calib.cli.dispatch import build_parser

    assert build_parser().parse_args(argv).frame == "tracker"


# ----------------------------------------------------------------------- unmodelled (fakes)
ADDS = {"compliance": 0.02, "bending": 0.01, "transmission": 0.05, "backlash": 0.03, "thermal": 0.0}
RIGID_MM = 0.1


def _truth_mm(variant: str, j: int) -> float:
    """The made-up validation error [mm] of model number j under `variant`."""
    add = {"rigid": 0.0, "all": 0.2}.get(variant, ADDS.get(variant, 0.0))
    return RIGID_MM + add + 0.001 * j


def _floor_mm(j: int) -> float:
    return 0.05 + 0.01 * j


def _cal_mm(variant: str, j: int) -> float:
    return 0.3 + 0.01 * list(("rigid", *ADDS, "all")).index(variant) + 0.0001 * j


N_FAKE = 8  # configurations: the even ones calibration, the odd ones validation


class _FakeCalibration:
    """predict: the probe at (0, 1e-3 q1, 0) [m], so its error against a truth at
    (1e-3 k, 0, 0) is sqrt(k^2 + q1^2) mm."""

    def __init__(self, n_parameters: int):
        self.model = SimpleNamespace(parameters=list(range(n_parameters)))

    def predict(self, q: np.ndarray) -> np.ndarray:
        T = np.tile(np.eye(4), (len(q), 1, 1))
        T[:, 1, 3] = 1e-3 * q[:, 0]
        return T


def _fake_campaign_and_study(calls: list[dict[str, Any]]):
    from testbed.experiments.campaign import ModelResult

    def campaign(seed, physics, robot=None):
        k = len(calls)
        n_joints = len((robot or load_robot()).joints)
        q = np.zeros((N_FAKE, n_joints))
        q[0::2, 0] = 7.0  # calibration
        q[1::2, 0] = 2.0  # validation
        q[1::2, 1:] = 0.25
        true = np.tile(np.eye(4), (N_FAKE, 1, 1))
        true[:, 0, 3] = 1e-3 * k
        sim = SimpleNamespace(true=SimpleNamespace(robot=robot or load_robot()))
        cal = np.arange(N_FAKE) % 2 == 0
        calls.append({"seed": seed, "effects": physics.effects, "robot": robot})
        return SimpleNamespace(q=q, cal=cal, val=~cal, true=true, sim=sim, k=k)

    def study(camp, names=None, robot=None):
        v = _variant_of(camp.k)
        out = {}
        for j, n in enumerate(("nominal", *names)):
            out[n] = ModelResult(
                name=n,
                calibration=cast(Any, _FakeCalibration(10 + j)),
                on_calibration={"position_mm": {"mean": _cal_mm(v, j)}},
                validation={"position_mm": {"mean": 9.0}},
                validation_true={"position_mm": {"mean": _truth_mm(v, j)}},
                floor=None if n == "nominal" else {"position_mm": {"mean": _floor_mm(j)}},
            )
        calls[-1]["study_names"] = tuple(names)
        calls[-1]["study_robot"] = robot
        return out

    return campaign, study


def _variant_of(k: int) -> str:
    from testbed.experiments.unmodelled import VARIANTS

    return VARIANTS[k]


def _series_logger(series: dict[str, tuple[np.ndarray, str, tuple[int, ...]]]):
    """A stand-in for recording.log_per_pose that keeps each path's values, name, colour."""

    def log(rec, path, values, name, color) -> None:
        series[path] = (np.asarray(values, dtype=float), name, tuple(color))

    return log


@pytest.fixture(scope="module")
def fake_unmodelled():
    """unmodelled(ctx) run with its campaign and study replaced by made-up ones (the seed 7,
    the Smart H4 and the IRB 120), its recording calls captured. Returns robot name ->
    (ctx, the campaign calls, the logged series, the blueprint)."""
    from testbed.experiments import unmodelled as um
    from testbed.experiments.runner import RunContext

    mp = pytest.MonkeyPatch()
    out = {}
    try:
        for robot in ("smart_h4", "abb_irb120"):
            calls: list[dict[str, Any]] = []
            series: dict[str, tuple[np.ndarray, str, tuple[int, ...]]] = {}
            campaign, study = _fake_campaign_and_study(calls)
            mp.setattr(um, "campaign", campaign)
            mp.setattr(um, "study", study)
            mp.setattr(um, "log_per_pose", _series_logger(series))
            mp.setattr(um, "log_markdown", lambda rec, path, text: None)
            blueprints: list[Any] = []
            rec = SimpleNamespace(send_blueprint=blueprints.append)
            options = {"robot": robot}
            ctx = RunContext(
                name="unmodelled", seed=7, out=Path("unused"), rec=cast(Any, rec), options=options
            )
            um.unmodelled(ctx)
            out[robot] = (ctx, calls, series, blueprints[0])
    finally:
        mp.undo()
    return out


def test_unmodelled_campaigns_take_the_seed_robot_and_each_variants_effects(fake_unmodelled):
    """Every campaign is the run's seed's and robot's, one per variant in order, with that
    variant's effects: none for rigid, each effect alone (its own field non-empty, every
    other off, by the Effects fields), all five for `all`. Catches seed 0 whatever --seed,
    the H4 simulated for another robot, a row `alone` with every effect on."""
    from testbed.experiments.unmodelled import VARIANTS

    switches = {
        "compliance": "compliance",
        "bending": "bending",
        "transmission": "transmission",
        "backlash": "backlash",
        "thermal": "thermal_strain",
    }
    for robot, (ctx, calls, _, _) in fake_unmodelled.items():
        assert [c["seed"] for c in calls] == [7] * len(VARIANTS)
        name = load_robot(robot).name
        assert all(c["robot"].name == name and c["study_robot"].name == name for c in calls)
        for v, c in zip(VARIANTS, calls, strict=True):
            on = {k for k, f in switches.items() if getattr(c["effects"], f)}
            expected = {"rigid": set(), "all": set(switches)}.get(v, {v})
            assert on == expected, (robot, v, on)
        assert ctx.results["seed"] == 7


def test_unmodelled_field_effects_follow_the_seed():
    """The transmission errors' phases are drawn from the seed: two seeds, two sets of phases
    (and one seed twice, the same). Catches the effects drawn from a fixed seed."""
    from testbed.experiments.unmodelled import variant_effects

    robot = load_robot()
    a, b, a2 = (variant_effects(robot, s)["all"].transmission for s in (1, 2, 1))
    assert a == a2 and a != b
    assert {p for t in a for p in (t[2], t[4])}.isdisjoint({p for t in b for p in (t[2], t[4])})


def test_unmodelled_results_are_the_made_up_numbers(fake_unmodelled):
    """results.json against hand arithmetic on the made-up errors: the validation error, its
    floor and their ratio per variant and model, nominal among the rows, the calibration
    residual (not the noisy held-out error, 9.0 here), the dominant effect (transmission adds
    most here) and the added terms' parameter counts. Catches a ratio inverted, the floor or
    calibration column filled from another, nominal dropped, the least effect called
    dominant."""
    from testbed.experiments.unmodelled import VARIANTS

    ctx, calls, _, _ = fake_unmodelled["smart_h4"]
    res = ctx.results
    names = calls[0]["study_names"]
    models = res["models"]
    assert tuple(models) + tuple(res["added_terms"]["models"]) == names
    for v in VARIANTS:
        for j, n in enumerate(("nominal", *models)):
            assert res["validation_true_mm"][v][n] == pytest.approx(_truth_mm(v, j))
            assert res["calibration_residual_mm"][v][n] == pytest.approx(_cal_mm(v, j))
            if n != "nominal":
                assert res["noise_floor_mm"][v][n] == pytest.approx(_floor_mm(j))
                assert res["ratio_to_floor"][v][n] == pytest.approx(_truth_mm(v, j) / _floor_mm(j))
        assert "nominal" not in res["noise_floor_mm"][v]
    assert set(res["dominant_effect"].values()) == {"transmission"}
    extra = res["added_terms"]
    assert set(extra["dominant_effect"].values()) == {"transmission"}
    offset = len(models) + 1
    assert extra["parameters"] == {n: 10 + offset + i for i, n in enumerate(extra["models"])}
    for i, n in enumerate(extra["models"]):
        j = offset + i
        assert extra["ratio_to_floor"]["all"][n] == pytest.approx(
            _truth_mm("all", j) / _floor_mm(j)
        )


def _table(summary: list[str], heading: str) -> list[list[str]]:
    """The rows of the markdown table after `heading`, each as its cells."""
    start = next(i for i, line in enumerate(summary) if line.startswith(heading))
    rows: list[list[str]] = []
    for line in summary[start + 2 :]:
        if line.startswith("|---"):
            continue
        if not line.startswith("|"):
            if rows:
                break
            continue
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_unmodelled_summary_is_the_made_up_numbers(fake_unmodelled):
    """summary.md's tables against hand arithmetic: each cell `error (error/floor x)`, the
    added terms' table's first column the last of Table IV's models (as its header says), and
    each effect's increase over the rigid robot with its sign. Catches the factor inverted, the
    added-terms column filled from the first model, the increase's sign reversed."""
    from testbed.experiments.unmodelled import VARIANTS

    ctx, _, _, _ = fake_unmodelled["smart_h4"]
    models = ctx.results["models"]
    extra = ctx.results["added_terms"]["models"]
    first = _table(ctx.summary, "## Validation error against the truth")
    assert [r[0] for r in first[1:]] == list(VARIANTS)
    for row in first[1:]:
        v = row[0]
        for j, cell in enumerate(row[1:], start=1):
            t, f = _truth_mm(v, j), _floor_mm(j)
            assert cell == f"{t:.4f} ({t / f:.2f}×)", (v, j, cell)
    added = _table(ctx.summary, "## Added model terms")
    assert added[0][1].endswith(models[-1])
    for row in added[1:]:
        v = row[0]
        for cell, j in zip(
            row[1:],
            [len(models), *range(len(models) + 1, len(models) + 1 + len(extra))],
            strict=True,
        ):
            t, f = _truth_mm(v, j), _floor_mm(j)
            assert cell == f"{t:.4f} ({t / f:.2f}×)", (v, j, cell)
    adds = [line for line in ctx.summary if line.startswith("- ")]
    assert len(adds) == len(models)
    for line in adds:
        assert (
            "transmission +0.0500" in line
            and "bending +0.0100" in line
            and "thermal +0.0000" in line
        )
        assert "dominant: **transmission**" in line


def test_unmodelled_paper_row_only_for_the_paper_robot():
    """The real robot's residuals (Table IV's mean position, typed here from the paper) for
    the Smart H4's models, and none for another robot. Catches the H4's numbers set beside
    the IRB 120's models and Table IV's std taken for its mean."""
    from testbed.experiments.campaign import model_names
    from testbed.experiments.unmodelled import paper_residuals

    h4, irb = load_robot(), load_robot("abb_irb120")
    assert paper_residuals(irb, model_names(irb)) == {}
    assert paper_residuals(h4, model_names(h4)) == {
        n: PAPER_TABLE4[n][0] for n in model_names(h4) if n in PAPER_TABLE4
    }


def test_unmodelled_recording_is_each_variants_held_out_error_in_mm(fake_unmodelled):
    """The error lines: at each validation configuration the distance of the prediction
    (0, 2 mm, 0) from that campaign's truth (k mm, 0, 0) for the k-th variant, sqrt(k^2 + 4)
    mm (the calibration configurations would give 7 mm in y, the rigid truth k = 0 always,
    metres a thousandth); the joint-angle lines in degrees (2 rad and 0.25 rad set here).
    Catches the error in metres, against the rigid truth, at the calibration configurations,
    the angles in radians."""
    from testbed.experiments.unmodelled import VARIANTS
    from testbed.recording import entity_name

    for robot, (ctx, _, series, _) in fake_unmodelled.items():
        models = (*ctx.results["models"], *ctx.results["added_terms"]["models"])
        for k, v in enumerate(VARIANTS):
            for n in models:
                values, name, _ = series[f"error_mm/{v}/{entity_name(n)}"]
                np.testing.assert_allclose(values, math.hypot(k, 2.0), rtol=1e-12)
                assert name == f"{v}: {n}"
        joints = load_robot(robot).joints
        np.testing.assert_allclose(series[f"configuration/{joints[0]}_deg"][0], math.degrees(2.0))
        np.testing.assert_allclose(series[f"configuration/{joints[1]}_deg"][0], math.degrees(0.25))


def test_unmodelled_added_terms_and_their_base_model():
    """A loop robot's added terms are options of Model 5 (`parallelogram+gravity`), a plain
    arm's (the IRB 120) of `serial`; each added term is a model calib offers that robot.
    Catches the loop's terms given to a plain arm, the base taken as the shortest model
    (`parallelogram`) the terms extend."""
    from calib.fit.models import make_model
    from testbed.experiments.campaign import model_names
    from testbed.experiments.unmodelled import added_terms, base_model

    h4, irb = load_robot(), load_robot("abb_irb120")
    assert added_terms(irb) == ("serial+transmission",)
    assert all(n.startswith("parallelogram+gravity+") for n in added_terms(h4))
    for robot, base in ((h4, "parallelogram+gravity"), (irb, "serial")):
        for n in added_terms(robot):
            make_model(n, robot)  # a model calib offers this robot (else it refuses)
        assert base_model(model_names(robot), added_terms(robot)) == base


def test_unmodelled_recording_opens_on_all_effects(fake_unmodelled):
    """The recording's tabs: one per variant then the joint angles; it opens on `all`."""
    from testbed.experiments.unmodelled import VARIANTS

    _, _, _, blueprint = fake_unmodelled["smart_h4"]
    tabs = blueprint.root_container.contents[0]
    assert [t.name for t in tabs.contents] == [*VARIANTS, "joint angles"]
    assert tabs.contents[tabs.active_tab].name == "all"


# ------------------------------------------------------------------- h4 run targets (small)
TARGETS_SEED, TARGETS_POSES, TARGETS_PPM = 3, 24, 5.0


@pytest.fixture(scope="module")
def small_targets():
    """targets.run on 24 configurations, seed 3, 5 ppm, one model, with the simulations it
    made (testbed.simulate wrapped: its kwargs and its Simulation kept)."""
    from testbed.experiments import targets as tg

    made: list[tuple[dict[str, Any], Any]] = []
    real = tg.simulate

    def simulate(**kw):
        sim = real(**kw)
        made.append((kw, sim))
        return sim

    mp = pytest.MonkeyPatch()
    mp.setattr(tg, "simulate", simulate)
    try:
        res = tg.run(TARGETS_SEED, TARGETS_POSES, TARGETS_PPM, models=("serial",))
    finally:
        mp.undo()
    return res, {kw["targets"]: (kw, sim) for kw, sim in made}


def test_targets_campaigns_are_the_seeded_half_held_out_ones_asked_for(small_targets):
    """Each of the three campaigns is simulated with the run's seed, configurations and
    distance noise, half of them held out (12 of 24, as the summary says). Catches the seed
    or noise_ppm not passed on, a quarter held out."""
    res, sims = small_targets
    assert sorted(sims) == [0, 1, 3]
    for kw, sim in sims.values():
        assert (kw["seed"], kw["n_poses"], kw["noise_ppm"]) == (3, 24, 5.0)
        assert sim.split.count("validation") == 12 and sim.split.count("calibration") == 12
    assert (res["n_poses"], res["noise_ppm"]) == (24, 5.0)


def test_targets_datasets_are_the_calibration_rows_as_measured(small_targets):
    """The campaigns' Datasets: only calibration configurations (by the simulation's split),
    sigma_mm the simulated sigma [m] times 1000, the probe's rows with their orientation, the
    reflectors' without. Catches a fit on the held-out rows, sigma in metres under sigma_mm,
    the probe's orientation dropped."""
    from testbed.experiments.targets import _dataset

    _, sims = small_targets
    for k, (_, sim) in sims.items():
        data = _dataset(sim)
        calibration = {str(i) for i, s in enumerate(sim.split) if s == "calibration"}
        pose_ids = data.extra["pose_id"]
        assert set(pose_ids) <= calibration and len(set(pose_ids)) > 6
        if k == 0:
            assert data.has_orientation.all()
            continue
        assert not data.has_orientation.any()
        pm = sim.points
        keep = np.isin(pm.config, [int(i) for i in calibration])
        sigma = data.extra["sigma_mm"]
        np.testing.assert_allclose([float(s) for s in sigma], 1000.0 * pm.sigma[keep])
        assert min(float(s) for s in sigma) > 0.04  # 0.05 mm plus the distance's 5 um/m


def test_targets_results_ratio_orientation_and_drawn_points(small_targets):
    """smr3_over_probe is the three SMRs' mean held-out error over the probe's (divided here);
    the one SMR reports no orientation error (it cannot see it); the measured points said to
    be in the base frame go back to the tracker's measurement by base_T, the tracker-from-base
    transform; the robot is drawn at the first configuration's equilibrium. Catches the ratio
    inverted, an orientation error made up for one SMR, the points moved by base_T or by the
    untransposed rotation, the robot drawn at another configuration."""
    res, sims = small_targets
    mean = {
        c: res["campaigns"][c]["serial"]["validation_true"]["position_mm"]["mean"]
        for c in res["campaigns"]
    }
    assert res["smr3_over_probe"]["serial"] == pytest.approx(mean["smr3"] / mean["probe6dof"])
    assert res["campaigns"]["smr1"]["serial"]["validation_true"]["orientation_deg"]["mean"] is None
    assert res["campaigns"]["smr3"]["serial"]["validation_true"]["orientation_deg"]["mean"] < 1.0
    _, sim3 = sims[3]
    base_T = sim3.tracker.base_T
    for t, (name, points) in enumerate(res["_points"].items()):
        p = np.asarray(points)
        back = p @ base_T[:3, :3].T + base_T[:3, 3]
        np.testing.assert_allclose(back, sim3.points.points[sim3.points.target == t], atol=1e-12)
        assert name == f"smr{t + 1}"
    np.testing.assert_allclose(
        np.linalg.inv(base_T)[:3, 3], res["_tracker"], atol=1e-12
    )  # the tracker's origin in the base frame
    _, probe = sims[0]
    _, qpos = res["_robot"]
    np.testing.assert_array_equal(qpos, probe.equilibrium.qpos[0])
    assert not np.allclose(qpos, probe.equilibrium.qpos[1])


def test_targets_robot_is_drawn_where_mujoco_puts_its_geoms(small_targets):
    """_log_robot draws the geoms where MuJoCo's own forward kinematics puts them at the
    configuration (here a fresh MjData, mj_kinematics). Catches the geoms drawn unposed."""
    import mujoco

    from testbed.experiments import targets as tg

    res, _ = small_targets
    model, qpos = res["_robot"]
    seen: list[np.ndarray] = []
    real = tg.geom_archetypes

    def capture(m, data, geoms):
        seen.append(data.geom_xpos.copy())
        return real(m, data, geoms)

    mp = pytest.MonkeyPatch()
    mp.setattr(tg, "geom_archetypes", capture)
    try:
        tg._log_robot(SimpleNamespace(log=lambda *a, **k: None), model, qpos)
    finally:
        mp.undo()
    ref = mujoco.MjData(model)
    ref.qpos[:] = qpos
    mujoco.mj_kinematics(model, ref)
    np.testing.assert_allclose(seen[0], ref.geom_xpos, atol=1e-12)
    assert np.abs(ref.geom_xpos).max() > 0.5


def test_targets_model_key_numbers_from_one():
    """The legend's and title's key: `1 serial, 2 parallelogram+compliance`, short with C and
    G. Catches numbering from 0 (the bars stand at 1, 2, ...)."""
    from testbed.experiments.targets import _model_key

    models = ["serial", "parallelogram+compliance", "parallelogram+gravity"]
    assert _model_key(models) == "1 serial, 2 parallelogram+compliance, 3 parallelogram+gravity"
    assert _model_key(models, short=True) == "1 serial, 2 parallelogram+C, 3 parallelogram+G"


def test_targets_experiment_passes_its_options_on():
    """`h4 run targets --option n_poses=24 --option noise_ppm=5`: run gets the seed, 24 and
    5.0 (run replaced here, so nothing is simulated). Catches an option read but not passed."""
    from testbed.experiments import targets as tg
    from testbed.experiments.runner import RunContext

    class Stop(Exception):
        pass

    got: list[tuple[Any, ...]] = []

    def run(*args, **kw):
        got.append((args, kw))
        raise Stop

    mp = pytest.MonkeyPatch()
    mp.setattr(tg, "run", run)
    options: dict[str, Any] = {"n_poses": 24, "noise_ppm": 5}
    ctx = RunContext(
        name="targets", seed=5, out=Path("unused"), rec=cast(Any, None), options=options
    )
    try:
        with pytest.raises(Stop):
            tg.targets(ctx)
    finally:
        mp.undo()
    assert got == [((5, 24, 5.0), {})]


# ------------------------------------------------------------------------- calib.fit.models
def test_model_names_refuse_a_repeated_option_and_order_the_options():
    """A repeated option is refused by name; the options' order in a name does not matter
    (one canonical name: OPTIONS order, transmission before residual)."""
    from calib.errors import CalibError
    from calib.fit.models import canonical_name

    with pytest.raises(CalibError, match="repeated option 'transmission'"):
        canonical_name("4+transmission+transmission")
    expected = "parallelogram+compliance+transmission+residual"
    assert canonical_name("4+residual+transmission") == expected
    assert canonical_name("4+transmission+residual") == expected


def test_a_model_not_applicable_carries_the_model_and_the_robot():
    """The refusal of a loop model on a plain arm carries both names as attributes."""
    from calib.fit.models import ModelNotApplicableError, make_model

    irb = load_robot("abb_irb120")
    with pytest.raises(ModelNotApplicableError) as exc:
        make_model("2", irb)
    assert (exc.value.model, exc.value.robot) == ("parallelogram", irb.name)


def test_a_plain_arm_is_offered_the_serial_models_only():
    """The IRB 120 (no loop): serial, serial+compliance, serial+gravity; the Smart H4 every
    model but serial+gravity (its statics is Model 5's)."""
    from calib.fit.models import MODELS, models_for

    assert models_for(load_robot("abb_irb120")) == ("serial", "serial+compliance", "serial+gravity")
    assert models_for(load_robot()) == tuple(m for m in MODELS if m != "serial+gravity")


@pytest.fixture(scope="module")
def h4_models():
    from calib.fit.models import make_model

    robot = load_robot()
    return robot, {n: make_model(n, robot) for n in ("1", "2", "5")}


def test_a_model_refuses_a_wrong_number_of_values(h4_models):
    """Model 1 has 30 parameters: 29 or 31 values are refused, not paired up to the shorter."""
    from calib.errors import CalibError

    _, models = h4_models
    m1 = models["1"]
    assert len(m1.parameters) == 30
    for n in (29, 31):
        with pytest.raises(CalibError, match=f"expected 30 parameter values, got shape \\({n},\\)"):
            m1.errors(np.zeros(n))


def test_model_5_structure_carries_the_gains_it_does_not_identify(h4_models):
    """The module's promise: Model 5's structure has G1-G3 among its candidates (so that the
    completeness checks see them), its parameters none of them."""
    _, models = h4_models
    m5 = models["5"]
    assert {"G1", "G2", "G3"} <= set(m5.structure.index())
    assert not {"G1", "G2", "G3"} & set(m5.parameters)


def test_make_model_refuses_closures_that_do_not_exist(h4_models):
    """closure: planar or spatial for a loop model, nothing but planar for a serial one."""
    from calib.errors import CalibError
    from calib.fit.models import make_model

    robot, _ = h4_models
    with pytest.raises(CalibError, match="unknown closure 'spherical'"):
        make_model("2", robot, closure="spherical")
    with pytest.raises(CalibError, match="model serial has no loop, so no 'spatial' closure"):
        make_model("1", robot, closure="spatial")
    with pytest.raises(CalibError, match="listed twice"):
        make_model("1", robot, parameters=("d_1", "a_1", "d_1"))


def test_base_and_tool_off_drop_their_own_parameters(h4_models):
    """Model 1's 30 = 24 of the links + 4 of the base (a_0, b_0, alpha_0, beta_0) + 2 of the
    tool (theta_7, d_7) (the paper's Sec. 5, 6 x 4 + 6): without the base 26 and no `_0`,
    without the tool 28 and neither theta_7 nor d_7, link 1's four kept either way."""
    from calib.fit.models import make_model

    robot, models = h4_models
    full = models["1"].parameters
    no_base = make_model("1", robot, base=False).parameters
    no_tool = make_model("1", robot, tool=False).parameters
    assert [n for n in full if n.endswith("_0")] == ["a_0", "b_0", "alpha_0", "beta_0"]
    assert set(full) - set(no_base) == {"a_0", "b_0", "alpha_0", "beta_0"}
    assert set(full) - set(no_tool) == {"theta_7", "d_7"}
    assert {"theta_1", "d_1", "a_1", "alpha_1"} <= set(no_base) & set(no_tool)


def test_the_parameter_lists_are_each_structures(h4_models):
    """Table II's 34 for the loop's model, Model 1's 30 for the serial one (the paper), on the
    H4's [models] and derived alike."""
    from calib.fit.models import derived_parameters, parameter_list

    robot, models = h4_models
    assert len(parameter_list(robot, "parallelogram")) == 34
    assert len(parameter_list(robot, "serial")) == 30
    assert len(models["2"].parameters) == 34
    irb = load_robot("abb_irb120")
    assert len(derived_parameters(irb, "serial")) == 30


# -------------------------------------------------------------------- calib.fit.calibration
def _calibration(model, targets=(), cov=None):
    from calib.fit.calibration import Calibration

    rng = np.random.default_rng(8)
    base_T = np.eye(4)
    base_T[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * np.sign(1.0)
    if np.linalg.det(base_T[:3, :3]) < 0:
        base_T[:3, 0] *= -1
    base_T[:3, 3] = [1.5, -0.4, 0.2]
    P = len(model.parameters)
    return Calibration(
        model=model,
        x=rng.normal(scale=1e-4, size=P),
        cov=np.diag(rng.uniform(1e-10, 1e-8, P)) if cov is None else cov,
        base_T=base_T,
        tool_T=np.eye(4),
        iterations=3,
        converged=True,
        history=(),
        sigma_pos=5e-5,
        sigma_rot=1.7e-4,
        variance_factor=1.0,
        n_poses=40,
        targets=tuple(targets),
    )


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_predicted_targets_are_the_probe_pose_times_the_targets_frame(h4_models):
    """A target at offset o with rotation R in the probe frame: its position is p + R_probe o
    and its rotation R_probe R (by hand from the probe's pose); an unknown target is one line
    naming it."""
    from calib.errors import CalibError
    from calib.fit.calibration import TargetOffset

    _, models = h4_models
    o = np.array([0.03, -0.02, 0.05])
    R = _rot_z(0.7) @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    targets = (
        TargetOffset("smr1", o, np.zeros(3)),
        TargetOffset("probe2", o, np.zeros(3), True, R, np.zeros(3)),
    )
    cal = _calibration(models["1"], targets)
    q = np.random.default_rng(1).uniform(-0.5, 0.5, (4, 6))
    probe = cal.predict(q)
    got = cal.predict_targets(q, ["smr1", "probe2", "probe2", "smr1"])
    for i in range(4):
        np.testing.assert_allclose(
            got[i, :3, 3], probe[i, :3, 3] + probe[i, :3, :3] @ o, atol=1e-14
        )
    np.testing.assert_allclose(got[1, :3, :3], probe[1, :3, :3] @ R, atol=1e-14)
    np.testing.assert_allclose(got[0, :3, :3], probe[0, :3, :3], atol=1e-14)
    with pytest.raises(
        CalibError, match=r"^target 'smr9' is not one of the calibration's \(probe2, smr1\)$"
    ):
        cal.predict_targets(q[:2], ["smr1", "smr9"])


def test_predicted_position_covariance_is_j_cov_jt_of_the_positions(h4_models):
    """The position covariance at a configuration: J C J^T with J the positions' derivatives
    by the parameters, by central differences here."""
    _, models = h4_models
    m = models["1"]
    cal = _calibration(m)
    q = np.random.default_rng(2).uniform(-0.5, 0.5, (2, 6))
    P = len(m.parameters)
    J = np.empty((2, 3, P))
    h = 1e-7
    for k in range(P):
        dx = np.zeros(P)
        dx[k] = h
        up = m.evaluate(q, cal.x + dx, base_T=cal.base_T, tool_T=cal.tool_T).poses[:, :3, 3]
        down = m.evaluate(q, cal.x - dx, base_T=cal.base_T, tool_T=cal.tool_T).poses[:, :3, 3]
        J[:, :, k] = (up - down) / (2 * h)
    expected = np.einsum("nip,pq,njq->nij", J, cal.cov, J)
    np.testing.assert_allclose(cal.predicted_position_cov(q), expected, rtol=1e-5, atol=1e-16)


@pytest.fixture(scope="module")
def params_doc(h4_models):
    """A PARAMS.json document (Calibration.to_dict) of Model 2 without the base frame."""
    from calib.fit.models import make_model

    robot, _ = h4_models
    return json.loads(_calibration(make_model("2", robot, base=False)).to_json())


def test_params_json_writes_the_frames_fitted_and_reads_the_defaults(params_doc):
    """base false and tool true as fitted; without `closure` the paper's planar one; without
    the sigmas the tracker's 0.05 mm and 0.01 deg (Sec. 5); the payload read back."""
    import copy

    from calib.fit.calibration import calibration_from_dict

    assert (params_doc["base"], params_doc["tool"]) == (False, True)
    doc = copy.deepcopy(params_doc)
    for key in ("closure", "sigma_position_m", "sigma_orientation_rad"):
        del doc[key]
    doc["payload"] = {"mass_kg": 5.0}
    cal = calibration_from_dict(doc, "P.json")
    assert cal.model.structure.closure_kind == "planar"
    assert (cal.model.structure.base, cal.model.structure.tool) == (False, True)
    assert cal.sigma_pos == pytest.approx(0.05e-3)
    assert cal.sigma_rot == pytest.approx(math.radians(0.01))
    assert cal.extra["payload"] == {"mass_kg": 5.0}


def test_params_json_of_another_robot_is_refused(params_doc):
    from calib.errors import CalibError
    from calib.fit.calibration import calibration_from_dict

    doc = dict(params_doc, robot="abb_irb120")
    with pytest.raises(CalibError, match=r"P\.json: calibrated for robot .abb_irb120."):
        calibration_from_dict(doc, "P.json")


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ({"offset_m": [0.0, 0.0, 0.05], "rotation": (2 * np.eye(3)).tolist()}, "not a rotation"),
        (
            {"offset_m": [0.0, 0.0, 0.05], "rotation": np.diag([1.0, 1.0, -1.0]).tolist()},
            "not a rotation",
        ),
        ({"offset_m": [0.0, 1500.0, 0.0]}, "targets.t.offset_m is over"),
    ],
    ids=["scaled", "mirrored", "1.5 km"],
)
def test_params_json_target_that_is_no_frame_is_refused(params_doc, target, message):
    """A target's rotation must be one (orthonormal, not a mirror: det +1) and its offset
    within the bound: else one line naming the key. The mirror was accepted before review 8."""
    from calib.errors import CalibError
    from calib.fit.calibration import calibration_from_dict

    doc = dict(params_doc, targets={"t": target})
    with pytest.raises(CalibError, match=message):
        calibration_from_dict(doc, "P.json")


def test_params_json_target_without_orientation_is_a_reflector(params_doc):
    from calib.fit.calibration import calibration_from_dict

    doc = dict(params_doc, targets={"smr1": {"offset_m": [0.0, 0.0, 0.05]}})
    (t,) = calibration_from_dict(doc, "P.json").targets
    assert t.orientation is False and t.rotation is None


def test_params_json_dropped_parameters_may_be_absent_others_not(params_doc):
    """A parameter listed under dropped needs no value; one missing without it is refused
    with the parameter as the error's column."""
    from calib.errors import CalibError
    from calib.fit.calibration import calibration_from_dict

    name = next(iter(params_doc["parameters"]))
    parameters = {k: v for k, v in params_doc["parameters"].items() if k != name}
    cov = np.asarray(params_doc["covariance"])[1:, 1:].tolist()
    doc = dict(params_doc, parameters=parameters, covariance=cov)
    cal = calibration_from_dict(dict(doc, dropped={name: "not identifiable here"}), "P.json")
    assert name not in cal.model.parameters
    with pytest.raises(CalibError, match="the file is incomplete") as exc:
        calibration_from_dict(doc, "P.json")
    assert exc.value.column == name and exc.value.path == "P.json"


def test_params_json_non_finite_frame_is_refused(params_doc, tmp_path):
    """A NaN in base_T: one line naming the file (load_calibration passes the path on)."""
    from calib.errors import CalibError
    from calib.fit.calibration import load_calibration

    doc = json.loads(json.dumps(params_doc))
    doc["base_T"][0][3] = float("nan")
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibError, match=r"edited\.json: base_T") as exc:
        load_calibration(str(path))
    assert "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- calib.use.urdf
def _urdf_root(cal):
    import xml.etree.ElementTree as ET

    from calib.use.urdf import urdf_text

    text = urdf_text(cal)
    return text, ET.fromstring(text.split("-->", 1)[1])


def _limits(root) -> list[tuple[float, float]]:
    """(lower, upper) of each revolute joint that follows no other, in file order."""
    out = []
    for j in root.findall("joint"):
        if j.get("type") == "revolute" and j.find("mimic") is None:
            lim = j.find("limit")
            out.append((float(lim.get("lower")), float(lim.get("upper"))))
    return out


@pytest.fixture(scope="module")
def h4_urdf(h4_models):
    """The Smart H4's parallelogram calibration (1e-4 off nominal) and its URDF."""
    _, models = h4_models
    cal = _calibration(models["2"])
    return (cal, *_urdf_root(cal))


def test_urdf_joint_limits_are_the_descriptions(h4_urdf):
    """Each joint's <limit> is its controller joint's range from the description (lower first):
    the IRB 120's six; the H4's but the crank's (its lever joint, crank minus upper arm, has
    the +-2 pi of a joint without limits). Catches limits swapped and a loop robot's limits
    left out."""
    from calib.fit.models import make_model

    irb = load_robot("abb_irb120")
    _, root = _urdf_root(_calibration(make_model("1", irb)))
    assert _limits(root) == list(zip(irb.lower, irb.upper, strict=True))
    cal, _, root = h4_urdf
    robot = cal.model.robot
    crank = robot.link(robot.parallelogram.crank).variable
    expected = [
        (lo, hi)
        for v, lo, hi in zip(robot.joints, robot.lower, robot.upper, strict=True)
        if v != crank
    ]
    limits = _limits(root)
    assert [lim for lim in limits if lim != (-2 * math.pi, 2 * math.pi)] == expected
    assert len(limits) == len(expected) + 1


def test_urdf_of_an_arm_turning_its_joints_the_other_way(tmp_path):
    """The KUKA KR 6's joint map turns q1, q4 and q6 the other way round (sign -1) and offsets
    q2 and q3 by 90 deg: its URDF, chained here from the XML (tests.test_export's 4x4 chain),
    puts the probe in the tracker frame where the calibration predicts it. Catches the sign
    dropped from <axis>."""
    from calib.fit.models import make_model
    from tests.test_export import _urdf_fk

    kuka = load_robot("kuka_kr6r900sixx")
    assert [kuka.map_of(v).sign for v in kuka.joints] == [-1, 1, 1, -1, 1, -1]
    cal = _calibration(make_model("1", kuka))
    text, _ = _urdf_root(cal)
    path = tmp_path / "kuka.urdf"
    path.write_text(text)
    by_var = {lk.variable: lk.name for lk in kuka.links if lk.variable is not None}
    q = np.random.default_rng(4).uniform(-1.0, 1.0, (3, 6))
    for qi, want in zip(q, cal.predict(q), strict=True):
        values = {f"joint_{by_var[v]}": float(x) for v, x in zip(kuka.joints, qi, strict=True)}
        got = np.linalg.inv(_urdf_fk(path, values, "tracker")) @ _urdf_fk(path, values, "probe")
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_urdf_of_a_loop_states_its_orientation_error_in_degrees(h4_urdf):
    """approximation_error_deg is the largest orientation difference (approximation_error's,
    in rad) in degrees."""
    from calib.use.urdf import approximation_error, urdf_joints

    cal, text, _ = h4_urdf
    _, rot, _ = approximation_error(cal, urdf_joints(cal))
    stated = float(text.split("approximation_error_deg = ")[1].split()[0])
    assert rot > 0 and stated == pytest.approx(math.degrees(rot), rel=1e-8)


def test_urdf_coupler_stays_parallel_to_the_upper_arm(h4_urdf, tmp_path):
    """The ideal parallelogram: in the URDF (chained here from the XML) the coupler's frame
    keeps one orientation relative to the upper arm's over the workspace (to the 1e-4 rad of
    the calibrated tilts), however far the lever joint turns. Catches the coupler's mimic
    turning with the lever instead of against it (no probe-based test sees the coupler: it
    has no children)."""
    from tests.test_export import _urdf_fk

    cal, text, _ = h4_urdf
    robot = cal.model.robot
    p = robot.parallelogram
    path = tmp_path / "h4.urdf"
    path.write_text(text)
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    cu, ou = robot.drive(robot.link(p.upper_arm).variable)
    cc, oc = robot.drive(robot.link(p.crank).variable)
    rel, lever = [], []
    for qi in np.array([robot.home, *np.random.default_rng(5).uniform(-0.4, 0.4, (3, 6))]):
        values = {f"joint_{by_var[v]}": float(x) for v, x in zip(robot.joints, qi, strict=True)}
        values[f"joint_{p.lever}"] = float(np.dot(cc, qi) + oc - np.dot(cu, qi) - ou)
        upper = _urdf_fk(path, values, f"link_{p.upper_arm}")[:3, :3]
        coupler = _urdf_fk(path, values, f"link_{p.coupler}")[:3, :3]
        rel.append(upper.T @ coupler)
        lever.append(values[f"joint_{p.lever}"])
    assert np.ptp(lever) > 0.3  # the lever joint turns by tens of degrees here
    for r in rel[1:]:
        np.testing.assert_allclose(r, rel[0], atol=1e-3)


# ---------------------------------------------------------------------- calib.design.selection
@pytest.fixture(scope="module")
def irb_candidates():
    """The IRB 120's Model 1 (30 parameters) at 80 random configurations, the first 5 beyond
    joint 1's upper limit (infeasible)."""
    from calib.design import selection as sel
    from calib.fit.models import make_model
    from calib.robot.sampling import random_configurations

    irb = load_robot("abb_irb120")
    model = make_model("1", irb)
    q = random_configurations(irb, 80, np.random.default_rng(6))
    q[:5, 0] = irb.upper[0] + 0.1
    return model, q, sel.candidate_set(model, q)


def test_selection_refuses_a_bool_k_and_bad_fixed_lists(irb_candidates):
    """k = True is no number of configurations; fixed -1 is no candidate index (not numpy's
    last); a fixed index twice is refused; k fixed of k asked is a selection of them alone."""
    from calib.design import selection as sel
    from calib.errors import CalibError

    _, _, cands = irb_candidates
    with pytest.raises(CalibError, match="must be an integer, got True"):
        sel.select(cands, True)
    with pytest.raises(CalibError, match="fixed configuration -1 is not a candidate index"):
        sel.select(cands, 8, fixed=[-1])
    with pytest.raises(CalibError, match="listed twice"):
        sel.select(cands, 8, fixed=[6, 7, 6])
    s = sel.select(cands, 6, fixed=[10, 11, 12, 13, 14, 15])
    assert s.indices.tolist() == [10, 11, 12, 13, 14, 15] and s.exchanges == 0


def test_selection_counts_every_candidate_and_the_feasible_ones(irb_candidates):
    from calib.design import selection as sel

    _, _, cands = irb_candidates
    s = sel.select(cands, 6)
    assert (s.n_candidates, s.n_feasible) == (80, 75)
    assert s.refused.get("joint limits") == 5


def test_select_configurations_passes_its_options_on(irb_candidates):
    """Position only: a probe point's position in link 5's frame is 3 numbers, so of link 6's
    four parameters and the tool's two only three are seen: rank 27 of Model 1's 30 (with
    orientations all 30, and 6 configurations suffice); the sigmas, the fixed configurations
    and the validation configurations reach the candidate set (the same selection as
    candidate_set then select with them, and not the one without)."""
    from calib.design import selection as sel
    from calib.errors import CalibError

    model, q, cands = irb_candidates
    probe = np.eye(4)
    probe[:3, 3] = [0.08, 0.05, 0.12]
    with pytest.raises(CalibError, match="rank 27 of 30"):
        sel.select_configurations(model, q, 8, orientation=False, tool_T=probe)
    assert len(sel.select_configurations(model, q, 6).indices) == 6
    got = sel.select_configurations(model, q, 8, sigma_pos=2e-3)
    want = sel.select(sel.candidate_set(model, q, sigma_pos=2e-3), 8)
    assert got.score == pytest.approx(want.score) and got.score != pytest.approx(
        sel.select(cands, 8).score
    )
    fixed = sel.select_configurations(model, q, 8, fixed=[20, 30])
    assert fixed.indices[:2].tolist() == [20, 30]
    vq = q[40:50]
    got = sel.select_configurations(model, q, 8, "validation", validation_q=vq)
    want = sel.select(sel.candidate_set(model, q, validation_q=vq), 8, "validation")
    assert got.value == pytest.approx(want.value)
    assert got.value != pytest.approx(sel.select(cands, 8, "validation").value)


# ----------------------------------------------------------------------------- testbed.model
def _R(axis: str, angle: float) -> np.ndarray:
    """A rotation about a coordinate axis, written here (not calib.robot.transforms)."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _T(R: np.ndarray | None = None, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = p
    return T


def test_testbed_base_is_eq_21():
    """The testbed's BASE is Eq. 21 as printed: Tran(x, a0) Tran(y, b0) Rot(x, alpha0)
    Rot(y, beta0) Rot(z, theta0) Tran(z, d0), multiplied out here. Catches d0 along the world
    z and the rotations in another order."""
    from testbed.model import link_transforms

    e = {"a_0": 0.01, "b_0": -0.02, "alpha_0": 0.3, "beta_0": -0.2, "theta_0": 0.5, "d_0": 0.04}
    want = (
        _T(p=(e["a_0"], e["b_0"], 0.0))
        @ _T(_R("x", e["alpha_0"]))
        @ _T(_R("y", e["beta_0"]))
        @ _T(_R("z", e["theta_0"]))
        @ _T(p=(0.0, 0.0, e["d_0"]))
    )
    np.testing.assert_allclose(link_transforms(load_robot(), e)["0"], want, atol=1e-15)


def test_testbed_hinges_follow_the_kuka_joint_map():
    """The KUKA KR 6's joint map (calib/robots/kuka_kr6r900sixx.toml, read by hand): q1, q4
    and q6 turn the other way, q2 is offset by +90 deg and q3 by -90 deg."""
    from testbed.model import joint_values

    q = np.array([[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]])
    h = math.pi / 2
    want = [[-0.1, 0.2 + h, 0.3 - h, -0.4, 0.5, -0.6]]
    np.testing.assert_allclose(joint_values(load_robot("kuka_kr6r900sixx"), q), want, atol=1e-15)


def test_testbed_physics_overrides_win_over_the_description():
    """The IRB 120's [testbed] table says payload_kg = 1.0; physics_for(..., payload_kg=2.5)
    is 2.5, and without the override 1.0."""
    from testbed.model import physics_for

    irb = load_robot("abb_irb120")
    assert physics_for(irb).payload_kg == 1.0
    assert physics_for(irb, payload_kg=2.5).payload_kg == 2.5


@pytest.mark.parametrize(
    ("key", "table", "says"),
    [
        (
            "link_kg",
            {"1": 3, "2": 4, "3": -3, "4": 1, "5": 1, "6": 0.1},
            "link_kg.3: must be a number >= 0",
        ),
        ("link_kg", {"1": 3, "2": 4, "3": 3, "5": 1, "6": 0.1}, "link_kg: missing link '4'"),
        ("spring_stiffness", {"2": 7e4, "5": 1e3}, "spring_stiffness.5: no such link"),
    ],
    ids=["negative mass", "a link without mass", "a spring on the wrist"],
)
def test_testbed_refuses_a_bad_testbed_table(key, table, says):
    """A plain arm's [testbed] tables: masses >= 0 on every link of the chain, springs only on
    the joints that carry the weight (the IRB 120's 2 and 3): else one line naming the key."""
    from testbed.model import _by_link
    from testbed.parameters import TestbedError

    with pytest.raises(TestbedError, match=says):
        _by_link(load_robot("abb_irb120"), key, table)


def test_testbed_probe_bracket_is_the_documented_one():
    """150 mm out along the flange's z, 100 mm along its x, the probe turned 90 deg about the
    flange's y and twisted 5 deg about its own z (multiplied out here)."""
    from testbed.model import default_tool_T

    want = _T(_R("y", math.pi / 2) @ _R("z", math.radians(5.0)), (0.1, 0.0, 0.15))
    np.testing.assert_allclose(default_tool_T(), want, atol=1e-15)


def test_testbed_springs_are_not_held():
    """The joints the statics solves are not held by servos: the H4's 2 and 2' and a plain
    arm's weight-carrying joints (the IRB 120's 2 and 3) are springs, the rest held."""
    from testbed.model import layout

    h4 = layout(load_robot())
    assert h4.springs == ("joint_2", "joint_2p") and h4.held == (
        "joint_1",
        "joint_4",
        "joint_5",
        "joint_6",
    )
    irb = layout(load_robot("abb_irb120"))
    assert irb.springs == ("joint_2", "joint_3") and irb.held == (
        "joint_1",
        "joint_4",
        "joint_5",
        "joint_6",
    )


# ----------------------------------------------------------------------- testbed.model_build
def test_testbed_rod_and_box_inertias_by_hand():
    """A solid rod of mass m, length L, radius r about its centre: m (3 r^2 + L^2) / 12 across,
    m r^2 / 2 along; a box of half-sides h: m/3 (h_y^2 + h_z^2) etc.; two masses merged by the
    parallel-axis theorem: each one's own inertia plus m (|r|^2 I - r r^T)."""
    import mujoco

    from testbed.model_build import _add_inertial, _box_part, _rod_part

    mass, c, inertia = _rod_part(2.0, [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.1)
    assert mass == 2.0
    np.testing.assert_allclose(c, [0.0, 0.0, 0.5])
    across = 2.0 * (3 * 0.01 + 1.0) / 12
    np.testing.assert_allclose(inertia, np.diag([across, across, 0.5 * 2.0 * 0.01]), atol=1e-15)
    _, _, box = _box_part(3.0, [0.0, 0.0, 0.0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(box, np.diag([0.13, 0.10, 0.05]), atol=1e-15)  # 3/3 (h^2 + h^2)
    body = mujoco.MjSpec().worldbody.add_body()
    own = 1e-3 * np.eye(3)
    _add_inertial(
        body, [(1.0, np.array([0.2, 0.0, 0.0]), own), (1.0, np.array([-0.2, 0.1, 0.0]), own)]
    )
    # centre (0, 0.05, 0); r = (+-0.2, -+0.05, 0): sum m (|r|^2 I - r r^T), plus 2e-3 each axis
    assert body.mass == 2.0
    np.testing.assert_allclose(body.ipos, [0.0, 0.05, 0.0], atol=1e-15)
    xx, yy, zz = 2 * 0.05**2, 2 * 0.2**2, 2 * (0.2**2 + 0.05**2)
    xy = -2 * (0.2 * -0.05)  # - sum m r_x r_y
    np.testing.assert_allclose(
        body.fullinertia, [xx + 2e-3, yy + 2e-3, zz + 2e-3, xy, 0.0, 0.0], atol=1e-15
    )


@pytest.fixture(scope="module")
def irb_twin():
    from testbed.model_build import build_true_robot

    return build_true_robot(load_robot("abb_irb120"))


def test_testbed_twin_gravity_ranges_and_servos(irb_twin):
    """MuJoCo's own fields of the IRB 120's twin: gravity -9.81 m/s^2 along z; each joint
    limited to the description's range (its joint map is the identity); joint 1's servo the
    stiffer (kp 1e6 against the wrist's 1e5, as the builder's docstring says)."""
    m = irb_twin.model
    robot = irb_twin.robot
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -9.81])
    for j in range(len(robot.joints)):
        jid = m.joint(f"joint_{j + 1}").id
        assert m.jnt_limited[jid]
        np.testing.assert_allclose(m.jnt_range[jid], [robot.lower[j], robot.upper[j]])
    kp = {m.actuator(i).name: m.actuator_gainprm[i][0] for i in range(m.nu)}
    assert kp == {"actuator_1": 1e6, "actuator_4": 1e5, "actuator_5": 1e5, "actuator_6": 1e5}


# --------------------------------------------------------------------------- testbed.simulate
def test_simulate_splits_calibration_first_and_rounds_the_held_out_count():
    """9 configurations at 0.3 held out: 2.7 rounds to 3, the calibration rows first; a
    fraction of 1 (nothing to calibrate on) is refused."""
    from testbed.parameters import TestbedError
    from testbed.simulate import simulate

    sim = simulate(n_poses=9, seed=3, validation_fraction=0.3)
    assert sim.split == ["calibration"] * 6 + ["validation"] * 3
    with pytest.raises(TestbedError, match=r"validation fraction must be in \[0, 1\), got 1.0"):
        simulate(n_poses=3, seed=3, validation_fraction=1.0)


def test_simulate_a_later_session_depends_on_the_seed():
    """Session 2 of seeds 0 and 1: trackers placed differently (its streams are the seed's
    and the session's)."""
    from testbed.simulate import simulate

    a, b = (simulate(n_poses=3, seed=s, session=2) for s in (0, 1))
    assert np.abs(a.tracker.base_T - b.tracker.base_T).max() > 0.01


def test_simulate_session_mount_and_day_are_their_sizes():
    """The later session's probe mount moves the probe by SESSION_MOUNT_MM (3 mm) and turns
    it by SESSION_MOUNT_DEG (0.5 deg) in the flange frame; the day's strain (every a and d
    grown by it, recovered here from d_1) lies within +-2e-5 and takes both signs over 40
    draws."""
    from testbed.model import default_tool_T
    from testbed.simulate import session_set_up

    robot = load_robot()
    tool = default_tool_T()
    d1 = robot.link("1").d
    strains = []
    for k in range(40):
        new, errs = session_set_up(robot, tool, {}, np.random.default_rng(k))
        mount = np.linalg.inv(tool) @ new
        assert np.linalg.norm(mount[:3, 3]) == pytest.approx(3e-3, rel=1e-12)
        angle = math.acos(min(1.0, (np.trace(mount[:3, :3]) - 1) / 2))
        assert angle == pytest.approx(math.radians(0.5), rel=1e-6)
        strains.append(errs["d_1"] / d1)
    assert max(abs(s) for s in strains) <= 2e-5
    assert min(strains) < 0 < max(strains)


def test_simulate_field_keeps_the_effects_given():
    """--preset field with effects given (thermal growth alone): those effects, not field's."""
    import dataclasses

    from testbed.effects import Effects
    from testbed.model import physics_for
    from testbed.simulate import simulate

    robot = load_robot()
    given = Effects(thermal_strain=1e-5)
    physics = dataclasses.replace(physics_for(robot), effects=given)
    sim = simulate(n_poses=3, seed=0, preset="field", physics=physics)
    assert sim.true.physics.effects == given


def test_simulate_points_truth_has_a_split_per_row():
    """A reflector campaign's truth: one split per measured point, its configuration's."""
    from testbed.simulate import simulate, truth_dict

    sim = simulate(n_poses=4, seed=0, targets=3, validation_fraction=0.5)
    truth = truth_dict(sim)
    pm = sim.points
    assert truth["split"] == [sim.split[c] for c in pm.config] and len(truth["split"]) > 4


# ------------------------------------------------------------------------- testbed.parameters
@pytest.mark.parametrize(
    ("value", "says"),
    [
        (True, "d_1 must be a number, got True"),
        ("0.001", "d_1 must be a number, got '0.001'"),
        (float("nan"), "d_1 must be finite"),
    ],
    ids=["true", "text", "nan"],
)
def test_testbed_error_set_values_must_be_finite_numbers(value, says):
    """An error set (h4 simulate --errors E.json) takes JSON numbers only: `true` is no 1 m
    error, "0.001" no number, NaN no error; a name the robot does not have is refused. The
    bool and the text were read as 1.0 and 0.001 before review 8."""
    from testbed.parameters import TestbedError, check_errors

    robot = load_robot()
    with pytest.raises(TestbedError, match=re.escape(f"E.json: {says}")):
        check_errors(robot, {"d_1": value}, where="E.json")
    with pytest.raises(TestbedError, match=r"E\.json: unknown parameter 'a_9'"):
        check_errors(robot, {"a_9": 1e-3}, where="E.json")
    assert check_errors(robot, {"d_1": np.float64(1e-3), "a_2": 2}) == {"d_1": 1e-3, "a_2": 2.0}


def test_testbed_paper_preset_is_sec_3s():
    """Sec. 3: uniform in +-4e-3 on every parameter of the chain and the upper arm, none on
    the base or the tool frame 7, none on a passive link's theta (the H4's coupler 3p and
    lever 4p, which the description marks passive)."""
    from testbed.parameters import paper_errors

    robot = load_robot()
    passive = {lk.name for lk in robot.links if lk.joint == "passive"}
    assert passive == {"3p", "4p"}
    values = []
    for seed in range(20):
        e = paper_errors(robot, np.random.default_rng(seed))
        assert not [n for n in e if n.endswith(("_0", "_7"))]
        assert not [n for n in e if n.startswith("theta_") and n[6:] in passive]
        values += list(e.values())
    assert max(abs(v) for v in values) <= 4e-3 and min(values) < -3.9e-3 and max(values) > 3.9e-3


def test_testbed_realistic_preset_has_its_stated_sizes():
    """REALISTIC_SIGMA's reasons, as sample standard deviations over 400 seeded draws (within
    15 %, the estimate's own spread being 3.5 %): the loop's lengths 1 mm (Table V), another
    link's 0.3 mm, a joint zero offset 0.03 deg, a twist 0.02 deg, the base 1 mm, the tool
    0.2 mm; theta_0 and d_0 always 0 (they fold into link 1)."""
    from testbed.parameters import realistic_errors

    robot = load_robot()
    draws = [realistic_errors(robot, np.random.default_rng(s)) for s in range(400)]
    want = {
        "a_3p": 1.0e-3,
        "a_2": 1.0e-3,
        "a_1": 0.3e-3,
        "d_4": 0.3e-3,
        "theta_1": math.radians(0.03),
        "alpha_1": math.radians(0.02),
        "a_0": 1.0e-3,
        "d_7": 0.2e-3,
    }
    for name, sigma in want.items():
        assert np.std([d[name] for d in draws]) == pytest.approx(sigma, rel=0.15), name
    assert all(d["theta_0"] == 0.0 and d["d_0"] == 0.0 for d in draws)


def test_testbed_planar_loop_only_removes_every_out_of_plane_error():
    """The loop's links lose d, alpha and beta (what a planar closure cannot hold), keep theta
    and a; links outside the loop keep everything."""
    from testbed.parameters import loop_links, planar_loop_only

    robot = load_robot()
    loop = loop_links(robot)
    errors = {f"{k}_{n}": 1e-4 for n in (*loop, "1") for k in ("theta", "d", "a", "alpha", "beta")}
    kept = planar_loop_only(robot, errors)
    assert set(kept) == {f"{k}_{n}" for n in loop for k in ("theta", "a")} | {
        f"{k}_1" for k in ("theta", "d", "a", "alpha", "beta")
    }

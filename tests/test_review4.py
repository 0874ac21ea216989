"""Review 4: tests written against the mutations no one had written yet (scripts/mutate.py,
the block of review 4), each with its oracle outside the code under test: a hand computation,
scipy's rotations and distances, the description's own TOML edited by hand.

Areas: the palletizer's `[[loops]]` checks, its MJCF twin's planar loops, its in-plane check
and models; `--tool-mm` / `--tool-quat`; h4.toml; the coverage warning and the fit's
not-converged text; the batched chain and the kernels' switch; the sweep's start method; warm
starts; the local neighbour scores; and a real bug: a link name with `_` loaded but its
parameters (`kind_link`, split at the last `_`) could not be read back.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import types
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import distance
from scipy.spatial.transform import Rotation

from calib.errors import CalibError, DescriptionError
from calib.robot.description import ROBOTS_DIR, load_robot

PALLETIZER = "abb_irb460"


@pytest.fixture(scope="module")
def pallet():
    return load_robot(PALLETIZER)


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    text = (ROBOTS_DIR / f"{PALLETIZER}.toml").read_text()
    assert text.count(old) >= 1, old
    path = tmp_path / "edited.toml"
    path.write_text(text.replace(old, new, 1))
    return path


# --- a link name with '_' (a real bug: its parameters could not be read back) ----------------


@pytest.mark.parametrize("name", ["link_3", "0"])
def test_description_refuses_a_link_name_its_parameters_cannot_carry(tmp_path, name):
    """Before review 4 `link_3` loaded, its parameter `a_link_3` split at the last `_` into
    kind `a_link` and link `3`: the structure's nominal_value raised 'no parameter' (a report
    or export on it failed); `0` is the base frame's suffix (`a_0`)."""
    text = (ROBOTS_DIR / f"{PALLETIZER}.toml").read_text()
    path = tmp_path / "named.toml"
    path.write_text(re.sub(r'"3"', f'"{name}"', text))
    with pytest.raises(DescriptionError) as exc:
        load_robot(path)
    e = exc.value
    assert e.key == "name" and f"({name})" in e.table and str(path) in str(e)
    assert "\n" not in str(e)


# --- the [[loops]] checks ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "key", "text"),
    [
        ("singularity_margin_deg = 10.0\n\n[tool_frame]", "singularity_margin_deg = 90\n\n"
         "[tool_frame]", "singularity_margin_deg", "must be in [0, 90)"),
        ("singularity_margin_deg = 10.0\n\n[tool_frame]", "singularity_margin_deg = true\n\n"
         "[tool_frame]", "singularity_margin_deg", "must be in [0, 90)"),
        ('crank = "g"', 'crank = "r1"', "crank", "link 'r1' must not be passive"),
    ],
)  # fmt: skip
def test_description_refuses_loops_values_a_loop_cannot_take(tmp_path, old, new, key, text):
    path = _edited(tmp_path, old, new)
    with pytest.raises(DescriptionError) as exc:
        load_robot(path)
    assert exc.value.key == key and text in str(exc.value), str(exc.value)


def test_description_refuses_a_chain_link_given_a_parent(tmp_path):
    path = _edited(tmp_path, 'name = "3"\n', 'name = "3"\nparent = "1"\n')
    with pytest.raises(DescriptionError, match="a chain link has its place") as exc:
        load_robot(path)
    assert exc.value.key == "'3' parent"


def test_description_refuses_an_undescribed_parent(tmp_path):
    path = _edited(tmp_path, 'parent = "t"', 'parent = "tt"')
    with pytest.raises(DescriptionError, match="link 'tt' is not described"):
        load_robot(path)


# --- --tool-mm / --tool-quat ------------------------------------------------------------------


def _options(**kw):
    from calib.cli.common import _fit_options

    args = dict(noise_mm=0.05, noise_deg=0.01, no_robust=False, rejection="neighbours",
                prior="default", no_tool=False, tool_mm=None, tool_quat=None)  # fmt: skip
    args.update(kw)
    return _fit_options(argparse.Namespace(**args))


def test_tool_quat_is_w_first_and_keeps_the_tool_mm_position():
    """--tool-quat QW,QX,QY,QZ of 90 deg about x, --tool-mm 10,20,-150: scipy (x, y, z, w)."""
    h = math.sqrt(0.5)
    opts = _options(tool_mm="10,20,-150", tool_quat=f"{h},{h},0,0")
    np.testing.assert_allclose(opts.tool_position, [0.010, 0.020, -0.150], atol=1e-15)
    want = Rotation.from_quat([h, 0, 0, h]).as_matrix()
    np.testing.assert_allclose(opts.tool_T[:3, :3], want, atol=1e-12)
    np.testing.assert_allclose(opts.tool_T[:3, 3], [0.010, 0.020, -0.150], atol=1e-15)


@pytest.mark.parametrize("quat", ["0,0,0,0", "nan,0,0,1"])
def test_a_tool_quat_of_no_rotation_is_refused_not_a_nan_frame(quat):
    with pytest.raises(CalibError, match="--tool-quat: expected a quaternion"):
        _options(tool_mm="0,0,-150", tool_quat=quat)


def test_tool_mm_with_no_tool_is_refused():
    with pytest.raises(CalibError, match="not with --no-tool"):
        _options(no_tool=True, tool_mm="0,0,-150")


# --- h4.toml ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "key", "said"),
    [
        ("noise_mm = 0\n", "noise_mm", "is not a positive number"),
        ('robt = "smart_h4"\n', "robt", "unknown key 'robt'"),
    ],
)
def test_h4_toml_refuses_a_zero_noise_and_a_misspelt_key(tmp_path, text, key, said):
    from calib.cli.campaign import read_settings

    path = tmp_path / "h4.toml"
    path.write_text(text)
    with pytest.raises(CalibError) as exc:
        read_settings(path)
    assert exc.value.column == key and str(path) in str(exc.value) and said in str(exc.value)


def test_h4_toml_round_trips_what_init_writes(tmp_path):
    from calib.cli.campaign import read_settings, write_settings

    values = {"robot": "smart_h4", "model": "parallelogram", "noise_mm": 0.05, "noise_deg": 0.01}
    path = tmp_path / "h4.toml"
    write_settings(path, values, force=False)
    assert read_settings(path) == values


def test_init_refuses_a_zero_noise_and_writes_nothing(tmp_path, monkeypatch, capsys):
    from calib.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["init", "--robot", "smart_h4", "--noise-mm", "0"]) == 2
    assert "--noise-mm 0.0: must be positive" in capsys.readouterr().err
    assert not (tmp_path / "h4.toml").exists()


def test_config_as_the_last_argument_is_no_traceback(tmp_path, monkeypatch):
    from calib.cli.campaign import find_campaign

    monkeypatch.chdir(tmp_path)
    assert find_campaign(["check", "data.csv", "--config"]).path is None


def test_settings_fill_neither_h4_runs_robot_nor_compensates_model_check(tmp_path):
    from calib.cli.campaign import Campaign
    from calib.cli.dispatch import build_parser
    from testbed.cli import register

    settings = Campaign(tmp_path / "h4.toml", {"robot": PALLETIZER, "model": "serial"})
    parser = build_parser([register], settings)
    run = parser.parse_args(["run", "table4"])
    assert run.robot is None  # the experiment's own default robot
    comp = parser.parse_args(["compensate", "p.json", "t.csv", "--out", "j.csv"])
    assert comp.model is None and comp.robot == PALLETIZER


# --- coverage and the not-converged text ------------------------------------------------------


def _cal(ranges, poor=(), prior=None):
    extra = {"coverage": {"joint_ranges_deg": ranges, "poorly_determined": list(poor)}}
    if prior is not None:
        extra["prior"] = prior
    robot = SimpleNamespace(joint_columns=tuple(ranges))
    return SimpleNamespace(extra=extra, model=SimpleNamespace(robot=robot), iterations=25)


@pytest.mark.parametrize(("n_out", "more"), [(5, None), (7, "and 2 more")])
def test_coverage_warning_counts_the_rows_it_does_not_name(n_out, more):
    from calib.fit.coverage import outside_warning

    cal = _cal({"q1_deg": [-10.0, 10.0]})
    q = np.radians(np.r_[np.zeros(3), np.full(n_out, 20.0)])[:, None]
    text = outside_warning(cal, q, [f"row {i + 2}" for i in range(len(q))], "f.csv")
    assert text is not None and f"{n_out} of {len(q)} rows" in text
    assert "row 5" in text and "row 2," not in text
    assert ("more" not in text) if more is None else (more in text)


def test_the_campaigns_own_extreme_rows_are_inside_its_ranges():
    from calib.fit.coverage import covered_ranges, outside

    q = np.radians([[-12.5, 3.0], [7.25, -40.0], [0.0, 0.0]])
    robot = SimpleNamespace(joint_columns=("q1_deg", "q2_deg"))
    ranges = covered_ranges(robot, q)
    assert ranges == {"q1_deg": pytest.approx([-12.5, 7.25]), "q2_deg": pytest.approx([-40, 3])}
    assert not outside(ranges, robot.joint_columns, q).any()
    beyond = q + np.radians([[-1e-3, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert outside(ranges, robot.joint_columns, beyond).tolist() == [True, False, False]


def test_not_converged_names_the_worst_three():
    from calib.fit.coverage import not_converged_text

    worst_first = [("d_4", 900.0), ("a_3", 400.0), ("beta_2", 90.0), ("d_5", 20.0)]
    poor = [{"parameter": p, "inflation": f, "with": []} for p, f in worst_first]
    text = not_converged_text(_cal({"q1_deg": [0.0, 1.0]}, poor, {"enabled": True}))
    assert "after 25 iterations" in text and "4 poorly determined parameters" in text
    assert "worst d_4, a_3, beta_2:" in text and "--prior" not in text


def test_a_covered_range_of_three_numbers_is_refused():
    from calib.fit.coverage import checked_coverage

    with pytest.raises(CalibError, match=r"coverage.joint_ranges_deg.q1_deg must be"):
        checked_coverage({"joint_ranges_deg": {"q1_deg": [0.0, 1.0, 2.0]}}, "P.json")


# --- the batched chain and the kernels' switch -------------------------------------------------


def test_link_matrices_are_the_transposed_dh_constant_part():
    """Frame i + 1 = Gr_i @ [Rx(alpha) Ry(beta), (a, 0, d)]: the (4 x 4) CT combines Gr_i's
    columns, so CT is that matrix transposed (scipy's intrinsic XY Euler angles)."""
    from calib.robot.chain_batch import link_matrices

    d, a = np.array([0.3, -0.1]), np.array([0.05, 0.7])
    alpha, beta = np.array([0.4, -1.1]), np.array([0.02, -0.3])
    CT = link_matrices(d, a, alpha, beta)
    for i in range(2):
        M = np.eye(4)
        M[:3, :3] = Rotation.from_euler("XY", [alpha[i], beta[i]]).as_matrix()
        M[:3, 3] = [a[i], 0.0, d[i]]
        np.testing.assert_allclose(CT[i], M.T, atol=1e-15)


def test_batched_poses_are_the_flange_times_the_tool():
    from calib.robot.chain_batch import matrices, poses

    rng = np.random.default_rng(4)
    F = np.tile(np.eye(4), (3, 1, 1))
    F[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(3, 3))).as_matrix()
    F[:, :3, 3] = rng.normal(size=(3, 3))
    G = np.moveaxis(F[:, :3, :].swapaxes(-1, -2), 0, -1)  # (4, 3, N): the columns
    np.testing.assert_allclose(matrices(G), F, atol=1e-15)
    tool = np.eye(4)
    tool[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_matrix()
    tool[:3, 3] = [0.01, -0.02, 0.15]
    np.testing.assert_allclose(poses(G, tool), F @ tool, atol=1e-14)


def test_a_numba_whose_cache_cannot_be_read_counts_as_cached():
    """No note (and no crash) where numba's cache folder cannot be found: a note every time
    would say 'compiling' on every large fit."""
    from calib.robot.chain_batch import kernels_cached

    assert kernels_cached(SimpleNamespace(evaluate=SimpleNamespace())) is True


def test_kernels_are_used_from_exactly_the_threshold(monkeypatch):
    from calib.robot import chain_batch

    calls = []
    monkeypatch.setattr(chain_batch, "use_kernels", lambda: calls.append(1))
    chain_batch.use_kernels_for(chain_batch.COMPILED_MIN_POSES - 1)
    assert calls == []
    chain_batch.use_kernels_for(chain_batch.COMPILED_MIN_POSES)
    assert calls == [1]


@pytest.mark.parametrize("cached", [True, False])
def test_the_compile_note_only_when_the_cache_lacks_the_kernels(monkeypatch, tmp_path, capsys,
                                                                cached):  # fmt: skip
    import calib.robot
    from calib.robot import chain_batch

    if cached:
        (tmp_path / "kernels_pose.evaluate-12.py312.nbi").write_text("")
    fake = types.ModuleType("calib.robot.kernels_pose")
    fake.evaluate = SimpleNamespace(_cache=SimpleNamespace(_cache_path=str(tmp_path)))  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "calib.robot.kernels_pose", fake)
    monkeypatch.setattr(calib.robot, "kernels_pose", fake, raising=False)
    monkeypatch.setitem(chain_batch._KERNELS, "on", False)
    chain_batch.use_kernels()
    assert chain_batch.compiled()
    said = "compiling the fit's kernels" in capsys.readouterr().err
    assert said is not cached


# --- the sweep's start method -------------------------------------------------------------------


def test_sweep_workers_fork_on_linux_only_and_refuse_another_method(monkeypatch):
    from testbed import sweep_worker

    monkeypatch.delenv(sweep_worker.START_METHOD_ENV, raising=False)
    monkeypatch.setattr(sys, "platform", "darwin")
    assert sweep_worker.start_method() == "spawn"
    monkeypatch.setattr(sys, "platform", "linux")
    assert sweep_worker.start_method() == "fork"
    monkeypatch.setenv(sweep_worker.START_METHOD_ENV, "forkserver")
    with pytest.raises(CalibError, match="expected fork or spawn"):
        sweep_worker.start_method()


# --- warm starts --------------------------------------------------------------------------------


def test_applied_names_only_the_models_own_dropped_parameters():
    from calib.fit.identify import FitOptions
    from calib.fit.models import make_model
    from calib.fit.warm_start import Start, applied

    model = make_model("serial", load_robot("smart_h4"))
    first, second = model.parameters[4], model.parameters[5]
    start = Start({second: 0.25}, dropped=((first, "unidentifiable"), ("G9", "not this model")))
    restricted, options, dropped = applied(model, FitOptions(start=start))
    assert dropped == ((first, "unidentifiable"),)
    assert restricted.parameters == tuple(n for n in model.parameters if n != first)
    x0 = dict(zip(restricted.parameters, options.x0))
    assert x0[second] == 0.25 and x0[model.parameters[0]] == 0.0 and options.start is None


def test_warm_problem_starts_a_probes_rotation_as_r_times_r0_transposed():
    """R = exp(d) R0: d is R R0^T's rotation vector (scipy), in the measurement frame."""
    from calib.fit.warm_start import Start, warm_problem

    R0 = Rotation.from_rotvec([0.2, -0.5, 1.0]).as_matrix()
    R = Rotation.from_rotvec([0.25, -0.45, 1.1]).as_matrix()
    names = ("a_1", "b_1", "T_rx", "T_ry", "T_rz")
    problem = SimpleNamespace(
        names=names, rows=SimpleNamespace(names=["T"]), turn=np.array([[True, True, True]]),
        R0=np.array([R0]), start=lambda: np.array([0.0, 0.75, 0.0, 0.0, 0.0]),
    )  # fmt: skip
    got, x, dropped = warm_problem(problem, Start({"a_1": 0.1}, rotations={"T": R}), None)
    want = (Rotation.from_matrix(R) * Rotation.from_matrix(R0).inv()).as_rotvec()
    assert got is problem and dropped == {}
    np.testing.assert_allclose(x[:2], [0.1, 0.75])  # b_1 at the problem's own start
    np.testing.assert_allclose(x[2:], want, atol=1e-12)


# --- the local neighbour scores -----------------------------------------------------------------


def test_self_first_puts_each_configuration_first_whatever_the_tie_order():
    from calib.fit.residual_scores import _self_first

    nb = np.array([[1, 0, 2], [0, 1, 2], [2, 0, 1]])
    np.testing.assert_array_equal(_self_first(nb), [[0, 1, 2], [1, 0, 2], [2, 0, 1]])


def test_neighbourhoods_nearest_other_and_lists_by_brute_force():
    from calib.fit.residual_scores import _embedding, _neighbourhoods

    q = np.random.default_rng(7).uniform(-2, 2, size=(30, 4))
    X = _embedding(q)
    has = np.ones((30, 6), bool)
    has[::3, 3:] = False  # orientation on two configurations of three
    D = distance.cdist(X, X)
    nearest, groups = _neighbourhoods(X, has, 5)
    np.fill_diagonal(D, np.inf)
    np.testing.assert_allclose(nearest, D.min(axis=1), rtol=1e-12)
    assert [g[2] for g in groups] == [[0, 1, 2], [3, 4, 5]]
    cfg, nb, _ = groups[1]
    assert len(cfg) == 20 and nb.shape == (20, 5)
    np.testing.assert_array_equal(nb[:, 0], np.arange(20))
    Dg = distance.cdist(X[cfg], X[cfg])
    np.testing.assert_array_equal(np.sort(nb, axis=1), np.sort(np.argsort(Dg, axis=1)[:, :5], 1))


def test_local_blocks_keep_each_system_within_local_measurements():
    from calib.fit.residual_scores import LOCAL_MEASUREMENTS, NEIGHBOURS, _LocalBlocks

    q = np.random.default_rng(3).uniform(-1.5, 1.5, size=(60, 6))
    sizes = [9] * 40 + [18] * 20  # three SMRs, and six on a third of the configurations
    ends = np.cumsum(sizes)
    blocks = [np.arange(e - s, e) for s, e in zip(sizes, ends)]
    local = _LocalBlocks(SimpleNamespace(centres=q, blocks=blocks))
    k = min(NEIGHBOURS, LOCAL_MEASUREMENTS // 18)
    assert local.nb.shape == (60, k)
    X = np.concatenate([np.cos(q), np.sin(q)], axis=1)  # the chord embedding, written again
    D = distance.cdist(X, X)
    np.fill_diagonal(D, np.inf)
    np.testing.assert_allclose(local.nearest, D.min(axis=1), rtol=1e-12)


# --- the palletizer: experiments' tool, MJCF twin's planar loops, in-plane check, models ------


def test_experiments_give_a_tool_to_a_levelled_flange_only(pallet):
    from testbed.experiments.twins import fit_tool_T

    T = np.eye(4)
    T[2, 3] = -0.2
    assert fit_tool_T(load_robot("smart_h4"), T) is None
    np.testing.assert_array_equal(fit_tool_T(pallet, T), T)


def test_mjcf_planar_loops_put_back_the_loop_links_tilts_and_say_so(pallet):
    from testbed.export_double_loop import planar_loops

    r1 = pallet.link("r1")
    moved = replace(r1, d=r1.d + 1e-3, alpha=r1.alpha + math.radians(0.5), a=r1.a + 2e-3)
    robot = replace(pallet, links=tuple(moved if lk.name == "r1" else lk for lk in pallet.links))
    flat, left = planar_loops(robot, pallet)
    out = flat.link("r1")
    assert (out.d, out.alpha, out.a) == (r1.d, r1.alpha, pytest.approx(r1.a + 2e-3))
    assert left == ["d_r1 = 1 mm", "alpha_r1 = 0.5 deg"]


def test_in_plane_check_refuses_a_tilt_and_takes_a_zero(pallet):
    from testbed.double_loop_sim import check_in_plane
    from testbed.parameters import TestbedError

    check_in_plane(pallet, {"d_r1": 0.0, "a_r1": 1e-3, "alpha_4": 1e-3})
    with pytest.raises(TestbedError, match="alpha_r1: the abb_irb460 twin"):
        check_in_plane(pallet, {"alpha_r1": 1e-3})


def test_a_palletizer_refuses_a_model_option_it_is_not_built_for(pallet):
    from calib.fit.models import ModelNotApplicableError, make_model

    with pytest.raises(ModelNotApplicableError, match="not built for a robot with"):
        make_model("parallelogram+transmission", pallet)


# --- the exports' units at the edge ---------------------------------------------------------


@pytest.fixture(scope="module")
def plain_cal():
    """A calibration of the IRB 120 by hand: its nominal values, a known deviation and std of
    d_1 (+2 mm, std 0.1 mm) and of theta_2 (-0.5 deg, std 0.01 deg), turned frames."""
    from calib.fit.calibration import Calibration
    from calib.fit.models import make_model

    model = make_model("serial", load_robot("abb_irb120"))
    x = np.zeros(len(model.parameters))
    var = np.zeros(len(x))
    i, j = model.parameters.index("d_1"), model.parameters.index("theta_2")
    x[i], var[i] = 2e-3, 1e-4**2
    x[j], var[j] = math.radians(-0.5), math.radians(0.01) ** 2
    base, tool = np.eye(4), np.eye(4)
    base[:3, :3] = Rotation.from_euler("xyz", [10.0, -20.0, 30.0], degrees=True).as_matrix()
    base[:3, 3] = [1.5, -0.25, 0.125]
    tool[:3, :3] = Rotation.from_euler("xyz", [0.0, 0.0, 45.0], degrees=True).as_matrix()
    tool[:3, 3] = [0.0, 0.01, 0.2]
    return Calibration(model=model, x=x, cov=np.diag(var), base_T=base, tool_T=tool,
                       iterations=3, converged=True, history=(), sigma_pos=5e-5,
                       sigma_rot=math.radians(0.01), variance_factor=1.0, n_poses=20)  # fmt: skip


def test_controller_table_in_mm_and_deg_with_its_std(plain_cal):
    from calib.use.export import parameter_table

    robot = load_robot("abb_irb120")
    rows = {r["link"]: r for r in parameter_table(plain_cal)}
    assert float(rows["1"]["d_mm"]) == pytest.approx(robot.link("1").d * 1e3 + 2.0, abs=1e-6)
    assert rows["1"]["d_std_mm"] == "0.100000"
    want = math.degrees(robot.link("2").theta) - 0.5
    assert float(rows["2"]["zero_offset_deg"]) == pytest.approx(want, abs=1e-6)
    assert rows["2"]["zero_offset_std_deg"] == "0.010000"


def test_controller_tables_frames_in_mm_and_fixed_axis_rpy_degrees(plain_cal):
    """The frames' rows against scipy's extrinsic xyz angles of the frames built by hand."""
    from calib.use.export import parameter_table_markdown

    text = parameter_table_markdown(plain_cal)
    rows = {}
    for line in text.splitlines():
        if line.startswith(("| measurement from base |", "| flange from probe |")):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = [float(c) for c in cells[1:]]
    base = rows["measurement from base"]
    np.testing.assert_allclose(base, [1500.0, -250.0, 125.0, 10.0, -20.0, 30.0], atol=1e-6)
    np.testing.assert_allclose(rows["flange from probe"], [0, 10, 200, 0, 0, 45], atol=1e-6)


def test_summary_units_of_base_offsets_angles_and_gains():
    from calib.use.export import _unit

    assert _unit("b_0") == (1e3, "mm") and _unit("a_0") == (1e3, "mm")
    assert _unit("d_4") == (1e3, "mm") and _unit("beta_2")[1] == "deg"
    assert _unit("G1") == (math.degrees(1.0), "deg")


def test_targets_table_states_a_probes_rotation_in_the_probe_frame():
    """A second 6-DoF probe turned +30 deg about the probe frame's z: rotation vector
    (0, 0, 30) deg, offset and std in mm."""
    from calib.fit.calibration import TargetOffset
    from calib.use.export import targets_markdown

    R = Rotation.from_rotvec([0.0, 0.0, math.radians(30.0)]).as_matrix()
    t = TargetOffset("P2", np.array([0.1, 0.0, -0.02]), np.array([1e-5, 2e-5, 0.0]), True, R,
                     np.radians([0.001, 0.002, 0.003]))  # fmt: skip
    line = targets_markdown([t]).splitlines()[-1]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells == ["P2", "100.0000, 0.0000, -20.0000", "0.0100, 0.0200, 0.0000",
                     "0.00000, 0.00000, 30.00000", "0.00100, 0.00200, 0.00300"]  # fmt: skip


def test_description_refuses_a_link_named_as_its_tool_frame(tmp_path):
    """The virtual tool frame after link 6 is link `7` (the paper's frame 7): a description
    whose lever is named `7` loaded with two links of that name, their parameters (`a_7`,
    ...) one and the same. Catches the tool frame's name given without the check, and a
    check against other names than the description's links."""
    text = (ROBOTS_DIR / "smart_h4.toml").read_text()
    assert load_robot(ROBOTS_DIR / "smart_h4.toml").tool_link.name == "7"
    path = tmp_path / "lever7.toml"
    path.write_text(text.replace('"4p"', '"7"'))
    with pytest.raises(DescriptionError) as exc:
        load_robot(path)
    e = exc.value
    assert e.table == "tool_frame" and str(path) in str(e) and "'7'" in str(e), str(e)
    assert "\n" not in str(e)
    renamed = tmp_path / "lever8.toml"
    renamed.write_text(text.replace('"4p"', '"8"'))
    assert load_robot(renamed).tool_link.name == "7"  # another name loads

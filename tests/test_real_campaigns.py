"""Issue 31, item 1: fits that converge on narrow and real campaigns, beside an independent
reference fit (tests/reference_fit.py: scipy's LM on a redundant product-of-exponentials
model of this file's own, not calib's code), fold by fold.

- Simulated narrow campaigns (tests/narrow.py: a 6 x 6 x 6 grid of joints 1-3 within +-15 deg
  of one configuration, the wrist within +-3 deg, one reflector, the `field` effects, seeds
  0-4): every fold converges in at most 25 iterations with and without the prior; without it
  the held-out error is at most the reference's; over the whole workspace (the testbed's
  truth anywhere in the tracker's view) the prior is clearly better than the plain fit,
  while within 10 % of it on the held-out rows.
- The FANUC R-2000iC/165F tracker campaign (Boby & Klimchik, where a copy is on the machine)
  and FIGAROH's UR10e camera campaign: every fold converges in at most 25 iterations, the
  held-out error is at most the reference's (fold by fold within 2 %, pooled at most), and
  the prior keeps the link deviations plausible.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from calib.data.dataset import read_dataset
from calib.fit.crossvalidation import assign_folds, crossvalidate
from calib.fit.identify import FitOptions
from calib.fit.models import make_model
from calib.robot.description import load_robot
from tests import narrow
from tests.conftest import rx
from tests.reference_fit import fit_reference, screws_from_axes

MAX_ITERATIONS = 25


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory):
    folder = tmp_path_factory.mktemp("narrow")
    return [narrow.campaign(seed, folder) for seed in range(5)]


@pytest.fixture(scope="module")
def fits(campaigns):
    return {(c.seed, prior): narrow.h4_folds(c, prior) for c in campaigns for prior in (0, 1)}


@pytest.mark.slow
def test_narrow_campaigns_converge_in_a_handful_of_iterations(fits):
    """Every fold of every seed converges (the step or gain criterion, not the iteration
    limit) in at most 25 iterations, with and without the prior. Catches the constant 1e-6
    damping this replaced (50 iterations, none converged, on such grids) and a convergence
    test on the cost's gain alone (it creeps on along the valley)."""
    for (seed, prior), cv in fits.items():
        for f in cv.folds:
            assert f.error is None, (seed, prior, f.error)
            assert f.converged and f.iterations <= MAX_ITERATIONS, (
                seed, prior, f.fold, f.iterations, f.stopped,
            )  # fmt: skip


@pytest.mark.slow
def test_narrow_campaigns_plain_fit_at_most_the_reference(campaigns, fits):
    """Without the prior, h4's held-out mean (pooled over the folds) is at most the reference
    fit's on the same folds, seed by seed (0.1 % for rounding), and no fold is more than 1 %
    worse. Catches a fit that stops short in the valley (the creeping fit was 26 % worse on
    the issue's campaign) or a model that lost a direction the reference has."""
    for c in campaigns:
        ours = narrow.held_out_mm(fits[(c.seed, 0)])
        ref, _ = narrow.reference_folds(c)
        assert ours.mean() <= 1.001 * ref.mean(), (c.seed, ours, ref)
        assert np.all(ours <= 1.01 * ref), (c.seed, ours, ref)


@pytest.mark.slow
def test_the_prior_holds_the_workspace_and_costs_nothing_on_the_grid(campaigns, fits):
    """Over the whole workspace the prior's error is below half the plain fit's on every seed
    (and its mean over the seeds below a third), while its held-out error on the grid is within
    10 % of the plain fit's. Catches a prior too weak to hold the valley's directions (the
    workspace error of the plain fit, mm), one so strong it bends what the grid determines
    (the held-out error rises), and a prior centred elsewhere than nominal."""
    ws_none, ws_prior = [], []
    for c in campaigns:
        none, prior = fits[(c.seed, 0)], fits[(c.seed, 1)]
        ws_none.append(narrow.workspace_mm(none, c).mean())
        ws_prior.append(narrow.workspace_mm(prior, c).mean())
        assert ws_prior[-1] < 0.5 * ws_none[-1], (c.seed, ws_prior[-1], ws_none[-1])
        held_none, held_prior = narrow.held_out_mm(none), narrow.held_out_mm(prior)
        assert held_prior.mean() <= 1.10 * held_none.mean(), (c.seed, held_prior, held_none)
    assert np.mean(ws_prior) < np.mean(ws_none) / 3.0, (ws_prior, ws_none)


# ---- the real campaigns ---------------------------------------------------------------------


def _compare_real(data, model, options, screws, qpos, target, x_start, k, in_order=False,
                  rotations=None, sigma=(1.0, 1.0)):  # fmt: skip
    """h4's folds with and without the prior, and the reference's held-out errors per fold."""
    out = {}
    for prior in (False, True):
        out[prior] = crossvalidate(
            model, data, FitOptions(**options, prior=prior), (0.05, math.radians(10.0)),
            k=k, seed=0, in_order=in_order,
        )  # fmt: skip
    folds = assign_folds(data, k, 0, in_order)
    ref = []
    for f in range(int(folds.max()) + 1):
        tr, te = folds != f, folds == f
        fit = fit_reference(
            screws, qpos[tr], target[tr], data.positions[tr],
            None if rotations is None else rotations[tr], sigma, x_start,
        )  # fmt: skip
        p = fit.predict(qpos[te], target[te])
        p = p if rotations is None else p[:, :3, 3]
        ref.append(np.linalg.norm(p - data.positions[te], axis=1) * 1e3)
    return out, ref


def _check_real(out, ref):
    """Every fold converges within 25 iterations with and without the prior; without it the
    held-out error is at most the reference's pooled (0.1 % for rounding) and within 2 % fold
    by fold."""
    for prior, cv in out.items():
        for f in cv.folds:
            assert f.error is None and f.converged, (prior, f.fold, f.error, f.stopped)
            assert f.iterations <= MAX_ITERATIONS, (prior, f.fold, f.iterations)
    ours = [f.held_out.position_mm for f in out[False].folds]
    pooled_ours, pooled_ref = np.concatenate(ours).mean(), np.concatenate(ref).mean()
    assert pooled_ours <= 1.001 * pooled_ref, (pooled_ours, pooled_ref)
    for o, r in zip(ours, ref):
        assert o.mean() <= 1.02 * r.mean(), (o.mean(), r.mean())
    return pooled_ours, pooled_ref


@pytest.mark.slow
def test_fanuc_tracker_campaign_folds_beside_the_reference(tmp_path):
    """Boby & Klimchik's R-2000iC/165F campaign (three SMRs, 36 configurations; skipped when
    no copy is on the machine), 6 folds, `serial`: every fold converges within 25
    iterations; h4 without the prior at most the reference (the URDF's joint axes chained
    here, fanuc_driver's J2/J3 coupling); with the prior the held-out error within 2 % of
    that, and no link deviation beyond 10 mm or 0.5 deg. Catches the creeping fit, a prior
    that bends a well-determined fit, or deviations that wander off."""
    from tests.test_real_fanuc import URDF, _convert, _real_source, fanuc_to_urdf, urdf_frames

    src = _real_source(tmp_path)
    out_csv = tmp_path / "fanuc.csv"
    assert _convert(src, out_csv).returncode == 0
    robot = load_robot("fanuc_r2000ic165f")
    data = read_dataset(out_csv, robot.joint_columns)
    F = urdf_frames(np.zeros(6))
    joints = {j.get("name"): j for j in ET.parse(URDF).getroot().iter("joint")}
    local = [joints[f"joint_{i + 1}"].find("axis").get("xyz").split() for i in range(6)]
    axes = [F[i][:3, :3] @ np.array([float(v) for v in local[i]]) for i in range(6)]
    S = screws_from_axes(np.array(axes), np.array([F[i][:3, 3] for i in range(6)]))
    names = sorted({t.strip() for t in data.extra["target"]})
    target = np.array([names.index(t.strip()) for t in data.extra["target"]])
    out, ref = _compare_real(
        data, make_model("serial", robot), {"sigma_pos": 0.05e-3, "robust": False}, S,
        fanuc_to_urdf(data.q), target, np.tile(F[6][:3, 3], (len(names), 1)), 6,
        sigma=(0.05e-3, 1.0),
    )  # fmt: skip
    ours, _ = _check_real(out, ref)
    with_prior = np.concatenate([f.held_out.position_mm for f in out[True].folds]).mean()
    assert with_prior <= 1.02 * ours
    _plausible(out[True], robot, 10e-3, math.radians(0.5))


@pytest.mark.slow
def test_ur10e_camera_campaign_folds_beside_the_reference(tmp_path):
    """FIGAROH's UR10e campaign (23 poses, a camera: 2-4 mm residuals), 5 folds in file
    order, `serial`, --noise-mm 1.5 --noise-deg 0.3 as the walkthrough: every fold converges
    within 25 iterations; h4 without the prior at most the reference (UR's DH table chained
    here); with the prior the held-out error no worse than without (it is better: the plain
    fit moves a_2 and a_3 by ~20 mm, which the prior holds) and its link deviations within
    10 mm. Catches a prior that is not applied, or a plain fit stopped short."""
    from tests.test_ur10e import DATA, JOINTS, UR10E_DH, _converter

    out_csv = tmp_path / "ur10e.csv"
    assert _converter().main([str(DATA), "--joints", JOINTS, "--out", str(out_csv)]) == 0
    robot = load_robot("ur10e")
    data = read_dataset(out_csv, robot.joint_columns)
    T, axes, points = np.eye(4), [], []
    for d, a, alpha in UR10E_DH:  # the joint axis is z of the frame before it (standard DH)
        axes.append(T[:3, 2].copy())
        points.append(T[:3, 3].copy())
        A = np.eye(4)
        A[:3, :3], A[:3, 3] = rx(alpha), [a, 0.0, d]
        T = T @ A
    sigma = (1.5e-3, math.radians(0.3))
    S = screws_from_axes(np.array(axes), np.array(points))
    out, ref = _compare_real(
        data, make_model("serial", robot),
        {"sigma_pos": sigma[0], "sigma_rot": sigma[1], "robust": False}, S, data.q,
        np.zeros(len(data), int), T[:3, 3][None], 5, in_order=True, rotations=data.rotations,
        sigma=sigma,
    )  # fmt: skip
    ours, _ = _check_real(out, ref)
    with_prior = np.concatenate([f.held_out.position_mm for f in out[True].folds]).mean()
    assert with_prior <= ours
    _plausible(out[True], robot, 10e-3, math.radians(10.0))


def _plausible(cv, robot, length: float, angle: float) -> None:
    """Every fold's chain-link deviations (not the base or tool frames) within the bounds."""
    links = set(robot.all_link_names(tool=False))
    for f in cv.folds:
        for name, v in f.calibration.parameters.items():
            kind, _, link = name.rpartition("_")
            if link not in links:
                continue
            bound = length if kind in ("a", "b", "d") else angle
            assert abs(v) <= bound, (f.fold, name, v)


def test_reference_model_reproduces_a_hand_chain():
    """The reference model with no errors is the product of exponentials: a planar arm of two
    z-axis joints 1 m apart, q = (90, -90) deg, puts the point (2, 0, 0) at (1, 1, 0) by hand.
    Catches a twist built as w x p (the axis through -p) or the joints chained in reverse."""
    from tests.reference_fit import ReferenceFit

    S = screws_from_axes(np.array([[0, 0, 1.0], [0, 0, 1.0]]), np.array([[0, 0, 0], [1.0, 0, 0]]))
    fit = ReferenceFit(S, np.zeros(6 + 12 + 3), 1, False)
    fit.p[-3:] = [2.0, 0.0, 0.0]
    p = fit.predict(np.radians([[90.0, -90.0]]), np.array([0]))
    np.testing.assert_allclose(p[0], [1.0, 1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("frames", [False, True])
def test_reference_jacobian_is_the_central_difference(frames):
    """The reference fit's analytic Jacobian (what lets LM converge in a few evaluations) equals
    scipy's central differences of its residuals, for reflector points and for 6-DoF frames, at
    random screws, errors of tenths of a radian and decimetres, two targets. Catches a lever
    arm about the wrong origin, a missing left Jacobian of the rotation vector, or the rotation
    residual's sign."""
    from scipy.optimize._numdiff import approx_derivative
    from scipy.spatial.transform import Rotation

    from tests.reference_fit import ReferenceFit, _residual_jacobian, _residuals

    rng = np.random.default_rng(0)
    S = screws_from_axes(rng.normal(size=(6, 3)), rng.normal(size=(6, 3)))
    k = 6 if frames else 3
    fit = ReferenceFit(S, np.zeros(6 + 36 + 2 * k), 2, frames)
    p = rng.normal(scale=0.3, size=len(fit.p))
    rot = Rotation.random(20, random_state=1).as_matrix() if frames else None
    args = (rng.uniform(-2, 2, (20, 6)), rng.integers(0, 2, 20), rng.normal(size=(20, 3)), rot,
            (0.01, 0.02))  # fmt: skip
    numeric = approx_derivative(lambda x: _residuals(fit, x, *args), p, method="3-point")
    analytic = _residual_jacobian(fit, p, *args)
    np.testing.assert_allclose(analytic, numeric, rtol=0, atol=1e-6 * np.abs(numeric).max())


def test_cli_prior_flag_reaches_the_fit(tmp_path, capsys):
    """`h4 calibrate` writes PARAMS.json's prior (enabled, 2 mm / 0.2 deg from the description)
    and `--prior none` writes it disabled; the summary names it. Catches the flag not passed
    on to FitOptions."""
    import json

    from calib.cli import main
    from testbed.simulate import simulate, write_simulation

    robot = load_robot(narrow.ROBOT)
    sim = simulate(n_poses=30, seed=1, robot=robot, targets=1, missing_fraction=0.0)
    path = tmp_path / "d.csv"
    write_simulation(sim, path)
    for flag, enabled in (([], True), (["--prior", "none"], False)):
        out = tmp_path / f"p{enabled}.json"
        cmd = ["calibrate", str(path), "--robot", narrow.ROBOT, "--model", "serial"]
        assert main([*cmd, *flag, "--out", str(out)]) in (0, 3)
        entry = json.loads(out.read_text())["prior"]
        assert entry["enabled"] is enabled
        if enabled:
            assert entry["length_sigma_m"] == pytest.approx(2e-3)
            assert entry["angle_sigma_deg"] == pytest.approx(0.2)
        summary = out.with_name(out.stem + ".summary.md").read_text()
        assert "## Prior" in summary and ("--prior none" in summary)
    capsys.readouterr()


@pytest.mark.slow
def test_evaluate_warns_for_rows_outside_the_covered_ranges(campaigns, tmp_path, capsys):
    """A calibration on the narrow grid (joints 1-3 within +-15 deg) evaluated on
    configurations across the workspace: one warning line on stderr naming rows outside the
    covered ranges, the exit status unchanged; evaluated on its own rows: no warning.
    PARAMS.json's coverage holds each joint's [lowest, highest] in degrees, equal to the
    dataset's own. Catches ranges in radians, the warning on every row, or none."""
    import json

    from calib.cli import main
    from testbed.simulate import simulate, write_simulation

    c = campaigns[0]
    out = tmp_path / "p.json"
    cmd = ["calibrate", str(c.path), "--robot", narrow.ROBOT, "--model",
           "serial", "--noise-mm", "0.01", "--out", str(out)]  # fmt: skip
    assert main(cmd) in (0, 3)
    ranges = json.loads(out.read_text())["coverage"]["joint_ranges_deg"]
    q = np.degrees(c.data.q)
    assert list(ranges) == list(load_robot(narrow.ROBOT).joint_columns)
    np.testing.assert_allclose([r[0] for r in ranges.values()], q.min(axis=0), atol=1e-9)
    np.testing.assert_allclose([r[1] for r in ranges.values()], q.max(axis=0), atol=1e-9)
    capsys.readouterr()
    assert main(["evaluate", str(out), str(c.path)]) in (0, 3)
    assert "outside the joint ranges" not in capsys.readouterr().err
    wide = simulate(n_poses=20, seed=5, robot=load_robot(narrow.ROBOT), targets=1,
                    missing_fraction=0.0)  # fmt: skip
    write_simulation(wide, tmp_path / "wide.csv")
    # another simulation: another tracker placement, so the frames are registered anew
    # (without --register evaluate refuses a file whose frames plainly differ, issue 30)
    status = main(["evaluate", str(out), str(tmp_path / "wide.csv"), "--register", "base,tool"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if "outside the joint" in ln]
    assert status in (0, 3) and len(err) == 1 and "rows outside" in err[0] and "row " in err[0]


def test_coverage_by_hand():
    """calib.fit.coverage.outside: a row at a range's end is inside, 0.01 deg beyond it outside;
    a column the ranges do not name is not checked."""
    from calib.fit.coverage import outside

    ranges = {"q1_deg": [-10.0, 10.0], "q2_deg": [0.0, 5.0]}
    q = np.radians([[10.0, 0.0], [10.01, 2.0], [0.0, -0.01], [0.0, 5.0]])
    assert outside(ranges, ("q1_deg", "q2_deg"), q).tolist() == [False, True, True, False]
    assert outside({"q1_deg": [-1.0, 1.0]}, ("q1_deg", "q2_deg"), q).tolist() == [
        True, True, False, False,
    ]  # fmt: skip

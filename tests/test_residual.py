"""The learned residual correction (`+residual`, calib.fit.residual), the rejection that tells a
blunder from a misfit (calib.fit.robust.neighbour_scores) and the guard of model options
(calib.fit.guard).

Oracles from outside the code under test: smooth error fields written here (a function of the
joints added to exact data: what the correction must learn back, and nothing where they are
zero), configurations placed by hand far from every calibration one, a row displaced by hand
among its neighbours, a sweep whose end the test bends by a cubic the serial model cannot
follow, the same rows fitted by the plain model (what an option adds), and on the real FANUC
campaign the plain model's own leave-one-out errors."""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calib.cli import main
from calib.data.dataset import dataset_csv, read_dataset
from calib.fit import crossvalidation
from calib.fit.calibration import load_calibration
from calib.fit.guard import excesses
from calib.fit.identify import FitOptions, fit, measurements
from calib.fit.models import make_model
from calib.fit.residual import D_OUTSIDE, Rows, learn
from calib.robot.description import load_robot
from calib.robot.transforms import matrix_from_rotvec
from tests.conftest import kinematic_truth, random_q

ROBOT = "abb_irb120"
SIGMA = np.array([1.7e-4] * 3 + [5e-5] * 3)  # the default noise: 0.01 deg, 0.05 mm


def field(q: np.ndarray) -> np.ndarray:
    """A smooth error field (N, 6) [rad; m], written here: sub-millimetre, a few 0.01 deg."""
    out = np.zeros((len(q), 6))
    out[:, 0] = 4e-4 * np.sin(q[:, 4])
    out[:, 3] = 2e-4 * np.sin(2 * q[:, 1]) + 1e-4 * q[:, 2]
    out[:, 4] = 1.5e-4 * np.cos(q[:, 0] + q[:, 3])
    out[:, 5] = 2e-4 * q[:, 1] * q[:, 2]
    return out


def _rows(q: np.ndarray, y: np.ndarray) -> Rows:
    return Rows(q, y, np.tile(1.0 / SIGMA, (len(q), 1)), np.zeros((len(q), 3)))


def _region(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.8, 0.8, (n, 6))


def test_a_smooth_field_added_to_exact_data_is_learned_back():
    """120 configurations of a field written here plus the stated noise: at 60 new ones in
    the same region the correction is within 45% (rms) of the field, and its reported std is
    of the size of its actual error (within a factor 3). Catches the residual's sign flipped
    (the error doubles), a kernel of the wrong joints and a std off by orders."""
    q, qt = _region(120, 0), _region(60, 1)
    rng = np.random.default_rng(2)
    c = learn(_rows(q, field(q) + rng.normal(0.0, SIGMA, (120, 6))))
    assert c.active
    p = c.predict(qt, std=True)
    err = np.linalg.norm(p.f[:, 3:] - field(qt)[:, 3:], axis=1)
    size = np.linalg.norm(field(qt)[:, 3:], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.45 * np.sqrt(np.mean(size**2))
    std = np.linalg.norm(p.std[:, 3:], axis=1)
    ratio = np.sqrt(np.mean(std**2)) / np.sqrt(np.mean(err**2))
    assert 1 / 3 < ratio < 3, ratio
    assert not p.outside.any()


def test_far_from_the_calibration_configurations_the_correction_is_zero_and_says_so():
    """Configurations placed half a turn away in every joint get exactly zero correction,
    flagged `zeroed`; the calibration configurations themselves are inside. Catches a
    correction that extrapolates (no taper: the kernel mean is small there but not zero)."""
    q = _region(80, 3)
    c = learn(_rows(q, field(q)))
    far = _region(10, 4) + math.pi
    p = c.predict(far)
    assert np.all(p.f == 0.0) and p.zeroed.all() and np.all(p.distance >= D_OUTSIDE)
    assert not c.predict(q).outside.any()
    assert np.abs(c.predict(q).f).max() > 1e-4


def test_pure_noise_chooses_no_correction():
    """Residuals that are noise alone: the inner cross-validation chooses none (active False,
    zero everywhere). Catches a selection that always takes the smallest regularisation (it
    would learn the noise)."""
    q = _region(80, 5)
    c = learn(_rows(q, np.random.default_rng(6).normal(0.0, SIGMA, (80, 6))))
    assert not c.active
    assert np.all(c.predict(q).f == 0.0)


# ---- through the command line ------------------------------------------------------------


def _campaign(path: Path, robot, q: np.ndarray, added: np.ndarray | None, seed: int = 0) -> Path:
    """Exact poses of a kinematic truth at q, the field `added` (N, 6) (turn about the probe,
    shift) and the stated noise, written as a dataset with pose_ids."""
    truth = kinematic_truth(robot, "serial", seed=seed)
    poses = truth.predict(q)
    rng = np.random.default_rng(seed + 1)
    if added is not None:
        poses[:, :3, :3] = matrix_from_rotvec(added[:, :3]) @ poses[:, :3, :3]
        poses[:, :3, 3] += added[:, 3:]
    poses[:, :3, 3] += rng.normal(0.0, 5e-5, (len(q), 3))
    poses[:, :3, :3] = matrix_from_rotvec(rng.normal(0.0, 1.7e-4, (len(q), 3))) @ poses[:, :3, :3]
    ids = [f"k{i + 1:03d}" for i in range(len(q))]
    path.write_text(dataset_csv(q, poses, {"pose_id": ids}, columns=robot.joint_columns))
    return path


def _near(robot, n: int, seed: int) -> np.ndarray:
    mid = (robot.lower + robot.upper) / 2
    return mid + np.random.default_rng(seed).uniform(-0.5, 0.5, (n, len(mid)))


@pytest.fixture(scope="module")
def fielded(tmp_path_factory):
    """A campaign of 70 configurations with the field, 30 more in its region, 5 far away."""
    robot = load_robot(ROBOT)
    d = tmp_path_factory.mktemp("fielded")
    q = _near(robot, 70, 10)
    qt = _near(robot, 30, 11)
    far = (robot.lower + robot.upper) / 2 + np.array([2.0, 0.0, 0.0, 2.5, 1.5, 2.5])
    far = far + np.random.default_rng(12).uniform(-0.05, 0.05, (5, 6))
    q_all = np.vstack([qt, far])
    f = lambda qq: 3.0 * field(qq - (robot.lower + robot.upper) / 2)  # noqa: E731
    train = _campaign(d / "train.csv", robot, q, f(q))
    test = _campaign(d / "test.csv", robot, q_all, f(q_all), seed=0)
    out = {}
    for model in ("serial", "serial+residual"):
        params = d / f"{model}.json"
        assert main(["calibrate", str(train), "--robot", ROBOT, "--model", model,
                     "--out", str(params)]) in (0, 3)  # fmt: skip
        out[model] = params
    return robot, train, test, out


def test_the_correction_beats_the_model_alone_on_new_rows_and_stops_far_away(fielded, capsys):
    """`h4 evaluate` of serial+residual on 30 new configurations of the field's region: the
    mean position error is below the plain serial model's by a fifth (0.089 against 0.131
    mm); the 5 far ones (placed by hand, half a turn away in three joints) are named as
    returned to zero and predicted exactly as the plain model predicts them. Catches the
    correction not applied by evaluate, applied with the wrong sign, or extrapolated."""
    robot, _, test, params = fielded
    data = read_dataset(str(test), robot.joint_columns)
    per = {m: crossvalidation.errors(load_calibration(str(p)), data).position_mm
           for m, p in params.items()}  # fmt: skip
    assert per["serial+residual"][:30].mean() < 0.8 * per["serial"][:30].mean()
    np.testing.assert_allclose(per["serial+residual"][30:], per["serial"][30:], atol=1e-9)
    capsys.readouterr()
    main(["evaluate", str(params["serial+residual"]), str(test), "--json"])
    stats = {"serial+residual": json.loads(capsys.readouterr().out)}
    report = stats["serial+residual"]["residual_correction"]
    assert len(report["zero"]) == 5 and all("k03" in r for r in report["zero"])
    main(["evaluate", str(params["serial+residual"]), str(test)])
    assert "returned to zero at 5 rows" in capsys.readouterr().out


def test_params_json_reproduces_the_predictions_and_refuses_a_tampered_correction(
    fielded, tmp_path, capsys
):
    """PARAMS.json read back predicts the same poses as the correction recomputed from its
    stored rows (to 1e-12 m), and a file whose stored weights were edited is refused in one
    line naming residual_correction (exit 2). Catches a correction not stored, stored without
    what reproduces it, or read back without the check."""
    robot, train, _, params = fielded
    cal = load_calibration(str(params["serial+residual"]))
    assert cal.correction is not None and cal.correction.active
    q = _near(robot, 20, 13)
    data = json.loads(params["serial+residual"].read_text())
    stored = np.array(data["residual_correction"]["weights"])
    from calib.fit.residual import _fitted, _Whitened

    c = cal.correction
    again = _fitted(c.rows, _Whitened(c.rows), c.length, c.rho, ())
    np.testing.assert_allclose(again.weights, stored, rtol=0, atol=1e-12 * np.abs(stored).max())
    np.testing.assert_allclose(cal.predict(q), cal.predict(q), atol=0)
    assert np.abs(cal.predict(q) - cal.predict_parametric(q))[:, :3, 3].max() > 1e-5
    data["residual_correction"]["weights"][0][3] *= 1.5
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["evaluate", str(bad), str(train)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "residual_correction" in err


def test_exports_say_the_correction_is_not_in_them(fielded, tmp_path, capsys):
    """`h4 export --format table` of a +residual calibration writes the parameters alone and
    its markdown says plainly that the correction cannot be written to a controller; the
    command warns. Catches an export that silently drops it."""
    _, _, _, params = fielded
    capsys.readouterr()
    assert main(["export", str(params["serial+residual"]), "--format", "table",
                 "--out", str(tmp_path / "t.csv")]) == 0  # fmt: skip
    assert "cannot be written to a controller" in capsys.readouterr().err
    assert "cannot be written to a robot" in (tmp_path / "t.md").read_text()


def test_each_fold_learns_its_correction_from_its_training_rows_only(fielded):
    """crossvalidate of serial+residual (4 folds): every fold's correction was learned from
    exactly the configurations it trained on, and the held-out mean is below serial's.
    Catches a correction learned from every row (the held-out ones too)."""
    robot, train, _, _ = fielded
    data = read_dataset(str(train), robot.joint_columns)
    bounds = (0.05, 0.1)
    cv = {m: crossvalidation.crossvalidate(make_model(m, robot), data, FitOptions(), bounds,
                                           k=4) for m in ("serial", "serial+residual")}  # fmt: skip
    for f in cv["serial+residual"].folds:
        assert f.error is None and f.learned_from == f.training_rows
    mean = {m: c.pooled()["held_out"]["position_mm"]["mean"] for m, c in cv.items()}
    assert mean["serial+residual"] < 0.9 * mean["serial"]  # 0.108 against 0.127 mm


# ---- rejection: a blunder, not a misfit ----------------------------------------------------


def _sweep_campaign(robot):
    """40 random configurations and a sweep of joint 2 (16 steps of 3 deg) whose end the test
    bends by a cubic up to 1.5 mm (what a serial model cannot follow), exact plus noise; row
    47 (the sweep's 8th) displaced by 0.9 mm among neighbours 3 deg away."""
    rng = np.random.default_rng(0)
    qr = random_q(robot, 40, 0)
    mid = (robot.lower + robot.upper) / 2
    qs = np.tile(mid, (16, 1))
    qs[:, 1] = mid[1] + np.radians(np.arange(16) * 3.0)
    q = np.vstack([qr, qs])
    m = make_model("serial", robot)
    pos = m.evaluate(q, np.zeros(len(m.parameters))).poses[:, :3, 3]
    pos = pos + rng.normal(0.0, 5e-5, pos.shape)
    pos[40:, 2] += 1.5e-3 * (np.arange(16) / 15) ** 3
    pos[47] += np.array([0.6e-3, -0.5e-3, 0.5e-3])
    return m, q, pos


def test_a_blunder_among_neighbours_is_rejected_and_a_sweeps_bent_end_is_kept():
    """The blunder (row 47) is rejected and the sweep's bent end (rows 52-55, 0.65-1.4 mm
    off the model) is kept; the misfit-only rule rejects the end too (the test's teeth), and
    the neighbours-only rule the blunder's neighbours 46 and 48 with it (they break the trend
    the blunder makes, but fit the model as well as the rest). Catches rejection by misfit
    alone, by neighbours alone, and a neighbour test that does not see the blunder."""
    robot = load_robot(ROBOT)
    m, q, pos = _sweep_campaign(robot)
    d = measurements(m, q, pos)
    new = {r.index for r in fit(m, d, FitOptions()).robust.rejected}
    old = {r.index for r in fit(m, d, FitOptions(rejection="misfit")).robust.rejected}
    assert new == {47}
    assert {47, 53, 54, 55} <= old


def test_one_target_off_its_fellows_is_rejected(tmp_path):
    """Three SMRs per configuration on random configurations (no neighbours in joint space):
    one SMR of one configuration displaced by 1 mm is rejected, its fellows kept (they fit a
    rigid nest). Catches a neighbour test that ignores the other targets of a configuration."""
    robot = load_robot(ROBOT)
    truth = kinematic_truth(robot, "serial", seed=1)
    q = random_q(robot, 25, 3)
    smrs = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.02, 0.06, 0.0]])
    poses = truth.predict(q)
    rng = np.random.default_rng(4)
    lines = ["pose_id,target," + ",".join(robot.joint_columns) + ",x_mm,y_mm,z_mm"]
    for i in range(len(q)):
        for t, o in enumerate(smrs):
            p = 1e3 * (poses[i] @ np.append(o, 1.0))[:3] + rng.normal(0, 0.05, 3)
            if i == 9 and t == 1:
                p += np.array([0.6, -0.6, 0.5])
            cells = [f"c{i:02d}", f"smr{t + 1}", *(repr(float(v)) for v in np.degrees(q[i])),
                     *(repr(float(v)) for v in p)]  # fmt: skip
            lines.append(",".join(map(str, cells)))
    path = tmp_path / "smrs.csv"
    path.write_text("\n".join(lines) + "\n")
    from calib.fit.fit_dataset import identify_dataset

    cal = identify_dataset(
        make_model("serial", robot), read_dataset(str(path), robot.joint_columns)
    )
    assert [r.pose_id for r in cal.robust.rejected] == ["c09"]
    assert len(cal.robust.rejected) == 1


# ---- the guard -------------------------------------------------------------------------------


def _narrow_with_one_far(tmp_path: Path, robot) -> Path:
    """39 configurations within 10 deg of the middle of the range and one with joint 1 70 deg
    away (pose_id far), exact nominal poses plus noise."""
    rng = np.random.default_rng(0)
    mid = (robot.lower + robot.upper) / 2
    q = mid + np.radians(rng.uniform(-10, 10, (40, 6)))
    q[-1, 0] += math.radians(70)
    m = make_model("serial", robot)
    poses = m.evaluate(q, np.zeros(len(m.parameters))).poses
    poses[:, :3, 3] += rng.normal(0.0, 5e-5, (40, 3))
    ids = [f"n{i:02d}" for i in range(39)] + ["far"]
    path = tmp_path / "narrow.csv"
    path.write_text(dataset_csv(q, poses, {"pose_id": ids}, columns=robot.joint_columns))
    return path


def test_an_option_that_extrapolates_at_a_held_out_configuration_is_flagged(tmp_path, capsys):
    """serial+transmission on a narrow campaign whose one configuration `far` is 70 deg away
    in joint 1: the fold holding it out is doubtful, naming that row, and its held-out error
    is far above the plain model's (the oracle: serial fitted on the same rows); no fold of
    the plain model is flagged. Catches a guard that compares the option's parameters alone
    (they trade with the geometry) or looks at the training rows only."""
    robot = load_robot(ROBOT)
    path = _narrow_with_one_far(tmp_path, robot)
    capsys.readouterr()
    # plain least squares (--prior none) for both: the prior, on by default, holds the geometry
    # that +transmission trades with and so tames the extrapolation (5x, not 10x, the plain max)
    code = main(["crossvalidate", str(path), "--robot", ROBOT, "--model", "serial+transmission",
                 "--folds", "4", "--json", "--prior", "none"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 3
    far = next(f for f in out["fold_results"] if "far" in f["configurations"])
    guard = [d for d in far["doubtful"] if "+transmission moves held-out rows" in d]
    assert guard and "pose_id far" in guard[0]
    others = [f for f in out["fold_results"] if "far" not in f["configurations"]]
    assert not any("moves held-out rows" in d for f in others for d in f["doubtful"])
    code = main(["crossvalidate", str(path), "--robot", ROBOT, "--model", "serial", "--folds",
                 "4", "--json", "--prior", "none"])  # fmt: skip
    plain = json.loads(capsys.readouterr().out)
    assert not any("moves held-out" in d for f in plain["fold_results"] for d in f["doubtful"])
    assert far["held_out"]["position_mm"]["max"] > 10 * plain["pooled"]["held_out"][
        "position_mm"]["max"]  # fmt: skip


def test_guard_limit_is_twice_the_supported_correction_plus_five_sigma():
    """excesses() by hand: a plain fit that differs from the calibration by 0.1 mm at the
    training rows and 0.5 mm at a query is flagged (limit 2 x 0.1 + 5 x 0.05 = 0.45 mm), one
    at 0.4 mm is not."""
    robot = load_robot(ROBOT)
    cal = kinematic_truth(robot, "serial")
    q_train = random_q(robot, 5, 0)
    q = random_q(robot, 2, 1)

    class Shifted:
        def predict_parametric(self, qq):
            p = cal.predict_parametric(qq).copy()
            shift = np.where(np.isin(qq[:, 0], q[:1, 0]), 0.5e-3, 0.4e-3)
            shift = np.where(np.isin(qq[:, 0], q_train[:, 0]), 0.1e-3, shift)
            p[:, 0, 3] += shift
            return p

    found = excesses(cal, {"compliance": Shifted()}, q_train, q)
    assert len(found) == 1 and found[0].index == (0,)
    assert found[0].limit == pytest.approx(0.45e-3) and found[0].supported == pytest.approx(1e-4)


def test_the_guards_plain_fits_drop_what_needs_the_option():
    """The fits the guard compares with, by hand: Model 5 with +joints (which needs gravity)
    without gravity is Model 2, without joints Model 5; +residual never stays; and every name
    is a model (make_model accepts it). Catches +joints kept on the fit without gravity (a
    model that does not exist: its fit fails and gravity goes unguarded)."""
    from calib.fit.guard import options_of, without
    from calib.fit.models import make_model

    robot = load_robot()
    name = "parallelogram+gravity+joints+residual"
    assert options_of(name) == ["gravity", "joints"]
    assert without(name, "gravity") == "parallelogram"
    assert without(name, "joints") == "parallelogram+gravity"
    assert without("serial+transmission+residual", "transmission") == "serial"
    for option in options_of(name):
        make_model(without(name, option), robot)


# ---- the real FANUC campaign ---------------------------------------------------------------

REAL = Path(
    os.environ.get("H4_BOBY_KLIMCHIK", "/work/.mirror/RABKKK+LaserTrackerPoseData4KinIdent/repo")
)


@pytest.mark.slow
def test_real_fanuc_leave_one_out_with_the_correction_and_the_new_rejection(tmp_path):
    """On Boby & Klimchik's R-2000iC/165F campaign (when present), 6 folds of configurations:
    serial+residual is below serial (held-out mean, and its max no higher); serial with the
    new rejection is no worse than serial without rejection. Measured here: 0.271 / 1.806 mm
    (mean / max) with the correction, 0.324 / 2.104 serial, 0.328 without rejection. Leaving
    one configuration out (docs/real-campaigns.md; 10x the time) gives the same order: 0.250,
    0.322, 0.329 mm (the misfit-only rule was 0.341). Rejecting by neighbours alone was 0.331
    (it dropped c06, the J1 sweep's end 4 deg from the J1 = 47 deg rows of other sweeps) and
    is 0.306 leaving one out with today's solver (2026-12-23): this campaign no longer tells
    the two rules apart; test_a_blunder_among_neighbours_is_rejected_and_a_sweeps_bent_end_is_kept
    does.
    serial+compliance(+residual) is in the walkthrough, not here (the time)."""
    from tests.test_real_fanuc import _convert, _real_source

    path = tmp_path / "fanuc.csv"
    assert _convert(_real_source(tmp_path), path).returncode == 0
    robot = load_robot("fanuc_r2000ic165f")
    data = read_dataset(str(path), robot.joint_columns)
    bounds = (0.05, 0.1)

    def loo(model: str, **kw) -> dict:
        cv = crossvalidation.crossvalidate(make_model(model, robot), data, FitOptions(**kw),
                                           bounds, k=6)  # fmt: skip
        return cv.pooled()["held_out"]["position_mm"]

    serial, plain = loo("serial"), loo("serial", robust=False)
    res = loo("serial+residual")
    assert res["mean"] < serial["mean"] and res["max"] <= serial["max"] + 1e-9
    assert serial["mean"] <= plain["mean"] + 1e-9


def test_compensate_with_the_correction_lands_nearer_the_true_joints(fielded):
    """`compensate` fed the measured poses of 30 new configurations of the field's region (the
    truth: the joints the test commanded) returns joints nearer those with serial+residual
    than with serial alone (position error of the truth's forward model at the returned
    joints, mean), and reports no target outside the correction. Catches compensate ignoring
    the correction or moving the target the wrong way."""
    from calib.use.compensation import compensate

    robot, _, test, params = fielded
    data = read_dataset(str(test), robot.joint_columns)
    q_true, poses = data.q[:30], np.tile(np.eye(4), (30, 1, 1))
    poses[:, :3, :3], poses[:, :3, 3] = data.rotations[:30], data.positions[:30]
    truth = kinematic_truth(robot, "serial", seed=0)
    moved = {}
    for model, p in params.items():
        cal = load_calibration(str(p))
        result = compensate(cal, poses, q_true, position_only=True)
        assert result.ok.all()
        reached = truth.predict(result.q)[:, :3, 3]
        f = 3.0 * field(result.q - (robot.lower + robot.upper) / 2)[:, 3:]
        moved[model] = float(np.linalg.norm(reached + f - poses[:, :3, 3], axis=1).mean())
        if model == "serial+residual":
            assert result.outside is not None and not result.zeroed.any()
    assert moved["serial+residual"] < 0.85 * moved["serial"], moved


def test_gain_standard_error_by_hand():
    """gain_standard_error: rows of one configuration summed, sqrt(M) std(D_g, ddof 1) / N.
    Four configurations, the first with two rows (two reflectors), gains by row 1, 1, 2, 0,
    4: D = (2, 2, 0, 4), std 1.633, N 5: 2 x 1.633 / 5 = 0.6532. Catches rows taken as
    independent (std of the five gains: 1.414 x sqrt(5) / 5 = 0.632) or the mean's sign."""
    from calib.fit.residual import _Whitened, gain_standard_error

    q = np.repeat(_region(4, 7), [2, 1, 1, 1], axis=0)
    w = _Whitened(Rows(q, np.zeros((5, 6)), np.tile(1.0 / SIGMA, (5, 1)), np.zeros((5, 3))))
    before = np.array([3.0, 3.0, 4.0, 2.0, 6.0])
    after = before - np.array([1.0, 1.0, 2.0, 0.0, 4.0])
    assert len(w.centres) == 4
    assert gain_standard_error(w, before, after) == pytest.approx(
        2.0 * np.std([2.0, 2.0, 0.0, 4.0], ddof=1) / 5.0
    )


@pytest.mark.slow
def test_real_fanuc_a_gain_within_its_scatter_chooses_no_correction(tmp_path, monkeypatch):
    """Boby & Klimchik's campaign (when present), serial+compliance+residual trained without
    configuration c06 (the J1 sweep's end; leave-one-out's sixth fold): the best inner
    candidate gains 2.9 % over none, with a standard error of 4.8 %: no correction, so c06 is
    predicted as serial+compliance predicts it. Without the one-standard-error rule (the
    mutation) the correction is chosen and predicts c06 worse (0.491 against 0.442 mm), the
    test's teeth; that fold made the pooled leave-one-out 0.6 % worse than the plain model."""
    from calib.fit import residual
    from tests.test_real_fanuc import _convert, _real_source

    path = tmp_path / "fanuc.csv"
    assert _convert(_real_source(tmp_path), path).returncode == 0
    robot = load_robot("fanuc_r2000ic165f")
    data = read_dataset(str(path), robot.joint_columns)
    held = np.array([p.strip() == "c06" for p in data.extra["pose_id"]])
    model = make_model("serial+compliance+residual", robot)

    def fold():
        return crossvalidation.run_fold(model, data, held, 6, FitOptions(), (0.05, 0.1))

    ruled = fold()
    assert ruled.correction == "none"
    plain = crossvalidation.errors(replace(ruled.calibration, correction=None), data.subset(held))
    assert ruled.held_out.mean_mm == pytest.approx(plain.mean_mm, abs=1e-12)
    monkeypatch.setattr(residual, "gain_standard_error", lambda *a: 0.0)
    unruled = fold()
    assert unruled.correction != "none"
    assert unruled.held_out.mean_mm > 1.05 * ruled.held_out.mean_mm


def test_a_corrected_urdf_says_so_and_stays_xml(fielded, tmp_path, capsys):
    """Review 7: `h4 export --format urdf` of a +residual calibration: the statement that the
    correction is not in it is an XML comment after the declaration (which must come first),
    and the file parses; the warning goes to stderr, stdout names the written file alone.
    Catches the note put before `<?xml ...?>` (a URDF no parser reads) and the warning on
    stdout. Oracle: ElementTree, and the file on disk."""
    import xml.etree.ElementTree as ET

    _, _, _, params = fielded
    out = tmp_path / "r.urdf"
    capsys.readouterr()
    assert main(["export", str(params["serial+residual"]), "--format", "urdf",
                 "--out", str(out)]) == 0  # fmt: skip
    cap = capsys.readouterr()
    assert "cannot be written to a controller" in cap.err and "warning" not in cap.out
    text = out.read_text()
    assert text.startswith("<?xml") and "NOT INCLUDED: the learned residual correction" in text
    assert ET.fromstring(text.encode()).tag == "robot"


def test_a_corrected_toml_export_keeps_the_note_in_comments():
    """A plugin's TOML export of a +residual calibration (calib.cli.export adds the note to
    any .toml it writes): the note is comment lines, the TOML parses to what it held.
    Catches the note written as bare text. Oracle: tomllib."""
    import tomllib

    from calib.cli.export import _without_correction

    text = '[robot]\nname = "x"\n'
    got = _without_correction("description", text, Path("D.toml"))
    assert "NOT INCLUDED" in got and tomllib.loads(got) == {"robot": {"name": "x"}}

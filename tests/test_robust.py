"""Outlier rejection on a known truth: 5% of the rows corrupted by 5-50 mm."""

from __future__ import annotations

import numpy as np
import pytest

from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.fit.robust import outliers, pose_scores
from calib.robot.kinematics import evaluate
from calib.robot.transforms import matrix_from_rotvec
from tests.conftest import probe_frame, random_q, tracker_frame

SIGMA_POS, SIGMA_ROT = 0.05e-3, np.radians(0.01)


def _campaign(robot, seed, n=90, orientation=True):
    model = make_model("parallelogram+compliance", robot)
    s = model.structure
    rng = np.random.default_rng(seed)
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in s.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q, qv = random_q(robot, n, 10 + seed), random_q(robot, n, 50 + seed)
    true = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    held = evaluate(s, qv, errors, base_T=base_T, tool_T=tool_T).poses
    P = true[:, :3, 3] + rng.normal(scale=SIGMA_POS, size=(n, 3))
    R = matrix_from_rotvec(rng.normal(scale=SIGMA_ROT, size=(n, 3))) @ true[:, :3, :3]
    Pv = held[:, :3, 3] + rng.normal(scale=SIGMA_POS, size=(n, 3))
    bad = np.sort(rng.choice(n, round(0.05 * n), replace=False))
    d = rng.normal(size=(bad.size, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    corrupted = P.copy()
    corrupted[bad] += d * rng.uniform(5e-3, 50e-3, (bad.size, 1))
    return model, q, P, corrupted, R if orientation else None, bad, qv, held[:, :3, 3], Pv


def _mean_error(cal, qv, positions):
    return float(np.linalg.norm(cal.predict(qv)[:, :3, 3] - positions, axis=1).mean())


@pytest.mark.parametrize(("seed", "orientation"), [(0, True), (1, True), (2, False)])
def test_robust_fit_rejects_exactly_the_corrupted_rows(robot, seed, orientation):
    model, q, P, corrupted, R, bad, qv, held, Pv = _campaign(robot, seed, orientation=orientation)
    labels = [f"row {i + 2} (pose_id p{i})" for i in range(len(q))]
    clean = identify(model, q, P, R)
    robust = identify(model, q, corrupted, R, labels=labels)
    plain = identify(model, q, corrupted, R, robust=False)
    assert clean.robust is not None and clean.robust.rejected == ()
    assert robust.robust is not None
    assert [r.index for r in robust.robust.rejected] == bad.tolist()
    assert [r.label for r in robust.robust.rejected] == [labels[i] for i in bad]
    assert all(r.position_mm > 4.0 and r.score > 1.0 for r in robust.robust.rejected)
    assert robust.n_poses == len(q) - bad.size
    # validation error (noisy held-out measurements, and against the truth) within 10%
    for target in (Pv, held):
        assert _mean_error(robust, qv, target) <= 1.10 * _mean_error(clean, qv, target)
    assert _mean_error(plain, qv, held) > 10 * _mean_error(clean, qv, held)  # why it matters
    assert plain.robust is None


def test_clean_data_rejects_nothing_over_seeds(robot):
    for seed in range(3, 8):
        model, q, P, _, R, _, _, _, _ = _campaign(robot, seed)
        cal = identify(model, q, P, R)
        assert cal.robust is not None and cal.robust.rejected == (), seed


def test_threshold_scales_up_with_a_model_that_leaves_more_than_noise():
    """Residuals 20x the stated std everywhere: the scale grows, no pose is rejected; one pose
    at 200x still is."""
    rng = np.random.default_rng(0)
    r = rng.normal(scale=20 * SIGMA_POS, size=(90, 6))
    r[:, :3] = rng.normal(scale=20 * SIGMA_ROT, size=(90, 3))
    r[7, 3:] = 200 * SIGMA_POS
    s2, k = pose_scores(r, np.ones(90, bool), SIGMA_POS, SIGMA_ROT)
    out, v, _ = outliers(s2, k, np.ones(90, bool), n_parameters=37)
    # 20^2 / (503 / 540 dof correction) = 430 expected; the median of 90 chi2(6) scores
    # scatters by 8% (measured 430 +- 32 over 200 seeds): 3 std either side
    assert 330 < v < 530
    assert np.flatnonzero(out).tolist() == [7]


def test_params_json_lists_the_rejected_rows(robot):
    model, q, _, corrupted, R, bad, _, _, _ = _campaign(robot, 0)
    data = identify(model, q, corrupted, R).to_dict()
    assert data["robust"]["enabled"] is True
    assert [r["index"] for r in data["robust"]["rejected"]] == bad.tolist()
    assert identify(model, q, corrupted, R, robust=False).to_dict()["robust"] == {"enabled": False}


@pytest.mark.parametrize("seed", [0, 1])
def test_model_error_alone_is_not_mistaken_for_outliers(seed):
    """On the testbed (gravity on, no outliers) the paper's models leave model error of
    0.1-0.8 mm, heavy-tailed over the poses: the rejection must keep those good rows (with a
    5-sigma threshold Model 4 lost 4 and Model 1 14 of 90 rows, and Model 4 got worse)."""
    from testbed.simulate import simulate

    sim = simulate(n_poses=90, seed=seed, validation_fraction=0.0)
    m = sim.measurement
    for name, allowed in (("parallelogram+compliance", 0), ("serial", 2)):
        model = make_model(name, sim.true.robot)
        cal = identify(model, sim.q, m.poses[:, :3, 3], m.poses[:, :3, :3])
        assert cal.robust is not None
        assert len(cal.robust.rejected) <= allowed, (name, [r.label for r in cal.robust.rejected])


def test_shared_rejection_loop_on_a_mean_of_points():
    """calib.fit.robust.reject_iteratively with a toy fit written here (x = the mean of 3-D points,
    residuals = points - x, scores by a known sigma): two blunders of 40 sigma are rejected
    after one refit, the refit sees exactly the other points (its mean is theirs), the final
    residuals are of every point at the last fit, the report names the rejected ones by
    label and scores them > 1; max_rounds=0 stops before any refit, unstable; and a refit
    that would leave fewer rows than twice the parameters is a one-line CalibError. Catches
    identify's and targets' loops diverging from one shared behaviour: kept and rejected
    swapped, the refit given the rejected indices, residuals of the previous fit reported,
    the round count or stability wrong, or the too-few-rows guard lost."""
    from dataclasses import dataclass

    from calib.errors import CalibError
    from calib.fit.robust import reject_iteratively

    rng = np.random.default_rng(3)
    sigma = 1e-4
    pts = rng.normal(scale=sigma, size=(40, 3))
    pts[[5, 17]] += 40 * sigma

    @dataclass
    class Mean:
        x: np.ndarray
        seen: np.ndarray

    def score(f):
        r = np.zeros((len(pts), 6))
        r[:, 3:] = pts - f.x
        return r, np.sum((r[:, 3:] / sigma) ** 2, axis=1), np.full(len(pts), 3)

    def refit(f, kept):
        return Mean(pts[kept].mean(axis=0), kept)

    first = Mean(pts.mean(axis=0), np.arange(len(pts)))
    done = reject_iteratively(first, score, refit, alpha=1e-12, max_rounds=20)
    assert done.rounds == 1 and done.stable
    assert np.flatnonzero(done.rejected).tolist() == [5, 17]
    assert done.fit.seen.tolist() == [i for i in range(40) if i not in (5, 17)]
    np.testing.assert_allclose(done.residuals[:, 3:], pts - np.delete(pts, [5, 17], 0).mean(0))
    report = done.report(1e-12, lambda i: f"point {i}")
    assert [r.label for r in report.rejected] == ["point 5", "point 17"]
    assert all(r.score > 1 and r.orientation_deg is None for r in report.rejected)
    stopped = reject_iteratively(first, score, refit, alpha=1e-12, max_rounds=0)
    assert stopped.rounds == 0 and not stopped.stable and stopped.fit is first
    # the guard counts the rows left against the parameters of the fit being refitted
    many = Mean(np.zeros(20), np.arange(len(pts)))  # 20 parameters: 114 rows left >= 40
    few = Mean(np.zeros(60), np.arange(len(pts)))  # 60 parameters: 114 rows left < 120

    def score_of(f):  # the scores of the points' mean, whatever the parameter count
        return score(Mean(pts.mean(axis=0), f.seen))

    assert reject_iteratively(many, score_of, refit, 1e-12, 20).rounds == 1
    with pytest.raises(CalibError, match=r"leave 38 of 40 points for 60 parameters") as exc:
        reject_iteratively(few, score_of, refit, 1e-12, 20, what="points")
    assert "\n" not in str(exc.value)

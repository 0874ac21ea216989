"""Issue 5: pose selection (calib.design.selection): optimised sets beat random ones on the
criterion, the criteria agree with calib.fit.identifiability and with their fast updates,
constraints and bad input give clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.design import selection as sel
from calib.errors import CalibError, IdentifiabilityError
from calib.fit.identifiability import analyse
from calib.fit.models import make_model
from calib.robot.description import Robot
from tests.conftest import random_q

N_CANDIDATES = 400


@pytest.fixture(scope="module")
def cands(robot: Robot) -> sel.CandidateSet:
    model = make_model("parallelogram+compliance", robot)
    return sel.candidate_set(model, random_q(robot, N_CANDIDATES, 0))


@pytest.mark.parametrize(
    ("criterion", "k"), [("D", 12), ("D", 40), ("O1", 20), ("O5", 20), ("validation", 20)]
)
def test_optimised_beats_every_one_of_100_random_sets(
    cands: sel.CandidateSet, criterion: str, k: int
) -> None:
    s = sel.select(cands, k, criterion)
    assert len(set(s.indices.tolist())) == k and s.q.shape == (k, 6)
    assert s.score >= s.greedy_score - 1e-12
    rng = np.random.default_rng(1)
    random = [
        sel.score(cands, rng.choice(N_CANDIDATES, k, replace=False), criterion) for _ in range(100)
    ]
    assert s.score > max(random)


def test_scores_match_identifiability_and_definitions(
    robot: Robot, cands: sel.CandidateSet
) -> None:
    idx = np.arange(30)
    ident = analyse(cands.model, cands.q[idx])
    assert sel.criterion_value(cands, idx, "O1") == pytest.approx(ident.O1, rel=1e-9)
    # O5 and D from the singular values of the scaled Jacobian
    A = cands.blocks[idx].reshape(-1, len(cands.parameters))
    s = np.linalg.svd(A, compute_uv=False)
    assert sel.criterion_value(cands, idx, "O5") == pytest.approx(s[-1] ** 2 / s[0], rel=1e-8)
    P = len(cands.parameters)
    assert sel.criterion_value(cands, idx, "D") == pytest.approx(
        2 * np.sum(np.log(s)) / P, rel=1e-9
    )
    # validation: RMS of the predicted position std over the candidates, from the covariance
    M = cands.information(idx)
    cov = np.linalg.inv(M)
    Jp = cands.blocks_at(cands.q)[:, 3:, :] * cands.sigma_pos  # unweighted position rows
    var = np.einsum("nip,pq,niq->n", Jp, cov, Jp)
    assert sel.criterion_value(cands, idx, "validation") == pytest.approx(
        math.sqrt(var.mean()) * 1e3, rel=1e-8
    )
    # too few configurations: rank deficient, -inf
    assert sel.score(cands, idx[:5], "D") == -math.inf


@pytest.mark.parametrize("criterion", sel.CRITERIA)
def test_fast_updates_match_direct_scores(cands: sel.CandidateSet, criterion: str) -> None:
    idx = list(range(20))
    M = cands.information(idx)
    W = cands.validation_weight
    for sign, others in ((+1.0, [30, 31, 32]), (-1.0, [0, 5, 19])):
        fast = sel._scores_after(criterion, M, 20 * 6, W, cands.blocks[others], sign)
        direct = [
            sel.score(cands, [*idx, o] if sign > 0 else [i for i in idx if i != o], criterion)
            for o in others
        ]
        np.testing.assert_allclose(fast, direct, rtol=1e-8)


def test_fixed_configurations_are_kept(cands: sel.CandidateSet) -> None:
    s = sel.select(cands, 15, "D", fixed=[3, 7, 11])
    assert s.indices[:3].tolist() == [3, 7, 11]
    assert len(set(s.indices.tolist())) == 15


def test_constraints_exclude_candidates(robot: Robot) -> None:
    model = make_model("parallelogram", robot)
    q = random_q(robot, 200, 2)
    q[:10, 0] = robot.upper[0] + 0.1  # outside the joint limits
    iu, ic = robot.joint_index("q2"), robot.joint_index("q2p")
    q[10:20, ic] = q[10:20, iu] - robot.parallelogram.singularity_margin / 2  # near singular
    visible = np.ones(200, dtype=bool)
    visible[20:30] = False
    c = sel.candidate_set(model, q, constraints=sel.Constraints(visible=visible))
    assert not c.feasible[:30].any() and c.feasible[30:].all()
    assert c.refused["not visible"] == 10 and c.refused["singularity margin"] == 10
    assert c.refused["joint limits"] >= 10
    s = sel.select(c, 30, "D")
    assert np.all(s.indices >= 30)
    # a visibility callable sees the nominal probe poses
    cf = sel.candidate_set(
        model, q[30:], constraints=sel.Constraints(visible=sel.facing([5.0, 0.0, 1.5], 60.0))
    )
    assert 0 < cf.feasible.sum() < 170
    assert np.all(sel.select(cf, 10, "D").indices < 170)
    assert cf.feasible[sel.select(cf, 10, "D").indices].all()


def test_bad_input_names_the_problem(robot: Robot, cands: sel.CandidateSet) -> None:
    model = cands.model
    with pytest.raises(CalibError, match="candidate set is empty"):
        sel.candidate_set(model, np.zeros((0, 6)))
    with pytest.raises(CalibError, match=r"only 3 of 3 configurations .* needs at least 7"):
        sel.candidate_set(model, random_q(robot, 3, 0))
    with pytest.raises(CalibError, match=r"expected shape \(N, 6\)"):
        sel.candidate_set(model, np.zeros((4, 5)))
    same = np.repeat(random_q(robot, 1, 0), 20, axis=0)
    with pytest.raises(IdentifiabilityError, match="do not identify every parameter"):
        sel.candidate_set(model, same)
    with pytest.raises(CalibError, match=f"cannot choose 500 configurations from {N_CANDIDATES}"):
        sel.select(cands, 500, "D")
    with pytest.raises(CalibError, match="choose at least 7"):
        sel.select(cands, 3, "D")
    with pytest.raises(CalibError, match=r"unknown criterion 'E' \(criteria: D, O1, O5, valid"):
        sel.select(cands, 10, "E")
    with pytest.raises(CalibError, match="unknown criterion"):
        sel.select_configurations(model, cands.q, 10, "A-optimal")
    with pytest.raises(CalibError, match="fixed configuration 9999 is not a candidate"):
        sel.select(cands, 10, fixed=[9999])

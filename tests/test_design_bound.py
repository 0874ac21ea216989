"""Issue 5: the optimal approximate design (calib.design.bound.design_bound) is the known
optimum on a toy regression, its certificate is tight, and its bound holds for every selection from
the pool: no DETMAX or random set of K configurations has a `validation` variance below phi* / K."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.design import selection as sel
from calib.errors import CalibError
from calib.fit.models import make_model
from calib.robot.description import Robot
from tests.conftest import random_q

N_CANDIDATES = 400


@pytest.fixture(scope="module")
def cands(robot: Robot) -> sel.CandidateSet:
    model = make_model("parallelogram+compliance", robot)
    return sel.candidate_set(model, random_q(robot, N_CANDIDATES, 0))


@pytest.fixture(scope="module")
def bound(cands: sel.CandidateSet) -> sel.DesignBound:
    return sel.design_bound(cands)


def _sensitivities(blocks: np.ndarray, W: np.ndarray, w: np.ndarray) -> tuple[float, np.ndarray]:
    """phi(w) and d_i(w), directly from the definitions."""
    M = np.einsum("n,nrp,nrq->pq", w, blocks, blocks)
    Mi = np.linalg.inv(M)
    d = np.array([np.trace(W @ Mi @ b.T @ b @ Mi) for b in blocks])
    return float(np.trace(W @ Mi)), d


@pytest.mark.parametrize(
    ("W", "phi_star"),
    [
        (np.eye(3), 8.0),  # A-optimal
        (np.array([[1, 0, 1 / 3], [0, 1 / 3, 0], [1 / 3, 0, 1 / 5]]), 32 / 15),  # I-optimal
    ],
)
def test_quadratic_regression_has_the_known_optimum(W: np.ndarray, phi_star: float) -> None:
    # f(x) = (1, x, x^2) on [-1, 1]: both the A-optimal design and the one that minimises the
    # average variance over uniform x put 1/4, 1/2, 1/4 on -1, 0, 1 (trace M^-1 = 8; 32/15).
    x = np.linspace(-1, 1, 101)
    F = np.stack([np.ones_like(x), x, x**2], axis=1)[:, None, :]
    b = sel.design_bound_matrix(F, W, tolerance=1e-8)
    assert b.lower_bound <= phi_star <= b.value
    assert b.value == pytest.approx(phi_star, rel=1e-7)
    np.testing.assert_allclose(x[b.support], [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(b.weights[b.support], [0.25, 0.5, 0.25], atol=1e-5)
    # equivalence theorem: max_i d_i = phi at the optimum
    phi, d = _sensitivities(F, W, b.weights)
    assert phi == pytest.approx(b.value, rel=1e-10)
    assert d.max() == pytest.approx(b.max_sensitivity, rel=1e-10)
    assert d.max() <= phi * (1 + 1e-8)
    # the certificate holds for any design, here the uniform one, and beats the linear one
    u = np.full(x.size, 1 / x.size)
    phi_u, d_u = _sensitivities(F, W, u)
    assert 2 * phi_u - d_u.max() <= phi_u**2 / d_u.max() <= phi_star


def test_certificate_is_tight_at_termination(
    cands: sel.CandidateSet, bound: sel.DesignBound
) -> None:
    assert bound.gap < 1e-3
    assert 0 < bound.lower_bound <= bound.value
    assert bound.lower_bound == pytest.approx(bound.value**2 / bound.max_sensitivity, rel=1e-12)
    w = bound.weights
    assert w.shape == (N_CANDIDATES,) and np.all(w >= 0) and w.sum() == pytest.approx(1.0)
    # value and sensitivities as the definitions give them, in mm^2
    phi, d = _sensitivities(cands.blocks, 1e6 * cands.validation_weight, w)
    assert phi == pytest.approx(bound.value, rel=1e-9)
    assert d.max() == pytest.approx(bound.max_sensitivity, rel=1e-9)
    # a design on the support only is the design itself
    assert w[bound.support].sum() == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("k", [20, 40])
def test_no_selection_beats_the_bound(
    cands: sel.CandidateSet, bound: sel.DesignBound, k: int
) -> None:
    s = sel.select(cands, k, "validation")
    # the criterion is an RMS error [mm]: its square is the variance the bound is about
    assert bound.variance_bound(k) <= s.value**2
    assert bound.rms_bound(k) <= s.value
    rng = np.random.default_rng(1)
    random = [
        sel.criterion_value(cands, rng.choice(N_CANDIDATES, k, replace=False), "validation")
        for _ in range(100)
    ]
    assert bound.variance_bound(k) <= min(random) ** 2
    # and no set matches a variance with fewer configurations than the bound says
    assert bound.min_configurations(s.value**2) <= k
    assert bound.min_configurations(min(random) ** 2) <= k
    # the design with weight 1/K on the selection is a design: phi(w_S) >= phi*
    w = np.zeros(N_CANDIDATES)
    w[s.indices] = 1 / k
    phi, _ = _sensitivities(cands.blocks, 1e6 * cands.validation_weight, w)
    assert phi == pytest.approx(k * s.value**2, rel=1e-9)


def test_bad_input_names_the_problem(cands: sel.CandidateSet) -> None:
    with pytest.raises(CalibError, match=r"do not identify every parameter .*rank 2 of 3"):
        x = np.array([-1.0, 0.5, 1.0])
        sel.design_bound_matrix(np.stack([np.ones(3), x, 2 * x], axis=1)[:, None, :], np.eye(3))
    few = dataclasses.replace(cands, feasible=np.arange(N_CANDIDATES) < 3)
    with pytest.raises(CalibError, match="3 feasible candidates cannot identify the 37"):
        sel.design_bound(few)
    same = dataclasses.replace(cands, blocks=np.repeat(cands.blocks[:1], N_CANDIDATES, axis=0))
    with pytest.raises(CalibError, match="do not identify every parameter"):
        sel.design_bound(same)
    with pytest.raises(CalibError, match="only the `validation` criterion"):
        sel.design_bound(cands, "D")
    with pytest.raises(CalibError, match="unknown criterion"):
        sel.design_bound(cands, "A")
    with pytest.raises(CalibError, match=r"expected blocks \(N, r, P\)"):
        sel.design_bound_matrix(np.ones((4, 3)), np.eye(3))
    with pytest.raises(CalibError, match="not positive semidefinite"):
        sel.design_bound_matrix(cands.blocks, -cands.validation_weight)
    with pytest.raises(CalibError, match="target variance must be a positive number"):
        sel.design_bound_matrix(np.eye(3)[:, None, :], np.eye(3)).min_configurations(0.0)

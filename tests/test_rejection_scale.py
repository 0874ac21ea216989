"""The neighbour rejection's scores at scale (calib.fit.residual_scores.neighbour_scores):
exact up to EXACT_UP_TO configurations, beyond from each configuration's nearest neighbours.

Oracles from outside the local form: the dense form's own scores on the same rows (a separate
computation over every configuration, kept unchanged), the rows' scores recomputed by hand from
the dense form's formulas, blunders placed by hand in a smooth field (tests/test_residual.py's
`field`)."""

from __future__ import annotations

import numpy as np
import pytest

import calib.fit.residual_scores as scores
from calib.fit.residual import Rows
from calib.fit.residual_scores import neighbour_scores
from calib.fit.robust import blunder_scores, outliers
from tests.test_residual import SIGMA  # 0.01 deg, 0.05 mm
from tests.test_residual import field as _field  # a smooth error field written there


def _rows(n: int, half_width: float, blunders: dict[int, float], seed: int = 0) -> Rows:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-half_width, half_width, (n, 6))
    y = _field(q) + rng.normal(size=(n, 6)) * SIGMA
    for i, mm in blunders.items():
        y[i, 3:] += mm * 1e-3 / np.sqrt(3)
    return Rows(q, y, np.tile(1.0 / SIGMA, (n, 1)), np.zeros((n, 3)))


def _rejected(rows: Rows, s2: np.ndarray, k: np.ndarray) -> set[int]:
    misfit = np.einsum("ij,ij->i", rows.y * rows.w, rows.y * rows.w)
    b = blunder_scores(s2, misfit, k)
    out, _, _ = outliers(b, k, np.ones(len(k), dtype=bool), 0)
    return set(np.flatnonzero(out).tolist())


@pytest.fixture(scope="module")
def medium():
    """300 configurations in a 1.2 rad cube (dense enough for neighbours), 3 blunders of
    1.5-2 mm."""
    rows = _rows(300, 0.6, {5: 2.0, 17: -2.0, 200: 1.5})
    return rows, neighbour_scores(rows, local=False), neighbour_scores(rows, local=True)


def test_the_dense_form_is_kept_up_to_the_threshold(monkeypatch):
    """Below EXACT_UP_TO the default is the dense form to 1e-12; one configuration more and it
    is the local one (the scores differ). Catches the switch at the wrong count, or the local
    form leaking into small campaigns (FANUC's 36 configurations, every existing test)."""
    monkeypatch.setattr(scores, "EXACT_UP_TO", 60)
    rows = _rows(60, 0.6, {3: 1.0})
    dense, _, _ = neighbour_scores(rows, local=False)
    default, _, _ = neighbour_scores(rows)
    np.testing.assert_allclose(default, dense, rtol=1e-12, atol=0)
    more = _rows(61, 0.6, {3: 1.0})
    ratio = neighbour_scores(more)[0] / neighbour_scores(more, local=False)[0]
    assert np.max(np.abs(ratio - 1)) > 1e-6


def test_local_agrees_with_dense_on_a_medium_case(medium):
    """300 configurations, the local form forced: the same length and rho within a step of the
    grid chosen, the same rows rejected (the three blunders), the blunders' scores within 10 %
    and the median row's within 15 % of the dense form's (measured: 4-7 % and 7 %).
    Catches a wrong neighbour index or a held-out configuration left in its own
    neighbourhood's fit (its score collapses), a neighbourhood too small."""
    rows, (s_dense, k, b_dense), (s_local, _, b_local) = medium
    assert b_local.length == b_dense.length
    assert b_local.rho is not None and b_dense.rho is not None
    assert abs(np.log10(b_local.rho / b_dense.rho)) <= 0.51  # at most one step of RHOS
    assert _rejected(rows, s_local, k) == _rejected(rows, s_dense, k) == {5, 17, 200}
    np.testing.assert_allclose(s_local[[5, 17, 200]], s_dense[[5, 17, 200]], rtol=0.10)
    assert abs(np.median(s_local / s_dense) - 1) < 0.15


def test_local_scores_by_hand_at_one_configuration(medium):
    """Configuration 5's local score recomputed here: the Gaussian process on its NEIGHBOURS
    nearest (by chord), itself held out, its prediction error squared over the predictive
    variance, summed over the six components, over tau^2 taken from the local form's own
    alpha (the one global quantity). Catches the wrong neighbour set or the wrong row of U."""
    rows, _, (s_local, _, best) = medium
    q, z = rows.q, rows.y * rows.w
    d2 = np.sum((2 * np.sin((q[:, None] - q[None]) / 2)) ** 2, axis=-1)
    nb = np.argsort(d2[5])[: scores.NEIGHBOURS]
    assert nb[0] == 5
    K = np.exp(-d2[np.ix_(nb, nb)] / (2 * best.length**2))
    ratio = []
    for c in range(6):
        D = (SIGMA[c] if c < 3 else SIGMA[3]) ** 2  # the prior's scale: median sigma of the group
        Kc = K * D * rows.w[0, c] ** 2
        tr = nb[1:]
        A = Kc[1:, 1:] + best.rho * np.eye(len(tr))
        mean = Kc[0, 1:] @ np.linalg.solve(A, z[tr, c])
        var = Kc[0, 0] + best.rho - Kc[0, 1:] @ np.linalg.solve(A, Kc[1:, 0])
        ratio.append((z[5, c] - mean) ** 2 / var)
    # s2 = sum ratio / tau2: the ratio of configuration 5 to configuration 17 fixes tau2 out
    s = float(np.sum(ratio))
    nb17 = np.argsort(d2[17])[: scores.NEIGHBOURS]
    K17 = np.exp(-d2[np.ix_(nb17, nb17)] / (2 * best.length**2))
    r17 = 0.0
    for c in range(6):
        D = (SIGMA[c] if c < 3 else SIGMA[3]) ** 2
        Kc = K17 * D * rows.w[0, c] ** 2
        A = Kc[1:, 1:] + best.rho * np.eye(len(nb17) - 1)
        mean = Kc[0, 1:] @ np.linalg.solve(A, z[nb17[1:], c])
        var = Kc[0, 0] + best.rho - Kc[0, 1:] @ np.linalg.solve(A, Kc[1:, 0])
        r17 += (z[17, c] - mean) ** 2 / var
    assert s_local[5] / s_local[17] == pytest.approx(s / r17, rel=1e-8)


def test_a_blunder_among_2500_configurations_is_rejected():
    """2,500 configurations (the default takes the local form), one of 2 mm: rejected, and
    no other row. Catches a local form that loses the blunder or flags good rows."""
    rows = _rows(2500, 0.6, {1234: 2.0}, seed=3)
    s2, k, best = neighbour_scores(rows)
    assert best.length is not None  # the field is learned: the neighbours judge
    assert _rejected(rows, s2, k) == {1234}


# --- configurations of several rows (three SMRs each: the local form of _LocalBlocks) ----------

LEVER = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.02, 0.06, 0.0]])  # the nest [m]


def _smr_rows(n: int, half_width: float, blunders: dict[int, float], seed: int = 0) -> Rows:
    """n configurations of three SMRs (rows 3 i .. 3 i + 2): positions only, each moved by the
    field's shift and its turn at the SMR's lever arm (dp + dtheta x o), noise 0.05 mm, and
    blunders (mm) on the rows given."""
    rng = np.random.default_rng(seed)
    qc = rng.uniform(-half_width, half_width, (n, 6))
    f = np.repeat(_field(qc), 3, axis=0)
    lever = np.tile(LEVER, (n, 1))
    y = np.zeros((3 * n, 6))
    y[:, 3:] = f[:, 3:] + np.cross(f[:, :3], lever) + rng.normal(size=(3 * n, 3)) * SIGMA[3]
    for i, mm in blunders.items():
        y[i, 3:] += mm * 1e-3 / np.sqrt(3)
    w = np.zeros((3 * n, 6))
    w[:, 3:] = 1.0 / SIGMA[3]
    return Rows(np.repeat(qc, 3, axis=0), y, w, lever)


@pytest.fixture(scope="module")
def smr_medium():
    """80 configurations of three SMRs in a 0.6 rad cube, blunders of 1.5-2 mm on three rows
    (of configurations 1, 17 and 66)."""
    rows = _smr_rows(80, 0.3, {5: 2.0, 52: -2.0, 200: 1.5})
    return rows, neighbour_scores(rows, local=False), neighbour_scores(rows, local=True)


def test_local_agrees_with_dense_on_smr_rows(smr_medium):
    """Three SMRs per configuration (coupled components: the dense form is the whole kernel's
    eigendecomposition), the local form forced: the same length and rho within a step of the
    grid chosen, the same rows rejected (the three blunders), the blunders' scores within 10 %
    and the median row's within 15 % of the dense form's (measured: 1-7 % and 9 %; ordinary
    rows scatter more, 10th-90th percentile 0.61-1.96). Catches the held-out block not first
    in its neighbourhood (another configuration scored in its place), a neighbourhood without
    its configurations' other rows, the blocks' [H^-1]_BB taken from the wrong rows."""
    rows, (s_dense, k, b_dense), (s_local, _, b_local) = smr_medium
    assert b_local.length == b_dense.length
    assert b_local.rho is not None and b_dense.rho is not None
    assert abs(np.log10(b_local.rho / b_dense.rho)) <= 0.51
    assert _rejected(rows, s_local, k) == _rejected(rows, s_dense, k) == {5, 52, 200}
    np.testing.assert_allclose(s_local[[5, 52, 200]], s_dense[[5, 52, 200]], rtol=0.10)
    assert abs(np.median(s_local / s_dense) - 1) < 0.15


def test_smr_rows_take_the_local_form_beyond_the_threshold(monkeypatch):
    """Configurations of several rows: the dense form up to EXACT_UP_TO (to 1e-12), the local
    one beyond (the dense form of 1,000 configurations of three SMRs is an eigendecomposition
    of 9,000 measurements per length). Catches the local form kept to one-row campaigns."""
    monkeypatch.setattr(scores, "EXACT_UP_TO", 30)
    rows = _smr_rows(30, 0.3, {4: 2.0}, seed=2)
    np.testing.assert_allclose(neighbour_scores(rows)[0], neighbour_scores(rows, local=False)[0],
                               rtol=1e-12, atol=0)  # fmt: skip
    more = _smr_rows(31, 0.3, {4: 2.0}, seed=2)
    calls = []
    real = scores._block_scores
    monkeypatch.setattr(scores, "_block_scores", lambda *a: calls.append(1) or real(*a))
    neighbour_scores(more)
    assert calls == [1]

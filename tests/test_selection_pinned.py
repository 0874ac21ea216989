"""Issue 16 item 0: the batched rank-one scoring (calib.design.selection `_scores_after`,
`score_additions`) and the shared greedy pass (`select_each`) choose exactly the configurations
the per-candidate code chose before them.

PINNED holds the indices and accepted DETMAX exchanges that calib.design.selection returned at
commit a5867b4 (before the change: one Cholesky solve per step, a separate `select` per K) for 250
seeded candidates, every criterion, K = 8 (greedy start under the ridge) and 25, and K = 20
with three fixed configurations. The numbers come from that older code, not from the code under
test."""

from __future__ import annotations

import numpy as np
import pytest

from calib.design import selection as sel
from calib.fit.models import make_model
from calib.robot.description import Robot
from tests.conftest import random_q

PINNED: dict[str, tuple[list[int], int]] = {
    "parallelogram+compliance/D/8": ([64, 222, 4, 143, 201, 86, 67, 160], 3),
    "parallelogram+compliance/D/25": (
        [64, 76, 94, 36, 222, 86, 143, 201, 67, 93, 211, 183, 58, 44, 3, 107, 245, 35, 240]
        + [42, 235, 131, 241, 124, 216],
        3,
    ),
    "parallelogram+compliance/O1/8": ([222, 86, 143, 201, 211, 20, 235, 81], 3),
    "parallelogram+compliance/O1/25": (
        [64, 94, 222, 86, 201, 211, 20, 67, 58, 241, 109, 93, 27, 240, 183, 235, 35, 245, 42]
        + [12, 129, 107, 216, 165, 87],
        7,
    ),
    "parallelogram+compliance/O5/8": ([64, 94, 36, 222, 4, 86, 74, 224], 1),
    "parallelogram+compliance/O5/25": (
        [64, 222, 86, 74, 224, 125, 46, 211, 214, 235, 80, 179, 183, 23, 176, 26, 42, 0, 245]
        + [193, 130, 208, 210, 67, 240],
        7,
    ),
    "parallelogram+compliance/validation/8": ([64, 76, 94, 36, 222, 4, 86, 204], 0),
    "parallelogram+compliance/validation/25": (
        [64, 76, 94, 36, 222, 86, 84, 23, 33, 163, 143, 67, 83, 209, 126, 142, 79, 30, 211]
        + [183, 58, 220, 68, 130, 240],
        5,
    ),
    "parallelogram+gravity/D/8": ([93, 94, 74, 110, 222, 124, 81, 77], 3),
    "parallelogram+gravity/D/25": (
        [93, 94, 110, 222, 216, 124, 42, 245, 240, 235, 67, 35, 58, 64, 211, 107, 201, 87, 12]
        + [210, 95, 217, 241, 86, 187],
        8,
    ),
    "parallelogram+gravity/O1/25": (
        [93, 94, 74, 222, 216, 124, 91, 210, 235, 42, 131, 240, 193, 208, 44, 201, 67, 245]
        + [165, 20, 0, 80, 211, 12, 121],
        10,
    ),
    "parallelogram+gravity/O5/25": (
        [93, 94, 222, 216, 46, 124, 224, 116, 131, 214, 80, 211, 245, 64, 26, 42, 0, 208, 235]
        + [12, 146, 8, 110, 183, 35],
        8,
    ),
    "parallelogram+gravity/validation/25": (
        [93, 94, 74, 110, 222, 216, 124, 145, 245, 201, 1, 42, 19, 44, 156, 146, 211, 180, 7]
        + [64, 229, 207, 52, 12, 157],
        11,
    ),
}
PINNED_FIXED = {
    "parallelogram+compliance": (
        [3, 7, 11, 67, 35, 183, 211, 245, 86, 222, 64, 236, 66, 12, 42, 58, 134, 76, 146, 46],
        5,
    ),
    "parallelogram+gravity": (
        [3, 7, 11, 183, 222, 26, 127, 124, 245, 67, 235, 155, 22, 236, 35, 42, 68, 157, 107, 211],
        6,
    ),
}


@pytest.fixture(scope="module")
def pools(robot: Robot) -> dict[str, sel.CandidateSet]:
    q = random_q(robot, 250, 3)
    return {m: sel.candidate_set(make_model(m, robot), q) for m in PINNED_FIXED}


@pytest.mark.parametrize("key", sorted(PINNED))
def test_selection_is_the_one_before_the_batched_scoring(
    pools: dict[str, sel.CandidateSet], key: str
) -> None:
    """Catches any change of which candidate wins a greedy step or a DETMAX excursion: a sign
    or a missing term in a rank-one update, a wrong ridge, the D stand-in used after the set
    identifies the model (or not before), a shared greedy pass that is not the same."""
    model, criterion, k = key.split("/")
    indices, exchanges = PINNED[key]
    s = sel.select(pools[model], int(k), criterion)
    assert s.indices.tolist() == indices
    assert s.exchanges == exchanges


@pytest.mark.parametrize("model", sorted(PINNED_FIXED))
def test_fixed_selection_is_the_one_before(pools: dict[str, sel.CandidateSet], model: str) -> None:
    """Catches fixed configurations dropped, exchanged or not counted towards k."""
    s = sel.select(pools[model], 20, "validation", fixed=[3, 7, 11])
    assert (s.indices.tolist(), s.exchanges) == PINNED_FIXED[model]


def test_select_each_is_select_once_per_k(pools: dict[str, sel.CandidateSet]) -> None:
    """Catches a shared greedy pass whose DETMAX runs mutate the greedy state the next K
    continues from, results returned in sorted rather than the given order, or evaluation
    counts that leave out the greedy steps."""
    c = pools["parallelogram+compliance"]
    ks = [25, 8, 14, 8]
    each = sel.select_each(c, ks, "validation")
    for k, s in zip(ks, each):
        one = sel.select(c, k, "validation")
        assert s.indices.tolist() == one.indices.tolist()
        assert (s.score, s.greedy_score, s.exchanges, s.evaluations) == (
            one.score,
            one.greedy_score,
            one.exchanges,
            one.evaluations,
        )


@pytest.mark.parametrize("criterion", sel.CRITERIA)
def test_score_additions_match_the_matrix_scores(
    pools: dict[str, sel.CandidateSet], criterion: str
) -> None:
    """score_additions against score_matrix of each M + B_i^T B_i formed explicitly, for a
    ridge-only M (the environment's empty campaign, eigenvalues 1e-8) and a set that
    identifies the model. Catches a Woodbury term with the wrong sign or transpose, the log
    det of M left out, the rows count of O1 not including the new block."""
    c = pools["parallelogram+compliance"]
    P, W = len(c.parameters), c.validation_weight
    for M, rows in ((sel.RIDGE * np.eye(P), 0), (c.information(range(30)) + 0.0, 180)):
        B = c.blocks[200:240]
        fast = sel.score_additions(criterion, M, rows, W, B)
        direct = [sel.score_matrix(criterion, M + b.T @ b, rows + 6, W, 0.0) for b in B]
        # 1e-7: the ridge-only M (eigenvalues 1e-8) leaves the two forms 2e-8 apart when the
        # Jacobian's memory order changes (issue 29's batched chain); the mistakes above are
        # off by 1e-3 and more
        np.testing.assert_allclose(fast, direct, rtol=1e-7, atol=1e-10)

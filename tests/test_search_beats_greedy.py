"""Pose selection's search against the simplest alternatives, on its public behaviour: DETMAX
against greedy on pools where greedy is provably suboptimal (every subset scored), and the
gymnasium GreedyPolicy against campaigns of random configurations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from calib.design import selection as sel
from calib.fit.models import make_model
from testbed.env import GreedyPolicy, H4CalibrationEnv, run_episode
from testbed.workspace import sample_configurations
from tests.conftest import random_q

POOL, K = 12, 6  # C(12, 6) = 924 subsets: every one can be scored


@pytest.mark.parametrize(("criterion", "seed"), [("D", 5), ("validation", 0)])
def test_detmax_finds_the_best_subset_where_greedy_does_not(robot, criterion, seed):
    """Model 2 without base and tool (28 parameters, 5 configurations at least), a pool of 12
    configurations, 6 to choose: the best subset by exhaustive search beats the greedy pass
    (max_depth=0), so greedy is suboptimal on this pool, and `select` (greedy plus DETMAX)
    returns that best subset. Catches DETMAX's exchange never accepted (`h4 select` would
    then return the greedy set) and an exchange that accepts a worse set."""
    model = make_model("parallelogram", robot, base=False, tool=False)
    cands = sel.candidate_set(model, random_q(robot, POOL, seed))
    scores = {
        s: sel.score(cands, list(s), criterion) for s in itertools.combinations(range(POOL), K)
    }
    best_set, best = max(scores.items(), key=lambda kv: kv[1])
    greedy = sel.select(cands, K, criterion, max_depth=0)
    assert greedy.exchanges == 0
    # the greedy pass's score comes from its rank-one updates, the oracle's from a fresh solve:
    # they agree to the criterion's conditioning (7e-13 relative once the Jacobian's columns
    # were summed in another order, issue 29), so 1e-10; a wrong update is off by far more
    assert greedy.score == pytest.approx(scores[tuple(sorted(greedy.indices))], rel=1e-10)
    assert best > greedy.score + 0.02  # greedy is suboptimal here (by 0.04 and 0.15)
    s = sel.select(cands, K, criterion)
    # the same greedy pass first (greedy_score carries the search's ridge, 1e-5 here)
    assert s.exchanges >= 1 and s.greedy_score == pytest.approx(greedy.greedy_score, abs=1e-12)
    assert tuple(sorted(s.indices)) == best_set
    assert s.score == pytest.approx(best, abs=1e-12)


class RandomPolicy:
    """Configurations drawn at random from the workspace in front of the tracker: what a user
    does without a selection method (the greedy policy draws its candidates the same way)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, env) -> np.ndarray:
        e = env.unwrapped
        q = sample_configurations(e.robot, 1, self.rng, e.tracker_position, e.tool_T)
        return e.action_of_q(q)[0]


@pytest.mark.parametrize("robot_seed", [0, 1, 2])
def test_greedy_policy_beats_random_campaigns(robot_seed):
    """Ten measurements on a seeded testbed robot: the D criterion ((1/P) log det of the scaled
    information) the GreedyPolicy reaches is above that of each of four random campaigns on
    the same robot by more than 0.15, i.e. a determinant exp(0.15 x 37) = 250 times larger.
    Measured on robot 0: greedy 0.26-0.35 over four policy seeds, random -0.43 to -0.03 over
    eight. Catches a GreedyPolicy that returns one of its candidates without looking at the
    expected rewards, which every other env test and the pose-selection run let pass."""
    # the D criterion of Model 4 explicitly: the environment's defaults moved to the
    # validation criterion of Model 5, and this test's numbers are D scores
    env = H4CalibrationEnv(
        budget=10,
        criterion="D",
        model="parallelogram+compliance",
        validate_every=1000,
        n_validation=20,
    )
    greedy = run_episode(env, GreedyPolicy(60, robot_seed), options={"robot_seed": robot_seed})
    assert all(s["measured"] for s in greedy)
    randoms = [
        run_episode(env, RandomPolicy(100 + k), options={"robot_seed": robot_seed})[-1]["score"]
        for k in range(4)
    ]
    assert greedy[-1]["score"] > max(randoms) + 0.15, (greedy[-1]["score"], randoms)

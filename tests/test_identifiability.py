"""Identifiable parameter sets: rank, completeness and minimality, dependencies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.errors import IdentifiabilityError
from calib.fit.identifiability import analyse, check_complete_minimal
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.kinematics import evaluate
from tests.conftest import random_q

EXPECTED = {
    "serial": 30,
    "parallelogram": 34,
    "serial+compliance": 33,
    "parallelogram+compliance": 37,
}


@pytest.mark.parametrize(("name", "count"), sorted(EXPECTED.items()))
def test_model_lists_are_complete_and_minimal(robot, name, count):
    model = make_model(name, robot)
    q = random_q(robot, 60, seed=1)
    assert len(model.parameters) == count
    c = check_complete_minimal(model.structure, model.parameters, q)
    assert c.minimal and c.complete, c
    assert c.rank == c.rank_all == count


def test_full_eight_link_chain_has_rank_34(robot):
    model = make_model("parallelogram", robot)
    q = random_q(robot, 60, seed=2)
    c = check_complete_minimal(model.structure, model.parameters, q)
    # every candidate: 6 base, 5 x (1, 2, 2', 3', 4', 3, 4, 5, 6, 7)
    assert len(model.structure.candidates) == 6 + 5 * 10
    assert c.rank_all == 34


def test_dropping_a_parameter_is_reported_incomplete(robot):
    model = make_model("parallelogram", robot)
    q = random_q(robot, 60, seed=3)
    short = tuple(p for p in model.parameters if p != "a_3p")
    c = check_complete_minimal(model.structure, short, q)
    assert c.minimal and not c.complete
    assert "a_3p" in c.raising


def test_adding_a_dependent_parameter_is_not_minimal(robot):
    model = make_model("parallelogram", robot)
    q = random_q(robot, 60, seed=3)
    c = check_complete_minimal(model.structure, (*model.parameters, "a_4p"), q)
    assert not c.minimal
    a = analyse(make_model("parallelogram", robot, parameters=(*model.parameters, "a_4p")), q)
    assert a.rank == 34
    dependent = {n for n, _ in a.dependent}
    assert dependent & {"a_4p", "a_2p"}  # a_4p and a_2p are the dependent pair (Sec. 2.3)


def test_condition_number_is_moderate(robot):
    """Catches a condition number or an O1 off by a factor (O1 not divided by sqrt(rows):
    about 23 times too large here), which `O1 > 0` could not."""
    q = random_q(robot, 90, 4)
    a = analyse(make_model("parallelogram", robot, base=False, tool=False), q)
    assert a.full_rank
    # The paper reports 92 for its chosen pose set; 20 random sets of 90 gave 268-366 (the
    # raw Jacobian mixes radians with metres, so its conditioning depends on the set):
    # within a factor of about 2 of that range.
    assert 150 < a.condition_unscaled < 700
    # O1 = (prod sigma_i)^(1/P) / sqrt(m) of the column-normalised Jacobian (Borm and Menq).
    # Unit columns: sum sigma_i^2 = P, so the geometric mean is at most 1 (AM-GM); and
    # sigma_max >= 1 (a unit column), so sigma_min >= 1 / condition. Hence
    # 1 / (condition sqrt(m)) <= O1 <= 1 / sqrt(m), m = 6 x 90 rows.
    m = 6 * len(q)
    assert 1 / (a.condition * math.sqrt(m)) <= a.O1 <= 1 / math.sqrt(m)


def test_constant_theta1_is_rank_deficient_and_names_parameters(robot):
    model = make_model("parallelogram", robot)
    q = random_q(robot, 60, seed=5)
    q[:, 0] = 0.3
    a = analyse(model, q)
    assert not a.full_rank
    named = {n for n, _ in a.dependent} | set(a.not_identifiable)
    assert named & {"a_0", "b_0", "alpha_0", "beta_0", "theta_1", "d_1", "a_1", "alpha_1"}
    truth = evaluate(model.structure, q).poses
    with pytest.raises(IdentifiabilityError, match=r"identifies only \d+ of 34 parameters"):
        identify(model, q, truth[:, :3, 3], truth[:, :3, :3])


def test_position_rows_only_lose_rank_without_orientation(robot):
    """With positions only, the tool orientation has no effect on the probe position."""
    model = make_model("parallelogram", robot)
    q = random_q(robot, 60, seed=6)
    a = analyse(model, q, has_orientation=np.zeros(len(q), dtype=bool))
    assert a.rank < 34

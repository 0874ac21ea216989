"""calib.fit.coverage by hand: the covered ranges of a few joints written here (degrees), and
which configurations leave them, joint by joint."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from calib.fit.coverage import RANGE_TOLERANCE_DEG, covered_ranges, outside


def test_a_row_outside_any_one_joints_range_is_outside():
    """Three joints measured over [-10, 20], [0, 30] and [5, 6] deg (covered_ranges of the
    campaign's joints, in degrees). Rows: inside, at the ends (within the tolerance), and
    outside in joint 1 only, joint 2 only, joint 3 only. Catches a check of one joint only
    (the last) and a range kept in radians."""
    robot = SimpleNamespace(joint_columns=("q1_deg", "q2_deg", "q3_deg"))
    campaign = np.radians([[-10.0, 0.0, 5.0], [20.0, 30.0, 6.0], [0.0, 15.0, 5.5]])
    ranges = covered_ranges(robot, campaign)
    assert list(ranges) == list(robot.joint_columns)
    for c, r in zip(robot.joint_columns, ([-10.0, 20.0], [0.0, 30.0], [5.0, 6.0])):
        assert ranges[c] == pytest.approx(r, abs=1e-12), c
    eps = 0.5 * RANGE_TOLERANCE_DEG
    rows = np.array(
        [
            [0.0, 10.0, 5.5],  # inside
            [-10.0 - eps, 30.0 + eps, 5.0],  # at the ends
            [-11.0, 10.0, 5.5],  # joint 1 below
            [0.0, 31.0, 5.5],  # joint 2 above
            [0.0, 10.0, 6.5],  # joint 3 above
        ]
    )
    got = outside(ranges, robot.joint_columns, np.radians(rows))
    assert got.tolist() == [False, False, True, True, True]


def test_a_fit_that_stops_short_names_the_flat_directions_and_what_holds_them():
    """The not-converged doubt of a narrow campaign's valley (docs/real-campaigns.md): the
    count and the worst three poorly determined parameters in the coverage's order, and the
    prior's hint only when the fit ran without it; a fit with nothing poorly determined
    keeps the plain sentence."""
    from types import SimpleNamespace

    from calib.fit.coverage import not_converged_text

    poor = [
        {"parameter": n, "inflation": 1e5, "with": []} for n in ("d_4", "a_5", "theta_4", "d_6")
    ]

    def cal(poor, prior):
        return SimpleNamespace(iterations=50, extra={"coverage": {"poorly_determined": poor},
                                                     "prior": {"enabled": prior}})  # fmt: skip

    plain = "not converged: Gauss-Newton stopped after 50 iterations without meeting its tolerance"
    assert not_converged_text(cal([], False)) == plain
    off = not_converged_text(cal(poor, False))
    assert (
        off.startswith(plain + "; ")
        and "4 poorly determined parameters, worst d_4, a_5, theta_4:" in off
    )
    assert "d_6" not in off and off.endswith(
        "the default prior (without --prior none) holds them and converges"
    )
    on = not_converged_text(cal(poor, True))
    assert "worst d_4, a_5, theta_4" in on and "--prior none" not in on

"""calib.fit.statistics against hand computations."""

from __future__ import annotations

import math

import pytest

from calib.fit.statistics import (
    complete_count,
    mean_interval,
    ordering_frequencies,
    pairwise_frequencies,
)


def test_mean_interval_matches_a_hand_computed_t_interval():
    """1, 2, 3, 4: mean 2.5, std sqrt(5/3) = 1.29099, t(0.975, 3 dof) = 3.18245 (tables), so
    the half-width is 3.18245 * 1.29099 / 2 = 2.05426. Catches the population std (n in the
    denominator), a normal quantile (1.96) instead of Student's, sqrt(n - 1) for sqrt(n), and
    a one-sided quantile."""
    iv = mean_interval([1.0, 2.0, 3.0, 4.0])
    assert iv.n == 4
    assert iv.mean == pytest.approx(2.5)
    assert iv.std == pytest.approx(math.sqrt(5 / 3))
    assert iv.low == pytest.approx(2.5 - 2.05426, abs=1e-4)
    assert iv.high == pytest.approx(2.5 + 2.05426, abs=1e-4)


def test_mean_interval_leaves_out_missing_values_and_has_no_spread_of_one():
    """None and NaN are not values (a failed seed): catches them counted as 0 or poisoning the
    mean; a single value has no std or interval (NaN), not 0."""
    iv = mean_interval([2.0, None, math.nan, 4.0], level=0.9)
    assert iv.n == 2 and iv.mean == pytest.approx(3.0)
    # t(0.95, 1 dof) = 6.31375: half-width 6.31375 * sqrt(2) / sqrt(2)
    assert iv.high - iv.mean == pytest.approx(6.31375, abs=1e-4)
    one = mean_interval([7.0, None])
    assert one.n == 1 and one.mean == 7.0
    assert math.isnan(one.std) and math.isnan(one.low) and math.isnan(one.high)
    assert mean_interval([]).n == 0


def test_ordering_frequencies_count_each_sample_once_smallest_first():
    """Four samples, by hand: a < b < c twice, c < a < b once, b < a < c once; the sample with
    a missing value is left out. Catches descending order, counting a sample with a missing
    value, and orderings keyed by value instead of by model."""
    table = {
        "a": [1.0, 1.0, 5.0, 2.0, 0.0],
        "b": [2.0, 3.0, 6.0, 1.0, None],
        "c": [3.0, 9.0, 4.0, 3.0, 1.0],
    }
    assert ordering_frequencies(table) == [
        (("a", "b", "c"), 2),
        (("c", "a", "b"), 1),
        (("b", "a", "c"), 1),
    ]
    assert complete_count(table) == 4


def test_ordering_ties_keep_the_table_order():
    """Equal values: the model listed first comes first (a stable, documented rule rather than
    whatever sorting strings gives)."""
    assert ordering_frequencies({"z": [1.0], "a": [1.0]}) == [(("z", "a"), 1)]


def test_pairwise_frequencies_by_hand():
    """The same table: a below b in samples 0, 1, 2 (3), b below a in sample 3 (1), c below a
    in sample 2 only; ties count for neither. Catches <= for < and counting the incomplete
    sample."""
    table = {
        "a": [1.0, 1.0, 5.0, 2.0, 0.0],
        "b": [2.0, 3.0, 6.0, 1.0, None],
        "c": [3.0, 9.0, 4.0, 2.0, 1.0],
    }
    p = pairwise_frequencies(table)
    assert p[("a", "b")] == 3 and p[("b", "a")] == 1
    assert p[("c", "a")] == 1 and p[("a", "c")] == 2  # sample 3: a == c
    assert len(p) == 6


def test_unequal_lengths_are_refused():
    with pytest.raises(ValueError, match="one value per sample"):
        ordering_frequencies({"a": [1.0, 2.0], "b": [1.0]})

"""Statistics over repeated studies (seeds): a mean's confidence interval, and how often each
ordering of several models, and each pair's order, holds.

Pure functions of plain numbers; missing values are None or NaN.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class Interval:
    """The mean of n values, their sample standard deviation (n - 1 in the denominator) and
    the two-sided Student-t confidence interval [low, high] of the mean at `level`; std, low
    and high are NaN for fewer than two values (no spread to estimate)."""

    n: int
    mean: float
    std: float
    low: float
    high: float
    level: float


def _finite(values: Sequence[float | None]) -> np.ndarray:
    arr = np.array([math.nan if v is None else float(v) for v in values], dtype=float)
    return arr[np.isfinite(arr)]


def mean_interval(values: Sequence[float | None], level: float = 0.95) -> Interval:
    """Mean, std and the `level` confidence interval of the mean (Student t with n - 1
    degrees of freedom) of the finite values; None and NaN are left out."""
    if not 0 < level < 1:
        raise ValueError(f"level must be between 0 and 1, got {level}")
    v = _finite(values)
    n = int(v.size)
    if n == 0:
        return Interval(0, math.nan, math.nan, math.nan, math.nan, level)
    mean = float(v.mean())
    if n == 1:
        return Interval(1, mean, math.nan, math.nan, math.nan, level)
    std = float(v.std(ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * std / math.sqrt(n)
    return Interval(n, mean, std, mean - half, mean + half, level)


def _complete_samples(table: Mapping[str, Sequence[float | None]]) -> list[dict[str, float]]:
    """The samples (index k of every model's list) where every model has a finite value."""
    names = list(table)
    if not names:
        return []
    lengths = {len(v) for v in table.values()}
    if len(lengths) != 1:
        raise ValueError(f"every model needs one value per sample, got lengths {sorted(lengths)}")
    out = []
    for k in range(lengths.pop()):
        row = {m: table[m][k] for m in names}
        if all(v is not None and math.isfinite(float(v)) for v in row.values()):
            out.append({m: float(v) for m, v in row.items()})  # type: ignore[arg-type]
    return out


def ordering_frequencies(
    table: Mapping[str, Sequence[float | None]],
) -> list[tuple[tuple[str, ...], int]]:
    """How often each ordering of the models holds, smallest value first: `table[model][k]` is
    the model's value in sample k (a seed). Samples where a model has no value are left out;
    equal values keep the models' order in `table`. Most frequent ordering first (ties in
    the order first seen)."""
    names = list(table)
    counts: Counter[tuple[str, ...]] = Counter()
    for row in _complete_samples(table):
        counts[tuple(sorted(names, key=lambda m: (row[m], names.index(m))))] += 1
    return counts.most_common()


def pairwise_frequencies(
    table: Mapping[str, Sequence[float | None]],
) -> dict[tuple[str, str], int]:
    """(a, b) -> in how many samples a's value is strictly below b's, over the samples where
    every model has a value (the same samples as `ordering_frequencies`)."""
    names = list(table)
    rows = _complete_samples(table)
    return {
        (a, b): sum(1 for row in rows if row[a] < row[b]) for a in names for b in names if a != b
    }


def complete_count(table: Mapping[str, Sequence[float | None]]) -> int:
    """How many samples have a value for every model (what the frequencies count from)."""
    return len(_complete_samples(table))

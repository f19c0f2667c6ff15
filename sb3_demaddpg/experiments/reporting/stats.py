"""Confidence intervals: Student's t-interval over seeds, Welch's interval for a difference of two methods' means over
seeds, Wilson's score interval for a success rate over episodes."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from scipy import stats


def t_quantile_975(df: int) -> float:
    """
    The 0.975 quantile of Student's t with ``df`` degrees of freedom (``scipy.stats.t``).

    :param df: degrees of freedom, >= 1
    """
    if not (isinstance(df, (int, np.integer)) and df >= 1):
        raise ValueError(f"df must be an int >= 1, got {df!r}")
    return float(stats.t.ppf(0.975, df))


class Interval(NamedTuple):
    """A mean over seeds with its 95% t-interval; ``n`` is the number of finite values used."""

    mean: float
    low: float
    high: float
    n: int


def t_interval(values: Iterable[float]) -> Interval:
    """
    Mean and 95% Student t confidence interval ``mean +- t_{0.975, n-1} * s / sqrt(n)`` of the finite values
    (NaN are left out: e.g. the steps to connect of a seed without a successful episode). With one value the
    bounds are NaN; with none, everything is.

    :param values: one value per seed
    """
    x = np.asarray(list(values), dtype=float)
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    mean = float(x.mean())
    if n == 1:
        return Interval(mean, math.nan, math.nan, 1)
    half = t_quantile_975(n - 1) * float(x.std(ddof=1)) / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n)


def welch_interval(first: Iterable[float], second: Iterable[float]) -> Interval:
    """
    The difference of two means over independent seeds, ``mean(first) - mean(second)``, with Welch's 95% interval
    (Student's t with the Welch-Satterthwaite degrees of freedom; the two spreads need not be equal). NaN are left
    out; with fewer than 2 finite values on a side the bounds are NaN; ``n`` is the smaller side's count.

    :param first: one value per seed
    :param second: one value per seed of the other method
    """
    a, b = (np.asarray(list(v), dtype=float) for v in (first, second))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    n = int(min(a.size, b.size))
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    mean = float(a.mean() - b.mean())
    if n == 1:
        return Interval(mean, math.nan, math.nan, 1)
    if a.var() == 0.0 and b.var() == 0.0:
        return Interval(mean, mean, mean, n)
    low, high = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    return Interval(mean, float(low), float(high), n)


def wilson_interval(successes: Iterable[bool]) -> Interval:
    """
    A success rate over episodes with its 95% Wilson score interval, which stays inside [0, 1] and is not empty at a
    rate of 0 or 1 (where a t-interval over the 0/1 outcomes would be).

    :param successes: one outcome per episode
    """
    x = np.asarray(list(successes), dtype=bool)
    n = int(x.size)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    z = float(stats.norm.ppf(0.975))
    rate = float(x.mean())
    centre = (rate + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(rate * (1 - rate) / n + z * z / (4 * n * n))
    return Interval(rate, max(0.0, centre - half), min(1.0, centre + half), n)

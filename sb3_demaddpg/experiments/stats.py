"""Confidence intervals over seeds: Student's t-interval (numpy only)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

# t_{0.975}(df), df = 1..30
_T975 = (
    12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
    2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
    2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
)  # fmt: skip
_Z975 = 1.959963984540054


def t_quantile_975(df: int) -> float:
    """
    The 0.975 quantile of Student's t with ``df`` degrees of freedom: a table up to 30, above it the
    Cornish-Fisher expansion (error below 1e-5).

    :param df: degrees of freedom, >= 1
    """
    if not (isinstance(df, (int, np.integer)) and df >= 1):
        raise ValueError(f"df must be an int >= 1, got {df!r}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    return (
        z
        + (z**3 + z) / (4 * df)
        + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
        + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3)
    )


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

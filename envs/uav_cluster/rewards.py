"""Reward formulas of the task (paper eq. 18-20), elementwise over any array shape.

Each formula is a small class whose coefficients are made into arrays once (:class:`ShapingReward`,
:class:`LocalReward`, :class:`GlobalReward`), for a task that applies it on every step: on the arrays of a single
cluster numpy's cost of converting a Python number, or of ``np.where``'s broadcasting, is most of an operation's, so
there a choice between two values is looked up in a table of them (:func:`_pick`).
The functions :func:`shaping_reward`, :func:`local_reward` and :func:`global_reward` are the same formulas for
coefficients given once.
"""

from __future__ import annotations

import numpy as np

#: Up to this many entries, a lookup in a table of two values costs less than ``np.where`` (beyond, more).
_FEW = 64


def _table(if_false: float, if_true: float) -> np.ndarray:
    """The read-only table ``[if_false, if_true]`` of :func:`_pick`."""
    table = np.array([if_false, if_true], dtype=np.float64)
    table.setflags(write=False)
    return table


def _pick(table: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``np.where(mask, table[1], table[0])``, the same values: looked up for a few entries."""
    return table.take(mask) if mask.size <= _FEW else np.where(mask, table[1], table[0])


def _constant(value: float) -> np.ndarray:
    """A read-only 0-d float64 array: an operand a ufunc takes as it is."""
    array = np.array(value, dtype=np.float64)
    array.setflags(write=False)
    return array


class ShapingReward:
    """
    Shaping reward of eq. (18), optionally weighted by progress.

    ``-exp(d / sigma1)`` when ``d > l_max`` and the UAV did not get closer (``delta >= 0``),
    ``exp(d / sigma2)`` when ``d > l_max`` and it got closer, 0 when ``d <= l_max``.

    With ``max_step`` (the longest step, v_max * dt) the approach reward is weighted by the
    fraction of it covered towards the navigator, ``-delta / max_step`` in (0, 1]: the reward of
    eq. (18) for flying straight in at full speed, less for slower approaches. Eq. (18) as
    written rewards any approach however slow, so creeping inwards earns ``exp(d / sigma2)``
    every step; with the weight the approach rewards of a whole flight add up to at most about
    the integral of ``exp(r / sigma2) / max_step`` over the distance flown inwards, whatever the
    number of steps.

    :param max_step: None for eq. (18) as written; else v_max * dt in metres
    """

    def __init__(self, l_max: float, sigma1: float, sigma2: float, max_step: float | None = None) -> None:
        self._l_max = _constant(l_max)
        self._zero = _constant(0.0)
        self._inverse_sigmas = _table(1.0 / sigma1, 1.0 / sigma2)  # 1 / sigma1 unless approaching
        self._signs = _table(-1.0, 1.0)
        self._ones = _table(0.0, 1.0)
        self._minus_one = _constant(-1.0)
        self._minus_max_step = None if max_step is None else _constant(-max_step)

    def __call__(self, distance: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """
        :param distance: d_i(t), distance to the virtual navigator after the step, metres
        :param delta: d_i(t) - d_i(t - 1), metres
        """
        distance = np.asarray(distance, dtype=np.float64)
        delta = np.asarray(delta, dtype=np.float64)
        approaching = delta < self._zero
        # +1 (eq. 18) or the progress weight -delta / max_step when approaching, -1 otherwise
        if self._minus_max_step is None:
            sign = _pick(self._signs, approaching)
        else:
            sign = np.where(approaching, delta / self._minus_max_step, self._minus_one)
        magnitude = np.exp(distance * _pick(self._inverse_sigmas, approaching))
        beyond = distance > self._l_max
        # times (d > l_max) as floats: 0.0 or 1.0, looked up for a few entries; a product with the bools for many
        return magnitude * sign * (_pick(self._ones, beyond) if beyond.size <= _FEW else beyond)


class LocalReward:
    """Local reward of eq. (20): the shaping reward, plus r_c (<= 0) where the UAV tried to leave S."""

    def __init__(self, r_c: float) -> None:
        self._r_c = _constant(r_c)
        self._penalties = _table(r_c * 0.0, r_c * 1.0)  # r_c times 0 or 1, as an exceeded flag weighs it

    def __call__(self, shaping: np.ndarray, exceeded: np.ndarray) -> np.ndarray:
        exceeded = np.asarray(exceeded, dtype=bool)
        penalty = self._penalties.take(exceeded) if exceeded.size <= _FEW else self._r_c * exceeded
        return np.asarray(shaping, dtype=np.float64) + penalty


class GlobalReward:
    """Global reward of eq. (19): R2 where the cluster reached its connectivity target, else 0."""

    def __init__(self, r2: float) -> None:
        self._values = _table(0.0, float(r2))

    def __call__(self, target_reached: np.ndarray) -> np.ndarray:
        return _pick(self._values, np.asarray(target_reached, dtype=bool))


def shaping_reward(
    distance: np.ndarray,
    delta: np.ndarray,
    l_max: float,
    sigma1: float,
    sigma2: float,
    max_step: float | None = None,
) -> np.ndarray:
    """
    Shaping reward of eq. (18) (:class:`ShapingReward`), optionally weighted by progress.

    :param distance: d_i(t), distance to the virtual navigator after the step, metres
    :param delta: d_i(t) - d_i(t - 1), metres
    :param max_step: None for eq. (18) as written; else v_max * dt in metres
    """
    return ShapingReward(l_max, sigma1, sigma2, max_step)(distance, delta)


def local_reward(shaping: np.ndarray, exceeded: np.ndarray, r_c: float) -> np.ndarray:
    """Local reward of eq. (20): the shaping reward, plus r_c (<= 0) where the UAV tried to leave S."""
    return LocalReward(r_c)(shaping, exceeded)


def global_reward(target_reached: np.ndarray, r2: float) -> np.ndarray:
    """Global reward of eq. (19): R2 where the cluster reached its connectivity target, else 0."""
    return GlobalReward(r2)(target_reached)

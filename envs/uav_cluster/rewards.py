"""Reward formulas of the task (paper eq. 18-20), elementwise over any array shape."""

from __future__ import annotations

import numpy as np


def shaping_reward(
    distance: np.ndarray,
    delta: np.ndarray,
    l_max: float,
    sigma1: float,
    sigma2: float,
    max_step: float | None = None,
) -> np.ndarray:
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

    :param distance: d_i(t), distance to the virtual navigator after the step, metres
    :param delta: d_i(t) - d_i(t - 1), metres
    :param max_step: None for eq. (18) as written; else v_max * dt in metres
    """
    distance = np.asarray(distance, dtype=np.float64)
    delta = np.asarray(delta, dtype=np.float64)
    approaching = delta < 0
    magnitude = np.exp(distance * np.where(approaching, 1.0 / sigma2, 1.0 / sigma1))
    # +1 (eq. 18) or the progress weight -delta / max_step when approaching, -1 otherwise
    sign = np.where(approaching, 1.0 if max_step is None else delta / -max_step, -1.0)
    return magnitude * sign * (distance > l_max)


def local_reward(shaping: np.ndarray, exceeded: np.ndarray, r_c: float) -> np.ndarray:
    """Local reward of eq. (20): the shaping reward, plus r_c (<= 0) where the UAV tried to leave S."""
    return np.asarray(shaping, dtype=np.float64) + r_c * np.asarray(exceeded, dtype=np.float64)


def global_reward(target_reached: np.ndarray, r2: float) -> np.ndarray:
    """Global reward of eq. (19): R2 where the cluster reached its connectivity target, else 0."""
    return np.where(np.asarray(target_reached, dtype=bool), float(r2), 0.0)

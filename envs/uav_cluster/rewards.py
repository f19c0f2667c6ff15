"""Reward formulas of the task (paper eq. 18-20), elementwise over any array shape."""

from __future__ import annotations

import numpy as np


def shaping_reward(distance: np.ndarray, delta: np.ndarray, l_max: float, sigma1: float, sigma2: float) -> np.ndarray:
    """
    Gaussian-type shaping reward of eq. (18).

    ``-exp(d / sigma1)`` when ``d > l_max`` and the UAV did not get closer (``delta >= 0``),
    ``exp(d / sigma2)`` when ``d > l_max`` and it got closer, 0 when ``d <= l_max``.

    :param distance: d_i(t), distance to the virtual navigator after the step, metres
    :param delta: d_i(t) - d_i(t - 1), metres
    """
    distance = np.asarray(distance, dtype=np.float64)
    approaching = np.asarray(delta) < 0
    magnitude = np.exp(distance * np.where(approaching, 1.0 / sigma2, 1.0 / sigma1))
    return np.where(approaching, magnitude, -magnitude) * (distance > l_max)


def local_reward(shaping: np.ndarray, exceeded: np.ndarray, r_c: float) -> np.ndarray:
    """Local reward of eq. (20): the shaping reward, plus r_c (<= 0) where the UAV tried to leave S."""
    return np.asarray(shaping, dtype=np.float64) + r_c * np.asarray(exceeded, dtype=np.float64)


def global_reward(target_reached: np.ndarray, r2: float) -> np.ndarray:
    """Global reward of eq. (19): R2 where the cluster reached its connectivity target, else 0."""
    return np.where(np.asarray(target_reached, dtype=bool), float(r2), 0.0)

"""Eq. 18-20 on hand-made cases."""

import math

import numpy as np
import pytest

from uav_cluster import rewards


def test_shaping_reward_eq_18() -> None:
    l_max, s1, s2 = 30.0, 50.0, 100.0
    distance = np.array([40.0, 40.0, 40.0, 30.0, 29.0, 30.0001])
    delta = np.array([1.0, 0.0, -1.0, -1.0, 1.0, -0.5])
    expected = [-math.exp(40 / s1), -math.exp(40 / s1), math.exp(40 / s2), 0.0, 0.0, math.exp(30.0001 / s2)]
    np.testing.assert_allclose(rewards.shaping_reward(distance, delta, l_max, s1, s2), expected)


def test_progress_weighting_scales_only_the_approach_reward() -> None:
    distance = np.array([40.0, 40.0, 40.0, 20.0])
    delta = np.array([-2.0, -0.5, 0.3, -2.0])
    weighted = rewards.shaping_reward(distance, delta, 30.0, 50.0, 100.0, max_step=2.0)
    np.testing.assert_allclose(weighted, [math.exp(0.4), 0.25 * math.exp(0.4), -math.exp(0.8), 0.0])


def test_slow_approach_farms_eq_18_but_not_the_progress_version() -> None:
    """Creeping from 50 m to l_max in many small steps against flying straight in (2 m per step)."""

    def total(step: float, max_step: float | None) -> float:
        path = np.arange(50.0, 30.0, -step)  # distances after each step
        return float(rewards.shaping_reward(path[1:], np.diff(path), 30.0, 50.0, 100.0, max_step).sum())

    # Eq. (18) as written: 40 times the steps, about 20 times the reward.
    assert total(0.05, None) > 15 * total(2.0, None)
    # Weighted by progress: the same distance flown earns the same, however slowly.
    assert total(0.05, 2.0) == pytest.approx(total(2.0, 2.0), rel=0.15)


def test_local_reward_eq_20_adds_punishment_where_exceeded() -> None:
    shaping = np.array([1.5, -2.0, 0.0])
    local = rewards.local_reward(shaping, np.array([False, True, True]), r_c=-10.0)
    np.testing.assert_allclose(local, [1.5, -12.0, -10.0])


def test_global_reward_eq_19() -> None:
    np.testing.assert_allclose(rewards.global_reward(np.array([True, False]), r2=100.0), [100.0, 0.0])

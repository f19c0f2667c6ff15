"""Eq. 18-20 on hand-made cases."""

import math

import numpy as np

from uav_cluster import rewards


def test_shaping_reward_eq_18() -> None:
    l_max, s1, s2 = 30.0, 50.0, 100.0
    distance = np.array([40.0, 40.0, 40.0, 30.0, 29.0, 30.0001])
    delta = np.array([1.0, 0.0, -1.0, -1.0, 1.0, -0.5])
    expected = [-math.exp(40 / s1), -math.exp(40 / s1), math.exp(40 / s2), 0.0, 0.0, math.exp(30.0001 / s2)]
    np.testing.assert_allclose(rewards.shaping_reward(distance, delta, l_max, s1, s2), expected)


def test_local_reward_eq_20_adds_punishment_where_exceeded() -> None:
    shaping = np.array([1.5, -2.0, 0.0])
    local = rewards.local_reward(shaping, np.array([False, True, True]), r_c=-10.0)
    np.testing.assert_allclose(local, [1.5, -12.0, -10.0])


def test_global_reward_eq_19() -> None:
    np.testing.assert_allclose(rewards.global_reward(np.array([True, False]), r2=100.0), [100.0, 0.0])

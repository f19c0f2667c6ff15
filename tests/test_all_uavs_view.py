"""observation="all" (``UAVClusterAll-v0``): every UAV sees every other UAV of the episode, nearest first."""

import gymnasium as gym
import numpy as np
import pytest

import uav_cluster
from uav_cluster import ClusterConfig, ObservationLayout, UAVClusterEnv, task_config

#: Five UAVs along x: UAV 0 and UAV 4 are 55 m apart, far beyond the 30 m link range.
POSITIONS = np.array([[-25.0, 1.0, 0.0], [-13.0, -2.0, 1.0], [0.0, 0.0, 0.0], [8.0, 3.0, -1.0], [30.0, 0.0, 0.0]])


def test_every_other_uav_nearest_first_linked_or_not():
    env = UAVClusterEnv(n_uavs=5, action_mode="cartesian", observation="all")
    layout = env.observation_layout
    assert layout == ObservationLayout(own=5, slots=4, slot_dim=3, mask=True)
    assert env.observation_space.shape == (5, 5 + 4 * 4)
    env.reset(seed=0)
    obs = env.sim.set_positions(POSITIONS[None])[0]
    assert env.observation_space.contains(obs)
    own, slots, mask = layout.split(obs)
    h = env.config.half_extent
    np.testing.assert_allclose(own[:, :3], POSITIONS / h, rtol=1e-6)
    assert (own[:, 4] == 1.0).all() and (mask == 1.0).all()  # four others each, out of range or not
    squared = ((POSITIONS[:, None] - POSITIONS[None]) ** 2).sum(axis=-1)
    for i in range(5):
        others = sorted((j for j in range(5) if j != i), key=lambda j: squared[i, j])
        np.testing.assert_allclose(slots[i], (POSITIONS[others] - POSITIONS[i]) / (2 * h), atol=1e-6)


def test_a_lost_uav_is_not_seen_and_sees_nothing():
    env = UAVClusterEnv(n_uavs=(3, 6), observation="all")  # absent UAVs from the start
    assert env.observation_layout.slots == 5
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        alive = info["alive"]
        if not alive.all():
            break
    own, _, mask = env.observation_layout.split(obs)
    m = int(alive.sum())
    assert (obs[~alive] == 0).all()
    assert (mask[alive].sum(axis=1) == m - 1).all() and (own[alive, 4] == 1.0).all()


def test_the_ids_are_v0_with_every_uav_seen():
    for env_id, boundary in (("UAVClusterAll-v0", "rebound"), ("UAVClusterAllTest-v0", "fail")):
        config = task_config(env_id)
        assert config == ClusterConfig(observation="all", boundary=boundary)
        assert gym.make(env_id).observation_space.shape == (8, 5 + 4 * 7)
    assert "UAVClusterAll-v0" in uav_cluster.TASKS


def test_neighbour_slots_is_refused_with_the_all_uavs_view():
    with pytest.raises(
        ValueError, match=r"ClusterConfig.neighbour_slots must be left at its default 4 with observation='all'"
    ):
        ClusterConfig(observation="all", neighbour_slots=7)

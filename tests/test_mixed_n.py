"""A number of UAVs drawn per episode (min_uavs): absent UAVs padded and masked from the start, in every face."""

import dataclasses
import re

import numpy as np
import pytest

import uav_cluster
from sb3_demaddpg import DEMADDPG, PettingZooJointEnv, make_cluster_vec_env
from sb3_demaddpg.experiments import make_shared_ppo_env
from uav_cluster import graph
from uav_cluster.config import ClusterConfig
from uav_cluster.planner import plan_episodes
from uav_cluster.sim import ClusterSim
from uav_cluster.tasks import task_config

MIXED = {"n_uavs": (3, 8), "cube_size": 80.0, "max_steps": 30}


def test_a_pair_of_equal_numbers_flies_the_episodes_of_that_fixed_number():
    # (8, 8) draws 8 every episode and takes nothing from the random stream: the same episodes as n_uavs=8
    drawn, fixed = ClusterSim(ClusterConfig(n_uavs=(8, 8)), 2), ClusterSim(ClusterConfig(n_uavs=8), 2)
    assert (drawn.config.n_uavs, drawn.config.min_uavs) == (8, 8)
    np.testing.assert_array_equal(drawn.reset(seed=3), fixed.reset(seed=3))
    rng = np.random.default_rng(0)
    for _ in range(150):
        actions = rng.integers(0, 6, size=(2, 8))
        a, b = drawn.step(actions), fixed.step(actions)
        np.testing.assert_array_equal(a.local_rewards, b.local_rewards)
        np.testing.assert_array_equal(a.global_reward, b.global_reward)
        done = np.flatnonzero(a.terminated | a.truncated)
        np.testing.assert_array_equal(done, np.flatnonzero(b.terminated | b.truncated))
        if done.size:
            drawn.reset(indices=done)
            fixed.reset(indices=done)
    np.testing.assert_array_equal(drawn.observations(), fixed.observations())
    assert drawn.alive.all()


def test_a_pair_of_n_uavs_draws_the_number_per_episode():
    config = ClusterConfig(n_uavs=(4, 16))
    assert (config.n_uavs, config.min_uavs) == (16, 4)
    assert ClusterConfig(n_uavs=8).min_uavs == 0
    for pair in ((0, 8), (1, 8), (9, 8), (2, 129), (2.5, 8)):
        # the message names the field the caller set and the pair, never min_uavs
        with pytest.raises(
            ValueError, match=r"ClusterConfig\.n_uavs must be a pair \(min, max\) .*got " + re.escape(repr(pair))
        ):
            ClusterConfig(n_uavs=pair)
    with pytest.raises(ValueError, match="n_uavs must be an int, or a pair"):
        ClusterConfig(n_uavs=(4, 8, 12))
    with pytest.raises(ValueError, match=r"losses must be an int in \[0, min_uavs - 2\] = \[0, 1\]"):
        ClusterConfig(n_uavs=(3, 8), losses=2)
    sim = ClusterSim(ClusterConfig(**MIXED), num_clusters=64)
    sim.seed(0)
    counts = []
    for _ in range(5):
        sim.reset()
        alive = sim.alive
        counts.extend(alive.sum(axis=1))
        # The episode's UAVs are 0 .. m - 1, the others padding
        assert (alive == (np.arange(8) < alive.sum(axis=1, keepdims=True))).all()
    assert min(counts) == 3 and max(counts) == 8 and set(counts) == set(range(3, 9))


@pytest.mark.parametrize("observation", ["own", "neighbours"])
def test_absent_uavs_are_masked_from_the_start(observation):
    config = ClusterConfig(**MIXED, observation=observation, neighbour_slots=4)
    sim = ClusterSim(config, num_clusters=16)
    sim.seed(1)
    obs = sim.reset()
    alive = sim.alive
    start = sim.positions
    assert (~alive).any() and (obs[~alive] == 0).all()
    layout = sim.observation_layout
    rng = np.random.default_rng(0)
    for _ in range(10):
        result = sim.step(rng.integers(0, 6, size=(16, 8)))
        np.testing.assert_array_equal(result.alive, alive)  # nobody joins, nobody leaves without losses
        absent = ~alive
        assert (result.observations[absent] == 0).all() and (result.local_rewards[absent] == 0).all()
        np.testing.assert_array_equal(sim.positions[absent], start[absent])  # an absent UAV does not move
        adj = graph.adjacency_bl(sim.positions.transpose(2, 1, 0), config.link_range)
        np.testing.assert_array_equal(result.connected, graph.connected_bl(adj, alive.T))  # the target of the present
        if layout.slots:  # nobody hears an absent UAV: at most m - 1 neighbours present in the slots
            _, _, present = layout.split(result.observations)
            assert (present.sum(axis=-1) <= (alive.sum(axis=1, keepdims=True) - 1)).all()


def test_losses_and_the_jammer_take_the_episodes_uavs():
    hold = dataclasses.replace(task_config("UAVClusterHold-v0"), n_uavs=10, min_uavs=4, loss_window=(1, 3))
    sim = ClusterSim(hold, num_clusters=32)
    sim.seed(2)
    sim.reset()
    present = sim.alive
    for _ in range(4):
        result = sim.step(np.zeros((32, 10), dtype=np.int64))
    lost = present & ~result.alive
    assert (lost.sum(axis=1) == 2).all() and not (result.alive & ~present).any()
    jam = dataclasses.replace(task_config("UAVClusterJam-v0"), n_uavs=12, min_uavs=4)
    sim = ClusterSim(jam, num_clusters=16)
    sim.seed(3)
    for _ in range(3):
        sim.reset()  # every episode gets a placement its own m UAVs can be certified against
    assert len(set(sim.alive.sum(axis=1))) > 1


def test_the_faces_publish_who_is_in_from_the_reset():
    env = make_cluster_vec_env(8, seed=4, task="hold", **MIXED)  # episodes to the horizon
    assert env.agents_can_leave
    env.reset()
    np.testing.assert_array_equal(np.stack([info["alive"] for info in env.reset_infos]), env.sim.alive)
    for _ in range(MIXED["max_steps"]):
        _, _, dones, _ = env.step(np.zeros((8, 8), dtype=np.int64))
    assert dones.all()  # the horizon: every cluster restarted, with the reset infos of its new episode
    np.testing.assert_array_equal(np.stack([info["alive"] for info in env.reset_infos]), env.sim.alive)
    gym_env = uav_cluster.UAVClusterEnv(**MIXED)
    obs, info = gym_env.reset(seed=5)
    assert gym_env.agents_can_leave and (obs[~info["alive"]] == 0).all()
    # The PettingZoo face starts each episode with its UAVs only
    parallel = uav_cluster.parallel_env(**MIXED)
    counts = set()
    for seed in range(8):
        observations, _ = parallel.reset(seed=seed)
        assert list(observations) == parallel.agents == parallel.possible_agents[: len(parallel.agents)]
        counts.add(len(parallel.agents))
    assert len(counts) > 1
    joint = PettingZooJointEnv(
        uav_cluster.parallel_env(**MIXED),
        global_reward=lambda rewards, infos: next(info["global_reward"] for info in infos if info),
        local_rewards=lambda rewards, infos: [info.get("local_reward", 0.0) for info in infos],
    )
    assert joint.agents_can_leave  # as the UAV PettingZoo face declares
    obs, info = joint.reset(seed=6)
    assert (~info["alive"]).any() and (obs[~info["alive"]] == 0).all()
    with pytest.raises(RuntimeError, match="absent from the start needs agents_can_leave=True"):
        PettingZooJointEnv(uav_cluster.parallel_env(**MIXED), agents_can_leave=False).reset(seed=6)


def test_what_cannot_take_a_drawn_number_says_so():
    with pytest.raises(ValueError, match="min_uavs must be 0"):
        plan_episodes(np.zeros((1, 8, 3)), ClusterConfig(**MIXED))
    with pytest.raises(ValueError, match="SuperSuit's per-agent VecEnv needs every agent at each reset"):
        make_shared_ppo_env(2, seed=0, **MIXED)


def test_mixed_n_training_masks_the_absent_from_the_start():
    env = make_cluster_vec_env(4, seed=0, observation="neighbours", **MIXED)
    model = DEMADDPG(
        "MlpPolicy",
        env,
        share_parameters=True,
        policy_kwargs={"set_encoder": "deepsets", "critic_encoder": "set"},
        learning_starts=64,
        batch_size=32,
        seed=0,
    ).learn(600)
    rb = model.replay_buffer
    size = rb.size()
    alive, next_alive = rb.alive[:size], rb.next_alive[:size]
    # No UAV "dies" in these episodes: an absent one is out from its first observation on
    assert (alive == next_alive).all() and (alive == 0).any()
    assert (rb.observations[:size][alive == 0] == 0).all() and (rb.actions[:size][alive == 0] == 0).all()
    actions, _ = model.predict(make_cluster_vec_env(2, seed=1, observation="neighbours", n_uavs=12).reset())
    assert actions.shape == (2, 12)

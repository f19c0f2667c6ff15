"""The algorithms on the UAV-cluster env: every action mode, the string id, and a short learning test."""

import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import uav_cluster
from sb3_demaddpg import DEMADDPG, MADDPG, MATD3

th.set_num_threads(1)

SMALL = {"n_uavs": 3, "cube_size": 60.0, "max_steps": 100}


def _success_rate(policy, n_episodes: int = 100, seed: int = 0) -> float:
    """Success rate on the test env (``boundary="fail"``) over fixed-seed episodes."""
    return float(uav_cluster.evaluate_cluster(policy, n_episodes=n_episodes, seed=seed, **SMALL).success_rate)


@pytest.mark.parametrize("action_mode", ["discrete", "polar", "cartesian"])
@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG, MATD3])
def test_uav_env_every_action_mode(algo, action_mode):
    env = make_vec_env("UAVCluster-v0", n_envs=2, seed=0, env_kwargs={**SMALL, "action_mode": action_mode})
    model = algo("MlpPolicy", env, learning_starts=50, batch_size=32, seed=0).learn(150)
    action, _ = model.predict(env.reset())
    assert env.action_space.contains(action[0])


def test_string_env_id():
    model = DEMADDPG("MlpPolicy", "UAVCluster-v0", learning_starts=30, batch_size=16, seed=0).learn(60)
    assert model.n_envs == 1 and model.n_agents == 8


@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG, MATD3])
def test_learns_to_rebuild_the_network(algo):
    env = make_vec_env("UAVCluster-v0", n_envs=8, seed=0, env_kwargs=SMALL)
    # MATD3's actors update on every 2nd gradient step (policy_delay=2): half as many actor updates per env step
    steps = 24_000 if algo is MATD3 else 16_000
    model = algo("MlpPolicy", env, learning_starts=1_000, batch_size=128, seed=0).learn(steps)
    random_rate = _success_rate(uav_cluster.RandomController(env.action_space, seed=0))
    trained_rate = _success_rate(model)
    assert random_rate < 0.4
    assert trained_rate >= random_rate + 0.5, (trained_rate, random_rate)

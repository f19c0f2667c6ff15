"""PettingZooJointEnv: the joint view of uav_cluster.parallel_env and of MPE2's simple_spread; both algorithms on it."""

from typing import Any

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from joint_envs import LeavingParallelEnv
from pettingzoo import ParallelEnv
from stable_baselines3.common.env_util import make_vec_env

import uav_cluster
from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, PettingZooJointEnv

th.set_num_threads(1)

SMALL = {"n_uavs": 3, "cube_size": 60.0, "max_steps": 30}


def uav_joint(**config: Any) -> PettingZooJointEnv:
    """uav_cluster's agents get local_i + global: take both parts from the infos, as UAVClusterEnv does."""
    return PettingZooJointEnv(
        uav_cluster.parallel_env(**config),
        global_reward=lambda rewards, infos: infos[0]["global_reward"],
        local_rewards=lambda rewards, infos: [info["local_reward"] for info in infos],
    )


@pytest.mark.parametrize("action_mode", ["discrete", "cartesian"])
def test_uav_parallel_env_gives_the_uav_env_transitions(action_mode):
    joint, reference = uav_joint(**SMALL, action_mode=action_mode), uav_cluster.UAVClusterEnv(**SMALL, action_mode=action_mode)
    assert joint.observation_space == reference.observation_space
    assert joint.action_space == reference.action_space
    reference.action_space.seed(0)
    for episode in range(2):
        obs, _ = joint.reset(seed=episode)
        ref_obs, _ = reference.reset(seed=episode)
        np.testing.assert_array_equal(obs, ref_obs)
        done = False
        while not done:
            action = reference.action_space.sample()
            obs, reward, terminated, truncated, info = joint.step(action)
            ref_obs, ref_reward, ref_terminated, ref_truncated, ref_info = reference.step(action)
            np.testing.assert_array_equal(obs, ref_obs)
            assert (terminated, truncated) == (ref_terminated, ref_truncated)
            np.testing.assert_array_equal(info["local_rewards"], ref_info["local_rewards"])
            assert info["global_reward"] == ref_info["global_reward"]
            assert reward == pytest.approx(ref_reward, rel=1e-6, abs=1e-9)
            assert info["is_success"] == ref_info["is_success"]
            done = terminated or truncated


def test_default_decomposition_is_the_team_mean_and_each_agent_remainder():
    env = PettingZooJointEnv(uav_cluster.parallel_env(**SMALL))
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    agent_rewards = np.array([agent_info["local_reward"] + agent_info["global_reward"] for agent_info in info["agent_infos"]])
    np.testing.assert_allclose(info["agent_rewards"], agent_rewards)
    assert info["team_rewards"].tolist() == pytest.approx([agent_rewards.mean()])
    assert info["global_reward"] == pytest.approx(agent_rewards.mean())
    np.testing.assert_allclose(info["local_rewards"], agent_rewards - agent_rewards.mean())
    # The team's reward once, plus what each agent gets beyond it
    assert reward == pytest.approx(agent_rewards.mean() + (agent_rewards - agent_rewards.mean()).sum())


@pytest.mark.parametrize("continuous_actions", [False, True])
def test_simple_spread_joint_view(continuous_actions):
    from mpe2 import simple_spread_v4

    env = PettingZooJointEnv(simple_spread_v4.parallel_env(N=3, max_cycles=10, continuous_actions=continuous_actions))
    check_env(env, skip_render_check=True)
    if continuous_actions:
        assert env.action_space == spaces.Box(0.0, 1.0, (3, 5), np.float32)
    else:
        assert env.action_space == spaces.MultiDiscrete([5] * 3)
    assert env.observation_space.shape == (3, 18)
    obs, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs.shape == (3, 18) and info["local_rewards"].shape == (3,)
        assert reward == pytest.approx(info["global_reward"] + info["local_rewards"].sum())
        assert "is_success" not in info
        steps, done = steps + 1, terminated or truncated
    assert steps == 10 and truncated and not terminated


@pytest.mark.parametrize("continuous_actions", [False, True])
@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG, MATD3])
def test_algorithms_train_on_simple_spread_and_reload(algo, continuous_actions, tmp_path):
    from mpe2 import simple_spread_v4

    def make() -> PettingZooJointEnv:
        return PettingZooJointEnv(simple_spread_v4.parallel_env(N=3, max_cycles=25, continuous_actions=continuous_actions))

    env = make_vec_env(make, n_envs=2, seed=0)
    model = algo("MlpPolicy", env, learning_starts=100, batch_size=32, buffer_size=1_000, seed=0).learn(300)
    assert model._n_updates > 0
    obs = env.reset()
    action, _ = model.predict(obs)
    assert env.action_space.contains(action[0])
    model.save(tmp_path / "model")
    reloaded = algo.load(tmp_path / "model", env=env)
    np.testing.assert_array_equal(reloaded.predict(obs)[0], action)


class _Heterogeneous(ParallelEnv):
    """Two agents; ``b`` differs in its observation or action space."""

    metadata: dict[str, Any] = {"name": "heterogeneous"}

    def __init__(self, differ: str = ""):
        self.possible_agents = ["a", "b"]
        self.agents = []
        self.differ = differ

    def observation_space(self, agent):
        return spaces.Box(-1, 1, (3 if agent == "b" and self.differ == "obs" else 2,), np.float32)

    def action_space(self, agent):
        return spaces.Discrete(4 if agent == "b" and self.differ == "action" else 3)

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        return {agent: np.zeros(2, np.float32) for agent in self.agents}, {agent: {} for agent in self.agents}

    def step(self, actions):
        obs = {agent: np.zeros(2, np.float32) for agent in self.agents}
        return (
            obs,
            dict.fromkeys(self.agents, 0.0),
            dict.fromkeys(self.agents, False),
            dict.fromkeys(self.agents, False),
            {a: {} for a in obs},
        )


def test_agents_that_leave_become_zero_rows_with_reward_zero():
    env = PettingZooJointEnv(LeavingParallelEnv(), agents_can_leave=True)
    obs, info = env.reset(seed=0)
    assert info["alive"].tolist() == [True, True, True] and (obs == 1.0).all()
    steps = [env.step(np.zeros(3, dtype=np.int64)) for _ in range(4)]
    (o1, r1, *_), (o2, r2, t2, u2, i2), (o3, r3, t3, u3, i3), (o4, _, t4, u4, i4) = steps
    assert (o1 == 1.0).all() and r1 == pytest.approx(1.0)  # the team's mean reward, each local reward 0
    # Step 2: b leaves with its reward of that step, and its row is zeros from this observation on
    assert i2["agent_rewards"].tolist() == [1.0, 5.0, 1.0] and i2["alive"].tolist() == [True, False, True]
    np.testing.assert_allclose(i2["local_rewards"], np.array([1.0, 5.0, 1.0]) - 7.0 / 3.0)
    assert o2[1].tolist() == [0.0, 0.0] and o2[0].tolist() == [2.0, 2.0] and not (t2 or u2)
    assert r2 == pytest.approx(7.0 / 3.0)
    # Step 3: its reward is 0, its action is not sent (the env asserts it); the team's mean is over a and c
    assert i3["agent_rewards"].tolist() == [1.0, 0.0, 1.0] and o3[1].tolist() == [0.0, 0.0] and not (t3 or u3)
    assert i3["team_rewards"].tolist() == [1.0] and i3["local_rewards"].tolist() == [0.0, 0.0, 0.0] and r3 == 1.0
    # Step 4: the last agents are truncated together; their final rows are kept
    assert u4 and not t4 and i4["alive"].tolist() == [True, False, True] and o4[2].tolist() == [4.0, 4.0]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(3, dtype=np.int64))


def test_an_agent_that_joins_mid_episode_is_refused():
    env = PettingZooJointEnv(LeavingParallelEnv(join=True))
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(RuntimeError, match=r"agent 'd' joined the episode after it started"):
        env.step(np.zeros(3, dtype=np.int64))


def test_the_uav_hold_task_loses_agents_in_the_joint_view():
    import uav_cluster

    parallel = uav_cluster.parallel_env(**{**uav_cluster.TASKS["UAVClusterHold-v0"], "losses": 3, "loss_window": (1, 3)})
    env = PettingZooJointEnv(
        parallel,
        global_reward=lambda rewards, infos: next(info["global_reward"] for info in infos if info),
        local_rewards=lambda rewards, infos: [info.get("local_reward", 0.0) for info in infos],
    )
    obs, _ = env.reset(seed=4)
    lost = 0
    for _ in range(5):
        obs, _, terminated, truncated, info = env.step(np.zeros(8, dtype=np.int64))
        np.testing.assert_array_equal(info["alive"], parallel.sim.alive[0])
        assert (obs[~info["alive"]] == 0.0).all() and (info["local_rewards"][~info["alive"]] == 0.0).all()
        lost = int((~info["alive"]).sum())
        assert not (terminated or truncated)
    assert lost == 3


def test_agents_that_differ_are_padded_and_a_wrong_action_shape_is_refused():
    env = PettingZooJointEnv(_Heterogeneous(differ="obs"))
    assert env.observation_space.shape == (2, 3) and env.observation_dims == (2, 3)
    env = PettingZooJointEnv(_Heterogeneous(differ="action"))
    assert env.action_space == spaces.MultiDiscrete([3, 4])
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.int64))


def test_a_move_out_of_an_agents_range_or_not_whole_is_refused_by_name():
    from mpe2 import simple_spread_v4

    env = PettingZooJointEnv(simple_spread_v4.parallel_env(N=3, max_cycles=10))
    env.reset(seed=0)
    for bad in (9, -1):
        with pytest.raises(ValueError, match=rf"agent 'agent_1''s move must be an int in \[0, 5\) .*Discrete\(5\).*got {bad}"):
            env.step(np.array([0, bad, 0]))
    with pytest.raises(ValueError, match=r"agent 'agent_2''s move .*got 2\.7"):
        env.step(np.array([0.0, 1.0, 2.7]))
    env.step(np.array([0.0, 1.0, 2.0]))  # a whole number as a float is that move
    env.step(np.array([4, 0, 3]))


def test_a_box_action_out_of_its_bounds_is_refused_not_clipped():
    from mpe2 import simple_spread_v4

    env = PettingZooJointEnv(simple_spread_v4.parallel_env(N=3, max_cycles=10, continuous_actions=True))
    env.reset(seed=0)
    inside = np.full(env.action_space.shape, 0.5, dtype=np.float32)
    for bad in (1.5, -0.25, np.nan):
        action = inside.copy()
        action[0, 2] = bad
        with pytest.raises(
            ValueError, match=r"agent 'agent_0''s action must lie within its space Box\(0\.0, 1\.0.*not clipped"
        ):
            env.step(action)
    env.step(np.ones(env.action_space.shape, dtype=np.float32))  # the bounds themselves are in the space
    env.step(inside)

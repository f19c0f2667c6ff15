"""n-step returns: the buffer's sums of every reward field, against sums written out by hand, and the algorithms' targets."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_demaddpg import DEMADDPG, MADDPG, make_cluster_vec_env
from sb3_demaddpg.common.buffers import MultiAgentReplayBuffer

OBS = spaces.Box(-np.inf, np.inf, (2, 1), np.float32)
ACT = spaces.MultiDiscrete([3, 3])


def _episode_buffer(n_steps: int, truncate_at: int | None = None) -> MultiAgentReplayBuffer:
    """
    Six transitions t = 0..5 of one env: an episode that terminates at t = 3 (or is truncated there), then a new one
    that goes on. Agent 1 leaves in transition 1. Rewards: team t + 1, local (10 (t + 1), 100 (t + 1)), global
    1000 (t + 1); observations t, next observations t + 1.
    """
    buffer = MultiAgentReplayBuffer(100, OBS, ACT, n_envs=1, agents_leave=True, n_steps=n_steps, gamma=0.5)
    for t in range(6):
        alive_before = [True, t <= 1]
        alive_after = [True, t == 0] if t <= 3 else [True, True]
        if t >= 4:
            alive_before = [True, True]
        end = t == 3
        info = {
            "local_rewards": np.array([10.0 * (t + 1), 100.0 * (t + 1)]),
            "global_reward": 1000.0 * (t + 1),
            "alive": np.array(alive_after),
            "TimeLimit.truncated": end and truncate_at == 3,
        }
        buffer.set_obs_alive(np.array([alive_before]))
        action = np.zeros((1, 2, 3), np.float32)
        action[0, :, t % 3] = 1.0
        buffer.add(np.full((1, 2, 1), t, np.float32), np.full((1, 2, 1), t + 1, np.float32), action,
                   np.array([t + 1.0]), np.array([end]), [info])  # fmt: skip
    return buffer


def test_n_step_sums_of_every_reward_field_by_hand():
    samples = _episode_buffer(3)._n_step_samples(np.array([0, 1, 2, 4]), np.zeros(4, dtype=np.int64))
    # row 0: transitions 0, 1, 2; row 1: 1, 2, 3 (the episode ends at 3); row 2: 2, 3; row 4: 4, 5 (5 is the newest)
    th.testing.assert_close(samples.rewards[:, 0], th.tensor([1 + 1 + 0.75, 2 + 1.5 + 1, 3 + 2, 5 + 3.0]))
    th.testing.assert_close(samples.global_rewards[:, 0], 1000 * th.tensor([2.75, 4.5, 5.0, 8.0]))
    th.testing.assert_close(samples.discounts[:, 0], th.tensor([0.125, 0.125, 0.25, 0.25]))
    th.testing.assert_close(samples.next_observations[:, 0, 0], th.tensor([3.0, 4.0, 4.0, 6.0]))
    th.testing.assert_close(samples.dones[:, 0], th.tensor([0.0, 1.0, 1.0, 0.0]))  # row 4 ends at the newest: bootstraps
    # agent 0's local return is cut with the episode; agent 1's after the transition it leaves in (1)
    th.testing.assert_close(samples.local_rewards[:, 0], th.tensor([27.5, 45.0, 50.0, 80.0]))
    th.testing.assert_close(samples.local_rewards[:, 1], th.tensor([100 + 100.0, 200.0, 300.0, 500 + 300.0]))
    th.testing.assert_close(samples.next_alive, th.tensor([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 1.0]]))
    th.testing.assert_close(samples.alive, th.tensor([[1.0, 1.0], [1.0, 1.0], [1.0, 0.0], [1.0, 1.0]]))
    th.testing.assert_close(samples.observations[:, 0, 0], th.tensor([0.0, 1.0, 2.0, 4.0]))


def test_a_truncation_ends_the_sum_and_bootstraps():
    samples = _episode_buffer(3, truncate_at=3)._n_step_samples(np.array([1, 2]), np.zeros(2, dtype=np.int64))
    th.testing.assert_close(samples.rewards[:, 0], th.tensor([4.5, 5.0]))
    th.testing.assert_close(samples.dones[:, 0], th.tensor([0.0, 0.0]))
    # the newest row is marked as an end while sampling only: the stored flags stay as they were
    buffer = _episode_buffer(3)
    buffer._n_step_samples(np.array([4]), np.zeros(1, dtype=np.int64))
    assert buffer.timeouts[:6, 0].tolist() == [0.0] * 6


def test_n_steps_1_samples_as_before():
    one = _episode_buffer(1)
    np.random.seed(0)
    a = one.sample(8)
    np.random.seed(0)
    b = one._get_samples(np.random.randint(0, one.pos, size=8))
    assert a.discounts is None
    for x, y in zip(a, b, strict=True):
        assert (x is None and y is None) or th.equal(x, y)


@pytest.mark.parametrize("cls", [MADDPG, DEMADDPG])
def test_n_steps_changes_the_targets_to_the_n_step_ones(cls):
    env = make_cluster_vec_env(2, n_uavs=3, seed=0)
    model = cls("MlpPolicy", env, n_steps=3, learning_starts=32, batch_size=16, seed=0)
    assert model.replay_buffer.n_steps == 3 and model.replay_buffer.gamma == model.gamma
    model.learn(64)
    np.random.seed(1)
    data = model.replay_buffer.sample(16)
    assert data.discounts is not None and bool((data.discounts < model.gamma).any())
    with th.no_grad():
        next_actions = model.actor_target(data.next_observations)
        if cls is MADDPG:
            next_q = model.critic_target(data.next_observations[None], next_actions[None]).T
            expected = data.rewards + (1 - data.dones) * data.discounts * next_q
            q = model.critic(data.observations[None], data.actions[None]).T
            reference = (q - expected).pow(2).mean(dim=0).sum()
            th.testing.assert_close(model._critic_loss(data), reference)
        else:
            next_q = model.global_critic_target(data.next_observations[None], next_actions[None]).T
            expected = data.global_rewards + (1 - data.dones) * data.discounts * next_q
            q = model.global_critic(data.observations[None], data.actions[None]).T
            th.testing.assert_close(model._critic_losses(data)[0], (q - expected).pow(2).mean())


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "3"])
def test_n_steps_must_be_an_int_of_at_least_1(bad):
    with pytest.raises(ValueError, match=r"n_steps must be an int >= 1"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=3), n_steps=bad)
    with pytest.raises(ValueError, match=r"n_steps must be an int >= 1"):
        MultiAgentReplayBuffer(10, OBS, ACT, n_steps=bad)


def test_the_buffer_keywords_must_agree_with_the_algorithm():
    with pytest.raises(ValueError, match=r"replay_buffer_kwargs\['n_steps'\] = 2 differs from the algorithm's n_steps=3"):
        MADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=3), n_steps=3, replay_buffer_kwargs={"n_steps": 2})

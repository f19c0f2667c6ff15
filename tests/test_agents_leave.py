"""Agents that leave mid-episode: alive masks through the replay buffer, per-agent ends, and every loss masked."""

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from joint_envs import LeavingParallelEnv, fresh_process_json, make_gather_vec_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, PettingZooJointEnv, make_cluster_vec_env
from sb3_demaddpg.common.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples, alive_from_infos
from sb3_demaddpg.common.distributions import onehot_from_logits
from sb3_demaddpg.experiments import make_shared_ppo_env, shared_policy_vec_env

th.set_num_threads(1)

#: 4 UAVs holding their network, 2 of them lost in steps 2 to 12 of 30: deaths in every episode, which lasts 30 steps
LOSSES = {"n_uavs": 4, "cube_size": 60.0, "max_steps": 30, "task": "hold", "losses": 2, "loss_window": (2, 12)}
SMALL = {"learning_starts": 64, "batch_size": 32, "buffer_size": 4_000, "seed": 0}


def kaz_parallel_env() -> Any:
    """PettingZoo's knights_archers_zombies (agents die when a zombie touches them), observations flattened."""
    import pettingzoo
    import supersuit as ss

    settings = {"max_cycles": 200, "max_zombies": 4, "max_arrows": 4, "spawn_delay": 10}
    return ss.flatten_v0(pettingzoo.make("parallel", "butterfly/knights_archers_zombies-v11", **settings))


# ---------------------------------------------------------------------------------------------- declaration and buffer


def test_agents_leave_follows_the_env_declaration():
    assert make_cluster_vec_env(1, **LOSSES).agents_can_leave
    assert DEMADDPG("MlpPolicy", make_cluster_vec_env(1, **LOSSES)).agents_leave is True
    v0 = MADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=4))
    assert v0.agents_leave is False and not v0.replay_buffer.agents_leave and not v0.policy.alive_input
    joint = make_vec_env(lambda: PettingZooJointEnv(LeavingParallelEnv(), agents_can_leave=True), n_envs=1)
    model = MADDPG("MlpPolicy", joint)
    assert model.agents_leave and model.replay_buffer.agents_leave and model.policy.alive_input
    # The centralised critics' input holds each agent's alive bit; the local critics' does not
    assert model.critic.q_net.input_dim == 3 * (2 + 1 + 3)
    de = DEMADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=4), agents_leave=True)
    obs_dim = de.observation_space.shape[1]
    assert de.global_critic.q_net.input_dim == 4 * (obs_dim + 1 + 6) and de.local_critic.q_net.input_dim == obs_dim + 6
    with pytest.raises(ValueError, match="agents_leave must be None"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=4), agents_leave=1)
    with pytest.raises(ValueError, match="agents_can_leave must be None or a bool"):
        PettingZooJointEnv(LeavingParallelEnv(), agents_can_leave="yes")


def test_an_agent_that_leaves_where_nobody_said_it_could_is_refused():
    # An env that declares nothing is watched: a model without masks refuses the first agent that leaves
    model = DEMADDPG("MlpPolicy", make_gather_vec_env(leave_at=3), learning_starts=10)
    with pytest.raises(ValueError, match=r"agent 0 of env 0 left the episode.*agents_leave=False"):
        model.learn(20)
    # PettingZooJointEnv keeps its declaration: agents that leave need agents_can_leave=True
    joint = PettingZooJointEnv(LeavingParallelEnv())
    joint.reset(seed=0)
    joint.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(RuntimeError, match=r"agent 'b' left the episode before the others.*agents_can_leave=True"):
        joint.step(np.zeros(3, dtype=np.int64))
    # agents_leave=False given on an env whose agents leave trains without masks (an ablation): rows as they come
    unmasked = DEMADDPG("MlpPolicy", make_cluster_vec_env(2, seed=0, **LOSSES), agents_leave=False, **SMALL).learn(200)
    assert not unmasked.replay_buffer.agents_leave and not unmasked.policy.alive_input


def test_buffer_stores_and_samples_the_masks_and_refuses_bad_ones():
    obs_space = make_cluster_vec_env(1, n_uavs=3).observation_space
    act_space = make_cluster_vec_env(1, n_uavs=3).action_space
    buffer = MultiAgentReplayBuffer(10, obs_space, act_space, n_envs=2, agents_leave=True)
    obs = np.zeros((2, *obs_space.shape), dtype=np.float32)
    action = np.zeros((2, 3, 6), dtype=np.float32)
    infos = [
        {"local_rewards": np.zeros(3), "global_reward": 0.0, "alive": np.array([True, False, True])},
        {"local_rewards": np.zeros(3), "global_reward": 0.0, "alive": np.array([False, False, True])},
    ]
    with pytest.raises(RuntimeError, match="call set_obs_alive"):
        buffer.add(obs, obs, action, np.zeros(2), np.zeros(2), infos)
    with pytest.raises(ValueError, match=r"set_obs_alive: alive of shape \(3,\)"):
        buffer.set_obs_alive(np.ones(3, dtype=bool))
    buffer.set_obs_alive(np.array([[True, True, True], [True, False, True]]))
    buffer.add(obs, obs, action, np.zeros(2), np.zeros(2), infos)
    np.testing.assert_array_equal(buffer.alive[0], [[1, 1, 1], [1, 0, 1]])
    np.testing.assert_array_equal(buffer.next_alive[0], [[1, 0, 1], [0, 0, 1]])
    sample = buffer.sample(16)
    assert sample.alive is not None and sample.next_alive is not None and sample.alive.shape == (16, 3)
    assert ((sample.alive == 1) | (sample.next_alive == 0)).all()  # nobody joins
    with pytest.raises(ValueError, match=r"info\['alive'\]"):
        alive_from_infos([{"local_rewards": 0}], 3)
    with pytest.raises(ValueError, match=r"has shape \(2,\), expected \(3,\)"):
        alive_from_infos([{"alive": np.ones(2, dtype=bool)}], 3)
    # Without masks the samples carry none
    plain = MultiAgentReplayBuffer(10, obs_space, act_space, n_envs=2)
    plain.add(obs, obs, action, np.zeros(2), np.zeros(2), infos)
    assert plain.sample(4).alive is None


def test_masks_follow_each_episode_and_departed_actions_are_stored_as_zeros():
    env = make_cluster_vec_env(2, seed=0, **LOSSES)
    model = DEMADDPG("MlpPolicy", env, **SMALL).learn(600)
    rb = model.replay_buffer
    size = rb.size()
    alive, next_alive, dones = rb.alive[:size], rb.next_alive[:size], rb.dones[:size]
    died = (alive == 1) & (next_alive == 0)
    assert died.sum() == 2 * 2 * (600 // 2 // 30)  # 2 UAVs lost in each of the 10 episodes of each cluster
    assert ((alive == 1) | (next_alive == 0)).all()  # nobody comes back within an episode
    # The mask at s of step t + 1 is the mask at s' of step t, or everyone after a reset
    expected = np.where(dones[:-1, :, None] > 0, 1.0, next_alive[:-1])
    np.testing.assert_array_equal(alive[1:], expected)
    # A departed UAV's action is not explored and is stored as zeros; the others' rows are one-hot
    actions = rb.actions[:size]
    assert (actions[alive == 0] == 0).all() and (actions[alive == 1].sum(axis=-1) == 1).all()
    assert (rb.observations[:size][alive == 0] == 0).all()


@pytest.mark.parametrize("action_mode", ["discrete", "cartesian"])
def test_a_departed_agent_is_not_explored(action_mode):
    env = make_cluster_vec_env(3, seed=0, action_mode=action_mode, **LOSSES)
    model = MADDPG("MlpPolicy", env, exploration_noise=1.0, learning_starts=0, seed=0)
    model._last_obs = env.reset()
    model._last_alive = np.array([[True, False, True, True], [True, True, True, True], [False, True, True, False]])
    model.num_timesteps = 10
    action, buffer_action = model._sample_action(0, None, 3)
    departed = ~model._last_alive
    assert (buffer_action[departed] == 0).all() and (np.abs(buffer_action[~departed]).sum(axis=-1) > 0).all()
    if action_mode == "discrete":
        assert (action[departed] == 0).all()
    else:  # the centre of each departed agent's box
        centre = (env.action_space.low + env.action_space.high) / 2
        np.testing.assert_allclose(action[departed], np.broadcast_to(centre, action.shape)[departed], atol=1e-6)


# ---------------------------------------------------------------------------------------------- the masked maths


def _batch(model: Any, batch: int = 24, seed: int = 0) -> MultiAgentReplayBufferSamples:
    """A minibatch as the buffer stores it: agents 1 and 3 leave in some samples, their rows zeros after that."""
    gen = th.Generator().manual_seed(seed)
    n, obs_dim = model.n_agents, model.observation_space.shape[1]
    act_dim = model.n_actions if model.discrete else model.action_space.shape[1]

    def actions() -> th.Tensor:
        if model.discrete:
            return th.eye(act_dim)[th.randint(0, act_dim, (batch, n), generator=gen)]
        return th.rand(batch, n, act_dim, generator=gen) * 2 - 1

    alive = th.ones(batch, n)
    alive[: batch // 2, 1] = 0.0  # agent 1 has left in the first half of the samples
    alive[::3, 3] = 0.0
    next_alive = alive.clone()
    next_alive[batch // 2 : batch // 2 + 4, 1] = 0.0  # and leaves in four more
    next_alive[1::3, 3] = 0.0
    obs, next_obs = th.randn(batch, n, obs_dim, generator=gen), th.randn(batch, n, obs_dim, generator=gen)
    acts = actions()
    return MultiAgentReplayBufferSamples(
        observations=obs * alive[..., None],
        actions=acts * alive[..., None],
        next_observations=next_obs * next_alive[..., None],
        dones=(th.rand(batch, 1, generator=gen) < 0.2).float(),
        rewards=th.randn(batch, 1, generator=gen),
        local_rewards=th.randn(batch, n, generator=gen) * alive,
        global_rewards=th.randn(batch, 1, generator=gen),
        alive=alive,
        next_alive=next_alive,
    )


def _perturb_departed(data: MultiAgentReplayBufferSamples, seed: int = 1) -> MultiAgentReplayBufferSamples:
    """The same minibatch with garbage wherever an agent is not in the episode (rows at s and at s')."""
    gen = th.Generator().manual_seed(seed)
    gone, next_gone = (data.alive == 0)[..., None], (data.next_alive == 0)[..., None]
    noise = lambda x: x + 7.0 * th.randn(x.shape, generator=gen)  # noqa: E731
    return data._replace(
        observations=th.where(gone, noise(data.observations), data.observations),
        actions=th.where(gone, noise(data.actions), data.actions),
        next_observations=th.where(next_gone, noise(data.next_observations), data.next_observations),
        local_rewards=th.where(gone[..., 0], noise(data.local_rewards), data.local_rewards),
    )


def _losses(model: Any, data: MultiAgentReplayBufferSamples) -> list[tuple[th.Tensor, th.nn.Module]]:
    if isinstance(model, MATD3):  # both twins on their clipped double-Q target
        target = model._critic_target(data)
        critic = [(model._td_loss(net, data, target), net) for net in (model.critic, model.critic2)]
    elif isinstance(model, MADDPG):
        critic = [(model._critic_loss(data), model.critic)]
    else:
        global_loss, global2_loss, local_loss = model._critic_losses(data)
        critic = [(global_loss, model.global_critic), (local_loss, model.local_critic)]
        if global2_loss is not None:
            critic.append((global2_loss, model.global_critic2))
    return [*critic, (model._actor_loss(data.observations, data.actions, data.alive), model.actor)]


def _gradients(model: Any, data: MultiAgentReplayBufferSamples) -> list[th.Tensor]:
    th.manual_seed(3)  # the same Gumbel and target-smoothing noise for both minibatches
    grads = []
    for loss, module in _losses(model, data):
        grads.extend(th.autograd.grad(loss, list(module.parameters())))
    return grads


SETTINGS = [
    (MADDPG, "discrete", {}),
    (MADDPG, "discrete", {"discrete_gradient": "gumbel", "reward": "individual"}),
    (MADDPG, "discrete", {"share_parameters": True, "reward": "individual"}),
    (MADDPG, "cartesian", {}),
    (DEMADDPG, "discrete", {}),
    (DEMADDPG, "discrete", {"discrete_gradient": "gumbel", "joint_actions": "policy", "share_parameters": True}),
    (DEMADDPG, "discrete", {"joint_actions": "policy", "local_critic": "ddpg"}),
    (DEMADDPG, "cartesian", {}),
    (DEMADDPG, "cartesian", {"joint_actions": "policy", "share_parameters": True}),
    # The order-free critics drop a departed agent from their pool
    (MADDPG, "discrete", {"share_parameters": True, "reward": "individual", "policy_kwargs": {"critic_encoder": "set"}}),
    (DEMADDPG, "cartesian", {"policy_kwargs": {"critic_encoder": "set"}}),
    (DEMADDPG, "discrete", {"discrete_gradient": "gumbel", "policy_kwargs": {"critic_encoder": "set"}}),
    # Twin critics, their targets smoothed
    (MATD3, "discrete", {}),
    (MATD3, "cartesian", {"share_parameters": True, "reward": "individual"}),
    (MATD3, "discrete", {"share_parameters": True, "reward": "individual", "policy_kwargs": {"critic_encoder": "set"}}),
    (DEMADDPG, "cartesian", {"global_critics": "twin"}),
]


@pytest.mark.parametrize(("algo", "action_mode", "kwargs"), SETTINGS)
def test_departed_rows_change_no_gradient(algo, action_mode, kwargs):
    env = make_cluster_vec_env(1, action_mode=action_mode, **LOSSES)
    model = algo("MlpPolicy", env, seed=0, **kwargs)
    data = _batch(model)
    grads = _gradients(model, data)
    perturbed = _gradients(model, _perturb_departed(data))
    assert all(th.isfinite(g).all() for g in grads) and any(g.abs().sum() > 0 for g in grads)
    for got, want in zip(perturbed, grads):
        th.testing.assert_close(got, want, rtol=0, atol=0)
    # Not vacuous: a live agent's rows do change them
    live = data._replace(observations=data.observations + 0.5 * data.alive[..., None])
    assert any(not th.equal(a, b) for a, b in zip(_gradients(model, live), grads))


def _critic_input(obs: th.Tensor, actions: th.Tensor, alive: th.Tensor, b: int) -> th.Tensor:
    """Sample b's centralised critic input, written out: per agent [o_j * alive_j, alive_j], then a_j * alive_j."""
    n = obs.shape[1]
    blocks = [th.cat([obs[b, j] * alive[b, j], alive[b, j : j + 1]]) for j in range(n)]
    return th.cat(blocks + [actions[b, j] * alive[b, j] for j in range(n)])


@pytest.mark.parametrize("action_mode", ["discrete", "cartesian"])
def test_maddpg_critic_loss_equals_a_per_sample_reference(action_mode):
    env = make_cluster_vec_env(1, action_mode=action_mode, **LOSSES)
    model = MADDPG("MlpPolicy", env, reward="individual", seed=0)
    data = _batch(model)
    n, batch = model.n_agents, data.observations.shape[0]
    with th.no_grad():
        target_actions = th.stack([model.actor_target.mu.forward_net(data.next_observations[:, j], j) for j in range(n)], 1)
        target_actions = onehot_from_logits(target_actions) if model.discrete else th.tanh(target_actions)
        total = th.zeros(())
        for i in range(n):
            errors = []
            for b in range(batch):
                if data.alive[b, i] == 0:
                    continue  # agent i has left: no term of its critic
                x = _critic_input(data.observations, data.actions, data.alive, b)
                next_x = _critic_input(data.next_observations, target_actions, data.next_alive, b)
                q = model.critic.q_net.forward_net(x[None], i)[0, 0]
                next_q = model.critic_target.q_net.forward_net(next_x[None], i)[0, 0]
                bootstrap = (1 - data.dones[b, 0]) * data.next_alive[b, i]  # done_i where agent i leaves
                y = data.local_rewards[b, i] + data.global_rewards[b, 0] + bootstrap * model.gamma * next_q
                errors.append((q - y) ** 2)
            total = total + th.stack(errors).mean()
        th.testing.assert_close(model._critic_loss(data), total, rtol=1e-5, atol=1e-6)


def test_demaddpg_local_and_global_losses_equal_a_per_sample_reference():
    env = make_cluster_vec_env(1, **LOSSES)
    model = DEMADDPG("MlpPolicy", env, local_critic="ddpg", seed=0)
    data = _batch(model)
    n, batch = model.n_agents, data.observations.shape[0]
    with th.no_grad():
        raw = th.stack([model.actor_target.mu.forward_net(data.next_observations[:, j], j) for j in range(n)], 1)
        target_actions = onehot_from_logits(raw)
        local_total, global_errors = th.zeros(()), []
        for i in range(n):
            errors = []
            for b in range(batch):
                if data.alive[b, i] == 0:
                    continue
                q = model.local_critic.q_net.forward_net(th.cat([data.observations[b, i], data.actions[b, i]])[None], i)
                next_in = th.cat([data.next_observations[b, i], target_actions[b, i]])[None]
                next_q = model.local_critic_target.q_net.forward_net(next_in, i)
                bootstrap = (1 - data.dones[b, 0]) * data.next_alive[b, i]
                errors.append((q[0, 0] - data.local_rewards[b, i] - bootstrap * model.gamma * next_q[0, 0]) ** 2)
            local_total = local_total + th.stack(errors).mean()
        for b in range(batch):  # the global critic learns from every sample
            x = _critic_input(data.observations, data.actions, data.alive, b)
            next_x = _critic_input(data.next_observations, target_actions, data.next_alive, b)
            q = model.global_critic.q_net.forward_net(x[None], 0)[0, 0]
            next_q = model.global_critic_target.q_net.forward_net(next_x[None], 0)[0, 0]
            y = data.global_rewards[b, 0] + (1 - data.dones[b, 0]) * model.gamma * next_q
            global_errors.append((q - y) ** 2)
        global_loss, _, local_loss = model._critic_losses(data)
        th.testing.assert_close(local_loss, local_total, rtol=1e-5, atol=1e-6)
        th.testing.assert_close(global_loss, th.stack(global_errors).mean(), rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------------------------------- persistence


_LOAD_SCRIPT = r"""
import hashlib, json, sys
import numpy as np
from sb3_demaddpg import DEMADDPG
model = DEMADDPG.load(sys.argv[1])
model.load_replay_buffer(sys.argv[2])
rb = model.replay_buffer
size = rb.size()
digest = lambda a: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()
print(json.dumps({
    "agents_leave": model.agents_leave,
    "alive_input": model.policy.alive_input,
    "buffer_agents_leave": rb.agents_leave,
    "alive": digest(rb.alive[:size]),
    "next_alive": digest(rb.next_alive[:size]),
    "last_alive": model._last_alive.tolist(),
    "size": size,
}))
"""


def test_save_and_load_in_a_fresh_process_keep_the_masks(tmp_path: Path):
    env = make_cluster_vec_env(2, seed=1, **LOSSES)
    model = DEMADDPG("MlpPolicy", env, **SMALL).learn(250)
    model.save(tmp_path / "model.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    rb = model.replay_buffer
    size = rb.size()
    assert (rb.alive[:size] == 0).any()
    import hashlib

    digest = lambda a: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()  # noqa: E731
    loaded = fresh_process_json(_LOAD_SCRIPT, str(tmp_path / "model.zip"), str(tmp_path / "buffer.pkl"))
    assert loaded == {
        "agents_leave": True,
        "alive_input": True,
        "buffer_agents_leave": True,
        "alive": digest(rb.alive[:size]),
        "next_alive": digest(rb.next_alive[:size]),
        "last_alive": model._last_alive.tolist(),
        "size": size,
    }
    # The loaded model goes on learning where it stopped (its last observation's mask kept)
    again = DEMADDPG.load(tmp_path / "model.zip", env=env)
    again.load_replay_buffer(tmp_path / "buffer.pkl")
    again.learn(60, reset_num_timesteps=False)
    assert again.replay_buffer.size() == size + 30


# ---------------------------------------------------------------------------------------------- envs of the ecosystem


@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG, MATD3])
def test_algorithms_train_on_knights_archers_zombies(algo):
    env = make_vec_env(lambda: PettingZooJointEnv(kaz_parallel_env(), agents_can_leave=True), n_envs=2, seed=0)
    model = algo("MlpPolicy", env, learning_starts=100, batch_size=64, seed=0)
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(500)
    rb = model.replay_buffer
    size = rb.size()
    died = (rb.alive[:size] == 1) & (rb.next_alive[:size] == 0)
    ended_early = died & (rb.dones[:size, :, None] == 0)  # an agent that died while the others went on
    assert ended_early.any()
    assert all(th.isfinite(p).all() for p in model.actor.parameters())
    assert any(not th.equal(a, b) for a, b in zip(before, model.actor.parameters()))
    assert np.isfinite(model.logger.name_to_value["train/actor_loss"])


def test_shared_ppo_trains_through_black_death():
    # Without black_death SuperSuit refuses envs whose agents die; with it a departed agent's entry goes on, zeroed
    plain = shared_policy_vec_env(LeavingParallelEnv(), 1, seed=0)
    plain.reset()
    with pytest.raises(AssertionError, match="black_death"):
        for _ in range(2):  # agent b leaves in step 2
            plain.step(np.zeros(3, dtype=np.int64))
    env = shared_policy_vec_env(kaz_parallel_env(), 2, seed=0, black_death=True)
    assert env.num_envs == 8
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=128, n_epochs=1, seed=0).learn(1_024)
    assert model.num_timesteps >= 1_024
    # The UAV hold task's shared PPO env applies it where UAVs are lost
    uav = make_shared_ppo_env(2, seed=0, **LOSSES)
    uav.reset()
    for _ in range(LOSSES["max_steps"] - 1):
        obs, rewards, dones, _ = uav.step(np.zeros(uav.num_envs, dtype=np.int64))
        assert not dones.any()
    lost = (obs == 0).all(axis=1)
    assert lost.sum() == 2 * 2 and (rewards[lost] == 0).all()

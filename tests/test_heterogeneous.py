"""Agents of different sizes in one joint view: padding with masks, against the raw env and a hand-written reference."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from joint_envs import MIXED_BOX_DIMS as BOX_DIMS
from joint_envs import MIXED_MOVES as MOVES
from joint_envs import MIXED_OBS_DIMS as OBS_DIMS
from joint_envs import Mixed
from stable_baselines3.common.env_util import make_vec_env

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, PettingZooJointEnv
from sb3_demaddpg.common.buffers import MultiAgentReplayBufferSamples

th.set_num_threads(1)


def test_spaces_are_padded_and_declared():
    env = PettingZooJointEnv(Mixed())
    assert env.observation_space.shape == (3, 4)
    assert env.observation_dims == OBS_DIMS and env.action_dims == MOVES
    assert env.action_space == spaces.MultiDiscrete(list(MOVES))
    np.testing.assert_array_equal(env.observation_space.high[0], [1, 1, 0, 0])  # padded entries are [0, 0]
    box = PettingZooJointEnv(Mixed(continuous=True))
    assert box.action_space.shape == (3, 3) and box.action_dims == BOX_DIMS
    np.testing.assert_array_equal(box.action_space.low[1], [-1, 0, 0])


@pytest.mark.parametrize("scenario, continuous", [("simple_world_comm_v3", False), ("simple_speaker_listener_v4", True)])
def test_joint_view_equals_the_raw_env_step_for_step(scenario, continuous):
    import importlib

    module = importlib.import_module(f"mpe2.{scenario}")
    raw = module.parallel_env(max_cycles=15, continuous_actions=continuous)
    joint = PettingZooJointEnv(module.parallel_env(max_cycles=15, continuous_actions=continuous))
    raw_obs, _ = raw.reset(seed=3)
    obs, _ = joint.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(15):
        for i, agent in enumerate(joint.possible_agents):
            np.testing.assert_array_equal(obs[i, : joint.observation_dims[i]], raw_obs[agent])
            assert np.all(obs[i, joint.observation_dims[i] :] == 0.0)
        if continuous:
            action = rng.uniform(0.0, 1.0, joint.action_space.shape).astype(np.float32) * (joint.action_space.high > 0)
            raw_actions = {agent: action[i, : joint.action_dims[i]] for i, agent in enumerate(joint.possible_agents)}
        else:
            action = rng.integers(0, joint.action_space.nvec)
            raw_actions = {agent: int(action[i]) for i, agent in enumerate(joint.possible_agents)}
        raw_obs, rewards, _, truncations, _ = raw.step(raw_actions)
        obs, _, _, truncated, info = joint.step(action)
        agent_rewards = [rewards[agent] for agent in joint.possible_agents]
        np.testing.assert_allclose(info["local_rewards"] + info["team_rewards"][joint.agent_teams], agent_rewards)
        assert truncated == all(truncations.values())
    assert truncated


def _model(algo, continuous: bool, **kwargs):
    env = make_vec_env(lambda: PettingZooJointEnv(Mixed(continuous)), n_envs=1, seed=0)
    return algo("MlpPolicy", env, **{"learning_starts": 0, "batch_size": 8, "seed": 0, **kwargs})


def _batch(model, batch: int = 16, seed: int = 0) -> MultiAgentReplayBufferSamples:
    """A minibatch as the buffer stores it (padding zero, one-hot of each agent's own moves), junk-free."""
    g = th.Generator().manual_seed(seed)
    n, width = model.n_agents, model.observation_space.shape[1]
    obs_mask = th.arange(width) < th.tensor(OBS_DIMS)[:, None]

    def observations():
        return (th.rand(batch, n, width, generator=g) * 2 - 1) * obs_mask

    if model.discrete:
        moves = th.stack([th.randint(0, k, (batch,), generator=g) for k in MOVES], dim=1)
        actions = th.nn.functional.one_hot(moves, max(MOVES)).float()
    else:
        actions = (th.rand(batch, n, max(BOX_DIMS), generator=g) * 2 - 1) * (th.arange(3) < th.tensor(BOX_DIMS)[:, None])
    return MultiAgentReplayBufferSamples(
        observations=observations(),
        actions=actions,
        next_observations=observations(),
        dones=(th.rand(batch, 1, generator=g) < 0.3).float(),
        rewards=th.randn(batch, 1, generator=g),
        local_rewards=th.randn(batch, n, generator=g),
        global_rewards=th.randn(batch, 1, generator=g),
    )


def _linears(module) -> list[tuple[th.Tensor, th.Tensor]]:
    return [(m.weight, m.bias) for m in module.net if hasattr(m, "weight")]


def _reference_mlp(x: th.Tensor, layers, net: int, rows: th.Tensor, cols: th.Tensor | None = None) -> th.Tensor:
    """Net ``net`` written out on its real inputs only: the first layer's rows ``rows``, the last layer's columns ``cols``."""
    for k, (w, b) in enumerate(layers):
        w, b = w[net], b[net, 0]
        if k == 0:
            w = w[rows]
        if k == len(layers) - 1 and cols is not None:
            w, b = w[:, cols], b[cols]
        x = x @ w + b
        if k < len(layers) - 1:
            x = th.relu(x)
    return x


def _reference_actor(model, obs: th.Tensor, i: int) -> th.Tensor:
    """Agent i's actor on its own observation entries, with its own outputs only."""
    out_dim = MOVES[i] if model.discrete else BOX_DIMS[i]
    layers = _linears(model.actor.mu)
    return _reference_mlp(obs[:, i, : OBS_DIMS[i]], layers, i, th.arange(OBS_DIMS[i]), th.arange(out_dim))


def _joint_rows(width: int, act_width: int, act_dims) -> th.Tensor:
    """Indices of the real entries of a centralised critic's padded joint input [o_1..o_n, a_1..a_n]."""
    n = len(OBS_DIMS)
    obs_rows = [i * width + d for i in range(n) for d in range(OBS_DIMS[i])]
    act_rows = [n * width + i * act_width + d for i in range(n) for d in range(act_dims[i])]
    return th.tensor(obs_rows + act_rows)


def _reference_q(critic, obs: th.Tensor, actions: th.Tensor, net: int, act_dims) -> th.Tensor:
    """Critic ``net`` written out on the agents' unpadded observations and actions, concatenated."""
    x = th.cat([obs[:, i, : OBS_DIMS[i]] for i in range(3)] + [actions[:, i, : act_dims[i]] for i in range(3)], dim=1)
    rows = _joint_rows(obs.shape[2], actions.shape[2], act_dims)
    return _reference_mlp(x, _linears(critic.q_net), net, rows).squeeze(-1)


def _padded_grads_are_zero(model) -> None:
    """The weights on padded inputs and outputs got no gradient (and are still zero from their initialisation)."""
    first, last = model.actor.mu.first_layer, _linears(model.actor.mu)[-1]
    out_dims = MOVES if model.discrete else BOX_DIMS
    for i in range(3):
        assert th.all(first.weight.grad[i, OBS_DIMS[i] :] == 0) and th.all(first.weight[i, OBS_DIMS[i] :] == 0)
        assert th.all(last[0].grad[i, :, out_dims[i] :] == 0) and th.all(last[1].grad[i, :, out_dims[i] :] == 0)


def _assert_actor_gradients(model, obs: th.Tensor, actions: th.Tensor, reference: th.Tensor) -> None:
    """The actors' loss has the reference's gradients, and none on the padded weights."""
    model.actor.zero_grad()
    reference.backward()
    expected = [p.grad.clone() for p in model.actor.parameters()]
    model.actor.zero_grad()
    model._actor_loss(obs, actions).backward()
    for p, e in zip(model.actor.parameters(), expected):
        th.testing.assert_close(p.grad, e, rtol=1e-5, atol=1e-6)
    _padded_grads_are_zero(model)


@pytest.mark.parametrize("continuous", [False, True])
def test_padded_actors_equal_unpadded_ones_whatever_the_padding_holds(continuous):
    model = _model(MADDPG, continuous)
    obs = _batch(model).observations
    junk = obs + (obs == 0) * 7.0  # the padding filled with junk
    raw = model.actor.raw(junk)
    for i in range(3):
        out_dim = MOVES[i] if not continuous else BOX_DIMS[i]
        th.testing.assert_close(raw[:, i, :out_dim], _reference_actor(model, obs, i))
        padded = raw[:, i, out_dim:]
        assert th.all(padded == (-1e9 if not continuous else 0.0))
    actions, _ = model.predict(junk.numpy())
    for i in range(3):
        if continuous:
            assert np.all(actions[:, i, BOX_DIMS[i] :] == 0.0)
        else:
            assert np.all(actions[:, i] < MOVES[i])
            np.testing.assert_array_equal(actions[:, i], _reference_actor(model, obs, i).argmax(dim=1).numpy())


def test_maddpg_losses_and_gradients_equal_the_unpadded_reference_continuous():
    model = _model(MADDPG, continuous=True, max_grad_norm=None)
    data = _batch(model)
    obs, actions = data.observations, data.actions
    # The actor's loss, eq. (13) with tanh actions: -Q_i(s, a_1..pi_i(o_i)..a_n) + logit_reg * mean(raw_i^2)
    reference = th.zeros(())
    for i in range(3):
        raw = _reference_actor(model, obs, i)
        replaced = actions.clone()
        replaced[:, i, : BOX_DIMS[i]] = th.tanh(raw)
        q = _reference_q(model.critic, obs, replaced, i, BOX_DIMS)
        reference = reference - q.mean() + model.logit_reg * raw.pow(2).mean()
    _assert_actor_gradients(model, obs, actions, reference)

    # The critics' loss, eq. (14): y_i = r + gamma (1 - d) Q'_i(s', pi'(o')), every critic on the team reward
    loss = model._critic_loss(data)
    with th.no_grad():
        next_actions = th.zeros_like(actions)
        for i in range(3):
            layers = _linears(model.actor_target.mu)
            rows, cols = th.arange(OBS_DIMS[i]), th.arange(BOX_DIMS[i])
            next_actions[:, i, : BOX_DIMS[i]] = th.tanh(
                _reference_mlp(data.next_observations[:, i, : OBS_DIMS[i]], layers, i, rows, cols)
            )
    reference_loss = 0.0
    for i in range(3):
        with th.no_grad():
            next_q = _reference_q(model.critic_target, data.next_observations, next_actions, i, BOX_DIMS)
            y = data.rewards[:, 0] + (1 - data.dones[:, 0]) * model.gamma * next_q
        reference_loss = reference_loss + (_reference_q(model.critic, obs, actions, i, BOX_DIMS) - y).pow(2).mean()
    th.testing.assert_close(loss, reference_loss)
    model.critic.zero_grad()
    loss.backward()
    got = [p.grad.clone() for p in model.critic.parameters()]
    model.critic.zero_grad()
    reference_loss.backward()
    for g, p in zip(got, model.critic.parameters()):
        th.testing.assert_close(g, p.grad, rtol=1e-5, atol=1e-6)


def test_discrete_expected_gradient_weighs_each_agent_own_moves_only():
    model = _model(DEMADDPG, continuous=False, max_grad_norm=None)
    data = _batch(model)
    obs, actions = data.observations, data.actions
    # Reference: agent i's softmax over its own MOVES[i] logits, each move valued by the global critic (agent i's move
    # replaced, the others replayed) plus its first local critic
    reference = th.zeros(())
    local_layers = _linears(model.local_critic.q_net)
    for i in range(3):
        raw = _reference_actor(model, obs, i)
        values = []
        for c in range(MOVES[i]):
            replaced = actions.clone()
            replaced[:, i] = th.nn.functional.one_hot(th.tensor(c), max(MOVES)).float()
            with th.no_grad():
                q_global = _reference_q(model.global_critic, obs, replaced, 0, MOVES)
                own = th.cat([obs[:, i, : OBS_DIMS[i]], replaced[:, i, : MOVES[i]]], dim=1)
                rows = th.cat([th.arange(OBS_DIMS[i]), 4 + th.arange(MOVES[i])])
                q_local = _reference_mlp(own, local_layers, i, rows).squeeze(-1)
            values.append(q_global + model.local_weight * q_local)
        p = th.softmax(raw / model.gumbel_temperature, dim=1)
        reference = reference - (p * th.stack(values, dim=1)).sum(dim=1).mean() + model.logit_reg * raw.pow(2).mean()
    _assert_actor_gradients(model, obs, actions, reference)


@pytest.mark.parametrize("continuous", [False, True])
def test_exploration_never_uses_a_padded_action(continuous):
    model = _model(MADDPG, continuous, exploration_noise=0.5 if not continuous else 0.3, learning_starts=50)
    model.learn(200)
    actions = model.replay_buffer.actions[: model.replay_buffer.pos, 0]  # (steps, 3, width)
    for i in range(3):
        own = MOVES[i] if not continuous else BOX_DIMS[i]
        assert np.all(actions[:, i, own:] == 0.0)
        if not continuous:  # every one of agent i's moves was explored, and only those
            np.testing.assert_array_equal(np.unique(actions[:, i].argmax(axis=1)), np.arange(MOVES[i]))
            np.testing.assert_array_equal(actions[:, i].sum(axis=1), 1.0)


def test_the_buffer_stores_padding_as_zeros():
    model = _model(MADDPG, False)
    obs = np.ones((1, 3, 4), dtype=np.float32)
    action = np.zeros((1, 3, 5), dtype=np.float32)
    info = [{"local_rewards": np.zeros(3), "global_reward": 0.0}]
    model.replay_buffer.add(obs, obs, action, np.zeros(1), np.zeros(1), info)
    stored = model.replay_buffer.observations[0, 0]
    np.testing.assert_array_equal(stored, np.arange(4) < np.array(OBS_DIMS)[:, None])


@pytest.mark.parametrize("continuous", [False, True])
@pytest.mark.parametrize("algo", [MADDPG, DEMADDPG, MATD3])
def test_export_actor_takes_the_agent_own_spaces(algo, continuous):
    model = _model(algo, continuous).learn(40)
    obs = _batch(model).observations.numpy()
    actions, _ = model.predict(obs)
    for i in range(3):
        exported = model.policy.export_actor(i)
        out = exported(th.as_tensor(obs[:, i, : OBS_DIMS[i]])).numpy()
        if continuous:
            assert out.shape == (16, BOX_DIMS[i])
            np.testing.assert_allclose(out, actions[:, i, : BOX_DIMS[i]], rtol=1e-5, atol=1e-6)
        else:
            np.testing.assert_array_equal(out, actions[:, i])
        with pytest.raises(RuntimeError):
            exported(th.zeros(1, 4 if OBS_DIMS[i] != 4 else 5))  # a padded (or other) row is not its observation


def test_clear_errors_for_spaces_the_joint_view_cannot_take():
    class Spaces(Mixed):
        def __init__(self, action=None, observation=None):
            super().__init__()
            self._action, self._observation = action, observation

        def action_space(self, agent):
            return self._action if agent == "b" and self._action is not None else super().action_space(agent)

        def observation_space(self, agent):
            return self._observation if agent == "c" and self._observation is not None else super().observation_space(agent)

    with pytest.raises(ValueError, match=r"agent 'b'.*MultiBinary.*Discrete or 1-D Box"):
        PettingZooJointEnv(Spaces(action=spaces.MultiBinary(3)))
    with pytest.raises(ValueError, match=r"agents \['a', 'c'\] have Discrete.*agents \['b'\] Box"):
        PettingZooJointEnv(Spaces(action=spaces.Box(-1, 1, (2,))))
    with pytest.raises(ValueError, match=r"agent 'c'.*observation space must be a 1-D Box"):
        PettingZooJointEnv(Spaces(observation=spaces.Discrete(4)))
    with pytest.raises(ValueError, match=r"agent 'b'.*bounded"):
        PettingZooJointEnv(Spaces(action=spaces.Box(-np.inf, np.inf, (2,))))
    env = make_vec_env(lambda: PettingZooJointEnv(Mixed()), n_envs=1)
    with pytest.raises(ValueError, match="share_parameters=True needs agents that share their spaces"):
        MADDPG("MlpPolicy", env, share_parameters=True)
    with pytest.raises(ValueError, match="critic_encoder='set' take agents of one kind"):
        MADDPG("MlpPolicy", env, policy_kwargs={"critic_encoder": "set"})
    with pytest.raises(ValueError, match=r"observation_dims must be 3 ints in \[1, 4\]"):
        MADDPG("MlpPolicy", env, policy_kwargs={"observation_dims": [2, 5, 3]})
    with pytest.raises(ValueError, match=r"action_dims of a MultiDiscrete action space must be its nvec \[3, 5, 2\]"):
        MADDPG("MlpPolicy", env, policy_kwargs={"action_dims": [3, 3, 3]})

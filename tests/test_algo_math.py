"""Exact tests of the maths: batched layers, per-agent clipping, gradient flow, one update against a reference."""

import copy

import numpy as np
import pytest
import torch as th
from joint_envs import FAST, make_gather_vec_env, own_action_replaced
from torch.nn import functional as F

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3
from sb3_demaddpg.common.buffers import MultiAgentReplayBufferSamples
from sb3_demaddpg.common.distributions import gumbel_max_onehot, gumbel_softmax
from sb3_demaddpg.common.layers import BatchedMLP, clip_grad_norm_per_net

th.set_num_threads(1)


def test_batched_mlp_equals_per_net_loop_and_extracted_net():
    mlp = BatchedMLP(4, 5, 3, [8, 8])
    x = th.randn(4, 7, 5)
    out = mlp(x)
    for i in range(4):
        th.testing.assert_close(out[i], mlp.forward_net(x[i], i))
        th.testing.assert_close(out[i], mlp.extract_net(i)(x[i]))
    shared = BatchedMLP(1, 5, 3, [8])
    th.testing.assert_close(shared(x), th.stack([shared.forward_net(x[i], 0) for i in range(4)]))


def test_per_net_clipping_equals_torch_clip_per_agent():
    mlp = BatchedMLP(3, 4, 2, [6])
    (mlp(th.randn(3, 10, 4)).pow(2).sum() * 50).backward()
    expected = []
    for i in range(3):
        grads = [p.grad[i].clone() for p in mlp.parameters()]
        norm = th.sqrt(sum(g.pow(2).sum() for g in grads))
        expected.append([g * min(1.0, 0.5 / (norm.item() + 1e-6)) for g in grads])
    norms = clip_grad_norm_per_net(mlp.parameters(), 0.5, 3)
    assert norms.shape == (3,) and th.all(norms > 0.5)
    for i in range(3):
        for p, e in zip(mlp.parameters(), expected[i]):
            th.testing.assert_close(p.grad[i], e)


def test_straight_through_gumbel_softmax():
    logits = th.randn(64, 5, requires_grad=True)
    hard = gumbel_softmax(logits, temperature=0.7, hard=True)
    np.testing.assert_array_equal(hard.detach().sum(-1).numpy(), 1.0)
    assert set(hard.detach().unique().tolist()) <= {0.0, 1.0}
    (hard * th.arange(5.0)).sum().backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0
    soft = gumbel_softmax(logits, hard=False)
    assert th.all((soft > 0) & (soft < 1))
    th.testing.assert_close(soft.sum(-1), th.ones(64))
    # the forward one-hot is a sample of softmax(logits), whatever the temperature
    th.manual_seed(0)
    many = th.tensor([[1.0, -0.5, 0.0, 2.0, 0.3]]).expand(40_000, -1)
    frequencies = gumbel_softmax(many, temperature=0.5, hard=True).mean(dim=0)
    th.testing.assert_close(frequencies, th.softmax(many[0], dim=-1), atol=0.01, rtol=0.0)


def test_gumbel_max_samples_the_softmax_distribution():
    th.manual_seed(0)
    logits = th.tensor([[2.0, 0.0, -1.0, 0.5]]).expand(40_000, -1)
    sample = gumbel_max_onehot(logits)
    np.testing.assert_array_equal(sample.sum(-1).numpy(), 1.0)
    frequencies = sample.mean(dim=0)
    th.testing.assert_close(frequencies, th.softmax(logits[0], dim=-1), atol=0.01, rtol=0.0)


@pytest.mark.parametrize("discrete", [True, False])
@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG, MATD3])
def test_centralised_gradient_reaches_every_actor_and_only_its_own(algo, discrete):
    model = algo("MlpPolicy", make_gather_vec_env(1, discrete=discrete), **FAST)
    n = model.n_agents
    obs = th.rand(16, n, 2) * 2 - 1
    actions = th.eye(5)[th.randint(0, 5, (16, n))] if discrete else th.rand(16, n, 2) * 2 - 1
    critic = model.global_critic if algo is DEMADDPG else model.critic
    _, pi = model._relaxed_policy_actions(obs)
    q = critic(obs[None], own_action_replaced(actions, pi))  # (n, batch)
    first = model.actor.mu.first_layer.weight
    for i in range(n):
        grad = th.autograd.grad(q[i].mean(), first, retain_graph=True)[0]
        for j in range(n):
            if i == j:
                assert grad[j].abs().sum() > 0, f"agent {i}'s centralised term does not reach actor {i}"
            else:
                assert grad[j].abs().sum() == 0, f"agent {i}'s term leaks into actor {j}"


@pytest.mark.parametrize("share_parameters", [False, True])
@pytest.mark.parametrize("discrete", [True, False])
def test_predict_is_decentralised(discrete, share_parameters):
    model = DEMADDPG("MlpPolicy", make_gather_vec_env(1, discrete=discrete), share_parameters=share_parameters, **FAST)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(64, 3, 2)).astype(np.float32)
    base, _ = model.predict(obs)
    changed = obs.copy()
    changed[:, 1] = np.random.default_rng(1).uniform(-1, 1, size=(64, 2))
    after, _ = model.predict(changed)
    np.testing.assert_allclose(after[:, [0, 2]], base[:, [0, 2]], rtol=1e-5, atol=1e-6)
    # agent 1's own output does follow its own row (raw outputs: argmax may coincide)
    raw_base, raw_after = (model.actor.raw(th.as_tensor(o)).detach() for o in (obs, changed))
    assert not th.allclose(raw_after[:, 1], raw_base[:, 1])
    th.testing.assert_close(raw_after[:, [0, 2]], raw_base[:, [0, 2]])


def _fixed_batch(model, batch: int = 32, seed: int = 0) -> MultiAgentReplayBufferSamples:
    g = th.Generator().manual_seed(seed)
    n = model.n_agents
    return MultiAgentReplayBufferSamples(
        observations=th.rand(batch, n, 2, generator=g) * 2 - 1,
        actions=th.rand(batch, n, 2, generator=g) * 2 - 1,
        next_observations=th.rand(batch, n, 2, generator=g) * 2 - 1,
        dones=(th.rand(batch, 1, generator=g) < 0.3).float(),
        rewards=th.randn(batch, 1, generator=g),
        local_rewards=th.randn(batch, n, generator=g),
        global_rewards=th.randn(batch, 1, generator=g),
    )


def _layers(module):
    """[(W (n, in, out), b (n, 1, out)), ...] of a BatchedMLP, detached copies."""
    linears = [m for m in module.net if hasattr(m, "weight")]
    return [(m.weight.detach().clone().requires_grad_(), m.bias.detach().clone().requires_grad_()) for m in linears]


def _mlp(x, layers, i):
    """Agent i's MLP, written out: ReLU hidden layers, linear output."""
    for k, (w, b) in enumerate(layers):
        x = x @ w[i] + b[i, 0]
        if k < len(layers) - 1:
            x = F.relu(x)
    return x


def _sgd(layers, loss, lr):
    grads = th.autograd.grad(loss, [t for wb in layers for t in wb])
    flat = [t.detach() - lr * g for t, g in zip([t for wb in layers for t in wb], grads)]
    return [(flat[2 * k].requires_grad_(), flat[2 * k + 1].requires_grad_()) for k in range(len(layers))]


def _polyak(target, online, tau: float):
    """The soft update of written-out layers: (1 - tau) * target + tau * online, weight and bias."""
    return [((1 - tau) * wt + tau * w, (1 - tau) * bt + tau * b) for (wt, bt), (w, b) in zip(target, online)]


def _assert_layers(module, layers):
    linears = [m for m in module.net if hasattr(m, "weight")]
    for m, (w, b) in zip(linears, layers):
        th.testing.assert_close(m.weight.detach(), w.detach(), rtol=1e-5, atol=1e-6)
        th.testing.assert_close(m.bias.detach(), b.detach(), rtol=1e-5, atol=1e-6)


def _demaddpg_with_batch(local_weight: float, batch: MultiAgentReplayBufferSamples, lr: float = 0.05) -> DEMADDPG:
    model = DEMADDPG(
        "MlpPolicy",
        make_gather_vec_env(1, discrete=False),
        local_weight=local_weight,
        local_critic="ddpg",  # eq. (17): one local critic per agent
        learning_rate=lr,
        critic_learning_rate=lr,
        max_grad_norm=None,
        tau=0.3,
        policy_kwargs={"optimizer_class": th.optim.SGD},
        **FAST,
    )
    model.replay_buffer.sample = lambda *args, **kwargs: batch  # type: ignore[method-assign]
    model.set_logger(__import__("stable_baselines3.common.logger", fromlist=["configure"]).configure(None, [""]))
    return model


@pytest.mark.parametrize("local_weight", [1.0, 0.4])
def test_one_demaddpg_update_equals_reference_of_eq_15_to_17(local_weight):
    batch = _fixed_batch(DEMADDPG("MlpPolicy", make_gather_vec_env(1, discrete=False), **FAST))
    model = _demaddpg_with_batch(local_weight, batch)
    lr, gamma, tau, reg, n = 0.05, model.gamma, model.tau, model.logit_reg, model.n_agents
    p = model.policy
    actor, actor_t = _layers(p.actor.mu), _layers(p.actor_target.mu)
    glob, glob_t = _layers(p.global_critic.q_net), _layers(p.global_critic_target.q_net)
    loc, loc_t = _layers(p.local_critic.q_net), _layers(p.local_critic_target.q_net)
    s, a, s2 = batch.observations, batch.actions, batch.next_observations
    not_done = 1 - batch.dones
    B = s.shape[0]

    def q_global(layers, s, a):  # Q_psi(s, a_1..a_n): one network on the flattened joint input
        return _mlp(th.cat([s.reshape(B, -1), a.reshape(B, -1)], 1), layers, 0)  # (B, 1)

    # targets: a'_i = tanh(pi'_i(o'_i))
    next_a = th.stack([th.tanh(_mlp(s2[:, i], actor_t, i)) for i in range(n)], 1)
    y_g = batch.global_rewards + not_done * gamma * q_global(glob_t, s2, next_a)  # eq. 16
    y_l = [
        batch.local_rewards[:, i : i + 1] + not_done * gamma * _mlp(th.cat([s2[:, i], next_a[:, i]], 1), loc_t, i)
        for i in range(n)
    ]  # eq. 17
    y_g, y_l = y_g.detach(), [y.detach() for y in y_l]
    glob_new = _sgd(glob, ((q_global(glob, s, a) - y_g) ** 2).mean(), lr)
    loc_loss = sum(((_mlp(th.cat([s[:, i], a[:, i]], 1), loc, i) - y_l[i]) ** 2).mean() for i in range(n))
    loc_new = _sgd(loc, loc_loss, lr)
    # eq. 15 with the updated critics, the other agents' actions replayed
    actor_loss = 0.0
    for i in range(n):
        raw = _mlp(s[:, i], actor, i)
        pi_i = th.tanh(raw)
        joint = a.clone()
        joint[:, i] = pi_i
        q_g = q_global(glob_new, s, joint).mean()
        q_l = _mlp(th.cat([s[:, i], pi_i], 1), loc_new, i).mean()
        actor_loss = actor_loss - (q_g + local_weight * q_l) + reg * (raw**2).mean()
    actor_new = _sgd(actor, actor_loss, lr)

    model.train(gradient_steps=1, batch_size=B)
    _assert_layers(p.global_critic.q_net, glob_new)
    _assert_layers(p.local_critic.q_net, loc_new)
    _assert_layers(p.actor.mu, actor_new)
    _assert_layers(p.global_critic_target.q_net, _polyak(glob_t, glob_new, tau))
    _assert_layers(p.local_critic_target.q_net, _polyak(loc_t, loc_new, tau))
    _assert_layers(p.actor_target.mu, _polyak(actor_t, actor_new, tau))


def test_local_weight_zero_leaves_only_the_global_term():
    batch = _fixed_batch(DEMADDPG("MlpPolicy", make_gather_vec_env(1, discrete=False), **FAST))

    def actor_after_update(local_weight: float, scramble_local: bool) -> list[th.Tensor]:
        model = _demaddpg_with_batch(local_weight, batch)
        if scramble_local:
            with th.no_grad():
                for param in model.local_critic.parameters():
                    param.normal_()
        model.train(gradient_steps=1, batch_size=32)
        return [q.detach().clone() for q in model.actor.parameters()]

    for a, b in zip(actor_after_update(0.0, False), actor_after_update(0.0, True)):
        th.testing.assert_close(a, b)
    assert any(not th.allclose(a, b) for a, b in zip(actor_after_update(1.0, False), actor_after_update(1.0, True)))
    # and with local_weight=0 the global term still moves the actor
    model = _demaddpg_with_batch(0.0, batch)
    before = [q.detach().clone() for q in model.actor.parameters()]
    assert any(not th.allclose(a, b) for a, b in zip(before, actor_after_update(0.0, False)))


def test_maddpg_team_vs_individual_targets():
    batch = _fixed_batch(MADDPG("MlpPolicy", make_gather_vec_env(1, discrete=False), **FAST))
    models = {}
    for reward in ("team", "individual"):
        model = MADDPG("MlpPolicy", make_gather_vec_env(1, discrete=False), reward=reward, **FAST)
        model.replay_buffer.sample = lambda *args, **kwargs: batch  # type: ignore[method-assign]
        model.set_logger(__import__("stable_baselines3.common.logger", fromlist=["configure"]).configure(None, [""]))
        models[reward] = model
    models["individual"].policy.load_state_dict(copy.deepcopy(models["team"].policy.state_dict()))
    for model in models.values():
        model.train(1, 32)
    team, indiv = (list(m.critic.parameters()) for m in models.values())
    assert any(not th.allclose(a, b) for a, b in zip(team, indiv))


def test_maddpg_individual_rewards_need_the_decomposition_and_agent_ids():
    individual = MADDPG("MlpPolicy", make_gather_vec_env(1), reward="individual", **FAST)
    assert individual.requires_decomposed_rewards
    assert not MADDPG("MlpPolicy", make_gather_vec_env(1), **FAST).requires_decomposed_rewards
    shared = MADDPG("MlpPolicy", make_gather_vec_env(1), reward="individual", share_parameters=True, **FAST)
    assert shared.critic.agent_id  # one shared critic on per-agent rewards knows whose reward it predicts
    with pytest.raises(ValueError, match="reward must be 'team' or 'individual', got 'mine'"):
        MADDPG("MlpPolicy", make_gather_vec_env(1), reward="mine")


@pytest.mark.parametrize("share_parameters", [False, True])
@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG])
def test_expected_discrete_gradient_equals_reference(algo, share_parameters):
    """discrete_gradient="expected": the actor loss is -sum_k p_ik Q(.., e_k in agent i's place, ..), written out."""
    kwargs = {"local_weight": 0.7} if algo is DEMADDPG else {}
    model = algo(
        "MlpPolicy",
        make_gather_vec_env(1, discrete=True),
        discrete_gradient="expected",
        gumbel_temperature=0.8,
        share_parameters=share_parameters,
        **kwargs,
        **FAST,
    )
    n, k = model.n_agents, model.n_actions
    g = th.Generator().manual_seed(1)
    obs = th.rand(16, n, 2, generator=g) * 2 - 1
    actions = F.one_hot(th.randint(0, k, (16, n), generator=g), k).float()
    raw = model.actor.raw(obs)
    probs = th.softmax(raw / 0.8, dim=-1)
    critic = model.global_critic if algo is DEMADDPG else model.critic
    reference = 0.0
    for i in range(n):
        for c in range(k):
            joint = actions.clone()
            joint[:, i] = F.one_hot(th.tensor(c), k).float()
            q = (
                critic(obs[None], joint[None])[0]
                if algo is DEMADDPG
                else critic(obs[None].expand(n, -1, -1, -1), joint[None].expand(n, -1, -1, -1))[i]
            )
            if algo is DEMADDPG:
                q = q + 0.7 * model.local_critic(obs, joint)[0][:, i]
            reference = reference - (probs[:, i, c] * q.detach()).mean()
    reference = reference + model._logit_regulariser(raw).sum()
    if share_parameters:  # one shared actor: the agents' losses are averaged, not summed
        reference = reference / n
    loss = model._expected_actor_loss(obs, actions)
    th.testing.assert_close(loss, reference, rtol=1e-5, atol=1e-5)
    model.actor.zero_grad()
    critic.zero_grad()
    loss.backward()
    grads = [p.grad for p in critic.parameters()]
    assert all(gr is None or th.count_nonzero(gr) == 0 for gr in grads)  # the critics are constants here
    first = next(model.actor.parameters())
    assert all(first.grad[i].abs().sum() > 0 for i in range(first.shape[0]))  # every actor moves


def test_expected_gradient_global_term_alone_reaches_every_actor():
    model = DEMADDPG("MlpPolicy", make_gather_vec_env(1, discrete=True), local_weight=0.0, **FAST)
    assert model.discrete_gradient == "expected"  # the default
    obs = th.rand(16, model.n_agents, 2) * 2 - 1
    actions = F.one_hot(th.randint(0, model.n_actions, (16, model.n_agents)), model.n_actions).float()
    model.actor.zero_grad()
    model._expected_actor_loss(obs, actions).backward()
    first = model.actor.mu.first_layer.weight
    assert all(first.grad[i].abs().sum() > 0 for i in range(model.n_agents))


def test_expected_gradient_is_refused_by_name():
    with pytest.raises(ValueError, match="discrete_gradient"):
        DEMADDPG("MlpPolicy", make_gather_vec_env(1), discrete_gradient="reinforce", **FAST)


def test_one_joint_action_for_every_critic_equals_the_expanded_input():
    from sb3_demaddpg.common.networks import CentralCritics

    critics = CentralCritics(4, 4, 2, 3, [16, 16], th.nn.ReLU)
    obs, actions = th.randn(1, 10, 4, 2), th.randn(1, 10, 4, 3)
    expanded = critics(obs, actions.expand(4, -1, -1, -1))
    th.testing.assert_close(critics(obs, actions), expanded)
    assert expanded.shape == (4, 10)

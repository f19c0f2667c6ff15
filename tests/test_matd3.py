"""MATD3: one update against a hand-written reference, the delay, smoothing, bad input; DE-MADDPG's twin global critics."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch as th
from joint_envs import FAST, make_gather_vec_env
from stable_baselines3.common.logger import configure
from test_algo_math import _assert_layers, _fixed_batch, _layers, _mlp, _polyak, _sgd

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, make_cluster_vec_env
from sb3_demaddpg.common.distributions import gumbel_max_onehot

th.set_num_threads(1)


def _with_batch(model, batch):
    model.replay_buffer.sample = lambda *args, **kwargs: batch  # type: ignore[method-assign]
    model.set_logger(configure(None, [""]))
    return model


def _matd3(batch, policy_delay: int, lr: float = 0.05, **kwargs) -> MATD3:
    model = MATD3(
        "MlpPolicy",
        make_gather_vec_env(1, discrete=False),
        policy_delay=policy_delay,
        learning_rate=lr,
        critic_learning_rate=lr,
        max_grad_norm=None,
        tau=0.3,
        policy_kwargs={"optimizer_class": th.optim.SGD},
        **{**FAST, **kwargs},
    )
    return _with_batch(model, batch)


def _state(model) -> dict[str, th.Tensor]:
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def test_one_matd3_update_equals_reference_of_twin_critics_clipped_double_q_and_smoothing():
    batch = _fixed_batch(MATD3("MlpPolicy", make_gather_vec_env(1, discrete=False), **FAST))
    model = _matd3(batch, policy_delay=1)
    lr, gamma, tau, reg, n = 0.05, model.gamma, model.tau, model.logit_reg, model.n_agents
    noise_std, noise_clip = model.target_policy_noise, model.target_noise_clip
    p = model.policy
    actor, actor_t = _layers(p.actor.mu), _layers(p.actor_target.mu)
    q1, q1_t = _layers(p.critic.q_net), _layers(p.critic_target.q_net)
    q2, q2_t = _layers(p.critic2.q_net), _layers(p.critic2_target.q_net)
    s, a, s2 = batch.observations, batch.actions, batch.next_observations
    not_done = 1 - batch.dones
    B = s.shape[0]

    def q(layers, s, a, i):  # critic i on the flattened joint input
        return _mlp(th.cat([s.reshape(B, -1), a.reshape(B, -1)], 1), layers, i)  # (B, 1)

    # target policy smoothing: a'_j = clip(tanh(pi'_j(o'_j)) + clip(0.2 N(0, 1), -0.5, 0.5), -1, 1), the model's draw
    # the model's draw: randn_like of the actors' output, which is agent-major in memory (torch's CPU normal sampler
    # fills a strided tensor element by element, and a contiguous one in blocks)
    th.manual_seed(7)
    noise = (th.randn_like(th.empty(n, B, 2).transpose(0, 1)) * noise_std).clamp(-noise_clip, noise_clip)
    next_a = (th.stack([th.tanh(_mlp(s2[:, j], actor_t, j)) for j in range(n)], 1) + noise).clamp(-1, 1)
    # clipped double-Q: y_i = r + gamma * min(Q'_i,1, Q'_i,2)(s', a'), the team reward for every critic
    y = [
        (batch.rewards + not_done * gamma * th.minimum(q(q1_t, s2, next_a, i), q(q2_t, s2, next_a, i))).detach()
        for i in range(n)
    ]
    q1_new = _sgd(q1, sum(((q(q1, s, a, i) - y[i]) ** 2).mean() for i in range(n)), lr)
    q2_new = _sgd(q2, sum(((q(q2, s, a, i) - y[i]) ** 2).mean() for i in range(n)), lr)
    # the actors ascend the first twin (updated), the other agents' actions replayed
    actor_loss = 0.0
    for i in range(n):
        raw = _mlp(s[:, i], actor, i)
        joint = a.clone()
        joint[:, i] = th.tanh(raw)
        actor_loss = actor_loss - q(q1_new, s, joint, i).mean() + reg * (raw**2).mean()
    actor_new = _sgd(actor, actor_loss, lr)

    th.manual_seed(7)
    model.train(gradient_steps=1, batch_size=B)
    _assert_layers(p.critic.q_net, q1_new)
    _assert_layers(p.critic2.q_net, q2_new)
    _assert_layers(p.actor.mu, actor_new)
    _assert_layers(p.critic_target.q_net, _polyak(q1_t, q1_new, tau))
    _assert_layers(p.critic2_target.q_net, _polyak(q2_t, q2_new, tau))
    _assert_layers(p.actor_target.mu, _polyak(actor_t, actor_new, tau))


def test_on_the_off_steps_the_actors_and_every_target_stay_unchanged():
    batch = _fixed_batch(MATD3("MlpPolicy", make_gather_vec_env(1, discrete=False), **FAST))
    model = _matd3(batch, policy_delay=3)
    before = _state(model)
    model.train(gradient_steps=2, batch_size=32)  # updates 1 and 2: critics only
    after = _state(model)
    for key, value in before.items():
        changed = not th.equal(after[key], value)
        assert changed == key.startswith(("critic.", "critic2.")), key
    model.train(gradient_steps=1, batch_size=32)  # update 3: the actors and every target
    final = _state(model)
    assert all(not th.equal(final[k], after[k]) for k in final if k.startswith(("actor", "critic_target", "critic2_target")))


@pytest.mark.parametrize(("policy_delay", "train_freq", "gradient_steps"), [(2, 1, 1), (2, 3, 3), (3, 2, 4)])
def test_policy_delay_counts_gradient_steps_over_the_whole_run(policy_delay, train_freq, gradient_steps):
    model = MATD3(
        "MlpPolicy",
        make_gather_vec_env(2),
        policy_delay=policy_delay,
        train_freq=train_freq,
        gradient_steps=gradient_steps,
        **FAST,
    ).learn(200)
    actor_steps = model.actor.optimizer.state[next(iter(model.actor.parameters()))]["step"]
    critic_steps = model.critic.optimizer.state[next(iter(model.critic.parameters()))]["step"]
    assert model._n_updates > 2 * policy_delay
    assert int(critic_steps) == model._n_updates
    assert int(actor_steps) == model._n_updates // policy_delay


def test_discrete_targets_are_a_sample_of_the_target_actor_and_the_twins_minimum():
    env = make_gather_vec_env(1, discrete=True)
    model = MATD3("MlpPolicy", env, **FAST).learn(100)
    data = model.replay_buffer.sample(64)
    th.manual_seed(3)
    got = model._next_values(data)
    th.manual_seed(3)
    sampled = gumbel_max_onehot(model.actor_target.raw(data.next_observations))
    with th.no_grad():
        q1 = model.critic_target(data.next_observations[None], sampled[None]).T
        q2 = model.critic2_target(data.next_observations[None], sampled[None]).T
    th.testing.assert_close(got, th.minimum(q1, q2), rtol=0, atol=0)
    greedy = model.actor_target(data.next_observations)
    assert not th.equal(sampled, greedy)  # not vacuous: the sample differs from the greedy move somewhere


def test_n_step_targets_of_the_twins():
    env = make_cluster_vec_env(2, n_uavs=3, seed=0)
    model = MATD3("MlpPolicy", env, n_steps=3, learning_starts=32, batch_size=16, seed=0)
    model.learn(64)
    np.random.seed(1)
    data = model.replay_buffer.sample(16)
    assert data.discounts is not None and bool((data.discounts < model.gamma).any())
    th.manual_seed(0)
    next_q = model._next_values(data)
    th.manual_seed(0)
    th.testing.assert_close(model._critic_target(data), data.rewards + (1 - data.dones) * data.discounts * next_q)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"policy_delay": 0}, r"policy_delay must be an int >= 1"),
        ({"policy_delay": 1.5}, r"policy_delay must be an int >= 1"),
        ({"policy_delay": True}, r"policy_delay must be an int >= 1"),
        ({"target_policy_noise": -0.1}, r"target_policy_noise"),
        ({"target_noise_clip": -1.0}, r"target_noise_clip"),
    ],
)
def test_bad_input_is_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MATD3("MlpPolicy", make_gather_vec_env(1), **kwargs)


def test_demaddpg_refuses_an_unknown_global_critics_and_negative_noise():
    with pytest.raises(ValueError, match="global_critics must be 'single' or 'twin', got 'triple'"):
        DEMADDPG("MlpPolicy", make_gather_vec_env(1), global_critics="triple")
    with pytest.raises(ValueError, match="target_policy_noise"):
        DEMADDPG("MlpPolicy", make_gather_vec_env(1), target_policy_noise=-0.5)


def test_matd3_builds_maddpgs_networks_first_and_a_distinct_twin():
    """MADDPG has no twin; with one seed, MATD3's actors and first critics start as MADDPG's, its twins elsewhere."""
    maddpg = MADDPG("MlpPolicy", make_gather_vec_env(1), **FAST)
    matd3 = MATD3("MlpPolicy", make_gather_vec_env(1), **FAST)
    assert not hasattr(maddpg, "critic2")
    for key, value in maddpg.policy.state_dict().items():
        th.testing.assert_close(matd3.policy.state_dict()[key], value, rtol=0, atol=0)
    assert any(not th.equal(a, b) for a, b in zip(matd3.critic.parameters(), matd3.critic2.parameters()))


# ------------------------------------------------------------------ DE-MADDPG's twin global critics


def test_demaddpg_twin_global_critics_learn_the_clipped_double_q_target_of_smoothed_actions():
    batch = _fixed_batch(DEMADDPG("MlpPolicy", make_gather_vec_env(1, discrete=False), **FAST))
    model = _with_batch(DEMADDPG("MlpPolicy", make_gather_vec_env(1, discrete=False), global_critics="twin", **FAST), batch)
    p = model.policy
    assert p.n_global_critics == 2 and p.global_critic2 is not p.global_critic
    th.manual_seed(5)
    global_loss, global2_loss, _ = model._critic_losses(batch)
    th.manual_seed(5)
    next_actions = model.actor_target(batch.next_observations)
    smoothed = model._smoothed_target_actions(model.actor_target.raw(batch.next_observations), next_actions)
    with th.no_grad():
        next_q = th.minimum(
            p.global_critic_target(batch.next_observations[None], smoothed[None]).T,
            p.global_critic2_target(batch.next_observations[None], smoothed[None]).T,
        )
        y = batch.global_rewards + (1 - batch.dones) * model.gamma * next_q
    for critic, loss in ((p.global_critic, global_loss), (p.global_critic2, global2_loss)):
        q = critic(batch.observations[None], batch.actions[None]).T
        th.testing.assert_close(loss, ((q - y) ** 2).mean())
    before = {k: v.clone() for k, v in p.state_dict().items()}
    model.train(gradient_steps=1, batch_size=32)
    for name in ("global_critic.", "global_critic2.", "global_critic2_target.", "local_critic.", "actor."):
        assert any(not th.equal(p.state_dict()[k], v) for k, v in before.items() if k.startswith(name)), name


def test_demaddpg_default_has_one_global_critic_and_twin_local_critics():
    model = DEMADDPG("MlpPolicy", make_gather_vec_env(1), **FAST)
    assert model.global_critics == "single" and model.local_critics == "twin"
    assert not any(k.startswith("global_critic2") for k in model.policy.state_dict())
    assert len(model.policy.critic_optimizers()) == 2


def test_twin_global_critics_save_and_load_in_a_fresh_process(tmp_path):
    env = make_gather_vec_env(2, discrete=True)
    model = DEMADDPG("MlpPolicy", env, global_critics="twin", **FAST).learn(150)
    model.save(tmp_path / "model.zip")
    code = (
        "import json, sb3_demaddpg; "
        f"m = sb3_demaddpg.DEMADDPG.load({str(tmp_path / 'model.zip')!r}); "
        "print(json.dumps([m.global_critics, len(m.policy.critic_optimizers()), "
        "sorted(k for k in m.policy.state_dict() if k.startswith('global_critic2.'))]))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=120)
    mode, n_optimizers, keys = json.loads(out.stdout.splitlines()[-1])
    assert mode == "twin" and n_optimizers == 3
    assert keys == sorted(k for k in model.policy.state_dict() if k.startswith("global_critic2."))
    loaded = DEMADDPG.load(tmp_path / "model.zip", env=env)
    for key, value in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[key], value)
    state = loaded.get_parameters()["global_critic2.optimizer"]["state"]
    original = model.get_parameters()["global_critic2.optimizer"]["state"]
    assert state.keys() == original.keys() and len(state) > 0
    loaded.learn(60, reset_num_timesteps=False)

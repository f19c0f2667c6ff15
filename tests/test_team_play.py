"""Teams and opponents: the joint view's per-team rewards, fixed policies, and each algorithm's per-team learning."""

import copy

import numpy as np
import pytest
import torch as th
from joint_envs import Mixed
from stable_baselines3.common.env_util import make_vec_env

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, PettingZooJointEnv
from sb3_demaddpg.common.buffers import MultiAgentReplayBufferSamples
from sb3_demaddpg.pettingzoo.joint_env import ModelOpponent
from sb3_demaddpg.pettingzoo.teams import scenario_teams

th.set_num_threads(1)

FAST = {"learning_starts": 0, "batch_size": 16, "buffer_size": 500, "seed": 0}


def crypto(continuous: bool = False, **kwargs) -> PettingZooJointEnv:
    from mpe2 import simple_crypto_v3

    parallel_env = simple_crypto_v3.parallel_env(max_cycles=10, continuous_actions=continuous)
    return PettingZooJointEnv(parallel_env, teams=scenario_teams("simple_crypto_v3", parallel_env.possible_agents), **kwargs)


def tag(**kwargs) -> PettingZooJointEnv:
    from mpe2 import simple_tag_v4

    parallel_env = simple_tag_v4.parallel_env(max_cycles=10)
    return PettingZooJointEnv(parallel_env, teams=scenario_teams("simple_tag_v4", parallel_env.possible_agents), **kwargs)


def test_team_rewards_are_each_team_mean_and_nothing_is_counted_twice():
    env = tag()
    assert env.team_names == ("adversaries", "agents") and env.agent_teams.tolist() == [0, 0, 0, 1]
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(10):
        _, reward, _, _, info = env.step(rng.integers(0, 5, size=4))
        r = info["agent_rewards"]
        np.testing.assert_allclose(info["team_rewards"], [r[:3].mean(), r[3]])
        np.testing.assert_allclose(info["local_rewards"], r - info["team_rewards"][[0, 0, 0, 1]])
        assert info["global_reward"] == pytest.approx(info["team_rewards"].sum())
        assert reward == pytest.approx(info["global_reward"] + info["local_rewards"].sum())


def test_teams_must_cover_every_agent_once():
    from mpe2 import simple_crypto_v3

    with pytest.raises(ValueError, match=r"in no team: \['eve_0'\]"):
        PettingZooJointEnv(simple_crypto_v3.parallel_env(), teams={"speakers": ["alice_0", "bob_0"]})
    with pytest.raises(ValueError, match=r"in more than one team: bob_0 \(speakers, eve\)"):
        PettingZooJointEnv(simple_crypto_v3.parallel_env(), teams={"speakers": ["alice_0", "bob_0"], "eve": ["*_0"]})
    with pytest.raises(ValueError, match=r"global_reward must return one reward per team \(2"):
        env = crypto(global_reward=lambda rewards, infos: 0.0)
        env.reset(seed=0)
        env.step(np.zeros(3, dtype=np.int64))


def test_a_fixed_team_acts_on_its_own_observations_outside_the_joint_view():
    """Step for step against the raw env, with the adversaries scripted to move left and told their observations."""
    from mpe2 import simple_tag_v4

    seen = []

    def left(observations):
        seen.append({agent: obs.copy() for agent, obs in observations.items()})
        return dict.fromkeys(observations, 1)

    env = tag(opponents={"adversaries": left})
    assert env.possible_agents == ["agent_0"] and env.observation_space.shape == (1, 14) and env.team_names == ("agents",)
    raw = simple_tag_v4.parallel_env(max_cycles=10)
    raw_obs, _ = raw.reset(seed=4)
    obs, _ = env.reset(seed=4)
    for step in range(10):
        np.testing.assert_array_equal(obs[0], raw_obs["agent_0"])
        before, move = raw_obs, step % 5
        raw_obs, rewards, *_ = raw.step({"adversary_0": 1, "adversary_1": 1, "adversary_2": 1, "agent_0": move})
        obs, _, _, truncated, info = env.step(np.array([move]))
        for agent in ("adversary_0", "adversary_1", "adversary_2"):  # what the fixed policy acted on
            np.testing.assert_array_equal(seen[-1][agent], before[agent])
        assert info["agent_rewards"].tolist() == [rewards["agent_0"]]
        assert info["opponent_rewards"] == {a: rewards[a] for a in ("adversary_0", "adversary_1", "adversary_2")}
    assert truncated and len(seen) == 10


def test_random_and_model_opponents():
    env = tag(opponents={"agents": "random"})
    env.reset(seed=1)
    first = [env._opponent_actions()["agent_0"] for _ in range(20)]
    assert set(first) == set(range(5))  # uniform over agent_0's moves
    full = make_vec_env(tag, n_envs=1, seed=0)
    model = MADDPG("MlpPolicy", full, **FAST).learn(40)
    opponent = ModelOpponent(model)
    joint_obs = full.reset()[0]
    observations = {
        agent: joint_obs[i, : full.get_attr("observation_dims")[0][i]] for i, agent in enumerate(model.agent_names)
    }
    fixed = {agent: observations[agent] for agent in ("adversary_0", "adversary_2")}
    chosen = opponent(fixed)
    expected = model.predict(joint_obs)[0]
    assert chosen == {"adversary_0": expected[0], "adversary_2": expected[2]}  # each from its own actor and row
    learner = tag(opponents={"adversaries": model})
    learner.reset(seed=0)
    learner.step(np.array([0]))
    with pytest.raises(ValueError, match=r"opponents names teams \['hunters'\]"):
        tag(opponents={"hunters": "random"})
    with pytest.raises(ValueError, match="at least one team must learn"):
        tag(opponents={"adversaries": "random", "agents": "random"})
    with pytest.raises(ValueError, match=r"opponents\['agents'\] must be 'random', a function or a model"):
        tag(opponents={"agents": "greedy"})
    with pytest.raises(ValueError, match="must record its agents"):
        ModelOpponent(copy.copy(model).__class__.__new__(model.__class__))
    with pytest.raises(ValueError, match=r"trained with agents .* not \['eve_0'\]"):
        opponent({"eve_0": np.zeros(4)})


@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG, MATD3])
def test_an_id_takes_a_saved_model_of_each_algorithm_as_opponent(algo, tmp_path):
    import gymnasium as gym

    model = algo("MlpPolicy", make_vec_env(tag, n_envs=1, seed=0), **FAST).learn(40)
    model.save(tmp_path / "model.zip")
    opponents = {"adversaries": {"algo": algo.__name__.lower(), "path": str(tmp_path / "model.zip")}}
    env = gym.make("PettingZoo/mpe2-simple_tag_v4-v0", max_cycles=10, opponents=opponents).unwrapped
    obs, _ = env.reset(seed=0)
    assert obs.shape[0] == 1  # the adversaries are played by the saved model; agent_0 learns
    env.step(np.array([0]))
    with pytest.raises(ValueError, match=r"'algo': one of \['demaddpg', 'maddpg', 'matd3'\]"):
        gym.make("PettingZoo/mpe2-simple_tag_v4-v0", opponents={"adversaries": {"algo": "td3", "path": "x"}})


def _team_batch(model, batch: int = 16, seed: int = 0) -> MultiAgentReplayBufferSamples:
    g = th.Generator().manual_seed(seed)
    n, width = model.n_agents, model.observation_space.shape[1]
    mask = th.arange(width) < th.tensor(model.policy.observation_dims or [width] * n)[:, None]
    moves = th.randint(0, model.n_actions, (batch, n), generator=g)
    return MultiAgentReplayBufferSamples(
        observations=th.randn(batch, n, width, generator=g) * mask,
        actions=th.nn.functional.one_hot(moves, model.n_actions).float(),
        next_observations=th.randn(batch, n, width, generator=g) * mask,
        dones=(th.rand(batch, 1, generator=g) < 0.3).float(),
        rewards=th.randn(batch, 1, generator=g),
        local_rewards=th.randn(batch, n, generator=g),
        global_rewards=th.randn(batch, model.n_teams, generator=g),
    )


@pytest.mark.parametrize("reward", ["team", "individual"])
def test_maddpg_critic_targets_per_team(reward):
    model = MADDPG("MlpPolicy", make_vec_env(crypto, n_envs=1), reward=reward, gamma=0.0, **FAST)
    assert model.n_teams == 2 and model.requires_decomposed_rewards
    data = _team_batch(model)
    teams = [1, 0, 0]  # eve_0 (the eavesdropper); bob_0 and alice_0 (the speakers, team 0 in the table)
    assert model.agent_names == ["eve_0", "bob_0", "alice_0"] and model.agent_teams == teams
    local, glob = data.local_rewards, data.global_rewards
    if reward == "team":  # each team's global reward once plus its members' local rewards
        totals = th.stack([glob[:, 0] + local[:, 1] + local[:, 2], glob[:, 1] + local[:, 0]], dim=1)
        targets = totals[:, teams]
    else:  # each agent's own reward
        targets = local + glob[:, teams]
    q = model.critic(data.observations[None], data.actions[None]).T  # (batch, 3)
    th.testing.assert_close(model._critic_loss(data), (q - targets).pow(2).mean(dim=0).sum())


def test_demaddpg_one_global_critic_per_team():
    model = DEMADDPG("MlpPolicy", make_vec_env(crypto, n_envs=1), gamma=0.0, local_critic="ddpg", **FAST)
    assert model.global_critic.n_nets == 2 and model.replay_buffer.global_rewards.shape[-1] == 2
    data = _team_batch(model)
    global_loss, _, local_loss = model._critic_losses(data)
    q = model.global_critic(data.observations[None], data.actions[None]).T  # (batch, 2)
    th.testing.assert_close(global_loss, (q - data.global_rewards).pow(2).mean(dim=0).sum())
    q_local = model.local_critic(data.observations, data.actions)[0]
    th.testing.assert_close(local_loss, (q_local - data.local_rewards).pow(2).mean(dim=0).sum())


@pytest.mark.parametrize("joint_actions", ["replay", "policy"])
@pytest.mark.parametrize("discrete_gradient", ["gumbel", "expected"])
def test_demaddpg_actors_ascend_their_own_team_critic_only(joint_actions, discrete_gradient):
    """Changing the eavesdropper's global critic moves the eavesdropper's actor gradient, never the speakers'."""
    model = DEMADDPG(
        "MlpPolicy",
        make_vec_env(crypto, n_envs=1),
        joint_actions=joint_actions,
        discrete_gradient=discrete_gradient,
        local_weight=0.0,
        logit_reg=0.0,
        **FAST,
    )
    data = _team_batch(model)

    def actor_grads():
        model.actor.zero_grad()
        th.manual_seed(0)  # the same Gumbel noise
        model._actor_loss(data.observations, data.actions).backward()
        return model.actor.mu.first_layer.weight.grad.clone()  # (3, in, hidden): agent i's slice

    before = actor_grads()
    with th.no_grad():
        for layer in model.global_critic.q_net.net:
            if hasattr(layer, "weight"):
                layer.weight[1].normal_()  # eve's team critic
    after = actor_grads()
    th.testing.assert_close(after[1:], before[1:])  # bob_0 and alice_0
    assert not th.allclose(after[0], before[0])  # eve_0


def test_demaddpg_expected_values_of_each_agent_team_critic():
    model = DEMADDPG("MlpPolicy", make_vec_env(crypto, n_envs=1), **FAST)
    data = _team_batch(model)
    values = model.global_critic.forward_own_categories(data.observations, data.actions, model._agent_teams_t)
    for i, team in enumerate([1, 0, 0]):
        for c in range(model.n_actions):
            replaced = data.actions.clone()
            replaced[:, i] = th.nn.functional.one_hot(th.tensor(c), model.n_actions).float()
            q = model.global_critic(data.observations[None], replaced[None])[team]  # critic `team` on this joint action
            th.testing.assert_close(values[:, i, c], q, rtol=1e-5, atol=1e-5)


def test_a_model_refuses_an_env_of_other_agents_or_teams(tmp_path):
    model = MADDPG("MlpPolicy", make_vec_env(lambda: PettingZooJointEnv(Mixed()), n_envs=1), **FAST)
    model.save(tmp_path / "model")
    renamed = make_vec_env(lambda: PettingZooJointEnv(Mixed(names=("a", "c", "b"))), n_envs=1)
    with pytest.raises(ValueError, match=r"this model's agents are \['a', 'b', 'c'\]; the env's are \['a', 'c', 'b'\]"):
        MADDPG.load(tmp_path / "model", env=renamed)
    with pytest.raises(ValueError, match="this model's agents are"):
        model.set_env(renamed)
    split = make_vec_env(lambda: PettingZooJointEnv(Mixed(), teams={"x": ["a"], "y": ["b", "c"]}), n_envs=1)
    with pytest.raises(ValueError, match=r"this model's agents are in the teams \[0, 0, 0\] \(\['team'\]\); the env's in"):
        MADDPG.load(tmp_path / "model", env=split)
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        MADDPG.load(tmp_path / "model", env=make_vec_env(crypto, n_envs=1))
    reloaded = MADDPG.load(tmp_path / "model", env=make_vec_env(lambda: PettingZooJointEnv(Mixed()), n_envs=1))
    assert reloaded.agent_names == ["a", "b", "c"] and reloaded.team_names == ["team"]


def test_evaluate_teams_sums_and_averages_each_team_returns():
    from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams

    env = tag(opponents={"agents": "random"})
    teams = evaluate_teams("random", env, n_episodes=3, seed=5)
    assert list(teams) == ["adversaries", "agents"]
    adversaries, agents = teams["adversaries"], teams["agents"]
    assert adversaries.members == ("adversary_0", "adversary_1", "adversary_2") and not adversaries.fixed and agents.fixed
    # By hand: the same episodes, the same seeded joint actions
    env.action_space.seed(5)
    by_hand = np.zeros((3, 2))
    for episode in range(3):
        env.reset(seed=5 + episode)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            by_hand[episode] += [info["agent_rewards"].sum(), info["opponent_rewards"]["agent_0"]]
            done = terminated or truncated
    np.testing.assert_allclose(adversaries.returns, by_hand[:, 0])
    np.testing.assert_allclose(agents.returns, by_hand[:, 1])
    np.testing.assert_allclose(adversaries.per_member, by_hand[:, 0] / 3)
    assert adversaries.mean_per_member == pytest.approx(by_hand[:, 0].mean() / 3)
    with pytest.raises(ValueError, match="n_episodes must be an int >= 1"):
        evaluate_teams("random", env, n_episodes=0)
    with pytest.raises(ValueError, match="policy must have a predict method or be 'random'"):
        evaluate_teams("greedy", env)


def test_evaluate_teams_head_to_head_takes_each_team_moves_from_its_own_policy():
    from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams

    env = tag()
    one, other = (MADDPG("MlpPolicy", make_vec_env(tag, n_envs=1), **{**FAST, "seed": seed}) for seed in (1, 2))
    teams = evaluate_teams({"adversaries": one, "agents": other}, env, n_episodes=2, seed=7)
    # By hand: the adversaries' three moves from one, the prey's from the other (the models' moves differ)
    by_hand = np.zeros((2, 2))
    differ = False
    for episode in range(2):
        obs, _ = env.reset(seed=7 + episode)
        done = False
        while not done:
            a, b = one.predict(obs, deterministic=True)[0], other.predict(obs, deterministic=True)[0]
            differ |= bool((a != b).any())
            obs, _, terminated, truncated, info = env.step(np.concatenate([a[:3], b[3:]]))
            by_hand[episode] += [info["agent_rewards"][:3].sum(), info["agent_rewards"][3]]
            done = terminated or truncated
    assert differ
    np.testing.assert_allclose(teams["adversaries"].returns, by_hand[:, 0])
    np.testing.assert_allclose(teams["agents"].returns, by_hand[:, 1])
    # One policy for every team is that policy's own evaluation, random moves included
    for policy in (one, "random"):
        same = evaluate_teams({"agents": policy, "adversaries": policy}, env, n_episodes=2, seed=7, action_seed=3)
        alone = evaluate_teams(policy, env, n_episodes=2, seed=7, action_seed=3)
        for team in ("adversaries", "agents"):
            np.testing.assert_allclose(same[team].returns, alone[team].returns)
    with pytest.raises(ValueError, match=r"one policy per learning team \['adversaries', 'agents'\], got teams \['agents'\]"):
        evaluate_teams({"agents": one}, env)
    with pytest.raises(ValueError, match=r"policy\['agents'\] must have a predict method or be 'random'"):
        evaluate_teams({"adversaries": one, "agents": "greedy"}, env)
    crypto_model = MADDPG("MlpPolicy", make_vec_env(crypto, n_envs=1), **FAST)
    with pytest.raises(ValueError, match=r"policy\['agents'\] was trained on agents \['eve_0', 'bob_0', 'alice_0'\]"):
        evaluate_teams({"adversaries": one, "agents": crypto_model}, env)


@pytest.mark.parametrize("algo", [MADDPG, DEMADDPG, MATD3])
def test_teams_with_agents_that_leave(algo):
    from joint_envs import LeavingParallelEnv

    def make():
        return PettingZooJointEnv(LeavingParallelEnv(), teams={"x": ["a"], "y": ["b", "c"]}, agents_can_leave=True)

    env = make()
    env.reset(seed=0)
    steps = [env.step(np.zeros(3, dtype=np.int64)) for _ in range(3)]
    info2, info3 = steps[1][4], steps[2][4]
    assert info2["team_rewards"].tolist() == [1.0, 3.0]  # b's 5 and c's 1 in team y
    np.testing.assert_allclose(info2["local_rewards"], [0.0, 2.0, -2.0])
    assert info3["team_rewards"].tolist() == [1.0, 1.0]  # b has left: team y's mean is c's reward
    assert info3["local_rewards"].tolist() == [0.0, 0.0, 0.0]
    model = algo("MlpPolicy", make_vec_env(make, n_envs=2), **{**FAST, "batch_size": 8}).learn(60)
    assert model.agents_leave and model.n_teams == 2 and model.replay_buffer.alive is not None
    assert model._n_updates > 0

"""Set encoders of an agent's neighbour slots, order-free critics, and models that take any number of agents."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch as th
from joint_envs import fresh_process_json, make_gather_vec_env, own_action_replaced
from stable_baselines3.common.vec_env import VecNormalize

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, make_cluster_vec_env
from sb3_demaddpg.common.sets import SetCritics, SetLayout, SlotEncoder
from uav_cluster import evaluate_cluster
from uav_cluster.tasks import task_config

th.set_num_threads(1)

#: 6 UAVs sensing up to 3 neighbours each, holding their network while one of them is lost
SENSING = dataclasses.replace(
    task_config("UAVClusterHold-v0"), n_uavs=6, neighbour_slots=3, losses=1, loss_window=(2, 10), max_steps=40
)
SMALL = {"learning_starts": 64, "batch_size": 32, "buffer_size": 4_000, "seed": 0}
ANY_N = {"set_encoder": "deepsets", "critic_encoder": "set", "set_dim": 16}


def sensing_env(n_envs: int = 2, seed: int = 0, **fields) -> object:
    return make_cluster_vec_env(n_envs, seed=seed, config=dataclasses.replace(SENSING, **fields))


# ---------------------------------------------------------------------------------------------- layout and slots


def test_layout_is_checked_and_a_flat_observation_is_refused():
    layout = SetLayout.parse({"own": 5, "slots": 3, "slot_dim": 3, "mask": True}, 17)
    assert layout.size == 17 and layout.mask
    with pytest.raises(ValueError, match="flat vector"):
        SetLayout.parse({"own": 3, "slots": 0, "slot_dim": 0, "mask": False}, 3)
    with pytest.raises(ValueError, match="has size 17, the observation 18"):
        SetLayout.parse(layout._asdict(), 18)
    with pytest.raises(ValueError, match="lacks 'mask'"):
        SetLayout.parse({"own": 5, "slots": 3, "slot_dim": 3}, 17)
    # UAVCluster-v0 observes its own position only: a set encoder of it is refused at construction
    with pytest.raises(ValueError, match=r"flat vector.*neighbour sensing"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=4), policy_kwargs={"set_encoder": "deepsets"})
    # An env that declares no layout needs one in policy_kwargs
    with pytest.raises(ValueError, match="needs the observation's layout"):
        MADDPG("MlpPolicy", make_gather_vec_env(), policy_kwargs={"set_encoder": "attention"})
    with pytest.raises(ValueError, match="set_encoder must be None or one of"):
        DEMADDPG("MlpPolicy", sensing_env(), policy_kwargs={"set_encoder": "transformer"})
    with pytest.raises(ValueError, match="critic_encoder must be one of"):
        DEMADDPG("MlpPolicy", sensing_env(), policy_kwargs={"critic_encoder": "gnn"})


@pytest.mark.parametrize("kind", ["deepsets", "attention"])
def test_slot_encoder_is_invariant_to_slot_order_and_blind_to_empty_slots(kind):
    th.manual_seed(0)
    layout = SetLayout(own=5, slots=4, slot_dim=3, mask=True)
    encoder = SlotEncoder(2, layout, kind, 8, th.nn.ReLU)
    own, slots = th.randn(2, 6, 5), th.randn(2, 6, 4, 3)
    present = th.tensor([1.0, 1.0, 1.0, 0.0]).expand(2, 6, 4).clone()
    present[:, 0] = 0.0  # no neighbour at all
    slots = slots * present[..., None]

    def encode(slots: th.Tensor, present: th.Tensor) -> th.Tensor:
        return encoder(th.cat([own, slots.reshape(2, 6, 12), present], dim=-1))

    out = encode(slots, present)
    perm = th.tensor([2, 3, 0, 1])
    th.testing.assert_close(encode(slots[:, :, perm], present[:, :, perm]), out)
    garbage = th.where(present[..., None] == 0, 5 * th.randn_like(slots), slots)
    th.testing.assert_close(encode(garbage, present), out)
    # Not blind to the present ones: dropping one changes the features
    fewer = present.clone()
    fewer[:, 1:, 0] = 0.0
    assert not th.allclose(encode(slots * fewer[..., None], fewer)[:, 1:], out[:, 1:])
    assert th.isfinite(out).all() and out.shape == (2, 6, encoder.features_dim)


# ---------------------------------------------------------------------------------------------- order-free critics


def _critic_inputs(batch: int, n: int, obs_dim: int, k: int, alive_column: bool):
    obs = th.randn(batch, n, obs_dim)
    if alive_column:
        alive = th.ones(batch, n)
        alive[0, 1] = alive[2, 3] = 0.0
        obs = th.cat([obs, alive[..., None]], dim=-1)
    return obs, th.eye(k)[th.randint(0, k, (batch, n))], th.softmax(th.randn(batch, n, k), dim=-1)


@pytest.mark.parametrize(("n_nets", "self_input"), [(1, False), (1, True), (4, True)])
@pytest.mark.parametrize("alive_column", [False, True])
def test_set_critic_shortcuts_equal_the_explicit_joint_actions(n_nets, self_input, alive_column):
    th.manual_seed(1)
    n, k = 4, 6
    critic = SetCritics(n_nets, 3, k, [8, 16], th.nn.ReLU, self_input, alive_column=alive_column)
    obs, actions, policy_actions = _critic_inputs(5, n, 3, k, alive_column)
    explicit = critic(obs[None].expand(n, -1, -1, -1), own_action_replaced(actions, policy_actions))  # (n, batch)
    th.testing.assert_close(critic.forward_own_action_replaced(obs, actions, policy_actions), explicit)
    per_category = [critic.forward_own_action_replaced(obs, actions, th.eye(k)[c].expand(5, n, k)) for c in range(k)]
    th.testing.assert_close(critic.forward_own_categories(obs, actions), th.stack(per_category, dim=-1).transpose(0, 1))


@pytest.mark.parametrize("self_input", [False, True])
def test_set_critic_ignores_agent_order_drops_departed_agents_and_takes_any_n(self_input):
    th.manual_seed(2)
    critic = SetCritics(1, 3, 6, [8, 16], th.nn.ReLU, self_input, alive_column=True)
    obs, actions, _ = _critic_inputs(5, 4, 3, 6, alive_column=True)
    q = critic(obs[None], actions[None])  # (n, batch) per agent, or (1, batch) for the team
    perm = th.tensor([2, 0, 3, 1])
    permuted = critic(obs[None, :, perm], actions[None, :, perm])
    th.testing.assert_close(permuted, q[perm] if self_input else q)
    # Sample 0 without agent 1 (alive 0) is the same set as sample 0 with agent 1 removed
    keep = [0, 2, 3]
    removed = critic(obs[None, :1, keep], actions[None, :1, keep])
    th.testing.assert_close(removed, q[keep, :1] if self_input else q[:, :1])
    # The same critic on 7 agents
    more = critic(*(x[None] for x in _critic_inputs(5, 7, 3, 6, alive_column=True)[:2]))
    assert more.shape == ((7, 5) if self_input else (1, 5)) and th.isfinite(more).all()


# ---------------------------------------------------------------------------------------------- models of any n


@pytest.mark.parametrize(
    ("algo", "kwargs"), [(DEMADDPG, {}), (MADDPG, {"reward": "individual"}), (MATD3, {"reward": "individual"})]
)
@pytest.mark.parametrize("kind", ["deepsets", "attention"])
def test_a_shared_set_model_trains_and_predicts_at_any_n(algo, kwargs, kind):
    policy_kwargs = {**ANY_N, "set_encoder": kind}
    model = algo("MlpPolicy", sensing_env(), share_parameters=True, policy_kwargs=policy_kwargs, **SMALL, **kwargs)
    assert model.policy.any_n and model.agents_leave
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(300)
    assert any(not th.equal(a, b) for a, b in zip(before, model.policy.parameters()))
    for n in (3, 6, 12):
        obs = sensing_env(n_envs=2, seed=3, n_uavs=n).reset()
        actions, _ = model.predict(obs, deterministic=True)
        assert actions.shape == (2, n) and ((actions >= 0) & (actions < 6)).all()
        single, _ = model.predict(obs[0], deterministic=True)
        np.testing.assert_array_equal(single, actions[0])
    evaluation = evaluate_cluster(model, n_episodes=3, seed=5, config=dataclasses.replace(SENSING, n_uavs=12))
    assert evaluation.n_episodes == 3 and evaluation.success.shape == (3,)


def test_continuous_actions_at_any_n_use_the_agents_bounds():
    env = sensing_env(action_mode="cartesian")
    model = DEMADDPG("MlpPolicy", env, share_parameters=True, policy_kwargs=ANY_N, **SMALL).learn(150)
    obs = sensing_env(n_envs=1, seed=3, n_uavs=9, action_mode="cartesian").reset()
    actions, _ = model.predict(obs)
    low, high = env.action_space.low[0], env.action_space.high[0]
    assert actions.shape == (1, 9, 3) and (actions >= low).all() and (actions <= high).all()


def test_other_n_is_refused_with_the_reason():
    obs = sensing_env(n_envs=1, n_uavs=8).reset()
    per_agent = DEMADDPG("MlpPolicy", sensing_env(), policy_kwargs=ANY_N)
    with pytest.raises(ValueError, match=r"one actor per agent \(share_parameters=False\), built for n_agents=6"):
        per_agent.predict(obs)
    mlp_critics = DEMADDPG("MlpPolicy", sensing_env(), share_parameters=True, policy_kwargs={"set_encoder": "deepsets"})
    with pytest.raises(ValueError, match="critic_encoder='set'"):
        mlp_critics.predict(obs)
    with pytest.raises(ValueError, match="VecNormalize is refused for a model that takes any number of agents"):
        DEMADDPG("MlpPolicy", VecNormalize(sensing_env(), norm_reward=False), share_parameters=True, policy_kwargs=ANY_N)


def test_loading_onto_an_env_of_another_n_gives_predicts_reason(tmp_path: Path):
    ten = sensing_env(n_uavs=10)
    per_agent = DEMADDPG("MlpPolicy", sensing_env(), policy_kwargs=ANY_N)
    per_agent.save(tmp_path / "per_agent.zip")
    with pytest.raises(
        ValueError, match=r"one actor per agent \(share_parameters=False\), built for n_agents=6; an observation of 10"
    ):
        DEMADDPG.load(tmp_path / "per_agent.zip", env=ten)
    mlp_critics = MADDPG("MlpPolicy", sensing_env(), share_parameters=True, policy_kwargs={"set_encoder": "deepsets"})
    mlp_critics.save(tmp_path / "mlp_critics.zip")
    with pytest.raises(ValueError, match=r"critics take the joint input of n_agents=6 .*critic_encoder='set'"):
        MADDPG.load(tmp_path / "mlp_critics.zip", env=ten)
    any_n = DEMADDPG("MlpPolicy", sensing_env(), share_parameters=True, policy_kwargs=ANY_N)
    any_n.save(tmp_path / "any_n.zip")
    with pytest.raises(
        ValueError, match=r"trained with n_agents=6 and is loaded onto an env of 10: it acts for 10 agents through predict"
    ):
        DEMADDPG.load(tmp_path / "any_n.zip", env=ten)
    assert DEMADDPG.load(tmp_path / "any_n.zip").predict(ten.reset())[0].shape == (2, 10)
    with pytest.raises(ValueError, match="Observation spaces do not match"):  # not a number of agents: SB3's message
        DEMADDPG.load(tmp_path / "any_n.zip", env=sensing_env(observation="own"))


def test_exported_set_actor_is_self_contained(tmp_path: Path):
    model = MADDPG("MlpPolicy", sensing_env(), policy_kwargs={**ANY_N, "set_encoder": "attention"}, seed=0)
    obs = sensing_env(n_envs=3, seed=4).reset()
    actions, _ = model.predict(obs, deterministic=True)
    path = tmp_path / "actor_2.pt"
    model.policy.export_actor(2).save(str(path))
    actor = th.jit.load(str(path))
    np.testing.assert_array_equal(actor(th.as_tensor(obs[:, 2])).numpy(), actions[:, 2])
    assert int(actor(th.as_tensor(obs[0, 2]))) == actions[0, 2]


_PREDICT = r"""
import json, sys
import numpy as np
from sb3_demaddpg import DEMADDPG
model = DEMADDPG.load(sys.argv[1])
observations = np.load(sys.argv[2])
out = {n: model.predict(observations[n], deterministic=True)[0].tolist() for n in observations.files}
kwargs = {k: model.policy_kwargs[k] for k in ("set_encoder", "critic_encoder", "set_dim")}
print(json.dumps({"actions": out, "kwargs": kwargs}))
"""


def test_save_and_load_in_a_fresh_process_keep_the_options_and_the_predictions(tmp_path: Path):
    model = DEMADDPG("MlpPolicy", sensing_env(), share_parameters=True, policy_kwargs=ANY_N, **SMALL).learn(200)
    model.save(tmp_path / "model.zip")
    observations = {str(n): sensing_env(n_envs=2, seed=6, n_uavs=n).reset() for n in (4, 6, 10)}
    np.savez(tmp_path / "obs.npz", **observations)
    loaded = fresh_process_json(_PREDICT, str(tmp_path / "model.zip"), str(tmp_path / "obs.npz"))
    assert loaded["kwargs"] == {"set_encoder": "deepsets", "critic_encoder": "set", "set_dim": 16}
    for n, obs in observations.items():
        assert loaded["actions"][n] == model.predict(obs, deterministic=True)[0].tolist()

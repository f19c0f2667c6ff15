"""DE-MADDPG's ``decomposition="scaled"``: each critic in units of its running own-move spread."""

import numpy as np
import pytest
import torch as th

from sb3_demaddpg import DEMADDPG, make_cluster_vec_env
from sb3_demaddpg.common.losses import own_move_spread, running_spread, scaled_decomposition
from sb3_demaddpg.demaddpg.demaddpg import SPREAD_FLOOR, SPREAD_MOMENTUM

SMALL = {"learning_starts": 32, "batch_size": 16, "buffer_size": 2_000, "seed": 0}


def test_own_move_spread_by_hand():
    values = th.tensor([[[1.0, 4.0, 2.0], [0.0, 0.0, 3.0]], [[5.0, 5.0, 5.0], [1.0, -1.0, 0.0]]])  # (batch 2, n 2, k 3)
    # agent 0: spreads 3 and 0 -> 1.5; agent 1: 3 and 2 -> 2.5
    assert th.equal(own_move_spread(values), th.tensor([1.5, 2.5]))
    # agent 1's third category padded: spreads 0 and 2 -> 1
    mask = th.tensor([[True, True, True], [True, True, False]])
    assert th.equal(own_move_spread(values, mask), th.tensor([1.5, 1.0]))
    # agent 0 only in sample 0
    assert th.equal(own_move_spread(values, alive=th.tensor([[1.0, 1.0], [0.0, 1.0]])), th.tensor([3.0, 2.5]))


def test_running_spread_starts_at_the_first_batch_then_averages():
    spreads = th.zeros(2, 2)
    first = running_spread(spreads, th.tensor([[2.0, 4.0], [1.0, 3.0]]), 0.1)
    assert th.equal(first, th.tensor([[2.0, 4.0], [1.0, 3.0]]))
    second = running_spread(first, th.tensor([[12.0, 4.0], [0.0, 3.0]]), 0.1)
    th.testing.assert_close(second, th.tensor([[3.0, 4.0], [0.9, 3.0]]))


def test_scaled_decomposition_by_hand():
    q_global = th.tensor([[[1.0, 3.0], [2.0, 2.0]]])  # (batch 1, n 2, k 2)
    q_local = th.tensor([[[10.0, 0.0], [4.0, 8.0]]])
    spreads = th.tensor([[2.0, 0.0], [10.0, 4.0]])  # agent 1's global spread 0: divided by the floor
    values = scaled_decomposition(q_global, q_local, 0.5, spreads, 1e-3)
    expected = th.tensor([[[0.5 + 0.5, 1.5 + 0.0], [2000.0 + 0.5, 2000.0 + 1.0]]])
    th.testing.assert_close(values, expected)


def test_the_scaled_actor_loss_equals_a_hand_written_reference():
    """
    The actor's loss with ``decomposition="scaled"``: the spreads of this minibatch folded into the running ones, and
    -E_p[Q_g / s_g + w Q_l / s_l] + the logit penalty, summed over UAVs; written out here without the library's
    helpers.
    """
    model = DEMADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=3, seed=0), decomposition="scaled", local_weight=0.5, **SMALL)
    model.learn(64)
    assert model.policy.critic_spreads.shape == (2, 3) and bool((model.policy.critic_spreads > 0).all())
    data = model.replay_buffer.sample(16)
    before = model.policy.critic_spreads.clone()
    obs, actions, k = data.observations, data.actions, model.n_actions
    with th.no_grad():
        raw = model.actor.raw(obs)
        q_global = model.global_critic.forward_own_categories(obs, actions)  # (batch, n, k)
        q_local = th.stack(
            [model.local_critic(obs, th.nn.functional.one_hot(th.full(obs.shape[:2], c), k).float())[0] for c in range(k)],
            dim=-1,
        )
        batch = th.stack([(q.max(-1).values - q.min(-1).values).mean(0) for q in (q_global, q_local)])
        spreads = (1 - SPREAD_MOMENTUM) * before + SPREAD_MOMENTUM * batch
        values = q_global / spreads[0][None, :, None] + 0.5 * q_local / spreads[1][None, :, None]
        p = th.softmax(raw / model.gumbel_temperature, dim=-1)
        objective = (p * values).sum(-1).mean(0)  # (n,)
        penalty = model.logit_reg * raw.pow(2).mean(dim=(0, 2))
        reference = (penalty - objective).sum()
    loss = model._actor_loss(obs, actions, data.alive)
    th.testing.assert_close(loss, reference, rtol=1e-5, atol=1e-6)
    th.testing.assert_close(model.policy.critic_spreads, spreads, rtol=1e-6, atol=1e-7)
    assert float(spreads.min()) > SPREAD_FLOOR


def test_sum_is_eq_15_and_keeps_no_spreads():
    model = DEMADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=3, seed=0), **SMALL)
    assert model.decomposition == "sum"
    assert "critic_spreads" not in model.policy.state_dict()
    assert "critic_spreads" not in model.policy._get_constructor_parameters()


def test_scaled_spreads_are_saved_logged_and_loaded(tmp_path):
    from stable_baselines3.common.logger import configure

    model = DEMADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=3, seed=0), decomposition="scaled", **SMALL)
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    model.learn(80)
    model.logger.dump(model.num_timesteps)
    model.save(tmp_path / "model")
    loaded = DEMADDPG.load(tmp_path / "model", env=make_cluster_vec_env(2, n_uavs=3, seed=0))
    assert loaded.decomposition == "scaled"
    assert th.equal(loaded.policy.critic_spreads, model.policy.critic_spreads)
    header = (tmp_path / "log" / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"train/global_spread", "train/local_spread"} <= set(header)
    loaded.learn(32, reset_num_timesteps=False)  # goes on from the saved spreads
    assert not th.equal(loaded.policy.critic_spreads, model.policy.critic_spreads)


@pytest.mark.parametrize(
    ("kwargs", "env_kwargs", "match"),
    [
        ({"decomposition": "ratio"}, {}, r"decomposition must be one of \('sum', 'scaled'\), got 'ratio'"),
        ({"decomposition": "scaled", "local_weight": 0.0}, {}, r"local_weight=0 leaves the global critic alone"),
        ({"decomposition": "scaled", "discrete_gradient": "gumbel"}, {}, r"discrete_gradient='expected'.*'gumbel'"),
        ({"decomposition": "scaled"}, {"action_mode": "cartesian"}, r"needs discrete actions.*Box actions"),
    ],
)
def test_scaled_refuses_what_it_cannot_measure(kwargs, env_kwargs, match):
    with pytest.raises(ValueError, match=match):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=3, seed=0, **env_kwargs), **kwargs)


def test_scaled_and_sum_share_the_critic_updates_but_not_the_actor():
    """The option changes the actor's objective only: after one update the critics agree, the actors (and targets) do not."""
    models = []
    for decomposition in ("sum", "scaled"):
        env = make_cluster_vec_env(2, n_uavs=3, seed=0)
        model = DEMADDPG("MlpPolicy", env, decomposition=decomposition, learning_starts=32, batch_size=16, seed=0)
        models.append(model.learn(32))  # collects, no update yet
        model.train(gradient_steps=1, batch_size=16)
    state = [m.policy.state_dict() for m in models]
    for name in state[0]:
        same = bool(np.array_equal(state[0][name].numpy(), state[1][name].numpy()))
        assert same == (not name.startswith("actor")), name  # the actor and its target

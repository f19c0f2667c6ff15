"""The losses of ``sb3_demaddpg.common.losses`` on small tensors, against values worked out by hand."""

import math

import pytest
import torch as th

from sb3_demaddpg.common.losses import (
    agent_td_errors,
    agent_total,
    expected_objective,
    logit_penalty,
    masked_mean,
    td_target,
    team_td_loss,
)
from sb3_demaddpg.common.networks import PADDED_LOGIT


def t(values) -> th.Tensor:
    return th.tensor(values, dtype=th.float32)


def test_td_target_bootstraps_only_where_not_done():
    rewards, not_done = t([[1.0, -1.0], [2.0, 0.5]]), t([[1.0], [0.0]])
    next_values = t([[4.0, 6.0], [10.0, 10.0]])
    # row 0: r + 0.5 * Q'; row 1 is terminal: r alone
    assert th.equal(td_target(rewards, not_done, 0.5, next_values), t([[3.0, 2.0], [2.0, 0.5]]))
    # a per-agent not_done: agent 1 left in row 0, so it does not bootstrap there
    per_agent = t([[1.0, 0.0], [1.0, 1.0]])
    assert th.equal(td_target(rewards, per_agent, 0.5, next_values), t([[3.0, -1.0], [7.0, 5.5]]))


def test_masked_mean_over_the_samples_each_agent_is_in():
    values = t([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])  # (batch 3, n 2)
    assert th.equal(masked_mean(values, None), t([3.0, 4.0]))
    alive = t([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert th.equal(masked_mean(values, alive), t([2.0, 5.0]))
    # (n, batch) values with the batch second
    assert th.equal(masked_mean(values.T, alive, dim=1), t([2.0, 5.0]))
    # (k, batch, n): one mean per leading index
    stacked = th.stack([values, 10 * values])
    assert th.equal(masked_mean(stacked, alive, dim=1), t([[2.0, 5.0], [20.0, 50.0]]))
    # an agent in none of the samples: 0, not NaN
    assert th.equal(masked_mean(values, t([[1.0, 0.0]] * 3)), t([3.0, 0.0]))


def test_agent_total_sums_independent_and_averages_shared():
    per_agent = t([1.0, 2.0, 6.0])
    assert agent_total(per_agent, share_parameters=False).item() == 9.0
    assert agent_total(per_agent, share_parameters=True).item() == 3.0


def test_agent_td_errors_per_agent_and_summed_over_twins():
    targets = t([[1.0, 0.0], [2.0, 1.0]])
    values = t([[2.0, 3.0], [0.0, 1.0]])  # errors (1, 3) and (-2, 0)
    assert th.equal(agent_td_errors(values, targets), t([2.5, 4.5]))
    alive = t([[1.0, 1.0], [1.0, 0.0]])  # agent 1 only in sample 0
    assert th.equal(agent_td_errors(values, targets, alive), t([2.5, 9.0]))
    twins = th.stack([values, targets + 1.0])  # the twin's errors are all 1
    assert th.equal(agent_td_errors(twins, targets), t([3.5, 5.5]))


def test_team_td_loss_sums_each_teams_mean():
    targets = t([[0.0, 0.0], [0.0, 0.0]])
    values = t([[1.0, 2.0], [3.0, 4.0]])
    # team 0: (1 + 9) / 2 = 5, team 1: (4 + 16) / 2 = 10
    assert team_td_loss(values, targets).item() == 15.0
    assert team_td_loss(values[:, :1], targets[:, :1]).item() == 5.0


def test_expected_objective_is_the_softmax_weighted_value_and_its_gradient():
    # p = softmax(0, ln 3) = (1/4, 3/4); E = 4/4 + 3 * 8 / 4 = 7; dE/dlogit_k = p_k (v_k - E) = (-3/4, 3/4)
    logits = t([[[0.0, math.log(3.0)]]]).requires_grad_()
    values = t([[[4.0, 8.0]]])
    objective = expected_objective(logits, values, temperature=1.0)
    th.testing.assert_close(objective, t([7.0]))
    objective.sum().backward()
    th.testing.assert_close(logits.grad, t([[[-0.75, 0.75]]]))
    # temperature T: softmax(logits / T); logits (0, 2 ln 3) at T = 2 are the same distribution
    th.testing.assert_close(expected_objective(t([[[0.0, 2 * math.log(3.0)]]]), values, temperature=2.0), t([7.0]))
    # a padded category's logit weighs nothing
    padded = expected_objective(t([[[0.0, math.log(3.0), PADDED_LOGIT]]]), t([[[4.0, 8.0, 1e6]]]), temperature=0.5)
    th.testing.assert_close(padded, t([(4.0 + 9.0 * 8.0) / 10.0]))


def test_expected_objective_averages_over_the_samples_each_agent_is_in():
    logits = th.zeros(2, 2, 2)  # uniform: each sample's value is the mean of its two
    values = t([[[0.0, 2.0], [4.0, 4.0]], [[6.0, 6.0], [0.0, 8.0]]])  # per sample and agent: (1, 4), (6, 4)
    th.testing.assert_close(expected_objective(logits, values, 1.0), t([3.5, 4.0]))
    th.testing.assert_close(expected_objective(logits, values, 1.0, alive=t([[1.0, 0.0], [1.0, 1.0]])), t([3.5, 4.0]))
    th.testing.assert_close(expected_objective(logits, values, 1.0, alive=t([[0.0, 1.0], [1.0, 0.0]])), t([6.0, 4.0]))


def test_logit_penalty_mean_square_over_own_outputs_and_samples():
    raw = t([[[1.0, 2.0], [3.0, 0.0]], [[0.0, 0.0], [1.0, 1.0]]])  # (batch 2, n 2, k 2)
    # agent 0: squares means (2.5, 0) -> 1.25; agent 1: (4.5, 1) -> 2.75
    th.testing.assert_close(logit_penalty(raw, 0.1), t([0.125, 0.275]))
    # agent 1 has one real output: (9, 1) -> 5
    mask = th.tensor([[True, True], [True, False]])
    th.testing.assert_close(logit_penalty(raw, 0.1, action_mask=mask), t([0.125, 0.5]))
    # agent 0 only in sample 0, agent 1 only in sample 1
    alive = t([[1.0, 0.0], [0.0, 1.0]])
    th.testing.assert_close(logit_penalty(raw, 0.1, alive=alive), t([0.25, 0.1]))
    th.testing.assert_close(logit_penalty(raw, 0.1, action_mask=mask, alive=alive), t([0.25, 0.1]))


@pytest.mark.parametrize("share_parameters", [False, True])
def test_algorithms_critic_losses_are_these_functions(share_parameters):
    """MADDPG's critic loss on one minibatch is ``agent_total(agent_td_errors(Q, td_target(...)))``."""
    from sb3_demaddpg import MADDPG, make_cluster_vec_env

    model = MADDPG(
        "MlpPolicy",
        make_cluster_vec_env(2, n_uavs=3, seed=0),
        learning_starts=8,
        batch_size=16,
        seed=0,
        share_parameters=share_parameters,
    )
    model.learn(24)
    data = model.replay_buffer.sample(16)
    with th.no_grad():
        n = model.n_agents
        next_actions = model.actor_target(data.next_observations)
        expand = (lambda a: a[None]) if not share_parameters else (lambda a: a[None].expand(n, -1, -1, -1))
        next_q = model.critic_target(data.next_observations[None], expand(next_actions)).T
        target = td_target(data.rewards.expand(-1, n), 1.0 - data.dones, model.gamma, next_q)
        q = model.critic(data.observations[None], expand(data.actions)).T
        expected = agent_total(agent_td_errors(q, target), share_parameters)
        th.testing.assert_close(model._critic_loss(data), expected, rtol=0, atol=0)


def test_q_filtered_cloning_keeps_the_moves_worth_more_than_the_policy():
    from sb3_demaddpg.common.losses import q_filtered_cloning

    # one sample, two agents, two moves; uniform policies (logits 0): E_p[values] = the mean of the two values
    logits = th.zeros(1, 2, 2, requires_grad=True)
    values = t([[[1.0, 3.0], [5.0, 1.0]]])  # agent 0: E = 2, agent 1: E = 3
    demonstrated = t([[[0.0, 1.0], [0.0, 1.0]]])  # agent 0's move is worth 3 > 2 (kept), agent 1's 1 < 3 (filtered)
    loss = q_filtered_cloning(logits, values, demonstrated, temperature=1.0)
    th.testing.assert_close(loss, t([math.log(2.0), 0.0]))  # -log 1/2 for agent 0; none kept for agent 1
    loss.sum().backward()
    # d(-log p_1)/dlogits = p - onehot = (1/2, -1/2) for the kept agent, 0 for the other
    th.testing.assert_close(logits.grad, t([[[0.5, -0.5], [0.0, 0.0]]]))
    # the filter compares under the temperature: logits (0, ln 3) at T = 1 make E = 1/4 * 1 + 3/4 * 3 = 2.5 < 3: kept
    kept = q_filtered_cloning(t([[[0.0, math.log(3.0)]]]), values[:, :1], demonstrated[:, :1], temperature=1.0)
    th.testing.assert_close(kept, t([math.log(4.0 / 3.0)]))
    # an agent not in the episode is never cloned
    alive = t([[0.0, 1.0]])
    th.testing.assert_close(q_filtered_cloning(th.zeros(1, 2, 2), values, demonstrated, 1.0, alive), t([0.0, 0.0]))

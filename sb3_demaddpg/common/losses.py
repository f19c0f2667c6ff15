"""
The losses of MADDPG and DE-MADDPG as pure functions of tensors: the TD target, each agent's and each team's squared TD
error, the expected actor objective over discrete actions and the logit penalty.

The agent axis is the last one of a value tensor: ``(batch, n_agents)``. ``alive`` is the ``(batch, n_agents)`` 0. / 1.
mask of the agents in the episode where agents can leave, and None where none ever does.
"""

import torch as th


def td_target(rewards: th.Tensor, not_done: th.Tensor, gamma: float | th.Tensor, next_values: th.Tensor) -> th.Tensor:
    """
    The TD target y = r + gamma * (1 - done) * Q'(s', a'): one-step, or n-step with the sampled discounts.

    :param rewards: (batch, m) rewards (n-step: their discounted sums), one column per critic
    :param not_done: (batch, 1) or (batch, m) 1 - done (0 where the critic does not bootstrap)
    :param gamma: Discount factor, or (batch, 1) each sample's gamma ** (transitions summed)
    :param next_values: (batch, m) target critics' values at s'
    :return: (batch, m)
    """
    return rewards + not_done * gamma * next_values


def masked_mean(values: th.Tensor, alive: th.Tensor | None, dim: int = 0) -> th.Tensor:
    """
    Each agent's mean over the minibatch: over the samples in which it is in the episode where agents leave (0 for an
    agent in none of them), over all of them otherwise.

    :param values: (batch, n_agents) with ``dim=0``; (n_agents, batch) or (k, batch, n_agents) with ``dim=1``
    :param alive: (batch, n_agents) alive mask, or None
    :param dim: The batch dimension of ``values``
    :return: ``values`` without its batch dimension
    """
    if alive is None:
        return values.mean(dim=dim)
    weight = alive.T if values.dim() == 2 and dim == 1 else alive
    return (values * weight).sum(dim=dim) / alive.sum(dim=0).clamp(min=1.0)


def agent_total(per_agent: th.Tensor, share_parameters: bool) -> th.Tensor:
    """
    One loss of per-agent losses: their sum for independent networks (each agent's network gets its own loss's
    gradient), their mean when all agents share one network.
    """
    return per_agent.mean() if share_parameters else per_agent.sum()


def agent_td_errors(values: th.Tensor, targets: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
    """
    Each agent's critic loss: its mean squared TD error over the minibatch, summed over twin critics.

    :param values: (batch, n_agents) critic values, or (n_critics, batch, n_agents) for twin critics
    :param targets: (batch, n_agents) TD targets
    :param alive: (batch, n_agents) alive mask at s (the samples each agent's critic learns from), or None
    :return: (n_agents,)
    """
    errors = (values - targets).pow(2)
    if values.dim() == 2:
        return masked_mean(errors, alive)
    return masked_mean(errors, alive, dim=1).sum(dim=0)


def team_td_loss(values: th.Tensor, targets: th.Tensor) -> th.Tensor:
    """
    The global critics' loss: each team's mean squared TD error over the minibatch, summed over teams.

    :param values: (batch, n_teams) global critic values
    :param targets: (batch, n_teams) TD targets
    :return: scalar
    """
    errors = (values - targets).pow(2)
    return errors.mean() if values.shape[-1] == 1 else errors.mean(dim=0).sum()


def expected_objective(logits: th.Tensor, values: th.Tensor, temperature: float, alive: th.Tensor | None = None) -> th.Tensor:
    """
    Each agent's objective E_{a_i ~ softmax(logits_i / T)}[values_i(a_i)], averaged over the minibatch: the actor's
    side of the exact expected gradient over discrete actions. Only ``logits`` carry a gradient.

    :param logits: (batch, n_agents, k) actor logits
    :param values: (batch, n_agents, k) each category's value, without gradient
    :param temperature: Softmax temperature T > 0
    :param alive: (batch, n_agents) alive mask, or None
    :return: (n_agents,)
    """
    # the softmax written out: sum_k e_k v_k / sum_k e_k with e = exp(logits / T - max), cheaper than F.softmax at k = 6
    scaled = logits / temperature
    weights = (scaled - scaled.detach().amax(dim=-1, keepdim=True)).exp()
    return masked_mean((weights * values).sum(dim=-1) / weights.sum(dim=-1), alive)


def logit_penalty(
    raw: th.Tensor, coefficient: float, action_mask: th.Tensor | None = None, alive: th.Tensor | None = None
) -> th.Tensor:
    """
    Each agent's ``coefficient`` * mean square of its raw actor outputs, over the minibatch (the samples in which it is
    in the episode) and over its own outputs where agents are padded to one width.

    :param raw: (batch, n_agents, action_dim) raw actor outputs (logits or pre-tanh actions)
    :param coefficient: Penalty weight
    :param action_mask: (n_agents, action_dim) bool, False on agent i's padded outputs, or None
    :param alive: (batch, n_agents) alive mask, or None
    :return: (n_agents,)
    """
    if action_mask is None and alive is None:
        return coefficient * raw.pow(2).mean(dim=(0, 2))
    if action_mask is None:
        square = raw.pow(2).mean(dim=2)  # (batch, n)
    else:  # the mean over agent i's real outputs only
        square = (raw.pow(2) * action_mask).sum(dim=2) / action_mask.sum(dim=1)
    if alive is None:
        return coefficient * square.mean(dim=0)
    return coefficient * masked_mean(square, alive)


def own_move_spread(values: th.Tensor, action_mask: th.Tensor | None = None, alive: th.Tensor | None = None) -> th.Tensor:
    """
    Each agent's own-move spread: max - min over its own categories of a critic's values, averaged over the
    minibatch (the samples in which it is in the episode). How strongly that critic ranks the agent's moves.

    :param values: (batch, n_agents, k) a critic's value of each of agent i's categories, the others held
    :param action_mask: (n_agents, k) bool, False on agent i's padded categories, or None
    :param alive: (batch, n_agents) alive mask, or None
    :return: (n_agents,)
    """
    if action_mask is None:
        spread = values.amax(dim=-1) - values.amin(dim=-1)
    else:
        spread = values.masked_fill(~action_mask, -th.inf).amax(dim=-1) - values.masked_fill(~action_mask, th.inf).amin(dim=-1)
    return masked_mean(spread, alive)


def running_spread(spreads: th.Tensor, batch: th.Tensor, momentum: float) -> th.Tensor:
    """
    The exponential moving average of spreads: ``(1 - momentum) * spreads + momentum * batch``, and ``batch`` itself
    where no estimate is there yet (a spread of 0).

    :param spreads: the running estimates, any shape
    :param batch: this minibatch's spreads, the same shape
    :param momentum: weight of the minibatch, in (0, 1]
    """
    return th.where(spreads > 0, spreads.lerp(batch, momentum), batch)


def scaled_decomposition(
    global_values: th.Tensor, local_values: th.Tensor, local_weight: float, spreads: th.Tensor, floor: float
) -> th.Tensor:
    """
    DE-MADDPG's two critics in units of their own-move spreads: ``Q_g / s_g + local_weight * Q_l / s_l``, per agent.
    Which critic ranks an agent's moves then does not depend on which reward is larger.

    :param global_values: (batch, n_agents, k) the global critic's value of each own category
    :param local_values: (batch, n_agents, k) the local critic's
    :param local_weight: weight of the local term
    :param spreads: (2, n_agents) the global and the local critic's own-move spreads
    :param floor: the smallest spread divided by (a critic that ranks no move yet)
    :return: (batch, n_agents, k)
    """
    scale = spreads.clamp(min=floor)
    return global_values / scale[0, None, :, None] + local_weight * local_values / scale[1, None, :, None]


def q_filtered_cloning(
    logits: th.Tensor, values: th.Tensor, demonstrated: th.Tensor, temperature: float, alive: th.Tensor | None = None
) -> th.Tensor:
    """
    Behaviour cloning filtered by the critic (Nair et al. 2018, "Overcoming Exploration in Reinforcement Learning with
    Demonstrations"): each agent's cross-entropy of its softmax policy to the demonstrated move, averaged over the
    samples where the demonstrated move is worth more than the policy under the objective the actor ascends,
    ``values[a_demo] > E_{a ~ softmax(logits / T)}[values[a]]`` (0 for an agent with no such sample).

    :param logits: (batch, n_agents, k) actor logits, with gradient
    :param values: (batch, n_agents, k) each own category's value under the actor's objective, without gradient
    :param demonstrated: (batch, n_agents, k) the demonstrated moves, one-hot (zeros for an agent not in the episode)
    :param temperature: the softmax temperature T > 0 of the actor's objective
    :param alive: (batch, n_agents) alive mask, or None
    :return: (n_agents,)
    """
    log_p = th.log_softmax(logits / temperature, dim=-1)
    with th.no_grad():
        policy_value = (log_p.exp() * values).sum(dim=-1)
        keep = ((demonstrated * values).sum(dim=-1) > policy_value).to(values.dtype)  # (batch, n)
        if alive is not None:
            keep = keep * alive
    return masked_mean(-(demonstrated * log_p).sum(dim=-1), keep)

"""The agent-batched networks of MADDPG and DE-MADDPG: the actors, the central and local critics, an exported actor."""

import torch as th
from torch import nn

from sb3_demaddpg.common.distributions import gumbel_softmax, onehot_from_logits
from sb3_demaddpg.common.layers import BatchedMLP
from sb3_demaddpg.common.sets import SlotEncoder

#: The logit of a padded category: exp(PADDED_LOGIT / T) is 0 in float32 for any temperature T < 1e7, and its square
#: is finite, so a masked mean of squared logits stays exact
PADDED_LOGIT = -1e9


class MultiAgentActor(nn.Module):
    """
    Decentralised deterministic actors, one per agent (or one shared): agent i's output depends on ``obs[:, i]`` only.

    The raw output is the logits over the k moves (discrete) or the pre-tanh action (continuous).

    :param n_agents: Number of agents
    :param obs_dim: Size of one agent's observation
    :param action_dim: k (discrete) or act_dim (continuous)
    :param net_arch: Hidden layer sizes
    :param activation_fn: Activation function
    :param discrete: Discrete (logits) or continuous (tanh) actions
    :param share_parameters: One network for all agents
    :param encoder: A set encoder of each agent's observation slots before the MLP (None: the MLP on the raw row)
    :param obs_mask: Agents of different sizes padded to one width: (n_agents, obs_dim) bool, False on agent i's
        padded inputs, which are zeroed before its network; None: no padding
    :param action_mask: (n_agents, action_dim) bool, False on agent i's padded outputs: a padded logit is
        ``PADDED_LOGIT`` (never chosen, sampled or weighted), a padded pre-tanh action 0; None: no padding
    """

    optimizer: th.optim.Optimizer
    obs_mask: th.Tensor | None
    action_mask: th.Tensor | None

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        discrete: bool,
        share_parameters: bool = False,
        encoder: SlotEncoder | None = None,
        obs_mask: th.Tensor | None = None,
        action_mask: th.Tensor | None = None,
    ):
        super().__init__()
        self.n_agents = n_agents
        self.discrete = discrete
        self.n_nets = 1 if share_parameters else n_agents
        self.encoder = encoder
        input_dim = obs_dim if encoder is None else encoder.features_dim
        self.mu = BatchedMLP(self.n_nets, input_dim, action_dim, net_arch, activation_fn, obs_mask, action_mask)
        # Not saved with the model: the policy rebuilds them from its spaces
        self.register_buffer("obs_mask", None if obs_mask is None else obs_mask.unsqueeze(1), persistent=False)
        self.register_buffer("action_mask", None if action_mask is None else action_mask, persistent=False)

    def raw(self, obs: th.Tensor) -> th.Tensor:
        """Logits / pre-tanh outputs: (batch, n_agents, obs_dim) -> (batch, n_agents, action_dim)."""
        x = obs.transpose(0, 1)
        if self.obs_mask is not None:
            x = x * self.obs_mask  # (n_agents, 1, obs_dim): a padded input is zero, whatever the row held
        if self.encoder is not None:
            x = self.encoder(x)
        out = self.mu(x).transpose(0, 1)
        if self.action_mask is not None:
            out = out.masked_fill(~self.action_mask, PADDED_LOGIT if self.discrete else 0.0)
        return out

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """Deterministic actions in the buffer's encoding: one-hot (discrete) or in [-1, 1] (continuous)."""
        return self.to_action(self.raw(obs))

    def to_action(self, raw: th.Tensor) -> th.Tensor:
        return onehot_from_logits(raw) if self.discrete else th.tanh(raw)

    def relaxed(self, raw: th.Tensor, temperature: float, hard: bool) -> th.Tensor:
        """Differentiable actions for the actor's update: Gumbel-softmax (discrete) or tanh (continuous)."""
        return gumbel_softmax(raw, temperature, hard) if self.discrete else th.tanh(raw)


class CentralCritics(nn.Module):
    """
    ``n_nets`` centralised critics Q_j(s, a_1..a_n), stacked; input (n_nets, batch, ...).

    :param n_nets: Number of stacked critics (n_agents for MADDPG's per-agent critics, 1 for a global critic)
    :param n_agents: Number of agents
    :param obs_dim: Size of one agent's observation
    :param action_dim: Size of one agent's action row
    :param net_arch: Hidden layer sizes
    :param activation_fn: Activation function
    :param agent_id: Append a one-hot agent id to the input (a critic shared by agents that must be told apart)
    :param obs_mask: Agents padded to one width: (n_agents, obs_dim) bool, False on padded observation entries
        (which are zero); they are left out of the first layer's initialisation. None: no padding
    :param action_mask: (n_agents, action_dim) bool, False on padded action entries (zero); None: no padding
    """

    optimizer: th.optim.Optimizer

    def __init__(
        self,
        n_nets: int,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        agent_id: bool = False,
        obs_mask: th.Tensor | None = None,
        action_mask: th.Tensor | None = None,
    ):
        super().__init__()
        self.n_nets = n_nets
        self.n_agents = n_agents
        self.agent_id = agent_id
        input_dim = n_agents * (obs_dim + action_dim) + (n_agents if agent_id else 0)
        input_mask = None
        if obs_mask is not None or action_mask is not None:
            parts = [
                th.ones(n_agents, obs_dim, dtype=th.bool) if obs_mask is None else obs_mask,
                th.ones(n_agents, action_dim, dtype=th.bool) if action_mask is None else action_mask,
            ]
            ids = [th.ones(n_agents if agent_id else 0, dtype=th.bool)]
            input_mask = th.cat([part.reshape(-1) for part in parts] + ids)  # the joint input's layout
        self.q_net = BatchedMLP(n_nets, input_dim, 1, net_arch, activation_fn, input_mask)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: Joint observation, (k, batch, n_agents, obs_dim); k = number of critic evaluations (1 or n_agents)
        :param actions: Joint actions, (k, batch, n_agents, action_dim), one joint action per evaluation; with
            k = 1 and several critics without agent ids, every critic evaluates the same joint action
        :return: (k, batch), evaluation j by critic j (or by the one shared critic); (n_nets, batch) for one joint
            action evaluated by every critic
        """
        k, batch = actions.shape[0], actions.shape[1]
        if k == 1 and obs.shape[0] == 1 and self.n_nets > 1 and not self.agent_id:
            # One joint input for every critic: the first layer as one broadcast matmul, the input not copied per critic
            first = self.q_net.first_layer
            x = th.cat([obs.reshape(batch, -1), actions.reshape(batch, -1)], dim=-1)  # (batch, joint_dim)
            return self.q_net.forward_hidden(th.matmul(x, first.weight) + first.bias).squeeze(-1)
        x = th.cat([obs.reshape(obs.shape[0], batch, -1).expand(k, -1, -1), actions.reshape(k, batch, -1)], dim=-1)
        if self.agent_id:
            ids = th.eye(self.n_agents, dtype=x.dtype, device=x.device)[:, None, :].expand(k, batch, -1)
            x = th.cat([x, ids], dim=-1)
        return self.q_net(x).squeeze(-1)

    def _first_layer_split(
        self, obs: th.Tensor, actions: th.Tensor, nets: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        The first layer on the replayed joint input, and each agent's block of its action rows.

        :param obs: Joint observation, (batch, n_agents, obs_dim)
        :param actions: Replayed joint actions, (batch, n_agents, action_dim)
        :param nets: Which critic values agent j's action, (n_agents,) int64 (each agent's team critic); None: critic
            j (per-agent critics) or the one critic
        :return: ``[s, a] W + b`` (+ agent j's id row for a shared critic), (n_nets or n_agents, batch, hidden),
            without gradient; and ``W_{a_j}``, the rows critic j multiplies agent j's action with, (n_agents,
            action_dim, hidden)
        """
        batch, n, act_dim = actions.shape
        first = self.q_net.first_layer
        joint_dim = n * (obs.shape[-1] + act_dim)
        with th.no_grad():
            x = th.cat([obs.reshape(batch, -1), actions.reshape(batch, -1)], dim=-1)  # (batch, joint_dim)
            base = th.matmul(x, first.weight[:, :joint_dim]) + first.bias  # (n_nets, batch, hidden)
            if self.agent_id:  # + the id column of agent j, (n, 1, hidden)
                base = base + first.weight[0, joint_dim:].unsqueeze(1)
        # (n_nets, n_agents, act_dim, hidden): the rows of the first layer that multiply agent i's action
        w_act = first.weight[:, joint_dim - n * act_dim : joint_dim].reshape(self.n_nets, n, act_dim, -1)
        if nets is not None:  # agent j's rows of critic nets[j]
            return base[nets], w_act[nets, th.arange(n, device=nets.device)]
        w_own = w_act[0] if self.n_nets == 1 else w_act.diagonal(dim1=0, dim2=1).permute(2, 0, 1)
        return base, w_own

    def forward_own_action_replaced(
        self, obs: th.Tensor, actions: th.Tensor, policy_actions: th.Tensor, nets: th.Tensor | None = None
    ) -> th.Tensor:
        """
        Critic j on the joint action with agent j's own action from its policy, for every agent j at once.

        Equals ``forward`` of the n joint actions whose row j is pi_j(o_j) (up to float rounding), but the first
        layer is linear, so it is computed once on the replayed joint input (no gradient: neither the input
        nor, in the actor's update, the critic needs one) and corrected by agent j's action change only:
        ``h_j = [s, a] W + b + (pi_j(o_j) - a_j) W_{a_j}``. That costs O(n) instead of O(n^2) per sample.

        :param obs: Joint observation, (batch, n_agents, obs_dim)
        :param actions: Replayed joint actions, (batch, n_agents, action_dim)
        :param policy_actions: pi_j(o_j), (batch, n_agents, action_dim)
        :param nets: Agent j valued by critic ``nets[j]`` (its team's), (n_agents,) int64; None: by critic j (or the one)
        :return: (n_agents, batch): Q_j(s, a_1..pi_j(o_j)..a_n), by critic j (or by the one shared critic)
        """
        base, w_own = self._first_layer_split(obs, actions, nets)
        delta = th.bmm((policy_actions - actions).transpose(0, 1), w_own)  # (n, batch, hidden)
        return self.q_net.forward_hidden(base + delta, nets=nets).squeeze(-1)

    @th.no_grad()
    def forward_own_categories(self, obs: th.Tensor, actions: th.Tensor, nets: th.Tensor | None = None) -> th.Tensor:
        """
        Critic j's value of agent j taking each of its ``k`` discrete actions, the other agents' actions kept.

        Equals ``forward_own_action_replaced`` with every one-hot ``e_c`` in agent j's place, one ``c`` at a time, but
        the first layer is computed once per sample: ``h_jc = [s, a] W + b + (e_c - a_j) W_{a_j}``, where ``e_c W_{a_j}``
        is row ``c`` of agent j's action block. No gradient (the values weight the actor's expected objective).

        :param obs: Joint observation, (batch, n_agents, obs_dim)
        :param actions: Joint one-hot actions, (batch, n_agents, k)
        :param nets: Agent j valued by critic ``nets[j]`` (its team's), (n_agents,) int64; None: by critic j (or the one)
        :return: (batch, n_agents, k): entry (b, j, c) = Q_j(s, a_1..e_c..a_n)
        """
        batch, n, k = actions.shape
        base, w_own = self._first_layer_split(obs, actions, nets)  # w_own: (n, k, hidden)
        replayed = th.bmm(actions.transpose(0, 1), w_own)  # (n, batch, hidden): a_j W_{a_j}, taken out again
        h = (base - replayed).unsqueeze(2) + w_own.unsqueeze(1)  # (n, batch, k, hidden)
        values = self.q_net.forward_hidden(h.reshape(n, batch * k, -1), nets=nets)  # (n, batch * k, 1)
        return values.reshape(n, batch, k).transpose(0, 1)


class LocalCritics(nn.Module):
    """
    Per-agent local critics Q_phi_i(o_i, a_i) (DE-MADDPG), ``n_critics`` of them per agent (2: TD3's twin critics).

    :param n_agents: Number of agents
    :param obs_dim: Size of one agent's observation
    :param action_dim: Size of one agent's action row
    :param net_arch: Hidden layer sizes
    :param activation_fn: Activation function
    :param n_critics: Critics per agent
    :param share_parameters: Agents share their local critic(s)
    :param obs_mask: Agents padded to one width (not with ``share_parameters``): (n_agents, obs_dim) bool, False on
        padded observation entries (zero), left out of the first layer's initialisation. None: no padding
    :param action_mask: (n_agents, action_dim) bool, False on padded action entries (zero); None: no padding
    """

    optimizer: th.optim.Optimizer

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        n_critics: int = 1,
        share_parameters: bool = False,
        obs_mask: th.Tensor | None = None,
        action_mask: th.Tensor | None = None,
    ):
        super().__init__()
        self.n_agents = n_agents
        self.n_critics = n_critics
        self.n_agent_nets = 1 if share_parameters else n_agents
        self.n_nets = n_critics * self.n_agent_nets
        input_mask = None
        if obs_mask is not None or action_mask is not None:
            obs_part = th.ones(n_agents, obs_dim, dtype=th.bool) if obs_mask is None else obs_mask
            act_part = th.ones(n_agents, action_dim, dtype=th.bool) if action_mask is None else action_mask
            input_mask = th.cat([obs_part, act_part], dim=1).repeat(n_critics, 1)  # critic-major, as the nets
        self.q_net = BatchedMLP(self.n_nets, obs_dim + action_dim, 1, net_arch, activation_fn, input_mask)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: (batch, n_agents, obs_dim)
        :param actions: (batch, n_agents, action_dim)
        :return: (n_critics, batch, n_agents)
        """
        batch = obs.shape[0]
        x = th.cat([obs, actions], dim=-1).transpose(0, 1)  # (n_agents, batch, obs_dim + action_dim)
        if self.n_agent_nets == 1:
            # shared: fold agents into the batch, (n_critics, n_agents * batch, in)
            x = x.reshape(1, self.n_agents * batch, -1).expand(self.n_critics, -1, -1)
        else:
            # (n_critics * n_agents, batch, in), critic-major
            x = x.repeat(self.n_critics, 1, 1)
        return self.q_net(x).reshape(self.n_critics, self.n_agents, batch).transpose(1, 2)

    @th.no_grad()
    def forward_categories(self, obs: th.Tensor, n_actions: int) -> th.Tensor:
        """
        The first local critic of every agent on each of its ``n_actions`` one-hot actions (no gradient).

        The first layer is linear in the action, so it is computed once per observation and row ``c`` of the
        action block is added for category ``c``: ``h_c = o W_o + b + W_a[c]``.

        :param obs: (batch, n_agents, obs_dim)
        :param n_actions: Number of discrete actions k (the action row is a one-hot of size k)
        :return: (batch, n_agents, k): entry (b, i, c) = Q_phi_i(o_i, e_c)
        """
        batch, n, obs_dim = obs.shape
        first = self.q_net.first_layer
        m = self.n_agent_nets  # the first critic of each agent: nets 0..m-1 (critic-major)
        w_obs, w_act, bias = first.weight[:m, :obs_dim], first.weight[:m, obs_dim:], first.bias[:m]
        if m == 1:
            h_obs = th.matmul(obs.reshape(1, batch * n, obs_dim), w_obs) + bias  # (1, batch * n, hidden)
            h = h_obs.reshape(batch * n, 1, -1) + w_act.reshape(1, n_actions, -1)  # (batch * n, k, hidden)
            values = self.q_net.forward_hidden(h.reshape(1, batch * n * n_actions, -1), n_first=1)
            return values.reshape(batch, n, n_actions)
        h_obs = th.baddbmm(bias, obs.transpose(0, 1), w_obs)  # (n, batch, hidden)
        h = h_obs.unsqueeze(2) + w_act.unsqueeze(1)  # (n, batch, k, hidden)
        values = self.q_net.forward_hidden(h.reshape(m, batch * n_actions, -1), n_first=m)  # (n, batch * k, 1)
        return values.reshape(n, batch, n_actions).transpose(0, 1)


class ExportedActor(nn.Module):
    """
    Agent i's actor alone, self-contained: observation (obs_dim,) or (batch, obs_dim) -> action.

    Discrete: the move index (int64). Continuous: the action in the env's units (through the policy's action chart,
    then rescaled from [-1, 1]).
    """

    low: th.Tensor
    high: th.Tensor

    def __init__(self, net: nn.Module, discrete: bool, low: th.Tensor, high: th.Tensor, chart: nn.Module):
        super().__init__()
        self.net = net
        self.discrete = discrete
        self.chart = chart
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        out = self.net(obs)
        if self.discrete:
            return out.argmax(dim=-1)
        return self.low + 0.5 * (self.chart(th.tanh(out)) + 1.0) * (self.high - self.low)

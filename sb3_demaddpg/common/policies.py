"""Networks shared by MADDPG and DE-MADDPG: the agent-batched actor, critics and the policy base."""

from typing import Any, TypedDict

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_demaddpg.common.buffers import action_dim_per_agent
from sb3_demaddpg.common.charts import ActionChart, IdentityChart, make_chart
from sb3_demaddpg.common.distributions import gumbel_softmax, onehot_from_logits
from sb3_demaddpg.common.layers import BatchedMLP
from sb3_demaddpg.common.sets import (
    CRITIC_ENCODERS,
    SET_ENCODERS,
    CriticEncoder,
    SetCritics,
    SetEncoderKind,
    SetLayout,
    SlotEncoder,
)

#: The logit of a padded category: exp(PADDED_LOGIT / T) is 0 in float32 for any temperature T < 1e7, and its square
#: is finite, so a masked mean of squared logits stays exact
PADDED_LOGIT = -1e9

# Paper, section 5.2: actor and global critic two hidden layers of 64, local critic one of 64, ReLU
DEFAULT_NET_ARCH: dict[str, list[int]] = {"pi": [64, 64], "qf": [64, 64], "local_qf": [64]}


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


def check_joint_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """
    Check the joint-view contract; ``ValueError`` saying what is expected otherwise.

    :param observation_space: must be ``Box(shape=(n_agents, obs_dim))``
    :param action_space: must be ``MultiDiscrete(nvec)`` with ``n_agents`` entries (agent i has ``nvec[i] >= 2``
        moves) or ``Box(shape=(n_agents, act_dim))``, bounded
    """
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 2:
        raise ValueError(
            f"observation_space must be the joint view Box(shape=(n_agents, obs_dim)) (row i = agent i's observation), "
            f"got {observation_space}"
        )
    n_agents = observation_space.shape[0]
    expected = f"MultiDiscrete(nvec) with {n_agents} entries or Box(shape=({n_agents}, act_dim))"
    if isinstance(action_space, spaces.MultiDiscrete):
        nvec = np.asarray(action_space.nvec)
        if nvec.shape != (n_agents,) or np.any(nvec < 2):
            raise ValueError(f"action_space must be {expected}, every agent with k >= 2 moves, got {action_space}")
        if np.any(np.asarray(action_space.start) != 0):
            raise ValueError(f"action_space MultiDiscrete must start at 0, got {action_space}")
    elif isinstance(action_space, spaces.Box):
        if len(action_space.shape) != 2 or action_space.shape[0] != n_agents:
            raise ValueError(f"action_space must be {expected}, got {action_space}")
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError(f"action_space Box must be bounded, got {action_space}")
    else:
        raise ValueError(f"action_space must be {expected}, got {action_space}")


def agent_dims(
    observation_space: spaces.Box,
    action_space: spaces.Space,
    observation_dims: list[int] | None,
    action_dims: list[int] | None,
) -> tuple[tuple[int, ...] | None, tuple[int, ...] | None]:
    """
    Each agent's real observation and action sizes in a padded joint view, checked; ``ValueError`` naming the argument.

    :param observation_space: The joint ``Box(n_agents, obs_dim)``
    :param action_space: The joint ``MultiDiscrete(nvec)`` or ``Box(n_agents, act_dim)``
    :param observation_dims: One int in [1, obs_dim] per agent, or None
    :param action_dims: Box: one int in [1, act_dim] per agent, or None. MultiDiscrete: None or ``nvec``
    :return: ``(observation_dims, action_dims)`` as tuples, None where every agent uses the whole row (discrete:
        the action sizes are ``nvec`` whenever they differ)
    """
    n_agents, obs_dim = int(observation_space.shape[0]), int(observation_space.shape[1])
    width = action_dim_per_agent(action_space)

    def check(name: str, dims: Any, largest: int) -> tuple[int, ...] | None:
        if dims is None:
            return None
        values = list(dims)
        if len(values) != n_agents or not all(
            isinstance(d, int | np.integer) and not isinstance(d, bool) and 1 <= d <= largest for d in values
        ):
            raise ValueError(f"{name} must be {n_agents} ints in [1, {largest}] (one per agent), got {dims!r}")
        return None if all(d == largest for d in values) else tuple(int(d) for d in values)

    obs_dims = check("observation_dims", observation_dims, obs_dim)
    if isinstance(action_space, spaces.MultiDiscrete):
        nvec = tuple(int(k) for k in np.asarray(action_space.nvec))
        if action_dims is not None and tuple(action_dims) != nvec:
            raise ValueError(f"action_dims of a MultiDiscrete action space must be its nvec {list(nvec)}, got {action_dims!r}")
        return obs_dims, None if len(set(nvec)) == 1 else nvec
    return obs_dims, check("action_dims", action_dims, width)


def padding_masks(
    observation_dims: tuple[int, ...] | None, action_dims: tuple[int, ...] | None, obs_dim: int, action_dim: int
) -> tuple[th.Tensor | None, th.Tensor | None]:
    """
    The padding masks of agents of different sizes: ``(n_agents, obs_dim)`` and ``(n_agents, action_dim)`` bool,
    True on agent i's first ``observation_dims[i]`` / ``action_dims[i]`` entries; both None when no agent is padded.
    """
    if observation_dims is None and action_dims is None:
        return None, None
    n = len(observation_dims if observation_dims is not None else action_dims)  # type: ignore[arg-type]
    obs_dims = th.as_tensor(observation_dims if observation_dims is not None else [obs_dim] * n)
    act_dims = th.as_tensor(action_dims if action_dims is not None else [action_dim] * n)
    return th.arange(obs_dim) < obs_dims[:, None], th.arange(action_dim) < act_dims[:, None]


class MultiAgentPolicyKwargs(TypedDict, total=False):
    """The keywords every multi-agent policy takes (documented in :class:`MultiAgentPolicy`), for the subclasses."""

    net_arch: list[int] | dict[str, list[int]] | None
    activation_fn: type[nn.Module]
    optimizer_class: type[th.optim.Optimizer]
    optimizer_kwargs: dict[str, Any] | None
    share_parameters: bool
    action_chart: ActionChart | None
    alive_input: bool
    set_encoder: SetEncoderKind | None
    observation_layout: dict[str, Any] | None
    critic_encoder: CriticEncoder
    set_dim: int
    observation_dims: list[int] | None
    action_dims: list[int] | None


class MultiAgentPolicy(BasePolicy):
    """
    Base of the MADDPG / DE-MADDPG policies: the decentralised actors and their target; subclasses add critics.

    :param observation_space: Joint observation space ``Box(n_agents, obs_dim)``
    :param action_space: ``MultiDiscrete(nvec)`` (agent i has ``nvec[i]`` moves) or ``Box(n_agents, act_dim)``
    :param lr_schedule: Actor learning rate schedule (the algorithm sets the critics' rates)
    :param net_arch: Hidden layers: a list (actor and centralised critics) or a dict with keys among
        ``"pi"`` (actor), ``"qf"`` (centralised / global critic), ``"local_qf"`` (DE-MADDPG's local critic).
        Default (paper, 5.2): ``{"pi": [64, 64], "qf": [64, 64], "local_qf": [64]}``
    :param activation_fn: Activation function
    :param optimizer_class: Optimizer of every network
    :param optimizer_kwargs: Extra optimizer arguments (learning rate excluded)
    :param share_parameters: Homogeneous agents: one network of each kind for all agents
    :param action_chart: Box actions only: None (learn in the env's coordinates) or ``"spherical"`` (the actor and
        critics work with a cartesian vector that is sent as the env's spherical coordinates;
        :mod:`sb3_demaddpg.common.charts`). The algorithms take the chart the env declares where none is given
    :param alive_input: Agents may leave: each agent's block of a centralised critic's input is its observation and
        action zeroed where it is not in the episode, plus its alive bit (the algorithms set it from ``agents_leave``)
    :param set_encoder: None, or a permutation-invariant encoder of each agent's observation slots before its actor's
        MLP: ``"deepsets"`` (mean and max of the present slots' embeddings) or ``"attention"`` (attention pooling queried
        by the agent's own features). It needs ``observation_layout``
    :param observation_layout: How an observation row holds slots: a dict with ``own``, ``slots``, ``slot_dim``,
        ``mask`` (:class:`~sb3_demaddpg.common.sets.SetLayout`). The algorithms take the env's declared
        ``observation_layout`` where a set encoder is asked for and none is given
    :param critic_encoder: ``"mlp"`` (the centralised critics on the concatenated joint input, whose size grows with
        n) or ``"set"`` (order-free critics over the agents' pooled embeddings, :class:`~sb3_demaddpg.common.sets.SetCritics`)
    :param set_dim: Width of the slot encoder's embeddings (a set critic's are the first layer of ``net_arch["qf"]``)
    :param observation_dims: Agents whose observations differ in size, padded to the row's width: agent i's real
        observation is ``row[:observation_dims[i]]`` and the rest is padding (zero, masked out of its networks). None:
        every entry is real. The algorithms take the env's declared ``observation_dims`` where none is given
        (``PettingZooJointEnv`` declares them)
    :param action_dims: Box actions of different dimensions, padded to the row's width: agent i acts with
        ``row[:action_dims[i]]`` (the padded entries are never explored, stored as zeros and sent as zeros); taken from
        the env's declaration like ``observation_dims``. ``MultiDiscrete`` actions are read from ``nvec``
    """

    actor: MultiAgentActor
    actor_target: MultiAgentActor

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        share_parameters: bool = False,
        action_chart: ActionChart | None = None,
        alive_input: bool = False,
        set_encoder: SetEncoderKind | None = None,
        observation_layout: dict[str, Any] | None = None,
        critic_encoder: CriticEncoder = "mlp",
        set_dim: int = 64,
        observation_dims: list[int] | None = None,
        action_dims: list[int] | None = None,
    ):
        check_joint_spaces(observation_space, action_space)
        if set_encoder is not None and set_encoder not in SET_ENCODERS:
            raise ValueError(f"set_encoder must be None or one of {SET_ENCODERS}, got {set_encoder!r}")
        if critic_encoder not in CRITIC_ENCODERS:
            raise ValueError(f"critic_encoder must be one of {CRITIC_ENCODERS}, got {critic_encoder!r}")
        if not isinstance(set_dim, int) or isinstance(set_dim, bool) or set_dim < 1:
            raise ValueError(f"set_dim must be an int >= 1, got {set_dim!r}")
        self.layout: SetLayout | None = None
        if set_encoder is not None:
            if observation_layout is None:
                raise ValueError(
                    "set_encoder needs the observation's layout: policy_kwargs['observation_layout'], or an env that "
                    "declares observation_layout (uav_cluster's faces do)"
                )
            self.layout = SetLayout.parse(observation_layout, int(observation_space.shape[1]))
        chart = make_chart(action_chart, action_space)
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=isinstance(action_space, spaces.Box),
            normalize_images=False,
        )
        self.n_agents = int(observation_space.shape[0])
        self.obs_dim = int(observation_space.shape[1])
        self.discrete = isinstance(action_space, spaces.MultiDiscrete)
        self.agent_action_dim = action_dim_per_agent(action_space)
        self.net_arch = net_arch
        self.arch = self._parse_net_arch(net_arch)
        self.activation_fn = activation_fn
        self.share_parameters = share_parameters
        self.action_chart = action_chart
        self.chart = chart
        self.alive_input = alive_input
        #: Size of one agent's observation block in a centralised critic's input
        self.critic_obs_dim = self.obs_dim + (1 if alive_input else 0)
        self.set_encoder = set_encoder
        self.observation_layout = None if self.layout is None else dict(self.layout._asdict())
        self.critic_encoder = critic_encoder
        self.set_dim = set_dim
        self.observation_dims, self.action_dims = agent_dims(observation_space, action_space, observation_dims, action_dims)
        obs_mask, action_mask = padding_masks(self.observation_dims, self.action_dims, self.obs_dim, self.agent_action_dim)
        #: Whether agents of different sizes are padded to one width (then the masks below are set)
        self.padded = obs_mask is not None or action_mask is not None
        self._obs_mask, self._action_mask = obs_mask, action_mask
        if self.padded and share_parameters:
            raise ValueError(
                f"share_parameters=True needs agents that share their spaces; these differ (observation_dims "
                f"{self.observation_dims}, action_dims {self.action_dims}): use share_parameters=False"
            )
        if self.padded and (set_encoder is not None or critic_encoder != "mlp"):
            raise ValueError(
                "set_encoder and critic_encoder='set' take agents of one kind, exchangeable; these agents' spaces differ "
                f"(observation_dims {self.observation_dims}, action_dims {self.action_dims})"
            )
        self._build(lr_schedule)
        self._mode_modules: tuple[nn.Module, ...] | None = None  # every submodule, for set_training_mode

    @staticmethod
    def _parse_net_arch(net_arch: list[int] | dict[str, list[int]] | None) -> dict[str, list[int]]:
        arch = dict(DEFAULT_NET_ARCH)
        if net_arch is None:
            return arch
        if isinstance(net_arch, list):
            net_arch = {"pi": net_arch, "qf": net_arch}
        unknown = set(net_arch) - set(DEFAULT_NET_ARCH)
        if unknown:
            raise ValueError(f"net_arch has unknown keys {sorted(unknown)}; allowed: {sorted(DEFAULT_NET_ARCH)}")
        arch.update({key: list(value) for key, value in net_arch.items()})
        for key, sizes in arch.items():
            if not all(isinstance(size, int | np.integer) and not isinstance(size, bool) and size >= 1 for size in sizes):
                raise ValueError(f"net_arch[{key!r}] must be a list of hidden layer sizes, ints >= 1, got {sizes!r}")
        return arch

    def make_actor(self) -> MultiAgentActor:
        encoder = None
        if self.set_encoder is not None:
            assert self.layout is not None
            n_nets = 1 if self.share_parameters else self.n_agents
            encoder = SlotEncoder(n_nets, self.layout, self.set_encoder, self.set_dim, self.activation_fn)
        return MultiAgentActor(
            self.n_agents,
            self.obs_dim,
            self.agent_action_dim,
            self.arch["pi"],
            self.activation_fn,
            self.discrete,
            self.share_parameters,
            encoder,
            self._obs_mask,
            self._action_mask,
        ).to(self.device)

    def critic_masks(self) -> dict[str, Any]:
        """
        The padding masks of a centralised critic's agent blocks, ``obs_mask`` (with the alive column where agents
        leave) and ``action_mask``, as ``CentralCritics`` takes them; both None without padding.
        """
        if not self.padded:
            return {"obs_mask": None, "action_mask": None}
        assert self._obs_mask is not None and self._action_mask is not None
        obs_mask = self._obs_mask
        if self.alive_input:
            obs_mask = th.cat([obs_mask, th.ones(self.n_agents, 1, dtype=th.bool)], dim=1)
        return {"obs_mask": obs_mask, "action_mask": self._action_mask}

    def make_set_critic(self, n_nets: int, self_input: bool) -> SetCritics:
        """An order-free critic (``critic_encoder="set"``) with this policy's sizes."""
        return SetCritics(
            n_nets,
            self.obs_dim,
            self.agent_action_dim,
            self.arch["qf"],
            self.activation_fn,
            self_input=self_input,
            alive_column=self.alive_input,
        ).to(self.device)

    @property
    def any_n(self) -> bool:
        """
        Whether the model takes any number of agents: one actor for all (``share_parameters``) and order-free critics
        (``critic_encoder="set"``), so that no network's size depends on n.
        """
        return self.share_parameters and self.critic_encoder == "set"

    def make_optimizer(self, module: nn.Module, lr: float) -> th.optim.Optimizer:
        kwargs = dict(self.optimizer_kwargs)
        unset = not {"foreach", "fused", "differentiable"} & set(kwargs)
        if self.optimizer_class in (th.optim.Adam, th.optim.AdamW) and unset:
            # The fused implementation: the same update (up to float rounding) in one kernel, not a Python loop over
            # parameters; about 0.3 ms less per optimiser step on CPU
            kwargs["fused"] = True
        return self.optimizer_class(module.parameters(), lr=lr, **kwargs)  # type: ignore[call-arg]

    def set_training_mode(self, mode: bool) -> None:
        """
        Put the policy in training or evaluation mode, as ``nn.Module.train`` does, without its recursion through
        ``__setattr__`` (about 0.7 ms here; SB3 switches at every ``collect_rollouts``, ``train`` and ``predict``).
        The submodules are listed once, on the first switch: the policy's networks are fixed at construction.

        :param mode: True for training mode
        """
        if mode == self.training:
            return
        if self._mode_modules is None:
            modules = tuple(self.modules())
            # Modules with their own train() (none of ours) go through nn.Module.train
            self._mode_modules = modules if all(type(m).train is nn.Module.train for m in modules) else ()
        if not self._mode_modules:
            super().set_training_mode(mode)
            return
        for module in self._mode_modules:
            module.__dict__["training"] = mode  # what nn.Module.train does, without __setattr__'s checks

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor()
        self.actor_target = self.make_actor()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.actor_target.requires_grad_(False)
        self.actor.optimizer = self.make_optimizer(self.actor, lr_schedule(1))
        self._build_critics(lr_schedule)

    def _build_critics(self, lr_schedule: Schedule) -> None:
        raise NotImplementedError

    def critic_optimizers(self) -> list[th.optim.Optimizer]:
        """The critics' optimizers (for the critic learning-rate schedule)."""
        raise NotImplementedError

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            {
                "net_arch": self.net_arch,
                "activation_fn": self.activation_fn,
                "optimizer_class": self.optimizer_class,
                "optimizer_kwargs": self.optimizer_kwargs,
                "share_parameters": self.share_parameters,
                "action_chart": self.action_chart,
                "alive_input": self.alive_input,
                "set_encoder": self.set_encoder,
                "observation_layout": self.observation_layout,
                "critic_encoder": self.critic_encoder,
                "set_dim": self.set_dim,
                "observation_dims": None if self.observation_dims is None else list(self.observation_dims),
                "action_dims": None if self.action_dims is None else list(self.action_dims),
                "lr_schedule": self._dummy_schedule,
            }
        )
        return data

    def forward(self, obs: th.Tensor, deterministic: bool = True) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        SB3's ``predict``, refusing an observation that is not finite (a NaN would give every agent some action).

        A model that takes any number of agents (:attr:`any_n`) also predicts on an observation of another n,
        ``(n, obs_dim)`` or ``(batch, n, obs_dim)``; any other model refuses one with a ``ValueError`` that says why.
        """
        if isinstance(observation, np.ndarray) and not np.isfinite(observation).all():
            bad = np.argwhere(~np.isfinite(observation))[0].tolist()
            raise ValueError(f"observation must be finite; it holds {observation[tuple(bad)]} at index {bad}")
        if (
            isinstance(observation, np.ndarray)
            and observation.ndim in (2, 3)
            and observation.shape[-1] == self.obs_dim
            and observation.shape[-2] != self.n_agents
        ):
            return self._predict_any_n(observation), state
        return super().predict(observation, state, episode_start, deterministic)

    def check_other_n(self, n: int) -> None:
        """
        A ``ValueError`` that says why this model cannot act for ``n`` agents, unless it takes any number (:attr:`any_n`).

        :param n: the number of agents of an observation or of an env
        """
        if not self.share_parameters:
            raise ValueError(
                f"this model has one actor per agent (share_parameters=False), built for n_agents={self.n_agents}; an "
                f"observation of {n} agents needs a model with share_parameters=True and critic_encoder='set'"
            )
        if not self.any_n:
            raise ValueError(
                f"this model's critics take the joint input of n_agents={self.n_agents} (critic_encoder="
                f"{self.critic_encoder!r}); an observation of {n} agents needs policy_kwargs critic_encoder='set'"
            )

    def _predict_any_n(self, observation: np.ndarray) -> np.ndarray:
        """Actions for an observation of ``n != n_agents`` agents, (n, obs_dim) or (batch, n, obs_dim)."""
        n = observation.shape[-2]
        self.check_other_n(n)
        if not self.discrete:
            assert isinstance(self.action_space, spaces.Box)
            low, high = self.action_space.low, self.action_space.high
            if not (np.all(low == low[0]) and np.all(high == high[0])):
                raise ValueError("the agents' action bounds differ, so an observation of another n has no action space")
        self.set_training_mode(False)
        obs = th.as_tensor(observation.reshape(-1, n, self.obs_dim), device=self.device)
        with th.no_grad():
            actions = self._predict(obs).cpu().numpy()
        if not self.discrete:
            low, high = self.action_space.low[0], self.action_space.high[0]  # type: ignore[attr-defined]
            actions = low + 0.5 * (actions + 1.0) * (high - low)
        return actions.reshape(observation.shape[:-1] + actions.shape[2:])

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        # Decentralised: agent i's action from row i only. Always deterministic (exploration is the algorithm's).
        latent = self.latent_actions(observation)
        return latent if self.discrete else self.chart(latent)

    def latent_actions(self, observation: PyTorchObs) -> th.Tensor:
        """
        The actors' deterministic actions as the buffer and the critics know them: the move index (batch, n_agents),
        or the action in [-1, 1] of the action chart (batch, n_agents, act_dim).
        """
        assert isinstance(observation, th.Tensor)
        raw = self.actor.raw(observation.float())  # (batch, n_agents, action_dim)
        return raw.argmax(dim=-1) if self.discrete else th.tanh(raw)

    def export_actor(self, agent: int) -> th.jit.ScriptModule:
        """
        Agent ``agent``'s actor as a self-contained TorchScript module for the UAV's control module.

        It maps the agent's observation, (obs_dim,) or (batch, obs_dim) float32, to its action: the move index
        (int64) for discrete actions, the action in the env's units for a Box. Agents padded to one width get their
        own sizes: agent i's observation (``observation_dims[i]``,) and its ``nvec[i]`` moves or ``action_dims[i]``
        action entries. It needs neither SB3 nor this package:
        ``torch.jit.load(path)`` after ``module.save(path)``.

        :param agent: Agent index in [0, n_agents)
        """
        if not 0 <= agent < self.n_agents:
            raise ValueError(f"agent must be in [0, {self.n_agents}), got {agent}")
        index = 0 if self.share_parameters else agent
        # Agent i's own sizes: its real inputs and outputs (padded ones have zero weights and are cut off)
        obs_dim = None if self.observation_dims is None else self.observation_dims[agent]
        action_dim = self.agent_action_dim if self.action_dims is None else self.action_dims[agent]
        net: nn.Module = self.actor.mu.extract_net(index, input_dim=obs_dim, output_dim=action_dim)
        if self.actor.encoder is not None:
            net = nn.Sequential(self.actor.encoder.export(index), net)
        net = net.cpu().eval().requires_grad_(False)
        if self.discrete:
            low = high = th.zeros(action_dim)
        else:
            assert isinstance(self.action_space, spaces.Box)
            low = th.as_tensor(self.action_space.low[agent, :action_dim], dtype=th.float32)
            high = th.as_tensor(self.action_space.high[agent, :action_dim], dtype=th.float32)
        chart = IdentityChart() if self.discrete else type(self.chart)()
        return th.jit.script(ExportedActor(net, self.discrete, low, high, chart))

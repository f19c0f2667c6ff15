"""
Permutation-invariant networks: an encoder of an agent's neighbour slots for the actors, and order-free critics over
the set of agents that do not depend on their number.

An agent's observation is a set where the env lays it out so (``SetLayout``): its own features, then K slots of
``slot_dim`` features each, then one presence flag per slot. ``SlotEncoder`` embeds every slot with one small MLP and
pools the present ones, so the actor's output does not depend on the slots' order, nor on what an empty slot holds.
``SetCritics`` embeds each agent's (observation, action) with one MLP and pools the embeddings of the agents in the
episode, so a critic is invariant to the agents' order and has no input whose size grows with n.
"""

from __future__ import annotations

import math
from typing import Any, Literal, NamedTuple

import torch as th
from torch import nn

from sb3_demaddpg.common.layers import BatchedMLP

SetEncoderKind = Literal["deepsets", "attention"]
SET_ENCODERS: tuple[str, ...] = ("deepsets", "attention")
CriticEncoder = Literal["mlp", "set"]
CRITIC_ENCODERS: tuple[str, ...] = ("mlp", "set")


class SetLayout(NamedTuple):
    """
    An agent's observation row as a set: ``own`` features, then ``slots`` slots of ``slot_dim`` features, then one
    presence flag per slot where ``mask`` (every slot is present otherwise).
    """

    own: int
    slots: int
    slot_dim: int
    mask: bool

    @property
    def size(self) -> int:
        return self.own + self.slots * self.slot_dim + (self.slots if self.mask else 0)

    @classmethod
    def parse(cls, layout: Any, obs_dim: int) -> SetLayout:
        """
        A layout from a dict or an object with the attributes ``own``, ``slots``, ``slot_dim``, ``mask`` (as
        ``uav_cluster``'s ``ObservationLayout``), checked against the observation.

        :param layout: The declaration
        :param obs_dim: Size of one agent's observation row
        :raises ValueError: a field missing or not an int, no slots (a flat observation), or a size that is not ``obs_dim``
        """
        fields = {}
        for name in cls._fields:
            value = layout.get(name) if isinstance(layout, dict) else getattr(layout, name, None)
            if value is None:
                raise ValueError(f"observation_layout lacks {name!r}: it needs own, slots, slot_dim and mask, got {layout!r}")
            fields[name] = value
        for name in ("own", "slots", "slot_dim"):
            if not isinstance(fields[name], int) or isinstance(fields[name], bool) or fields[name] < 0:
                raise ValueError(f"observation_layout[{name!r}] must be an int >= 0, got {fields[name]!r}")
        parsed = cls(fields["own"], fields["slots"], fields["slot_dim"], bool(fields["mask"]))
        if parsed.slots == 0 or parsed.slot_dim == 0:
            raise ValueError(
                f"a set encoder needs an observation that holds slots, but its layout {dict(parsed._asdict())} is a flat "
                "vector (e.g. UAVCluster-v0's own position); use a task with neighbour sensing (observation='neighbours')"
            )
        if parsed.size != obs_dim:
            raise ValueError(f"observation_layout {dict(parsed._asdict())} has size {parsed.size}, the observation {obs_dim}")
        return parsed


def pool_slots(own: th.Tensor, embedded: th.Tensor, present: th.Tensor, query: th.Tensor | None) -> th.Tensor:
    """
    The pooled features of a set of slots.

    Deep sets (``query`` None): the agent's own features, the mean and the max of the present slots' embeddings, and the
    fraction of slots present. Attention: the own features, the present slots' embeddings weighted by a softmax of their
    dot product with ``query`` (scaled by 1 / sqrt(hidden)), and the fraction present. A set without a present slot
    pools to zeros.

    :param own: (..., own)
    :param embedded: (..., K, hidden)
    :param present: (..., K), 1. where a slot holds an element
    :param query: (..., hidden) or None
    :return: (..., own + 2 * hidden + 1) for deep sets, (..., own + hidden + 1) for attention
    """
    count = present.sum(dim=-1, keepdim=True)
    some = count > 0
    absent = (present == 0).unsqueeze(-1)
    lowest = -1e9  # below any embedding; a finite value keeps the softmax and the max free of NaN in every gradient
    if query is None:
        mean = (present.unsqueeze(-1) * embedded).sum(dim=-2) / count.clamp(min=1.0)
        # an absent slot pushed below every embedding by one broadcast add: a present slot's value is unchanged, and
        # neither the forward nor the backward pass copies the embeddings into a filled tensor first
        top = (embedded + absent.to(embedded.dtype) * lowest).amax(dim=-2)
        pooled = th.cat([mean, th.where(some, top, th.zeros_like(top))], dim=-1)
    else:
        scores = (embedded * query.unsqueeze(-2)).sum(dim=-1) / math.sqrt(embedded.shape[-1])
        weights = th.softmax(scores.masked_fill(absent.squeeze(-1), lowest), dim=-1)
        weights = th.where(some, weights, th.zeros_like(weights))
        pooled = (weights.unsqueeze(-1) * embedded).sum(dim=-2)
    return th.cat([own, pooled, count / present.shape[-1]], dim=-1)


def split_slots(x: th.Tensor, own: int, slots: int, slot_dim: int, mask: bool) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """Own features (..., own), slots (..., K, slot_dim) and presence flags (..., K) of observation rows (..., size)."""
    start = own + slots * slot_dim
    lead = list(x.shape[:-1])  # list concatenation rather than unpacking, which TorchScript lacks
    slot_features = x[..., own:start].reshape(lead + [slots, slot_dim])  # noqa: RUF005
    present = x[..., start : start + slots] if mask else th.ones(lead + [slots], dtype=x.dtype, device=x.device)  # noqa: RUF005
    return x[..., :own], slot_features, present


class SlotEncoder(nn.Module):
    """
    ``n_nets`` encoders of an agent's slots, stacked: ``(n_nets or k, batch, obs_dim) -> (n_nets or k, batch,
    features_dim)``, invariant to the slots' order and blind to what an empty slot holds.

    :param n_nets: Stacked encoders (one per agent, or 1 shared)
    :param layout: The observation's layout
    :param kind: ``"deepsets"`` (mean and max pooling) or ``"attention"`` (attention pooling, queried by the own part)
    :param hidden: Size of a slot's embedding
    :param activation_fn: Activation of the slot MLP
    """

    def __init__(self, n_nets: int, layout: SetLayout, kind: SetEncoderKind, hidden: int, activation_fn: type[nn.Module]):
        super().__init__()
        if kind not in SET_ENCODERS:
            raise ValueError(f"set_encoder must be None or one of {SET_ENCODERS}, got {kind!r}")
        self.layout = layout
        self.kind = kind
        self.embed = BatchedMLP(n_nets, layout.slot_dim, hidden, [hidden], activation_fn)
        self.query = BatchedMLP(n_nets, layout.own, hidden, [], activation_fn) if kind == "attention" else None
        self.features_dim = layout.own + (2 * hidden if kind == "deepsets" else hidden) + 1

    def forward(self, x: th.Tensor) -> th.Tensor:
        lay = self.layout
        k, batch = x.shape[0], x.shape[1]
        own, slots, present = split_slots(x, lay.own, lay.slots, lay.slot_dim, lay.mask)
        embedded = self.embed(slots.reshape(k, batch * lay.slots, lay.slot_dim)).reshape(k, batch, lay.slots, -1)
        query = None if self.query is None else self.query(own)
        return pool_slots(own, embedded, present, query)

    def export(self, index: int) -> ExportedSlotEncoder:
        """Encoder ``index`` alone, self-contained (plain ``nn.Linear`` layers), for ``export_actor``."""
        query = None if self.query is None else self.query.extract_net(index)
        return ExportedSlotEncoder(self.layout, self.embed.extract_net(index), query)


class ExportedSlotEncoder(nn.Module):
    """One agent's slot encoder as a self-contained module: ``(..., obs_dim) -> (..., features_dim)``; TorchScript-able."""

    def __init__(self, layout: SetLayout, embed: nn.Sequential, query: nn.Sequential | None):
        super().__init__()
        self.own, self.slots, self.slot_dim, self.mask = layout.own, layout.slots, layout.slot_dim, layout.mask
        self.embed = embed
        self.has_query = query is not None
        self.query = query if query is not None else nn.Identity()

    def forward(self, obs: th.Tensor) -> th.Tensor:
        own, slots, present = split_slots(obs, self.own, self.slots, self.slot_dim, self.mask)
        query: th.Tensor | None = None
        if self.has_query:
            query = self.query(own)
        return pool_slots(own, self.embed(slots), present, query)


def _own(embedded: th.Tensor) -> th.Tensor:
    """
    Agent j's embedding in evaluation j, (n, batch, hidden), from (1, batch, n, hidden) (one joint input, one shared
    critic) or (n, batch, n, hidden) (critic j, or joint action j).
    """
    if embedded.shape[0] == 1:
        return embedded[0].transpose(0, 1)
    return embedded.diagonal(dim1=0, dim2=2).permute(2, 0, 1)


class SetCritics(nn.Module):
    """
    ``n_nets`` order-free critics over the agents, stacked, with the interface of ``CentralCritics``.

    Each agent's token ``[o_j, a_j]`` is embedded by the first layer of ``net_arch`` and its activation. The
    embeddings of the agents in the episode are averaged, and the pool, with log(1 + their number), is the critic's
    view of the team. With ``self_input`` (MADDPG's Q_j), critic j also gets agent j's own embedding, so that a
    shared critic knows whose value it gives at any n; without it (DE-MADDPG's global critic) the value is of the
    team alone. An agent that has left is dropped from the pool, not fed as zeros. No input's size depends on n, so
    a critic shared by all agents (``n_nets == 1``) takes any number of them.

    :param n_nets: Stacked critics (n_agents for per-agent critics, 1 for a shared or global critic)
    :param obs_dim: Size of one agent's observation
    :param action_dim: Size of one agent's action row
    :param net_arch: Hidden layers: the first embeds each token, the others are the value MLP's on the pooled features
        (the same depth as an MLP critic of this ``net_arch``)
    :param activation_fn: Activation function
    :param self_input: Critic j also gets agent j's embedding
    :param alive_column: The observation rows end in the agent's alive bit (``_critic_view``): read it as the mask
    """

    optimizer: th.optim.Optimizer

    def __init__(
        self,
        n_nets: int,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        self_input: bool,
        alive_column: bool = False,
    ):
        super().__init__()
        if len(net_arch) == 0:
            raise ValueError("a set critic needs at least one hidden layer (net_arch['qf']), its token embedding")
        self.n_nets = n_nets
        self.self_input = self_input
        self.alive_column = alive_column
        width = net_arch[0]
        # The first layer embeds each token, as an MLP critic's first layer takes each agent's block; the rest is the value
        self.embed = nn.Sequential(BatchedMLP(n_nets, obs_dim + action_dim, width, [], activation_fn), activation_fn())
        self.value = BatchedMLP(n_nets, width * (2 if self_input else 1) + 1, 1, net_arch[1:], activation_fn)

    def _tokens(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """Tokens [o_j, a_j] (..., n, obs_dim + action_dim) and the alive mask (..., n) of the (critic-view) inputs."""
        if self.alive_column:
            alive, obs = obs[..., -1], obs[..., :-1]
        else:
            alive = th.ones(obs.shape[:-1], dtype=obs.dtype, device=obs.device)
        obs = obs.expand(actions.shape[:-1] + obs.shape[-1:])
        return th.cat([obs, actions], dim=-1), alive.expand(actions.shape[:-1])

    def _embed(self, tokens: th.Tensor) -> th.Tensor:
        """(m, batch, n, in) -> (max(m, n_nets), batch, n, hidden): token embeddings by every critic's MLP."""
        m, batch, n = tokens.shape[:3]
        flat = tokens.reshape(m, batch * n, -1)
        if self.n_nets > 1 and m == 1:
            flat = flat.expand(self.n_nets, -1, -1)
        return self.embed(flat).reshape(flat.shape[0], batch, n, -1)

    def _values(self, pooled: th.Tensor, count: th.Tensor, own: th.Tensor | None) -> th.Tensor:
        """The value MLP on [pool, (own embedding), log(1 + count)]: (k, batch, .) -> (k, batch)."""
        count = th.log1p(count).expand((*pooled.shape[:-1], 1))
        parts = [pooled, own, count] if own is not None else [pooled, count]
        return self.value(th.cat(parts, dim=-1)).squeeze(-1)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: (1 or k, batch, n, obs_dim (+ 1))
        :param actions: (k, batch, n, action_dim), one joint action per evaluation
        :return: (evaluations, batch): with ``self_input``, evaluation j is agent j's (critic j, or the shared critic
            as agent j) on joint action j (or on the one joint action, k = 1); without, one per joint action (or one
            per critic on the one joint action)
        """
        tokens, alive = self._tokens(obs, actions)  # (k, batch, n, .), (k, batch, n)
        embedded = self._embed(tokens)  # (m, batch, n, hidden), m = k or n_nets
        count = alive.sum(dim=-1, keepdim=True)  # (k, batch, 1)
        pooled = (alive.unsqueeze(-1) * embedded).sum(dim=2) / count.clamp(min=1.0)  # (m, batch, hidden)
        if not self.self_input:
            return self._values(pooled, count, None)
        own = _own(embedded)
        return self._values(pooled.expand_as(own), count, own)

    def _replaced(self, obs: th.Tensor, actions: th.Tensor, own_embedded: th.Tensor) -> th.Tensor:
        """
        The values with agent j's embedding replaced by ``own_embedded`` in evaluation j, in O(n) rather than O(n^2)
        per sample: the pool is corrected by agent j's change only, and the value's first layer, which is linear, is
        split so that the replayed part is computed once. With W = [W_pool; W_own; w_count]:
        ``h_j = ((S - a_j E_j) / c) W_pool + log(1 + c) w_count + b + E'_j (a_j / c W_pool + W_own)``, S the sum of the
        replayed embeddings of the agents in the episode, c their number, a_j agent j's alive bit.

        :param obs: (batch, n, obs_dim (+ 1))
        :param actions: Replayed joint actions, (batch, n, action_dim)
        :param own_embedded: (n, batch, width), or (n, batch, k, width): agent j's new embedding(s) in evaluation j
        :return: (n, batch) or (n, batch, k)
        """
        tokens, alive = self._tokens(obs[None], actions[None])
        first = self.value.first_layer
        width = own_embedded.shape[-1]
        w_pool, w_count = first.weight[:, :width], first.weight[:, -1:]  # (n_nets, width, out), (n_nets, 1, out)
        alive_j = alive[0].T.unsqueeze(-1)  # (n, batch, 1)
        count = alive[0].sum(dim=-1).reshape(1, -1, 1)  # (1, batch, 1)
        scale = alive_j / count.clamp(min=1.0)  # (n, batch, 1)
        with th.no_grad():
            embedded = self._embed(tokens)  # (1 or n_nets, batch, n, width)
            total = (alive.unsqueeze(-1) * embedded).sum(dim=2)  # (1 or n, batch, width)
            pooled = total / count.clamp(min=1.0) - scale * _own(embedded)  # the pool without agent j's share
            base = th.matmul(pooled, w_pool) + th.matmul(th.log1p(count), w_count) + first.bias  # (n, batch, out)
        extra = own_embedded.dim() - 3  # the category dimension, if any, between the batch and the embedding
        rows = own_embedded.reshape(own_embedded.shape[0], -1, width)  # (n, batch * k, width)
        h = th.matmul(rows, w_pool).reshape((*own_embedded.shape[:-1], -1))
        h = h * scale.reshape((*scale.shape[:2], *((1,) * extra), 1))
        if self.self_input:
            h = h + th.matmul(rows, first.weight[:, width : 2 * width]).reshape(h.shape)
        h = h + base.reshape((*base.shape[:2], *((1,) * extra), base.shape[-1]))
        values = self.value.forward_hidden(h.reshape(h.shape[0], -1, h.shape[-1]))  # (n, batch * k, 1)
        return values.reshape(h.shape[:-1])

    def _own_embeddings(self, tokens: th.Tensor) -> th.Tensor:
        """Agent j's tokens (n, batch, ..., in) embedded by critic j (or the shared one): (n, batch, ..., hidden)."""
        flat = tokens.reshape(tokens.shape[0], -1, tokens.shape[-1])
        return self.embed(flat).reshape((*tokens.shape[:-1], -1))

    def forward_own_action_replaced(
        self, obs: th.Tensor, actions: th.Tensor, policy_actions: th.Tensor, nets: th.Tensor | None = None
    ) -> th.Tensor:
        """
        Evaluation j with agent j's own action from its policy, for every agent j at once (as
        ``CentralCritics.forward_own_action_replaced``); differentiable in ``policy_actions``.

        :param obs: (batch, n, obs_dim (+ 1))
        :param actions: Replayed joint actions, (batch, n, action_dim)
        :param policy_actions: (batch, n, action_dim)
        :param nets: Must be None: set critics serve one team
        :return: (n, batch)
        """
        _one_team(nets)
        tokens, _ = self._tokens(obs, policy_actions)
        return self._replaced(obs, actions, self._own_embeddings(tokens.transpose(0, 1)))

    @th.no_grad()
    def forward_own_categories(self, obs: th.Tensor, actions: th.Tensor, nets: th.Tensor | None = None) -> th.Tensor:
        """
        Evaluation j with each of agent j's ``k`` one-hot actions, the others' kept (as
        ``CentralCritics.forward_own_categories``).

        :param obs: (batch, n, obs_dim (+ 1))
        :param actions: Joint one-hot actions, (batch, n, k)
        :param nets: Must be None: set critics serve one team
        :return: (batch, n, k)
        """
        _one_team(nets)
        batch, n, k = actions.shape
        categories = th.eye(k, dtype=actions.dtype, device=actions.device).expand(batch, n, k, k)
        tokens, _ = self._tokens(obs.unsqueeze(2), categories)  # (batch, n, k, in)
        values = self._replaced(obs, actions, self._own_embeddings(tokens.transpose(0, 1)))  # (n, batch, k)
        return values.transpose(0, 1)


def _one_team(nets: th.Tensor | None) -> None:
    if nets is not None:
        raise ValueError("set critics serve one team of agents; per-team critics need critic_encoder='mlp'")

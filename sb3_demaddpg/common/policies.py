"""The policy base of MADDPG and DE-MADDPG: it builds the agent-batched networks of :mod:`~sb3_demaddpg.common.networks`."""

from collections.abc import Callable
from typing import Any, TypedDict, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_demaddpg.common.charts import ActionChart, IdentityChart, make_chart
from sb3_demaddpg.common.networks import PADDED_LOGIT, CentralCritics, ExportedActor, LocalCritics, MultiAgentActor
from sb3_demaddpg.common.sets import (
    CRITIC_ENCODERS,
    SET_ENCODERS,
    CriticEncoder,
    SetCritics,
    SetEncoderKind,
    SetLayout,
    SlotEncoder,
)
from sb3_demaddpg.common.spaces import action_dim_per_agent, agent_dims, check_joint_spaces, padding_masks

__all__ = [
    "DEFAULT_NET_ARCH",
    "PADDED_LOGIT",
    "CentralCritics",
    "ExportedActor",
    "LocalCritics",
    "MultiAgentActor",
    "MultiAgentPolicy",
    "MultiAgentPolicyKwargs",
    "agent_dims",
    "check_joint_spaces",
    "padding_masks",
]

# Paper, section 5.2: actor and global critic two hidden layers of 64, local critic one of 64, ReLU
DEFAULT_NET_ARCH: dict[str, list[int]] = {"pi": [64, 64], "qf": [64, 64], "local_qf": [64]}

Net = TypeVar("Net", bound=nn.Module)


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
        self.actor, self.actor_target = self.trained_pair(self.make_actor, lr_schedule(1))
        self._build_critics(lr_schedule)

    def trained_pair(self, make: Callable[[], Net], lr: float) -> tuple[Net, Net]:
        """
        A network with its optimiser, and its target: a second one built the same way, holding the first's weights,
        without gradients.

        :param make: builds one network (each call draws its own initial weights)
        :param lr: the optimiser's learning rate
        """
        online, target = make(), make()
        target.load_state_dict(online.state_dict())
        target.requires_grad_(False)
        # nn.Module's __setattr__ is typed for tensors and modules; every network class declares its ``optimizer``
        online.optimizer = self.make_optimizer(online, lr)  # type: ignore[assignment]
        return online, target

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

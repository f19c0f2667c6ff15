"""The base of MADDPG and DE-MADDPG: joint-view spaces, exploration, the replay buffer, and every shared hyperparameter."""

import copy
import io
import json
import pathlib
import re
import sys
import warnings
import zipfile
from collections import deque
from typing import Any, ClassVar, Literal, TypedDict, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.noise import ActionNoise, VectorizedActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import open_path
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, safe_mean, update_learning_rate
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from torch import nn

from sb3_demaddpg.common.buffers import ALIVE_KEY, MultiAgentReplayBuffer, MultiAgentReplayBufferSamples, alive_from_infos
from sb3_demaddpg.common.charts import chart_actions, declared_action_chart
from sb3_demaddpg.common.layers import clip_grad_norm_per_net
from sb3_demaddpg.common.losses import agent_total, expected_objective, logit_penalty, q_filtered_cloning
from sb3_demaddpg.common.networks import MultiAgentActor
from sb3_demaddpg.common.policies import MultiAgentPolicy
from sb3_demaddpg.common.sets import SetLayout
from sb3_demaddpg.common.spaces import agent_dims, check_joint_spaces, other_n_agents, padding_masks
from sb3_demaddpg.common.utils import check_range, declared_episode_flags, env_declaration

if sys.version_info >= (3, 11):
    from typing import NotRequired
else:  # pragma: no cover
    from typing_extensions import NotRequired

DiscreteGradient = Literal["gumbel", "expected"]

SelfMultiAgentOffPolicyAlgorithm = TypeVar("SelfMultiAgentOffPolicyAlgorithm", bound="MultiAgentOffPolicyAlgorithm")


class MultiAgentKwargs(TypedDict):
    """The shared hyperparameters as keywords (documented in ``MultiAgentOffPolicyAlgorithm``), for the subclasses."""

    learning_rate: NotRequired[float | Schedule]
    critic_learning_rate: NotRequired[float | Schedule]
    buffer_size: NotRequired[int]
    learning_starts: NotRequired[int]
    batch_size: NotRequired[int]
    tau: NotRequired[float]
    gamma: NotRequired[float]
    train_freq: NotRequired[int | tuple[int, str]]
    gradient_steps: NotRequired[int]
    n_steps: NotRequired[int]
    exploration_noise: NotRequired[float]
    action_noise: NotRequired[ActionNoise | None]
    gumbel_temperature: NotRequired[float]
    straight_through: NotRequired[bool]
    discrete_gradient: NotRequired[DiscreteGradient]
    logit_reg: NotRequired[float]
    max_grad_norm: NotRequired[float | None]
    share_parameters: NotRequired[bool]
    agents_leave: NotRequired[bool | None]
    replay_buffer_class: NotRequired[type[MultiAgentReplayBuffer] | None]
    replay_buffer_kwargs: NotRequired[dict[str, Any] | None]
    demonstrations: NotRequired[MultiAgentReplayBuffer | None]
    bc_weight: NotRequired[float]
    policy_kwargs: NotRequired[dict[str, Any] | None]
    stats_window_size: NotRequired[int]
    tensorboard_log: NotRequired[str | None]
    verbose: NotRequired[int]
    seed: NotRequired[int | None]
    device: NotRequired[th.device | str]


def _check_arguments(
    tau: float, gamma: float, exploration_noise: float, gumbel_temperature: float, logit_reg: float,
    max_grad_norm: float | None, batch_size: int, buffer_size: int, learning_starts: int, discrete_gradient: str,
    agents_leave: bool | None, replay_buffer_class: type[MultiAgentReplayBuffer] | None, n_steps: int = 1,
) -> None:  # fmt: skip
    """A ``ValueError`` naming the first of the shared hyperparameters out of its range."""
    check_range("tau", tau, 0.0, 1.0, low_open=True)
    check_range("gamma", gamma, 0.0, 1.0)
    check_range("exploration_noise", exploration_noise, 0.0, float("inf"))
    check_range("gumbel_temperature", gumbel_temperature, 0.0, float("inf"), low_open=True)
    check_range("logit_reg", logit_reg, 0.0, float("inf"))
    if max_grad_norm is not None:
        check_range("max_grad_norm", max_grad_norm, 0.0, float("inf"), low_open=True)
    for name, value in (("batch_size", batch_size), ("buffer_size", buffer_size)):
        if not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    if not isinstance(n_steps, int | np.integer) or isinstance(n_steps, bool) or n_steps < 1:
        raise ValueError(f"n_steps must be an int >= 1 (1: one-step returns), got {n_steps!r}")
    if not isinstance(learning_starts, int | np.integer) or learning_starts < 0:
        raise ValueError(f"learning_starts must be an int >= 0, got {learning_starts!r}")
    if discrete_gradient not in ("gumbel", "expected"):
        raise ValueError(f"discrete_gradient must be 'gumbel' or 'expected', got {discrete_gradient!r}")
    if agents_leave is not None and not isinstance(agents_leave, bool):
        raise ValueError(f"agents_leave must be None (as the env declares) or a bool, got {agents_leave!r}")
    if replay_buffer_class is not None and not issubclass(replay_buffer_class, MultiAgentReplayBuffer):
        raise ValueError(f"replay_buffer_class must be a MultiAgentReplayBuffer subclass, got {replay_buffer_class}")


class MultiAgentOffPolicyAlgorithm(OffPolicyAlgorithm):
    """
    The base of the multi-agent deterministic actor-critics (MADDPG, DE-MADDPG) on joint-view envs.

    A joint-view env has the observation space ``Box(shape=(n_agents, obs_dim))`` (row i: agent i's observation) and
    the action space ``MultiDiscrete(nvec)`` (agent i has ``nvec[i]`` moves) or ``Box(shape=(n_agents, act_dim))``; its
    reward is the team total, and ``info["local_rewards"]`` (n_agents,) / ``info["global_reward"]`` carry the
    decomposition.

    Agents of different sizes (an env that declares ``observation_dims`` / ``action_dims``, as ``PettingZooJointEnv``)
    are padded to the row's width and the padding is masked out of every network, every exploration step and the
    buffer (``MultiAgentPolicy``). Agents in several teams (an env that declares ``agent_teams``, with
    ``info["team_rewards"]`` (n_teams,) each team's global reward) are learnt per team by each algorithm. A model
    records its agents' names and teams, and refuses an env with others.

    Exploration: discrete actions are epsilon-greedy (``exploration_noise`` is epsilon, per agent and step) and stored
    one-hot; the actor's update differentiates through a (straight-through) Gumbel-softmax. Continuous actions get
    Gaussian noise of std ``exploration_noise`` on the [-1, 1] scale, or the ``action_noise`` given. Before
    ``learning_starts`` steps, actions are uniform. Continuous actions are learnt, explored and stored in the policy's
    action chart (``policy_kwargs["action_chart"]``; by default the one the env declares, :mod:`~sb3_demaddpg.common.charts`)
    and sent to the env in its own coordinates.

    The update ratio: ``gradient_steps`` updates every ``train_freq`` vectorised steps, i.e. with ``n_envs`` envs
    one update per ``train_freq * n_envs / gradient_steps`` transitions (defaults: one per ``2 * n_envs``).

    Agents that leave (``agents_leave``): the alive masks at s and s' are stored with each transition (s' from
    ``info["alive"]``, s from the previous step's, or the reset's ``info["alive"]`` where the env gives one). Agent i's
    transition in which it leaves is kept with ``done_i = 1`` (its reward counts, nothing is bootstrapped for it);
    its later transitions are masked out of its actor's, its local critic's and its centralised critic's losses, as
    means over the samples in which it is in the episode. The centralised critics see a departed agent's
    observation and action as zeros plus its alive bit. A departed agent's action is not explored, and is stored as
    zeros. Without ``agents_leave`` nothing of this runs.

    :param policy: The policy model to use (``"MlpPolicy"``)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: Actor learning rate (Adam), or a schedule of the progress remaining (from 1 to 0)
    :param critic_learning_rate: Learning rate of every critic, or a schedule
    :param buffer_size: Size of the replay buffer (transitions, over all envs)
    :param learning_starts: Steps of uniform random actions collected before learning starts
    :param batch_size: Minibatch size of each gradient update; one minibatch serves every network
    :param tau: Soft (Polyak) update coefficient of all target networks, every update
    :param gamma: Discount factor
    :param train_freq: Update the model every ``train_freq`` vectorised steps (or ``(n, "episode")`` with one env)
    :param gradient_steps: Gradient steps per update round (-1: as many as vectorised steps collected)
    :param n_steps: n-step returns, as SB3's ``n_steps``: every critic's target sums up to ``n_steps`` rewards of
        its reward field and bootstraps ``gamma ** m`` after the m it summed, cut at the episode's end and, for an agent's
        local return, at the transition it leaves in (``MultiAgentReplayBuffer``). 1: one-step returns
    :param exploration_noise: Discrete: epsilon of epsilon-greedy. Continuous: std of the Gaussian exploration
        noise (ignored when ``action_noise`` is given)
    :param action_noise: SB3 action noise of shape (n_agents, act_dim), Box action spaces only
    :param gumbel_temperature: Temperature of the Gumbel-softmax in the actor's update (discrete actions)
    :param straight_through: Straight-through (hard, one-hot forward) Gumbel-softmax, else the soft sample
    :param discrete_gradient: How a discrete actor is differentiated: ``"gumbel"`` (a Gumbel-softmax sample fed to
        the critics) or ``"expected"`` (the critics' exact expectation over the actor's softmax)
    :param logit_reg: Weight of the actor regulariser, the mean square of the actor's raw outputs (logits or
        pre-tanh actions), as openai/maddpg's 1e-3
    :param max_grad_norm: Gradient norm clip of each network of each agent (per agent, as openai/maddpg); None: off
    :param share_parameters: Homogeneous agents share one network of each kind (critics that must tell agents
        apart get the agent's one-hot id)
    :param agents_leave: Whether agents may leave mid-episode (masks through the buffer and every loss, above).
        None: as the env declares through an ``agents_can_leave`` attribute (``uav_cluster``'s faces with
        ``losses > 0`` or ``min_uavs``, ``PettingZooJointEnv(agents_can_leave=True)``); False where it declares
        nothing, and then an agent that leaves raises ``ValueError``. False given on an env whose agents leave trains
        without masks (their rows are fed as they come), e.g. as an ablation
    :param replay_buffer_class: A ``MultiAgentReplayBuffer`` subclass (default: ``MultiAgentReplayBuffer``)
    :param replay_buffer_kwargs: Keyword arguments of the replay buffer
    :param demonstrations: Transitions to start the replay buffer with, a ``MultiAgentReplayBuffer`` recorded on the
        same spaces with as many envs (for the UAV tasks, the planner's: ``sb3_demaddpg.cluster.record_demonstrations``).
        They are copied in when the model is built and are never saved with it; each env's last demonstration counts
        as truncated, so that no n-step return runs into the model's own first transition
    :param bc_weight: Weight of a behaviour-cloning term in the actors' loss, filtered by the critics (Nair et al.
        2018): every update also samples ``batch_size`` demonstrations and adds ``bc_weight`` times each agent's
        cross-entropy to the demonstrated move over the samples where that move is worth more than the policy under the
        objective the actor ascends (:func:`~sb3_demaddpg.common.losses.q_filtered_cloning`); logged as
        ``train/bc_loss``. 0: off. It needs ``demonstrations`` and discrete actions with ``discrete_gradient="expected"``
    :param policy_kwargs: Keyword arguments of the policy (``net_arch``, ``activation_fn``, ``optimizer_class``...)
    :param stats_window_size: Episodes averaged in the rollout logs
    :param tensorboard_log: The log location for TensorBoard (if None, no logging)
    :param verbose: 0 no output, 1 info, 2 debug
    :param seed: Seed of the pseudo-random generators (numpy, torch, the env)
    :param device: Device of the networks ("auto": CUDA where there is one)

    Why the defaults are what they are, and how each algorithm uses them: ``docs/algorithms/DEMADDPG.md`` and
    ``docs/algorithms/MADDPG.md``.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {}
    policy: MultiAgentPolicy
    replay_buffer: MultiAgentReplayBuffer  # type: ignore[assignment]
    actor: MultiAgentActor
    actor_target: MultiAgentActor

    def __init__(
        self,
        policy: str | type[MultiAgentPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 3e-4,
        critic_learning_rate: float | Schedule = 1e-3,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1_000,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = 2,
        gradient_steps: int = 1,
        n_steps: int = 1,
        exploration_noise: float = 0.1,
        action_noise: ActionNoise | None = None,
        gumbel_temperature: float = 1.0,
        straight_through: bool = True,
        discrete_gradient: DiscreteGradient = "expected",
        logit_reg: float = 1e-3,
        max_grad_norm: float | None = 0.5,
        share_parameters: bool = False,
        agents_leave: bool | None = None,
        replay_buffer_class: type[MultiAgentReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        demonstrations: MultiAgentReplayBuffer | None = None,
        bc_weight: float = 0.0,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
    ):
        _check_arguments(
            tau, gamma, exploration_noise, gumbel_temperature, logit_reg, max_grad_norm, batch_size, buffer_size,
            learning_starts, discrete_gradient, agents_leave, replay_buffer_class, n_steps,
        )  # fmt: skip
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class or MultiAgentReplayBuffer,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=False,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=None,  # checked in _setup_model, with a ValueError
            support_multi_env=True,
        )
        self._add_declared_policy_kwargs()
        self.n_steps = int(n_steps)
        if demonstrations is not None and not isinstance(demonstrations, MultiAgentReplayBuffer):
            raise ValueError(f"demonstrations must be a MultiAgentReplayBuffer or None, got {type(demonstrations).__name__}")
        self.demonstrations = demonstrations
        check_range("bc_weight", bc_weight, 0.0, float("inf"))
        if bc_weight > 0 and demonstrations is None:
            raise ValueError("bc_weight > 0 clones demonstrations: give demonstrations= as well")
        self.bc_weight = bc_weight
        self._bc_losses: list[th.Tensor] = []
        self.critic_learning_rate = critic_learning_rate
        self.exploration_noise = exploration_noise
        self.gumbel_temperature = gumbel_temperature
        self.straight_through = straight_through
        self.discrete_gradient = discrete_gradient
        self.logit_reg = logit_reg
        self.max_grad_norm = max_grad_norm
        self.share_parameters = share_parameters
        self.agents_leave = agents_leave
        #: Each agent's team index, the teams' names and the agents' names, as the env declares them
        #: (``PettingZooJointEnv``'s ``agent_teams``, ``team_names``, ``possible_agents``); None: one team, no names
        self.agent_teams: list[int] | None = None
        self.team_names: list[str] | None = None
        self.agent_names: list[str] | None = None
        #: (n_envs, n_agents) bool: the agents in the episode at ``_last_obs`` (where agents leave)
        self._last_alive: np.ndarray | None = None

    def _add_declared_policy_kwargs(self) -> None:
        """The policy keywords the env declares (action chart, observation layout, agents' sizes), where not given."""
        if self.env is not None and "action_chart" not in self.policy_kwargs:
            # An env whose actions are in coordinates with seams declares a chart to learn them in (charts.py)
            self.policy_kwargs = {**self.policy_kwargs, "action_chart": declared_action_chart(self.env)}
        if self.policy_kwargs.get("set_encoder") is not None and self.policy_kwargs.get("observation_layout") is None:
            # A set encoder reads the slots where the env lays them out (uav_cluster's ObservationLayout)
            layout = env_declaration(self.env, "observation_layout")
            if layout is not None:
                self.policy_kwargs = {**self.policy_kwargs, "observation_layout": _layout_dict(layout)}
        for name in ("observation_dims", "action_dims"):
            if self.env is not None and name not in self.policy_kwargs:
                # Agents of different sizes, padded to one width: the env says each agent's real size
                dims = env_declaration(self.env, name)
                if dims is not None:
                    self.policy_kwargs = {**self.policy_kwargs, name: [int(d) for d in dims]}

    # ------------------------------------------------------------------ set-up

    @property
    def requires_decomposed_rewards(self) -> bool:
        """Whether the algorithm learns from ``info["local_rewards"]`` / ``info["global_reward"]``."""
        return True

    def _policy_specific_kwargs(self) -> dict[str, Any]:
        """Policy keywords the algorithm decides (subclasses add theirs)."""
        return {"share_parameters": self.share_parameters, "alive_input": self.agents_leave}

    def _setup_model(self) -> None:
        check_joint_spaces(self.observation_space, self.action_space)
        _check_vec_normalize(self._vec_normalize_env)
        self.n_agents = int(self.observation_space.shape[0])  # type: ignore[index]
        self._setup_teams()
        self.discrete = isinstance(self.action_space, spaces.MultiDiscrete)
        observation_dims, action_dims = agent_dims(
            self.observation_space,  # type: ignore[arg-type]
            self.action_space,
            self.policy_kwargs.get("observation_dims"),
            self.policy_kwargs.get("action_dims"),
        )
        #: Agents of different sizes: (n_agents, act_dim) bool, False on agent i's padded action entries (Box), or
        #: each agent's number of moves (n_agents,) (MultiDiscrete); None where every agent has the same
        self._action_padding: np.ndarray | None = None
        if self.discrete:
            nvec = np.asarray(self.action_space.nvec)  # type: ignore[attr-defined]
            self.n_actions = int(nvec.max())  # the one-hot width; agent i has nvec[i] moves
            check_range("exploration_noise", self.exploration_noise, 0.0, 1.0)
            if action_dims is not None:
                self._action_padding = nvec.astype(np.int64)
        elif action_dims is not None:
            _, mask = padding_masks(None, action_dims, 1, int(self.action_space.shape[-1]))  # type: ignore[index]
            assert mask is not None
            self._action_padding = mask.numpy()
        if observation_dims is not None:
            self.replay_buffer_kwargs["observation_dims"] = list(observation_dims)
        if self.n_teams > 1:
            self.replay_buffer_kwargs["n_teams"] = self.n_teams
        self._check_action_noise(self.action_noise)
        if self.agents_leave is None:
            self.agents_leave = bool(env_declaration(self.env, "agents_can_leave") or False)
        self.replay_buffer_kwargs.setdefault("require_decomposed_rewards", self.requires_decomposed_rewards)
        self.replay_buffer_kwargs["agents_leave"] = self.agents_leave
        if self.n_steps > 1:
            self._add_n_step_kwargs()
        self.policy_kwargs = {**self.policy_kwargs, **self._policy_specific_kwargs()}  # the user's dict stays as given
        with warnings.catch_warnings():  # SB3 sets n-step returns up for its own buffers only; ours takes n_steps itself
            warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom `replay_buffer_class`")
            super()._setup_model()
        _check_vec_normalize(self._vec_normalize_env, self.policy.any_n)
        self._setup_demonstrations()
        self.critic_lr_schedule = FloatSchedule(self.critic_learning_rate)
        for optimizer in self.policy.critic_optimizers():
            update_learning_rate(optimizer, self.critic_lr_schedule(1.0))
        self._create_aliases()

    def _setup_demonstrations(self) -> None:
        """The demonstrations into the replay buffer, and the cloning term's check."""
        if self.demonstrations is not None:
            self._prefill(self.demonstrations)
        if self.bc_weight > 0 and not self._expected_gradient:
            raise ValueError(
                "bc_weight > 0 filters the cloned moves by the critics' values of every own move, so it needs discrete "
                f"actions with discrete_gradient='expected'; this model has {type(self.action_space).__name__} actions and "
                f"discrete_gradient={self.discrete_gradient!r}"
            )

    def _prefill(self, demonstrations: MultiAgentReplayBuffer) -> None:
        """Copy ``demonstrations`` into the empty replay buffer; a ``ValueError`` naming what does not match."""
        buffer = self.replay_buffer
        for name, theirs, ours in (
            ("observation space", demonstrations.observation_space, buffer.observation_space),
            ("action space (action mode)", demonstrations.action_space, buffer.action_space),
            ("number of envs", demonstrations.n_envs, buffer.n_envs),
            ("agents_leave", demonstrations.agents_leave, buffer.agents_leave),
            ("number of teams", demonstrations.n_teams, buffer.n_teams),
        ):
            if theirs != ours:
                raise ValueError(f"demonstrations were recorded with {name} {theirs}, this model has {ours}")
        rows = demonstrations.size()
        if rows * buffer.n_envs > self.buffer_size:
            raise ValueError(
                f"demonstrations hold {rows * buffer.n_envs} transitions, more than buffer_size={self.buffer_size}"
            )
        if rows == 0:
            return
        for name in buffer._storage(buffer.__dict__):
            getattr(buffer, name)[:rows] = getattr(demonstrations, name)[:rows]
        last = rows - 1  # each env's last demonstration did not end its episode: a truncation, which bootstraps
        buffer.timeouts[last] = np.maximum(buffer.timeouts[last], 1.0 - buffer.dones[last])
        buffer.pos, buffer.full = rows % buffer.buffer_size, rows == buffer.buffer_size

    def _add_n_step_kwargs(self) -> None:
        """The buffer's n-step keywords; a ``ValueError`` where ``replay_buffer_kwargs`` say otherwise."""
        for name, value in (("n_steps", self.n_steps), ("gamma", self.gamma)):
            given = self.replay_buffer_kwargs.get(name, value)
            if given != value:
                raise ValueError(f"replay_buffer_kwargs[{name!r}] = {given!r} differs from the algorithm's {name}={value!r}")
            self.replay_buffer_kwargs[name] = value

    def _discounts(self, data: MultiAgentReplayBufferSamples) -> float | th.Tensor:
        """The discount of a minibatch's bootstrap: gamma, or each n-step sample's gamma ** (transitions summed)."""
        return self.gamma if data.discounts is None else data.discounts

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.actor_target = self.policy.actor_target

    def _setup_teams(self) -> None:
        """
        The agents' teams and names: as loaded, else as the env declares them; ``ValueError`` for a declaration that
        does not fit the spaces.
        """
        if self.agent_teams is not None:
            self._check_same_agents(self.env)
        else:
            declared = env_declaration(self.env, "agent_teams")
            self.agent_teams = None if declared is None else [int(team) for team in np.asarray(declared).reshape(-1)]
            names = env_declaration(self.env, "team_names")
            self.team_names = None if names is None else [str(name) for name in names]
            agents = env_declaration(self.env, "possible_agents")
            self.agent_names = None if agents is None else [str(agent) for agent in agents]
        teams = [0] * self.n_agents if self.agent_teams is None else self.agent_teams
        n_teams = max(teams, default=-1) + 1
        if len(teams) != self.n_agents or sorted(set(teams)) != list(range(n_teams)):
            raise ValueError(
                f"agent_teams must give each of the {self.n_agents} agents a team index, the teams numbered 0, 1, ... "
                f"with no gap, got {self.agent_teams}"
            )
        if self.team_names is not None and len(self.team_names) != n_teams:
            raise ValueError(f"team_names must name the {n_teams} teams of agent_teams {teams}, got {self.team_names}")
        self.n_teams = n_teams
        #: (n_agents,) int64 on the device: each agent's team
        self._agent_teams_t = th.as_tensor(teams, dtype=th.int64, device=self.device)

    def _check_same_agents(self, env: VecEnv | None) -> None:
        """``ValueError`` where ``env`` declares other agents or teams than the model's (a model loaded onto another
        scenario whose padded spaces happen to match)."""
        agents = env_declaration(env, "possible_agents")
        if agents is not None and self.agent_names is not None and [str(a) for a in agents] != self.agent_names:
            raise ValueError(f"this model's agents are {self.agent_names}; the env's are {list(agents)}")
        teams = env_declaration(env, "agent_teams")
        if teams is not None and self.agent_teams is not None and [int(t) for t in np.asarray(teams)] != self.agent_teams:
            names = env_declaration(env, "team_names")
            raise ValueError(
                f"this model's agents are in the teams {self.agent_teams} ({self.team_names}); the env's in "
                f"{np.asarray(teams).tolist()} ({None if names is None else list(names)})"
            )

    def _for_each_agent(self, team_values: th.Tensor) -> th.Tensor:
        """
        Each agent's value of its team: (batch, n_teams) -> (batch, n_agents); with one team (batch, 1) as it is,
        which broadcasts over the agents.
        """
        return team_values if self.n_teams == 1 else team_values[:, self._agent_teams_t]

    def _team_totals(self, local_rewards: th.Tensor, team_rewards: th.Tensor) -> th.Tensor:
        """Each team's total reward, its global reward plus its agents' local ones: (batch, n_teams)."""
        return team_rewards.index_add(1, self._agent_teams_t, local_rewards)

    def _check_action_noise(self, action_noise: ActionNoise | None) -> None:
        if action_noise is None:
            return
        if self.discrete:
            raise ValueError(
                "action_noise is for Box action spaces; with MultiDiscrete actions exploration is epsilon-greedy "
                "(exploration_noise)"
            )
        base = action_noise.base_noise if isinstance(action_noise, VectorizedActionNoise) else action_noise
        expected = tuple(self.action_space.shape)  # type: ignore[arg-type]
        shape = np.shape(copy.deepcopy(base)())
        if shape != expected:
            raise ValueError(f"action_noise must have the action shape (n_agents, act_dim) = {expected}, got {shape}")

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        self._check_same_agents(self.env)
        _check_vec_normalize(self._vec_normalize_env, self.policy.any_n)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, Any]:
        self._check_action_noise(self.action_noise)
        env_reset = reset_num_timesteps or self._last_obs is None  # as OffPolicyAlgorithm._setup_learn decides
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if self.agents_leave and (env_reset or self._last_alive is None):
            self._last_alive = self._reset_alive(np.arange(self.n_envs))
        # An env that declares whether its agents can leave keeps its word (uav_cluster's, PettingZooJointEnv);
        # one that declares nothing is watched, and one that leaves a model without masks is refused
        self._watch_leaving = not self.agents_leave and env_declaration(self.env, "agents_can_leave") is None
        # Episode accumulators of the decomposed rewards and of the env's declared episode flags, like ep_info_buffer
        self._episode_flags = declared_episode_flags(self.env)
        if reset_num_timesteps or getattr(self, "ep_global_reward_buffer", None) is None:
            self.ep_global_reward_buffer: deque[float] = deque(maxlen=self._stats_window_size)
            self.ep_local_reward_buffer: deque[float] = deque(maxlen=self._stats_window_size)
            self.ep_flag_buffers: dict[str, deque[bool]] = {}
        for key in self._episode_flags:
            self.ep_flag_buffers.setdefault(key, deque(maxlen=self._stats_window_size))
        self._ep_global = np.zeros(self.n_envs)
        self._ep_local = np.zeros(self.n_envs)
        self._ep_flagged = {key: np.zeros(self.n_envs, dtype=bool) for key in self._episode_flags}
        # dump_logs' once-per-step guard: the timestep of the last table, and (timestep, episodes after that step)
        self._logs_dumped_at: int | None = None
        self._step_episodes: tuple[int | None, int] = (None, 0)
        return result

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "actor",
            "actor_target",
            "ep_global_reward_buffer",
            "ep_local_reward_buffer",
            "ep_flag_buffers",
            "_ep_global",
            "_ep_local",
            "_ep_flagged",
            "_episode_flags",
            "_watch_leaving",
            "_agent_teams_t",
            "_logs_dumped_at",
            "_step_episodes",
            "demonstrations",
            "_bc_losses",
        ]

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfMultiAgentOffPolicyAlgorithm],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfMultiAgentOffPolicyAlgorithm:
        """
        SB3's ``load``, refusing with a ``ValueError`` a file that another algorithm saved (it names that one), and an
        env of another number of agents with the message :meth:`predict` gives for that observation.
        """
        _check_saved_algorithm(cls, path)
        try:
            return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        except ValueError as error:
            mismatch = env is not None and str(error).startswith("Observation spaces do not match")
            if not mismatch or not isinstance(path, str | pathlib.Path):
                raise
            saved = super().load(path, None, device, custom_objects, **kwargs)
            other_n = other_n_agents(saved.observation_space, env.observation_space)  # type: ignore[union-attr]
            if other_n is None:
                raise
            saved.policy.check_other_n(other_n)  # type: ignore[attr-defined]
            raise ValueError(
                f"this model was trained with n_agents={saved.n_agents} and is loaded onto an env of {other_n}: it acts "
                f"for {other_n} agents through predict (load it without an env), and it trains only on envs of "
                f"{saved.n_agents}"
            ) from error

    # ------------------------------------------------------------------ acting

    def _sample_action(
        self,
        learning_starts: int,
        action_noise: ActionNoise | None = None,
        n_envs: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """
        Exploration policy.

        :return: the env action (ints (n_envs, n_agents) for MultiDiscrete, env units for a Box) and the buffer action
            (n_envs, n_agents, k) one-hot or (n_envs, n_agents, act_dim) in [-1, 1]
        """
        n = self.n_agents
        warmup = self.num_timesteps < learning_starts
        # Agents that have left (agents_leave): action 0 / the centre of the box, ignored by the env, stored as zeros
        departed = None if not self.agents_leave or self._last_alive is None else ~self._last_alive
        if self.discrete:
            # Agent i's random move is uniform over its own nvec[i] moves where agents differ
            high = self.n_actions if self._action_padding is None else self._action_padding
            if warmup:
                action = np.random.randint(0, high, size=(n_envs, n))
            else:
                action = self._greedy_actions().reshape(n_envs, n)
                explore = np.random.rand(n_envs, n) < self.exploration_noise
                action = np.where(explore, np.random.randint(0, high, size=(n_envs, n)), action)
            buffer_action = np.eye(self.n_actions, dtype=np.float32)[action]
            if departed is not None and departed.any():
                action = np.where(departed, 0, action)
                buffer_action[departed] = 0.0
            return action, buffer_action
        shape = (n_envs, *self.action_space.shape)  # type: ignore[misc]
        if warmup:
            scaled_action = np.random.uniform(-1.0, 1.0, size=shape)
        else:
            scaled_action = self._greedy_actions().reshape(shape)
            noise = action_noise() if action_noise is not None else np.random.normal(0.0, self.exploration_noise, shape)
            scaled_action = np.clip(scaled_action + noise, -1.0, 1.0)
        if self._action_padding is not None:  # a padded action entry is never explored: it is 0
            scaled_action = scaled_action * self._action_padding
        if departed is not None and departed.any():
            scaled_action = np.where(departed[..., None], 0.0, scaled_action)
        buffer_action = scaled_action.astype(np.float32)  # in the policy's action chart
        return self.policy.unscale_action(chart_actions(self.policy.chart, buffer_action)), buffer_action

    def _store_transition(
        self,
        replay_buffer: MultiAgentReplayBuffer,  # type: ignore[override]
        buffer_action: np.ndarray,
        new_obs: np.ndarray,  # type: ignore[override]
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """SB3's ``_store_transition``, with the alive masks at s and s' where agents leave (refused where they may not)."""
        if not self.agents_leave:
            if self._watch_leaving:
                _check_nobody_left(infos)
            super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
            return
        assert self._last_alive is not None, "_setup_learn sets the alive mask of the first observation"
        next_alive = alive_from_infos(infos, self.n_agents)
        replay_buffer.set_obs_alive(self._last_alive)
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if dones.any():
            done = np.flatnonzero(dones)
            next_alive[done] = self._reset_alive(done)
        self._last_alive = next_alive

    def _reset_alive(self, indices: np.ndarray) -> np.ndarray:
        """
        The agents in the episode after a reset of the envs ``indices``: the reset's ``info["alive"]`` where the env
        gives one, else all of them. (len(indices), n_agents) bool.
        """
        assert self.env is not None
        reset_infos = self.env.unwrapped.reset_infos
        alive = np.ones((len(indices), self.n_agents), dtype=bool)
        for row, i in enumerate(indices):
            if ALIVE_KEY in reset_infos[i]:
                alive[row] = reset_infos[i][ALIVE_KEY]
        return alive

    def _greedy_actions(self) -> np.ndarray:
        """
        ``predict(self._last_obs, deterministic=True)`` without its per-call overhead (space checks, the training-mode
        switch of every module), before the action chart: the move index (n_envs, n_agents) or the latent action in
        [-1, 1].
        ``self._last_obs`` is already normalised where a ``VecNormalize`` is used, as SB3's ``_sample_action`` has it.
        """
        assert self._last_obs is not None, "self._last_obs was not set"
        obs = th.as_tensor(self._last_obs, device=self.device)  # (n_envs, n_agents, obs_dim)
        with th.no_grad():
            return self.policy.latent_actions(obs).cpu().numpy()

    # ------------------------------------------------------------------ logging

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        super()._update_info_buffer(infos, dones)
        if dones is not None:  # SB3 counts this step's episodes after this call, in the loop that calls dump_logs
            self._step_episodes = (self.num_timesteps, self._episode_num + int(np.sum(dones)))
        if dones is None or getattr(self, "_ep_global", None) is None or len(self._ep_global) != len(infos):
            return
        for idx, info in enumerate(infos):
            self._ep_global[idx] += float(info.get("global_reward", 0.0))
            self._ep_local[idx] += float(np.sum(info.get("local_rewards", 0.0)))
            for key, flagged in self._ep_flagged.items():
                flagged[idx] |= bool(np.any(info.get(key, False)))
            if dones[idx]:
                if "global_reward" in info:
                    self.ep_global_reward_buffer.append(self._ep_global[idx])
                if "local_rewards" in info:
                    self.ep_local_reward_buffer.append(self._ep_local[idx])
                for key, flagged in self._ep_flagged.items():
                    if key in info:
                        self.ep_flag_buffers[key].append(bool(flagged[idx]))
                    flagged[idx] = False
                self._ep_global[idx], self._ep_local[idx] = 0.0, 0.0

    def dump_logs(self) -> None:
        """SB3's rollout logs, plus the episodes' global reward, local reward (summed over agents) and the rate of each
        episode flag the env declares (``rollout/exceed_rate`` on the UAV task); one table per vectorised step."""
        # SB3's collect_rollouts calls dump_logs in its loop over the envs whose episode ended in this step, at every
        # log_interval-th episode: envs that finish together would write the same table several times. Write it once
        # per step, with time/episodes counted after the whole step (the buffers already hold all its episodes).
        if self._logs_dumped_at == self.num_timesteps:
            return
        self._logs_dumped_at = self.num_timesteps
        if getattr(self, "ep_global_reward_buffer", None):
            self.logger.record("rollout/ep_global_reward_mean", safe_mean(self.ep_global_reward_buffer))
        if getattr(self, "ep_local_reward_buffer", None):
            self.logger.record("rollout/ep_local_reward_mean", safe_mean(self.ep_local_reward_buffer))
        for key, name in getattr(self, "_episode_flags", {}).items():
            if self.ep_flag_buffers.get(key):
                self.logger.record(f"rollout/{name}", safe_mean(self.ep_flag_buffers[key]))
        step, episodes = self._step_episodes
        counted = self._episode_num
        if step == self.num_timesteps:
            self._episode_num = max(counted, episodes)
        try:
            super().dump_logs()
        finally:
            self._episode_num = counted  # SB3's loop goes on counting this step's episodes from here

    # ------------------------------------------------------------------ update helpers

    def _update_learning_rates(self) -> None:
        self._update_learning_rate(self.actor.optimizer)
        critic_lr = self.critic_lr_schedule(self._current_progress_remaining)
        for optimizer in self.policy.critic_optimizers():
            update_learning_rate(optimizer, critic_lr)

    def _agent_reduce(self, per_agent: th.Tensor) -> th.Tensor:
        """Sum of per-agent losses (independent networks), or their mean when the agents share one network."""
        return agent_total(per_agent, self.share_parameters)

    def _optimize(self, loss: th.Tensor, module: nn.Module, n_nets: int) -> None:
        """
        Backward w.r.t. ``module``'s parameters only, per-net gradient clipping (batched), optimiser step.

        ``backward(inputs=...)`` prunes the graph: the actor's loss does not compute the critics' weight gradients.
        """
        optimizer: th.optim.Optimizer = module.optimizer  # type: ignore[assignment]
        params = list(module.parameters())
        optimizer.zero_grad(set_to_none=True)
        loss.backward(inputs=params)
        if self.max_grad_norm is not None:
            clip_grad_norm_per_net(params, self.max_grad_norm, n_nets)
        optimizer.step()

    @staticmethod
    def _critic_view(obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
        """
        What a centralised critic sees of the agents: as given where agents never leave (``alive`` None), else each
        agent's observation and action zeroed where it is not in the episode, its alive bit after its observation.

        :param obs: (batch, n_agents, obs_dim)
        :param actions: (batch, n_agents, action_dim)
        :param alive: (batch, n_agents) 0. / 1., or None
        :return: (batch, n_agents, obs_dim (+ 1)) and (batch, n_agents, action_dim)
        """
        if alive is None:
            return obs, actions
        bit = alive.unsqueeze(-1)
        return th.cat([obs * bit, bit], dim=-1), actions * bit

    def _relaxed_policy_actions(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        pi_i(o_i) for all agents, differentiable: straight-through Gumbel-softmax (discrete) or tanh.

        :param obs: (batch, n_agents, obs_dim)
        :return: raw outputs and relaxed actions, both (batch, n_agents, action_dim)
        """
        raw = self.actor.raw(obs)
        return raw, self.actor.relaxed(raw, self.gumbel_temperature, self.straight_through)

    def _actor_loss(self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        """
        The actors' loss of one minibatch, summed (or averaged) over agents: exact in expectation over each agent's
        categories (``discrete_gradient="expected"``) or through relaxed policy actions (Gumbel-softmax or tanh).

        :param obs: (batch, n_agents, obs_dim)
        :param actions: Replayed joint actions, (batch, n_agents, action_dim)
        :param alive: (batch, n_agents) alive mask at s where agents leave, else None
        """
        if self._expected_gradient:
            loss = self._expected_actor_loss(obs, actions, alive)
        else:
            loss = self._relaxed_actor_loss(obs, actions, alive)
        if self.bc_weight > 0:
            loss = loss + self._cloning_loss()
        return loss

    def _cloning_loss(self) -> th.Tensor:
        """``bc_weight`` times the Q-filtered cloning loss of a minibatch of demonstrations, over agents as every loss."""
        if self.demonstrations is None:
            raise ValueError(
                "bc_weight > 0 clones demonstrations, and this model holds none: a saved model keeps bc_weight but not "
                "its demonstrations; load it with demonstrations=<the same buffer> to train on with the cloning term"
            )
        data = self.demonstrations.sample(self.batch_size, env=self._vec_normalize_env)
        obs, actions = data.observations.to(self.device), data.actions.to(self.device)
        alive = None if data.alive is None else data.alive.to(self.device)
        raw = self.actor.raw(obs)
        values = self._category_values(obs, actions, alive, update_spreads=False)
        per_agent = q_filtered_cloning(raw, values, actions, self.gumbel_temperature, alive)
        loss = self.bc_weight * self._agent_reduce(per_agent)
        self._bc_losses.append(loss.detach())
        return loss

    def _category_values(
        self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None, update_spreads: bool = True
    ) -> th.Tensor:
        """Each agent's value of each of its own categories under its actor's objective, (batch, n, k), no gradient."""
        raise NotImplementedError

    def _record_cloning(self) -> None:
        """Log the mean cloning loss of the updates since the last call (one host sync)."""
        if self._bc_losses:
            self.logger.record("train/bc_loss", th.stack(self._bc_losses).mean().item())
            self._bc_losses = []

    def _relaxed_actor_loss(self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        raise NotImplementedError

    def _expected_actor_loss(self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        raise NotImplementedError

    @property
    def _expected_gradient(self) -> bool:
        """Whether the actor's update is the exact expectation over its discrete actions."""
        return self.discrete and self.discrete_gradient == "expected"

    def _expected_objective(self, raw: th.Tensor, values: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        """(n_agents,) E_{a_i ~ softmax(raw_i / T)}[values_i(a_i)] at the Gumbel temperature (``"expected"``)."""
        return expected_objective(raw, values, self.gumbel_temperature, alive)

    def _logit_regulariser(self, raw: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        """(n_agents,) ``logit_reg`` * mean square of each agent's raw actor output (see :func:`.losses.logit_penalty`)."""
        return logit_penalty(raw, self.logit_reg, self.actor.action_mask, alive)

    @th.no_grad()
    def _polyak(self, pairs: list[tuple[nn.Module, nn.Module]]) -> None:
        """theta' <- (1 - tau) theta' + tau theta for every (online, target) pair, one fused ``lerp`` over all."""
        online_params: list[th.Tensor] = []
        target_params: list[th.Tensor] = []
        for online, target in pairs:
            online_params.extend(online.parameters())
            target_params.extend(target.parameters())
        if len(online_params) != len(target_params):
            raise ValueError("polyak: the online and target networks have different numbers of parameters")
        th._foreach_lerp_(target_params, online_params, self.tau)


def _check_saved_algorithm(cls: type[MultiAgentOffPolicyAlgorithm], path: str | pathlib.Path | io.BufferedIOBase) -> None:
    """Raise a ``ValueError`` when the model file at ``path`` holds a policy ``cls`` cannot load (another algorithm's)."""
    expected = cls.policy_aliases.get("MlpPolicy")
    if expected is None or not isinstance(path, str | pathlib.Path):
        return  # a file object is read once, by SB3
    with open_path(path, "r", verbose=0, suffix="zip") as file, zipfile.ZipFile(file) as archive:
        if "data" not in archive.namelist():
            return  # SB3 reports it
        saved = json.loads(archive.read("data")).get("policy_class", {})
    module = saved.get("__module__", "") if isinstance(saved, dict) else ""
    # The policies of algorithm X live in sb3_demaddpg.<x>.policies (a subclass may inherit its __init__ from another's)
    match = re.fullmatch(r"sb3_demaddpg\.(\w+)\.policies", module)
    if match and module != expected.__module__:
        holder = match[1].upper()
        raise ValueError(
            f"{path} holds a {holder} model (policy of {module}); load it with {holder}.load, not {cls.__name__}.load"
        )


def _check_nobody_left(infos: list[dict[str, Any]]) -> None:
    """Raise a ``ValueError`` where an env's ``info["alive"]`` says an agent left, for a model without masks."""
    for i, info in enumerate(infos):
        alive = info.get(ALIVE_KEY)
        if alive is not None and not np.all(alive):
            raise ValueError(
                f"agent {int(np.argmin(alive))} of env {i} left the episode (info[{ALIVE_KEY!r}] is False), but the model "
                "was built with agents_leave=False: build it with agents_leave=True, or let the env declare "
                "agents_can_leave=True (PettingZooJointEnv(..., agents_can_leave=True))"
            )


def _layout_dict(layout: Any) -> dict[str, Any]:
    """An env's declared observation layout as the plain dict a policy saves (``SetLayout``'s fields)."""
    if isinstance(layout, dict):
        return dict(layout)
    return {name: getattr(layout, name) for name in SetLayout._fields if hasattr(layout, name)}


def _check_vec_normalize(vec_normalize: VecNormalize | None, any_n: bool = False) -> None:
    if vec_normalize is not None and any_n:
        raise ValueError(
            "VecNormalize is refused for a model that takes any number of agents (share_parameters with "
            "critic_encoder='set'): its running statistics have the shape (n_agents, obs_dim) of the env it was fitted "
            "on, so they do not apply at another n. Give the env normalised observations instead (uav_cluster's "
            "observation_units='normalized', the default)"
        )
    if vec_normalize is not None and vec_normalize.norm_reward:
        raise ValueError(
            "VecNormalize(norm_reward=True) is not supported: it rescales the team reward but not "
            "info['local_rewards'] / info['global_reward'], which these algorithms learn from. "
            "Use VecNormalize(env, norm_reward=False) (observation normalisation is supported)."
        )

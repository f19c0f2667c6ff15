"""Replay buffer for joint-view multi-agent transitions, keeping local and global rewards apart."""

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_demaddpg.common.spaces import action_dim_per_agent

LOCAL_REWARDS_KEY = "local_rewards"
GLOBAL_REWARD_KEY = "global_reward"
TEAM_REWARDS_KEY = "team_rewards"
ALIVE_KEY = "alive"


class MultiAgentReplayBufferSamples(NamedTuple):
    """One minibatch; ``batch`` transitions of ``n_agents`` agents."""

    observations: th.Tensor  # (batch, n_agents, obs_dim)
    actions: th.Tensor  # (batch, n_agents, act_dim); one-hot for discrete actions
    next_observations: th.Tensor  # (batch, n_agents, obs_dim)
    dones: th.Tensor  # (batch, 1); 0 where the episode was only truncated (timeout)
    rewards: th.Tensor  # (batch, 1) team reward (the env's scalar)
    local_rewards: th.Tensor  # (batch, n_agents)
    global_rewards: th.Tensor  # (batch, n_teams): each team's global reward; (batch, 1) with one team
    alive: th.Tensor | None = None  # (batch, n_agents) 1.0 where agent i is in the episode at s; None: agents never leave
    next_alive: th.Tensor | None = None  # (batch, n_agents) the same at s'
    # (batch, 1) gamma ** m of each sample's m-step return (n_steps > 1); None: the one-step return, gamma
    discounts: th.Tensor | None = None


def alive_from_infos(infos: list[dict[str, Any]], n_agents: int) -> np.ndarray:
    """
    The agents in the episode after a step, ``info["alive"]`` of every env stacked: (n_envs, n_agents) bool.

    :raises ValueError: an info without ``alive``, or one of another shape
    """
    alive = np.empty((len(infos), n_agents), dtype=bool)
    for i, info in enumerate(infos):
        if ALIVE_KEY not in info:
            raise ValueError(
                f"env {i}'s step info lacks info[{ALIVE_KEY!r}] ((n_agents,) bool, who is in the episode after the step), "
                f"which agents_leave=True needs; got keys {sorted(info)}"
            )
        row = np.asarray(info[ALIVE_KEY])
        if row.shape != (n_agents,):
            raise ValueError(f"env {i}'s info[{ALIVE_KEY!r}] has shape {row.shape}, expected ({n_agents},)")
        alive[i] = row
    return alive


class MultiAgentReplayBuffer(ReplayBuffer):
    """
    Replay buffer of joint transitions: one contiguous array per field, shaped (capacity, n_envs, n_agents, ...).

    Stores the team reward (the env's scalar), and, from the infos, ``info["local_rewards"]`` (n_agents,) and
    ``info["global_reward"]``. Discrete actions (``MultiDiscrete(nvec)``) are stored one-hot, (n_agents, max(nvec))
    float32, as the algorithm's ``_sample_action`` hands them over. Timeouts are handled as in SB3's ``ReplayBuffer``.

    With ``agents_leave=True`` it also stores who is in the episode: the alive mask at s, which the caller gives with
    :meth:`set_obs_alive` before each ``add``, and the one at s', ``info["alive"]``.

    :param buffer_size: Max number of transitions (over all envs)
    :param observation_space: Joint observation space, ``Box(n_agents, obs_dim)``
    :param action_space: Joint action space, ``MultiDiscrete(nvec)`` or ``Box(n_agents, act_dim)``
    :param device: PyTorch device of the sampled tensors
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: Not supported (must be False)
    :param handle_timeout_termination: Do not treat truncation (``info["TimeLimit.truncated"]``) as termination
    :param require_decomposed_rewards: Refuse transitions whose infos lack ``local_rewards`` / ``global_reward``
        (``ValueError``); when False, missing decompositions are stored as zeros (the team reward is always stored)
    :param agents_leave: Store the alive masks at s and s' with each transition and sample them
    :param n_teams: Teams of agents, each with its global reward: with more than one, ``info["team_rewards"]``
        (n_teams,) is stored and sampled as ``global_rewards`` (batch, n_teams)
    :param observation_dims: Agents padded to one observation width: agent i's real entries are its first
        ``observation_dims[i]``; the rest are stored as zeros, whatever the env wrote. None: no padding
    :param n_steps: Sample n-step returns, as SB3's ``NStepReplayBuffer``: each reward field (the team reward, each
        team's global reward, each agent's local reward) summed over up to ``n_steps`` transitions with discount
        ``gamma``, cut after the episode's end (a truncation bootstraps, as in SB3), and for an agent's local return
        after the transition in which it leaves; ``next_observations``, ``dones`` and ``next_alive`` are those of the
        last transition summed, and ``discounts`` is gamma ** (transitions summed). 1: one-step transitions
    :param gamma: The discount of the n-step sums (the algorithm's)
    """

    local_rewards: np.ndarray
    global_rewards: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        require_decomposed_rewards: bool = True,
        agents_leave: bool = False,
        n_teams: int = 1,
        observation_dims: list[int] | None = None,
        n_steps: int = 1,
        gamma: float = 0.99,
    ):
        if not isinstance(n_steps, int | np.integer) or isinstance(n_steps, bool) or n_steps < 1:
            raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        self.n_steps = int(n_steps)
        self.gamma = float(gamma)
        if optimize_memory_usage:
            raise ValueError("MultiAgentReplayBuffer does not support optimize_memory_usage=True")
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 2:
            raise ValueError(
                f"MultiAgentReplayBuffer needs a Box(n_agents, obs_dim) observation space, got {observation_space}"
            )
        # Skip ReplayBuffer.__init__'s flat allocation; allocate the multi-agent layout instead
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination
        self.require_decomposed_rewards = require_decomposed_rewards
        self.n_agents = int(observation_space.shape[0])
        self.discrete = isinstance(action_space, spaces.MultiDiscrete)
        self.agent_action_dim = action_dim_per_agent(action_space)

        shape = (self.buffer_size, self.n_envs)
        self.observations = np.zeros((*shape, *self.obs_shape), dtype=np.float32)
        self.next_observations = np.zeros((*shape, *self.obs_shape), dtype=np.float32)
        self.actions = np.zeros((*shape, self.n_agents, self.agent_action_dim), dtype=np.float32)
        self.rewards = np.zeros(shape, dtype=np.float32)
        self.local_rewards = np.zeros((*shape, self.n_agents), dtype=np.float32)
        if not isinstance(n_teams, int) or n_teams < 1:
            raise ValueError(f"n_teams must be an int >= 1, got {n_teams!r}")
        self.n_teams = n_teams
        self.global_rewards = np.zeros(shape if n_teams == 1 else (*shape, n_teams), dtype=np.float32)
        self.dones = np.zeros(shape, dtype=np.float32)
        self.timeouts = np.zeros(shape, dtype=np.float32)
        self.agents_leave = agents_leave
        if agents_leave:
            # float32, so that a sample is a view and an index_select like the other fields
            self.alive = np.zeros((*shape, self.n_agents), dtype=np.float32)
            self.next_alive = np.zeros((*shape, self.n_agents), dtype=np.float32)
        self._obs_alive: np.ndarray | None = None
        self.observation_dims = None if observation_dims is None else [int(d) for d in observation_dims]
        #: (n_agents, obs_dim) float32, 0. on padded entries; None without padding
        self._obs_mask: np.ndarray | None = None
        if self.observation_dims is not None:
            if len(self.observation_dims) != self.n_agents:
                raise ValueError(f"observation_dims must have {self.n_agents} entries, got {observation_dims!r}")
            width = self.obs_shape[-1]
            self._obs_mask = (np.arange(width) < np.array(self.observation_dims)[:, None]).astype(np.float32)

    _STORAGE = (
        "observations",
        "next_observations",
        "actions",
        "rewards",
        "local_rewards",
        "global_rewards",
        "dones",
        "timeouts",
    )
    _MASKS = ("alive", "next_alive")

    @classmethod
    def _storage(cls, state: dict[str, Any]) -> tuple[str, ...]:
        return cls._STORAGE + cls._MASKS if state.get("agents_leave", False) else cls._STORAGE

    def __getstate__(self) -> dict[str, Any]:
        """Pickle only the filled rows of a buffer that is not full (``save_replay_buffer`` of a large, young buffer)."""
        state = self.__dict__.copy()
        if not self.full:
            for name in self._storage(state):
                state[name] = state[name][: self.pos].copy()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state.setdefault("agents_leave", False)
        state.setdefault("_obs_alive", None)
        state.setdefault("observation_dims", None)
        state.setdefault("_obs_mask", None)
        state.setdefault("n_teams", 1)
        state.setdefault("n_steps", 1)
        state.setdefault("gamma", 0.99)
        if not state["full"]:
            rows = state["buffer_size"]
            for name in self._storage(state):
                stored = state[name]
                state[name] = np.zeros((rows, *stored.shape[1:]), dtype=stored.dtype)
                state[name][: len(stored)] = stored
        self.__dict__.update(state)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """
        :param obs: (n_envs, n_agents, obs_dim)
        :param next_obs: (n_envs, n_agents, obs_dim), the terminal observation where an episode ended
        :param action: (n_envs, n_agents, act_dim), one-hot for discrete actions
        :param reward: (n_envs,) team reward
        :param done: (n_envs,)
        :param infos: one dict per env, with ``local_rewards`` and ``global_reward`` (and ``alive`` where agents leave)
        """
        expected = (self.n_envs, self.n_agents, self.agent_action_dim)
        if action.shape != expected:
            raise ValueError(f"MultiAgentReplayBuffer.add: action of shape {action.shape}, expected {expected}")
        if self._obs_mask is not None:  # a padded entry is zero
            obs, next_obs = obs * self._obs_mask, next_obs * self._obs_mask
        self.observations[self.pos] = obs
        self.next_observations[self.pos] = next_obs
        self.actions[self.pos] = action
        self.rewards[self.pos] = reward
        self.dones[self.pos] = done
        local, glob = self._decomposed_rewards(infos)
        self.local_rewards[self.pos] = local
        self.global_rewards[self.pos] = glob
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = [info.get("TimeLimit.truncated", False) for info in infos]
        if self.agents_leave:
            if self._obs_alive is None:
                raise RuntimeError("MultiAgentReplayBuffer(agents_leave=True).add: call set_obs_alive(alive) before add")
            self.alive[self.pos] = self._obs_alive
            self.next_alive[self.pos] = alive_from_infos(infos, self.n_agents)
            self._obs_alive = None
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def set_obs_alive(self, alive: np.ndarray) -> None:
        """
        The alive mask of the observations of the next :meth:`add` (the mask at s; ``info["alive"]`` gives the one
        at s'), where agents leave. The algorithm keeps it beside its last observation.

        :param alive: (n_envs, n_agents) bool
        """
        alive = np.asarray(alive)
        if alive.shape != (self.n_envs, self.n_agents):
            raise ValueError(f"set_obs_alive: alive of shape {alive.shape}, expected {(self.n_envs, self.n_agents)}")
        self._obs_alive = alive

    def _decomposed_rewards(self, infos: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
        local = np.zeros((self.n_envs, self.n_agents), dtype=np.float32)
        glob = np.zeros(self.global_rewards.shape[1:], dtype=np.float32)
        global_key = GLOBAL_REWARD_KEY if self.n_teams == 1 else TEAM_REWARDS_KEY
        for i, info in enumerate(infos):
            if LOCAL_REWARDS_KEY in info and global_key in info:
                local[i] = info[LOCAL_REWARDS_KEY]
                if self.n_teams > 1 and np.shape(info[global_key]) != (self.n_teams,):
                    raise ValueError(
                        f"env {i}'s info[{global_key!r}] has shape {np.shape(info[global_key])}, expected ({self.n_teams},)"
                    )
                glob[i] = info[global_key]
            elif self.require_decomposed_rewards and self.n_teams > 1:
                raise ValueError(
                    f"The env's step infos lack the decomposed rewards of its {self.n_teams} teams: "
                    f"info[{LOCAL_REWARDS_KEY!r}] (shape (n_agents,)) and info[{TEAM_REWARDS_KEY!r}] (shape (n_teams,)) are "
                    f"required by this algorithm; got keys {sorted(info)}"
                )
            elif self.require_decomposed_rewards:
                raise ValueError(
                    f"The env's step infos lack the decomposed rewards: info[{LOCAL_REWARDS_KEY!r}] (shape (n_agents,)) and "
                    f"info[{GLOBAL_REWARD_KEY!r}] (float) are required by this algorithm; got keys {sorted(info)}"
                )
        return local, glob

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> MultiAgentReplayBufferSamples:  # type: ignore[override]
        upper_bound = self.buffer_size if self.full else self.pos
        batch_inds = np.random.randint(0, upper_bound, size=batch_size)
        if self.n_steps > 1:
            return self._n_step_samples(batch_inds, np.random.randint(0, high=self.n_envs, size=batch_size), env)
        return self._get_samples(batch_inds, env=env)

    def _n_step_samples(
        self, batch_inds: np.ndarray, env_inds: np.ndarray, env: VecNormalize | None = None
    ) -> MultiAgentReplayBufferSamples:
        """
        The n-step minibatch of the transitions at (``batch_inds``, ``env_inds``) (the class docstring's ``n_steps``).

        :param batch_inds: (batch,) rows of the first transitions
        :param env_inds: (batch,) their envs
        :param env: VecNormalize whose observation statistics normalise the observations, or None
        """
        # the newest row ends every sum: the rows after it are older transitions (or none), as in SB3
        newest = (self.pos - 1) % self.buffer_size
        saved = self.timeouts[newest].copy()
        self.timeouts[newest] = np.maximum(saved, 1.0 - self.dones[newest])
        try:
            steps = np.arange(self.n_steps)
            rows, envs = (batch_inds[:, None] + steps) % self.buffer_size, env_inds[:, None]  # (batch, n_steps)
            ends = (self.dones[rows, envs] + self.timeouts[rows, envs]) > 0
            last = np.where(ends.any(axis=1), ends.argmax(axis=1), self.n_steps - 1)  # (batch,) the last one summed
            discount = (self.gamma**steps).astype(np.float32)  # (n_steps,)
            weights = discount * (steps <= last[:, None])  # (batch, n_steps)
            local_weights = np.broadcast_to(weights[..., None], (*weights.shape, self.n_agents))
            if self.agents_leave:  # agent i's local return ends with the transition it leaves in
                left = self.next_alive[rows, envs] == 0  # (batch, n_steps, n_agents)
                leaves = np.where(left.any(axis=1), left.argmax(axis=1), self.n_steps - 1)  # (batch, n_agents)
                local_weights = local_weights * (steps[None, :, None] <= leaves[:, None, :])
            final_rows = rows[np.arange(len(batch_inds)), last]
            final_dones = self.dones[final_rows, env_inds] * (1.0 - self.timeouts[final_rows, env_inds])
        finally:
            self.timeouts[newest] = saved
        global_rewards = self.global_rewards[rows, envs].reshape(len(batch_inds), self.n_steps, self.n_teams)
        data: dict[str, Any] = {
            "observations": self._normalize_obs(self.observations[batch_inds, env_inds], env),
            "actions": self.actions[batch_inds, env_inds],
            "next_observations": self._normalize_obs(self.next_observations[final_rows, env_inds], env),
            "dones": final_dones.reshape(-1, 1),
            "rewards": (self.rewards[rows, envs] * weights).sum(axis=1).reshape(-1, 1),
            "local_rewards": (self.local_rewards[rows, envs] * local_weights).sum(axis=1),
            "global_rewards": (global_rewards * weights[..., None]).sum(axis=1),
            "discounts": (self.gamma ** (last + 1.0)).reshape(-1, 1),
        }
        if self.agents_leave:
            data |= {"alive": self.alive[batch_inds, env_inds], "next_alive": self.next_alive[final_rows, env_inds]}
        return MultiAgentReplayBufferSamples(**{k: self.to_torch(np.asarray(v, dtype=np.float32)) for k, v in data.items()})

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> MultiAgentReplayBufferSamples:
        env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        if env is None:
            return self._gather(batch_inds * self.n_envs + env_inds)
        # Only dones that are not due to timeouts
        dones = self.dones[batch_inds, env_inds] * (1.0 - self.timeouts[batch_inds, env_inds])
        data: tuple[Any, ...] = (
            self._normalize_obs(self.observations[batch_inds, env_inds], env),
            self.actions[batch_inds, env_inds],
            self._normalize_obs(self.next_observations[batch_inds, env_inds], env),
            dones.reshape(-1, 1),
            self.rewards[batch_inds, env_inds].reshape(-1, 1),
            self.local_rewards[batch_inds, env_inds],
            self.global_rewards[batch_inds, env_inds].reshape(-1, self.n_teams),
        )
        if self.agents_leave:
            data += (self.alive[batch_inds, env_inds], self.next_alive[batch_inds, env_inds])
        return MultiAgentReplayBufferSamples(*(self.to_torch(np.asarray(d, dtype=np.float32)) for d in data))

    def _gather(self, flat_inds: np.ndarray) -> MultiAgentReplayBufferSamples:
        """
        The minibatch at flat indices ``pos * n_envs + env``: one ``index_select`` per field on a torch view of the
        (contiguous, float32) store, straight into the sampled tensors (no intermediate numpy copies).

        :param flat_inds: (batch,) int64
        """
        index = th.from_numpy(flat_inds)
        rows = self.buffer_size * self.n_envs

        def take(array: np.ndarray) -> th.Tensor:
            return th.from_numpy(array).view(rows, *array.shape[2:]).index_select(0, index)

        # Only dones that are not due to timeouts
        dones = take(self.dones).mul_(1.0 - take(self.timeouts))
        data: tuple[th.Tensor, ...] = (
            take(self.observations),
            take(self.actions),
            take(self.next_observations),
            dones.view(-1, 1),
            take(self.rewards).view(-1, 1),
            take(self.local_rewards),
            take(self.global_rewards).view(-1, self.n_teams),
        )
        if self.agents_leave:
            data += (take(self.alive), take(self.next_alive))
        return MultiAgentReplayBufferSamples(*(d.to(self.device) for d in data))

"""The joint view (one Gymnasium env) of any PettingZoo ParallelEnv with a fixed set of homogeneous agents."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv

#: ``f(rewards, infos) -> float``: ``rewards`` (n_agents,) float64 and ``infos`` (one dict per agent), both in the
#: order of ``parallel_env.possible_agents``
GlobalRewardFn = Callable[[np.ndarray, Sequence[dict[str, Any]]], float]
#: ``f(rewards, infos) -> (n_agents,)``, same arguments
LocalRewardsFn = Callable[[np.ndarray, Sequence[dict[str, Any]]], Any]


class PettingZooJointEnv(gym.Env):
    """
    A PettingZoo ``ParallelEnv`` in the joint view that MADDPG and DE-MADDPG learn from.

    - observation: ``Box(n_agents, obs_dim)``, row i = agent i's observation (agents in ``possible_agents`` order);
    - action: ``MultiDiscrete([k] * n_agents)`` for ``Discrete(k)`` agents, ``Box(n_agents, act_dim)`` for ``Box``
      agents; row i goes to agent i;
    - reward: the team total, ``global + sum(local)``; ``info["local_rewards"]`` (n_agents,) holds the local
      rewards (by default the agents' rewards), ``info["global_reward"]`` the global one (by default their mean);
      ``info["is_success"]`` is set when every agent's info carries ``is_success`` (True when all are), and
      ``info["agent_infos"]`` is the list of the agents' infos.

    The agents must be homogeneous: ``agents == possible_agents`` after every reset, one observation space (a 1-D
    ``Box``) and one action space (``Discrete`` starting at 0, or a bounded 1-D ``Box``) for all. Agents whose
    spaces differ raise ``ValueError`` naming them.

    Agents may leave before the others: an agent that terminates or is truncated while others go on keeps its
    reward of that step, and from the next observation on its row is zeros, its rewards 0 and its action ignored.
    ``info["alive"]`` (n_agents,) bool says who is still in the episode after each step (all True after a reset); the
    episode ends when the last agents finish (terminated if they all terminated). An agent that joins mid-episode
    raises ``RuntimeError`` naming it. Agents may leave, or be absent from an episode's start (as ``uav_cluster``'s
    with ``min_uavs``: their rows are zeros from the start), only with ``agents_can_leave=True``: the algorithms read
    that declaration and store the alive masks with each transition. Without it an agent that leaves raises
    ``RuntimeError`` naming it.

    Example, the UAV cluster's PettingZoo face, whose agents' rewards are ``local_i + global`` (the decomposition
    then equals ``UAVClusterEnv``'s)::

        PettingZooJointEnv(
            uav_cluster.parallel_env(),
            global_reward=lambda rewards, infos: infos[0]["global_reward"],
            local_rewards=lambda rewards, infos: [info["local_reward"] for info in infos],
        )

    :param parallel_env: The PettingZoo ``ParallelEnv`` (not yet reset is fine)
    :param global_reward: ``f(rewards, infos) -> float``, the global reward of a step from the agents' rewards
        ((n_agents,) float64) and infos (one dict per agent), both in ``possible_agents`` order. None: the mean of
        the agents' rewards
    :param local_rewards: ``f(rewards, infos) -> (n_agents,)``, the local rewards of a step, same arguments. None:
        the agents' rewards. Give it when the agents' rewards already include the global reward
    :param agents_can_leave: Declare that agents may leave before the episode ends, or be absent from its start (the
        learners' ``agents_leave`` follows it); False refuses both. None: the ParallelEnv's own ``agents_can_leave``
        attribute where it has one (``uav_cluster.parallel_env``'s), else False
    """

    def __init__(
        self,
        parallel_env: ParallelEnv,
        global_reward: GlobalRewardFn | None = None,
        local_rewards: LocalRewardsFn | None = None,
        agents_can_leave: bool | None = None,
    ) -> None:
        super().__init__()
        if agents_can_leave is None:  # as the ParallelEnv declares (uav_cluster's does), else no
            agents_can_leave = bool(getattr(parallel_env, "agents_can_leave", False))
        if not isinstance(agents_can_leave, bool):
            raise ValueError(f"agents_can_leave must be None or a bool, got {agents_can_leave!r}")
        self.agents_can_leave = agents_can_leave
        self.parallel_env = parallel_env
        self.global_reward_fn = global_reward
        self.local_rewards_fn = local_rewards
        self.possible_agents: list[Any] = list(parallel_env.possible_agents)
        if len(self.possible_agents) == 0:
            raise ValueError("the ParallelEnv has no possible_agents")
        self.n_agents = len(self.possible_agents)
        first = self.possible_agents[0]
        obs_space = parallel_env.observation_space(first)
        act_space = parallel_env.action_space(first)
        for agent in self.possible_agents[1:]:
            if parallel_env.observation_space(agent) != obs_space:
                raise ValueError(
                    f"agent {agent!r} has observation space {parallel_env.observation_space(agent)}, agent {first!r} "
                    f"{obs_space}: the joint view needs agents that share spaces"
                )
            if parallel_env.action_space(agent) != act_space:
                raise ValueError(
                    f"agent {agent!r} has action space {parallel_env.action_space(agent)}, agent {first!r} {act_space}: "
                    f"the joint view needs agents that share spaces"
                )
        if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"the agents' observation space must be a 1-D Box, got {obs_space} (agent {first!r})")
        n = self.n_agents
        self.observation_space = spaces.Box(
            np.broadcast_to(obs_space.low, (n, *obs_space.shape)),
            np.broadcast_to(obs_space.high, (n, *obs_space.shape)),
            dtype=obs_space.dtype,  # type: ignore[arg-type]
        )
        self.discrete = isinstance(act_space, spaces.Discrete)
        if isinstance(act_space, spaces.Discrete):
            if act_space.start != 0:
                raise ValueError(f"the agents' Discrete action space must start at 0, got {act_space} (agent {first!r})")
            self.action_space: spaces.Space[Any] = spaces.MultiDiscrete([int(act_space.n)] * n)
        elif isinstance(act_space, spaces.Box) and len(act_space.shape) == 1:
            self.action_space = spaces.Box(
                np.broadcast_to(act_space.low, (n, *act_space.shape)),
                np.broadcast_to(act_space.high, (n, *act_space.shape)),
                dtype=act_space.dtype,  # type: ignore[arg-type]
            )
        else:
            raise ValueError(f"the agents' action space must be Discrete or a 1-D Box, got {act_space} (agent {first!r})")
        self._agent_action_space = act_space
        self._agent_obs_shape: tuple[int, ...] = tuple(obs_space.shape)
        self.render_mode = getattr(parallel_env, "render_mode", None)
        self.metadata = dict(getattr(parallel_env, "metadata", {}) or {})
        self._running = False
        #: (n_agents,) bool: the agents still in the episode
        self.alive = np.zeros(n, dtype=bool)

    def _joint_obs(self, observations: dict[Any, Any], rows: np.ndarray) -> np.ndarray:
        """The joint observation: the listed agents' observations, zeros for the others."""
        dtype = self.observation_space.dtype
        obs = np.zeros((self.n_agents, *self._agent_obs_shape), dtype=dtype)
        for i in np.flatnonzero(rows):
            agent = self.possible_agents[i]
            if agent not in observations:
                raise RuntimeError(f"agent {agent!r} gave no observation while in the episode")
            obs[i] = np.asarray(observations[agent], dtype=dtype)
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        observations, infos = self.parallel_env.reset(seed=seed, options=options)
        agents = list(self.parallel_env.agents)
        unknown = [agent for agent in agents if agent not in self.possible_agents]
        if unknown:
            raise RuntimeError(f"after reset agent {unknown[0]!r} is in the episode but not in possible_agents")
        present = np.array([agent in agents for agent in self.possible_agents])
        if not present.all() and not self.agents_can_leave:
            absent = [agent for agent, here in zip(self.possible_agents, present) if not here]
            raise RuntimeError(
                f"after reset the agents are {agents}, not possible_agents {self.possible_agents} (agent {absent[0]!r}); "
                "an env whose agents may be absent from the start needs agents_can_leave=True"
            )
        self._running = True
        self.alive = present
        info = {"agent_infos": [infos.get(agent, {}) for agent in self.possible_agents], "alive": self.alive.copy()}
        return self._joint_obs(observations, self.alive), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._running:
            raise RuntimeError("the episode is over (or never started): call reset() before step()")
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        live = [(i, agent) for i, agent in enumerate(self.possible_agents) if self.alive[i]]
        if self.discrete:
            actions = {agent: int(action[i]) for i, agent in live}
        else:
            actions = {
                agent: action[i].astype(self._agent_action_space.dtype, copy=False)  # type: ignore[arg-type]
                for i, agent in live
            }
        observations, rewards, terminations, truncations, infos = self.parallel_env.step(actions)
        for agent in list(rewards) + list(terminations):
            if agent not in actions:
                raise RuntimeError(
                    f"agent {agent!r} joined the episode after it started: the joint view takes agents that leave, "
                    "not agents that are added"
                )
        for _, agent in live:
            if agent not in rewards or agent not in terminations or agent not in truncations:
                raise RuntimeError(f"agent {agent!r} gave no reward, termination or truncation while in the episode")
        terminated_flags = np.array([bool(terminations.get(agent, False)) for agent in self.possible_agents])
        truncated_flags = np.array([bool(truncations.get(agent, False)) for agent in self.possible_agents])
        finished = self.alive & (terminated_flags | truncated_flags)
        remaining = self.alive & ~finished
        episode_over = not remaining.any()
        if finished.any() and not episode_over and not self.agents_can_leave:
            raise RuntimeError(
                f"agent {self.possible_agents[int(np.argmax(finished))]!r} left the episode before the others, but this "
                "PettingZooJointEnv was made with agents_can_leave=False: pass agents_can_leave=True, so that the "
                "learners store who is in the episode"
            )
        last = self.alive  # the agents that were in this step
        terminated = episode_over and bool(terminated_flags[last].all())
        truncated = episode_over and not terminated
        obs = self._joint_obs(observations, remaining if not episode_over else last)
        self.alive = remaining if not episode_over else last.copy()
        # An agent's reward counts in the step it leaves in; it is 0 once it has left.
        agents = enumerate(self.possible_agents)
        agent_rewards = np.array([float(rewards[agent]) if last[i] else 0.0 for i, agent in agents])
        agent_infos = [infos.get(agent, {}) if last[i] else {} for i, agent in enumerate(self.possible_agents)]
        if self.local_rewards_fn is None:
            local = agent_rewards
        else:
            local = np.asarray(self.local_rewards_fn(agent_rewards, agent_infos), dtype=np.float64)
            if local.shape != (self.n_agents,):
                raise ValueError(f"local_rewards must return shape ({self.n_agents},), got {local.shape}")
        if self.global_reward_fn is None:
            global_reward = float(agent_rewards.mean())
        else:
            global_reward = float(self.global_reward_fn(agent_rewards, agent_infos))
        info: dict[str, Any] = {
            "local_rewards": local,
            "global_reward": global_reward,
            "agent_infos": agent_infos,
            "alive": self.alive.copy(),
        }
        stepped = [agent_info for agent_info, was_in in zip(agent_infos, last) if was_in]  # the agents of this step
        if all("is_success" in agent_info for agent_info in stepped):
            info["is_success"] = all(bool(agent_info["is_success"]) for agent_info in stepped)
        if terminated or truncated:
            self._running = False
        return obs, float(global_reward + local.sum()), terminated, truncated, info

    def render(self) -> Any:
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()

"""
One policy for every agent of a PettingZoo env, through SuperSuit: the env as an SB3 VecEnv with one entry per agent
(:func:`shared_policy_vec_env`, :func:`shared_team_vec_env`), and the model trained there as a policy of the joint
view (:class:`SharedTeamPolicy`). Shared PPO of the experiments trains this way.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_demaddpg.pettingzoo.ids import make_parallel_env
from sb3_demaddpg.pettingzoo.joint_env import PettingZooJointEnv

JOINT_VIEW_KWARGS = frozenset({"teams", "opponents", "agents_can_leave"})
"""The keywords of a PettingZoo id that the joint view takes; the others go to ``parallel_env``."""


class TeamEnvFacts(NamedTuple):
    """What a run needs to know of a PettingZoo env in the joint view."""

    n_agents: int  # agents in the joint view (the learning teams')
    team_names: tuple[str, ...]  # the learning teams
    agent_teams: tuple[int, ...]  # each agent's team index
    observation_dims: tuple[int, ...]
    action_dims: tuple[int, ...]  # each agent's moves (discrete) or action size (Box)
    discrete: bool

    @classmethod
    def of(cls, env: PettingZooJointEnv) -> TeamEnvFacts:
        """
        The facts of a joint view.

        :param env: the joint view
        """
        return cls(
            n_agents=env.n_agents,
            team_names=tuple(env.team_names),
            agent_teams=tuple(int(k) for k in env.agent_teams),
            observation_dims=tuple(int(d) for d in env.observation_dims),
            action_dims=tuple(int(d) for d in env.action_dims),
            discrete=bool(env.discrete),
        )


class _SuperSuitVecEnv(VecEnv):
    """
    SuperSuit's vectorised PettingZoo env (a gymnasium ``VectorEnv`` with one entry per agent) as an SB3 VecEnv
    that SB3 can seed (``seed()`` applies at the next reset, as SB3's VecEnvs do) and that marks time-limit
    truncation in ``info["TimeLimit.truncated"]``, so that PPO bootstraps truncated episodes.
    """

    def __init__(self, venv: Any) -> None:
        self.venv = venv
        super().__init__(venv.num_envs, venv.observation_space, venv.action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        obs, infos = self.venv.reset(seed=seed)
        self.reset_infos = list(infos)
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> Any:
        obs, rewards, terminations, truncations, infos = self.venv.step(self._actions)
        terminations, truncations = np.asarray(terminations, dtype=bool), np.asarray(truncations, dtype=bool)
        dones = terminations | truncations
        for i in np.flatnonzero(dones):
            infos[i]["TimeLimit.truncated"] = bool(truncations[i] and not terminations[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in range(self.num_envs)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError(f"cannot set {attr_name!r} on a SuperSuit vector env")

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        raise AttributeError(f"a SuperSuit vector env has no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * self.num_envs


def _black_death(parallel_env: ParallelEnv) -> ParallelEnv:
    """
    SuperSuit's ``black_death_v3`` with the episode's end fixed: it ends when the wrapped env's ``agents`` is empty.

    ``black_death_v3`` (SuperSuit 3.11) ends an episode only in a step in which every agent still in it is both
    terminated and truncated, so an episode that ends by truncation, or by termination alone, never ends for it, and
    the next step goes to a finished env.
    """
    from supersuit.multiagent_wrappers.black_death import black_death_par

    class BlackDeath(black_death_par):
        def step(self, actions: dict[str, Any]) -> tuple[dict[str, Any], ...]:
            obs, rewards, _, _, infos = super().step(actions)
            done = not self.env.agents  # PettingZoo's end of an episode: nobody left
            dones = dict.fromkeys(self.agents, done)
            if done:
                self.agents.clear()
            return obs, rewards, dones, dict(dones), infos

    return BlackDeath(parallel_env)


def shared_policy_vec_env(parallel_env: ParallelEnv, n_envs: int, seed: int, black_death: bool = False) -> VecEnv:
    """
    ``n_envs`` copies of a PettingZoo ``ParallelEnv`` as one SB3 VecEnv with one entry per agent, through SuperSuit,
    for one policy shared by all agents (copy c holds entries ``c * n .. c * n + n - 1``).

    :param parallel_env: The env; its agents must share their spaces
    :param n_envs: Copies
    :param seed: Copy c starts from seed ``seed + c``
    :param black_death: Agents leave before the episode ends: SuperSuit's ``black_death_v3`` keeps a departed agent's
        entry, with zero observations and rewards, until the others finish (with the end of an episode fixed:
        :func:`_black_death`)
    """
    import supersuit as ss

    if black_death:
        parallel_env = _black_death(parallel_env)
    markov = ss.pettingzoo_env_to_vec_env_v1(parallel_env)
    env = _SuperSuitVecEnv(ss.concat_vec_envs_v1(markov, n_envs, num_cpus=0, base_class="gymnasium"))
    # SuperSuit copies one env n_envs times; each copy must get its own seed (seed + c) before the first reset
    env.seed(seed)
    return env


def shared_team_vec_env(env_id: str, n_envs: int, seed: int, env_kwargs: Mapping[str, Any]) -> VecEnv:
    """
    ``n_envs`` copies of a PettingZoo id's ``parallel_env`` as one SB3 VecEnv with one entry per agent, for one policy
    shared by every agent (shared PPO), through SuperSuit: ``pad_observations_v0`` and ``pad_action_space_v0`` where
    the agents' spaces differ (a padded move of an agent with fewer moves is its move 0), and ``agent_indicator_v0``
    (a one-hot of the agent's index appended to its observation) where there are several agents, so that the shared
    network can tell them apart. Every team learns: ``opponents`` is refused.

    :param env_id: a PettingZoo id
    :param n_envs: copies
    :param seed: copy c starts from seed ``seed + c``
    :param env_kwargs: the id's keywords (the joint view's ``teams`` are only used for evaluation)
    """
    import supersuit as ss

    if env_kwargs.get("opponents"):
        raise ValueError(
            "env_kwargs['opponents']: shared PPO trains one network for every agent of the env, so no team can be fixed"
        )
    parallel_kwargs = {key: value for key, value in env_kwargs.items() if key not in JOINT_VIEW_KWARGS}
    parallel_env = make_parallel_env(env_id, **parallel_kwargs)
    agents = parallel_env.possible_agents
    if len({repr(parallel_env.observation_space(agent)) for agent in agents}) > 1:
        parallel_env = ss.pad_observations_v0(parallel_env)
    if len({repr(parallel_env.action_space(agent)) for agent in agents}) > 1:
        parallel_env = ss.pad_action_space_v0(parallel_env)
    if len(agents) > 1:
        parallel_env = ss.agent_indicator_v0(parallel_env)
    return shared_policy_vec_env(parallel_env, n_envs, seed)


class SharedTeamPolicy:
    """
    A model of :func:`shared_team_vec_env` as a joint-view policy of the same id: agent i's row of the joint
    observation (its observation padded with zeros, as ``pad_observations_v0`` pads it) gets its one-hot index appended
    (as ``agent_indicator_v0``), and a move the agent does not have becomes its move 0 (as ``pad_action_space_v0``).

    :param model: the shared model
    :param facts: the joint view's agents
    """

    def __init__(self, model: BaseAlgorithm, facts: TeamEnvFacts) -> None:
        self.model, self.facts = model, facts
        n = facts.n_agents
        self.indicator = np.eye(n, dtype=np.float32) if n > 1 else np.zeros((1, 0), dtype=np.float32)
        width = max(facts.observation_dims) + self.indicator.shape[1]
        model_width = int(model.observation_space.shape[0])  # type: ignore[index]
        if model_width != width:
            raise ValueError(f"the model observes {model_width} entries; this env's agents give {width} with their indices")
        self.nvec = np.array(facts.action_dims)

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None, deterministic: bool = False
    ) -> tuple[np.ndarray, Any]:
        """
        Every agent's move from its own row, as SB3's ``predict``.

        :param observation: (n_agents, obs_dim) or (batch, n_agents, obs_dim)
        :return: (n_agents,) moves, or (n_agents, act_dim) Box actions (with a batch axis where given one)
        """
        obs = np.asarray(observation, dtype=np.float32)
        indicator = np.broadcast_to(self.indicator, (*obs.shape[:-1], self.indicator.shape[1]))
        rows = np.concatenate([obs, indicator], axis=-1)
        actions, _ = self.model.predict(rows.reshape(-1, rows.shape[-1]), deterministic=deterministic)
        if self.facts.discrete:
            moves = np.asarray(actions).reshape(obs.shape[:-1])
            return np.where(moves < self.nvec, moves, 0), state
        space = self.model.action_space
        assert isinstance(space, spaces.Box)
        return np.asarray(actions).reshape(*obs.shape[:-1], *space.shape), state

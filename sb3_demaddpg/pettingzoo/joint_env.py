"""The joint view (one Gymnasium env) of any PettingZoo ParallelEnv: agents of different sizes, teams, fixed opponents."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv

from sb3_demaddpg.pettingzoo.teams import resolve_teams

#: ``f(rewards, infos) -> float or (n_teams,)``: ``rewards`` (n_agents,) float64 and ``infos`` (one dict per agent),
#: both in the order of the joint view's ``possible_agents``; one global reward per team (a float for one team)
GlobalRewardFn = Callable[[np.ndarray, Sequence[dict[str, Any]]], Any]
#: ``f(rewards, infos) -> (n_agents,)``, same arguments
LocalRewardsFn = Callable[[np.ndarray, Sequence[dict[str, Any]]], Any]
#: A fixed team's policy: ``f(observations) -> actions``, dicts keyed by the team's agents in the episode
ScriptedPolicy = Callable[[dict[Any, np.ndarray]], Mapping[Any, Any]]


class _Predictor(Protocol):
    agent_names: list[str] | None
    observation_space: spaces.Space[Any]

    def predict(self, observation: np.ndarray, deterministic: bool = ...) -> tuple[np.ndarray, Any]: ...


Opponent = Literal["random"] | ScriptedPolicy | _Predictor


class ModelOpponent:
    """
    Agents played by a saved model of this package (MADDPG or DE-MADDPG): each agent's action from its own actor.

    The model must have been trained on a joint view that holds these agents (it records its ``agent_names``); its
    actors are decentralised, so agent i's action depends on its own observation only and the others' rows are zeros.

    :param model: The model, e.g. ``MADDPG.load(path)``
    """

    def __init__(self, model: _Predictor) -> None:
        names = getattr(model, "agent_names", None)
        if not names:
            raise ValueError(
                "an opponent model must record its agents (agent_names): one of this package's models trained on a "
                "PettingZooJointEnv"
            )
        self.model = model
        self.agent_names = list(names)
        self.obs_shape = tuple(model.observation_space.shape or ())

    def __call__(self, observations: dict[Any, np.ndarray]) -> dict[Any, Any]:
        missing = [agent for agent in observations if agent not in self.agent_names]
        if missing:
            raise ValueError(f"the opponent model was trained with agents {self.agent_names}, not {missing}")
        joint = np.zeros(self.obs_shape, dtype=np.float32)
        for agent, obs in observations.items():
            joint[self.agent_names.index(agent), : len(obs)] = obs
        actions, _ = self.model.predict(joint, deterministic=True)
        return {agent: actions[self.agent_names.index(agent)] for agent in observations}


class PettingZooJointEnv(gym.Env):
    """
    A PettingZoo ``ParallelEnv`` in the joint view that MADDPG and DE-MADDPG learn from.

    - observation: ``Box(n_agents, obs_dim)``, row i = agent i's observation (agents in ``possible_agents`` order).
      Agents whose observations differ in size are padded: agent i's row holds its observation in its first
      ``observation_dims[i]`` entries and zeros after them (bounds [0, 0]);
    - action: ``MultiDiscrete(nvec)`` for ``Discrete`` agents (``nvec[i]`` = agent i's moves), ``Box(n_agents,
      act_dim)`` for ``Box`` agents, padded like the observations (agent i acts with its first ``action_dims[i]``
      entries; the padded ones have bounds [0, 0] and are ignored); row i goes to agent i. All agents' action spaces
      are of one kind;
    - teams: every agent is in exactly one team (``teams``; one team of all by default). Agent i's reward r_i is
      split into its team's global reward g_T (by default the mean reward of the team's agents in the step) and its
      local reward l_i = r_i - g_T, so that the team's reward is counted once;
    - reward: the sum over teams of each team's total, g_T + sum of its agents' l_i. ``info["local_rewards"]``
      (n_agents,) holds the l_i, ``info["team_rewards"]`` (n_teams,) the g_T, ``info["global_reward"]`` their sum,
      ``info["agent_rewards"]`` (n_agents,) the agents' own rewards r_i; ``info["is_success"]`` is set when every
      agent's info carries ``is_success`` (True when all are), and ``info["agent_infos"]`` is the list of the agents'
      infos;
    - opponents: a team may be played by a fixed policy (``opponents``): its agents are then not in the joint view, the
      env acts for them, and ``info["opponent_rewards"]`` holds their rewards by agent.

    The env declares what the learners read: ``observation_dims``, ``action_dims``, ``team_names``, ``agent_teams``
    (each agent's team index) and ``agents_can_leave``.

    Agents may leave before the others: an agent that terminates or is truncated while others go on keeps its
    reward of that step, and from the next observation on its row is zeros, its rewards 0 and its action ignored.
    ``info["alive"]`` (n_agents,) bool says who is still in the episode after each step (all True after a reset); the
    episode ends when the last agents of the view finish (terminated if they all terminated). An agent that joins
    mid-episode raises ``RuntimeError`` naming it. Agents may leave, or be absent from an episode's start (as
    ``uav_cluster``'s with ``min_uavs``: their rows are zeros from the start), only with ``agents_can_leave=True``: the
    algorithms read that declaration and store the alive masks with each transition. Without it an agent that leaves
    raises ``RuntimeError`` naming it.

    Example, ``simple_tag`` with the shipped team table and the adversaries moving at random::

        from mpe2 import simple_tag_v4
        from sb3_demaddpg.pettingzoo.teams import scenario_teams

        parallel_env = simple_tag_v4.parallel_env()
        teams = scenario_teams("simple_tag_v4", parallel_env.possible_agents)
        PettingZooJointEnv(parallel_env, teams=teams, opponents={"adversaries": "random"})

    The UAV cluster's PettingZoo face, whose agents' rewards are ``local_i + global`` (the decomposition then equals
    ``UAVClusterEnv``'s)::

        PettingZooJointEnv(
            uav_cluster.parallel_env(),
            global_reward=lambda rewards, infos: infos[0]["global_reward"],
            local_rewards=lambda rewards, infos: [info["local_reward"] for info in infos],
        )

    :param parallel_env: The PettingZoo ``ParallelEnv`` (not yet reset is fine)
    :param teams: Each team's members, agent names or shell-style patterns (:func:`.teams.resolve_teams`);
        every agent in exactly one team. None: one team, ``"team"``, of all agents
    :param opponents: Teams played by a fixed policy while the others learn, by team name: ``"random"`` (uniform
        actions), a function ``f(observations) -> actions`` (dicts keyed by the team's agents in the episode), or a
        model of this package that was trained on these agents (:class:`ModelOpponent`). None: every team learns
    :param global_reward: ``f(rewards, infos) -> float or (n_teams,)``, each learning team's global reward of a step
        from the agents' rewards ((n_agents,) float64, 0 for agents that have left) and infos (one dict per agent),
        both in ``possible_agents`` order. None: each team's mean reward over its agents in the step
    :param local_rewards: ``f(rewards, infos) -> (n_agents,)``, the local rewards of a step, same arguments. None: each
        agent's reward minus its team's global reward. Give it when the agents' rewards are ``local + global`` and the
        local parts are in their infos
    :param agents_can_leave: Declare that agents may leave before the episode ends, or be absent from its start (the
        learners' ``agents_leave`` follows it); False refuses both. None: the ParallelEnv's own ``agents_can_leave``
        attribute where it has one (``uav_cluster.parallel_env``'s), else False
    """

    def __init__(
        self,
        parallel_env: ParallelEnv,
        teams: Mapping[str, Sequence[str]] | None = None,
        opponents: Mapping[str, Opponent] | None = None,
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
        all_agents = list(parallel_env.possible_agents)
        if len(all_agents) == 0:
            raise ValueError("the ParallelEnv has no possible_agents")
        resolved = {"team": all_agents} if teams is None else resolve_teams(all_agents, teams)
        opponents = dict(opponents or {})
        unknown = [team for team in opponents if team not in resolved]
        if unknown:
            raise ValueError(f"opponents names teams {unknown}, which are not among the teams {list(resolved)}")
        if len(opponents) == len(resolved):
            raise ValueError(f"opponents fixes every team ({list(resolved)}): at least one team must learn")
        #: The fixed teams' policies and agents
        self.opponents: dict[str, ScriptedPolicy] = {team: self._opponent(team, p) for team, p in opponents.items()}
        self.opponent_agents: dict[str, list[Any]] = {team: resolved[team] for team in opponents}
        #: The fixed teams' agents, in the ParallelEnv's order
        self.opponent_agent_list: list[Any] = [agent for agent in all_agents if any(agent in resolved[t] for t in opponents)]
        #: The agents in the joint view (the learning teams'), in the ParallelEnv's order
        self.possible_agents: list[Any] = [agent for agent in all_agents if agent not in self.opponent_agent_list]
        #: The learning teams, and each agent's team index into them
        self.team_names: tuple[str, ...] = tuple(team for team in resolved if team not in opponents)
        self.agent_teams: np.ndarray = np.array(
            [next(k for k, team in enumerate(self.team_names) if agent in resolved[team]) for agent in self.possible_agents]
        )
        self.n_teams = len(self.team_names)
        self.n_agents = len(self.possible_agents)
        #: (n_teams, n_agents) bool membership, and each team's mean as weights on the agents' rewards
        self._team_members = self.agent_teams[None, :] == np.arange(self.n_teams)[:, None]
        self._team_means = self._team_members / self._team_members.sum(axis=1, keepdims=True)
        self._build_spaces(
            [parallel_env.observation_space(agent) for agent in self.possible_agents],
            [parallel_env.action_space(agent) for agent in self.possible_agents],
        )
        self.render_mode = getattr(parallel_env, "render_mode", None)
        self.metadata = dict(getattr(parallel_env, "metadata", {}) or {})
        self._running = False
        #: (n_agents,) bool: the agents still in the episode
        self.alive = np.zeros(self.n_agents, dtype=bool)
        self._live: list[tuple[int, Any]] = []
        self._opponent_obs: dict[Any, np.ndarray] = {}
        self._action_shape = self.action_space.shape
        self._obs_shape = (self.n_agents, max(self.observation_dims))

    def _build_spaces(self, obs_spaces: list[spaces.Space[Any]], act_spaces: list[spaces.Space[Any]]) -> None:
        """The joint spaces of the agents' own ones, padded to the widest; ``ValueError`` naming an agent they refuse."""
        n = self.n_agents
        self._check_agent_spaces(obs_spaces, act_spaces)
        boxes = [space for space in obs_spaces if isinstance(space, spaces.Box)]
        #: Each agent's observation size; agent i's row holds its observation in its first observation_dims[i]
        #: entries and zeros after them (the learners read this declaration and mask the padding out)
        self.observation_dims: tuple[int, ...] = tuple(int(space.shape[0]) for space in boxes)
        obs_width = max(self.observation_dims)
        obs_dtype = np.result_type(*[space.dtype for space in boxes])
        low = np.zeros((n, obs_width), dtype=obs_dtype)
        high = np.zeros((n, obs_width), dtype=obs_dtype)
        for i, (dim, box) in enumerate(zip(self.observation_dims, boxes)):
            low[i, :dim], high[i, :dim] = box.low, box.high
        self.observation_space = spaces.Box(low, high, dtype=obs_dtype)  # type: ignore[arg-type]
        self.discrete = isinstance(act_spaces[0], spaces.Discrete)
        if self.discrete:
            self.action_dims: tuple[int, ...] = tuple(int(space.n) for space in act_spaces)  # type: ignore[attr-defined]
            self.action_space: spaces.Space[Any] = spaces.MultiDiscrete(list(self.action_dims))
        else:
            #: Each agent's action size; agent i acts with the first action_dims[i] entries of its row (the padded
            #: entries have the bounds [0, 0])
            act_boxes = [space for space in act_spaces if isinstance(space, spaces.Box)]
            self.action_dims = tuple(int(space.shape[0]) for space in act_boxes)
            act_dtype = np.result_type(*[space.dtype for space in act_boxes])
            act_low = np.zeros((n, max(self.action_dims)), dtype=act_dtype)
            act_high = np.zeros((n, max(self.action_dims)), dtype=act_dtype)
            for i, (dim, box) in enumerate(zip(self.action_dims, act_boxes)):
                act_low[i, :dim], act_high[i, :dim] = box.low, box.high
            self.action_space = spaces.Box(act_low, act_high, dtype=act_dtype)  # type: ignore[arg-type]
        self._agent_action_spaces = act_spaces

    def _check_agent_spaces(self, obs_spaces: list[spaces.Space[Any]], act_spaces: list[spaces.Space[Any]]) -> None:
        """A ``ValueError`` naming the first agent whose spaces the joint view does not take, or the agents of two kinds."""
        for agent, space in zip(self.possible_agents, obs_spaces):
            if not isinstance(space, spaces.Box) or len(space.shape) != 1:
                raise ValueError(f"agent {agent!r}'s observation space must be a 1-D Box, got {space}")
        for agent, space in zip(self.possible_agents, act_spaces):
            if isinstance(space, spaces.Discrete):
                if space.start != 0:
                    raise ValueError(f"agent {agent!r}'s Discrete action space must start at 0, got {space}")
            elif not (isinstance(space, spaces.Box) and len(space.shape) == 1):
                raise ValueError(
                    f"agent {agent!r}'s action space is {space}; the joint view takes Discrete or 1-D Box action spaces"
                )
            elif not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
                raise ValueError(f"agent {agent!r}'s Box action space must be bounded, got {space}")
        kinds = {isinstance(space, spaces.Discrete) for space in act_spaces}
        if len(kinds) > 1:
            is_discrete = [isinstance(space, spaces.Discrete) for space in act_spaces]
            discrete = [agent for agent, flag in zip(self.possible_agents, is_discrete) if flag]
            others = [agent for agent, flag in zip(self.possible_agents, is_discrete) if not flag]
            raise ValueError(
                f"agents {discrete} have Discrete action spaces and agents {others} Box ones: the joint view takes one kind"
            )

    def _opponent(self, team: str, policy: Opponent) -> ScriptedPolicy:
        """A fixed team's policy as a function of its agents' observations."""
        if isinstance(policy, str):
            if policy != "random":
                raise ValueError(f"opponents[{team!r}] must be 'random', a function or a model, got {policy!r}")
            return self._random_actions
        if hasattr(policy, "predict"):
            return ModelOpponent(policy)  # type: ignore[arg-type]
        if callable(policy):
            return policy
        raise ValueError(f"opponents[{team!r}] must be 'random', a function or a model, got {policy!r}")

    def _random_actions(self, observations: dict[Any, np.ndarray]) -> dict[Any, Any]:
        """Uniform actions of the given agents, from the env's seeded generator."""
        actions: dict[Any, Any] = {}
        for agent in observations:
            space = self.parallel_env.action_space(agent)
            if isinstance(space, spaces.Discrete):
                actions[agent] = int(space.start + self.np_random.integers(space.n))
            else:
                actions[agent] = self.np_random.uniform(space.low, space.high).astype(space.dtype)
        return actions

    def _joint_obs(self, observations: dict[Any, Any], rows: list[tuple[int, Any]]) -> np.ndarray:
        """The joint observation: the listed agents' (row, agent) observations, zeros for the others."""
        obs = np.zeros(self._obs_shape, dtype=self.observation_space.dtype)
        dims = self.observation_dims
        for i, agent in rows:
            if agent not in observations:
                raise RuntimeError(f"agent {agent!r} gave no observation while in the episode")
            obs[i, : dims[i]] = observations[agent]
        return obs

    def _keep_opponent_obs(self, observations: dict[Any, Any]) -> None:
        """The fixed agents' observations, which their policies act on at the next step."""
        in_episode = set(self.parallel_env.agents)
        self._opponent_obs = {
            a: np.asarray(observations[a]) for a in self.opponent_agent_list if a in in_episode and a in observations
        }

    def _opponent_actions(self) -> dict[Any, Any]:
        actions: dict[Any, Any] = {}
        for team, policy in self.opponents.items():
            observations = {a: self._opponent_obs[a] for a in self.opponent_agents[team] if a in self._opponent_obs}
            if not observations:
                continue
            chosen = policy(observations)
            for agent in observations:
                if agent not in chosen:
                    raise RuntimeError(f"the policy of team {team!r} gave no action for agent {agent!r}")
                space = self.parallel_env.action_space(agent)
                action = chosen[agent]
                if isinstance(space, spaces.Discrete):
                    actions[agent] = int(action)
                else:  # a model's row is padded to its widest agent
                    actions[agent] = np.asarray(action, dtype=space.dtype).reshape(-1)[: space.shape[0]]
        return actions

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        observations, infos = self.parallel_env.reset(seed=seed, options=options)
        agents = [agent for agent in self.parallel_env.agents if agent not in self.opponent_agent_list]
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
        #: The (row, agent) pairs still in the episode
        self._live = [(i, agent) for i, agent in enumerate(self.possible_agents) if present[i]]
        self._keep_opponent_obs(observations)
        info = {"agent_infos": [infos.get(agent, {}) for agent in self.possible_agents], "alive": self.alive.copy()}
        return self._joint_obs(observations, self._live), info

    def _agent_actions(self, action: np.ndarray, live: list[tuple[int, Any]]) -> dict[Any, Any]:
        """
        The PettingZoo actions of the agents in the episode, from the joint action: a move of ``Discrete(k)`` must be a
        whole number in [0, k) (an integer-valued float is taken as that integer), a ``Box`` action must lie within its
        bounds; anything else is refused (``ValueError`` naming the agent, its space and the value), never clipped.
        """
        actions: dict[Any, Any] = {}
        for i, agent in live:
            space = self._agent_action_spaces[i]
            if self.discrete:
                move = action[i].item()
                n = int(space.n)  # type: ignore[attr-defined]
                if not (math.isfinite(move) and float(move).is_integer() and 0 <= move < n):
                    raise ValueError(f"agent {agent!r}'s move must be an int in [0, {n}) for its space {space}, got {move!r}")
                actions[agent] = int(move)
            else:  # agent i's own entries of its row
                box = action[i, : self.action_dims[i]].astype(space.dtype)  # type: ignore[arg-type]
                low, high = space.low, space.high  # type: ignore[attr-defined]
                if not (np.all(np.isfinite(box)) and np.all(box >= low) and np.all(box <= high)):
                    raise ValueError(
                        f"agent {agent!r}'s action must lie within its space {space} (out-of-range actions are refused, "
                        f"not clipped), got {box.tolist()}"
                    )
                actions[agent] = box
        return actions

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        live = self._live
        observations, rewards, terminations, truncations, infos = self._parallel_step(action, live)
        if self.opponents:
            self._keep_opponent_obs(observations)
        remaining = [(i, agent) for i, agent in live if not (terminations[agent] or truncations[agent])]
        episode_over = not remaining
        if len(remaining) < len(live) and not episode_over and not self.agents_can_leave:
            left = next(agent for (_, agent) in live if (terminations[agent] or truncations[agent]))
            raise RuntimeError(
                f"agent {left!r} left the episode before the others, but this PettingZooJointEnv was made with "
                "agents_can_leave=False: pass agents_can_leave=True, so that the learners store who is in the episode"
            )
        last = self.alive  # the agents that were in this step
        terminated = episode_over and all(bool(terminations[agent]) for _, agent in live)
        truncated = episode_over and not terminated
        if not episode_over and len(remaining) < len(live):
            self.alive = np.zeros(self.n_agents, dtype=bool)
            self.alive[[i for i, _ in remaining]] = True
            self._live = remaining
        obs = self._joint_obs(observations, self._live)
        # An agent's reward counts in the step it leaves in; it is 0 once it has left.
        reward_list = [0.0] * self.n_agents
        agent_infos: list[dict[str, Any]] = [{} for _ in range(self.n_agents)]
        for i, agent in live:
            reward_list[i] = float(rewards[agent])
            agent_infos[i] = infos.get(agent, {})
        agent_rewards = np.array(reward_list)
        team_rewards, local = self._decompose(agent_rewards, agent_infos, last, len(live) == self.n_agents)
        global_reward = sum(team_rewards.tolist())
        info = self._step_info(local, team_rewards, global_reward, agent_rewards, agent_infos, rewards, live)
        if terminated or truncated:
            self._running = False
        return obs, global_reward + sum(local.tolist()), terminated, truncated, info

    def _parallel_step(self, action: np.ndarray, live: list[tuple[int, Any]]) -> tuple[dict[Any, Any], ...]:
        """
        The wrapped env's step of the joint action (and the fixed teams' actions), its observations, rewards,
        terminations, truncations and infos; a ``RuntimeError`` where the episode is over or an agent joined it or
        gave nothing back, a ``ValueError`` for an action of another shape.
        """
        if not self._running:
            raise RuntimeError("the episode is over (or never started): call reset() before step()")
        action = np.asarray(action)
        if action.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape}, got {action.shape}")
        actions = self._agent_actions(action, live)
        if self.opponents:
            actions_sent = {**actions, **self._opponent_actions()}
        else:
            actions_sent = actions
        observations, rewards, terminations, truncations, infos = self.parallel_env.step(actions_sent)
        joined = (rewards.keys() | terminations.keys()) - actions_sent.keys()
        if joined:
            raise RuntimeError(
                f"agent {sorted(map(str, joined))[0]!r} joined the episode after it started: the joint view takes agents "
                "that leave, not agents that are added"
            )
        for _, agent in live:
            if agent not in rewards or agent not in terminations or agent not in truncations:
                raise RuntimeError(f"agent {agent!r} gave no reward, termination or truncation while in the episode")
        return observations, rewards, terminations, truncations, infos

    def _step_info(
        self, local: np.ndarray, team_rewards: np.ndarray, global_reward: float, agent_rewards: np.ndarray,
        agent_infos: list[dict[str, Any]], rewards: dict[Any, Any], live: list[tuple[int, Any]],
    ) -> dict[str, Any]:  # fmt: skip
        """A step's info: the decomposition, every agent's reward and info, who is in the episode, the success."""
        info: dict[str, Any] = {
            "local_rewards": local,
            "team_rewards": team_rewards,
            "global_reward": global_reward,
            "agent_rewards": agent_rewards,
            "agent_infos": agent_infos,
            "alive": self.alive.copy(),
        }
        if self.opponents:
            info["opponent_rewards"] = {a: float(rewards[a]) for a in self.opponent_agent_list if a in rewards}
        stepped = [agent_infos[i] for i, _ in live]  # the agents of this step
        if all("is_success" in agent_info for agent_info in stepped):
            info["is_success"] = all(bool(agent_info["is_success"]) for agent_info in stepped)
        return info

    def _decompose(
        self, agent_rewards: np.ndarray, agent_infos: list[dict[str, Any]], stepped: np.ndarray, everyone: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """
        Each team's global reward (n_teams,) and each agent's local reward (n_agents,) of a step; ``everyone``: every
        agent was in it.
        """
        if self.global_reward_fn is None and everyone:  # each team's mean
            team_rewards = self._team_means @ agent_rewards
        elif self.global_reward_fn is None:  # each team's mean over its agents in the step
            members = self._team_members & stepped  # (n_teams, n)
            team_rewards = (members * agent_rewards).sum(axis=1) / np.maximum(members.sum(axis=1), 1)
        else:
            team_rewards = np.asarray(self.global_reward_fn(agent_rewards, agent_infos), dtype=np.float64).reshape(-1)
            if team_rewards.shape != (self.n_teams,):
                raise ValueError(
                    f"global_reward must return one reward per team ({self.n_teams}: {list(self.team_names)}), got shape "
                    f"{team_rewards.shape}"
                )
        if self.local_rewards_fn is None and everyone:
            return team_rewards, agent_rewards - team_rewards[self.agent_teams]
        if self.local_rewards_fn is None:  # an agent's own reward minus its team's: nothing is counted twice
            local = np.where(stepped, agent_rewards - team_rewards[self.agent_teams], 0.0)
        else:
            local = np.asarray(self.local_rewards_fn(agent_rewards, agent_infos), dtype=np.float64)
            if local.shape != (self.n_agents,):
                raise ValueError(f"local_rewards must return shape ({self.n_agents},), got {local.shape}")
        return team_rewards, local

    def render(self) -> Any:
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()

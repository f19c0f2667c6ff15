"""
Each team's return on a joint-view PettingZoo env, summed over its members and per member.

Published MPE returns are sometimes the sum over a team's agents and sometimes their mean; :func:`evaluate_teams`
gives both, for the learning teams and the fixed ones alike, so that a figure says which it is. :class:`VecTeamReturns`
counts the same returns in the episodes a VecEnv of joint views plays (``sb3-demaddpg enjoy`` prints them).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_demaddpg.pettingzoo.joint_env import PettingZooJointEnv


class _Predictor(Protocol):
    def predict(self, observation: np.ndarray, deterministic: bool = ...) -> tuple[np.ndarray, Any]: ...


class TeamReturn(NamedTuple):
    """One team's returns over the test episodes."""

    team: str
    members: tuple[str, ...]
    #: Whether the team is played by a fixed policy (the env's ``opponents``)
    fixed: bool
    #: (n_episodes,) the return of each episode summed over the team's members
    returns: np.ndarray

    @property
    def per_member(self) -> np.ndarray:
        """(n_episodes,) the return of each episode per member (the sum over the team's members / their number)."""
        return self.returns / len(self.members)

    @property
    def mean(self) -> float:
        """The mean over episodes of the return summed over the team's members."""
        return float(self.returns.mean())

    @property
    def mean_per_member(self) -> float:
        """The mean over episodes of the return per member."""
        return float(self.per_member.mean())


_Act = Callable[[np.ndarray, bool], np.ndarray]


def team_members(
    possible_agents: Sequence[Any], agent_teams: np.ndarray, team_names: Sequence[str], opponent_agents: Mapping[str, Any]
) -> dict[str, tuple[Any, ...]]:
    """
    Each team's members in a joint view: the learning teams first (in ``team_names`` order), then the fixed ones.

    :param possible_agents: the view's agents (``PettingZooJointEnv.possible_agents``)
    :param agent_teams: (n_agents,) each agent's learning team index (``agent_teams``)
    :param team_names: the learning teams (``team_names``)
    :param opponent_agents: the fixed teams' agents by team (``opponent_agents``)
    """
    learning = {
        team: tuple(agent for agent, k in zip(possible_agents, agent_teams) if k == t) for t, team in enumerate(team_names)
    }
    return {**learning, **{team: tuple(agents) for team, agents in opponent_agents.items()}}


def team_step_rewards(
    info: Mapping[str, Any], agent_teams: np.ndarray, team_names: Sequence[str], opponent_agents: Mapping[str, Any]
) -> dict[str, float]:
    """
    Each team's reward in one step of a joint view, summed over its members: a learning team's from
    ``info["agent_rewards"]``, a fixed team's from ``info["opponent_rewards"]``; in :func:`team_members`'s order.

    :param info: the step's info
    :param agent_teams: (n_agents,) each agent's learning team index
    :param team_names: the learning teams
    :param opponent_agents: the fixed teams' agents by team
    """
    rewards = {team: float(info["agent_rewards"][agent_teams == t].sum()) for t, team in enumerate(team_names)}
    for team, agents in opponent_agents.items():
        rewards[team] = sum(info["opponent_rewards"].get(agent, 0.0) for agent in agents)
    return rewards


def _check_policy(policy: Any, name: str) -> _Predictor | Literal["random"]:
    if isinstance(policy, str) and policy == "random":
        return "random"
    if isinstance(policy, str) or not callable(getattr(policy, "predict", None)):
        raise ValueError(f"{name} must have a predict method or be 'random', got {policy!r}")
    return policy  # type: ignore[no-any-return]


def _joint_actor(policy: _Predictor | Literal["random"], env: PettingZooJointEnv) -> _Act:
    """A policy as a function of the joint observation and ``deterministic``."""
    if isinstance(policy, str):
        return lambda obs, deterministic: np.asarray(env.action_space.sample())
    return lambda obs, deterministic: np.asarray(policy.predict(obs, deterministic=deterministic)[0])


def _team_actor(policies: Mapping[str, Any], env: PettingZooJointEnv) -> _Act:
    """Each learning team's rows of the joint action from its own policy."""
    names = list(env.team_names)
    if sorted(policies) != sorted(names):
        raise ValueError(f"policy must give one policy per learning team {names}, got teams {sorted(policies)}")
    for team, policy in policies.items():
        _check_policy(policy, f"policy[{team!r}]")
        trained_on = getattr(policy, "agent_names", None)
        if trained_on is not None and list(trained_on) != list(env.possible_agents):
            raise ValueError(
                f"policy[{team!r}] was trained on agents {list(trained_on)}, not this view's {list(env.possible_agents)}"
            )
    # One call per distinct policy a step: a policy that plays several teams moves them as it moves them alone
    teams = np.asarray(env.agent_teams)
    by_policy: dict[int, tuple[Any, np.ndarray]] = {}
    for team, policy in policies.items():
        rows = by_policy.get(id(policy), (policy, np.zeros(len(teams), dtype=bool)))[1] | (teams == names.index(team))
        by_policy[id(policy)] = (policy, rows)
    actors = [(rows, _joint_actor(policy, env)) for policy, rows in by_policy.values()]

    def act(obs: np.ndarray, deterministic: bool) -> np.ndarray:
        joint: np.ndarray | None = None
        for rows, actor in actors:
            action = actor(obs, deterministic)
            joint = action.copy() if joint is None else joint
            joint[rows] = action[rows]
        assert joint is not None
        return joint

    return act


def evaluate_teams(
    policy: _Predictor | Literal["random"] | Mapping[str, _Predictor | Literal["random"]],
    env: PettingZooJointEnv,
    n_episodes: int = 100,
    seed: int = 0,
    deterministic: bool = True,
    action_seed: int | None = None,
    on_step: Callable[[int, dict[str, Any]], None] | None = None,
) -> dict[str, TeamReturn]:
    """
    Run ``n_episodes`` episodes of a policy on a joint-view env and return each team's returns.

    Episode k starts from ``env.reset(seed=seed + k)``, so two policies evaluated with the same seed face the same
    episodes. An agent's return is the sum of its rewards (``info["agent_rewards"]``; a fixed team's from
    ``info["opponent_rewards"]``), and a team's is the sum over its members.

    :param policy: anything with SB3's ``predict`` on the joint observation (a model of this package), or
        ``"random"`` (uniform joint actions, seeded by ``action_seed``); or one of those per learning team, by team
        name, every learning team of the view exactly once (head to head: each team's agents take their moves from
        their team's policy, which sees the whole joint observation as in training; a model that records its
        ``agent_names`` must have been trained on the view's agents)
    :param env: the joint view
    :param n_episodes: number of episodes
    :param seed: seed of the first episode
    :param deterministic: passed to ``predict``
    :param action_seed: the seed of ``"random"``'s moves; None: ``seed`` (the test episodes stay those of ``seed``)
    :param on_step: called after every step with the episode's index (0 to ``n_episodes - 1``) and the step's
        ``info``, while the env holds the state the step left (to count what happens in the episodes)
    :return: each team's returns, the learning teams first (in ``env.team_names`` order), then the fixed ones
    """
    if not isinstance(env, PettingZooJointEnv):
        raise ValueError(f"env must be a PettingZooJointEnv, got {type(env).__name__}")
    if not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes must be an int >= 1, got {n_episodes!r}")
    members = team_members(env.possible_agents, env.agent_teams, env.team_names, env.opponent_agents)
    act = _team_actor(policy, env) if isinstance(policy, Mapping) else _joint_actor(_check_policy(policy, "policy"), env)
    returns = {team: np.zeros(n_episodes) for team in members}
    if action_seed is not None and not isinstance(action_seed, int):
        raise ValueError(f"action_seed must be None or an int, got {action_seed!r}")
    env.action_space.seed(seed if action_seed is None else action_seed)
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            action = act(obs, deterministic)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            if on_step is not None:
                on_step(episode, info)
            for team, reward in team_step_rewards(info, env.agent_teams, env.team_names, env.opponent_agents).items():
                returns[team][episode] += reward
    return {team: TeamReturn(team, members[team], team in env.opponent_agents, returns[team]) for team in returns}


class VecTeamReturns(VecEnvWrapper):
    """
    A VecEnv of joint views (:class:`~sb3_demaddpg.pettingzoo.joint_env.PettingZooJointEnv`) that keeps each team's return
    of every episode that ends, counted as :func:`evaluate_teams` counts it (from the infos, so the rewards are the
    env's own, before any ``VecNormalize``). Episodes unfinished when it is read are left out.

    :param venv: the VecEnv; its envs are one joint view (the first env's teams are read)
    :param on_episode: called with each finished episode's returns by team (summed over the members), in
        :func:`team_members`'s order
    """

    def __init__(self, venv: VecEnv, on_episode: Callable[[dict[str, float]], None] | None = None) -> None:
        super().__init__(venv)
        self.team_names = tuple(venv.get_attr("team_names", [0])[0])
        self.agent_teams = np.asarray(venv.get_attr("agent_teams", [0])[0])
        self.opponent_agents = dict(venv.get_attr("opponent_agents", [0])[0])
        possible_agents = venv.get_attr("possible_agents", [0])[0]
        self.members = team_members(possible_agents, self.agent_teams, self.team_names, self.opponent_agents)
        self.on_episode = on_episode
        self.episodes: list[dict[str, float]] = []  # one per finished episode, in the order they ended
        self._running = [dict.fromkeys(self.members, 0.0) for _ in range(self.num_envs)]

    def reset(self) -> VecEnvObs:
        self._running = [dict.fromkeys(self.members, 0.0) for _ in range(self.num_envs)]
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for i, info in enumerate(infos):
            for team, reward in team_step_rewards(info, self.agent_teams, self.team_names, self.opponent_agents).items():
                self._running[i][team] += reward
            if dones[i]:
                self.episodes.append(self._running[i])
                self._running[i] = dict.fromkeys(self.members, 0.0)
                if self.on_episode is not None:
                    self.on_episode(self.episodes[-1])
        return obs, rewards, dones, infos

    def results(self) -> dict[str, TeamReturn]:
        """Each team's returns over the finished episodes (none: empty ``returns``), as :func:`evaluate_teams` gives them."""
        return {
            team: TeamReturn(team, members, team in self.opponent_agents, np.array([e[team] for e in self.episodes]))
            for team, members in self.members.items()
        }

"""
Runs of the experiment runner on a PettingZoo env in the joint view: a :class:`~sb3_demaddpg.experiments.RunSpec`
with an ``env_id`` of the form ``PettingZoo/<module>-v0`` (:mod:`sb3_demaddpg.pettingzoo.ids`), e.g. every MPE2
scenario.

- The training env: ``make_vec_env(env_id)`` for the joint algorithms; for shared PPO, the same ``parallel_env``
  through SuperSuit (:func:`shared_team_vec_env`), one entry per agent.
- The test env: ``gym.make(env_id, **env_kwargs)``, the joint view with its teams.
- An evaluation: :func:`~sb3_demaddpg.pettingzoo.evaluation.evaluate_teams` on ``eval_episodes`` episodes from the test
  seed on, one row of :data:`TEAM_EVAL_COLUMNS` per team in ``evaluations.csv``: each team's return summed over its
  members and per member.
"""

from __future__ import annotations

import functools
import json
import re
from collections.abc import Mapping
from typing import Any, Literal

import gymnasium as gym

from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams
from sb3_demaddpg.pettingzoo.ids import register_pettingzoo_id
from sb3_demaddpg.pettingzoo.joint_env import PettingZooJointEnv
from sb3_demaddpg.pettingzoo.shared import TeamEnvFacts

TEAM_EVAL_COLUMNS = (
    "steps",  # env steps trained (one step moves every agent once)
    "episodes",  # training episodes finished so far, over all envs
    "wall_time_s",  # seconds of this run so far (all sessions), when the evaluation point was reached
    "train_time_s",  # the same without the time spent evaluating and checkpointing
    "team",  # the team's name (the env's team table); one row per team and evaluation
    "fixed",  # 1 if the team is played by a fixed policy (the env's opponents), else 0
    "members",  # the team's agents
    "mean_return",  # the mean over test episodes of the team's return summed over its members
    "std_return",  # its standard deviation over test episodes
    "mean_return_per_member",  # the same divided by the number of members
)
"""Columns of ``evaluations.csv`` of a run on a PettingZoo env: one row per team per evaluation."""


def check_env_id(env_id: Any) -> str:
    """
    ``env_id`` where it is a PettingZoo id (registered now if it was not), else a ``ValueError``.

    :param env_id: e.g. ``"PettingZoo/mpe2-simple_spread_v4-v0"``
    """
    if not (isinstance(env_id, str) and register_pettingzoo_id(env_id)):
        raise ValueError(
            f"env_id must be a PettingZoo id 'PettingZoo/<module, - for .>-v0' (e.g. 'PettingZoo/mpe2-simple_spread_v4-v0'), "
            f"or None for the UAV cluster; got {env_id!r}"
        )
    return env_id


@functools.lru_cache(maxsize=64)
def _facts(env_id: str, kwargs_json: str) -> TeamEnvFacts:
    env = make_team_test_env(env_id, json.loads(kwargs_json))
    facts = TeamEnvFacts.of(env)
    env.close()
    return facts


def team_env_facts(env_id: str, env_kwargs: Mapping[str, Any]) -> TeamEnvFacts:
    """
    The agents and teams of ``gym.make(env_id, **env_kwargs)`` (made once per process for each id and keywords).

    :param env_id: a PettingZoo id
    :param env_kwargs: its JSON keywords
    """
    return _facts(check_env_id(env_id), json.dumps(dict(env_kwargs), sort_keys=True))


def make_team_test_env(env_id: str, env_kwargs: Mapping[str, Any]) -> PettingZooJointEnv:
    """
    The test env of a run: the joint view of ``env_id`` with ``env_kwargs``.

    :param env_id: a PettingZoo id
    :param env_kwargs: its keywords
    """
    env = gym.make(check_env_id(env_id), **env_kwargs).unwrapped
    assert isinstance(env, PettingZooJointEnv)
    return env


def env_folder(env_id: str) -> str:
    """The folder name of an env id in a run's path (``PettingZoo/mpe2-simple_v3-v0`` -> ``PettingZoo+mpe2-simple_v3-v0``)."""
    return re.sub(r"[^A-Za-z0-9_.+-]", "+", env_id)


def team_eval_rows(
    policy: Any | Literal["random"], env: PettingZooJointEnv, n_episodes: int, seed: int, action_seed: int | None = None
) -> list[dict[str, Any]]:
    """
    One evaluation: each team's row of :data:`TEAM_EVAL_COLUMNS` (without the run's columns: steps, episodes, times).

    :param policy: a joint-view policy (``predict``), or ``"random"``
    :param env: the test env
    :param n_episodes: test episodes, from ``seed`` on
    :param seed: the first test episode's seed
    :param action_seed: the seed of the random moves (``"random"`` only); None: ``seed``
    """
    teams = evaluate_teams(policy, env, n_episodes, seed, action_seed=action_seed)
    return [
        {
            "team": result.team,
            "fixed": int(result.fixed),
            "members": " ".join(map(str, result.members)),
            "mean_return": round(result.mean, 4),
            "std_return": round(float(result.returns.std()), 4),
            "mean_return_per_member": round(result.mean_per_member, 4),
        }
        for result in teams.values()
    ]

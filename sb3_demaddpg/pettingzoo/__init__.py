"""
The PettingZoo glue: everything of ``sb3_demaddpg`` that knows PettingZoo envs.

- :mod:`~sb3_demaddpg.pettingzoo.joint_env`: :class:`PettingZooJointEnv`, any ``ParallelEnv`` in the joint view the
  algorithms train on, with teams, fixed opponents and agents that leave;
- :mod:`~sb3_demaddpg.pettingzoo.ids`: the Gymnasium ids ``PettingZoo/<module>-v0`` of the joint view;
- :mod:`~sb3_demaddpg.pettingzoo.teams`: the team tables (names or patterns) and the shipped table of every MPE2
  scenario (``teams.yml``);
- :mod:`~sb3_demaddpg.pettingzoo.evaluation`: each team's return over test episodes;
- :mod:`~sb3_demaddpg.pettingzoo.shared`: one policy shared by every agent, through SuperSuit.
"""

from sb3_demaddpg.pettingzoo.evaluation import TeamReturn, VecTeamReturns, evaluate_teams
from sb3_demaddpg.pettingzoo.ids import make_parallel_env, pettingzoo_id, register_mpe2_ids, register_pettingzoo_id
from sb3_demaddpg.pettingzoo.joint_env import PettingZooJointEnv
from sb3_demaddpg.pettingzoo.shared import SharedTeamPolicy, TeamEnvFacts, shared_policy_vec_env, shared_team_vec_env
from sb3_demaddpg.pettingzoo.teams import TEAMS_FILE, resolve_teams

__all__ = [
    "TEAMS_FILE",
    "PettingZooJointEnv",
    "SharedTeamPolicy",
    "TeamEnvFacts",
    "TeamReturn",
    "VecTeamReturns",
    "evaluate_teams",
    "make_parallel_env",
    "pettingzoo_id",
    "register_mpe2_ids",
    "register_pettingzoo_id",
    "resolve_teams",
    "shared_policy_vec_env",
    "shared_team_vec_env",
]

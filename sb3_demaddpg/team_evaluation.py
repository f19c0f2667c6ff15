"""The old path of :mod:`sb3_demaddpg.pettingzoo.evaluation`, kept for existing imports."""

from sb3_demaddpg.pettingzoo.evaluation import TeamReturn, VecTeamReturns, evaluate_teams, team_members, team_step_rewards

__all__ = ["TeamReturn", "VecTeamReturns", "evaluate_teams", "team_members", "team_step_rewards"]

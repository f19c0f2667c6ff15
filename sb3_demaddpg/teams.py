"""The old path of :mod:`sb3_demaddpg.pettingzoo.teams`, kept for existing imports."""

from sb3_demaddpg.pettingzoo.teams import TEAMS_FILE, resolve_teams, scenario_teams

__all__ = ["TEAMS_FILE", "resolve_teams", "scenario_teams"]

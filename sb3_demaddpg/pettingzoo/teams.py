"""
Teams of agents for the joint view: which agents cooperate and which play against each other.

A team table maps each team's name to its members, agent names or shell-style patterns (:func:`fnmatch.fnmatchcase`,
so ``"adversary_*"`` takes any number of adversaries). :func:`resolve_teams` applies a table to a scenario's agents and
checks that every agent is in exactly one team. The package's ``teams.yml`` holds the table of every MPE2 scenario
(:func:`scenario_teams`; the zoo configs' MPE2 entries repeat it); a user names the teams of any other env the same way::

    from sb3_demaddpg.pettingzoo.teams import resolve_teams

    resolve_teams(["alice_0", "bob_0", "eve_0"], {"speakers": ["alice_0", "bob_0"], "eavesdropper": ["eve_0"]})
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from fnmatch import fnmatchcase
from pathlib import Path

import yaml

TEAMS_FILE = Path(__file__).resolve().parent / "teams.yml"
"""The team table of every MPE2 scenario, by its module name (``simple_tag_v4``)."""


def resolve_teams(agents: Sequence[str], table: Mapping[str, Sequence[str]]) -> dict[str, list[str]]:
    """
    Each team's agents, in the order of ``agents``.

    :param agents: the env's agents (``possible_agents``)
    :param table: each team's members: agent names or shell-style patterns
    :return: each team's agents, teams in the table's order
    :raises ValueError: naming the agents in no team, the agents in two teams, a team with no member given, or a
        member that matches no agent
    """
    if not table:
        raise ValueError("teams must name at least one team, got none")
    teams: dict[str, list[str]] = {}
    owners: dict[str, list[str]] = {agent: [] for agent in agents}
    for team, members in table.items():
        if isinstance(members, str) or not members:
            raise ValueError(f"team {team!r} must list its members (agent names or patterns), got {members!r}")
        for member in members:
            if not any(fnmatchcase(agent, member) for agent in agents):
                raise ValueError(f"team {team!r}: {member!r} matches none of the agents {list(agents)}")
        teams[team] = [agent for agent in agents if any(fnmatchcase(agent, member) for member in members)]
        for agent in teams[team]:
            owners[agent].append(team)
    left_out = [agent for agent, owned in owners.items() if not owned]
    twice = {agent: owned for agent, owned in owners.items() if len(owned) > 1}
    if left_out or twice:
        problems = []
        if left_out:
            problems.append(f"in no team: {left_out}")
        if twice:
            problems.append("in more than one team: " + ", ".join(f"{a} ({', '.join(t)})" for a, t in twice.items()))
        raise ValueError("every agent must be in exactly one team; " + "; ".join(problems))
    return teams


def scenario_teams(scenario: str, agents: Sequence[str], path: str | Path = TEAMS_FILE) -> dict[str, list[str]]:
    """
    The teams of an MPE2 scenario from the shipped table.

    :param scenario: the scenario's module name, e.g. ``"simple_crypto_v3"``
    :param agents: its agents (``possible_agents``: the counts follow the scenario's arguments)
    :param path: the team table (YAML: scenario -> team -> members)
    """
    tables = yaml.safe_load(Path(path).read_text())
    if scenario not in tables:
        raise ValueError(f"no team table for scenario {scenario!r} in {path}; it has {sorted(tables)}")
    return resolve_teams(agents, tables[scenario])

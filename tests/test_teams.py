"""Team tables: every MPE2 scenario's teams from the shipped table, and the refusals of a bad table."""

import importlib
import pkgutil

import mpe2
import pytest

from sb3_demaddpg.pettingzoo.teams import TEAMS_FILE, resolve_teams, scenario_teams

SCENARIOS = sorted(m.name for m in pkgutil.iter_modules(mpe2.__path__) if m.name[-3:-1] == "_v")


def _agents(scenario: str, **kwargs) -> list[str]:
    return list(importlib.import_module(f"mpe2.{scenario}").parallel_env(**kwargs).possible_agents)


def test_the_table_covers_every_scenario_of_mpe2():
    assert len(SCENARIOS) == 12
    for scenario in SCENARIOS:
        agents = _agents(scenario)
        teams = scenario_teams(scenario, agents)
        assert sorted(a for members in teams.values() for a in members) == sorted(agents)


@pytest.mark.parametrize(
    "scenario, expected",
    [
        ("simple_crypto_v3", {"speakers": ["bob_0", "alice_0"], "eavesdropper": ["eve_0"]}),
        ("simple_speaker_listener_v4", {"team": ["speaker_0", "listener_0"]}),
        (
            "simple_world_comm_v3",
            {
                "adversaries": ["leadadversary_0", "adversary_0", "adversary_1", "adversary_2"],
                "agents": ["agent_0", "agent_1"],
            },
        ),
        ("collect_treasure_v1", {"agents": [f"collector_{i}" for i in range(6)] + ["deposit_0", "deposit_1"]}),
        ("simple_push_v3", {"adversaries": ["adversary_0"], "agents": ["agent_0"]}),
    ],
)
def test_teams_by_name_not_by_prefix(scenario, expected):
    assert scenario_teams(scenario, _agents(scenario)) == expected  # members in the env's agent order


def test_patterns_follow_the_scenario_arguments():
    agents = _agents("simple_tag_v4", num_good=3, num_adversaries=2)
    assert scenario_teams("simple_tag_v4", agents) == {
        "adversaries": ["adversary_0", "adversary_1"],
        "agents": ["agent_0", "agent_1", "agent_2"],
    }


def test_a_bad_table_names_the_agents():
    agents = ["alice_0", "bob_0", "eve_0"]
    with pytest.raises(ValueError, match=r"exactly one team; in no team: \['eve_0'\]$"):
        resolve_teams(agents, {"speakers": ["alice_0", "bob_0"]})
    with pytest.raises(ValueError, match=r"in more than one team: bob_0 \(speakers, eve\)"):
        resolve_teams(agents, {"speakers": ["alice_0", "bob_0"], "eve": ["eve_0", "bob_*"]})
    with pytest.raises(ValueError, match=r"in no team: \['eve_0'\]; in more than one team: alice_0 \(a, b\)"):
        resolve_teams(agents, {"a": ["alice_0", "bob_0"], "b": ["alice_0"]})
    with pytest.raises(ValueError, match=r"team 'eve': 'carol_\*' matches none of the agents"):
        resolve_teams(agents, {"speakers": ["alice_0", "bob_0"], "eve": ["eve_0", "carol_*"]})
    with pytest.raises(ValueError, match="team 'eve' must list its members"):
        resolve_teams(agents, {"speakers": ["alice_0", "bob_0"], "eve": "eve_0"})
    with pytest.raises(ValueError, match="at least one team"):
        resolve_teams(agents, {})
    with pytest.raises(ValueError, match=r"no team table for scenario 'simple_nope_v1'"):
        scenario_teams("simple_nope_v1", agents)
    assert TEAMS_FILE.is_file()

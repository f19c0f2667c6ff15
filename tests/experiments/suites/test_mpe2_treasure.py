"""collect_treasure's events: what a step counts, the counter against the scenario's own reward, and the report's table."""

import csv

import numpy as np
import pytest
import torch as th
from short_runs import three_short_runs

from sb3_demaddpg.cluster.callbacks import EVAL_SEED
from sb3_demaddpg.experiments import run
from sb3_demaddpg.experiments.run.files import write_rows
from sb3_demaddpg.experiments.run.targets import make_team_test_env
from sb3_demaddpg.experiments.suites.mpe2 import suite as grid
from sb3_demaddpg.experiments.suites.mpe2.treasure import COLUMNS, EventCounter, count, step_events, treasure_world
from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams

th.set_num_threads(1)

TREASURE = grid.env_id_of("collect_treasure_v1")


def test_a_step_counts_a_delivery_a_pickup_both_at_once_and_a_touching_pair():
    env = make_team_test_env(TREASURE, {"max_cycles": 5})
    env.reset(seed=0)
    world = treasure_world(env)
    collectors = [a for a in world.agents if a.collector]
    deposits = {a.d_i: a for a in world.agents if not a.collector}
    deposits[0].state.p_pos, deposits[1].state.p_pos = np.array([0.5, 0.5]), np.array([-0.5, -0.5])
    spots = [(0.5, -0.5), (-0.5, -0.5), (0.0, 0.9), (0.9, 0.0), (-0.9, 0.0), (0.0, -0.9)]
    for treasure, spot in zip(world.landmarks, spots):
        treasure.state.p_pos = np.array(spot)
    world.landmarks[1].type = 1  # at deposit 1
    places = [(0.5, 0.5), (0.5, -0.5), (-0.5, -0.5), (2.0, 2.0), (2.0, 2.0), (-2.0, -2.0)]
    for collector, place in zip(collectors, places):
        collector.state.p_pos = np.array(place)
    collectors[0].holding = 0  # at deposit 0: delivers
    # collectors[1] picks up treasure 0; collectors[2] picks up treasure 1 at deposit 1 and delivers it; 3 and 4 touch
    before = [c.holding for c in collectors]
    env.step(np.zeros(len(env.possible_agents), dtype=np.int64))  # no moves: every agent stays put
    np.testing.assert_array_equal(step_events(world, before), [2, 2, 1])
    scenario = env.parallel_env.unwrapped.scenario
    assert (scenario._cached_global_collecting, scenario._cached_global_deposit) == (10.0, 10.0)  # the reward's count
    assert [c.holding for c in collectors[:3]] == [None, world.landmarks[0].type, None]
    with pytest.raises(ValueError, match="one entry per collector"):
        step_events(world, before[:2])
    env.close()


def test_the_counter_agrees_with_the_scenarios_reward_episode_by_episode():
    env = make_team_test_env(TREASURE, {"max_cycles": 25})
    counter = EventCounter(env, 20)
    rewarded = np.zeros((20, 2))

    def hook(episode, info):
        counter(episode, info)
        scenario = env.parallel_env.unwrapped.scenario
        rewarded[episode] += (scenario._cached_global_collecting / 5, scenario._cached_global_deposit / 5)

    plain = evaluate_teams("random", env, 20, EVAL_SEED, action_seed=3)
    counted = evaluate_teams("random", env, 20, EVAL_SEED, action_seed=3, on_step=hook)
    np.testing.assert_array_equal(counter.counts[:, :2], rewarded)
    assert rewarded[:, 0].sum() > 0 and counter.counts[:, 2].sum() > 0  # random moves pick up and touch
    np.testing.assert_array_equal(counted["agents"].returns, plain["agents"].returns)  # the hook changes nothing
    other = make_team_test_env(grid.env_id_of("simple_v3"), {"max_cycles": 5})
    with pytest.raises(ValueError, match="collect_treasure_v1"):
        treasure_world(other)
    env.close()
    other.close()


def test_count_plays_each_finished_run_once_and_its_return_is_the_runs_last_evaluation(tmp_path):
    specs = three_short_runs(TREASURE)
    for spec in specs[:2]:
        run(spec, tmp_path / "runs")  # DE-MADDPG's is not run: skipped
    path = count(tmp_path, specs, verbose=0)
    with path.open() as file:
        counted = list(csv.DictReader(file))
    assert [r["algo"] for r in counted] == ["maddpg", "random"]
    for spec, row in zip(specs, counted):
        with (spec.run_dir(tmp_path / "runs") / "evaluations.csv").open() as file:
            last = list(csv.DictReader(file))[-1]
        assert float(row["mean_return"]) == pytest.approx(float(last["mean_return"]), abs=1e-4)
        assert all(float(row[event]) >= 0 for event in ("pickups", "deliveries", "overlaps"))
    assert count(tmp_path, specs, verbose=0) == path and len(path.read_text().splitlines()) == 1 + 2  # nothing twice


def test_the_treasure_table_gives_each_methods_events_over_seeds(tmp_path):
    from sb3_demaddpg.experiments.reporting.stats import t_interval
    from sb3_demaddpg.experiments.suites.mpe2 import report

    assert report.treasure_table(tmp_path) == ""
    values = {
        "ppo": [(1.2, 0.1, 0.8, 30.0), (1.0, 0.0, 0.6, 25.0)],
        "random": [(0.5, 0.0, 2.8, -20.0)],
        "maddpg": [(1.0, 0.1, 1.4, 15.0), (0.9, 0.1, 1.3, 14.0)],
        "demaddpg": [(0.9, 0.0, 1.0, 14.5)],
    }
    rows = [
        dict(zip(COLUMNS, (TREASURE, algo, seed, *v)))
        for algo, per_seed in values.items()
        for seed, v in zip((801, 802), per_seed)
    ]
    write_rows(tmp_path / "treasure.csv", COLUMNS, rows, append=False)
    text = report.treasure_table(tmp_path)
    fmt = report._fmt
    lines = text.splitlines()
    assert lines[0] == "## What the collectors do (collect_treasure_v1)"
    table = lines[lines.index("| method | seeds | pickups | deliveries | overlaps | return summed over members |") :]
    assert table[2] == "| random moves | 1 | 0.50 | 0.00 | 2.80 | -20.00 |"  # the reference first
    cells = [fmt(t_interval(c), 2) for c in ([1.2, 1.0], [0.1, 0.0], [0.8, 0.6], [30.0, 25.0])]
    assert table[5] == "| shared PPO | 2 | " + " | ".join(cells) + " |"
    # seed by seed: DE-MADDPG and MADDPG share seed 801 only; shared PPO and MADDPG both seeds
    assert "| DE-MADDPG minus MADDPG | 1 | -0.10 | -0.10 | -0.40 | -0.50 |" in lines
    cells = [fmt(t_interval(c), 2) for c in ([0.2, 0.1], [0.0, -0.1], [-0.6, -0.7], [15.0, 11.0])]
    assert "| shared PPO minus MADDPG | 2 | " + " | ".join(cells) + " |" in lines
    assert lines[-1] == "| shared PPO minus DE-MADDPG | 1 | 0.30 | 0.10 | -0.20 | 15.50 |"

"""The messages check of the MPE2 grid: which entries an agent hears, what it hears instead, and the report's table."""

import csv

import numpy as np
import pytest
import torch as th
from short_runs import SHORT, three_short_runs

from sb3_demaddpg.cluster.callbacks import EVAL_SEED
from sb3_demaddpg.experiments import run
from sb3_demaddpg.experiments.run.files import write_rows
from sb3_demaddpg.experiments.run.targets import make_team_test_env
from sb3_demaddpg.experiments.suites.mpe2 import suite as grid
from sb3_demaddpg.experiments.suites.mpe2.head_to_head import trained_policy
from sb3_demaddpg.experiments.suites.mpe2.messages import COLUMNS, Hearer, heard_widths, listen
from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams

th.set_num_threads(1)

REFERENCE = grid.env_id_of("simple_reference_v3")
LISTENER = grid.env_id_of("simple_speaker_listener_v4")


class Recorder:
    """A policy that records what it is shown and always takes the first joint action."""

    def __init__(self, n_agents: int) -> None:
        self.seen: list[np.ndarray] = []
        self.n_agents = n_agents

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.seen.append(np.array(obs))
        return np.zeros(self.n_agents, dtype=np.int64), None


@pytest.mark.parametrize("env_id, widths", [(REFERENCE, [10, 10]), (LISTENER, [0, 3])])
def test_the_heard_entries_are_the_last_ones_and_hold_the_other_agents_messages(env_id, widths):
    env = make_team_test_env(env_id, {"max_cycles": 5})
    assert heard_widths(env).tolist() == widths
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, *_ = env.step(np.array([rng.integers(n) for n in env.action_space.nvec]))
        world = env.parallel_env.unwrapped.world
        for i, (agent, width) in enumerate(zip(world.agents, widths)):
            said = [other.state.c for other in world.agents if other is not agent and not other.silent]
            heard = obs[i, env.observation_dims[i] - width : env.observation_dims[i]]
            np.testing.assert_array_equal(heard, np.concatenate(said) if said else np.zeros(0))
            assert not width or heard.sum() == len(said)  # one symbol per speaking agent, not silence
    env.close()


def test_a_hearer_replaces_the_heard_entries_only():
    dims, widths = (21, 11), (10, 3)
    obs = np.arange(2 * 21, dtype=np.float32).reshape(2, 21) + 1
    obs[1, 11:] = 0  # the shorter agent's padding
    recorder = Recorder(2)
    Hearer(recorder, widths, dims, "as trained").predict(obs, deterministic=True)
    Hearer(recorder, widths, dims, "silenced").predict(obs, deterministic=True)
    Hearer(recorder, widths, dims, "random symbols", seed=1).predict(np.stack([obs, obs]), deterministic=True)
    trained, silenced, batch = recorder.seen
    np.testing.assert_array_equal(trained, obs)
    expected = obs.copy()
    expected[0, 11:21], expected[1, 8:11] = 0, 0
    np.testing.assert_array_equal(silenced, expected)
    assert batch.shape == (2, 2, 21)
    for noisy in batch:  # the rest untouched, one symbol heard per agent
        np.testing.assert_array_equal(noisy[0, :11], obs[0, :11])
        np.testing.assert_array_equal(noisy[1, :8], obs[1, :8])
        assert noisy[0, 11:21].sum() == 1 and set(noisy[0, 11:21]) == {0, 1}
        assert noisy[1, 8:11].sum() == 1 and not noisy[1, 11:].any()
    with pytest.raises(ValueError, match="hearing must be one of"):
        Hearer(recorder, widths, dims, "deaf")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="widths must be one per agent"):
        Hearer(recorder, (22, 3), dims, "silenced")


def test_listen_plays_each_run_three_ways_and_its_as_trained_return_is_the_runs_last_evaluation(tmp_path):
    specs = three_short_runs(REFERENCE)
    for spec in specs[:2]:
        run(spec, tmp_path / "runs")  # DE-MADDPG's is not run: skipped, and random moves have no model
    path = listen(tmp_path, specs, verbose=0)
    with path.open() as file:
        played = list(csv.DictReader(file))
    assert [(r["algo"], r["hearing"]) for r in played] == [("maddpg", h) for h in ("as trained", "silenced", "random symbols")]
    with (specs[0].run_dir(tmp_path / "runs") / "evaluations.csv").open() as file:
        last = list(csv.DictReader(file))[-1]
    assert float(played[0]["mean_return"]) == pytest.approx(float(last["mean_return"]), abs=1e-4)
    env = make_team_test_env(REFERENCE, SHORT)
    policy = trained_policy(specs[0], tmp_path / "runs")
    silenced = evaluate_teams(Hearer(policy, heard_widths(env), env.observation_dims, "silenced"), env, 3, EVAL_SEED)
    assert float(played[1]["mean_return"]) == pytest.approx(silenced["agents"].mean, abs=1e-4)
    assert listen(tmp_path, specs, verbose=0) == path and len(path.read_text().splitlines()) == 1 + 3  # nothing twice


def test_the_messages_table_gives_each_hearing_and_what_silence_costs_seed_by_seed(tmp_path):
    from sb3_demaddpg.experiments.reporting.stats import t_interval
    from sb3_demaddpg.experiments.suites.mpe2 import report

    assert report.messages_table(tmp_path) == ""
    returns = {"maddpg": [(-30, -34, -33), (-31, -32, -32)], "ppo": [(-38, -38, -37), (-36, -37, -36)]}
    rows = [
        dict(zip(COLUMNS, (REFERENCE, algo, seed, hearing, "agents", value)))
        for algo, per_seed in returns.items()
        for seed, values in zip((801, 802), per_seed)
        for hearing, value in zip(("as trained", "silenced", "random symbols"), values)
    ]
    write_rows(tmp_path / "messages.csv", COLUMNS, rows, append=False)
    text = report.messages_table(tmp_path)
    assert "### simple_reference_v3: the return of agents" in text
    fmt = report._fmt
    assert f"| MADDPG | 2 | {fmt(t_interval([-30, -31]))} | {fmt(t_interval([-34, -32]))} | " in text
    assert text.count("| shared PPO | 2 |") == 1 and "DE-MADDPG" not in text
    assert text.splitlines()[-2].endswith(f"| {fmt(t_interval([4, 1]))} |")  # MADDPG: as trained minus silenced

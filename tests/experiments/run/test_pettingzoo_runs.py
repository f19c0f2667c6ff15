"""The experiment runner on PettingZoo envs (runs with an env_id), shared PPO's padding, and the MPE2 grid's settings."""

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3 import PPO

from sb3_demaddpg import MADDPG
from sb3_demaddpg.experiments import RunSpec, run, run_grid
from sb3_demaddpg.experiments.run.runner import final_row
from sb3_demaddpg.experiments.run.targets import TeamEpisodeTracker, make_team_test_env, team_env_facts
from sb3_demaddpg.experiments.suites.mpe2 import suite as grid
from sb3_demaddpg.experiments.tuning.candidates import journal_storage, record_candidates
from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams
from sb3_demaddpg.pettingzoo.shared import SharedTeamPolicy, shared_team_vec_env

th.set_num_threads(1)

LISTENER = "PettingZoo/mpe2-simple_speaker_listener_v4-v0"
TAG = "PettingZoo/mpe2-simple_tag_v4-v0"
SHORT = {"max_cycles": 10}
FAST = {"learning_starts": 0, "batch_size": 32, "buffer_size": 2000}


def spec(algo="maddpg", env_id=TAG, budget=160, seed=3, **kwargs):
    hyperparams = kwargs.pop("hyperparams", FAST if algo in ("maddpg", "demaddpg") else {})
    return RunSpec(
        algo,
        seed=seed,
        budget=budget,
        eval_interval=80,
        hyperparams=hyperparams,
        env_kwargs=SHORT,
        n_envs=kwargs.pop("n_envs", 4),
        eval_episodes=3,
        env_id=env_id,
        **kwargs,
    )


def rows(path):
    with path.open() as file:
        return list(csv.DictReader(file))


def test_a_pettingzoo_run_writes_every_teams_return_at_every_evaluation(tmp_path):
    result = run(spec(), tmp_path)
    run_dir = result.run_dir
    assert run_dir == tmp_path / "maddpg" / "default" / "PettingZoo+mpe2-simple_tag_v4-v0" / "seed3"
    evaluations = rows(run_dir / "evaluations.csv")
    assert [(int(r["steps"]), r["team"]) for r in evaluations] == [
        (s, team) for s in (0, 80, 160) for team in ("adversaries", "agents")
    ]
    assert {r["members"] for r in evaluations} == {"adversary_0 adversary_1 adversary_2", "agent_0"}
    # the last rows are the final model's returns on the test episodes
    model = MADDPG.load(run_dir / "model.zip")
    teams = evaluate_teams(model, make_team_test_env(TAG, SHORT), 3, seed=1_000_000)
    for row in evaluations[-2:]:
        team = teams[row["team"]]
        assert float(row["mean_return"]) == pytest.approx(team.mean, abs=1e-4)
        assert float(row["mean_return_per_member"]) == pytest.approx(team.mean_per_member, abs=1e-4)
        assert float(row["std_return"]) == pytest.approx(team.returns.std(), abs=1e-4)
    assert result.final["mean_return[agents]"] == pytest.approx(teams["agents"].mean, abs=1e-4)
    assert result.final["mean_return[adversaries]"] == pytest.approx(teams["adversaries"].mean, abs=1e-4)
    # training episodes: 10 steps each, 4 envs, the return summed over every agent's rewards
    episodes = rows(run_dir / "episodes.csv")
    assert len(episodes) == 160 // 10 and {int(e["length"]) for e in episodes} == {10}
    assert run(spec(), tmp_path).status == "skipped"


def test_a_pettingzoo_run_resumes_with_every_evaluation_once(tmp_path):
    run(spec(budget=80), tmp_path)
    result = run(spec(budget=240), tmp_path)
    assert result.status == "resumed" and result.steps == 240
    steps = [int(r["steps"]) for r in rows(result.run_dir / "evaluations.csv")]
    assert steps == [s for s in (0, 80, 160, 240) for _ in range(2)]
    assert json.loads((result.run_dir / "state.json").read_text())["sessions"] == 2


def test_random_moves_are_seeded_by_the_run_and_face_the_same_episodes(tmp_path):
    first = run(spec("random", budget=0, n_envs=None), tmp_path)
    again = run(dataclasses.replace(spec("random", budget=0, n_envs=None), label="again"), tmp_path)
    other = run(dataclasses.replace(spec("random", budget=0, n_envs=None), seed=4), tmp_path)
    assert first.status == "evaluated"
    for team in ("agents", "adversaries"):
        assert first.final[f"mean_return[{team}]"] == again.final[f"mean_return[{team}]"]
    assert first.final["mean_return[agents]"] != pytest.approx(other.final["mean_return[agents]"])


def test_shared_ppo_sees_the_padded_rows_with_the_agent_index_and_its_moves_are_the_envs():
    """One episode through SuperSuit's per-agent env and one through the joint view give the same rewards."""
    facts = team_env_facts(LISTENER, SHORT)
    assert facts.observation_dims == (3, 11) and facts.action_dims == (3, 5)
    venv = shared_team_vec_env(LISTENER, 1, seed=7, env_kwargs=SHORT)
    assert venv.observation_space.shape == (11 + 2,) and venv.action_space.n == 5
    model = PPO("MlpPolicy", venv, seed=0, n_steps=16, batch_size=16)
    policy = SharedTeamPolicy(model, facts)
    joint = make_team_test_env(LISTENER, SHORT)
    joint_obs, _ = joint.reset(seed=7)
    venv.seed(7)
    obs = venv.reset()
    rows_of_joint = np.concatenate([joint_obs, np.eye(2, dtype=np.float32)], axis=1)
    np.testing.assert_allclose(obs, rows_of_joint, rtol=1e-6)
    total = np.zeros(2)
    joint_total = np.zeros(2)
    for _ in range(10):
        actions, _ = model.predict(obs, deterministic=True)
        moves, _ = policy.predict(joint_obs, deterministic=True)
        # the speaker has 3 moves: SuperSuit's padded moves 3 and 4 are its move 0
        np.testing.assert_array_equal(moves, np.where(actions < [3, 5], actions, 0))
        obs, rewards, _, _ = venv.step(actions)
        joint_obs, _, _, _, info = joint.step(moves)
        total += rewards
        joint_total += info["agent_rewards"]
    np.testing.assert_allclose(total, joint_total, rtol=1e-5)
    with pytest.raises(ValueError, match="the model observes 13 entries; this env's agents give 40 with their indices"):
        SharedTeamPolicy(model, team_env_facts("PettingZoo/mpe2-simple_world_comm_v3-v0", SHORT))

    class Highest:  # a model that always picks the highest padded move
        observation_space, action_space = venv.observation_space, venv.action_space

        def predict(self, observation, deterministic=False):
            return np.full(len(observation), 4), None

    moves, _ = SharedTeamPolicy(Highest(), facts).predict(np.zeros((6, 2, 11)))
    np.testing.assert_array_equal(moves, [[0, 4]] * 6)


def test_shared_ppo_trains_on_agents_of_different_kinds(tmp_path):
    ppo = spec("ppo", env_id=LISTENER, budget=256, hyperparams={"n_steps": 32, "batch_size": 64}, n_envs=4)
    result = run(ppo, tmp_path)
    assert result.steps >= 256 and [r["team"] for r in rows(result.run_dir / "evaluations.csv")][:1] == ["team"]
    # 128 env steps per rollout of 4 envs: the budget in env steps, not in SuperSuit's per-agent entries
    assert int(json.loads((result.run_dir / "state.json").read_text())["steps"]) == 256
    with pytest.raises(ValueError, match=r"env_kwargs\['opponents'\]: shared PPO trains one network"):
        shared_team_vec_env(TAG, 1, 0, {**SHORT, "opponents": {"agents": "random"}})


def test_team_episode_tracker_sums_every_agents_rewards():
    per_agent = TeamEpisodeTracker(n_envs=2, n_agents=2, per_agent=True)
    assert per_agent.update([{}] * 4, np.zeros(4, dtype=bool), np.array([1.0, 2.0, 3.0, 4.0])) == []
    records = per_agent.update([{}] * 4, np.array([True, True, False, False]), np.array([0.5, 0.5, 1.0, 1.0]))
    assert [(r.env, r.length, r.team_return) for r in records] == [(0, 2, 4.0)]
    joint = TeamEpisodeTracker(n_envs=2, n_agents=3, per_agent=False)
    infos = [{"agent_rewards": np.array([1.0, 2.0, 3.0])}, {"agent_rewards": np.array([0.0, 0.0, -1.0])}]
    assert [(r.env, r.length, r.team_return) for r in joint.update(infos, np.array([False, True]), np.zeros(2))] == [
        (1, 1, -1.0)
    ]


def test_pettingzoo_specs_refuse_what_they_cannot_run():
    with pytest.raises(ValueError, match=r"env_id must be a PettingZoo id .* got 'CartPole-v1'"):
        spec(env_id="CartPole-v1")
    players = r"\['demaddpg', 'maddpg', 'matd3', 'ppo'"
    with pytest.raises(ValueError, match=r"'fly_to_navigator' runs on the UAV cluster only.*" + players):
        spec("fly_to_navigator", budget=0, n_envs=None)
    with pytest.raises(TypeError, match="n_uavs"):
        RunSpec("maddpg", seed=0, budget=8, eval_interval=8, env_kwargs={"n_uavs": 4}, env_id=TAG)
    with pytest.raises(AttributeError, match="n_uavs is a UAV cluster's; this run is on PettingZoo/mpe2-simple_tag_v4-v0"):
        _ = spec().n_uavs
    assert spec().n_agents == 4 and spec().name == "maddpg/default/PettingZoo+mpe2-simple_tag_v4-v0/seed3"
    with pytest.raises(AttributeError, match="team_facts is a PettingZoo env's"):
        _ = RunSpec("maddpg", seed=0, budget=8, eval_interval=8, env_kwargs={"n_uavs": 4}, n_envs=1).team_facts


def test_final_row_of_team_rows_names_every_team():
    written = [
        {"steps": "0", "team": "a", "members": "x", "fixed": "0", "mean_return": "1.0"},
        {"steps": "0", "team": "b", "members": "y", "fixed": "0", "mean_return": "2.0"},
        {"steps": "5", "team": "a", "members": "x", "fixed": "0", "mean_return": "3.0"},
        {"steps": "5", "team": "b", "members": "y", "fixed": "0", "mean_return": "-4.0"},
    ]
    expected = {"steps": 5.0, "fixed": 0.0, "mean_return": 3.0, "mean_return[a]": 3.0, "mean_return[b]": -4.0}
    assert final_row(written) == expected
    assert final_row([]) == {}


def test_the_mpe2_grid_runs_every_scenario_with_fresh_seeds_and_the_sweeps_winner_where_it_swept():
    assert len(grid.SCENARIOS) == 12 and set(grid.TUNED_SCENARIOS) <= set(grid.SCENARIOS)
    assert grid.TUNING_SEED not in grid.GRID_SEEDS
    assert {len(c) for c in grid.CANDIDATES.values()} == {3}  # the same trial budget for every learner
    best = {scenario: {"maddpg": "lr1e-3", "demaddpg": "bs1024,tau0.01", "ppo": "g0.95"} for scenario in grid.TUNED_SCENARIOS}
    specs = grid.grid_specs(best)
    trained = [s for s in specs if s.algo in grid.LEARNERS]
    assert len(specs) == 12 * 5 * 4 and len(trained) == 12 * 5 * 3
    assert grid.training_runs() == len(trained) + len(grid.tuning_specs()) <= grid.MAX_TRAINING_RUNS
    assert len({s.run_dir("out") for s in specs}) == len(specs)
    zoo = yaml.safe_load((grid.ZOO_DIR / "demaddpg.yml").read_text())["PettingZoo/mpe2-simple_tag_v4-v0"]
    for s in specs:
        assert s.budget == (0 if s.algo == "random" else 300_000) and s.eval_interval == 25_000 and s.eval_episodes == 100
        assert s.env_kwargs == {"max_cycles": 25} and s.seed in grid.GRID_SEEDS
        if s.algo == "demaddpg":
            tuned = {"batch_size": 1024, "tau": 0.01} if s.env_id.endswith(grid.TUNED_SCENARIOS[0] + "-v0") else {}
            if s.env_id == "PettingZoo/mpe2-simple_tag_v4-v0":
                assert s.hyperparams["batch_size"] == zoo["batch_size"] and s.n_envs == zoo["n_envs"]
            for key, value in tuned.items():
                assert s.hyperparams[key] == value
        if s.algo == "ppo":
            tuned_here = any(s.env_id.endswith(f"{t}-v0") for t in grid.TUNED_SCENARIOS)
            assert s.hyperparams.get("gamma") == (0.95 if tuned_here else None)
    with pytest.raises(ValueError, match="must not include the tuning seed 800"):
        grid.grid_specs(best, seeds=[800])


def write_evaluations(run_dir, returns_by_steps, finished=True):
    run_dir.mkdir(parents=True)
    with (run_dir / "evaluations.csv").open("w") as file:
        file.write(
            "steps,episodes,wall_time_s,train_time_s,team,fixed,members,mean_return,std_return,mean_return_per_member\n"
        )
        for steps, returns in returns_by_steps.items():
            for team, (value, fixed) in returns.items():
                file.write(f"{steps},0,{steps / 10},0,{team},{fixed},x,{value},0,{value}\n")
    (run_dir / "state.json").write_text(json.dumps({"finished": finished}))


def test_a_sweep_trial_scores_the_learning_teams_return_over_the_last_evaluations(tmp_path):
    run_dir = tmp_path / "run"
    evaluations = {0: {"a": (-100, 0)}, 25: {"a": (-10, 0)}, 50: {"a": (-20, 0)}, 75: {"a": (-30, 0)}}
    write_evaluations(run_dir, {s: {**r, "fixed": (50, 1)} for s, r in evaluations.items()})
    value, attrs = grid.trial_score(run_dir)
    assert value == pytest.approx(-20) and attrs["final_return"] == -30 and attrs["wall_time_s"] == 7.5
    assert grid.learning_return(rows(run_dir / "evaluations.csv"), 0) == -100
    unfinished = tmp_path / "unfinished"
    write_evaluations(unfinished, evaluations, finished=False)
    with pytest.raises(RuntimeError, match="is not finished"):
        grid.trial_score(unfinished)
    with pytest.raises(RuntimeError, match="tuning of maddpg on simple_spread_v4 is not finished"):
        grid.best_candidates(tmp_path)


def test_record_candidates_adds_each_candidate_once_and_returns_the_best(tmp_path):
    storage = journal_storage(tmp_path / "study.log")
    scored = []

    def score(name):
        scored.append(name)
        return {"a": 1.0, "b": 3.0, "c": 2.0}[name], {"seen": name}

    assert record_candidates(storage, "s", ["a", "b"], score) == "b"
    assert record_candidates(storage, "s", ["a", "b", "c"], score) == "b"
    assert scored == ["a", "b", "c"]


def test_run_grid_runs_pettingzoo_specs_in_workers(tmp_path):
    specs = [spec(budget=80), spec("demaddpg", env_id=LISTENER, budget=80)]
    results = run_grid(specs, tmp_path, workers=2)
    assert [r.status for r in results] == ["trained", "trained"]
    assert "mean_return[team]" in results[1].final


def fake_run(out, algo, seed, returns, scenario="simple_tag_v4", label="grid", finished=True):
    """A run folder of the MPE2 grid with evaluations at 0, 100k, 200k and 300k: ``returns[team]`` at each."""
    run_dir = out / "runs" / algo / label / f"PettingZoo+mpe2-{scenario}-v0" / f"seed{seed}"
    run_dir.mkdir(parents=True)
    (run_dir / "spec.json").write_text(json.dumps({"algo": algo, "seed": seed, "env_id": f"PettingZoo/mpe2-{scenario}-v0"}))
    (run_dir / "state.json").write_text(json.dumps({"finished": finished}))
    with (run_dir / "evaluations.csv").open("w") as file:
        file.write(
            "steps,episodes,wall_time_s,train_time_s,team,fixed,members,mean_return,std_return,mean_return_per_member\n"
        )
        for k, steps in enumerate((0, 100_000, 200_000, 300_000) if algo != "random" else (0,)):
            for team, values in returns.items():
                members = 3 if team == "adversaries" else 1
                file.write(f"{steps},0,{steps / 500},{steps / 1000},{team},0,x,{values[k]},0,{values[k] / members}\n")


def test_the_report_gives_each_teams_return_with_intervals_and_flags_rising_curves(tmp_path):
    from sb3_demaddpg.experiments.reporting.stats import t_interval
    from sb3_demaddpg.experiments.suites.mpe2 import report

    fake_run(tmp_path, "maddpg", 801, {"adversaries": [0, 10, 20, 30], "agents": [0, -5, -5, -5]})
    fake_run(tmp_path, "maddpg", 802, {"adversaries": [0, 12, 21, 32], "agents": [0, -7, -6, -8]})
    fake_run(tmp_path, "maddpg", 803, {"adversaries": [0, 1, 2, 3], "agents": [0, 0, 0, 0]}, finished=False)
    fake_run(tmp_path, "random", 801, {"adversaries": [9], "agents": [-3]})
    fake_run(tmp_path, "random", 802, {"adversaries": [6], "agents": [-1]})
    evaluations = report.read_grid(tmp_path)
    assert sorted(set(evaluations["seed"])) == [801, 802]  # the unfinished run is left out
    header, rows = report.scenario_rows("simple_tag_v4", evaluations, {"maddpg": "lr1e-3", "demaddpg": "-", "ppo": "-"})
    assert header[3:6] == [
        "adversaries: return summed over members",
        "adversaries: per member",
        "adversaries: change over the last 100k",
    ]
    random, maddpg = rows
    assert random[:5] == ["random moves", "-", "2", report._fmt(t_interval([9, 6])), report._fmt(t_interval([3, 2]))]
    assert maddpg[:4] == ["MADDPG", "lr1e-3", "2", report._fmt(t_interval([30, 32]))]
    assert maddpg[4] == report._fmt(t_interval([10, 32 / 3]))
    assert maddpg[5] == report._fmt(t_interval([10, 11])) + " rising"
    assert maddpg[8] == report._fmt(t_interval([0, -2]))  # the agents' change: no sign
    assert maddpg[-2:] == ["1,000", f"{600 / 60:.1f}"]  # 300k steps in 300 s of training, 600 s of wall time
    assert len(grid.finished_files(tmp_path)) == 4 * 3 and all(path.is_file() for path in grid.finished_files(tmp_path))
    assert not any("seed803" in str(path) for path in grid.finished_files(tmp_path))
    text = report.report(tmp_path, tmp_path / "curves.png")
    assert "### simple_tag_v4" in text and "4 of the grid's 240 runs are finished" in text
    assert (tmp_path / "curves.png").stat().st_size > 0


def test_the_differences_are_seed_by_seed_over_the_seeds_every_learner_finished(tmp_path):
    from sb3_demaddpg.experiments.reporting.stats import t_interval
    from sb3_demaddpg.experiments.suites.mpe2 import report

    finals = {"maddpg": (30, 32, 50), "demaddpg": (33, 36, 0), "ppo": (20, 31, 0)}  # at 300k, seeds 801-803
    for algo, values in finals.items():
        for seed, value in zip((801, 802, 803), values):
            if not (algo != "maddpg" and seed == 803):  # seed 803 has MADDPG's run only
                fake_run(tmp_path, algo, seed, {"adversaries": [0, 0, 0, value], "agents": [0, 0, 0, -value]})
    fake_run(tmp_path, "random", 801, {"adversaries": [9], "agents": [-3]})
    fake_run(tmp_path, "maddpg", 801, {"agents": [0, 0, 0, -9]}, scenario="simple_v3")  # one learner: no row
    assert report.differences_table(report.read_grid(tmp_path / "none")) == ""
    lines = report.differences_table(report.read_grid(tmp_path)).splitlines()
    pairs = "DE-MADDPG minus MADDPG | shared PPO minus MADDPG | shared PPO minus DE-MADDPG"
    assert lines[0] == f"| scenario | team | seeds | {pairs} |"
    assert len(lines) == 4 and not any("simple_v3" in line for line in lines)

    def cells(*compared):
        return " | ".join(report._fmt(t_interval(np.subtract(first, second))) for first, second in compared)

    adversaries = cells(([33, 36], [30, 32]), ([20, 31], [30, 32]), ([20, 31], [33, 36]))
    assert lines[2] == f"| simple_tag_v4 | adversaries | 2 | {adversaries} |"
    agents = cells(([-33, -36], [-30, -32]), ([-20, -31], [-30, -32]), ([-20, -31], [-33, -36]))
    assert lines[3] == f"| simple_tag_v4 | agents | 2 | {agents} |"


def test_a_change_smaller_than_a_hundredth_of_the_return_is_no_trend():
    from sb3_demaddpg.experiments.reporting.stats import Interval
    from sb3_demaddpg.experiments.suites.mpe2.report import trend

    assert trend(Interval(0.05, 0.01, 0.09, 5), -8.3) == ""  # above 0, but 0.6% of the return
    assert trend(Interval(2.0, 1.0, 3.0, 5), -20.0) == " rising"
    assert trend(Interval(-2.0, -3.0, -1.0, 5), -20.0) == " falling"
    assert trend(Interval(2.0, -1.0, 5.0, 5), -20.0) == ""


def test_head_to_head_plays_every_method_against_every_other_and_its_diagonal_is_the_runs_own_evaluation(tmp_path):
    from sb3_demaddpg.experiments.suites.mpe2.head_to_head import head_to_head

    ppo = {"n_steps": 32, "batch_size": 64}
    seed3 = [spec("maddpg"), spec("demaddpg"), spec("ppo", hyperparams=ppo), spec("random", budget=0, n_envs=None)]
    seed4 = [spec("maddpg", seed=4), spec("demaddpg", seed=4)]  # DE-MADDPG's is not run: seed 4 is skipped
    run_grid(seed3 + seed4[:1], tmp_path / "runs", workers=1)
    path = head_to_head(tmp_path, seed3 + seed4, verbose=0)
    played = rows(path)
    assert {r["seed"] for r in played} == {"3"}
    assert len(played) == 4 * 4 * 2  # every method as the adversaries x every method as the prey, a row per team
    by = {(r["assignment"], r["team"]): float(r["mean_return"]) for r in played}
    for algo in ("maddpg", "demaddpg", "ppo", "random"):
        own = rows(spec(algo).run_dir(tmp_path / "runs") / "evaluations.csv")[-2:]
        for row in own:
            assert by[(f"adversaries={algo} agents={algo}", row["team"])] == pytest.approx(float(row["mean_return"]), abs=1e-4)
    # the prey of one method against the adversaries of another: its moves are its own model's
    maddpg = MADDPG.load(spec("maddpg").run_dir(tmp_path / "runs") / "model.zip")
    test_env = make_team_test_env(TAG, SHORT)
    teams = evaluate_teams({"adversaries": "random", "agents": maddpg}, test_env, 3, 1_000_000, action_seed=3)
    assert by[("adversaries=random agents=maddpg", "agents")] == pytest.approx(teams["agents"].mean, abs=1e-4)
    assert head_to_head(tmp_path, seed3 + seed4, verbose=0) == path and len(rows(path)) == len(played)  # nothing twice


def test_the_head_to_head_tables_give_each_teams_return_against_each_opponent(tmp_path):
    from sb3_demaddpg.experiments.reporting.stats import t_interval
    from sb3_demaddpg.experiments.run.files import write_rows
    from sb3_demaddpg.experiments.suites.mpe2 import report
    from sb3_demaddpg.experiments.suites.mpe2.head_to_head import COLUMNS

    assert report.head_to_head_tables(tmp_path) == ""
    returns = {  # (adversaries' method, agents' method) -> (adversaries', agents') return, per seed
        ("maddpg", "maddpg"): [(10, -10), (12, -12)],
        ("maddpg", "random"): [(30, -30), (34, -34)],
        ("random", "maddpg"): [(1, -1), (3, -3)],
        ("random", "random"): [(9, -9), (7, -7)],
    }
    rows = [
        dict(zip(COLUMNS, (TAG, seed, f"adversaries={a} agents={b}", team, method, value, value)))
        for (a, b), per_seed in returns.items()
        for seed, values in zip((801, 802), per_seed)
        for team, method, value in zip(("adversaries", "agents"), (a, b), values)
    ]
    write_rows(tmp_path / "head_to_head.csv", COLUMNS, rows, append=False)
    text = report.head_to_head_tables(tmp_path)
    assert "### simple_tag_v4 (2 seeds)" in text
    adversaries, agents = text.split("The return of ")[1:]

    def row(name, *cells):
        return f"| {name} | " + " | ".join(report._fmt(t_interval(values)) for values in cells) + " |"

    assert row("random moves", [9, 7], [1, 3]) in adversaries  # against random moves, against MADDPG
    assert row("MADDPG", [30, 34], [10, 12]) in adversaries
    # the prey's table: its method in the rows, the adversaries' in the columns
    assert row("MADDPG", [-1, -3], [-10, -12]) in agents and row("random moves", [-9, -7], [-30, -34]) in agents

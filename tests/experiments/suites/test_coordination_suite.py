"""The coordination suite: its own folder and cap, one tuning run per candidate and task, one choice for every task."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.__main__ import suite_of
from sb3_demaddpg.experiments.suites.coordination import report
from sb3_demaddpg.experiments.suites.coordination import suite as coordination
from sb3_demaddpg.experiments.suites.suite import SuiteTask
from sb3_demaddpg.experiments.suites.tasks import suite as tasks

ROOT = Path(__file__).resolve().parents[3]


def test_its_runs_its_folder_and_its_cap(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    suite = suite_of("coordination")
    assert suite.out == Path("results/coordination") and suite.max_training_runs == 80
    assert suite.out != tasks.SUITE.out and suite.tuning_seed == 105 and set(suite.seeds) == {700, 701, 702, 703, 704}
    specs = suite.tuning_specs()
    # one folder per candidate and task: the four tasks share the UAV cluster's n = 8
    assert len({spec.run_dir(tmp_path) for spec in specs}) == len(specs) == 20
    base = tasks.CANDIDATES["demaddpg"]["sets,tf1"]
    for spec in specs:  # the tasks suite's choice on the jamming task where UAVs see slots, its defaults on v0
        if spec.env_kwargs.get("observation", "own") == "own":
            assert "share_parameters" not in spec.hyperparams and "policy_kwargs" not in spec.hyperparams
        else:
            assert {k: spec.hyperparams[k] for k in base} == base
        assert spec.hyperparams.get("decomposition", "sum") == ("sum" if spec.label.endswith("-defaults") else "scaled")
        assert spec.hyperparams.get("local_weight", 1.0) == (3.0 if "-scaled+lw3" in spec.label else 1.0)
        assert spec.hyperparams.get("n_steps", 1) == (3 if spec.label.endswith("+n3") else 1)
        demo = {k: spec.hyperparams[k] for k in ("demonstrations", "bc_weight") if k in spec.hyperparams}
        assert demo == (coordination.DEMONSTRATIONS if spec.label.endswith("+demo") else {})
    suite.main(["tune", "--dry-run", "--out", str(tmp_path)])
    # 20 tuning runs; the grid: 4 tasks x 5 seeds, with demonstrations on 2 tasks, and shared PPO on the hold task
    assert capsys.readouterr().out.splitlines()[-1] == "20 runs in this stage, 20 to make; 55 training runs in the experiment"
    # the any-n models count one run per seed, trained (a seed folder) or summarised
    (tmp_path / "any_n/hold/seed700").mkdir(parents=True)
    (tmp_path / "any_n/hold/summary.json").write_text(json.dumps({"seeds": [700, 701]}))
    assert coordination.any_n_runs(tmp_path) == 2 and suite.training_runs(tmp_path) == 57
    capped = dataclasses.replace(suite, max_training_runs=20)
    with pytest.raises(SystemExit):
        capped.main(["tune", "--dry-run", "--out", str(tmp_path)])


def test_the_choice_is_the_best_mean_over_the_tuning_tasks() -> None:
    scores = {"defaults": {"hold": 0.1, "jam": 0.9, "v0": 1.0}, "scaled": {"hold": 0.8, "jam": 0.8, "v0": 0.9}}
    assert coordination.chosen_candidate(scores) == "scaled"
    scores["scaled"]["hold"] = 0.3
    assert coordination.chosen_candidate(scores) == "defaults"
    del scores["scaled"]["v0"]  # a candidate not finished everywhere is not chosen
    assert coordination.chosen_candidate({"scaled": scores["scaled"]} | {"defaults": scores["defaults"]}) == "defaults"
    with pytest.raises(ValueError, match="no candidate has finished on every tuning task"):
        coordination.chosen_candidate({"scaled": scores["scaled"]})
    # learning from the planner has rows of its own: it is never the pure-RL choice, however well it scores
    best = {"hold": 1.0, "jam": 1.0, "v0": 1.0}
    assert coordination.chosen_candidate(scores | {"scaled,lw3,demo": best}) == "defaults"
    assert not coordination.is_pure_rl("scaled,lw3,demo") and coordination.is_pure_rl("scaled,lw3,n3")


def test_the_grid_trains_the_choice_with_and_without_the_planner_and_shared_ppo_on_hold() -> None:
    suite = suite_of("coordination")
    best = {task: {"demaddpg": "scaled,lw3"} for task in suite.tuning_tasks}
    specs = suite.grid_specs(best)
    assert {spec.seed for spec in specs} == set(coordination.GRID_SEEDS)
    rows = {(spec.algo, spec.label) for spec in specs}
    assert rows == {("demaddpg", task) for task in ("hold", "jam", "v0", "all")} | {
        ("demaddpg", "hold-demo"),
        ("demaddpg", "all-demo"),
        ("ppo", "hold"),
    }
    for spec in specs:
        if spec.algo == "demaddpg":
            chosen = coordination.CANDIDATES["demaddpg"]["scaled,lw3"]
            assert {k: spec.hyperparams[k] for k in chosen} == chosen
            with_planner = spec.label.endswith("-demo")
            assert ("demonstrations" in spec.hyperparams) == with_planner
    # shared PPO at the tasks suite's settings on the hold task: its committed choice, and the published runs' spec
    assert tasks.best_candidates(ROOT / tasks.OUT)["ppo"] == coordination.PPO_CANDIDATE
    published = json.loads((ROOT / tasks.OUT / "runs/ppo/hold/n8/seed500/spec.json").read_text())
    ppo = next(spec for spec in specs if spec.algo == "ppo" and spec.seed == 700).to_dict()
    assert {**ppo, "seed": 500} == RunSpec.from_dict(published).to_dict()


def test_tuning_runs_and_the_table(tmp_path: Path) -> None:
    suite = suite_of("coordination")
    tiny_tasks = {
        task: SuiteTask(env_kwargs={**the.env_kwargs, "n_uavs": 6, "max_steps": 60, "loss_window": [5, 30]}, title=the.title)
        for task, the in suite.tasks.items()
    }
    small = {"learning_starts": 16, "policy_kwargs": {}, "share_parameters": False}
    candidates = {name: {**c, **small} for name, c in suite.candidates["demaddpg"].items()}
    candidates["scaled,lw3,demo"]["demonstrations"] = 32  # two steps of the planner in each of the 16 clusters
    tiny = dataclasses.replace(
        suite, tasks=tiny_tasks, budget=64, eval_interval=32, eval_episodes=2, candidates={"demaddpg": candidates}
    )
    best = tiny.tune(tmp_path, workers=1, verbose=0)
    assert set(best) == {"hold", "jam", "v0", "all"}
    # one choice for every task, from the recorded values of all four, and never the run with demonstrations
    assert len({by_algo["demaddpg"] for by_algo in best.values()}) == 1
    values = tiny.recorded_values(tmp_path, "demaddpg")
    assert set(values) == set(candidates) and all(set(by_task) == set(best) for by_task in values.values())
    assert best["hold"]["demaddpg"] == coordination.chosen_candidate(values)
    spec = json.loads((tmp_path / "runs/demaddpg/tune-hold-scaled/n6/seed105/spec.json").read_text())
    assert spec["hyperparams"]["decomposition"] == "scaled" and spec["env_kwargs"]["task"] == "hold"
    text = report.table(tmp_path, tiny)
    rows = [line.split(" | ")[0].removeprefix("| ") for line in text.splitlines() if line.startswith("| ")]
    assert rows[1:] == [name for name in candidates for _ in range(4)]
    assert "not finished" not in text and "Chosen for every task" in text
    assert "| hold | not finished |" in report.table(tmp_path / "empty", tiny)


def test_the_grid_and_its_tables_beside_the_published_grid(tmp_path: Path) -> None:
    suite = suite_of("coordination")
    fields = {"n_uavs": 6, "max_steps": 60, "loss_window": [5, 30]}
    tiny_tasks = {
        task: SuiteTask(env_kwargs={**the.env_kwargs, **fields}, title=the.title, tuned_on=the.tuned_on)
        for task, the in suite.tasks.items()
    }
    small = {"learning_starts": 16, "policy_kwargs": {}, "share_parameters": False}
    candidates = {name: {**c, **small} for name, c in suite.candidates["demaddpg"].items()}
    candidates["scaled,lw3,demo"]["demonstrations"] = 32
    tiny = dataclasses.replace(
        suite, tasks=tiny_tasks, budget=48, eval_interval=48, eval_episodes=2, candidates={"demaddpg": candidates},
        seeds=(700, 701),
    )  # fmt: skip
    tiny.tune(tmp_path, workers=1, verbose=0)
    tiny.main(["grid", "--out", str(tmp_path)])
    text, rows = report.grid_tables(tmp_path, tiny, ROOT / report.PUBLISHED, figure=tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 10_000  # a panel per task
    assert set(rows) == {"hold", "jam", "v0", "all"}
    # the published grid's DE-MADDPG beside the new rows where it ran, the planner's demonstrations and PPO on hold
    learners = {"published", "demaddpg", "demo", "ppo"}
    assert learners <= set(rows["hold"])
    assert "published" not in rows["all"] and "demo" in rows["all"] and "ppo" not in rows["jam"]
    assert rows["hold"]["published"]["n"] == "5 seeds" and rows["hold"]["demaddpg"]["n"] == "2 seeds"
    assert "### UAVClusterAll-v0" in text and "| planner | 2 episodes |" in text
    assert (tmp_path / "final_episodes.csv").is_file() and (tmp_path / "reference_episodes.csv").is_file()
    lines = report.targets(rows, None).splitlines()
    assert len(lines) == 2 + 8 and lines[-1].endswith("| not measured |")
    assert all(line.endswith(("**met** |", "**not met** |", "not measured |")) for line in lines[2:])
    table = report.differences(rows).splitlines()
    assert "| hold | with the planner's demonstrations minus shared PPO |" in "\n".join(table)
    assert not any(line.startswith("| jam | shared PPO") for line in table)  # PPO is rerun on hold only
    summary = {"seeds": [700, 701, 702], "n": {"4": {"success": 0.97}, "64": {"success": 0.9}}}
    assert report.targets(rows, summary).splitlines()[-1] == (
        "| any-n hold model (n = 4 to 64): >= 0.95 at every n, 3 seeds | lowest 0.900 (n = 64, 3 seeds) | **not met** |"
    )

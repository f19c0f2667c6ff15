"""The MATD3 suite: its runs sit beside the published grids', its reruns are theirs, and its over-estimation figure."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_demaddpg import MADDPG
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.__main__ import suite_of
from sb3_demaddpg.experiments.suites.matd3 import report
from sb3_demaddpg.experiments.suites.matd3 import suite as matd3
from sb3_demaddpg.experiments.suites.matd3.overestimation import measure

ROOT = Path(__file__).resolve().parents[3]
th.set_num_threads(1)


def test_the_suite_plans_its_50_runs_under_its_own_cap(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    suite = suite_of("matd3")
    assert suite.out == Path("results/matd3") and suite.max_training_runs == 50
    suite.main(["grid", "--dry-run", "--out", str(tmp_path)])
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == "50 runs in this stage, 50 to make; 50 training runs in the experiment"
    specs = matd3.grid(suite, tuple(suite.tasks), {})
    assert [s.algo for s in specs].count("matd3") == 30 and len(specs) == 50
    with pytest.raises(SystemExit):
        suite.main(["tune", "--dry-run", "--out", str(tmp_path)])
    assert "has no tuning and no probes" in capsys.readouterr().err


@pytest.mark.parametrize(("task", "algo"), matd3.RERUNS)
def test_the_reruns_are_the_published_grids_runs(task: str, algo: str) -> None:
    for seed in matd3.seeds_of(task):
        spec = matd3.spec_of(matd3.SUITE, algo, task, seed, {})
        published = RunSpec.from_dict(json.loads((ROOT / report.published_dir(spec) / "spec.json").read_text()))
        assert published == spec


@pytest.mark.parametrize("task", [*matd3.UAV_TASKS, *matd3.MPE2_SCENARIOS])
def test_matd3_runs_are_maddpgs_published_settings_plus_its_own_keys(task: str) -> None:
    seed = matd3.seeds_of(task)[0]
    new = matd3.spec_of(matd3.SUITE, "matd3", task, seed, {}).to_dict()
    path = ROOT / report.published_dir(matd3.spec_of(matd3.SUITE, "maddpg", task, seed, {})) / "spec.json"
    published = RunSpec.from_dict(json.loads(path.read_text())).to_dict()
    own = {k: v for k, v in new["hyperparams"].items() if published["hyperparams"].get(k) != v}
    assert own == matd3.MATD3_DEFAULTS
    assert {k: v for k, v in new.items() if k not in ("algo", "hyperparams")} == {
        k: v for k, v in published.items() if k not in ("algo", "hyperparams")
    }


def _copy_published(spec, out: Path) -> Path:
    run_dir = spec.run_dir(out / "runs")
    shutil.copytree(ROOT / report.published_dir(spec), run_dir)
    return run_dir


def test_the_rerun_table_says_equal_only_where_every_column_but_the_clocks_is(tmp_path: Path) -> None:
    task = "simple_push_v3"
    specs = [matd3.spec_of(matd3.SUITE, "maddpg", task, seed, {}) for seed in matd3.MPE2_SEEDS[:2]]
    same, changed = (_copy_published(spec, tmp_path) for spec in specs)
    for run_dir, column in ((same, "wall_time_s"), (changed, "mean_return")):
        with open(run_dir / "evaluations.csv") as f:
            rows = list(csv.DictReader(f))
        rows[-1][column] = "1234.5"
        with open(run_dir / "evaluations.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    table = report.rerun_table(tmp_path, [task])
    assert f"| {task} | MADDPG | 801 | equal |" in table
    assert f"| {task} | MADDPG | 802 | differs from 300000 env steps: mean_return |" in table
    assert f"| {task} | MADDPG | 803 | not run yet |" in table


def test_the_comparison_is_welchs_interval_of_the_new_rows_against_the_published(tmp_path: Path) -> None:
    task = "hold"
    for seed in matd3.UAV_SEEDS:  # MATD3 "finished" with the published MADDPG's evaluations: a difference of 0
        spec = matd3.spec_of(matd3.SUITE, "matd3", task, seed, {})
        shutil.copytree(
            ROOT / report.published_dir(matd3.spec_of(matd3.SUITE, "maddpg", task, seed, {})), spec.run_dir(tmp_path / "runs")
        )
    (row, against_reruns, twin) = report.comparison_rows(tmp_path, task)
    assert row[1] == "MATD3" and row[2] == "5 of 5" and row[3] == row[4].removeprefix("MADDPG ")
    assert row[5].startswith("0.000 [") and row[6] == "no"
    assert against_reruns[4] == "MADDPG rerun here -" and against_reruns[6] == "-"  # no rerun in this folder
    assert twin[1] == "DE-MADDPG (twin global critics)" and twin[2] == "0 of 5" and twin[6] == "-"


def test_with_gamma_0_the_return_collected_is_the_first_steps_reward() -> None:
    spec = matd3.spec_of(matd3.SUITE, "maddpg", "hold", 0, {})
    spec = dataclasses.replace(spec, n_envs=2, hyperparams={**spec.hyperparams, "gamma": 0.0})
    model = MADDPG("MlpPolicy", spec.target.make_env("joint", 2, 0), gamma=0.0, seed=0, learning_starts=10, batch_size=8)
    figures = measure(model, spec, episodes=6, seed=5)
    env = spec.target.make_env("joint", 6, 5)
    obs = env.reset()
    _, rewards, _, _ = env.step(model.predict(obs, deterministic=True)[0])
    assert figures["return"] == pytest.approx(float(np.mean(rewards)), rel=1e-5)  # every critic learns the team reward
    with th.no_grad():
        obs_t = th.as_tensor(obs, dtype=th.float32)
        value = model._values(model.critic, obs_t, model.actor(obs_t), th.ones(6, model.n_agents)).mean()
    assert figures["value"] == pytest.approx(float(value), rel=1e-5)
    assert figures["gap"] == pytest.approx(figures["value"] - figures["return"], rel=1e-5, abs=1e-5)


def test_the_overestimation_table_puts_each_run_under_its_own_task(tmp_path: Path) -> None:
    for task, value in (("jam", 3.0), ("hold", 5.0)):  # both UAV tasks' runs live in folders named n8
        for seed in matd3.UAV_SEEDS[:2]:
            run_dir = _copy_published(matd3.spec_of(matd3.SUITE, "maddpg", task, seed, {}), tmp_path)
            figures = {"episodes": 2, "value": value + seed - 500, "return": 1.0, "gap": value + seed - 501}
            (run_dir / "overestimation.json").write_text(json.dumps(figures))
    table = report.overestimation_table(tmp_path, list(matd3.UAV_TASKS))
    assert "| UAVClusterJam-v0 | MADDPG | 2 | 3.50 [-2.85, 9.85] | 1.00 [1.00, 1.00] | 2.50 [-3.85, 8.85] |" in table
    assert "| UAVClusterHold-v0 | MADDPG | 2 | 5.50 [-0.85, 11.85] | 1.00 [1.00, 1.00] | 4.50 [-1.85, 10.85] |" in table


def test_the_head_to_head_differences_compare_one_teams_players_against_one_opponent() -> None:
    rows = []
    for seed, shift in ((801, 0.0), (802, 0.2), (803, 0.4)):
        for adversaries, agents, returns in (("maddpg", "maddpg", (-2.0, -9.0)), ("maddpg", "matd3", (-2.5, -8.0))):
            assignment = f"adversaries={adversaries} agents={agents}"
            for team, method, value in (("adversaries", adversaries, returns[0]), ("agents", agents, returns[1])):
                rows.append({"seed": str(seed), "assignment": assignment, "team": team, "method": method,
                             "mean_return": str(value + shift)})  # fmt: skip
    table = report._head_to_head_differences(rows)
    # MATD3's agents against MADDPG's adversaries: +1.0 on every seed (sd 0.2 on both sides, 3 seeds: t(4) = 2.776)
    assert "| agents | MADDPG | 1.00 [0.55, 1.45] | yes |" in table
    assert "| adversaries | MADDPG | - | - |" in table  # MATD3 never played the adversaries here

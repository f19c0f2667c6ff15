"""The experiment runner (CSVs, resume, skip, workers), its configs and statistics, and the paper pipeline, on tiny budgets."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch as th
from filelock import FileLock
from scipy import stats

from sb3_demaddpg.experiments import (
    EPISODE_COLUMNS,
    EVAL_COLUMNS,
    EVAL_SEED,
    RunSpec,
    paper,
    paper_grid,
    paper_report,
    paper_results,
    parse_overrides,
    read_evaluations,
    read_zoo_settings,
    run,
    run_grid,
    runner,
)
from sb3_demaddpg.experiments.reporting.figures import CURVE_COLUMNS, SUMMARY_COLUMNS
from sb3_demaddpg.experiments.reporting.stats import t_interval, t_quantile_975, welch_interval
from sb3_demaddpg.experiments.run.configs import build_hyperparams

th.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[3]
FAST = {"learning_starts": 40, "batch_size": 32, "policy_kwargs": "dict(net_arch=[32])"}
ENV = {"n_uavs": 3, "max_steps": 12}


def spec(budget: int = 240, algo: str = "demaddpg", **kwargs) -> RunSpec:
    values = {
        "seed": 0,
        "budget": budget,
        "eval_interval": 80,
        "hyperparams": FAST if algo in ("demaddpg", "maddpg") else {},
        "env_kwargs": ENV,
        "n_envs": 4,
        "eval_episodes": 10,
        **kwargs,
    }
    return RunSpec(algo, **values)


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def header(path: Path) -> list[str]:
    with path.open(newline="") as file:
        return next(csv.reader(file))


def check_continuous(run_dir: Path, steps: list[int]) -> None:
    evals = rows(run_dir / "evaluations.csv")
    assert [int(r["steps"]) for r in evals] == steps
    episodes = rows(run_dir / "episodes.csv")
    assert [int(r["episode"]) for r in episodes] == list(range(1, len(episodes) + 1))  # no gap, no duplicate
    assert np.all(np.diff([int(r["steps"]) for r in episodes]) >= 0)
    assert int(evals[-1]["episodes"]) == len(episodes)
    assert np.all(np.diff([int(r["episodes"]) for r in evals]) >= 0)
    assert np.all(np.diff([float(r["wall_time_s"]) for r in evals]) >= 0)


def test_run_writes_csvs_and_skips_finished(tmp_path):
    result = run(spec(), tmp_path)
    run_dir = tmp_path / "demaddpg" / "default" / "n3" / "seed0"
    assert result.status == "trained" and result.run_dir == run_dir and result.steps == 240
    assert header(run_dir / "evaluations.csv") == list(EVAL_COLUMNS)
    assert header(run_dir / "episodes.csv") == list(EPISODE_COLUMNS)
    check_continuous(run_dir, [0, 80, 160, 240])
    assert result.episodes == len(rows(run_dir / "episodes.csv")) > 0
    evals = rows(run_dir / "evaluations.csv")
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 and float(r["train_time_s"]) <= float(r["wall_time_s"]) for r in evals)
    for name in ("model.zip", "replay_buffer.pkl", "spec.json", "state.json"):
        assert (run_dir / name).is_file()
    state = json.loads((run_dir / "state.json").read_text())
    assert state["finished"] and state["steps"] == 240
    before = (run_dir / "evaluations.csv").read_text(), (run_dir / "model.zip").stat().st_mtime_ns
    again = run(spec(), tmp_path)
    assert again.status == "skipped" and again.final == pytest.approx(result.final, nan_ok=True)
    assert ((run_dir / "evaluations.csv").read_text(), (run_dir / "model.zip").stat().st_mtime_ns) == before


def test_resume_with_a_larger_budget_reloads_model_and_buffer(tmp_path):
    first = run(spec(budget=160), tmp_path)
    run_dir = first.run_dir
    from sb3_demaddpg import DEMADDPG

    half = DEMADDPG.load(run_dir / "model.zip")
    half.load_replay_buffer(run_dir / "replay_buffer.pkl")
    half_updates, half_size = half._n_updates, half.replay_buffer.size()
    second = run(spec(budget=320), tmp_path)
    assert second.status == "resumed" and second.steps == 320 and second.episodes >= first.episodes
    check_continuous(run_dir, [0, 80, 160, 240, 320])
    full = DEMADDPG.load(run_dir / "model.zip")
    full.load_replay_buffer(run_dir / "replay_buffer.pkl")
    assert full.num_timesteps == 320
    # the second session went on from the first one's updates and transitions, not from a fresh model and buffer
    assert full._n_updates > half_updates + 15  # about 19 updates in the second session (train_freq=2)
    assert full.replay_buffer.size() > half_size + 30
    assert json.loads((run_dir / "state.json").read_text())["sessions"] == 2


def test_resume_after_a_crash_drops_rows_past_the_checkpoint(tmp_path, monkeypatch):
    original = runner._Session.evaluate

    class Crash(Exception):
        pass

    def crashing(self, steps):
        row = original(self, steps)
        if steps == 240:
            raise Crash  # after the row is written, before the next checkpoint
        return row

    monkeypatch.setattr(runner._Session, "evaluate", crashing)
    with pytest.raises(Crash):
        run(spec(budget=320), tmp_path)
    run_dir = spec().run_dir(tmp_path)
    assert [int(r["steps"]) for r in rows(run_dir / "evaluations.csv")] == [0, 80, 160, 240]
    assert json.loads((run_dir / "state.json").read_text())["steps"] == 160
    FileLock(run_dir / "lock", timeout=0).acquire()  # the crashed run holds no lock (raises filelock.Timeout if it did)
    monkeypatch.setattr(runner._Session, "evaluate", original)
    result = run(spec(budget=320), tmp_path)
    assert result.status == "resumed"
    check_continuous(run_dir, [0, 80, 160, 240, 320])


def test_spec_validation(tmp_path):
    with pytest.raises(ValueError, match="unknown algorithm"):
        spec(algo="dqn")
    with pytest.raises(ValueError, match="no hyperparameter 'gama'"):
        spec(hyperparams={"gama": 0.9})
    with pytest.raises(ValueError, match="'seed' is set by the runner"):
        spec(hyperparams={"seed": 3})
    with pytest.raises(ValueError, match="budget must be a multiple of n_envs=4"):
        spec(budget=242)
    with pytest.raises(ValueError, match="eval_interval"):
        spec(eval_interval=0)
    with pytest.raises(ValueError, match="seed must be an int"):
        spec(seed=EVAL_SEED)
    with pytest.raises(ValueError, match="label"):
        spec(label="a/b")
    with pytest.raises(ValueError, match="JSON"):
        spec(hyperparams={"policy_kwargs": {"activation_fn": th.nn.Tanh}})
    with pytest.raises(TypeError, match="n_uav"):
        spec(env_kwargs={"n_uav": 3})
    with pytest.raises(ValueError, match="n_uavs"):
        spec(env_kwargs={"n_uavs": 1})
    run(spec(budget=80), tmp_path)
    with pytest.raises(ValueError, match=r"other settings.*gamma"):
        run(spec(budget=80, hyperparams={**FAST, "gamma": 0.9}), tmp_path)
    assert spec(n_envs=None).n_envs == 16 and spec(algo="ppo", n_envs=None).n_envs == 8


def test_ppo_scripted_and_workers(tmp_path):
    ppo = run(spec(budget=160, algo="ppo", hyperparams={"n_steps": 16, "batch_size": 48}), tmp_path)
    assert ppo.status == "trained" and ppo.steps == 160
    check_continuous(ppo.run_dir, [0, 80, 160])
    assert ppo.episodes > 0  # counted per cluster, not per UAV
    episodes = rows(ppo.run_dir / "episodes.csv")
    assert {int(r["env"]) for r in episodes} <= set(range(4)) and all(int(r["length"]) <= 12 for r in episodes)
    scripted = [spec(algo=a, seed=s, budget=0) for a in ("fly_to_navigator", "random") for s in (0, 1)]
    results = run_grid(scripted, tmp_path, workers=2)
    assert [r.status for r in results] == ["evaluated"] * 4
    assert [r.status for r in run_grid(scripted, tmp_path)] == ["skipped"] * 4
    table = read_evaluations(tmp_path)
    assert len(table) == 3 + 4 and set(table["algo"]) == {"ppo", "fly_to_navigator", "random"}
    fly = table[table["algo"] == "fly_to_navigator"]
    assert (fly["steps"] == 0).all() and fly["success_rate"].nunique() == 1  # deterministic controller, same test episodes
    with pytest.raises(ValueError, match="share the run folder"):
        run_grid([scripted[0], scripted[0]], tmp_path)


def test_configs(tmp_path):
    assert parse_overrides(["gamma=0.95", "train_freq=[1, 'step']", "straight_through=false", "policy_kwargs=dict(a=1)"]) == {
        "gamma": 0.95,
        "train_freq": [1, "step"],
        "straight_through": False,
        "policy_kwargs": "dict(a=1)",
    }
    with pytest.raises(ValueError, match="key=value"):
        parse_overrides(["gamma"])
    built = build_hyperparams({"learning_rate": "lin_1e-3", "train_freq": [2, "step"], "policy_kwargs": "dict(net_arch=[8])"})
    assert built["learning_rate"](0.5) == pytest.approx(5e-4) and built["train_freq"] == (2, "step")
    assert built["policy_kwargs"] == {"net_arch": [8]}
    with pytest.raises(ValueError, match="learning_rate"):
        build_hyperparams({"learning_rate": "cos_1e-3"})
    assert read_zoo_settings("demaddpg", tmp_path) is None
    (tmp_path / "demaddpg.yml").write_text(
        "UAVCluster-v0:\n  n_timesteps: 1000\n  policy: MlpPolicy\n  n_envs: 4\n  vec_env_class: sb3_demaddpg.ClusterVecEnv\n"
        "  env_kwargs:\n    n_uavs: 8\n  gamma: 0.9\n"
    )
    settings = read_zoo_settings("demaddpg", tmp_path)
    assert settings is not None and settings.hyperparams == {"gamma": 0.9} and settings.n_envs == 4
    assert settings.env_kwargs == {"n_uavs": 8} and "demaddpg.yml" in settings.source
    (tmp_path / "maddpg.yml").write_text("UAVCluster-v0:\n  noise_type: normal\n")
    with pytest.raises(ValueError, match="noise_type"):
        read_zoo_settings("maddpg", tmp_path)
    if (ROOT / "zoo_configs" / "demaddpg.yml").is_file():  # the repository's tuned entries build
        for algo in ("demaddpg", "maddpg"):
            zoo = read_zoo_settings(algo, ROOT / "zoo_configs")
            if zoo is not None:
                RunSpec(algo, 0, 160, 80, hyperparams=zoo.hyperparams, env_kwargs=zoo.env_kwargs, n_envs=zoo.n_envs)


def test_t_interval():
    assert t_quantile_975(1) == pytest.approx(12.7062, abs=1e-4) and t_quantile_975(4) == pytest.approx(2.7764, abs=1e-4)
    assert t_quantile_975(31) == pytest.approx(2.0395, abs=1e-4) and t_quantile_975(10_000) == pytest.approx(1.9602, abs=1e-4)
    interval = t_interval([0.9, 1.0, 0.95, 0.85, 0.8])
    half = 2.7764 * np.std([0.9, 1.0, 0.95, 0.85, 0.8], ddof=1) / np.sqrt(5)
    assert interval.mean == pytest.approx(0.9) and interval.high - interval.mean == pytest.approx(half, rel=1e-4)
    assert interval.n == 5 and t_interval([1.0, np.nan]).n == 1 and np.isnan(t_interval([1.0]).low)


def test_welch_interval():
    # By hand: a = 1..5 (variance 2.5), b = 0, 0, 3, 9 (variance 18); Welch-Satterthwaite df from the two spreads
    a, b = [1.0, 2.0, 3.0, 4.0, 5.0, np.nan], [0.0, 0.0, 3.0, 9.0]
    va, vb = 2.5 / 5, 18.0 / 4
    df = (va + vb) ** 2 / (va**2 / 4 + vb**2 / 3)
    interval = welch_interval(a, b)
    assert interval.mean == pytest.approx(0.0) and interval.n == 4
    assert interval.high == pytest.approx(-interval.low) == pytest.approx(stats.t.ppf(0.975, df) * np.sqrt(va + vb))
    assert welch_interval([1.0, 1.0], [0.5, 0.5]) == (0.5, 0.5, 0.5, 2)  # no spread on either side
    assert np.isnan(welch_interval([1.0], [0.0, 1.0]).low) and welch_interval([], [1.0]).n == 0


def test_learn_benchmark_prints_tables(tmp_path, capsys):
    from sb3_demaddpg.experiments.suites.learn import suite as learn

    argv = ["--algos", "maddpg", "--seeds", "0", "1", "--n", "3", "--budget", "64", "--eval-interval", "32"]
    argv += ["--eval-episodes", "5", "--workers", "1", "--out", str(tmp_path), "--label", "tiny", "--set", "n_envs=4"]
    text = learn.main([*argv, "--set", "learning_starts=16", "--set", "max_steps=10", "--plot", str(tmp_path / "c.png")])
    assert "| maddpg | tiny | 3 | 2 | 64 |" in text and "| 32 |" in text
    assert (tmp_path / "c.png").stat().st_size > 10_000
    assert (tmp_path / "maddpg" / "tiny" / "n3" / "seed1" / "evaluations.csv").is_file()

    # The optimality gaps of those runs: from their stored evaluations, and from their saved models evaluated again
    from sb3_demaddpg.experiments.reporting import optimality

    planned, _ = optimality.plan_test_episodes(3, "discrete", 5)
    assert list(planned.columns) == list(optimality.EPISODE_COLUMNS)
    assert (planned["planner_steps"] > 0).all() and (planned["lower_bound_steps"] <= planned["planner_steps"]).all()
    stored = optimality.stored_gaps(tmp_path, planned, [64])
    assert stored.count("| tiny | maddpg | 64 | 2 |") == 1
    gaps = optimality.model_gaps([tmp_path], planned)
    assert len(gaps) == 2 and set(gaps["algo"]) == {"maddpg"}
    connected = gaps[gaps["success_rate"] > 0]
    assert (connected["optimality_gap"] >= 1.0).all()  # never faster than the planner on the episodes both connect
    with pytest.raises(KeyError, match="10 needed"):
        optimality.planner_steps(planned, 3, "discrete", 10)


def test_paper_pipeline(tmp_path):
    out, md = tmp_path / "paper", tmp_path / "docs" / "RESULTS.md"
    argv = ["--seeds", "0", "1", "--n", "3", "4", "--budget", "192", "--eval-interval", "64", "--eval-episodes", "5"]
    argv += ["--variant-n", "3", "--env", "max_steps=10", "--out", str(out), "--workers", "1"]
    argv += ["--zoo-dir", str(tmp_path / "no_zoo"), "--results-md", str(md)]
    written = paper.main(argv)
    import pandas as pd

    expected = {
        "evaluations.csv": ["algo", "label", "n_uavs", "connectivity", "seed", "n_envs", "budget", *EVAL_COLUMNS],
        "curves.csv": list(CURVE_COLUMNS),
        "summary.csv": list(SUMMARY_COLUMNS),
        "fig06_rewards.csv": ["algo", "label", "n_uavs", "connectivity", "seed", "episode", "steps", "team_return",
                              "moving_average"],
        "fig07_tracks.csv": ["algo", "label", "n_uavs", "seed", "steps", "episodes", "test_seed", "success", "length"],
        "fig07_track_points.csv": ["steps", "t", "uav", "x", "y", "z"],
        "fig09_rewards.csv": ["algo", "label", "n_uavs", "connectivity", "steps", "n_seeds", "moving_average_mean",
                              "moving_average_std", "episodes_mean"],
        "grid_log.csv": list(paper_grid.GRID_LOG_COLUMNS),
    }  # fmt: skip
    for name, columns in expected.items():
        assert header(out / name) == columns, name
    pngs = [figure.png for figure in paper_report.FIGURES]
    for name in pngs:
        assert (out / name).stat().st_size > 10_000, name
    assert set(written) >= {*expected, *pngs, "RESULTS.md", "settings.json"} - {"grid_log.csv"}
    summary = pd.read_csv(out / "summary.csv")
    methods = set(zip(summary["algo"], summary["label"], summary["n_uavs"], summary["connectivity"]))
    for algo in ("demaddpg", "maddpg", "ppo", "fly_to_navigator", "random"):
        assert {(algo, "defaults", 3, "connected"), (algo, "defaults", 4, "connected")} <= methods
    for algo in ("demaddpg", "maddpg"):
        assert {(algo, "paper", 3, "connected"), (algo, "defaults-biconnected", 3, "biconnected")} <= methods
    assert (summary["n_seeds"] == 2).all()
    assert len(pd.read_csv(out / "fig07_tracks.csv")) == 3  # snapshots at 64, 128, 192 steps
    assert pd.read_csv(out / "fig06_rewards.csv")["seed"].eq(0).all()
    text = md.read_text()
    assert text.index(paper_results.BEGIN) < text.index(paper_results.END) < text.index(paper_results.NOTES_PLACEHOLDER)
    assert "python -m sb3_demaddpg.experiments.paper --seeds 0 1" in text
    assert "![Fig. 11" in text and "| DE-MADDPG (defaults) | 3 | 192 | 2 |" in text
    md.write_text(text.replace(paper_results.NOTES_PLACEHOLDER, "Our notes."))
    paper.main([*argv, "--report-only"])
    assert "Our notes." in md.read_text() and paper_results.NOTES_PLACEHOLDER not in md.read_text()
    assert md.read_text().split(paper_results.END)[1] == "\n\n## Notes\n\nOur notes.\n"  # the notes outside the markers
    earlier = tmp_path / "earlier.md"  # a page of the earlier layout: generated, with a notes block at its end
    earlier.write_text(f"# Old\n\nold tables\n\n## Notes\n\n{paper_results.NOTES_BEGIN}\nKept.\n{paper_results.NOTES_END}\n")
    paper_results.write_results_md(out, earlier)
    text = earlier.read_text()
    assert text.endswith(f"{paper_results.END}\n\n## Notes\n\nKept.\n") and "old tables" not in text
    assert paper_results.NOTES_BEGIN not in text and text.startswith(paper_results.TITLE)
    assert len(pd.read_csv(out / "grid_log.csv")) == 1  # --report-only runs nothing
    assert "optimality gap" not in md.read_text()  # no planner's episodes beside the results

    # With the planner's steps on the same test episodes the table gets an optimality-gap column
    from sb3_demaddpg.experiments.reporting import optimality

    planned = pd.concat([optimality.plan_test_episodes(n, "discrete", 5)[0] for n in (3, 4)])
    planned.to_csv(tmp_path / "planner.csv", index=False)
    paper_results.write_results_md(out, md, planner_episodes=tmp_path / "planner.csv")
    text = md.read_text()
    assert "| optimality gap |" in text and "Optimality gap: steps to connect divided by" in text
    fly_to = next(line for line in text.splitlines() if line.startswith("| FlyToNavigator | 3 |"))
    assert fly_to.split("|")[7].strip() == "n/a"  # 10 steps are too few for it to connect
    assert next(line for line in text.splitlines() if "(defaults-biconnected) | 3 |" in line).split("|")[7].strip() == "-"

    # A clone keeps the CSVs, not the models: Fig. 7 is drawn again from its tracks
    tracks, points = pd.read_csv(out / "fig07_tracks.csv"), pd.read_csv(out / "fig07_track_points.csv")
    assert len(points) == 3 * (tracks["length"].to_numpy() + 1).sum()  # n = 3 UAVs at every step of every panel
    for path in out.glob("runs/**/snapshots/*.zip"):
        path.unlink()
    paper.main([*argv, "--report-only"])
    pd.testing.assert_frame_equal(pd.read_csv(out / "fig07_tracks.csv"), tracks)
    pd.testing.assert_frame_equal(pd.read_csv(out / "fig07_track_points.csv"), points)
    assert (out / "fig07_tracks.png").stat().st_size > 10_000
    (out / "fig07_track_points.csv").unlink()
    paper.main([*argv, "--report-only"])  # nothing to draw from: a "no data" panel
    assert len(pd.read_csv(out / "fig07_tracks.csv")) == 0


def test_optimality_gaps_are_exact_only_where_every_episode_connected():
    import pandas as pd

    rows = [("demaddpg", "zoo", 8, "connected", seed, 100, 100, 1.0, 22.0 + seed) for seed in range(3)]
    rows += [("maddpg", "zoo", 8, "connected", seed, 100, 100, rate, 30.0) for seed, rate in enumerate((1.0, 0.9, 0.0))]
    rows += [("maddpg", "zoo-biconnected", 8, "biconnected", 0, 100, 100, 1.0, 30.0)]
    columns = ["algo", "label", "n_uavs", "connectivity", "seed", "budget", "steps", "success_rate", "mean_steps_to_connect"]
    evaluations = pd.DataFrame(rows, columns=columns)
    planner = pd.DataFrame({"n_uavs": 8, "action_mode": "discrete", "episode": range(4), "planner_steps": [10, 10, 12, 8]})
    cells = paper_results.optimality_gaps(evaluations, planner, 4)
    assert cells[("demaddpg", "zoo", 8, "connected")].startswith("2.30 [")  # (22, 23, 24) / 10, every seed at 1.0
    assert cells[("maddpg", "zoo", 8, "connected")] == "~3.00 [3.00, 3.00]"  # the seed at 0.0 has no steps; one at 0.9
    assert ("maddpg", "zoo-biconnected", 8, "biconnected") not in cells
    assert paper_results.optimality_gaps(evaluations, planner, 5) == {}  # the planner has too few episodes


def test_a_run_that_another_process_trains_is_refused(tmp_path):
    run(spec(budget=80), tmp_path)
    run_dir = spec().run_dir(tmp_path)
    with FileLock(run_dir / "lock", timeout=0), pytest.raises(RuntimeError, match="is being trained by another process"):
        run(spec(budget=160), tmp_path)
    assert run(spec(budget=160), tmp_path).status == "resumed"  # free again once the holder lets go

"""The learning grid of the new tasks: task fields as JSON, the runner's off-grid evaluation points and new columns, the
grid's runs, and the tuning stage's studies, on tiny budgets."""

import json
import shutil
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
import torch as th

from sb3_demaddpg import DEMADDPG, MADDPG, demo
from sb3_demaddpg.cluster.callbacks import score_of, success_score
from sb3_demaddpg.experiments import RunSpec, read_evaluations, run
from sb3_demaddpg.experiments.reporting.pages import write_page
from sb3_demaddpg.experiments.run.runner import EVAL_SEED
from sb3_demaddpg.experiments.suites.tasks import suite as grid
from uav_cluster import (
    TASKS,
    CentralPlanner,
    ClusterSim,
    FlyToNavigator,
    RandomController,
    evaluate_cluster,
    graph,
    task_config,
)
from uav_cluster.config import make_config
from uav_cluster.evaluation import rollout_scene, rollout_track
from uav_cluster.gym_env import action_space
from uav_cluster.radio import RadioModel
from uav_cluster.render import plot_tracks
from uav_cluster.tasks import task_fields

th.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[3]
FAST_JOINT = {"learning_starts": 40, "batch_size": 32}
FAST_PPO = {"n_steps": 16, "batch_size": 64}


@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_task_fields_are_json_and_give_the_task(env_id):
    fields = task_fields(env_id)
    assert json.loads(json.dumps(fields)) == fields
    assert make_config(**json.loads(json.dumps(fields))) == task_config(env_id)


def test_comm_range_mapping_builds_the_radio_and_refuses_unknown_fields():
    radio = RadioModel.with_range(25.0)
    config = make_config(comm_range={"noise_power_w": radio.noise_power_w})
    assert config.radio == radio
    with pytest.raises(ValueError, match=r"comm_range.*noise_power"):
        make_config(comm_range={"noise_power": 1e-9})
    with pytest.raises(ValueError, match="unknown task"):
        task_fields("unknown task")


def test_score_of_is_success_score():
    result = evaluate_cluster(FlyToNavigator(action_space(make_config(n_uavs=3))), 3, n_uavs=3)
    for rate, steps in ((0.5, 12.0), (1.0, float("nan")), (0.0, 300.0)):
        assert score_of(rate, steps, 3, 200) == success_score(
            result._replace(success_rate=rate, mean_steps_to_connect=steps), 200
        )
    assert score_of(1.0, 30.0, 100, 200) < score_of(1.0, 20.0, 100, 200) < score_of(0.99, 20.0, 100, 200) + 0.02
    assert score_of(0.99, 1.0, 100, 200) < score_of(1.0, 199.0, 100, 200)


def test_evaluation_points_off_the_vectorised_grid_and_task_metrics(tmp_path):
    # 90 is no multiple of 4 envs: the runner evaluates at the first vectorised step at or after each multiple of it
    env = {**task_fields("UAVClusterHold-v0"), "n_uavs": 4}
    spec = RunSpec(
        "demaddpg",
        seed=0,
        budget=240,
        eval_interval=90,
        hyperparams={"learning_starts": 40, "batch_size": 32},
        env_kwargs=env,
        n_envs=4,
        eval_episodes=4,
    )
    run(spec, tmp_path)
    evaluations = read_evaluations(tmp_path)
    assert evaluations["steps"].tolist() == [0, 92, 180, 240]
    for column in ("collision_rate", "mean_held_fraction", "mean_distance_flown"):
        assert evaluations[column].notna().all() and (evaluations[column] >= 0).all()
    assert (evaluations["mean_distance_flown"] > 0).all()  # every UAV flies with the navigator
    with pytest.raises(ValueError, match="budget must be a multiple of n_envs=4"):
        RunSpec("demaddpg", seed=0, budget=242, eval_interval=90, n_envs=4)


def test_grid_specs_use_fresh_seeds_the_best_candidates_and_the_run_cap(tmp_path):
    best = {"demaddpg": "sets", "maddpg": "defaults", "ppo": "g0.95"}
    specs = grid.grid_specs(best)
    assert len({s.run_dir("x") for s in specs}) == len(specs)
    assert {s.seed for s in specs} == set(grid.GRID_SEEDS) and grid.TUNING_SEED not in grid.GRID_SEEDS
    assert {len(c) for c in grid.CANDIDATES.values()} == {len(grid.CANDIDATES["demaddpg"])}
    trained = specs
    assert len(trained) == sum(len(grid.learners_of(t)) for t in grid.GRID_TASKS) * len(grid.GRID_SEEDS)
    assert {s.algo for s in specs if s.label == "v0n"} == {"demaddpg"}
    assert len(trained) + len(grid.tuning_specs()) <= grid.MAX_TRAINING_RUNS
    for s in trained:
        expected = grid.CANDIDATES[s.algo][best[s.algo] if s.label != "v0" else "defaults"]
        assert {k: s.hyperparams[k] for k in expected} == expected
        assert s.budget == grid.BUDGET and s.eval_interval == grid.EVAL_INTERVAL
        overrides = {"observation": "neighbours"} if s.label == "v0n" else {}
        assert make_config(**s.env_kwargs) == task_config(grid.GRID_TASKS[s.label], n_uavs=grid.N_UAVS, **overrides)
    hold = grid.grid_specs(best, budgets={"hold": 400_000})
    assert {s.budget for s in hold if s.label == "hold"} == {400_000}
    with pytest.raises(RuntimeError, match=r"tuning of demaddpg.*not finished"):
        grid.best_candidates(tmp_path)


def test_tuning_records_one_trial_per_candidate_and_resumes(tmp_path, monkeypatch):
    candidates = {
        "demaddpg": {
            "defaults": {"learning_starts": 40, "batch_size": 32},
            "lr": {"learning_starts": 40, "batch_size": 32, "learning_rate": 1e-3},
        },
        "ppo": {"defaults": {"n_steps": 16, "batch_size": 64}, "g0.9": {"n_steps": 16, "batch_size": 64, "gamma": 0.9}},
    }
    monkeypatch.setattr(grid, "CANDIDATES", candidates)
    monkeypatch.setattr(grid, "LEARNERS", ("demaddpg", "ppo"))
    monkeypatch.setattr(grid, "N_UAVS", 3)
    monkeypatch.setattr(grid, "EVAL_INTERVAL", 64)
    monkeypatch.setattr(grid, "EVAL_EPISODES", 3)
    monkeypatch.setattr(grid, "SUITE", grid.make_suite())  # the suite of the changed constants
    best = grid.tune(tmp_path, workers=1, budget=128, verbose=0)
    assert best == grid.best_candidates(tmp_path)
    for algo in ("demaddpg", "ppo"):
        study = optuna.load_study(study_name=f"{algo}-jam", storage=grid.storage_of(tmp_path, algo))
        trials = study.get_trials()
        assert sorted(t.user_attrs["candidate"] for t in trials) == sorted(candidates[algo])
        assert [t.params["candidate"] for t in trials] == list(range(len(candidates[algo])))
        for trial in trials:
            run_dir = tmp_path / "runs" / algo / grid.tuning_label(trial.user_attrs["candidate"]) / "n3" / "seed105"
            assert trial.value == grid.trial_score(run_dir)[0]
            assert not (run_dir / "replay_buffer.pkl").exists()
        assert best[algo] == max(trials, key=lambda t: t.value).user_attrs["candidate"]
    grid.tune(tmp_path, workers=1, budget=128, verbose=0)  # finished: nothing is run or recorded again
    assert len(optuna.load_study(study_name="ppo-jam", storage=grid.storage_of(tmp_path, "ppo")).get_trials()) == 2
    # a candidate added later is run and recorded in the same study
    monkeypatch.setitem(candidates, "ppo", {**candidates["ppo"], "g0.8": {**FAST_PPO, "gamma": 0.8}})
    grid.tune(tmp_path, workers=1, budget=128, verbose=0)
    trials = optuna.load_study(study_name="ppo-jam", storage=grid.storage_of(tmp_path, "ppo")).get_trials()
    assert [t.user_attrs["candidate"] for t in trials] == ["defaults", "g0.9", "g0.8"]


def test_report_tables_references_and_final_models(tmp_path, monkeypatch):
    from sb3_demaddpg.experiments import run_grid
    from sb3_demaddpg.experiments.suites.tasks import report as tasks_report

    monkeypatch.setattr(grid, "GRID_TASKS", {"hold": "UAVClusterHold-v0"})
    monkeypatch.setattr(grid, "TUNING_TASK", "hold")
    monkeypatch.setattr(grid, "LEARNERS", ("demaddpg", "ppo"))
    monkeypatch.setattr(grid, "CANDIDATES", {"demaddpg": {"defaults": FAST_JOINT}, "ppo": {"defaults": FAST_PPO}})
    monkeypatch.setattr(grid, "N_UAVS", 4)
    monkeypatch.setattr(grid, "EVAL_INTERVAL", 64)
    monkeypatch.setattr(grid, "EVAL_EPISODES", 3)
    monkeypatch.setattr(grid, "SUITE", grid.make_suite())  # the suite of the changed constants
    monkeypatch.setattr(tasks_report, "RANDOM_SEEDS", (0, 1))
    monkeypatch.setattr(tasks_report, "CRITIC_EPISODES", 2)
    specs = grid.grid_specs({"demaddpg": "defaults", "ppo": "defaults"}, seeds=(7, 8), budgets={"hold": 128})
    run_grid(specs, tmp_path / "runs", keep_buffer=False)
    generated = tasks_report.main(["--out", str(tmp_path), "--page", str(tmp_path / "page.md")])
    assert "## Targets" in generated and generated in (tmp_path / "page.md").read_text()
    assert "**Status.** The tuning is not finished." in generated  # this grid ran without its tuning stage
    text, rows = tasks_report.report(tmp_path, tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 0
    assert [r["method"] for r in rows["hold"]] == ["DE-MADDPG", "shared PPO", "planner", "FlyToNavigator", "random"]
    assert "### UAVClusterHold-v0" in text and "| DE-MADDPG | 2 seeds |" in text
    finals = pd.read_csv(tmp_path / "final_episodes.csv")
    evaluations = read_evaluations(tmp_path / "runs")
    for (algo, seed), episodes in finals.groupby(["method", "seed"]):
        last = evaluations[(evaluations["algo"] == algo) & (evaluations["seed"] == seed)].sort_values("steps").iloc[-1]
        assert episodes["success"].mean() == last["success_rate"] and len(episodes) == 3
    critics = pd.read_csv(tmp_path / "critics_view.csv")
    assert sorted(critics[["method", "seed"]].itertuples(index=False, name=None)) == [("demaddpg", 7), ("demaddpg", 8)]
    assert (critics["share"] == 1.0).all() and "### The critics' view (2 test episodes per model)" in text
    references = pd.read_csv(tmp_path / "reference_episodes.csv")
    assert sorted(references.groupby(["method", "seed"]).groups) == [
        ("fly_to_navigator", 0), ("planner", 0), ("random", 0), ("random", 1)
    ]  # fmt: skip
    planner = references[references["method"] == "planner"]
    direct = evaluate_cluster(CentralPlanner(), 3, seed=EVAL_SEED, **{**task_fields("UAVClusterHoldTest-v0"), "n_uavs": 4})
    assert planner["success"].tolist() == direct.success.astype(int).tolist()
    # cached: a second report evaluates nothing again
    cached = [tmp_path / f"{name}.csv" for name in ("final_episodes", "reference_episodes", "critics_view")]
    before = [path.stat().st_mtime_ns for path in cached]
    tasks_report.report(tmp_path, tmp_path / "curves.png")
    after = [path.stat().st_mtime_ns for path in cached]
    assert before == after
    # a finished run without its model (models are not committed) and not cached yet: a clear error
    (tmp_path / "final_episodes.csv").unlink()
    (tmp_path / "runs" / "ppo" / "hold" / "n4" / "seed8" / "model.zip").unlink()
    with pytest.raises(FileNotFoundError, match=r"seed8/model.zip is missing"):
        tasks_report.report(tmp_path, tmp_path / "curves.png")


def test_learner_rows_steps_to_target_and_gap():
    from sb3_demaddpg.experiments.suites.tasks import report as tasks_report

    curve = {"label": "jam", "algo": "demaddpg", "mean_held_fraction": 0.0, "mean_distance_flown": 1.0, "collision_rate": 0.0}
    rows = []
    for seed, rates in ((1, (0.2, 0.96, 0.9)), (2, (0.5, 0.7, 0.95)), (3, (0.1, 0.2, 0.3))):
        for k, rate in enumerate(rates):
            rows.append({**curve, "seed": seed, "steps": 5000 * k, "success_rate": rate, "mean_steps_to_connect": 40.0,
                         "wall_time_s": 10.0 * k})  # fmt: skip
    planner = pd.DataFrame({"episode": [0, 1, 2], "success": [1, 1, 0], "connect_steps": [10, 20, -1]})
    finals = pd.DataFrame(
        {
            "task": "jam",
            "method": "demaddpg",
            "seed": 1,
            "episode": [0, 1, 2],
            "success": [1, 0, 1],
            "connect_steps": [15, -1, 30],
        }
    )
    (row,) = tasks_report.learner_rows("jam", pd.DataFrame(rows), finals, planner)
    assert row["to_target"].startswith("2/3: 7,500 [")  # seeds 1 and 2 reach 0.95 at 5,000 and 10,000 env steps
    assert row["success"].startswith("0.717 [")  # final rates 0.9, 0.95, 0.3
    assert row["gap"] == "1.50"  # episode 0 only: 15 / 10, from the one seed with a final evaluation
    assert row["wall_to_target"].startswith("15 [")


def test_decomposition_table_gives_de_maddpg_minus_maddpg_with_welch_intervals():
    from sb3_demaddpg.experiments.reporting.stats import welch_interval
    from sb3_demaddpg.experiments.suites.tasks import report as tasks_report

    curve = {"label": "jam", "steps": 5000, "mean_held_fraction": 0.0, "collision_rate": 0.0, "wall_time_s": 1.0}
    finals = {"demaddpg": (0.9, 0.95, 1.0), "maddpg": (0.5, 0.7, 0.6)}
    rows = [
        {**curve, "algo": algo, "seed": seed, "success_rate": rate, "mean_steps_to_connect": 30.0 + 10 * (algo == "maddpg"),
         "mean_distance_flown": 100.0 + seed}
        for algo, rates in finals.items() for seed, rate in enumerate(rates)
    ]  # fmt: skip
    empty = pd.DataFrame(columns=["task", "method", "seed", "episode", "success", "connect_steps"])
    text = tasks_report.decomposition_table(
        ["jam", "hold"], pd.DataFrame(rows), empty, empty, {"demaddpg": "sets,tf1", "maddpg": "sets,tf1"}
    )
    header, _, line = text.splitlines()
    assert header.startswith("| task | settings | seeds | final success | steps to connect |")
    success = welch_interval(finals["demaddpg"], finals["maddpg"])
    assert line.startswith(f"| UAVClusterJam-v0 | sets,tf1 | 3 / 3 | 0.350 [{success.low:.3f}, {success.high:.3f}] | -10.0 ")
    energy = welch_interval([100.0, 101.0, 102.0], [100.0, 101.0, 102.0])
    assert f"| - | 0.0 [{energy.low:.1f}, {energy.high:.1f}] | 0.00 [0.00, 0.00] |" in line  # no planner: no gap
    only_de = pd.DataFrame([r for r in rows if r["algo"] == "demaddpg"])
    assert tasks_report.decomposition_table(["jam"], only_de, empty, empty, {}) == ""


def _collections_segments(figure) -> list[int]:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    figure.canvas.draw()  # a 3D collection projects its segments when drawn
    (ax,) = figure.axes
    return [len(c.get_segments()) for c in ax.collections if isinstance(c, Line3DCollection)]


def test_rollout_scene_records_losses_jammer_and_links(tmp_path):
    hold = {**task_fields("UAVClusterHold-v0"), "n_uavs": 6, "loss_window": [2, 4]}
    space = action_space(make_config(**hold))
    scene = rollout_scene(RandomController(space, seed=0), seed=EVAL_SEED, **hold)
    assert scene.alive.shape == scene.track.shape[:2] and scene.alive[0].all()
    assert (~scene.alive[-1]).sum() == 2 and scene.jammer is None
    assert not scene.links[~scene.alive[-1]].any()  # a lost UAV has no link
    track, _ = rollout_track(RandomController(space, seed=0), seed=EVAL_SEED, **hold)
    np.testing.assert_array_equal(track, scene.track)  # the same episode
    figure = plot_tracks(scene.track, make_config(**hold), alive=scene.alive, links=scene.links)
    _cube, _arrow, tracks, *links = _collections_segments(figure)
    steps = len(scene.track) - 1
    assert tracks == int((scene.alive[:-1] & scene.alive[1:]).sum()) < steps * 6  # lost UAVs' lines end
    assert links == ([int(np.triu(scene.links, 1).sum())] if scene.links.any() else [])

    jam = {**task_fields("UAVClusterJam-v0"), "n_uavs": 6}
    scene = rollout_scene(FlyToNavigator(action_space(make_config(**jam))), seed=EVAL_SEED, **jam)
    assert scene.jammer.shape == (len(scene.track), 3)
    speed = float(np.linalg.norm(make_config(**jam).navigator_velocity))
    np.testing.assert_allclose(np.diff(scene.jammer, axis=0), [[-speed, 0.0, 0.0]] * (len(scene.track) - 1))
    sim_links = make_config(**jam)  # the links under jamming are fewer than those in range at the end
    in_range = graph.adjacency(scene.track[-1], sim_links.link_range)
    assert (scene.links <= in_range).all()
    figure = plot_tracks(scene.track, make_config(**jam), path=tmp_path / "jam.png", jammer=scene.jammer, links=scene.links)
    assert (tmp_path / "jam.png").stat().st_size > 0
    with pytest.raises(ValueError, match="jammer must have shape"):
        plot_tracks(scene.track, make_config(**jam), jammer=scene.jammer[:-1])
    with pytest.raises(ValueError, match="alive must be a bool array"):
        plot_tracks(scene.track, make_config(**jam), alive=np.ones(scene.track.shape[:2]))
    with pytest.raises(ValueError, match="links must be a bool array"):
        plot_tracks(scene.track, make_config(**jam), links=np.ones((6, 5), dtype=bool))


def test_sim_links_are_the_observed_links_or_none():
    v0 = ClusterSim(make_config(n_uavs=5), 2)
    v0.reset(seed=0)
    assert v0.links is None
    sim = ClusterSim(make_config(**{**task_fields("UAVClusterJam-v0"), "n_uavs": 5}), 2)
    sim.reset(seed=0)
    for _ in range(20):
        sim.step(np.zeros(sim.action_shape, dtype=np.int64))
    links = sim.links
    assert links.shape == (2, 5, 5) and (links == links.transpose(0, 2, 1)).all()
    for b in range(2):
        assert (links[b] <= graph.adjacency(sim.positions[b], sim.config.link_range)).all()


def test_task_demo_trains_and_draws(tmp_path, capsys):
    demo.main(["--task", "hold", "--timesteps", "640", "--n-envs", "4", "--episodes", "2", "--out", str(tmp_path),
               "--no-progress-bar"])  # fmt: skip
    printed = capsys.readouterr().out
    assert "UAVClusterHold-v0" in printed and "| planner | 1.00" in printed and "DEMADDPG (640 steps" in printed
    assert DEMADDPG.load(tmp_path / "demaddpg_hold.zip").num_timesteps == 640
    for name in ("flytonavigator", "demaddpg"):
        assert (tmp_path / f"tracks_hold_{name}.png").stat().st_size > 0


def test_targets_and_page_markers(tmp_path):
    from sb3_demaddpg.experiments.suites.tasks import report as tasks_report

    def row(algo, success, first):
        return {"_algo": algo, "_success": success, "_first_connection": first}

    rows = {
        "jam": [row("demaddpg", 0.93, 40.0), row("ppo", 0.95, 41.0), row("fly_to_navigator", 0.005, 44.0)],
        "hold": [row("demaddpg", 0.97, 20.0), row("ppo", 0.90, 22.0), row("fly_to_navigator", 0.0, float("nan"))],
        "v0n": [row("demaddpg", 1.0, 20.0), row("fly_to_navigator", 1.0, 25.0), row("planner", 1.0, 12.0)],
    }
    any_n = {"jam": {"seeds": [1], "budget": 1000, "n": {"4": {"success": 0.99}, "64": {"success": 0.9}}}}
    text = tasks_report.targets(rows, any_n)
    lines = {line.split(" | ")[0]: line for line in text.splitlines()}
    assert lines["| jamming: DE-MADDPG >= 0.90 where FlyToNavigator <= 0.50"].endswith("**met** |")
    assert "lowest 0.900 (n = 64" in text and "any n (UAVClusterHold-v0)" in text
    assert "**not met**" in lines["| any n (UAVClusterJam-v0): one mixed-n model >= 0.95 at n = 4, 64"]
    assert lines["| against PPO (UAVClusterJam-v0): DE-MADDPG's final success >= shared PPO's"].endswith("**not met** |")
    assert lines["| against PPO (UAVClusterHold-v0): DE-MADDPG's final success >= shared PPO's"].endswith("**met** |")
    assert "20.0 against never connects | **met**" in text
    assert "20.0 against 18.5 (25.0 and 12.0) | **not met**" in text

    page = tmp_path / "page.md"
    page.write_text("# Title\n\nNotes before.\n")
    markers = (tasks_report.BEGIN, tasks_report.END, tasks_report.TITLE)
    write_page(page, "first", *markers)
    page.write_text(page.read_text() + "\nNotes after.\n")
    write_page(page, "second", *markers)
    assert (
        page.read_text() == f"# Title\n\nNotes before.\n\n{tasks_report.BEGIN}\nsecond\n{tasks_report.END}\n\nNotes after.\n"
    )


@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG])
def test_critics_view_values_against_a_loop(tmp_path, algo):
    from sb3_demaddpg import make_cluster_vec_env
    from sb3_demaddpg.experiments.diagnostics import critics_view

    fields = {**task_fields("UAVClusterHold-v0"), "n_uavs": 4, "loss_window": [1, 2]}
    model = algo("MlpPolicy", make_cluster_vec_env(2, seed=0, **fields), seed=0)
    data = critics_view.rollouts(model, fields, 2)
    assert (~data["alive"]).any()  # UAVs were lost in the recorded steps
    obs = th.as_tensor(data["obs"][:6], dtype=th.float32)
    moves = th.as_tensor(data["moves"][:6])
    alive = th.as_tensor(data["alive"][:6], dtype=th.float32)
    greedy = th.nn.functional.one_hot(moves, 6).float()
    others = th.as_tensor([[1, 2, 3, 0]] * len(obs))
    own = critics_view.own_values(model, obs, greedy, alive)
    swing = critics_view.others_values(model, obs, greedy, alive, others)

    def value(joint: th.Tensor, i: int) -> th.Tensor:  # UAV i's value of one joint move per state, directly
        view = model._critic_view(obs, joint, alive)
        with th.no_grad():
            if algo is DEMADDPG:
                return (
                    model.global_critic(view[0][None], view[1][None])[0]
                    + model.local_weight * model.local_critic(obs, joint)[0][:, i]
                )
            return model.critic(view[0][None].expand(4, -1, -1, -1), view[1][None].expand(4, -1, -1, -1))[i]

    for i in range(4):
        live = alive[:, i] > 0  # the figures count the UAVs in the cluster only
        for c in range(6):
            joint = greedy.clone()
            joint[:, i] = th.nn.functional.one_hot(th.tensor(c), 6).float()
            th.testing.assert_close(own[live, i, c], value(joint, i)[live], atol=1e-5, rtol=1e-5)
            joint = greedy.clone()
            joint[:, int(others[0, i])] = th.nn.functional.one_hot(th.tensor(c), 6).float()
            th.testing.assert_close(swing[live, i, c], value(joint, i)[live], atol=1e-5, rtol=1e-5)


def test_the_grid_trains_the_committed_studies_winners():
    out = ROOT / "results" / "tasks_learning"
    best = grid.best_candidates(out)
    for algo in grid.LEARNERS:
        assert grid.tuned_hyperparams(algo, "jam", out) == grid.CANDIDATES[algo][best[algo]]
        assert grid.tuned_hyperparams(algo, "v0", out) == {}
    with pytest.raises(ValueError, match="task must be one of"):
        grid.tuned_hyperparams("demaddpg", "jamming")


def test_critics_view_table_over_seeds(tmp_path):
    from sb3_demaddpg import make_cluster_vec_env
    from sb3_demaddpg.experiments.diagnostics import critics_view

    fields = {**task_fields("UAVClusterJam-v0"), "n_uavs": 4}
    paths = []
    for algo, seed in ((DEMADDPG, 0), (DEMADDPG, 1), (MADDPG, 0)):
        folder = tmp_path / algo.__name__ / f"seed{seed}"
        folder.mkdir(parents=True)
        algo("MlpPolicy", make_cluster_vec_env(2, seed=seed, **fields), seed=seed).save(folder / "model.zip")
        spec = {"algo": algo.__name__.lower(), "label": "jam", "seed": seed, "env_kwargs": fields}
        (folder / "spec.json").write_text(json.dumps(spec))
        paths.append(str(folder / "model.zip"))
    text = critics_view.main([*paths, "--episodes", "2"])
    rows = text.splitlines()[2:]
    assert [row.split(" | ")[:3] for row in rows] == [["| demaddpg", "jam", "2"], ["| maddpg", "jam", "1"]]
    single = critics_view.view(tmp_path / "MADDPG" / "seed0" / "model.zip", 2)
    assert f"| {single['snr']:.2f} |" in rows[1] and 0.0 < single["share"] < 1.0  # the team reward holds more than r_i
    assert rows[1].endswith("| - | - | - |")  # MADDPG has no decomposition to split
    # DE-MADDPG's split: with local_weight 0 the global critic alone ranks the moves
    folder = tmp_path / "DEMADDPG" / "seed0"
    split = critics_view.view(folder / "model.zip", 2)
    assert split["own_global"] > 0 and split["own_local"] > 0 and 0.0 <= split["global_best"] <= 1.0
    DEMADDPG("MlpPolicy", make_cluster_vec_env(2, seed=0, **fields), seed=0, local_weight=0.0).save(folder / "model.zip")
    alone = critics_view.view(folder / "model.zip", 2)
    assert alone["own_local"] == 0.0 and alone["global_best"] == 1.0 and alone["own"] == alone["own_global"]


def test_shared_ppo_runs_on_the_hold_task_and_counts_its_episodes(tmp_path):
    # Lost UAVs have empty infos under black_death_v3; the runner's episode records must go on
    env = {**task_fields("UAVClusterHold-v0"), "n_uavs": 4, "loss_window": [1, 2], "max_steps": 16}
    spec = RunSpec("ppo", seed=0, budget=96, eval_interval=48, hyperparams=FAST_PPO, env_kwargs=env, n_envs=2, eval_episodes=2)
    result = run(spec, tmp_path)
    assert result.status == "trained" and result.steps == 96
    episodes = pd.read_csv(result.run_dir / "episodes.csv")
    assert len(episodes) == 6 and (episodes["length"] == 16).all()  # 96 env steps: 48 per cluster, 16-step episodes
    assert np.isfinite(episodes["team_return"]).all()


def test_formation_reads_the_survivors_at_the_end():
    from sb3_demaddpg.experiments.diagnostics.formation_view import formation
    from uav_cluster.evaluation import EpisodeScene

    start = np.zeros((4, 3))
    end = np.array([[3.0, 0, 0], [0, 4.0, 0], [40.0, 0, 0], [1.0, 0, 0]])  # UAV 3 is lost: it counts for nothing
    links = np.zeros((4, 4), dtype=bool)
    links[0, 1] = links[1, 0] = True
    alive = np.array([[True] * 4, [True, True, True, False]])
    scene = EpisodeScene(np.stack([start, end]), alive, None, links, {})
    figures = formation(scene)
    assert figures == {
        "components": 2.0,
        "nearest": 5.0,
        "from_navigator": pytest.approx(47.0 / 3),
        "moved": pytest.approx(47.0 / 3),
        "steps": 1.0,
    }
    with pytest.raises(ValueError, match="observation='neighbours'"):
        formation(scene._replace(links=None))
    with pytest.raises(ValueError, match="at least 2 survivors"):
        formation(scene._replace(alive=np.array([[True] * 4, [True, False, False, False]])))


def test_formation_view_of_a_run_agrees_with_the_evaluation(tmp_path):
    from sb3_demaddpg.experiments.diagnostics import formation_view

    env = {**task_fields("UAVClusterHold-v0"), "n_uavs": 4, "loss_window": [1, 4], "max_steps": 12}
    spec = RunSpec("demaddpg", 0, 48, 48, hyperparams=FAST_JOINT, env_kwargs=env, n_envs=4, eval_episodes=3, label="hold")
    result = run(spec, tmp_path)
    model = DEMADDPG.load(result.run_dir / "model.zip")
    evaluation = evaluate_cluster(model, 3, seed=EVAL_SEED, deterministic=True, **spec.test_env_kwargs)
    scenes = [rollout_scene(model, EVAL_SEED + k, **spec.test_env_kwargs) for k in range(3)]
    for scene, success, steps in zip(scenes, evaluation.success, evaluation.steps):
        figures = formation_view.formation(scene)
        assert figures["steps"] == steps
        assert (figures["components"] == 1 and steps == 12) == success  # hold: connected at the horizon
    _, view = formation_view.run_view(result.run_dir, 3)
    assert view["steps"] == pytest.approx(evaluation.steps.mean())
    probe = tmp_path / "probe"  # the same task under another label: one FlyToNavigator row for both
    shutil.copytree(result.run_dir, probe)
    (probe / "spec.json").write_text(json.dumps({**spec.to_dict(), "label": "probe-hold-x"}))
    text = formation_view.main([str(result.run_dir), str(probe), "--episodes", "3"])
    assert [row.split(" | ")[:3] for row in text.splitlines()[2:]] == [
        ["| demaddpg", "hold", "1"],
        ["| demaddpg", "probe-hold-x", "1"],
        ["| fly_to_navigator", "hold", "1"],
    ]
    with pytest.raises(SystemExit):
        formation_view.main([str(result.run_dir), "--episodes", "0"])


def test_grid_dry_run_takes_the_tasks_in_the_order_given(capsys):
    grid.main(["grid", "--dry-run", "--tasks", "v0n", "hold", "--out", str(ROOT / "results" / "tasks_learning")])
    lines = capsys.readouterr().out.splitlines()
    labels = [Path(line.split()[0]).parts[-3] for line in lines[:-1]]
    assert labels == ["v0n"] * len(grid.GRID_SEEDS) + ["hold"] * len(grid.GRID_SEEDS) * len(grid.LEARNERS)
    assert lines[-1].startswith(f"{len(labels)} runs in this stage")
    with pytest.raises(SystemExit):
        grid.main(["grid", "--dry-run", "--tasks", "nope"])


def test_run_grid_keeps_the_buffers_a_function_of_the_spec_names(tmp_path):
    from sb3_demaddpg.experiments import run_grid

    env = {"n_uavs": 3, "max_steps": 10}
    specs = [
        RunSpec("demaddpg", 0, 40, 40, hyperparams=FAST_JOINT, env_kwargs=env, n_envs=2, eval_episodes=1, label=label)
        for label in ("hold", "jam")
    ]
    results = run_grid(specs, tmp_path, keep_buffer=lambda spec: spec.label == "hold")
    assert [(r.run_dir / "replay_buffer.pkl").is_file() for r in results] == [True, False]
    assert all((r.run_dir / "model.zip").is_file() for r in results)


def test_probe_changes_the_grid_settings_on_the_tuning_seed_and_counts_against_the_cap(tmp_path, capsys, monkeypatch):
    spec = grid.probe_spec("maddpg", "hold", "lr", {"learning_rate": 3e-4})
    assert spec.hyperparams == {**grid.tuned_hyperparams("maddpg", "hold"), "learning_rate": 3e-4}
    assert (spec.seed, spec.label, spec.budget) == (grid.TUNING_SEED, "probe-hold-lr", grid.BUDGET)
    assert spec.env_kwargs == grid.task_env_kwargs("hold")
    with pytest.raises(ValueError, match="at least one hyperparameter"):
        grid.probe_spec("maddpg", "hold", "same", {})
    with pytest.raises(ValueError, match="must not be one of the grid's seeds"):
        grid.probe_spec("maddpg", "hold", "lr", {"learning_rate": 3e-4}, seed=grid.GRID_SEEDS[0])
    assert grid.probe_spec("maddpg", "hold", "lr", {"learning_rate": 3e-4}, seed=7).seed == 7
    with pytest.raises(SystemExit):
        grid.main(["probe", "--algo", "maddpg", "--dry-run", "--out", str(tmp_path)])  # no --task, no --label
    assert "probe needs --task, --label" in capsys.readouterr().err
    argv = ["probe", "--algo", "maddpg", "--task", "hold", "--set", "tau=0.01", "--label", "tau", "--out", str(tmp_path)]
    with pytest.raises(RuntimeError, match="tuning of demaddpg on jam is not finished"):
        grid.main([*argv, "--dry-run"])  # a probe runs the grid's settings: the suite folder's studies name them
    shutil.copytree(ROOT / "results" / "tasks_learning" / "tune", tmp_path / "tune", dirs_exist_ok=True)
    grid.main([*argv, "--dry-run"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(str(tmp_path / "probes" / "maddpg" / "probe-hold-tau" / "n8" / "seed105"))
    planned = len(grid.tuning_specs()) + len(grid.grid_specs(dict.fromkeys(grid.LEARNERS, "defaults")))
    assert (
        lines[0].endswith(" new")
        and lines[1] == f"1 runs in this stage, 1 to make; {planned + 1} training runs in the experiment"
    )
    done = tmp_path / "probes" / "demaddpg" / "probe-hold-x" / "n8" / "seed105"
    done.mkdir(parents=True)
    (done / "spec.json").write_text("{}")
    assert grid.training_runs(tmp_path) == planned + 1
    monkeypatch.setattr(grid, "MAX_TRAINING_RUNS", planned + 1)
    monkeypatch.setattr(grid, "SUITE", grid.make_suite())  # the suite of the changed constants
    with pytest.raises(SystemExit, match=f"would make {planned + 2} training runs"):
        grid.main([*argv, "--dry-run"])

"""The main job, ``make demo``: train DE-MADDPG on the UAV cluster and compare it with the scripted controllers.

1. Evaluates ``FlyToNavigator`` (n = 8, 10, 12) and the random controller (n = 8) on the test env.
2. Trains DEMADDPG with the default hyperparameters on 16 clusters of 8 UAVs for 200,000 env steps (the README's
   first example), with a progress bar and TensorBoard logs.
3. Evaluates the trained policy on 100 test episodes, and prints its success rate and steps to connect
   beside the controllers'.
4. Saves the model, agent 0's exported actor (TorchScript) and track plots under the output folder.

``--task jam`` or ``--task hold`` (``make demo-task TASK=...``) does the same on ``UAVClusterJam-v0`` or
``UAVClusterHold-v0`` with n = 8 and the hyperparameters the tasks' learning grid chose, as
``zoo_configs/demaddpg.yml`` holds them for the task's id (read from there, the demo needs neither Optuna nor the
grid's other tools), compares it with the planner as well, and
draws the tracks with the jammer's path or the lost UAVs.

Training runs on one torch thread (the demo says so when it starts): the networks are small, and on a CPU shared
with other processes torch's default threads run them several times slower.

Usage: ``python -m sb3_demaddpg.demo [--task v0|jam|hold] [--timesteps 200000] [--seed 0] [--out runs/demo]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import torch as th

from sb3_demaddpg import DEMADDPG, make_cluster_vec_env
from sb3_demaddpg.cluster.callbacks import EVAL_SEED
from uav_cluster import ClusterEvaluation, FlyToNavigator, RandomController, UAVClusterEnv, evaluate_cluster
from uav_cluster.evaluation import rollout_track
from uav_cluster.render import plot_tracks

DEFAULT_TIMESTEPS = 200_000
"""The training env steps of both demos (``make demo STEPS=...`` changes them)."""
TASK_IDS: dict[str, str] = {"jam": "UAVClusterJam-v0", "hold": "UAVClusterHold-v0"}
"""The tasks of ``--task`` by their short name (as :data:`.suites.tasks.suite.GRID_TASKS` names them)."""
ZOO_DIR = Path(__file__).resolve().parent.parent / "zoo_configs"
"""The repository's rl-zoo3 files: ``demaddpg.yml`` has the grid's tuned settings under each task's id."""
THREADS_NOTE = (
    "torch runs on 1 thread here (torch.set_num_threads(1)): these networks are small, and on a CPU shared with other "
    "processes torch's default threads run them several times slower. Do the same in your own scripts."
)


def track_title(
    name: str, where: str, success: bool, steps: int, note: str = "", words: tuple[str, str] = ("connected", "not connected")
) -> str:
    """
    The title of a track plot, the same for every panel: the policy, the env, and the episode's outcome.

    :param name: the policy's name
    :param where: the env, in words (``"test env, n = 8"``, an id)
    :param success: the last step's ``is_success``
    :param steps: the episode's env steps
    :param note: what else the picture shows (``"jammer dashed"``)
    :param words: the outcome's words for a success and for a failure
    """
    tail = f", {note}" if note else ""
    return f"{name}, {where}\n{words[0] if success else words[1]}, {steps} steps{tail}"


def task_settings(task: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """
    The DEMADDPG hyperparameters of ``--task`` (JSON values, as the zoo file writes them) and the part of them that
    differs from UAVCluster-v0's, both read from ``zoo_configs/demaddpg.yml`` (no Optuna, no Ray).

    :param task: a key of :data:`TASK_IDS`
    """
    from sb3_demaddpg.experiments.run.configs import ZOO_ENV_ID, read_zoo_settings

    tuned = read_zoo_settings("demaddpg", ZOO_DIR, TASK_IDS[task])
    base = read_zoo_settings("demaddpg", ZOO_DIR, ZOO_ENV_ID)
    if tuned is None or base is None:
        raise FileNotFoundError(
            f"--task {task} reads its settings from {ZOO_DIR / 'demaddpg.yml'} [{TASK_IDS[task]}], which is not there: "
            "run the demo from a checkout of the repository (pip install -e .)"
        )
    changed = {key: value for key, value in tuned.hyperparams.items() if base.hyperparams.get(key) != value}
    return tuned.hyperparams, changed


def _row(name: str, n: int, result: ClusterEvaluation) -> str:
    return (
        f"| {name} | {n} | {result.success_rate:.2f} | {result.mean_steps_to_connect:.1f} | {result.exceed_rate:.2f} | "
        f"{result.mean_team_return:.1f} |"
    )


def task_demo(task: str, timesteps: int, n_envs: int, seed: int, episodes: int, out: Path, progress_bar: bool) -> None:
    """
    ``--task jam`` / ``--task hold``: the references, DEMADDPG trained with the grid's settings, and the tracks.

    :param task: a key of :data:`TASK_IDS`
    """
    from sb3_demaddpg.experiments.run.configs import build_hyperparams
    from uav_cluster import CentralPlanner
    from uav_cluster.evaluation import rollout_scene
    from uav_cluster.tasks import task_fields

    env_id = TASK_IDS[task]
    fields = {**task_fields(env_id), "n_uavs": 8}
    test = {**fields, "boundary": "fail"}
    config = UAVClusterEnv(**test).config
    space = UAVClusterEnv(**test).action_space
    header = (
        "| policy | success rate | steps to connect | fraction held | collision rate | energy (m per UAV) |\n"
        "|---|---|---|---|---|---|"
    )

    def row(name: str, result: ClusterEvaluation) -> str:
        return (
            f"| {name} | {result.success_rate:.2f} | {result.mean_steps_to_connect:.1f} | {result.mean_held_fraction:.2f} | "
            f"{result.collision_rate:.2f} | {result.mean_distance_flown:.1f} |"
        )

    rows = [
        row(name, evaluate_cluster(policy, episodes, seed=EVAL_SEED, **test))
        for name, policy in (
            ("planner", CentralPlanner()),
            ("FlyToNavigator", FlyToNavigator(space)),
            ("random", RandomController(space, seed=seed)),
        )
    ]
    print(f"{env_id}, n = 8, references on the test env ({episodes} episodes):\n{header}\n" + "\n".join(rows))
    scenes = {"FlyToNavigator": rollout_scene(FlyToNavigator(space), seed=EVAL_SEED, **test)}

    hyperparams, changed = task_settings(task)
    env = make_cluster_vec_env(n_envs, seed=seed, **fields)
    model = DEMADDPG("MlpPolicy", env, seed=seed, tensorboard_log=str(out / "tensorboard"), **build_hyperparams(hyperparams))
    start = time.time()
    model.learn(timesteps, progress_bar=progress_bar, tb_log_name=f"DEMADDPG_{task}")
    wall = time.time() - start
    trained = evaluate_cluster(model, episodes, seed=EVAL_SEED, **test)
    rows.insert(0, row(f"DEMADDPG ({timesteps:,} steps, {wall:.0f} s)", trained))
    settings = f"zoo_configs/demaddpg.yml [{env_id}]: UAVCluster-v0's with {changed}"
    print(f"\nAfter training ({settings}), on the test env:\n{header}\n" + "\n".join(rows))
    model_path = out / f"demaddpg_{task}.zip"
    model.save(model_path)
    scenes["DEMADDPG"] = rollout_scene(model, seed=EVAL_SEED, **test)
    pictures = []
    for name, scene in scenes.items():
        path = out / f"tracks_{task}_{name.lower()}.png"
        lost = int((~scene.alive[-1]).sum())
        what = f"{lost} lost" if scene.jammer is None else "jammer dashed"
        title = track_title(name, env_id, scene.info["is_success"], len(scene.track) - 1, what, ("success", "failure"))
        plot_tracks(scene.track, config, path=path, alive=scene.alive, jammer=scene.jammer, links=scene.links, title=title)
        pictures.append(str(path))
    print(
        f"\nSaved:\n  model        {model_path}   (DEMADDPG.load)\n  tracks       {', '.join(pictures)}\n"
        f"  TensorBoard  tensorboard --logdir {out / 'tensorboard'}"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--timesteps", type=int, default=DEFAULT_TIMESTEPS, help="training env steps (one step moves every UAV once)"
    )
    parser.add_argument("--n-envs", type=int, default=16, help="clusters trained in parallel")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=100, help="test episodes of each evaluation")
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))
    parser.add_argument("--no-progress-bar", action="store_true")
    parser.add_argument("--task", choices=("v0", "jam", "hold"), default="v0", help="UAVCluster-v0 or a new task")
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(1)
    print(THREADS_NOTE)
    if args.task != "v0":
        task_demo(args.task, args.timesteps, args.n_envs, args.seed, args.episodes, out, not args.no_progress_bar)
        return

    header = (
        "| policy | n | success rate | mean steps to connect | exceed rate | mean team return |\n|---|---|---|---|---|---|"
    )
    rows = []
    for n in (8, 10, 12):
        fly = FlyToNavigator(UAVClusterEnv(n_uavs=n).action_space)
        rows.append(_row("FlyToNavigator", n, evaluate_cluster(fly, args.episodes, seed=EVAL_SEED, n_uavs=n)))
    random_controller = RandomController(UAVClusterEnv().action_space, seed=args.seed)
    rows.append(_row("random", 8, evaluate_cluster(random_controller, args.episodes, seed=EVAL_SEED)))
    track, info = rollout_track(FlyToNavigator(UAVClusterEnv().action_space), seed=EVAL_SEED)
    fly_png = out / "tracks_fly_to_navigator.png"
    title = track_title("FlyToNavigator", "test env, n = 8", info["is_success"], len(track) - 1)
    plot_tracks(track, UAVClusterEnv().config, path=fly_png, title=title)
    print(f"Scripted controllers on the test env ({args.episodes} episodes):\n{header}\n" + "\n".join(rows))

    env = make_cluster_vec_env(args.n_envs, seed=args.seed, n_uavs=8)
    model = DEMADDPG("MlpPolicy", env, seed=args.seed, tensorboard_log=str(out / "tensorboard"))
    start = time.time()
    model.learn(args.timesteps, progress_bar=not args.no_progress_bar, tb_log_name="DEMADDPG")
    wall = time.time() - start
    result = evaluate_cluster(model, args.episodes, seed=EVAL_SEED)
    rows.insert(0, _row(f"DEMADDPG ({args.timesteps:,} steps, {wall:.0f} s)", 8, result))
    print(f"\nAfter training, on the test env ({args.episodes} episodes):\n{header}\n" + "\n".join(rows))

    model_path = out / "demaddpg_uav8.zip"
    model.save(model_path)
    actor_path = out / "actor_uav0.pt"
    model.policy.export_actor(0).save(str(actor_path))
    track, info = rollout_track(model, seed=EVAL_SEED)
    track_png = out / "tracks_demaddpg.png"
    title = track_title("DEMADDPG", "test env, n = 8", info["is_success"], len(track) - 1)
    plot_tracks(track, UAVClusterEnv().config, path=track_png, title=title)
    print(
        f"\nSaved:\n  model           {model_path}   (DEMADDPG.load)\n  actor of UAV 0  {actor_path}   (torch.jit.load)\n"
        f"  tracks          {track_png}, {fly_png}\n  TensorBoard     tensorboard --logdir {out / 'tensorboard'}"
    )


if __name__ == "__main__":
    main()

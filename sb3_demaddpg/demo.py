"""The main job, ``make demo``: train DE-MADDPG on the UAV cluster and compare it with the scripted controllers.

1. Evaluates ``FlyToNavigator`` (n = 8, 10, 12) and the random controller (n = 8) on the test env.
2. Trains DEMADDPG with the default hyperparameters on 16 clusters of 8 UAVs for 200,000 env steps (the README's
   first example), with a progress bar and TensorBoard logs.
3. Evaluates the trained policy on 100 test episodes, and prints its success rate and steps to connect
   beside the controllers'.
4. Saves the model, agent 0's exported actor (TorchScript) and track plots under the output folder.

Usage: ``python -m sb3_demaddpg.demo [--timesteps 200000] [--seed 0] [--out runs/demo]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch as th

from sb3_demaddpg import DEMADDPG, make_cluster_vec_env
from sb3_demaddpg.cluster.callbacks import EVAL_SEED
from uav_cluster import ClusterEvaluation, FlyToNavigator, RandomController, UAVClusterEnv, evaluate_cluster
from uav_cluster.evaluation import rollout_track
from uav_cluster.render import plot_tracks


def _row(name: str, n: int, result: ClusterEvaluation) -> str:
    return (
        f"| {name} | {n} | {result.success_rate:.2f} | {result.mean_steps_to_connect:.1f} | {result.exceed_rate:.2f} | "
        f"{result.mean_team_return:.1f} |"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=200_000, help="training env steps (one step moves every UAV once)")
    parser.add_argument("--n-envs", type=int, default=16, help="clusters trained in parallel")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=100, help="test episodes of each evaluation")
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))
    parser.add_argument("--no-progress-bar", action="store_true")
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    th.set_num_threads(1)

    header = (
        "| policy | n | success rate | mean steps to connect | exceed rate | mean team return |\n|---|---|---|---|---|---|"
    )
    rows = []
    for n in (8, 10, 12):
        fly = FlyToNavigator(UAVClusterEnv(n_uavs=n).action_space)
        rows.append(_row("FlyToNavigator", n, evaluate_cluster(fly, args.episodes, seed=EVAL_SEED, n_uavs=n)))
    random_controller = RandomController(UAVClusterEnv().action_space, seed=args.seed)
    rows.append(_row("random", 8, evaluate_cluster(random_controller, args.episodes, seed=EVAL_SEED)))
    track, _ = rollout_track(FlyToNavigator(UAVClusterEnv().action_space), seed=EVAL_SEED)
    fly_png = out / "tracks_fly_to_navigator.png"
    plot_tracks(track, UAVClusterEnv().config, path=fly_png, title="FlyToNavigator, test env, n = 8")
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
    outcome = "connected" if info["is_success"] else "not connected"
    plot_tracks(
        track, UAVClusterEnv().config, path=track_png, title=f"DEMADDPG, test env, n = 8 ({outcome}, {len(track) - 1} steps)"
    )
    print(
        f"\nSaved:\n  model           {model_path}   (DEMADDPG.load)\n  actor of UAV 0  {actor_path}   (torch.jit.load)\n"
        f"  tracks          {track_png}, {fly_png}\n  TensorBoard     tensorboard --logdir {out / 'tensorboard'}"
    )


if __name__ == "__main__":
    main()

"""One DE-MADDPG model for any number of UAVs: trained on 4 to 16 UAVs per episode, evaluated at n = 4 to 64.

The model shares its networks over the UAVs (``share_parameters=True``), encodes each UAV's neighbour slots with a
deep-sets encoder and values the team with an order-free critic (``policy_kwargs=dict(set_encoder="deepsets",
critic_encoder="set")``); the rest are the defaults. It trains on ``make_cluster_vec_env(16, n_uavs=(4, 16),
observation="neighbours")``, UAVCluster-v0's geometry with neighbour sensing, ``--budget`` env steps per seed. Each
model is then evaluated with ``uav_cluster.evaluate_cluster`` on the test env (``boundary="fail"``) at every n of
``--eval-n``, 100 episodes from seed 1,000,000, beside ``FlyToNavigator`` on the same episodes.

A seed's model is saved under ``<out>/seed<seed>/model.zip``; a rerun skips the seeds whose model exists and only
evaluates them again, so an interrupted run resumes. Seeds train ``--workers`` at a time, each process with one
torch thread.

Usage::

    python benchmarks/any_n.py --seeds 400 401 402 403 404 --budget 200000 --workers 2 --out results/sets/any_n

Prints one table: per n, the success rate (mean and 95% t interval over the seeds) and the mean steps to connect of
the model, and FlyToNavigator's.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

#: The training env's fields besides n_uavs=(4, 16)
FIELDS: dict[str, Any] = {"observation": "neighbours"}
POLICY_KWARGS = {"set_encoder": "deepsets", "critic_encoder": "set"}
EVAL_SEED = 1_000_000


def train(seed: int, budget: int, out: Path) -> float:
    """Train the seed's model unless it exists; the wall time of the training (0 where skipped)."""
    import torch as th

    from sb3_demaddpg import DEMADDPG, make_cluster_vec_env

    path = out / f"seed{seed}" / "model.zip"
    if path.exists():
        return 0.0
    th.set_num_threads(1)
    env = make_cluster_vec_env(16, seed=seed, n_uavs=(4, 16), **FIELDS)
    model = DEMADDPG("MlpPolicy", env, share_parameters=True, policy_kwargs=POLICY_KWARGS, seed=seed)
    start = time.perf_counter()
    model.learn(budget)
    wall = time.perf_counter() - start
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)
    (path.parent / "train.json").write_text(json.dumps({"seed": seed, "budget": budget, "wall_s": round(wall, 1)}))
    return wall


def evaluate(seed: int, n_values: list[int], episodes: int, out: Path) -> dict[int, tuple[float, float]]:
    """The seed's model at each n: (success rate, mean steps to connect over its successful episodes)."""
    import torch as th

    from sb3_demaddpg import DEMADDPG
    from uav_cluster import evaluate_cluster

    th.set_num_threads(1)
    model = DEMADDPG.load(out / f"seed{seed}" / "model.zip", device="cpu")
    results = {}
    for n in n_values:
        e = evaluate_cluster(model, n_episodes=episodes, seed=EVAL_SEED, n_uavs=n, **FIELDS)
        results[n] = (e.success_rate, e.mean_steps_to_connect)
    return results


def scripted(n_values: list[int], episodes: int) -> dict[int, tuple[float, float]]:
    """FlyToNavigator on the same test episodes."""
    from uav_cluster import FlyToNavigator, evaluate_cluster
    from uav_cluster.config import make_config
    from uav_cluster.gym_env import action_space

    results = {}
    for n in n_values:
        config = make_config(n_uavs=n, **FIELDS)
        e = evaluate_cluster(FlyToNavigator(action_space(config)), n_episodes=episodes, seed=EVAL_SEED, config=config)
        results[n] = (e.success_rate, e.mean_steps_to_connect)
    return results


def main() -> None:
    from sb3_demaddpg.experiments.stats import t_interval

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[400, 401, 402, 403, 404])
    parser.add_argument("--budget", type=int, default=200_000)
    parser.add_argument("--eval-n", type=int, nargs="+", default=[4, 8, 16, 32, 64])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/sets/any_n"))
    args = parser.parse_args()
    with ProcessPoolExecutor(args.workers) as pool:
        walls = list(pool.map(train, args.seeds, [args.budget] * len(args.seeds), [args.out] * len(args.seeds)))
        evaluations = list(
            pool.map(
                evaluate,
                args.seeds,
                [args.eval_n] * len(args.seeds),
                [args.episodes] * len(args.seeds),
                [args.out] * len(args.seeds),
            )
        )
    reference = scripted(args.eval_n, args.episodes)
    trained = [w for w in walls if w > 0]
    print(f"seeds {args.seeds}, {args.budget:,} env steps each, trained now: {len(trained)}", end="")
    print(f" (median wall {np.median(trained):.0f} s)" if trained else "")
    print(f"\n## Success on the test env, {args.episodes} episodes per n (DE-MADDPG: mean and 95% t interval over seeds)\n")
    print("| n | DE-MADDPG success | DE-MADDPG steps to connect | FlyToNavigator success | FlyToNavigator steps |")
    print("|---|---|---|---|---|")
    for n in args.eval_n:
        success = t_interval(e[n][0] for e in evaluations)
        steps = t_interval(e[n][1] for e in evaluations)
        fly_success, fly_steps = reference[n]
        print(
            f"| {n} | {success.mean:.3f} [{success.low:.3f}, {success.high:.3f}] | {steps.mean:.1f} | "
            f"{fly_success:.3f} | {fly_steps:.1f} |"
        )


if __name__ == "__main__":
    main()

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

``--task jam`` or ``--task hold`` trains on that task's fields (``UAVClusterJam-v0``, ``UAVClusterHold-v0``) with
n_uavs=(4, 16) instead; ``--hyperparams`` adds DEMADDPG keywords as JSON (e.g. ``'{"train_freq": 1}'``).

Prints one table: per n, the success rate (mean and 95% t interval over the seeds) and the mean steps to connect of
the model, and FlyToNavigator's; ``<out>/summary.json`` holds the model's figures.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

#: The training env's fields besides n_uavs=(4, 16), per --task
FIELDS: dict[str, Any] = {"observation": "neighbours"}
TASK_IDS = {"jam": "UAVClusterJam-v0", "hold": "UAVClusterHold-v0"}


def task_env_fields(task: str) -> dict[str, Any]:
    """The fields of ``--task``: UAVCluster-v0's geometry with neighbour sensing, or a registered task's."""
    if task == "v0":
        return dict(FIELDS)
    from uav_cluster.tasks import task_fields

    return task_fields(TASK_IDS[task])


POLICY_KWARGS = {"set_encoder": "deepsets", "critic_encoder": "set"}
EVAL_SEED = 1_000_000


def train(seed: int, budget: int, out: Path, fields: dict[str, Any], hyperparams: dict[str, Any]) -> float:
    """Train the seed's model unless it exists; the wall time of the training (0 where skipped)."""
    import torch as th

    from sb3_demaddpg import DEMADDPG, make_cluster_vec_env

    path = out / f"seed{seed}" / "model.zip"
    if path.exists():
        return 0.0
    th.set_num_threads(1)
    env = make_cluster_vec_env(16, seed=seed, n_uavs=(4, 16), **fields)
    model = DEMADDPG("MlpPolicy", env, share_parameters=True, policy_kwargs=POLICY_KWARGS, seed=seed, **hyperparams)
    start = time.perf_counter()
    model.learn(budget)
    wall = time.perf_counter() - start
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)
    record = {"seed": seed, "budget": budget, "wall_s": round(wall, 1), "fields": fields, "hyperparams": hyperparams}
    (path.parent / "train.json").write_text(json.dumps(record))
    return wall


def evaluate(
    seed: int, n_values: list[int], episodes: int, out: Path, fields: dict[str, Any]
) -> dict[int, tuple[float, float]]:
    """The seed's model at each n: (success rate, mean steps to connect over its successful episodes)."""
    import torch as th

    from sb3_demaddpg import DEMADDPG
    from uav_cluster import evaluate_cluster

    th.set_num_threads(1)
    model = DEMADDPG.load(out / f"seed{seed}" / "model.zip", device="cpu")
    results = {}
    for n in n_values:
        e = evaluate_cluster(model, n_episodes=episodes, seed=EVAL_SEED, n_uavs=n, **fields)
        results[n] = (e.success_rate, e.mean_steps_to_connect)
    return results


def scripted(n_values: list[int], episodes: int, fields: dict[str, Any]) -> dict[int, tuple[float, float]]:
    """FlyToNavigator on the same test episodes."""
    from uav_cluster import FlyToNavigator, evaluate_cluster
    from uav_cluster.config import make_config
    from uav_cluster.gym_env import action_space

    results = {}
    for n in n_values:
        config = make_config(n_uavs=n, **{**fields, "boundary": "fail"})
        e = evaluate_cluster(FlyToNavigator(action_space(config)), n_episodes=episodes, seed=EVAL_SEED, config=config)
        results[n] = (e.success_rate, e.mean_steps_to_connect)
    return results


def main() -> None:
    from sb3_demaddpg.experiments.reporting.stats import t_interval

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[400, 401, 402, 403, 404])
    parser.add_argument("--budget", type=int, default=200_000)
    parser.add_argument("--eval-n", type=int, nargs="+", default=[4, 8, 16, 32, 64])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("results/sets/any_n"))
    parser.add_argument("--task", choices=("v0", *TASK_IDS), default="v0")
    parser.add_argument("--hyperparams", type=json.loads, default={}, help="more DEMADDPG keywords, JSON")
    args = parser.parse_args()
    fields = task_env_fields(args.task)
    k = len(args.seeds)
    with ProcessPoolExecutor(args.workers) as pool:
        walls = list(pool.map(train, args.seeds, [args.budget] * k, [args.out] * k, [fields] * k, [args.hyperparams] * k))
        evaluations = list(
            pool.map(evaluate, args.seeds, [args.eval_n] * k, [args.episodes] * k, [args.out] * k, [fields] * k)
        )
    reference = scripted(args.eval_n, args.episodes, fields)
    trained = [w for w in walls if w > 0]
    task = "UAVCluster-v0's geometry with neighbour sensing" if args.task == "v0" else TASK_IDS[args.task]
    print(f"{task}; seeds {args.seeds}, {args.budget:,} env steps each, trained now: {len(trained)}", end="")
    print(f" (median wall {np.median(trained):.0f} s)" if trained else "")
    print(f"\n## Success on the test env, {args.episodes} episodes per n (DE-MADDPG: mean and 95% t interval over seeds)\n")
    print("| n | DE-MADDPG success | DE-MADDPG steps to connect | FlyToNavigator success | FlyToNavigator steps |")
    print("|---|---|---|---|---|")
    summary = {}
    for n in args.eval_n:
        success = t_interval(e[n][0] for e in evaluations)
        steps = t_interval(e[n][1] for e in evaluations)
        fly_success, fly_steps = reference[n]
        summary[n] = {  # null where undefined (one seed's interval, a mean over no successful episode)
            key: (None if np.isnan(value) else value)
            for key, value in (("success", success.mean), ("success_low", success.low), ("steps", steps.mean))
        } | {"seeds": success.n}
        print(
            f"| {n} | {success.mean:.3f} [{success.low:.3f}, {success.high:.3f}] | {steps.mean:.1f} | "
            f"{fly_success:.3f} | {fly_steps:.1f} |"
        )
    (args.out / "summary.json").write_text(
        json.dumps({"task": args.task, "seeds": args.seeds, "budget": args.budget, "n": summary})
    )


if __name__ == "__main__":
    main()

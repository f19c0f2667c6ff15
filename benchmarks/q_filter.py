"""The Q-filter of learning from the planner, read on trained models: how many of the planner's moves it clones.

For each tuning run of the coordination suite's candidate with demonstrations (``tune-<task>-scaled+lw3+demo``), the
planner flies fresh demonstrations in the task (16 clusters, ``--steps`` vectorised steps, seed ``--seed``), and on
``--batch`` sampled transitions the script reads, per live UAV, whether the Q-filter keeps the planner's move (the
critics' value of it above the policy's expected value, as the cloning term compares them,
``sb3_demaddpg.common.losses.q_filtered_cloning``), and whether the greedy policy makes the planner's move.

Usage::

    python benchmarks/q_filter.py --out results/coordination
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch as th

from sb3_demaddpg import DEMADDPG, make_cluster_vec_env
from sb3_demaddpg.cluster import record_demonstrations
from uav_cluster.tasks import task_fields

TASKS = {"hold": "UAVClusterHold-v0", "jam": "UAVClusterJam-v0", "v0": "UAVCluster-v0", "all": "UAVClusterAll-v0"}


def pass_rates(model: DEMADDPG, env_id: str, steps: int, batch: int, seed: int) -> tuple[float, float]:
    """The Q-filter's pass rate of the planner's moves and the greedy policy's agreement with them, over live UAVs."""
    demos = record_demonstrations(make_cluster_vec_env(16, **task_fields(env_id), n_uavs=8), steps, seed=seed)
    th.manual_seed(seed)
    data = demos.sample(batch)
    with th.no_grad():
        logits = model.actor.raw(data.observations) / model.gumbel_temperature
        values = model._category_values(data.observations, data.actions, data.alive, update_spreads=False)
        expected = (th.softmax(logits, dim=-1) * values).sum(-1)
        kept = ((data.actions * values).sum(-1) > expected).float()
        same = (logits.argmax(-1) == data.actions.argmax(-1)).float()
    live = th.ones_like(kept) if data.alive is None else data.alive
    return float((kept * live).sum() / live.sum()), float((same * live).sum() / live.sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/coordination"), help="the coordination suite's folder")
    parser.add_argument("--steps", type=int, default=50, help="vectorised steps of the planner's fresh demonstrations")
    parser.add_argument("--batch", type=int, default=800, help="sampled transitions")
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args()
    th.set_num_threads(1)
    print("| task | the Q-filter keeps of the planner's moves | the greedy policy makes the planner's move |")
    print("|---|---|---|")
    for task, env_id in TASKS.items():
        path = args.out / "runs" / "demaddpg" / f"tune-{task}-scaled+lw3+demo" / "n8" / "seed105" / "model.zip"
        if not path.is_file():
            continue
        kept, same = pass_rates(DEMADDPG.load(path, device="cpu"), env_id, args.steps, args.batch, args.seed)
        print(f"| {env_id} | {kept:.3f} | {same:.3f} |")


if __name__ == "__main__":
    main()

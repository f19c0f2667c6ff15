"""
Where a policy leaves the cluster: the survivors' formation at the end of each test episode.

For each saved run (``model.zip`` beside its ``spec.json``) and for ``FlyToNavigator`` on the same task, it plays the
run's test episodes (test env, seeds from ``EVAL_SEED``) and measures, over the UAVs still in the cluster at the last
step:

- **components**: connected components of the links up at the end (1: the network is connected);
- **nearest**: the median distance from a survivor to its nearest fellow survivor, metres;
- **from navigator**: the survivors' mean distance to the virtual navigator, metres (the shaping reward is zero
  within ``l_max``);
- **moved**: the survivors' mean distance from their start to their end in the cluster frame, metres (what a
  policy flew on top of the navigator's cruise, net);
- **steps**: the episode's length (shorter than the horizon where a collision or a wall ended it).

Usage::

    python -m sb3_demaddpg.experiments.diagnostics.formation_view results/tasks_learning/runs/*/hold/n8/seed50[234] \
        --episodes 100
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from scipy.sparse.csgraph import connected_components

from sb3_demaddpg.experiments.reporting.stats import t_interval
from sb3_demaddpg.experiments.run.algorithms import get_algorithm
from sb3_demaddpg.experiments.run.runner import EVAL_SEED
from sb3_demaddpg.experiments.run.spec import RunSpec
from uav_cluster import FlyToNavigator
from uav_cluster.config import make_config
from uav_cluster.evaluation import EpisodeScene, Predictor, rollout_scene
from uav_cluster.gym_env import action_space

FIGURES = ("components", "nearest", "from_navigator", "moved", "steps")
"""The figures of one episode, in the table's order."""


def formation(scene: EpisodeScene) -> dict[str, float]:
    """
    The survivors' formation at the end of one episode (the module docstring's figures).

    :param scene: the episode, from :func:`uav_cluster.evaluation.rollout_scene` on a task with neighbour sensing
    """
    if scene.links is None:
        raise ValueError("formation needs the links at the end: a task with observation='neighbours'")
    alive = scene.alive[-1]
    if alive.sum() < 2:
        raise ValueError(f"formation needs at least 2 survivors at the end, got {int(alive.sum())}")
    end, start = scene.track[-1][alive], scene.track[0][alive]
    links = scene.links[np.ix_(alive, alive)]
    components, _ = connected_components(links, directed=False)
    distances = np.linalg.norm(end[:, None] - end[None], axis=-1)
    np.fill_diagonal(distances, np.inf)
    return {
        "components": float(components),
        "nearest": float(np.median(distances.min(axis=1))),
        "from_navigator": float(np.linalg.norm(end, axis=-1).mean()),
        "moved": float(np.linalg.norm(end - start, axis=-1).mean()),
        "steps": float(len(scene.track) - 1),
    }


def episodes_view(policy: Predictor, env_kwargs: dict[str, Any], episodes: int) -> dict[str, float]:
    """
    The mean of each figure over ``episodes`` test episodes from ``EVAL_SEED``.

    :param policy: a joint-view policy
    :param env_kwargs: the task's ClusterConfig fields
    :param episodes: test episodes
    """
    rows = [formation(rollout_scene(policy, EVAL_SEED + k, **env_kwargs)) for k in range(episodes)]
    return {key: float(np.mean([row[key] for row in rows])) for key in FIGURES}


def run_view(run_dir: Path, episodes: int) -> tuple[RunSpec, dict[str, float]]:
    """
    One run's final model on its test episodes.

    :param run_dir: a run folder with ``spec.json`` and ``model.zip``
    :param episodes: test episodes
    """
    spec = RunSpec.from_dict(json.loads((run_dir / "spec.json").read_text()))
    adapter = get_algorithm(spec.algo)
    model = adapter.load_model(run_dir / "model.zip", None, spec.hyperparams)
    return spec, episodes_view(spec.policy(model), spec.test_env_kwargs, episodes)


def table(groups: dict[tuple[str, str], list[dict[str, float]]]) -> str:
    """
    One row per (method, task): the mean over its models with a 95% t-interval over them.

    :param groups: each (method, task)'s per-model figures
    """
    lines = [
        "| method | task | models | components | nearest (m) | from navigator (m) | moved (m) | steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (method, task), rows in groups.items():
        cells = []
        for key in FIGURES:
            interval = t_interval(row[key] for row in rows)
            bounds = "" if np.isnan(interval.low) else f" [{interval.low:.1f}, {interval.high:.1f}]"
            cells.append(f"{interval.mean:.1f}{bounds}")
        lines.append(f"| {method} | {task} | {len(rows)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders, each with spec.json and model.zip")
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    th.set_num_threads(1)
    groups: dict[tuple[str, str], list[dict[str, float]]] = {}
    tasks: dict[str, tuple[str, dict[str, Any]]] = {}  # one FlyToNavigator row per task, under its first run's label
    for run_dir in args.runs:
        spec, figures = run_view(run_dir, args.episodes)
        groups.setdefault((spec.algo, spec.label), []).append(figures)
        tasks.setdefault(json.dumps(spec.test_env_kwargs, sort_keys=True), (spec.label, spec.test_env_kwargs))
    for label, env_kwargs in tasks.values():
        scripted = FlyToNavigator(action_space(make_config(**env_kwargs)))
        groups[("fly_to_navigator", label)] = [episodes_view(scripted, env_kwargs, args.episodes)]
    text = table(groups)
    print(text)
    return text


if __name__ == "__main__":
    main()

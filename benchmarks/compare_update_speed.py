"""Milliseconds per update of two revisions, side by side: each revision's own ``bench_update.py --defaults``.

The two trees run in turn (old, new, old, new, ...), each in its own process with its own ``sb3_demaddpg`` and
``uav_cluster`` (``<tree>`` and ``<tree>/envs`` first on ``PYTHONPATH``), on the same machine, in one job. The table
gives each cell's median over the rounds and the ratio new / old.

``--grid`` times the learning grids' settings instead: DE-MADDPG and MADDPG built by the runner (its adapters, env
targets and defaults) at the tasks grid's ``sets,tf1`` on ``UAVClusterJam-v0`` at n = 8, 16 clusters. Per round and
tree, one process warms a model up past ``learning_starts``, times ``--updates`` calls of ``train(1, batch_size)``
(ms per update) and then ``learn`` of ``--steps`` env steps (wall time per 100,000 env steps: the env, action
selection, the buffer and the updates together, as a training run spends it). A tree whose runner keeps freed memory
(:func:`sb3_demaddpg.common.memory.retain_freed_memory`) is timed with it, as its runs train.

Usage, with the revision before a change checked out beside the working tree::

    git worktree add /tmp/old_rev <commit>
    python benchmarks/compare_update_speed.py --old /tmp/old_rev [--new .] [--rounds 3]
    python benchmarks/compare_update_speed.py --old /tmp/old_rev --grid [--rounds 3] [--steps 20000]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

ROW = re.compile(r"^\| (\w+) \| (\d+) \| (\d+) \| ([\d.]+) \|")
#: The grids' DE-MADDPG and MADDPG settings on the tasks with neighbour slots (the tasks suite's ``sets,tf1``)
GRID_HYPERPARAMS = {
    "share_parameters": True,
    "policy_kwargs": {"set_encoder": "deepsets", "critic_encoder": "set"},
    "train_freq": 1,
}
GRID_TASK = "UAVClusterJam-v0"

_GRID_WORKER = r"""
import json, sys, time
import numpy as np, torch as th
import sb3_demaddpg
from stable_baselines3.common.logger import configure
from sb3_demaddpg.experiments.run.spec import RunSpec
from uav_cluster.tasks import task_fields
th.set_num_threads(1)
try:  # as the runner trains (a revision before the allocator's settings has none)
    from sb3_demaddpg.common.memory import retain_freed_memory
    retain_freed_memory()
except ImportError:
    pass
algo, task, hyperparams, updates, steps = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
spec = RunSpec(algo, seed=0, budget=steps, eval_interval=steps, label="speed", hyperparams=hyperparams,
               env_kwargs={**task_fields(task), "n_uavs": 8}, eval_episodes=1)
env = spec.target.make_env(spec.adapter.view, int(spec.n_envs or 1), 0)
model = spec.adapter.make_model(env, spec.hyperparams, 0)
model.learn(model.learning_starts + 2_000)
model.set_logger(configure(None, []))
start = time.perf_counter()
model.train(gradient_steps=updates, batch_size=model.batch_size)
ms = 1000 * (time.perf_counter() - start) / updates
start = time.perf_counter()
model.learn(steps, reset_num_timesteps=False)
wall = (time.perf_counter() - start) * 100_000 / steps
print(json.dumps({"file": sb3_demaddpg.__file__, "ms": ms, "wall": wall, "n_envs": model.n_envs}))
"""


def _tree_env(tree: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), str(tree / "envs")])}


def grid_bench(tree: Path, algo: str, updates: int, steps: int) -> dict[str, float]:
    """One process of ``tree`` at the grids' settings: ms per update and wall seconds per 100,000 env steps."""
    command = [sys.executable, "-c", _GRID_WORKER, algo, GRID_TASK, json.dumps(GRID_HYPERPARAMS), str(updates), str(steps)]
    # run from a temporary folder: ``-c`` puts the working directory first on sys.path, before either tree
    run = subprocess.run(command, capture_output=True, text=True, check=True, env=_tree_env(tree), cwd=tempfile.gettempdir())
    result = json.loads(run.stdout.strip().splitlines()[-1])
    if not result["file"].startswith(str(tree)):
        raise RuntimeError(f"{tree} imported sb3_demaddpg from {result['file']}")
    return result


def grid_main(args: argparse.Namespace) -> None:
    """The ``--grid`` table (module docstring)."""
    times: dict[str, dict[tuple[str, str], list[float]]] = {"old": defaultdict(list), "new": defaultdict(list)}
    for _ in range(args.rounds):
        for algo in ("demaddpg", "maddpg"):
            for name, tree in (("old", args.old), ("new", args.new)):
                result = grid_bench(tree.resolve(), algo, args.updates, args.steps)
                times[name][(algo, "ms")].append(result["ms"])
                times[name][(algo, "wall")].append(result["wall"])
    print(f"old: {args.old.resolve()}\nnew: {args.new.resolve()}\n")
    print(f"## {GRID_TASK}, n = 8, 16 clusters, {GRID_HYPERPARAMS}, 1 torch thread; median over {args.rounds} rounds\n")
    print("| algorithm | ms / update, old | new | new / old | s / 100k env steps, old | new | new / old |")
    print("|---|---|---|---|---|---|---|")
    for algo in ("demaddpg", "maddpg"):
        cells = []
        for what in ("ms", "wall"):
            old, new = (float(np.median(times[name][(algo, what)])) for name in ("old", "new"))
            cells.append(f"{old:.1f} | {new:.1f} | {new / old:.2f}x")
        print(f"| {algo} | " + " | ".join(cells) + " |")


def bench(tree: Path, n_agents: list[int], batch_sizes: list[int]) -> dict[tuple[str, int, int], float]:
    """One run of ``tree``'s own ``bench_update.py --defaults``: ms per update by (algorithm, n, batch)."""
    command = [sys.executable, str(tree / "benchmarks" / "bench_update.py"), "--defaults", "--repeats", "5"]
    command += ["--n-agents", *map(str, n_agents), "--batch-sizes", *map(str, batch_sizes)]
    out = subprocess.run(command, capture_output=True, text=True, check=True, env=_tree_env(tree)).stdout
    return {(m[1], int(m[2]), int(m[3])): float(m[4]) for line in out.splitlines() if (m := ROW.match(line))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--old", type=Path, required=True, help="the old revision's tree")
    parser.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1], help="the new tree")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--n-agents", type=int, nargs="+", default=[4, 8, 16])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[256])
    parser.add_argument("--grid", action="store_true", help="the grids' settings by the runner (module docstring)")
    parser.add_argument("--updates", type=int, default=200, help="--grid: timed updates per process")
    parser.add_argument("--steps", type=int, default=20_000, help="--grid: timed env steps of learn per process")
    args = parser.parse_args()
    if args.grid:
        grid_main(args)
        return
    times: dict[str, dict[tuple[str, int, int], list[float]]] = {"old": defaultdict(list), "new": defaultdict(list)}
    for _ in range(args.rounds):
        for name, tree in (("old", args.old), ("new", args.new)):
            for cell, ms in bench(tree.resolve(), args.n_agents, args.batch_sizes).items():
                times[name][cell].append(ms)
    print(f"old: {args.old.resolve()}\nnew: {args.new.resolve()}\n")
    print(f"## ms per update at the defaults (train(1, B)), median over {args.rounds} alternating rounds\n")
    print("| algorithm | n | batch | old (ms) | new (ms) | new / old |")
    print("|---|---|---|---|---|---|")
    for cell in times["old"]:
        old, new = (float(np.median(times[name][cell])) for name in ("old", "new"))
        print(f"| {cell[0]} | {cell[1]} | {cell[2]} | {old:.2f} | {new:.2f} | {new / old:.2f}x |")


if __name__ == "__main__":
    main()

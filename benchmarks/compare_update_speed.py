"""Milliseconds per update of two revisions, side by side: each revision's own ``bench_update.py --defaults``.

The two trees run in turn (old, new, old, new, ...), each in its own process with its own ``sb3_demaddpg`` and
``uav_cluster`` (``<tree>`` and ``<tree>/envs`` first on ``PYTHONPATH``), on the same machine, in one job. The table
gives each cell's median over the rounds and the ratio new / old.

Usage, with the revision before a change checked out beside the working tree::

    git worktree add /tmp/old_rev <commit>
    python benchmarks/compare_update_speed.py --old /tmp/old_rev [--new .] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROW = re.compile(r"^\| (\w+) \| (\d+) \| (\d+) \| ([\d.]+) \|")


def bench(tree: Path, n_agents: list[int], batch_sizes: list[int]) -> dict[tuple[str, int, int], float]:
    """One run of ``tree``'s own ``bench_update.py --defaults``: ms per update by (algorithm, n, batch)."""
    command = [sys.executable, str(tree / "benchmarks" / "bench_update.py"), "--defaults", "--repeats", "5"]
    command += ["--n-agents", *map(str, n_agents), "--batch-sizes", *map(str, batch_sizes)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), str(tree / "envs")])}
    out = subprocess.run(command, capture_output=True, text=True, check=True, env=env).stdout
    return {(m[1], int(m[2]), int(m[3])): float(m[4]) for line in out.splitlines() if (m := ROW.match(line))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--old", type=Path, required=True, help="the old revision's tree")
    parser.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1], help="the new tree")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--n-agents", type=int, nargs="+", default=[4, 8, 16])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[256])
    args = parser.parse_args()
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

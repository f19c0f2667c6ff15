"""Whether runs trained again reproduce stored ones: every evaluation's metrics, row by row, apart from wall times.

Both folders are the experiment runner's (``<out>/<algo>/<label>/n<n>/seed<seed>/evaluations.csv``). The new runs may
stop earlier (a smaller budget): rows are compared up to the new runs' last evaluation.

Usage, after training the same specs again into another folder::

    python -m sb3_demaddpg.experiments.suites.learn.suite --algos demaddpg --seeds 200 201 202 203 204 --n 8 --budget 200000 \\
        --eval-interval 20000 --workers 2 --label defaults --out /tmp/recheck
    python benchmarks/compare_runs.py --stored results/defaults --new /tmp/recheck --algo demaddpg --label defaults

It prints a row per seed and exits non-zero if any metric differs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

#: Columns that depend on the machine's speed, not on the run's numbers
TIMES = ("wall_time_s", "train_time_s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--stored", type=Path, required=True)
    parser.add_argument("--new", type=Path, required=True)
    parser.add_argument("--algo", required=True)
    parser.add_argument("--label", default="defaults")
    parser.add_argument("--n", type=int, default=8)
    args = parser.parse_args()
    stored_root = args.stored / args.algo / args.label / f"n{args.n}"
    new_root = args.new / args.algo / args.label / f"n{args.n}"
    print(f"stored: {stored_root}\nnew: {new_root}\n")
    print("| seed | evaluations compared | metrics | equal |")
    print("|---|---|---|---|")
    differs = False
    for new_dir in sorted(new_root.glob("seed*")):
        new = pd.read_csv(new_dir / "evaluations.csv")
        stored = pd.read_csv(stored_root / new_dir.name / "evaluations.csv")
        stored = stored[stored.steps <= new.steps.max()].reset_index(drop=True)
        metrics = [c for c in new.columns if c in stored.columns and c not in TIMES]
        same = len(new) == len(stored) and all(
            np.array_equal(new[c].to_numpy(), stored[c].to_numpy(), equal_nan=True) for c in metrics
        )
        differs |= not same
        seed, compared = new_dir.name.removeprefix("seed"), f"{len(new)} (to {new.steps.max():,} steps)"
        print(f"| {seed} | {compared} | {', '.join(metrics)} | {same} |")
    sys.exit(1 if differs else 0)


if __name__ == "__main__":
    main()

"""Every action mode side by side: the learning benchmark's runs of discrete, cartesian and polar actions, with 95% intervals.

Reads the run folders that ``sb3_demaddpg.experiments.suites.learn.suite`` writes (one ``--label`` per action mode,
e.g. ``discrete``,
``cartesian``, ``polar``, ``polar-no-chart``, each run with ``--set action_mode=...``) and prints, per label and
algorithm:

- the final test success rate, mean over seeds with its 95% t-interval;
- the mean steps to connect at the final evaluation (over successful test episodes), with its interval;
- the env steps to 0.95: per seed, the first evaluation at which the test success is at least 0.95 (seeds that never
  reach it are counted beside);
- ``FlyToNavigator`` on the same test episodes (``evaluate_cluster``, seeds from ``EVAL_SEED``) in that action mode;
- the mean success at 50,000, 100,000, 150,000 and 200,000 env steps.

Usage::

    python -m sb3_demaddpg.experiments.suites.learn.suite --algos demaddpg maddpg --seeds 300 301 302 303 304 \\
        --budget 200000 \\
        --eval-interval 10000 --eval-episodes 200 --workers 2 --out results/action_modes --label polar \\
        --set action_mode=polar            # and the same with discrete, cartesian; polar-no-chart adds
                                           # --set "policy_kwargs=dict(action_chart=None)"
    python -m sb3_demaddpg.experiments.diagnostics.action_modes results/action_modes --episodes 200
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import get_args

import numpy as np
import pandas as pd

from sb3_demaddpg.experiments import EVAL_SEED, read_evaluations
from sb3_demaddpg.experiments.reporting.stats import t_interval
from uav_cluster import FlyToNavigator, UAVClusterEnv, evaluate_cluster
from uav_cluster.config import ActionMode

MARKS = (50_000, 100_000, 150_000, 200_000)


def _interval(values: pd.Series, digits: int) -> str:
    ci = t_interval(values)
    return f"{ci.mean:.{digits}f} [{ci.low:.{digits}f}, {ci.high:.{digits}f}]"


def _action_mode(out: Path, algo: str, label: str) -> ActionMode:
    """The action mode a label's runs trained with, read from a run's spec.json."""
    spec = next((out / algo / label).glob("n*/seed*/spec.json"))
    mode = json.loads(spec.read_text()).get("env_kwargs", {}).get("action_mode", "discrete")
    if mode not in get_args(ActionMode):
        raise ValueError(f"{spec}: action_mode must be one of {get_args(ActionMode)}, got {mode!r}")
    return mode


def steps_to(curve: pd.DataFrame, level: float = 0.95) -> float:
    """The first evaluation (env steps) of one run at which the success rate is at least ``level``; NaN if none."""
    hit = curve.sort_values("steps").query("success_rate >= @level")
    return float(hit["steps"].iloc[0]) if len(hit) else float("nan")


def table(out: Path, episodes: int) -> str:
    """The markdown tables of the module docstring for the runs under ``out``."""
    evaluations = read_evaluations(out)
    final = evaluations.sort_values("steps").groupby(["algo", "label", "seed"]).tail(1)
    scripted: dict[str, tuple[float, float]] = {}
    lines = [
        "| action mode (label) | algorithm | seeds | final success [95% CI] | steps to connect [95% CI] | "
        "env steps to 0.95 [95% CI] (seeds that reach it) | FlyToNavigator success, steps to connect |",
        "|---|---|---|---|---|---|---|",
    ]
    for (label, algo), group in final.groupby(["label", "algo"]):
        mode = _action_mode(out, algo, label)
        if mode not in scripted:
            space = UAVClusterEnv(action_mode=mode).action_space
            result = evaluate_cluster(FlyToNavigator(space, action_mode=mode), episodes, seed=EVAL_SEED, action_mode=mode)
            scripted[mode] = (result.success_rate, result.mean_steps_to_connect)
        runs = evaluations[(evaluations["label"] == label) & (evaluations["algo"] == algo)]
        reach = pd.Series([steps_to(curve) for _, curve in runs.groupby("seed")])
        lines.append(
            f"| {mode} ({label}) | {algo} | {len(group)} | {_interval(group['success_rate'], 3)} | "
            f"{_interval(group['mean_steps_to_connect'], 1)} | {_interval(reach, 0)} ({int(reach.notna().sum())}) | "
            f"{scripted[mode][0]:.2f}, {scripted[mode][1]:.1f} |"
        )
    header = "| label | algorithm | " + " | ".join(f"{m:,}" for m in MARKS) + " |"
    lines += ["", "Mean test success over seeds at each mark:", "", header]
    lines.append("|---|---|" + "---|" * len(MARKS))
    for (label, algo), runs in evaluations.groupby(["label", "algo"]):
        at = runs.groupby("steps")["success_rate"].mean()
        cells = [f"{at.get(m, np.nan):.2f}" for m in MARKS]
        lines.append(f"| {label} | {algo} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the learn.py --out folder")
    parser.add_argument("--episodes", type=int, default=200, help="FlyToNavigator's test episodes (the runs' --eval-episodes)")
    args = parser.parse_args()
    print(table(args.out, args.episodes))


if __name__ == "__main__":
    main()

"""The tasks table: every registered task's test id, flown by FlyToNavigator, the planner and random.

For each task (``UAVClusterTest-v0``, ``UAVClusterJamTest-v0``, ``UAVClusterHoldTest-v0``) and action mode it runs
``evaluate_cluster`` on the test episodes (seeds from ``EVAL_SEED``) and writes success (with a 95% interval), steps to
connect (the first step at the target, over successful episodes), the fraction of steps held from the first
connection on, the world-frame distance flown per UAV, and the collision rate to ``<out>/methods.csv`` and
``<out>/tables.md``. It also reports the fraction of jammer placements the env redrew to keep every episode solvable,
FlyToNavigator on the jamming task without the jammer and without the separation (what makes it fail), and, on the
hold task, what a bi-connected formation buys under losses: the planner's least-time tree formation (connected, every
inner UAV a cut vertex) against the rally formation (a compact lattice flown in step; at n = 8 a 2 x 2 x 2 cube,
bi-connected), each held to the horizon. Success rates have 95% Wilson intervals over the episodes.

    python -m sb3_demaddpg.experiments.suites.tasks.table --out results/tasks --episodes 1000
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_demaddpg.experiments import EVAL_SEED
from sb3_demaddpg.experiments.reporting.stats import wilson_interval
from uav_cluster import (
    CentralPlanner,
    ClusterConfig,
    ClusterSim,
    FlyToNavigator,
    Jammer,
    PrivilegedController,
    RandomController,
    evaluate_cluster,
    task_config,
)
from uav_cluster.formations import rally_certificate
from uav_cluster.gym_env import action_space
from uav_cluster.planner import (
    CONTINUOUS_SLACK,
    goal_actions,
    plan_episodes,
    round_to_lattice,
    solve_tree_formations,
    synchronised_rally,
    waypoints,
)

TASK_IDS = ("UAVClusterTest-v0", "UAVClusterJamTest-v0", "UAVClusterHoldTest-v0")
MODES = ("discrete", "cartesian")
COLUMNS = (
    "task",
    "action_mode",
    "method",
    "episodes",
    "success",
    "success_low",
    "success_high",
    "steps_to_connect",
    "held_fraction",
    "distance_flown",
    "collision_rate",
    "exceed_rate",
    "seconds",
)


class FlyToGoals(PrivilegedController):
    """
    Fly every UAV of every cluster to fixed goals (:func:`uav_cluster.planner.goal_actions`), at full speed or in step
    (:func:`uav_cluster.planner.waypoints`), for the comparison of formations.

    :param starts: (B, n, 3) where the episodes start
    :param goals: (B, n, 3)
    :param synchronised: (B,) the step by which all UAVs arrive flying in step, or None: each at full speed
    """

    def __init__(self, starts: np.ndarray, goals: np.ndarray, synchronised: np.ndarray | None = None) -> None:
        self.starts, self.goals, self.synchronised = starts, goals, synchronised

    def begin(self, sim: ClusterSim, indices: np.ndarray) -> None:
        if self.goals.shape[0] != sim.num_clusters:
            raise ValueError(f"FlyToGoals has goals for {self.goals.shape[0]} clusters, the simulator {sim.num_clusters}")

    def act(self, sim: ClusterSim) -> np.ndarray:
        return goal_actions(sim.positions, waypoints(self.starts, self.goals, self.synchronised, sim.steps), sim.config)


def _controllers(config: ClusterConfig) -> dict[str, Any]:
    mode = None if config.action_mode == "discrete" else config.action_mode
    return {
        "planner": CentralPlanner(),
        "FlyToNavigator": FlyToNavigator(action_space(config), action_mode=mode),
        "random": RandomController(action_space(config), seed=0, action_mode=mode),
    }


def _row(task: str, mode: str, method: str, evaluation: Any, seconds: float) -> dict[str, Any]:
    _, low, high, _ = wilson_interval(evaluation.success)
    return {
        "task": task,
        "action_mode": mode,
        "method": method,
        "episodes": evaluation.n_episodes,
        "success": evaluation.success_rate,
        "success_low": low,
        "success_high": high,
        "steps_to_connect": evaluation.mean_steps_to_connect,
        "held_fraction": evaluation.mean_held_fraction,
        "distance_flown": evaluation.mean_distance_flown,
        "collision_rate": evaluation.collision_rate,
        "exceed_rate": evaluation.exceed_rate,
        "seconds": seconds,
    }


def method_rows(episodes: int) -> pd.DataFrame:
    """Every method on every task's test episodes, and FlyToNavigator's controls on the jamming task."""
    rows = []
    for task in TASK_IDS:
        for mode in MODES:
            config = task_config(task, action_mode=mode)
            variants = [("", config)]
            if task == "UAVClusterJamTest-v0":
                variants += [
                    (" (no jammer)", config.replace(jammer_power_w=0.0)),
                    (" (no separation)", config.replace(separation=0.0)),
                ]
            for suffix, cfg in variants:
                for method, policy in _controllers(cfg).items():
                    if suffix and method != "FlyToNavigator":
                        continue
                    start = time.perf_counter()
                    evaluation = evaluate_cluster(policy, episodes, seed=EVAL_SEED, config=cfg)
                    seconds = time.perf_counter() - start
                    rows.append(_row(task + suffix, mode, method, evaluation, seconds))
                    print(f"{task}{suffix} {mode} {method}: {evaluation.success_rate:.3f} ({seconds:.1f} s)", flush=True)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def redrawn_fraction(episodes: int) -> pd.DataFrame:
    """The fraction of jammer placements redrawn for the test episodes of the jamming task (they are those evaluated)."""
    rows = []
    for mode in MODES:
        sim = ClusterSim(task_config("UAVClusterJamTest-v0", action_mode=mode), episodes)
        sim.reset(seed=EVAL_SEED)
        jammer = sim.disturbance(Jammer)
        assert jammer is not None
        rows.append({"action_mode": mode, "placements": jammer.draws, "redrawn": jammer.redraws / jammer.draws})
    return pd.DataFrame(rows)


def formation_rows(episodes: int) -> pd.DataFrame:
    """On the hold task: the least-time tree formation against the rally formation, each held to the horizon."""
    rows = []
    for mode in MODES:
        config = task_config("UAVClusterHoldTest-v0", action_mode=mode)
        sim = ClusterSim(config, episodes)
        sim.reset(seed=EVAL_SEED)
        starts = sim.positions
        planned = plan_episodes(starts, config, episodes=(sim, np.arange(episodes)))
        v, d, h, step = config.v_max, config.link_range, config.half_extent, config.v_max * config.dt
        if mode == "discrete":
            tree = solve_tree_formations(starts, planned.trees, v, d - 2 * step, h - step, "l1").formations
            tree = starts + step * round_to_lattice(starts, tree, step)[0]
        else:
            tree = solve_tree_formations(starts, planned.trees, v, d - CONTINUOUS_SLACK, h - CONTINUOUS_SLACK, "l2").formations
        rally, arrival = synchronised_rally(starts, rally_certificate(starts, config).centres[:, 0], config)
        plans = {"least-time tree": FlyToGoals(starts, tree), "rally lattice": FlyToGoals(starts, rally, arrival)}
        for name, plan in plans.items():
            for target in ("connected", "biconnected"):
                evaluation = evaluate_cluster(plan, episodes, seed=EVAL_SEED, config=config.replace(connectivity=target))
                _, low, high, _ = wilson_interval(evaluation.success)
                rows.append(
                    {
                        "action_mode": mode,
                        "formation": name,
                        "target": target,
                        "success": evaluation.success_rate,
                        "success_low": low,
                        "success_high": high,
                        "held_fraction": evaluation.mean_held_fraction,
                        "collision_rate": evaluation.collision_rate,
                    }
                )
    return pd.DataFrame(rows)


def _fmt(value: float, digits: int = 2) -> str:
    return "-" if not np.isfinite(value) else f"{value:.{digits}f}"


def markdown(methods: pd.DataFrame, redrawn: pd.DataFrame, formations: pd.DataFrame, episodes: int) -> str:
    lines = [
        f"## Reference methods on the test ids ({episodes} episodes each, seeds from EVAL_SEED)",
        "",
        "| task | actions | method | success [95% CI] | steps to connect | held | distance flown (m/UAV) | collisions |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in methods.itertuples():
        lines.append(
            f"| {r.task} | {r.action_mode} | {r.method} | {r.success:.3f} [{_fmt(r.success_low, 3)}, "
            f"{_fmt(r.success_high, 3)}] | {_fmt(r.steps_to_connect, 1)} | {r.held_fraction:.3f} | {r.distance_flown:.1f} "
            f"| {r.collision_rate:.3f} |"
        )
    lines += ["", "## Jammer placements redrawn to keep every test episode solvable", "", "| actions | placements | redrawn |"]
    lines += ["|---|---|---|"] + [f"| {r.action_mode} | {r.placements} | {r.redrawn:.4f} |" for r in redrawn.itertuples()]
    lines += [
        "",
        "## Hold task: what a bi-connected formation buys under losses",
        "",
        "| actions | formation flown | target measured | success at the horizon [95% CI] | held | collisions |",
        "|---|---|---|---|---|---|",
    ]
    for r in formations.itertuples():
        lines.append(
            f"| {r.action_mode} | {r.formation} | {r.target} | {r.success:.3f} [{_fmt(r.success_low, 3)}, "
            f"{_fmt(r.success_high, 3)}] | {r.held_fraction:.3f} | {r.collision_rate:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/tasks"), help="folder of methods.csv and tables.md")
    parser.add_argument("--episodes", type=int, default=1000, help="test episodes per task, mode and method")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    methods = method_rows(args.episodes)
    methods.to_csv(args.out / "methods.csv", index=False)
    redrawn = redrawn_fraction(args.episodes)
    formations = formation_rows(args.episodes)
    formations.to_csv(args.out / "formations.csv", index=False)
    text = markdown(methods, redrawn, formations, args.episodes)
    (args.out / "tables.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()

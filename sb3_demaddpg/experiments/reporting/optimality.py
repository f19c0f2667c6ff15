"""The planner's steps on the test episodes, and the optimality gap of saved models, as tables.

For each n and action mode it plans and flies the test episodes (``evaluate_cluster``, seeds from ``EVAL_SEED``, test
env) with :class:`uav_cluster.CentralPlanner` and writes, per episode, the planner's steps to connect, its lower
bound, the relaxation of discrete moves and ``FlyToNavigator``'s steps to ``<out>/episodes.csv``. The results tables
read their optimality gaps from that file. With ``--models``, every run folder below the given folders that holds a
``model.zip`` is evaluated again on its own test episodes, and its gap is exact: its mean steps to connect over the
episodes where both it and the planner connect, divided by the planner's over the same episodes.

    python -m sb3_demaddpg.experiments.reporting.optimality --out results/planner --n 8 10 12 --episodes 200 \\
        --models results/action_modes
    python -m sb3_demaddpg.experiments.reporting.optimality --out results/planner --reuse --stored results/defaults \\
        --marks 200000 400000
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from sb3_demaddpg.experiments import EVAL_SEED
from sb3_demaddpg.experiments.reporting.stats import t_interval
from sb3_demaddpg.experiments.run.algorithms import joint_algorithms
from uav_cluster import CentralPlanner, evaluate_cluster
from uav_cluster.planner import steps_ratio

EPISODE_COLUMNS = (
    "n_uavs",
    "action_mode",
    "episode",
    "seed",
    "planner_steps",
    "lower_bound_steps",
    "relaxed_steps",
    "guaranteed_steps",
    "fly_to_steps",
    "plan",
)
MODES = ("discrete", "cartesian", "polar")


def plan_test_episodes(n_uavs: int, action_mode: str, episodes: int) -> tuple[pd.DataFrame, float]:
    """
    The planner on ``episodes`` test episodes: one row per episode (:data:`EPISODE_COLUMNS`), and the seconds it took.

    :param n_uavs: n
    :param action_mode: the env's action mode
    :param episodes: test episodes from ``EVAL_SEED``
    """
    planner = CentralPlanner()
    start = time.perf_counter()
    result = evaluate_cluster(planner, episodes, seed=EVAL_SEED, n_uavs=n_uavs, action_mode=action_mode)
    seconds = time.perf_counter() - start
    (planned,) = planner.history
    if not np.array_equal(np.where(result.success, result.steps, -1), planned.steps):
        raise RuntimeError("the evaluation flew other steps than the planner verified")
    frame = pd.DataFrame(
        {
            "n_uavs": n_uavs,
            "action_mode": action_mode,
            "episode": np.arange(episodes),
            "seed": EVAL_SEED + np.arange(episodes),
            "planner_steps": planned.steps,
            "lower_bound_steps": planned.lower_bound_steps,
            "relaxed_steps": planned.relaxed_steps,
            "guaranteed_steps": planned.guaranteed_steps,
            "fly_to_steps": planned.fly_to_steps,
            "plan": planned.kind,
        }
    )
    return frame, seconds


def planner_steps(episodes: pd.DataFrame, n_uavs: int, action_mode: str, count: int) -> np.ndarray:
    """
    The planner's steps on the first ``count`` test episodes of n and action mode, from ``episodes.csv``.

    :raise KeyError: where the file has fewer of them
    """
    rows = episodes[(episodes["n_uavs"] == n_uavs) & (episodes["action_mode"] == action_mode)].sort_values("episode")
    if len(rows) < count:
        raise KeyError(f"episodes.csv has {len(rows)} planned test episodes for n={n_uavs}, {action_mode}; {count} needed")
    return rows["planner_steps"].to_numpy()[:count]


def model_gaps(folders: list[Path], episodes: pd.DataFrame) -> pd.DataFrame:
    """
    Evaluate every saved model below ``folders`` on its run's test episodes: one row per run with its success rate,
    steps to connect and exact optimality gap.
    """
    rows = []
    for spec_path in sorted(p for folder in folders for p in folder.rglob("spec.json")):
        model_path = spec_path.parent / "model.zip"
        if not model_path.is_file():
            continue
        spec = json.loads(spec_path.read_text())
        env_kwargs = spec.get("env_kwargs", {})
        n_uavs, mode = int(env_kwargs.get("n_uavs", 8)), env_kwargs.get("action_mode", "discrete")
        count = int(spec.get("eval_episodes", 100))
        model = joint_algorithms()[spec["algo"]].load(model_path, device="cpu")
        result = evaluate_cluster(model, count, seed=EVAL_SEED, **env_kwargs)
        rows.append(
            {
                "algo": spec["algo"],
                "label": spec["label"],
                "seed": spec["seed"],
                "n_uavs": n_uavs,
                "action_mode": mode,
                "success_rate": result.success_rate,
                "mean_steps_to_connect": result.mean_steps_to_connect,
                "optimality_gap": steps_ratio(result.steps, result.success, planner_steps(episodes, n_uavs, mode, count)),
            }
        )
    return pd.DataFrame(rows)


def stored_gaps(folder: Path, episodes: pd.DataFrame, marks: list[int]) -> str:
    """
    Optimality gaps from the stored evaluations of the runs under ``folder`` (no models needed), at each mark of env
    steps: per seed, the mean steps to connect over its successful test episodes divided by the planner's mean on
    the same episodes; exact where the seed connected every episode the planner did, marked ~ otherwise.
    """
    from sb3_demaddpg.experiments.run.readers import read_evaluations

    evaluations = read_evaluations(folder)
    lines = [
        "| label | algorithm | env steps | seeds | success | steps to connect | optimality gap |",
        "|---|---|---|---|---|---|---|",
    ]
    for (label, algo), runs in evaluations.groupby(["label", "algo"]):
        spec = json.loads(next((folder / algo / label).rglob("spec.json")).read_text())
        env_kwargs = spec.get("env_kwargs", {})
        planned = planner_steps(
            episodes, int(env_kwargs.get("n_uavs", 8)), env_kwargs.get("action_mode", "discrete"), int(spec["eval_episodes"])
        )
        for mark in marks:
            at = runs[runs["steps"] == mark]
            if at.empty:
                continue
            connected = at[at["success_rate"] > 0]
            ratios = connected["mean_steps_to_connect"] / planned[planned > 0].mean()
            exact = bool((at["success_rate"] == 1.0).all() and (planned > 0).all())
            lines.append(
                f"| {label} | {algo} | {mark:,} | {len(at)} | {_interval(at['success_rate'], 3)} | "
                f"{_interval(at['mean_steps_to_connect'], 1)} | {'' if exact else '~'}{_interval(ratios, 2)} |"
            )
    return "\n".join(lines)


def _interval(values: pd.Series, digits: int) -> str:
    ci = t_interval(values)
    return f"{ci.mean:.{digits}f} [{ci.low:.{digits}f}, {ci.high:.{digits}f}]" if ci.n > 1 else f"{ci.mean:.{digits}f}"


def bracket_table(episodes: pd.DataFrame, timings: dict[tuple[int, str], float]) -> str:
    """Per n and action mode: the mean steps of the lower bound, the planner, its guarantee and FlyToNavigator."""
    lines = [
        "| n | action mode | episodes | lower bound | planner | relaxation (discrete) | guaranteed | FlyToNavigator | "
        "FlyToNavigator / planner | planner at the bound | plans kept (formation or lattice / FlyToNavigator) | "
        "planned and flown (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (n, mode), rows in episodes.groupby(["n_uavs", "action_mode"], sort=False):
        ok = rows["planner_steps"] > 0
        both = ok & (rows["fly_to_steps"] > 0)
        relaxed = f"{rows['relaxed_steps'].mean():.2f}" if mode == "discrete" else "-"
        kept = f"{int((rows['plan'] != 'fly_to').sum())} / {int((rows['plan'] == 'fly_to').sum())}"
        seconds = timings.get((n, mode))
        fly_to = rows["fly_to_steps"][rows["fly_to_steps"] > 0].mean()
        planned = rows["planner_steps"][ok].mean()
        lines.append(
            f"| {n} | {mode} | {len(rows)} | {rows['lower_bound_steps'].mean():.2f} | {planned:.2f} | "
            f"{relaxed} | {rows['guaranteed_steps'].mean():.2f} | {fly_to:.2f} | "
            f"{rows['fly_to_steps'][both].mean() / rows['planner_steps'][both].mean():.2f} | "
            f"{(rows['planner_steps'] == rows['lower_bound_steps']).mean():.2f} | {kept} | "
            f"{'-' if seconds is None else f'{seconds:.1f}'} |"
        )
    return "\n".join(lines)


def gap_table(gaps: pd.DataFrame) -> str:
    """Per run label and algorithm: success, steps to connect and optimality gap, mean [95% CI] over seeds."""
    lines = [
        "| label | action mode | algorithm | seeds | success | steps to connect | optimality gap |",
        "|---|---|---|---|---|---|---|",
    ]
    for (label, mode, algo), rows in gaps.groupby(["label", "action_mode", "algo"]):
        lines.append(
            f"| {label} | {mode} | {algo} | {len(rows)} | {_interval(rows['success_rate'], 3)} | "
            f"{_interval(rows['mean_steps_to_connect'], 1)} | {_interval(rows['optimality_gap'], 2)} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/planner"), help="folder of episodes.csv and the tables")
    parser.add_argument("--n", type=int, nargs="+", default=[8, 10, 12], help="numbers of UAVs")
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES, help="action modes")
    parser.add_argument("--episodes", type=int, default=200, help="test episodes per n and mode, from EVAL_SEED")
    parser.add_argument("--models", type=Path, nargs="*", default=[], help="run folders whose saved models get an exact gap")
    parser.add_argument("--stored", type=Path, nargs="*", default=[], help="learn.py --out folders: gaps from their CSVs")
    parser.add_argument("--marks", type=int, nargs="+", default=[200_000], help="env steps at which --stored is read")
    parser.add_argument("--reuse", action="store_true", help="read <out>/episodes.csv instead of planning again")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    frames, timings = [], {}
    if args.reuse:
        episodes = pd.read_csv(args.out / "episodes.csv")
    else:
        for n in args.n:
            for mode in args.modes:
                frame, seconds = plan_test_episodes(n, mode, args.episodes)
                frames.append(frame)
                timings[(n, mode)] = seconds
                print(f"n={n} {mode}: {args.episodes} episodes planned and flown in {seconds:.1f} s", flush=True)
        episodes = pd.concat(frames, ignore_index=True)
        episodes.to_csv(args.out / "episodes.csv", index=False, columns=list(EPISODE_COLUMNS))
    text = ["## The planner on the test episodes", "", bracket_table(episodes, timings)]
    if args.models:
        gaps = model_gaps(args.models, episodes)
        gaps.to_csv(args.out / "model_gaps.csv", index=False)
        text += ["", "## Saved models, evaluated again: exact optimality gaps", "", gap_table(gaps)]
    if not args.reuse:
        (args.out / "tables.md").write_text("\n".join(text) + "\n")
    stored = [f"## Stored evaluations of {f.as_posix()}\n\n{stored_gaps(f, episodes, args.marks)}\n" for f in args.stored]
    if stored:
        (args.out / "stored_gaps.md").write_text("\n".join(stored))
        text += ["", *stored]
    print("\n".join(text))


if __name__ == "__main__":
    main()

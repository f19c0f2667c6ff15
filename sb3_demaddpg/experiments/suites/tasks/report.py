"""The results page of the new tasks' learning grid (``tasks_grid``): tables with 95% intervals, targets and curves.

For each task of the grid it evaluates the references on the learners' test episodes (100 from ``EVAL_SEED``, test
env): the planner (:class:`uav_cluster.CentralPlanner`), ``FlyToNavigator`` and random (5 seeds), one row per episode
in ``<out>/reference_episodes.csv``. Every finished run's final model is evaluated again on the same episodes, one row
per episode in ``<out>/final_episodes.csv``, for the optimality gap, and the critics of each DE-MADDPG and MADDPG
model are read on 20 test episodes (``critics_view``, ``<out>/critics_view.csv``). The files are reused where they
hold a run or a reference already. The page gives, per task and method:

- final success rate, steps to connect, fraction of steps held, energy (metres flown per UAV), collisions;
- the optimality gap: mean steps to connect over the episodes both a method and the planner connect, over the
  planner's;
- env steps and wall time to a test success rate of 0.95 (the first evaluation at or above it), over the seeds that
  reach it;
- learners: means over seeds with 95% t-intervals; references: rates over episodes with 95% Wilson intervals.

Usage::

    python -m sb3_demaddpg.experiments.suites.tasks.report --out results/tasks_learning --page docs/TASKS_RESULTS.md

It also writes the targets (with ``benchmarks/any_n.py``'s ``summary.json`` from ``<out>/any_n/<task>/`` where it ran)
and the tuning studies' table, to ``<out>/tables.md`` and between the page's markers.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import pandas as pd
from optuna.trial import TrialState

from sb3_demaddpg.experiments.reporting import figures
from sb3_demaddpg.experiments.reporting.figures import Curve, Panel
from sb3_demaddpg.experiments.reporting.pages import report_main, write_report
from sb3_demaddpg.experiments.reporting.stats import Interval, t_interval, welch_interval, wilson_interval
from sb3_demaddpg.experiments.run.algorithms import get_algorithm
from sb3_demaddpg.experiments.run.readers import find_runs, read_evaluations
from sb3_demaddpg.experiments.run.runner import EVAL_SEED
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.tasks import suite as tasks_grid
from uav_cluster import CentralPlanner, FlyToNavigator, RandomController, evaluate_cluster
from uav_cluster.config import make_config
from uav_cluster.evaluation import ClusterEvaluation, Predictor, PrivilegedController
from uav_cluster.gym_env import action_space
from uav_cluster.planner import steps_ratio

EPISODE_COLUMNS = (
    "task",
    "method",
    "seed",
    "episode",
    "success",
    "connect_steps",
    "held_fraction",
    "distance_flown",
    "collided",
)
"""Columns of ``reference_episodes.csv`` and ``final_episodes.csv`` (``method``: the algorithm or reference)."""
REFERENCES = ("planner", "fly_to_navigator", "random")
CRITIC_COLUMNS = ("task", "method", "seed", "states", "own", "others", "snr", "agreement", "share")
"""Columns of ``critics_view.csv`` (:func:`sb3_demaddpg.experiments.diagnostics.critics_view.view`'s figures)."""
CRITIC_EPISODES = 20
RANDOM_SEEDS = (0, 1, 2, 3, 4)
TARGET = 0.95
TARGET_TASKS = {"jam": "UAVClusterJam-v0", "hold": "UAVClusterHold-v0"}
"""The tasks the issue sets targets on (and tunes on: ``tasks_grid.TUNING_TASK``)."""
NAMES = {
    "demaddpg": "DE-MADDPG",
    "maddpg": "MADDPG",
    "ppo": "shared PPO",
    "planner": "planner",
    "fly_to_navigator": "FlyToNavigator",
    "random": "random",
}


def episode_rows(task: str, method: str, seed: int, result: ClusterEvaluation) -> pd.DataFrame:
    """One row per test episode of an evaluation (:data:`EPISODE_COLUMNS`)."""
    return pd.DataFrame(
        {
            "task": task,
            "method": method,
            "seed": seed,
            "episode": np.arange(result.n_episodes),
            "success": result.success.astype(int),
            "connect_steps": result.connect_steps,
            "held_fraction": result.held_fraction,
            "distance_flown": result.distance_flown,
            "collided": result.collided.astype(int),
        },
        columns=list(EPISODE_COLUMNS),
    )


def _test_kwargs(task: str) -> dict[str, Any]:
    return {**tasks_grid.task_env_kwargs(task), "boundary": "fail"}


def _cached(
    path: Path,
    keys: Sequence[tuple[str, str, int]],
    compute: Callable[[str, str, int], pd.DataFrame],
    columns: Sequence[str] = EPISODE_COLUMNS,
) -> pd.DataFrame:
    """The rows of ``path``, with those of every missing (task, method, seed) computed and appended."""
    frame = pd.read_csv(path) if path.is_file() else pd.DataFrame(columns=list(columns))
    have = set(frame[["task", "method", "seed"]].itertuples(index=False, name=None))
    for key in keys:
        if key not in have:
            rows = compute(*key)
            frame = rows if frame.empty else pd.concat([frame, rows], ignore_index=True)
            frame.to_csv(path, index=False)
            print(f"evaluated {key}", flush=True)
    return frame


def reference_episodes(
    out: Path, tasks: Sequence[str], episodes: int, test_kwargs: Callable[[str], dict[str, Any]] | None = None
) -> pd.DataFrame:
    """
    The planner, FlyToNavigator and random on every task's test episodes (cached in ``reference_episodes.csv``).

    :param out: the suite's folder
    :param tasks: the tasks
    :param episodes: test episodes per reference
    :param test_kwargs: a task's test env fields (None: the tasks suite's test env of a task of its grid)
    """

    def compute(task: str, method: str, seed: int) -> pd.DataFrame:
        kwargs = (test_kwargs or _test_kwargs)(task)
        space = action_space(make_config(**kwargs))
        policy: Predictor | PrivilegedController
        if method == "planner":
            policy = CentralPlanner()
        elif method == "fly_to_navigator":
            policy = FlyToNavigator(space)
        else:
            policy = RandomController(space, seed=seed)
        return episode_rows(task, method, seed, evaluate_cluster(policy, episodes, seed=EVAL_SEED, **kwargs))

    keys = [(t, m, s) for t in tasks for m in REFERENCES for s in (RANDOM_SEEDS if m == "random" else (0,))]
    return _cached(out / "reference_episodes.csv", keys, compute)


def final_episodes(out: Path, runs: Sequence[tuple[RunSpec, Path]]) -> pd.DataFrame:
    """Every finished run's final model on its test episodes (cached in ``final_episodes.csv``)."""
    by_key = {(spec.label, spec.algo, spec.seed): (spec, run_dir) for spec, run_dir in runs}

    def compute(task: str, method: str, seed: int) -> pd.DataFrame:
        spec, run_dir = by_key[(task, method, seed)]
        adapter = get_algorithm(spec.algo)
        model = adapter.load_model(_model_of(run_dir), None, spec.hyperparams)
        policy = spec.policy(model)
        result = evaluate_cluster(policy, spec.eval_episodes, seed=EVAL_SEED, deterministic=True, **spec.test_env_kwargs)
        last = read_evaluations_of(run_dir).iloc[-1]
        if result.success_rate != last["success_rate"]:
            raise RuntimeError(
                f"{run_dir}: model.zip succeeds in {result.success_rate} of the test episodes, its last evaluation in "
                f"{last['success_rate']}: the model is not the one evaluated"
            )
        return episode_rows(task, method, seed, result)

    return _cached(out / "final_episodes.csv", list(by_key), compute)


def _model_of(run_dir: Path) -> Path:
    """A finished run's ``model.zip``; a clear error where it is not there (models are not committed)."""
    path = run_dir / "model.zip"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} is missing and the report has not cached this run's figures yet: restore the model, or delete "
            f"{run_dir} and run the grid's command again to train it"
        )
    return path


def read_evaluations_of(run_dir: Path) -> pd.DataFrame:
    """One run's ``evaluations.csv``, by env steps."""
    return pd.read_csv(run_dir / "evaluations.csv").sort_values("steps")


def critics_frame(out: Path, runs: Sequence[tuple[RunSpec, Path]], episodes: int | None = None) -> pd.DataFrame:
    """
    :func:`sb3_demaddpg.experiments.diagnostics.critics_view.view` of every finished DE-MADDPG and MADDPG run (cached in
    ``critics_view.csv``).

    :param episodes: test episodes per model (default :data:`CRITIC_EPISODES`)
    """
    from sb3_demaddpg.experiments.diagnostics import critics_view

    count = CRITIC_EPISODES if episodes is None else episodes
    by_key = {(spec.label, spec.algo, spec.seed): run_dir for spec, run_dir in runs if spec.algo in ("demaddpg", "maddpg")}

    def compute(task: str, method: str, seed: int) -> pd.DataFrame:
        figures = critics_view.view(_model_of(by_key[(task, method, seed)]), count)
        return pd.DataFrame([{"task": task, "method": method, "seed": seed, **figures}], columns=list(CRITIC_COLUMNS))

    return _cached(out / "critics_view.csv", list(by_key), compute, CRITIC_COLUMNS)


def critics_table(frame: pd.DataFrame) -> str:
    """The critics' view per task and algorithm: means over seeds with 95% t intervals."""
    lines = [
        "| task | algorithm | seeds | own-move spread | a teammate's spread | signal to noise | agreement with the actor | "
        "reward share of r_i in i's target |",
        "|---|---|---|---|---|---|---|---|",
    ]
    figures = (("own", 2), ("others", 2), ("snr", 2), ("agreement", 2), ("share", 3))
    for task in [t for t in tasks_grid.GRID_TASKS if (frame["task"] == t).any()]:
        for algo in ("demaddpg", "maddpg"):
            group = frame[(frame["task"] == task) & (frame["method"] == algo)]
            if group.empty:
                continue
            cells = [_fmt(t_interval(group[key]), digits) for key, digits in figures]
            lines.append(f"| {tasks_grid.task_title(task)} | {NAMES[algo]} | {len(group)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def finished_runs(out: Path) -> list[tuple[RunSpec, Path]]:
    """The grid's finished runs under ``<out>/runs`` (tuning runs left out)."""
    runs = []
    for spec, run_dir in find_runs(out / "runs"):
        state = run_dir / "state.json"
        if spec.label in tasks_grid.GRID_TASKS and state.is_file() and json.loads(state.read_text()).get("finished"):
            runs.append((spec, run_dir))
    return runs


def _fmt(interval: Interval, digits: int) -> str:
    """``mean [low, high]``, thousands separated where ``digits`` is 0; ``-`` for no value."""
    if math.isnan(interval.mean):
        return "-"
    spec = ",.0f" if digits == 0 else f".{digits}f"
    if math.isnan(interval.low):
        return f"{interval.mean:{spec}}"
    return f"{interval.mean:{spec}} [{interval.low:{spec}}, {interval.high:{spec}}]"


def _gap(method: pd.DataFrame, planner: pd.DataFrame) -> float:
    merged = method.merge(planner, on="episode", suffixes=("", "_planner"))
    planner_steps = np.where(merged["success_planner"] > 0, merged["connect_steps_planner"], -1)
    return steps_ratio(merged["connect_steps"].to_numpy(), merged["success"].to_numpy() > 0, planner_steps)


def seed_figures(task: str, algo: str, evaluations: pd.DataFrame, finals: pd.DataFrame, planner: pd.DataFrame) -> pd.DataFrame:
    """
    One row per seed of ``algo`` on ``task``: its last evaluation's figures, the gap to the planner on its final
    model's test episodes, and the env steps and wall time to 0.95 (NaN where it never got there). Empty where the
    task has no finished run of ``algo``.

    :param task: the grid's task
    :param algo: the learner
    :param evaluations: the finished runs' evaluations
    :param finals: the final models' test episodes
    :param planner: the planner's test episodes on ``task``
    """
    runs = evaluations[(evaluations["label"] == task) & (evaluations["algo"] == algo)]
    per_seed = []
    for seed, curve in runs.groupby("seed"):
        curve = curve.sort_values("steps")
        last = curve.iloc[-1]
        episodes = finals[(finals["task"] == task) & (finals["method"] == algo) & (finals["seed"] == seed)]
        reached = curve[curve["success_rate"] >= TARGET]
        per_seed.append(
            {
                "success": last["success_rate"],
                "steps": last["mean_steps_to_connect"],
                "held": last["mean_held_fraction"],
                "energy": last["mean_distance_flown"],
                "collisions": last["collision_rate"],
                "gap": _gap(episodes, planner) if len(episodes) else math.nan,
                "to_target": reached["steps"].iloc[0] if len(reached) else math.nan,
                "wall_to_target": reached["wall_time_s"].iloc[0] if len(reached) else math.nan,
                "budget": last["steps"],
                "wall": last["wall_time_s"],
            }
        )
    return pd.DataFrame(per_seed)


def learner_row(method: str, algo: str, seeds: pd.DataFrame, episodes: pd.DataFrame) -> dict[str, Any]:
    """
    One learner's table row: its figures per seed as means with t-intervals over the seeds.

    :param method: the row's name
    :param algo: the learner (the row's ``_algo``)
    :param seeds: :func:`seed_figures` of its runs
    :param episodes: its final models' test episodes
    """
    reached = f"{int(seeds['to_target'].notna().sum())}/{len(seeds)}"
    return {
        "method": method,
        "n": f"{len(seeds)} seeds",
        **{key: _fmt(t_interval(seeds[key]), 3 if key == "success" else 2) for key in ("success", "held", "collisions")},
        **{key: _fmt(t_interval(seeds[key]), 1) for key in ("steps", "energy")},
        "gap": _fmt(t_interval(seeds["gap"]), 2),
        "to_target": f"{reached}: {_fmt(t_interval(seeds['to_target']), 0)}",
        "wall_to_target": _fmt(t_interval(seeds["wall_to_target"]), 0),
        "wall": _fmt(t_interval(seeds["wall"]), 0),
        "budget": f"{int(seeds['budget'].max()):,}",
        "_algo": algo,
        "_success": float(seeds["success"].mean()),
        "_success_interval": t_interval(seeds["success"]),
        "_first_connection": _first_connection(episodes),
    }


def learner_rows(task: str, evaluations: pd.DataFrame, finals: pd.DataFrame, planner: pd.DataFrame) -> list[dict[str, Any]]:
    """The table rows of the learners on ``task``: one value per seed, then a t-interval over seeds."""
    rows = []
    for algo in tasks_grid.LEARNERS:
        seeds = seed_figures(task, algo, evaluations, finals, planner)
        if not seeds.empty:
            rows.append(learner_row(NAMES[algo], algo, seeds, episodes_of(finals, task, algo)))
    return rows


DECOMPOSITION = (
    ("success", "final success", 3),
    ("steps", "steps to connect", 1),
    ("gap", "gap to planner", 2),
    ("energy", "energy (m per UAV)", 1),
    ("collisions", "collisions", 2),
)
"""The figures DE-MADDPG and MADDPG are compared on: (key of :func:`seed_figures`, column title, digits)."""


def decomposition_table(
    tasks: Sequence[str], evaluations: pd.DataFrame, finals: pd.DataFrame, references: pd.DataFrame, best: Mapping[str, str]
) -> str:
    """
    DE-MADDPG's figures minus MADDPG's on every task both finished runs of, with Welch's 95% intervals over seeds
    (both run at the same settings on each task: ``Suite.candidate_of``); empty where no task has both.

    :param tasks: the grid's tasks
    :param evaluations: the finished runs' evaluations
    :param finals: the final models' test episodes
    :param references: the references' test episodes
    :param best: each learner's tuning candidate (``"untuned"`` where the tuning is not finished)
    """
    lines = []
    for task in tasks:
        planner = references[(references["task"] == task) & (references["method"] == "planner")]
        de, ma = (seed_figures(task, algo, evaluations, finals, planner) for algo in ("demaddpg", "maddpg"))
        if de.empty or ma.empty:
            continue
        chosen = {tasks_grid.TUNING_TASK: {a: best.get(a, "untuned") for a in ("demaddpg", "maddpg")}}
        settings = " / ".join(sorted({tasks_grid.SUITE.candidate_of(task, a, chosen) for a in ("demaddpg", "maddpg")}))
        cells = [_fmt(welch_interval(de[key], ma[key]), digits) for key, _, digits in DECOMPOSITION]
        lines.append(f"| {tasks_grid.task_title(task)} | {settings} | {len(de)} / {len(ma)} | " + " | ".join(cells) + " |")
    if not lines:
        return ""
    header = "| task | settings | seeds | " + " | ".join(title for _, title, _ in DECOMPOSITION) + " |"
    return "\n".join([header, "|" + "---|" * (3 + len(DECOMPOSITION)), *lines])


def episodes_of(frame: pd.DataFrame, task: str, method: str) -> pd.DataFrame:
    """The episode rows of one method on one task."""
    return frame[(frame["task"] == task) & (frame["method"] == method)]


def _first_connection(episodes: pd.DataFrame) -> float:
    """Mean over seeds of the mean first step at which the target was met, over the episodes where it was at all."""
    if episodes.empty:
        return math.nan
    met = episodes[episodes["connect_steps"] >= 0]
    per_seed = met.groupby("seed")["connect_steps"].mean()
    return float(per_seed.mean()) if len(per_seed) else math.nan


def reference_rows(task: str, references: pd.DataFrame) -> list[dict[str, Any]]:
    """The table rows of the references on ``task``: rates over every episode, Wilson intervals."""
    planner = references[(references["task"] == task) & (references["method"] == "planner")]
    rows = []
    for method in REFERENCES:
        frame = references[(references["task"] == task) & (references["method"] == method)]
        won = frame["success"] > 0
        rows.append(
            {
                "method": NAMES[method],
                "n": f"{len(frame)} episodes",
                "success": _fmt(wilson_interval(won), 3),
                "steps": _fmt(t_interval(frame.loc[won, "connect_steps"]), 1),
                "held": f"{frame['held_fraction'].mean():.2f}",
                "energy": f"{frame['distance_flown'].mean():.1f}",
                "collisions": _fmt(wilson_interval(frame["collided"] > 0), 2),
                "gap": "1"
                if method == "planner"
                else _fmt(t_interval([_gap(frame[frame["seed"] == frame["seed"].min()], planner)]), 2),
                "to_target": "-",
                "wall_to_target": "-",
                "wall": "-",
                "budget": "-",
                "_algo": method,
                "_success": float(won.mean()),
                "_success_interval": wilson_interval(won),
                "_first_connection": _first_connection(frame),
            }
        )
    return rows


HEADERS = (
    ("method", "method"),
    ("n", "over"),
    ("success", "final success"),
    ("steps", "steps to connect"),
    ("held", "fraction held"),
    ("energy", "energy (m per UAV)"),
    ("collisions", "collisions"),
    ("gap", "gap to planner"),
    ("to_target", "seeds at 0.95: env steps"),
    ("wall_to_target", "wall time to 0.95 (s)"),
    ("budget", "env steps"),
    ("wall", "wall time (s)"),
)


def table(rows: Sequence[dict[str, Any]]) -> str:
    """A markdown table of learner and reference rows."""
    lines = ["| " + " | ".join(h for _, h in HEADERS) + " |", "|" + "---|" * len(HEADERS)]
    lines += ["| " + " | ".join(str(row[k]) for k, _ in HEADERS) + " |" for row in rows]
    return "\n".join(lines)


def plot_curves(evaluations: pd.DataFrame, references: pd.DataFrame, path: Path) -> Path:
    """Test success against env steps per task: the learners' mean over seeds with a 95% t band, the references' rates."""
    panels = []
    for task in (t for t in tasks_grid.GRID_TASKS if (evaluations["label"] == t).any()):
        curves = []
        for algo in tasks_grid.LEARNERS:
            runs = evaluations[(evaluations["label"] == task) & (evaluations["algo"] == algo)]
            if len(runs):
                curves.append(
                    Curve(NAMES[algo], runs[["steps", "seed", "success_rate"]].rename(columns={"success_rate": "value"}))
                )
        for method, style in (("planner", ":"), ("fly_to_navigator", "--")):
            frame = references[(references["task"] == task) & (references["method"] == method)]
            if len(frame):
                level = pd.DataFrame({"steps": 0, "value": frame["success"].to_numpy(float)})
                curves.append(Curve(NAMES[method], level, {"ls": style, "color": "grey"}, level=True))
        panels.append(Panel(tasks_grid.task_title(task), curves))
    return figures.plot_curves(panels, path, "test success rate (100 episodes)", clip=(0.0, 1.0), columns=max(1, len(panels)))


def _row_of(rows: Sequence[dict[str, Any]], algo: str) -> dict[str, Any] | None:
    return next((r for r in rows if r["_algo"] == algo), None)


def met(ok: bool | None) -> str:
    """A target's verdict: met, not met, or not measured (None)."""
    return "not measured" if ok is None else "**met**" if ok else "**not met**"


def targets(rows: dict[str, list[dict[str, Any]]], any_n: dict[str, dict[str, Any]]) -> str:
    """
    The issue's targets as measured: one markdown table row each.

    :param rows: the tables' rows per task (:func:`report`)
    :param any_n: ``summary.json`` of ``benchmarks/any_n.py`` per task, where it ran
    """
    lines = ["| target | measured | |", "|---|---|---|"]

    def value(task: str, algo: str, key: str) -> float | None:
        row = _row_of(rows.get(task, []), algo)
        return None if row is None else row[key]

    de_jam, fly_jam = value("jam", "demaddpg", "_success"), value("jam", "fly_to_navigator", "_success")
    ok = None if de_jam is None or fly_jam is None else de_jam >= 0.90 and fly_jam <= 0.50
    lines.append(
        f"| jamming: DE-MADDPG >= 0.90 where FlyToNavigator <= 0.50 | "
        f"{'-' if de_jam is None else f'{de_jam:.3f}'} / {'-' if fly_jam is None else f'{fly_jam:.3f}'} | {met(ok)} |"
    )
    de_hold = value("hold", "demaddpg", "_success")
    ok = None if de_hold is None else de_hold >= 0.95
    lines.append(
        f"| hold: DE-MADDPG's survivors connected at the horizon in >= 0.95 of the test episodes | "
        f"{'-' if de_hold is None else f'{de_hold:.3f}'} | {met(ok)} |"
    )
    for task in ("jam", "hold"):
        summary = any_n.get(task)
        if summary is None:
            lines.append(f"| any n ({TARGET_TASKS[task]}): one mixed-n model >= 0.95 at n = 4-64 | - | {met(None)} |")
            continue
        worst_n, worst = min(((int(n), v["success"]) for n, v in summary["n"].items()), key=lambda item: item[1])
        seeds = len(summary["seeds"])
        lines.append(
            f"| any n ({TARGET_TASKS[task]}): one mixed-n model >= 0.95 at n = "
            f"{', '.join(str(n) for n in summary['n'])} | lowest {worst:.3f} (n = {worst_n}; {seeds} seed(s), "
            f"{summary['budget']:,} env steps) | {met(worst >= 0.95)} |"
        )
    for task in rows:
        de, fly = value(task, "demaddpg", "_first_connection"), value(task, "fly_to_navigator", "_first_connection")
        ok = None if de is None or fly is None or math.isnan(de) else math.isnan(fly) or de < fly
        fly_text = "never connects" if fly is not None and math.isnan(fly) else "-" if fly is None else f"{fly:.1f}"
        lines.append(
            f"| optimality ({tasks_grid.task_title(task)}): DE-MADDPG's steps to connect below FlyToNavigator's | "
            f"{'-' if de is None else f'{de:.1f}'} against {fly_text} | {met(ok)} |"
        )
    de, fly, planner = (value("v0n", a, "_first_connection") for a in ("demaddpg", "fly_to_navigator", "planner"))
    if de is not None and fly is not None and planner is not None:
        midpoint = (fly + planner) / 2
        lines.append(
            f"| optimality with neighbour sensing on UAVCluster-v0: at most the midpoint of FlyToNavigator's and the "
            f"planner's steps | {de:.1f} against {midpoint:.1f} ({fly:.1f} and {planner:.1f}) | {met(de <= midpoint)} |"
        )
    for task in ("jam", "hold"):
        de, ppo = value(task, "demaddpg", "_success"), value(task, "ppo", "_success")
        ok = None if de is None or ppo is None else de >= ppo
        lines.append(
            f"| against PPO ({TARGET_TASKS[task]}): DE-MADDPG's final success >= shared PPO's | "
            f"{'-' if de is None else f'{de:.3f}'} against {'-' if ppo is None else f'{ppo:.3f}'} | {met(ok)} |"
        )
    return "\n".join(lines)


def tuning_table(out: Path) -> str:
    """The tuning studies: each learner's candidates on the tuning task and seed, the chosen one marked."""
    lines = [
        "| learner | candidate | changes from the defaults | success | steps to connect | score | wall time (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for algo in tasks_grid.LEARNERS:
        try:
            study = optuna.load_study(study_name=f"{algo}-{tasks_grid.TUNING_TASK}", storage=tasks_grid.storage_of(out, algo))
        except KeyError:
            continue
        trials = study.get_trials(states=[TrialState.COMPLETE])
        if not trials:
            continue
        best = study.best_trial.number
        for trial in trials:
            name = trial.user_attrs["candidate"]
            changes = ", ".join(f"{k}={v}" for k, v in tasks_grid.CANDIDATES[algo].get(name, {}).items()) or "-"
            mark = " (chosen)" if trial.number == best else ""
            steps = trial.user_attrs.get("mean_steps_to_connect")
            lines.append(
                f"| {NAMES[algo]} | {name}{mark} | {changes} | {trial.user_attrs['success_rate']:.2f} | "
                f"{'-' if steps is None or math.isnan(steps) else f'{steps:.1f}'} | {trial.value:.4f} | "
                f"{trial.user_attrs['wall_time_s']:.0f} |"
            )
    return "\n".join(lines)


BEGIN, END = "<!-- tasks_report: begin -->", "<!-- tasks_report: end -->"
TITLE = "# Learning the new tasks"


def report(out: Path, figure: Path) -> tuple[str, dict[str, list[dict[str, Any]]]]:
    """
    Evaluate what is missing and return the markdown tables (one per task) and their rows.

    :param out: the grid's folder
    :param figure: where the curves go
    """
    runs = finished_runs(out)
    evaluations = read_evaluations(out / "runs")
    evaluations = evaluations[evaluations["label"].isin(list(tasks_grid.GRID_TASKS))]
    tasks = [t for t in tasks_grid.GRID_TASKS if (evaluations["label"] == t).any()]
    references = reference_episodes(out, tasks, tasks_grid.EVAL_EPISODES)
    finals = final_episodes(out, runs)
    finished = {(spec.label, spec.algo, spec.seed) for spec, _ in runs}
    keep = [(t, a, s) in finished for t, a, s in evaluations[["label", "algo", "seed"]].itertuples(index=False, name=None)]
    evaluations = evaluations[keep]
    sections, all_rows = [], {}
    for task in tasks:
        planner = references[(references["task"] == task) & (references["method"] == "planner")]
        rows = learner_rows(task, evaluations, finals, planner) + reference_rows(task, references)
        all_rows[task] = rows
        sections.append(f"### {tasks_grid.task_title(task)}\n\n{table(rows)}")
    decomposition = decomposition_table(tasks, evaluations, finals, references, _best_or_untuned(out))
    if decomposition:
        sections.append("### DE-MADDPG minus MADDPG at equal settings (Welch's 95% intervals over seeds)\n\n" + decomposition)
    plot_curves(evaluations, references, figure)
    critics = critics_frame(out, runs)
    if len(critics):
        sections.append(f"### The critics' view ({CRITIC_EPISODES} test episodes per model)\n\n{critics_table(critics)}")
    return "\n\n".join(sections), all_rows


def status(out: Path) -> str:
    """How much of the grid is finished, task by task (the tables hold the finished runs only)."""
    try:
        expected = tasks_grid.grid_specs(tasks_grid.best_candidates(out))
    except RuntimeError:
        return "**Status.** The tuning is not finished."
    done = {(spec.label, spec.algo, spec.seed) for spec, _ in finished_runs(out)}
    counts = []
    for task in tasks_grid.GRID_TASKS:
        specs = [s for s in expected if s.label == task]
        finished = sum((s.label, s.algo, s.seed) in done for s in specs)
        counts.append(f"{tasks_grid.task_title(task)} {finished}/{len(specs)}")
    total = sum((s.label, s.algo, s.seed) in done for s in expected)
    if total == len(expected):
        return f"**Status.** All {total} runs of the grid are finished."
    return (
        f"**Status.** {total} of the grid's {len(expected)} runs are finished ({', '.join(counts)}); the tables and "
        "targets hold those only. The grid's command resumes the rest."
    )


def _best_or_untuned(out: Path) -> dict[str, str]:
    """Each learner's best candidate where the tuning under ``out`` is finished, else none."""
    try:
        return tasks_grid.best_candidates(out)
    except RuntimeError:
        return {}


def write(out: Path, figure: Path | None = None, page: Path | None = None) -> str:
    """
    Evaluate what is missing, write ``<out>/tables.md``, the curves and ``page`` between its markers.

    :param out: the suite's folder
    :param figure: the curves' PNG (None: ``<out>/curves.png``)
    :param page: the results page (None: none)
    :return: the generated text
    """
    text, rows = report(out, figure or out / "curves.png")
    any_n = {
        task: json.loads(path.read_text())
        for task in ("jam", "hold")
        if (path := out / "any_n" / task / "summary.json").is_file()
    }
    generated = (
        f"{status(out)}\n\n## Targets\n\n{targets(rows, any_n)}\n\n"
        f"## Tuning on {TARGET_TASKS[tasks_grid.TUNING_TASK]}, seed {tasks_grid.TUNING_SEED}\n\n"
        f"{tuning_table(out)}\n\n## Results per task\n\n{text}"
    )
    return write_report(out, generated, page, BEGIN, END, TITLE)


def main(argv: Sequence[str] | None = None) -> str:
    """
    The report stage's old command line (``--out``, ``--figure``, ``--page``); ``python -m
    sb3_demaddpg.experiments.suites tasks report`` is the suite's.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    return report_main(write, Path("results/tasks_learning"), __doc__ or "", argv)


if __name__ == "__main__":
    main()

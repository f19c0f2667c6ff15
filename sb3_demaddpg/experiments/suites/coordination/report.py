"""
The coordination suite's tables: each tuning candidate on each tuning task at its last evaluation, then the grid.

The grid's tables (one per task, the finished runs of seeds 700-704) evaluate, as the tasks suite's page does
(:mod:`~sb3_demaddpg.experiments.suites.tasks.report`), the references on the test episodes (100 from ``EVAL_SEED``,
the test env; ``<out>/reference_episodes.csv``) and every finished run's final model on the same episodes
(``<out>/final_episodes.csv``, for the gap to the planner). Beside the new rows stands the published grid's
DE-MADDPG (eq. 15's sum, seeds 500-504, read from :data:`PUBLISHED`), whose runs are not trained again. The targets
follow the tables, as measured.

Usage::

    python -m sb3_demaddpg.experiments.suites coordination report
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pandas as pd

from sb3_demaddpg.experiments.reporting.figures import Curve, Panel, plot_curves
from sb3_demaddpg.experiments.reporting.stats import welch_interval
from sb3_demaddpg.experiments.run.readers import find_runs, read_evaluations
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.coordination.suite import SUITE, TASKS, chosen_candidate
from sb3_demaddpg.experiments.suites.suite import Suite
from sb3_demaddpg.experiments.suites.tasks import report as tasks_report
from sb3_demaddpg.experiments.suites.tasks.report import met

PUBLISHED = Path("results/tasks_learning")
"""The tasks suite's folder: its grid's DE-MADDPG and shared PPO on seeds 500-504, their final episodes and references."""


def tuning_scores(out: Path, suite: Suite = SUITE) -> dict[str, dict[str, tuple[float, dict[str, float]]]]:
    """
    Each finished tuning run's score and last evaluation: ``scores[candidate][task]``.

    :param out: the suite's folder
    :param suite: the suite (the coordination suite, or one with its tasks made smaller)
    """
    scores: dict[str, dict[str, tuple[float, dict[str, float]]]] = {}
    for spec in suite.tuning_specs():
        run_dir = out / "runs" / spec.name
        state = run_dir / "state.json"
        if not state.exists() or not json.loads(state.read_text()).get("finished"):
            continue
        task = suite._task_of(spec)
        candidate = spec.label.removeprefix(f"tune-{task}-").replace("+", ",")
        scores.setdefault(candidate, {})[task] = suite.score(run_dir)
    return scores


def table(out: Path, suite: Suite = SUITE) -> str:
    """
    The markdown table of the tuning runs under ``out``, and the chosen candidate once every one has finished.

    :param out: the suite's folder
    :param suite: the suite (the coordination suite, or one with its tasks made smaller)
    """
    scores = tuning_scores(out, suite)
    rows = [
        "| candidate | changes from the base | task | success | steps to connect | score | wall (s) |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    candidates = suite.candidates["demaddpg"]
    for name in candidates:
        changes = ", ".join(f"{k}={v}" for k, v in candidates[name].items()) or "(the base)"
        for task in suite.tuning_tasks:
            if task not in scores.get(name, {}):
                rows.append(f"| {name} | {changes} | {task} | not finished | | | |")
                continue
            value, last = scores[name][task]
            steps = last.get("mean_steps_to_connect", math.nan)
            rows.append(
                f"| {name} | {changes} | {task} | {last['success_rate']:.2f} | {'-' if math.isnan(steps) else f'{steps:.1f}'} "
                f"| {value:.3f} | {last.get('wall_time_s', math.nan):.0f} |"
            )
    values = {name: {task: v for task, (v, _) in by_task.items()} for name, by_task in scores.items()}
    if all(set(values.get(name, {})) >= set(TASKS) for name in candidates):
        rows.append(f"\nChosen for every task (best mean score over {', '.join(TASKS)}): `{chosen_candidate(values)}`")
    return "\n".join(rows)


def grid_runs(out: Path, suite: Suite = SUITE) -> list[tuple[RunSpec, Path]]:
    """
    The grid's finished runs under ``<out>/runs`` (the tuning runs left out).

    :param out: the suite's folder
    :param suite: the suite (the coordination suite, or one with its tasks made smaller)
    """
    labels = set(suite.tasks) | {f"{task}-demo" for task in suite.tasks}
    runs = []
    for spec, run_dir in find_runs(out / "runs"):
        state = run_dir / "state.json"
        if spec.label in labels and state.is_file() and json.loads(state.read_text()).get("finished"):
            runs.append((spec, run_dir))
    return runs


def _seeds_row(name: str, key: str, label: str, algo: str, frames: tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]) -> Any:
    """A learner's row on one label (None without a finished run), its per-seed figures kept as ``_seeds``."""
    evaluations, finals, planner = frames
    seeds = tasks_report.seed_figures(label, algo, evaluations, finals, planner)
    if seeds.empty:
        return None
    return {**tasks_report.learner_row(name, key, seeds, tasks_report.episodes_of(finals, label, algo)), "_seeds": seeds}


def _published(published: Path) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame] | None:
    """The published grid's evaluations, final episodes and references, or None where they are not there."""
    if not (published / "final_episodes.csv").is_file():
        return None
    evaluations = read_evaluations(published / "runs")
    return evaluations, pd.read_csv(published / "final_episodes.csv"), pd.read_csv(published / "reference_episodes.csv")


def _curve(name: str, evaluations: pd.DataFrame, label: str, algo: str) -> Curve | None:
    """Test success against env steps of one row's runs (None without one)."""
    runs = evaluations[(evaluations["label"] == label) & (evaluations["algo"] == algo)]
    values = runs[["steps", "seed", "success_rate"]].rename(columns={"success_rate": "value"})
    return Curve(name, values) if len(runs) else None


def grid_tables(
    out: Path, suite: Suite = SUITE, published: Path = PUBLISHED, figure: Path | None = None
) -> tuple[str, dict[str, dict[str, dict[str, Any]]]]:
    """
    The grid's tables, one per task, and their rows by key (``published``, ``demaddpg``, ``demo``, ``ppo`` and the
    references); empty where no grid run has finished.

    :param out: the suite's folder
    :param suite: the suite (the coordination suite, or one with its tasks made smaller)
    :param published: the tasks suite's folder (its grid's rows stand beside the new ones)
    :param figure: where test success against env steps goes, a panel per task (None: no figure)
    """
    runs = grid_runs(out, suite)
    if not runs:
        return "", {}
    done = {(spec.label, spec.algo, spec.seed) for spec, _ in runs}
    evaluations = read_evaluations(out / "runs")
    keep = [key in done for key in evaluations[["label", "algo", "seed"]].itertuples(index=False, name=None)]
    evaluations = evaluations[keep]
    test_kwargs = {spec.label.removesuffix("-demo"): spec.test_env_kwargs for spec, _ in runs}
    tasks = [task for task in suite.tasks if task in test_kwargs]
    references = tasks_report.reference_episodes(out, tasks, suite.eval_episodes, test_kwargs=test_kwargs.__getitem__)
    finals = tasks_report.final_episodes(out, runs)
    before = _published(published)
    choice = suite.best_candidates(out)[tasks[0]]["demaddpg"]
    sections, rows_by_task, panels = [], {}, []
    for task in tasks:
        planner = tasks_report.episodes_of(references, task, "planner")
        new = (evaluations, finals, planner)
        # (name, key, label, algo, frames) of each learner's row
        learners = [
            (f"DE-MADDPG, {choice} (seeds 700-704)", "demaddpg", task, "demaddpg", new),
            (f"DE-MADDPG, {choice}, with the planner's demonstrations", "demo", f"{task}-demo", "demaddpg", new),
            ("shared PPO (seeds 700-704)", "ppo", task, "ppo", new),
        ]
        if before is not None and task in tasks_report.tasks_grid.GRID_TASKS:
            old = (before[0], before[1], tasks_report.episodes_of(before[2], task, "planner"))
            learners.insert(0, ("DE-MADDPG, eq. 15's sum (published grid, seeds 500-504)", "published", task, "demaddpg", old))
        rows = [_seeds_row(*learner) for learner in learners]
        found = [row for row in rows if row is not None] + tasks_report.reference_rows(task, references)
        rows_by_task[task] = {row["_algo"]: row for row in found}
        sections.append(f"### {suite.tasks[task].title}\n\n{tasks_report.table(found)}")
        short = {"published": "DE-MADDPG, sum (500-504)", "demaddpg": f"DE-MADDPG, {choice}", "demo": "with the planner",
                 "ppo": "shared PPO"}  # fmt: skip
        curves = [_curve(short[key], frames[0], label, algo) for _, key, label, algo, frames in learners]
        level = pd.DataFrame({"steps": 0, "value": planner["success"].to_numpy(float)})
        level_curve = Curve("planner", level, {"ls": ":", "color": "grey"}, level=True)
        panels.append(Panel(suite.tasks[task].title, [c for c in curves if c is not None] + [level_curve]))
    if figure is not None:
        plot_curves(panels, figure, "test success rate (100 episodes)", clip=(0.0, 1.0), columns=2)
    return "\n\n".join(sections), rows_by_task


def _figure(row: dict[str, Any] | None, key: str, digits: int) -> str:
    return "-" if row is None else f"{float(row['_seeds'][key].mean()):.{digits}f}"


def targets(rows: dict[str, dict[str, dict[str, Any]]], any_n: dict[str, Any] | None) -> str:
    """
    The issue's targets as measured on the grid's seeds: one markdown table row each.

    :param rows: :func:`grid_tables`' rows
    :param any_n: ``summary.json`` of the any-n hold model (``benchmarks/any_n.py``), where it ran
    """
    lines = ["| target | measured | |", "|---|---|---|"]

    def get(task: str, key: str) -> dict[str, Any] | None:
        return rows.get(task, {}).get(key)

    hold, ppo = get("hold", "demaddpg"), get("hold", "ppo")
    ok = None if hold is None else hold["_success"] >= 0.95
    lines.append(f"| hold, pure RL: mean test success >= 0.95 | {_figure(hold, 'success', 3)} | {met(ok)} |")
    diff = None if hold is None or ppo is None else welch_interval(hold["_seeds"]["success"], ppo["_seeds"]["success"])
    ok = None if diff is None or math.isnan(diff.high) else diff.high >= 0
    lines.append(f"| hold: Welch 95% interval of DE-MADDPG minus shared PPO not below 0 | {_difference(diff)} | {met(ok)} |")
    for key, bound, what in (("demaddpg", 1.5, "pure RL"), ("demo", 1.2, "with demonstrations")):
        row = get("all", key)
        ok = None if row is None else row["_success"] >= 0.99 and float(row["_seeds"]["gap"].mean()) <= bound
        lines.append(
            f"| all-UAVs test id, {what}: success >= 0.99 and gap to the planner <= {bound} | "
            f"{_figure(row, 'success', 3)} / {_figure(row, 'gap', 2)} | {met(ok)} |"
        )
    v0 = get("v0", "demaddpg")
    ok = None if v0 is None else float(v0["_seeds"]["success"].min()) == 1.0
    lines.append(f"| UAVCluster-v0: success 1.00 on every seed | lowest {_figure_min(v0)} | {met(ok)} |")
    jam, before = get("jam", "demaddpg"), get("jam", "published")
    ok = None if jam is None else jam["_success"] >= 0.90 and float(jam["_seeds"]["gap"].mean()) <= 1.10
    lines.append(
        f"| jamming: mean success >= 0.90 and gap <= 1.10 | {_figure(jam, 'success', 3)} / {_figure(jam, 'gap', 2)} | "
        f"{met(ok)} |"
    )
    diff = None if jam is None or before is None else welch_interval(jam["_seeds"]["success"], before["_seeds"]["success"])
    ok = None if diff is None or math.isnan(diff.high) else diff.high > -0.05
    lines.append(f"| jamming: Welch 95% interval of new minus the published grid reaches above -0.05 | {_difference(diff)} | "
                 f"{met(ok)} |")  # fmt: skip
    if any_n is None:
        lines.append(f"| any-n hold model (n = 4 to 64): >= 0.95 at every n, 3 seeds | - | {met(None)} |")
    else:
        worst_n, worst = min(((int(n), v["success"]) for n, v in any_n["n"].items()), key=lambda item: item[1])
        ok = worst >= 0.95 and len(any_n["seeds"]) >= 3
        lines.append(
            f"| any-n hold model (n = 4 to 64): >= 0.95 at every n, 3 seeds | lowest {worst:.3f} (n = {worst_n}, "
            f"{len(any_n['seeds'])} seeds) | {met(ok)} |"
        )
    return "\n".join(lines)


def differences(rows: dict[str, dict[str, dict[str, Any]]]) -> str:
    """
    Differences of final success beside the targets: Welch's 95% intervals over seeds of each new row against the
    published grid's DE-MADDPG and against shared PPO, where both rows are there.

    :param rows: :func:`grid_tables`' rows
    """
    lines = ["| task | difference of final success | Welch's 95% interval |", "|---|---|---|"]
    names = {"demaddpg": "DE-MADDPG, the choice", "demo": "with the planner's demonstrations", "ppo": "shared PPO",
             "published": "the published grid's DE-MADDPG (eq. 15's sum)"}  # fmt: skip
    pairs = (("demaddpg", "published"), ("demo", "published"), ("demo", "demaddpg"), ("demo", "ppo"), ("demaddpg", "ppo"))
    for task, by_key in rows.items():
        for first, second in pairs:
            if first in by_key and second in by_key:
                diff = welch_interval(by_key[first]["_seeds"]["success"], by_key[second]["_seeds"]["success"])
                lines.append(f"| {task} | {names[first]} minus {names[second]} | {_difference(diff)} |")
    return "\n".join(lines)


def _figure_min(row: dict[str, Any] | None) -> str:
    return "-" if row is None else f"{float(row['_seeds']['success'].min()):.3f}"


def _difference(diff: Any) -> str:
    if diff is None or math.isnan(diff.mean):
        return "-"
    return f"{diff.mean:+.3f} [{diff.low:+.3f}, {diff.high:+.3f}]"


def write(out: Path, figure: Path | None = None, page: Path | None = None) -> str:
    """
    The coordination suite's report stage: the tuning table, then the grid's tables and the targets
    (``<out>/tables.md``).

    :param out: the suite's folder
    :param figure: the grid's curves (default: ``<out>/curves.png``)
    :param page: unused (its rows go to docs/TASKS_RESULTS.md's notes)
    """
    text = table(out)
    grid, rows = grid_tables(out, figure=out / "curves.png" if figure is None else figure)
    if grid:
        summary = out / "any_n" / "hold" / "summary.json"
        any_n = json.loads(summary.read_text()) if summary.is_file() else None
        planned = len(SUITE.grid_specs(SUITE.best_candidates(out)))
        done = f"{len(grid_runs(out))} of its {planned} runs finished; the tables and targets are of those"
        text += f"\n\n## The grid (seeds 700-704)\n\n{done}.\n\n{grid}\n\n### Targets\n\n{targets(rows, any_n)}"
        text += f"\n\n### Differences\n\n{differences(rows)}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "tables.md").write_text(text + "\n")
    return text

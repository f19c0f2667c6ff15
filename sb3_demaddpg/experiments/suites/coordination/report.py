"""The coordination suite's tables: each tuning candidate on each tuning task at its last evaluation."""

from __future__ import annotations

import json
import math
from pathlib import Path

from sb3_demaddpg.experiments.suites.coordination.suite import SUITE, TASKS, chosen_candidate
from sb3_demaddpg.experiments.suites.suite import Suite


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


def write(out: Path, figure: Path | None = None, page: Path | None = None) -> str:
    """
    The coordination suite's report stage: the tuning table (``<out>/tables.md``).

    :param out: the suite's folder
    :param figure: unused
    :param page: unused (its rows go to docs/TASKS_RESULTS.md's notes)
    """
    text = table(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "tables.md").write_text(text + "\n")
    return text

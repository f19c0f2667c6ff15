"""The sweep's table: each candidate of each algorithm at its last evaluation, and its lowest success late in training."""

from __future__ import annotations

import json
import math
from pathlib import Path

from sb3_demaddpg.experiments.run.files import read_rows
from sb3_demaddpg.experiments.suites.sweep.suite import CANDIDATES, SUITE

HOLD_FROM = 100_000
"""Env steps from which the lowest success rate of a run counts (whether a candidate keeps what it learned)."""


def table(out: Path, algo: str, hold_from: int = HOLD_FROM) -> str:
    """
    The markdown table of ``algo``'s finished candidates under ``out`` (its tuning runs' folders).

    :param out: the suite's folder
    :param algo: ``"demaddpg"`` or ``"maddpg"``
    :param hold_from: env steps from which the lowest success counts
    """
    rows = [
        f"| candidate | changes from the base | success | steps to connect | lowest success from {hold_from:,} | wall (s) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for state in sorted((out / "runs" / algo).glob("tune-*/*/seed*/state.json")):
        evaluations = read_rows(state.parent / "evaluations.csv")
        if not json.loads(state.read_text()).get("finished") or not evaluations:
            continue
        name = state.parents[2].name.removeprefix("tune-").replace("+", ",")
        last = evaluations[-1]
        late = [float(row["success_rate"]) for row in evaluations if int(row["steps"]) >= hold_from]
        steps = float(last["mean_steps_to_connect"])
        changes = ", ".join(f"{k}={v}" for k, v in CANDIDATES[name].items()) or "(the base)"
        rows.append(
            f"| {name} | {changes} | {float(last['success_rate']):.2f} | {'-' if math.isnan(steps) else f'{steps:.1f}'} | "
            f"{min(late) if late else math.nan:.2f} | {float(last['wall_time_s']):.0f} |"
        )
    return "\n".join(rows)


def write(out: Path, figure: Path | None = None, page: Path | None = None) -> str:
    """
    The sweep suite's report stage: each algorithm's table (``<out>/tables.md``).

    :param out: the suite's folder
    :param figure: unused (the sweep draws no figure)
    :param page: unused (the sweep has no results page of its own)
    """
    text = "\n".join(f"\n### {algo}\n\n{table(out, algo)}" for algo in SUITE.learners)
    out.mkdir(parents=True, exist_ok=True)
    (out / "tables.md").write_text(text + "\n")
    return text

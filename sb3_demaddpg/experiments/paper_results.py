"""docs/RESULTS.md from the paper grid's report, keeping its hand-written notes."""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_demaddpg.experiments import figures
from sb3_demaddpg.experiments.figures import method_name
from sb3_demaddpg.experiments.runner import EVAL_SEED

if TYPE_CHECKING:
    import pandas as pd
from sb3_demaddpg.experiments.paper_grid import DEFAULT_ALGOS, GRID_LOG_COLUMNS
from sb3_demaddpg.experiments.paper_report import FIGURES

NOTES_BEGIN = "<!-- BEGIN HAND-WRITTEN NOTES: kept when this file is regenerated -->"
NOTES_END = "<!-- END HAND-WRITTEN NOTES -->"
NOTES_PLACEHOLDER = (
    "_To be written: where these results differ from the paper's (section 5.3, Figs. 6-12) and why we think so._"
)


def _ci(mean: float, low: float, high: float, digits: int) -> str:
    if not math.isfinite(mean):
        return "n/a"
    if not (math.isfinite(low) and math.isfinite(high)):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def markdown_summary(summary: pd.DataFrame) -> str:
    """
    ``summary.csv`` as a markdown table.

    :param summary: :func:`figures.summary_table`'s output
    """
    lines = [
        "| method | n | env steps | seeds | success rate | steps to connect | exceed rate | median wall time (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def order(row: dict[str, Any]) -> tuple[Any, ...]:
        algo = DEFAULT_ALGOS.index(row["algo"]) if row["algo"] in DEFAULT_ALGOS else len(DEFAULT_ALGOS)
        return (row["n_uavs"], row["connectivity"] != "connected", row["label"] == "paper", algo, row["algo"], row["label"])

    for r in sorted(summary.to_dict("records"), key=order):
        wall = "-" if int(r["steps"]) == 0 else f"{r['wall_time_s_median']:.0f}"
        steps_seeds = int(r["n_seeds_with_success"])
        steps_note = "" if steps_seeds == int(r["n_seeds"]) else f" ({steps_seeds} seeds)"
        lines.append(
            f"| {method_name(r['algo'], r['label'], r['connectivity'])} | {r['n_uavs']} | {int(r['steps']):,} | "
            f"{r['n_seeds']} | "
            f"{_ci(r['success_rate_mean'], r['success_rate_ci_low'], r['success_rate_ci_high'], 3)} | "
            f"{_ci(r['mean_steps_to_connect_mean'], r['mean_steps_to_connect_ci_low'], r['mean_steps_to_connect_ci_high'], 1)}"
            f"{steps_note} | {_ci(r['exceed_rate_mean'], r['exceed_rate_ci_low'], r['exceed_rate_ci_high'], 3)} | {wall} |"
        )
    return "\n".join(lines)


def _read_notes(path: Path) -> str:
    if not path.is_file():
        return NOTES_PLACEHOLDER
    match = re.search(re.escape(NOTES_BEGIN) + r"\n?(.*?)\n?" + re.escape(NOTES_END), path.read_text(), flags=re.S)
    return match.group(1).strip("\n") if match else NOTES_PLACEHOLDER


def write_results_md(out_dir: str | Path, path: str | Path = "docs/RESULTS.md") -> Path:
    """
    Write ``path`` from the CSVs and figures in ``out_dir``: how they were made (commands, hyperparameters, wall
    time), the summary table with 95% confidence intervals, the figures; the text between :data:`NOTES_BEGIN` and
    :data:`NOTES_END` of an existing file is kept.

    :param out_dir: the paper pipeline's output folder
    :param path: the markdown file
    """
    import pandas as pd

    out = Path(out_dir)
    target = Path(path)
    for name in ("summary.csv", "settings.json"):
        if not (out / name).is_file():
            raise FileNotFoundError(f"{out / name} not found: run python -m sb3_demaddpg.experiments.paper first")
    summary = pd.read_csv(out / "summary.csv")
    settings = json.loads((out / "settings.json").read_text())
    log = pd.read_csv(out / "grid_log.csv") if (out / "grid_log.csv").is_file() else pd.DataFrame()
    log = log.reindex(columns=list(GRID_LOG_COLUMNS))
    evaluations = pd.read_csv(out / "evaluations.csv") if (out / "evaluations.csv").is_file() else pd.DataFrame()
    grid = json.loads((out / "grid.json").read_text()) if (out / "grid.json").is_file() else {}
    episodes = int(grid.get("eval_episodes", 100))
    interval = f"{int(grid['eval_interval']):,}" if "eval_interval" in grid else "?"
    notes = _read_notes(target)
    rel = Path(os.path.relpath(out.resolve(), target.resolve().parent))

    total = float(log["elapsed_s"].sum()) if len(log) else 0.0
    finals = figures.final_evaluations(evaluations) if not evaluations.empty else evaluations
    run_wall = float(finals["wall_time_s"].sum()) if not finals.empty else 0.0
    trained = finals[finals["steps"] > 0] if not finals.empty else finals
    budget = int(trained["steps"].max()) if not trained.empty else 0
    seeds = sorted(int(s) for s in evaluations["seed"].unique()) if not evaluations.empty else []
    workers = (
        ", ".join(sorted({f"{w} worker(s) on {c} CPU cores" for w, c in zip(log["workers"], log["cpus"]) if pd.notna(w)}))
        or "-"
    )

    lines = [
        "# Results: DE-MADDPG vs MADDPG on the UAV cluster (the paper's section 5.3)",
        "",
        f"<!-- Generated by sb3_demaddpg.experiments.paper_results.write_results_md from {rel.as_posix()}/; "
        "regenerate with the command below plus --report-only. Edit only the notes block at the end. -->",
        "",
        "## How these numbers were made",
        "",
        f"- Every run trains for {budget:,} env steps (one env step moves every UAV of one cluster once; SB3's "
        f"`num_timesteps`), and is evaluated every {interval} env steps on {episodes} test episodes of the test env "
        f'(`boundary="fail"`, seeds {EVAL_SEED:,} to {EVAL_SEED + episodes - 1:,}, never used in training), with the '
        "policy fixed and deterministic, by `uav_cluster.evaluate_cluster`. Scripted controllers are evaluated once.",
        f"- Seeds: {', '.join(map(str, seeds)) or '-'}, the same for every method.",
        "- Intervals: 95% Student t-intervals over seeds, mean +- t(0.975, k-1) s / sqrt(k) of the final evaluations "
        "(k seeds). Steps to connect averages the seeds with at least one successful test episode. A cell without an "
        "interval has one seed.",
        f"- Wall time: the grid took {total / 3600:.2f} h over {len(log)} invocation(s) ({workers}); its runs' own "
        f"wall times add up to {run_wall / 3600:.2f} h (the median per run is in the table).",
        "",
        "Commands (each invocation of the grid, in order; a rerun resumes):",
        "",
        "```bash",
        *[str(c) for c in log["command"]],
        "```",
        "",
        "Hyperparameters of each method (`settings.json`):",
        "",
        "| method | source | settings |",
        "|---|---|---|",
    ]
    for name, entry in settings.items():
        algo, label = name.split("/", 1)
        values = {**entry["hyperparams"], **entry["env_kwargs"]}
        text = ", ".join(f"`{k}={v!r}`" for k, v in sorted(values.items())) or "(defaults)"
        lines.append(f"| {method_name(algo, label)} | {entry['source']} | n_envs={entry['n_envs']}; {text} |")
    lines += ["", "## Final evaluation", "", markdown_summary(summary), "", "## Figures", ""]
    for fig, caption, _ in FIGURES:
        if (out / fig).is_file():
            lines += [f"### {caption}", "", f"![{caption}]({(rel / fig).as_posix()})", ""]
    lines += ["## Notes", "", NOTES_BEGIN, notes, NOTES_END, ""]
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text("\n".join(lines))
    return target

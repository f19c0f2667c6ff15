"""docs/RESULTS.md from the paper grid's report: the generated text between the page's markers, the hand-written notes
outside them kept (:func:`~sb3_demaddpg.experiments.reporting.pages.write_page`)."""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_demaddpg.experiments.reporting import figures
from sb3_demaddpg.experiments.reporting.figures import method_name
from sb3_demaddpg.experiments.reporting.pages import write_page
from sb3_demaddpg.experiments.run.runner import EVAL_SEED

if TYPE_CHECKING:
    import pandas as pd
from sb3_demaddpg.experiments.suites.paper.report import FIGURES
from sb3_demaddpg.experiments.suites.paper.suite import DEFAULT_ALGOS, GRID_LOG_COLUMNS

BEGIN, END = "<!-- paper_results: begin -->", "<!-- paper_results: end -->"
TITLE = "# Results: DE-MADDPG vs MADDPG on the UAV cluster (the paper's section 5.3)"
NOTES_BEGIN = "<!-- BEGIN HAND-WRITTEN NOTES: kept when this file is regenerated -->"
NOTES_END = "<!-- END HAND-WRITTEN NOTES -->"
"""The notes block of the page's earlier layout (everything else generated), read once when the page moves to the
markers."""
NOTES_PLACEHOLDER = (
    "_To be written: where these results differ from the paper's (section 5.3, Figs. 6-12) and why we think so._"
)


def _ci(mean: float, low: float, high: float, digits: int) -> str:
    if not math.isfinite(mean):
        return "n/a"
    if not (math.isfinite(low) and math.isfinite(high)):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def optimality_gaps(evaluations: pd.DataFrame, planner: pd.DataFrame, episodes: int) -> dict[tuple[Any, ...], str]:
    """
    Each method's optimality gap on the paper's task, as a table cell, keyed by (algo, label, n_uavs, connectivity).

    A seed's gap is its mean steps to connect divided by the planner's mean on the same test episodes (discrete
    moves; ``planner``: :mod:`~sb3_demaddpg.experiments.reporting.optimality`'s ``episodes.csv``); the cell is the mean and
    95% t-interval over the seeds that connected. Where every seed connected every episode that the planner did,
    this is the ratio over the episodes where both connect, exactly; otherwise (marked ~) the method's mean is
    over its own successful episodes, which the stored means allow. Bi-connected targets have no planner (-).
    """
    from sb3_demaddpg.experiments.reporting.optimality import planner_steps
    from sb3_demaddpg.experiments.reporting.stats import t_interval

    cells: dict[tuple[Any, ...], str] = {}
    for key, group in figures.final_evaluations(evaluations).groupby(figures.GROUP, sort=True):
        row = dict(zip(figures.GROUP, key))
        if row["connectivity"] != "connected":
            continue
        try:
            steps = planner_steps(planner, int(row["n_uavs"]), "discrete", episodes)
        except KeyError:
            continue
        connected = group[group["success_rate"] > 0]
        if connected.empty:
            cells[key] = "n/a"
            continue
        ratios = connected["mean_steps_to_connect"] / steps[steps > 0].mean()
        exact = bool((group["success_rate"] == 1.0).all() and (steps > 0).all())
        cells[key] = ("" if exact else "~") + _ci(*t_interval(ratios)[:3], 2)
    return cells


def markdown_summary(summary: pd.DataFrame, gaps: dict[tuple[Any, ...], str] | None = None) -> str:
    """
    ``summary.csv`` as a markdown table.

    :param summary: :func:`figures.summary_table`'s output
    :param gaps: :func:`optimality_gaps`'s cells: a column of them where given
    """
    gap_head, gap_rule = (" optimality gap |", "---|") if gaps is not None else ("", "")
    lines = [
        "| method | n | env steps | seeds | success rate | steps to connect |"
        + gap_head
        + " exceed rate | median wall time (s) |",
        "|---|---|---|---|---|---|" + gap_rule + "---|---|",
    ]

    def order(row: dict[str, Any]) -> tuple[Any, ...]:
        algo = DEFAULT_ALGOS.index(row["algo"]) if row["algo"] in DEFAULT_ALGOS else len(DEFAULT_ALGOS)
        return (row["n_uavs"], row["connectivity"] != "connected", row["label"] == "paper", algo, row["algo"], row["label"])

    for r in sorted(summary.to_dict("records"), key=order):
        wall = "-" if int(r["steps"]) == 0 else f"{r['wall_time_s_median']:.0f}"
        steps_seeds = int(r["n_seeds_with_success"])
        steps_note = "" if steps_seeds == int(r["n_seeds"]) else f" ({steps_seeds} seeds)"
        gap = "" if gaps is None else f" {gaps.get(tuple(r[k] for k in figures.GROUP), '-')} |"
        lines.append(
            f"| {method_name(r['algo'], r['label'], r['connectivity'])} | {r['n_uavs']} | {int(r['steps']):,} | "
            f"{r['n_seeds']} | "
            f"{_ci(r['success_rate_mean'], r['success_rate_ci_low'], r['success_rate_ci_high'], 3)} | "
            f"{_ci(r['mean_steps_to_connect_mean'], r['mean_steps_to_connect_ci_low'], r['mean_steps_to_connect_ci_high'], 1)}"
            f"{steps_note} |{gap} {_ci(r['exceed_rate_mean'], r['exceed_rate_ci_low'], r['exceed_rate_ci_high'], 3)} | "
            f"{wall} |"
        )
    return "\n".join(lines)


def _gap_bullet(planner: pd.DataFrame | None, episodes: int, planner_path: Path, target: Path) -> list[str]:
    if planner is None:
        return []
    from sb3_demaddpg.experiments.reporting.optimality import planner_steps

    means = []
    for n in sorted(planner["n_uavs"].unique()):
        try:
            steps = planner_steps(planner, int(n), "discrete", episodes)
        except KeyError:
            continue
        means.append(f"{steps[steps > 0].mean():.2f} (n = {n})")
    rel = Path(os.path.relpath(planner_path.resolve(), target.resolve().parent)).as_posix()
    return [
        "- Optimality gap: steps to connect divided by those of `uav_cluster.CentralPlanner`, a centralised planner "
        "with full information, on the same test episodes (discrete moves), mean and 95% t-interval over seeds. The "
        f"planner's mean steps to connect on them: {', '.join(means)} ([{rel}]({rel}), written by "
        "`python -m sb3_demaddpg.experiments.optimality`). A gap without ~ is the ratio over the episodes where both "
        "connect, exactly (every seed connected every episode); with ~ the method's mean is over its own successful "
        "episodes, as the stored means allow.",
    ]


def _read_notes(path: Path) -> str:
    if not path.is_file():
        return NOTES_PLACEHOLDER
    match = re.search(re.escape(NOTES_BEGIN) + r"\n?(.*?)\n?" + re.escape(NOTES_END), path.read_text(), flags=re.S)
    return match.group(1).strip("\n") if match else NOTES_PLACEHOLDER


def _page_with_markers(path: Path) -> None:
    """A page of the earlier layout (generated, with a notes block at the end) moved to the markers, its notes kept."""
    if not path.is_file() or NOTES_BEGIN not in path.read_text() or BEGIN in path.read_text():
        return
    path.write_text(f"{TITLE}\n\n{BEGIN}\n{END}\n\n## Notes\n\n{_read_notes(path)}\n")


def write_results_md(
    out_dir: str | Path, path: str | Path = "docs/RESULTS.md", planner_episodes: str | Path | None = None
) -> Path:
    """
    Write ``path`` from the CSVs and figures in ``out_dir``: how they were made (commands, hyperparameters, wall
    time), the summary table with 95% confidence intervals and optimality gaps, the figures, between the page's
    markers :data:`BEGIN` and :data:`END`; the text outside them (the notes) is kept.

    :param out_dir: the paper pipeline's output folder
    :param path: the markdown file
    :param planner_episodes: the planner's steps on the test episodes (``episodes.csv`` of
        :mod:`~sb3_demaddpg.experiments.reporting.optimality`); default ``planner/episodes.csv`` beside ``out_dir``; without
        it the table has no optimality gaps
    """
    import pandas as pd

    out = Path(out_dir)
    target = Path(path)
    for name in ("summary.csv", "settings.json"):
        if not (out / name).is_file():
            raise FileNotFoundError(f"{out / name} not found: run python -m sb3_demaddpg.experiments.suites.paper.cli first")
    summary = pd.read_csv(out / "summary.csv")
    settings = json.loads((out / "settings.json").read_text())
    log = pd.read_csv(out / "grid_log.csv") if (out / "grid_log.csv").is_file() else pd.DataFrame()
    log = log.reindex(columns=list(GRID_LOG_COLUMNS))
    evaluations = pd.read_csv(out / "evaluations.csv") if (out / "evaluations.csv").is_file() else pd.DataFrame()
    grid = json.loads((out / "grid.json").read_text()) if (out / "grid.json").is_file() else {}
    episodes = int(grid.get("eval_episodes", 100))
    interval = f"{int(grid['eval_interval']):,}" if "eval_interval" in grid else "?"
    rel = Path(os.path.relpath(out.resolve(), target.resolve().parent))
    planner_path = Path(planner_episodes) if planner_episodes is not None else out.parent / "planner" / "episodes.csv"
    planner = pd.read_csv(planner_path) if planner_path.is_file() and not evaluations.empty else None
    gaps = optimality_gaps(evaluations, planner, episodes) if planner is not None else None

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
        f"<!-- Generated by sb3_demaddpg.experiments.paper_results.write_results_md from {rel.as_posix()}/; "
        "regenerate with the command below plus --report-only. Edit only outside these markers. -->",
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
        *_gap_bullet(planner, episodes, planner_path, target),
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
    lines += ["", "## Final evaluation", "", markdown_summary(summary, gaps), "", "## Figures", ""]
    for fig, caption, _ in FIGURES:
        if (out / fig).is_file():
            lines += [f"### {caption}", "", f"![{caption}]({(rel / fig).as_posix()})", ""]
    _page_with_markers(target)
    write_page(target, "\n".join(lines).rstrip("\n"), BEGIN, END, TITLE)
    if not target.read_text().rstrip("\n").endswith(END):
        return target
    target.write_text(target.read_text() + f"\n## Notes\n\n{NOTES_PLACEHOLDER}\n")  # a new page
    return target


def write(out: Path, figure: Path | None = None, page: Path | None = None) -> str:
    """
    The paper suite's report stage: the grid's CSVs and figures (:func:`~.report.write_report`), ``page`` where given
    (:func:`write_results_md`); the summary table.

    :param out: the suite's folder
    :param figure: unused (the paper's figures have their own names in ``out``)
    :param page: the results page (None: none)
    """
    import pandas as pd

    from sb3_demaddpg.experiments.suites.paper.report import write_report
    from sb3_demaddpg.experiments.suites.paper.suite import PaperGrid

    write_report(out, PaperGrid())
    if page is not None:
        write_results_md(out, page)
    return markdown_summary(pd.read_csv(out / "summary.csv"))

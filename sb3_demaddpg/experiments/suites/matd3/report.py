"""
The MATD3 suite's tables, beside the published grids' rows: the UAV tasks (beside the tasks grid, on
docs/TASKS_RESULTS.md) and MPE2 (beside the MPE2 grid, on docs/MPE2_RESULTS.md).

Every figure is a run's last evaluation (the runs' own 100 test episodes), over seeds with the 95% t-interval; a
difference is Welch's 95% interval of the new row minus the published one, and "helps" means that it excludes 0 in
the new row's favour. The published rows are read from the published grids' committed evaluations
(``results/tasks_learning``, ``results/mpe2``), not rerun, except the reruns of the suite (simple_push and the hold
task's MADDPG), which are checked against them: equal in every column but the clocks.

Usage: ``python -m sb3_demaddpg.experiments.suites matd3 report`` (writes ``results/matd3/tables.md`` and both pages).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_demaddpg.experiments.reporting.pages import write_page
from sb3_demaddpg.experiments.reporting.stats import Interval, t_interval, welch_interval
from sb3_demaddpg.experiments.run.files import read_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.matd3 import suite as matd3
from sb3_demaddpg.experiments.suites.matd3.overestimation import FILE as OVERESTIMATION
from sb3_demaddpg.experiments.suites.mpe2 import suite as mpe2_suite
from sb3_demaddpg.experiments.suites.mpe2.head_to_head import head_to_head
from sb3_demaddpg.experiments.suites.tasks import suite as tasks_suite

PAGES = {"uav": Path("docs/TASKS_RESULTS.md"), "mpe2": Path("docs/MPE2_RESULTS.md")}
MARKERS = {"uav": "matd3_tasks", "mpe2": "matd3_mpe2"}
CLOCKS = ("wall_time_s", "train_time_s")
"""The columns of ``evaluations.csv`` that a rerun may not reproduce."""
NAMES = {"matd3": "MATD3", "maddpg": "MADDPG", "demaddpg": "DE-MADDPG"}


def published_dir(spec: RunSpec) -> Path:
    """The published grid's folder of the run ``spec`` repeats or sits beside (its algorithm, label and seed there)."""
    out = tasks_suite.OUT if spec.env_id is None else mpe2_suite.OUT
    return spec.run_dir(out / "runs")


def _finished(run_dir: Path) -> bool:
    state = run_dir / "state.json"
    return state.is_file() and bool(json.loads(state.read_text()).get("finished"))


def final_value(run_dir: Path, task: str) -> float:
    """A finished run's figure at its last evaluation: the test success rate (UAV) or the learning teams' return."""
    rows = read_rows(run_dir / "evaluations.csv")
    if task in matd3.UAV_TASKS:
        return float(rows[-1]["success_rate"])
    return mpe2_suite.learning_return(rows)


def _fmt(interval: Interval, digits: int) -> str:
    if not np.isfinite(interval.mean):
        return "-"
    if not np.isfinite(interval.low):
        return f"{interval.mean:.{digits}f}"
    return f"{interval.mean:.{digits}f} [{interval.low:.{digits}f}, {interval.high:.{digits}f}]"


def _values(runs: Sequence[Path], task: str) -> list[float]:
    return [final_value(run, task) for run in runs if _finished(run)]


def comparison_rows(out: Path, task: str) -> list[list[str]]:
    """
    The rows of one task: each new method's final figure beside the published one it is measured against, and the
    difference; where the suite reran the published method, MATD3 against the reruns too (made on this machine).

    :param out: the suite's folder
    :param task: a task's short name
    """
    digits = 3 if task in matd3.UAV_TASKS else 1
    seeds = matd3.seeds_of(task)
    suite = matd3.SUITE
    # the new row's algorithm, overrides and label; the algorithm it is measured against, and whether its reruns
    pairs: list[tuple[str, dict[str, Any], str | None, str, bool]] = [("matd3", {}, None, "maddpg", False)]
    if (task, "maddpg") in matd3.RERUNS:
        pairs.append(("matd3", {}, None, "maddpg", True))
    if task in matd3.TWIN_TASKS:
        pairs.append(("demaddpg", matd3.TWIN_GLOBAL, f"{matd3.grid_label(task)}-twin_global", "demaddpg", False))
    rows = []
    for algo, overrides, label, versus, reruns in pairs:
        new = [matd3.spec_of(suite, algo, task, seed, overrides, label).run_dir(out / "runs") for seed in seeds]
        against = [matd3.spec_of(suite, versus, task, seed, {}) for seed in seeds]
        old = [spec.run_dir(out / "runs") if reruns else published_dir(spec) for spec in against]
        mine, theirs = _values(new, task), _values(old, task)
        difference = welch_interval(mine, theirs)
        helps = "-" if not np.isfinite(difference.low) else ("yes" if difference.low > 0 else "no")
        name = NAMES[algo] + (" (twin global critics)" if overrides else "")
        reference = f"{NAMES[versus]}{' rerun here' if reruns else ''} {_fmt(t_interval(theirs), digits)}"
        rows.append(
            [suite.tasks[task].title, name, f"{len(mine)} of {len(seeds)}", _fmt(t_interval(mine), digits), reference,
             _fmt(difference, digits), helps]
        )  # fmt: skip
    return rows


def comparison_table(out: Path, tasks: Sequence[str]) -> str:
    """The comparison rows of ``tasks`` as one markdown table (:func:`comparison_rows`)."""
    header = ["task", "method", "seeds", "final", "measured against", "new minus that (Welch 95%)", "helps"]
    rows = [row for task in tasks for row in comparison_rows(out, task)]
    return _markdown(header, rows)


def rerun_table(out: Path, tasks: Sequence[str]) -> str:
    """
    Each rerun seed of ``tasks`` against the published run: equal in every column but the clocks, or the first
    evaluation that differs and the columns that do; the final figures of both, and over the seeds.
    """
    rows = []
    for task, algo in (rerun for rerun in matd3.RERUNS if rerun[0] in tasks):
        title, digits = matd3.SUITE.tasks[task].title, 3 if task in matd3.UAV_TASKS else 1
        finals: tuple[list[float], list[float]] = ([], [])
        for seed in matd3.seeds_of(task):
            spec = matd3.spec_of(matd3.SUITE, algo, task, seed, {})
            mine, theirs = spec.run_dir(out / "runs"), published_dir(spec)
            if not _finished(mine):
                rows.append([title, NAMES[algo], str(seed), "not run yet", "", ""])
                continue
            a, b = read_rows(mine / "evaluations.csv"), read_rows(theirs / "evaluations.csv")
            differing = [(x["steps"], k) for x, y in zip(a, b) for k in x if k not in CLOCKS and x[k] != y.get(k)]
            if len(a) == len(b) and not differing:
                verdict = "equal"
            else:
                first = differing[0][0] if differing else "-"
                verdict = f"differs from {first} env steps: {', '.join(sorted({k for _, k in differing})) or 'rows'}"
            finals[0].append(final_value(mine, task))
            finals[1].append(final_value(theirs, task))
            rows.append([title, NAMES[algo], str(seed), verdict, f"{finals[0][-1]:.{digits}f}", f"{finals[1][-1]:.{digits}f}"])
        if finals[0]:
            rerun, published = (_fmt(t_interval(values), digits) for values in finals)
            rows.append([title, NAMES[algo], f"{len(finals[0])} seeds", "", rerun, published])
    header = ["task", "method", "seed", "evaluations against the published run", "final, rerun", "final, published"]
    return _markdown(header, rows)


def overestimation_table(out: Path, tasks: Sequence[str]) -> str:
    """The critics' value of the start states against the return collected (``overestimation.json`` of each run)."""
    rows = []
    for task in tasks:
        groups: dict[str, list[dict[str, float]]] = {}
        the = matd3.SUITE.tasks[task]
        for path in sorted(out.glob(f"runs/*/*/*/seed*/{OVERESTIMATION}")):
            spec = RunSpec.from_dict(json.loads((path.parent / "spec.json").read_text()))
            if spec.env_id != the.env_id or spec.env_kwargs != dict(the.env_kwargs):
                continue  # another task's run
            name = NAMES[spec.algo] + (" (twin global critics)" if spec.hyperparams.get("global_critics") == "twin" else "")
            groups.setdefault(name, []).append(json.loads(path.read_text()))
        for name, figures in groups.items():
            value, ret = (t_interval([f[key] for f in figures]) for key in ("value", "return"))
            gap = t_interval([f["gap"] for f in figures])
            rows.append([matd3.SUITE.tasks[task].title, name, str(len(figures)), _fmt(value, 2), _fmt(ret, 2), _fmt(gap, 2)])
    header = ["task", "method", "runs", "critic's value of s_0", "return collected", "value minus return"]
    return _markdown(header, rows)


def head_to_head_table(out: Path) -> str:
    """simple_push with each team played by MATD3 or by MADDPG (the reruns' models): every pairing, over the seeds."""
    task = "simple_push_v3"
    specs = [matd3.spec_of(matd3.SUITE, algo, task, seed, {}) for algo in ("matd3", "maddpg") for seed in matd3.MPE2_SEEDS]
    path = head_to_head(out, specs, verbose=0)
    rows = read_rows(path)
    by_assignment: dict[tuple[str, str], list[float]] = {}
    for row in rows:
        by_assignment.setdefault((row["assignment"], row["team"]), []).append(float(row["mean_return"]))
    table = [
        [assignment, team, str(len(values)), _fmt(t_interval(values), 2)]
        for (assignment, team), values in sorted(by_assignment.items())
    ]
    text = _markdown(["assignment (who plays each team)", "team", "seeds", "team's return"], table)
    return f"{text}\n\n{_head_to_head_differences(rows)}"


def _head_to_head_differences(rows: Sequence[Mapping[str, str]]) -> str:
    """Each team's return with MATD3 playing it minus with MADDPG, against each opponent (Welch over the seeds)."""
    returns: dict[tuple[str, str, str], list[float]] = {}  # (team, its method, the other team's method)
    for row in rows:
        methods = dict(part.split("=") for part in row["assignment"].split())
        (opponent,) = [method for team, method in methods.items() if team != row["team"]]
        returns.setdefault((row["team"], row["method"], opponent), []).append(float(row["mean_return"]))
    table = []
    for team, opponent in sorted({(team, opponent) for team, _, opponent in returns}):
        difference = welch_interval(returns.get((team, "matd3", opponent), []), returns.get((team, "maddpg", opponent), []))
        helps = "-" if not np.isfinite(difference.low) else ("yes" if difference.low > 0 else "no")
        table.append([team, NAMES[opponent], _fmt(difference, 2), helps])
    header = ["team", "against", "its return, MATD3 playing it minus MADDPG (Welch 95%)", "helps"]
    return _markdown(header, table)


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join([*lines, *("| " + " | ".join(row) + " |" for row in rows)])


def status(out: Path) -> str:
    """How many of the suite's runs are finished."""
    specs = matd3.grid(matd3.SUITE, tuple(matd3.SUITE.tasks), {})
    done = sum(_finished(spec.run_dir(out / "runs")) for spec in specs)
    return f"{done} of {len(specs)} runs finished"


MATD3_KEYS = ", ".join(f"`{k}={v}`" for k, v in matd3.MATD3_DEFAULTS.items())
MADE_WITH = (
    "Made with `python -m sb3_demaddpg.experiments.suites matd3 grid --workers 2` and "
    "`python -m sb3_demaddpg.experiments.suites matd3 report`."
)


def uav_report(out: Path) -> str:
    """The UAV tasks' tables."""
    return (
        "## MATD3 and twin global critics (seeds 500-504)\n\n"
        f"{status(out)}. Settings: the tasks grid's `sets,tf1` for every method; MATD3's own keys {MATD3_KEYS}; "
        'DE-MADDPG with `global_critics="twin"` otherwise as in the grid. Final test success at 200,000 env steps on '
        f"the grid's test episodes. {MADE_WITH}\n\n"
        f"{comparison_table(out, matd3.UAV_TASKS)}\n\n"
        "The critics' over-estimation (`python -m sb3_demaddpg.experiments.suites.matd3.overestimation`: the critic the "
        "actors ascend, at 100 start states of the training env, against the discounted return collected from them; "
        "MADDPG's from its reruns):\n\n"
        f"{overestimation_table(out, matd3.UAV_TASKS)}\n\n"
        f"The reruns of the published grid's MADDPG:\n\n{rerun_table(out, matd3.UAV_TASKS)}"
    )


def mpe2_report(out: Path) -> str:
    """The MPE2 scenarios' tables."""
    return (
        "## MATD3 and twin global critics (seeds 801-805)\n\n"
        f"{status(out)}. Settings: `zoo_configs/mpe2/matd3.yml`, MADDPG's entry plus MATD3's own keys {MATD3_KEYS}; "
        'DE-MADDPG with `global_critics="twin"` otherwise as in the grid. The learning teams\' summed return at '
        f"300,000 env steps on the grid's test episodes (simple_push: both teams, in self-play). {MADE_WITH}\n\n"
        f"{comparison_table(out, matd3.MPE2_SCENARIOS)}\n\n"
        "simple_push head to head, MATD3 against MADDPG (the reruns' models, which the grid did not keep):\n\n"
        f"{head_to_head_table(out)}\n\n"
        f"The critics' over-estimation (as on the UAV tasks' page):\n\n{overestimation_table(out, matd3.MPE2_SCENARIOS)}\n\n"
        f"The reruns of the published grid's MADDPG:\n\n{rerun_table(out, matd3.MPE2_SCENARIOS)}"
    )


def write(out: Path, figure: Path | None = None, page: Path | None = None) -> str:
    """
    The report: ``<out>/tables.md``, and each part on its results page between the suite's markers.

    :param out: the suite's folder
    :param figure: unused (the rows sit beside the published grids' curves)
    :param page: unused (the parts go to :data:`PAGES`)
    """
    parts = {"uav": uav_report(out), "mpe2": mpe2_report(out)}
    for part, text in parts.items():
        marker = MARKERS[part]
        write_page(PAGES[part], text, f"<!-- {marker}: begin -->", f"<!-- {marker}: end -->", "# Results")
    generated = "\n\n".join(parts.values())
    (out / "tables.md").write_text(generated + "\n")
    return generated

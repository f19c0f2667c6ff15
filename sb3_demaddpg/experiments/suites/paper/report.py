"""The paper grid's report: its CSVs, and its figures, one function each, listed in :data:`FIGURES`."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from sb3_demaddpg.experiments.reporting import figures
from sb3_demaddpg.experiments.reporting.figures import Method, method_name
from sb3_demaddpg.experiments.run.algorithms import get_algorithm
from sb3_demaddpg.experiments.run.readers import read_episodes, read_evaluations
from sb3_demaddpg.experiments.run.spec import RunSpec
from uav_cluster.config import make_config

if TYPE_CHECKING:
    import pandas as pd
from sb3_demaddpg.experiments.suites.paper.fig7 import empty_track_frames, of_grid, track_frames, write_csv
from sb3_demaddpg.experiments.suites.paper.suite import TABLE2_ALGOS, PaperGrid, Variant


class _Report(NamedTuple):
    """What every figure of the report reads: the grid, its runs' tables and the methods it shows."""

    out: Path
    grid: PaperGrid
    specs: list[RunSpec]
    evaluations: pd.DataFrame
    episodes: pd.DataFrame
    curves: pd.DataFrame
    variants: list[Variant]
    trained_main: list[Variant]
    first: Variant | None  # the run of Figs. 6 and 7: DE-MADDPG's main variant (or the first trained one)

    @property
    def n0(self) -> int:
        return self.grid.variant_n


def _fig06(r: _Report) -> dict[str, Path]:
    """Fig. 6: one run's training reward (the first seed of DE-MADDPG's main variant)."""
    import pandas as pd

    columns = [*figures.GROUP, "seed", "episode", "steps", "team_return", "moving_average"]
    fig6 = pd.DataFrame(columns=columns)
    title = "Fig. 6: no trained method"
    if r.first is not None:
        seed = r.grid.seeds[0]
        method = Method(r.first.algo, r.first.label, r.n0)
        rows = r.episodes[(r.episodes["seed"] == seed)] if not r.episodes.empty else r.episodes
        rows = figures._select(rows, method) if not rows.empty else rows
        if not rows.empty:
            fig6 = figures.moving_average_rewards(rows)[columns]
        title = f"{method_name(r.first.algo, r.first.label, n_uavs=r.n0)}, seed {seed}: training reward"
    return {
        "fig06_rewards.csv": write_csv(fig6, r.out / "fig06_rewards.csv"),
        "fig06_rewards.png": figures.plot_rewards(fig6, r.out / "fig06_rewards.png", title),
    }


def _fig07(r: _Report) -> dict[str, Path]:
    """Fig. 7: tracks of a test episode from the snapshots of Fig. 6's run."""
    fig7 = empty_track_frames()
    if r.first is not None:
        first = r.first
        spec = next(
            s for s in r.specs if (s.algo, s.label, s.n_uavs, s.seed) == (first.algo, first.label, r.n0, r.grid.seeds[0])
        )
        fig7 = track_frames(r.out, spec, spec.run_dir(r.out / "runs"), r.evaluations)
    else:
        figures.plot_track_panels([], make_config(n_uavs=r.n0), r.out / "fig07_tracks.png")
    return {
        "fig07_tracks.png": r.out / "fig07_tracks.png",
        "fig07_tracks.csv": write_csv(fig7[0], r.out / "fig07_tracks.csv"),
        "fig07_track_points.csv": write_csv(fig7[1], r.out / "fig07_track_points.csv"),
    }


def _metric_figure(name: str, metric: str, ylabel: str, title: str) -> Callable[[_Report], dict[str, Path]]:
    """Figs. 8, 10, 11: every method at variant_n (main solid, Table 2 dashed, scripted dotted)."""

    def draw(r: _Report) -> dict[str, Path]:
        at_n = [Method(v.algo, v.label, r.n0) for v in r.variants if v.role in ("main", "paper")]
        at_n.sort(key=lambda m: (not get_algorithm(m.algo).trains, m.label == "paper"))

        def style(method: Method) -> dict[str, Any]:
            return {"ls": "--"} if method.label == "paper" else {}

        caption = f"{title}: n = {r.n0}, {len(r.grid.seeds)} seeds"
        return {name: figures.plot_metric(r.evaluations, at_n, metric, ylabel, r.out / name, caption, style=style)}

    return draw


def _fig09(r: _Report) -> dict[str, Path]:
    """Fig. 9: moving-average reward bands of the trained main methods."""
    methods = [Method(v.algo, v.label, r.n0) for v in r.trained_main]
    bands = figures.reward_bands(r.episodes, methods)
    title = f"Fig. 9: n = {r.n0}, mean and std over {len(r.grid.seeds)} seeds"
    return {
        "fig09_rewards.csv": write_csv(bands, r.out / "fig09_rewards.csv"),
        "fig09_rewards.png": figures.plot_reward_bands(bands, methods, r.out / "fig09_rewards.png", title),
    }


def _fig12(r: _Report) -> dict[str, Path]:
    """Fig. 12: success rate for each n (DE-MADDPG solid, MADDPG dashed, one colour per n)."""
    by_n = [Method(v.algo, v.label, n) for v in r.trained_main if v.algo in TABLE2_ALGOS for n in v.ns] or [
        Method(v.algo, v.label, n) for v in r.trained_main for n in v.ns
    ]
    colours = {n: f"C{i}" for i, n in enumerate(sorted(set(r.grid.ns)))}
    algos_by_n = sorted({m.algo for m in by_n}, key=lambda a: (a != "demaddpg", a))

    def style(method: Method) -> dict[str, Any]:
        return {"color": colours.get(method.n_uavs, "k"), "ls": "-" if method.algo == algos_by_n[0] else "--"}

    path = figures.plot_metric(
        r.evaluations,
        by_n,
        "success_rate",
        "success rate",
        r.out / "fig12_success_rate_n.png",
        f"Fig. 12: success rate for n = {', '.join(map(str, r.grid.ns))}",
        style=style,
        name=lambda m: method_name(m.algo, m.label, n_uavs=m.n_uavs),
    )
    return {"fig12_success_rate_n.png": path}


def _fig13(r: _Report) -> dict[str, Path]:
    """The bi-connected target beside the connected one."""
    methods = []
    for v in (v for v in r.variants if v.role == "biconnected"):
        main_label = v.label.removesuffix("-biconnected")
        methods += [Method(v.algo, main_label, r.n0), Method(v.algo, v.label, r.n0, "biconnected")]

    def style(method: Method) -> dict[str, Any]:
        return {"ls": "--" if method.connectivity == "biconnected" else "-"}

    path = figures.plot_metric(
        r.evaluations,
        methods,
        "success_rate",
        "success rate",
        r.out / "fig13_biconnected.png",
        f"Connected vs bi-connected target: n = {r.n0}",
        style=style,
    )
    return {"fig13_biconnected.png": path}


class Figure(NamedTuple):
    """One figure of the report: its PNG, its caption in RESULTS.md, and the function that draws it (and its CSVs)."""

    png: str
    caption: str
    draw: Callable[[_Report], dict[str, Path]]


#: The report's figures, in order: :func:`write_report` draws each, :func:`write_results_md` shows each.
FIGURES: tuple[Figure, ...] = (
    Figure("fig06_rewards.png", "Fig. 6: total reward per training episode and its 50-episode moving average", _fig06),
    Figure("fig07_tracks.png", "Fig. 7: UAV tracks of a test episode after increasing amounts of training", _fig07),
    Figure(
        "fig08_steps_to_connect.png",
        "Fig. 8: average steps of the successful test episodes",
        _metric_figure(
            "fig08_steps_to_connect.png", "mean_steps_to_connect", "steps of the successful test episodes", "Fig. 8"
        ),
    ),
    Figure("fig09_rewards.png", "Fig. 9: 50-episode average training reward, mean and std over seeds", _fig09),
    Figure(
        "fig10_exceed_rate.png",
        "Fig. 10: rate of exceeding the state space (test episodes)",
        _metric_figure("fig10_exceed_rate.png", "exceed_rate", "rate of exceeding the state space", "Fig. 10"),
    ),
    Figure(
        "fig11_success_rate.png",
        "Fig. 11: success rate (test episodes)",
        _metric_figure("fig11_success_rate.png", "success_rate", "success rate", "Fig. 11"),
    ),
    Figure("fig12_success_rate_n.png", "Fig. 12: success rate for different numbers of UAVs", _fig12),
    Figure("fig13_biconnected.png", "Bi-connected target (the paper's future work): success rate", _fig13),
)


def write_report(out_dir: str | Path, grid: PaperGrid) -> dict[str, Path]:
    """
    The grid's CSVs and figures (module docstring) from the run folders under ``<out_dir>/runs``.

    :param out_dir: the output folder
    :param grid: the grid (only its runs are reported)
    :return: the files written, by name
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = out / "runs"
    specs = grid.specs()
    evaluations = of_grid(read_evaluations(runs), specs)
    episodes = of_grid(read_episodes(runs), specs)
    written: dict[str, Path] = {}
    written["evaluations.csv"] = write_csv(evaluations, out / "evaluations.csv")
    curves = figures.aggregate_curves(evaluations)
    written["curves.csv"] = write_csv(curves, out / "curves.csv")
    written["summary.csv"] = write_csv(figures.summary_table(evaluations), out / "summary.csv")
    written.update(_write_settings(out, grid))

    variants = grid.variant_list()
    trained_main = [v for v in variants if v.role == "main" and get_algorithm(v.algo).trains]
    first = next((v for v in trained_main if v.algo == "demaddpg"), trained_main[0] if trained_main else None)
    report = _Report(out, grid, specs, evaluations, episodes, curves, variants, trained_main, first)
    for figure in FIGURES:
        written.update(figure.draw(report))
    return written


def _write_settings(out: Path, grid: PaperGrid) -> dict[str, Path]:
    """``settings.json`` (every variant's settings and their source) and ``grid.json`` (the grid itself)."""
    settings = {
        f"{v.algo}/{v.label}": {
            "role": v.role,
            "source": v.settings.source,
            "hyperparams": v.settings.hyperparams,
            "env_kwargs": v.settings.env_kwargs,
            "n_envs": v.settings.n_envs if v.settings.n_envs is not None else get_algorithm(v.algo).default_n_envs,
        }
        for v in grid.variant_list()
    }
    (out / "settings.json").write_text(json.dumps(settings, indent=2, sort_keys=True) + "\n")
    (out / "grid.json").write_text(json.dumps(dataclasses.asdict(grid), indent=2, sort_keys=True) + "\n")
    return {"settings.json": out / "settings.json", "grid.json": out / "grid.json"}

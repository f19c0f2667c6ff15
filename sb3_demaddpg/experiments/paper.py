"""
Reproduce the paper's section 5.3 (Figs. 6-12): DE-MADDPG against MADDPG at equal budgets, beside baselines.

Usage::

    python -m sb3_demaddpg.experiments.paper [--algos demaddpg maddpg ppo fly_to_navigator random]
        [--seeds 0 1 2 3 4] [--n 8 10 12] [--budget 200000] [--eval-interval 10000] [--out results/paper]
        [--workers 2] [--variants main paper biconnected] [--variant-n 8] [--zoo-dir zoo_configs]
        [--results-md docs/RESULTS.md] [--report-only]

The grid, all through the resumable runner (run it again after an interruption: finished runs are skipped,
unfinished ones resume from their checkpoint), every run with the same seeds, budget (env steps) and evaluations
(100 test episodes from seed 1,000,000 every ``--eval-interval`` env steps):

- ``main``: every algorithm at every n. DEMADDPG / MADDPG take the ``UAVCluster-v0`` entry of
  ``<zoo-dir>/<algo>.yml`` (label ``zoo``) or, if there is none, the algorithm's defaults (label ``defaults``);
  PPO is independent PPO with parameter sharing (SuperSuit over ``uav_cluster.parallel_env``, label ``defaults``);
  ``fly_to_navigator`` and ``random`` are scripted (evaluated once).
- ``paper``: DEMADDPG and MADDPG with the paper's Table 2 over their defaults (label ``paper``), at ``--variant-n``.
- ``biconnected``: DEMADDPG and MADDPG with the main settings and ``connectivity="biconnected"`` (label
  ``<main label>-biconnected``), at ``--variant-n``.

Written to ``--out`` (the runs themselves under ``<out>/runs/``):

- ``evaluations.csv``: every evaluation of every run of the grid (``RUN_COLUMNS`` + ``EVAL_COLUMNS`` of the runner);
- ``curves.csv``: per method and env step, mean and std over seeds (``figures.CURVE_COLUMNS``);
- ``summary.csv``: per method and n, the final success rate, steps to connect and exceed rate, mean and 95%
  t-interval over seeds (``figures.SUMMARY_COLUMNS``);
- ``fig06_rewards.csv`` / ``.png``: one run's team return per training episode, with its 50-episode moving average;
- ``fig07_tracks.csv`` / ``.png``: the tracks of the first test episode after increasing amounts of training
  (the model snapshots at :data:`SNAPSHOT_FRACTIONS` of the budget), the positions in ``fig07_track_points.csv``
  (the figure is drawn again from them where the snapshots are gone);
- ``fig08_steps_to_connect.png``: mean steps of the successful test episodes against training;
- ``fig09_rewards.csv`` / ``.png``: the 50-episode moving average of the training team return, mean and std over
  seeds;
- ``fig10_exceed_rate.png``, ``fig11_success_rate.png``: exceed rate and success rate against training;
- ``fig12_success_rate_n.png``: success rate against training for each n;
- ``fig13_biconnected.png``: success rate against training, connected vs bi-connected target;
- ``settings.json`` (each method's hyperparameters and their source), ``grid.json`` (the grid's flags);
- ``grid_log.csv``: each invocation: start, wall time, workers, runs trained / resumed / skipped, the command;

and ``--results-md`` (default ``docs/RESULTS.md``) from them (:func:`write_results_md`), keeping its hand-written notes.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import json
import math
import os
import re
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sb3_demaddpg.experiments import figures
from sb3_demaddpg.experiments.algorithms import get_algorithm
from sb3_demaddpg.experiments.configs import ZOO_ENV_ID, Settings, paper_settings, parse_overrides, read_zoo_settings
from sb3_demaddpg.experiments.figures import Method, method_name
from sb3_demaddpg.experiments.grid import run_grid
from sb3_demaddpg.experiments.readers import read_episodes, read_evaluations
from sb3_demaddpg.experiments.runner import EVAL_SEED
from sb3_demaddpg.experiments.spec import RunResult, RunSpec
from uav_cluster.config import ClusterConfig, make_config
from uav_cluster.evaluation import rollout_track

if TYPE_CHECKING:
    import pandas as pd

DEFAULT_ALGOS = ("demaddpg", "maddpg", "ppo", "fly_to_navigator", "random")
VARIANTS = ("main", "paper", "biconnected")
TABLE2_ALGOS = ("demaddpg", "maddpg")
"""The algorithms of the ``paper`` and ``biconnected`` variants."""
SNAPSHOT_FRACTIONS = (0.05, 0.15, 0.5, 1.0)
"""Fig. 7's model snapshots, as fractions of the budget (the paper: 500, 1,000, 3,000, 10,000 of 20,000 episodes)."""
GRID_LOG_COLUMNS = (
    "started",
    "elapsed_s",
    "workers",
    "cpus",
    "runs",
    "trained",
    "resumed",
    "skipped",
    "evaluated",
    "status",
    "command",
)
NOTES_BEGIN = "<!-- BEGIN HAND-WRITTEN NOTES: kept when this file is regenerated -->"
NOTES_END = "<!-- END HAND-WRITTEN NOTES -->"
_NOTES_PLACEHOLDER = (
    "_To be written: where these results differ from the paper's (section 5.3, Figs. 6-12) and why we think so._"
)


# ---------------------------------------------------------------------------------------------- the grid


@dataclass(frozen=True)
class Variant:
    """One (algorithm, label) of the grid with its settings and role (``main``, ``paper``, ``biconnected``)."""

    algo: str
    label: str
    role: str
    settings: Settings
    ns: tuple[int, ...]


@dataclass(frozen=True)
class PaperGrid:
    """
    The paper reproduction's runs.

    :param algos: algorithm names
    :param seeds: seeds, the same for every method
    :param ns: numbers of UAVs of the main variants
    :param budget: env steps per trained run
    :param eval_interval: env steps between evaluations
    :param variants: which of :data:`VARIANTS`
    :param variant_n: n of the ``paper`` and ``biconnected`` variants (and of Figs. 6-11)
    :param eval_episodes: test episodes per evaluation
    :param zoo_dir: the folder of the zoo YAML files
    :param env_overrides: ClusterConfig fields for every run (not ``n_uavs``: see ``ns``)
    """

    algos: tuple[str, ...] = DEFAULT_ALGOS
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    ns: tuple[int, ...] = (8, 10, 12)
    budget: int = 200_000
    eval_interval: int = 10_000
    variants: tuple[str, ...] = VARIANTS
    variant_n: int = 8
    eval_episodes: int = 100
    zoo_dir: str = "zoo_configs"
    env_overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for algo in self.algos:
            get_algorithm(algo)
        unknown = set(self.variants) - set(VARIANTS)
        if unknown:
            raise ValueError(f"variants must be among {VARIANTS}, got {sorted(unknown)}")
        for name in ("algos", "seeds", "ns", "variants"):
            if not getattr(self, name):
                raise ValueError(f"{name} must not be empty")
            if len(set(getattr(self, name))) != len(getattr(self, name)):
                raise ValueError(f"{name} has duplicates: {getattr(self, name)}")
        if "n_uavs" in self.env_overrides:
            raise ValueError("env_overrides may not set n_uavs; the grid's ns (--n) and variant_n (--variant-n) do")
        make_config(**self.env_overrides)

    def main_settings(self, algo: str) -> tuple[str, Settings]:
        """
        The label and settings of ``algo``'s main variant: the zoo entry, else the defaults.

        :param algo: algorithm name
        """
        adapter = get_algorithm(algo)
        if not adapter.trains:
            return "defaults", Settings(source="scripted controller")
        zoo = read_zoo_settings(algo, self.zoo_dir)
        if zoo is not None:
            return "zoo", zoo
        path = Path(self.zoo_dir) / f"{algo}.yml"
        why = f"no {ZOO_ENV_ID} entry in {path}" if path.is_file() else f"{path} not found"
        return "defaults", Settings(source=f"defaults of {algo} and of the runner ({why})")

    def variant_list(self) -> list[Variant]:
        """Every (algorithm, label) of the grid."""
        out = []
        for algo in self.algos:
            label, settings = self.main_settings(algo)
            if "main" in self.variants:
                out.append(Variant(algo, label, "main", settings, tuple(self.ns)))
        for algo in (a for a in self.algos if a in TABLE2_ALGOS):
            label, settings = self.main_settings(algo)
            if "paper" in self.variants:
                out.append(Variant(algo, "paper", "paper", paper_settings(), (self.variant_n,)))
            if "biconnected" in self.variants:
                bi = settings.updated({"connectivity": "biconnected"}, source=f"{settings.source}, connectivity='biconnected'")
                out.append(Variant(algo, f"{label}-biconnected", "biconnected", bi, (self.variant_n,)))
        return out

    def snapshot_steps(self) -> tuple[int, ...]:
        """Fig. 7's snapshot points: :data:`SNAPSHOT_FRACTIONS` of the budget, rounded up to evaluation points."""
        k = self.eval_interval
        return tuple(sorted({max(k, math.ceil(f * self.budget / k) * k) for f in SNAPSHOT_FRACTIONS}))

    def specs(self) -> list[RunSpec]:
        """The runs: the main comparison at ``variant_n`` first, seed by seed, then the other n, then the variants."""
        variants = self.variant_list()
        keyed: list[tuple[tuple[int, int], int, RunSpec]] = []
        for v in variants:
            trains = get_algorithm(v.algo).trains
            for n in v.ns:
                for seed in self.seeds:
                    spec = RunSpec(
                        v.algo,
                        seed=seed,
                        budget=self.budget if trains else 0,
                        eval_interval=self.eval_interval,
                        label=v.label,
                        hyperparams=v.settings.hyperparams,
                        env_kwargs={**v.settings.env_kwargs, **self.env_overrides, "n_uavs": n},
                        n_envs=v.settings.n_envs,
                        eval_episodes=self.eval_episodes,
                        snapshot_steps=self.snapshot_steps() if trains else (),
                    )
                    order = (0 if v.role == "main" and n == self.variant_n else 1 if v.role == "main" else 2, seed)
                    keyed.append((order, len(keyed), spec))
        return [spec for *_, spec in sorted(keyed, key=lambda item: (item[0], item[1]))]


# ---------------------------------------------------------------------------------------------- the report


def _key(spec: RunSpec) -> tuple[str, str, int, str, int]:
    return (spec.algo, spec.label, spec.n_uavs, spec.connectivity, spec.seed)


def _of_grid(frame: pd.DataFrame, specs: Sequence[RunSpec]) -> pd.DataFrame:
    keys = {_key(s) for s in specs}
    if frame.empty:
        return frame
    mask = [tuple(row) in keys for row in frame[["algo", "label", "n_uavs", "connectivity", "seed"]].itertuples(index=False)]
    return frame[np.asarray(mask, dtype=bool)].reset_index(drop=True)


def _write_csv(frame: pd.DataFrame, path: Path) -> Path:
    frame.to_csv(path, index=False, float_format="%.6g")
    return path


#: Fig. 7's two CSVs: one row per panel (snapshot), and the panels' tracks, one row per UAV and time step
FIG7_COLUMNS = ("algo", "label", "n_uavs", "seed", "steps", "episodes", "test_seed", "success", "length")
FIG7_POINT_COLUMNS = ("steps", "t", "uav", "x", "y", "z")


def _empty_fig7() -> tuple[pd.DataFrame, pd.DataFrame]:
    import pandas as pd

    return pd.DataFrame(columns=list(FIG7_COLUMNS)), pd.DataFrame(columns=list(FIG7_POINT_COLUMNS))


def _fig7(out: Path, spec: RunSpec, run_dir: Path, evaluations: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """
    Fig. 7 from the run's model snapshots: the first test episode of each, its outcome and its track, plotted.

    Without snapshots (a clone keeps the CSVs, not the models) the figure is drawn again from the tracks of an
    earlier report of the same run in ``fig07_tracks.csv`` / ``fig07_track_points.csv``.

    :return: the panels (:data:`FIG7_COLUMNS`) and their tracks (:data:`FIG7_POINT_COLUMNS`, metres)
    """
    snapshots = sorted((run_dir / "snapshots").glob("model_*.zip"), key=lambda p: int(p.stem.split("_")[-1]))
    frame, point_frame = _fig7_from_snapshots(spec, snapshots, evaluations) if snapshots else _fig7_from_csv(out, spec)
    panels = []
    for row in frame.itertuples():
        track = point_frame[point_frame["steps"] == row.steps].sort_values(["t", "uav"])
        outcome = f"connected in {row.length} steps" if row.success else "not connected"
        title = f"{int(row.steps):,} steps ({int(row.episodes):,} episodes)\n{outcome}"
        panels.append((title, track[["x", "y", "z"]].to_numpy().reshape(int(row.length) + 1, spec.n_uavs, 3)))
    config: ClusterConfig = make_config(**spec.test_env_kwargs)
    figures.plot_track_panels(panels, config, out / "fig07_tracks.png")
    return frame, point_frame


def _fig7_from_snapshots(spec: RunSpec, snapshots: list[Path], evaluations: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The first test episode of every model snapshot of ``spec``'s run: panels and tracks."""
    import pandas as pd

    adapter = spec.adapter
    rows, points = [], []
    run_evals = evaluations[
        (evaluations["algo"] == spec.algo) & (evaluations["label"] == spec.label) & (evaluations["seed"] == spec.seed)
    ]
    run_evals = run_evals[run_evals["n_uavs"] == spec.n_uavs]
    for path in snapshots:
        steps = int(path.stem.split("_")[-1])
        model = adapter.load_model(path, None, {**spec.hyperparams, "device": "cpu"})
        track, info = rollout_track(adapter.predictor(model, spec.n_uavs), EVAL_SEED, **spec.env_kwargs)
        at = run_evals[run_evals["steps"] == steps]
        rows.append(
            {
                "algo": spec.algo,
                "label": spec.label,
                "n_uavs": spec.n_uavs,
                "seed": spec.seed,
                "steps": steps,
                "episodes": int(at["episodes"].iloc[0]) if len(at) else -1,
                "test_seed": EVAL_SEED,
                "success": int(bool(info["is_success"])),
                "length": len(track) - 1,
            }
        )
        t, uav = np.meshgrid(np.arange(track.shape[0]), np.arange(track.shape[1]), indexing="ij")
        points.append(
            pd.DataFrame({"steps": steps, "t": t.ravel(), "uav": uav.ravel(), **dict(zip("xyz", track.reshape(-1, 3).T))})
        )
    return pd.DataFrame(rows, columns=list(FIG7_COLUMNS)), pd.concat(points, ignore_index=True)


def _fig7_from_csv(out: Path, spec: RunSpec) -> tuple[pd.DataFrame, pd.DataFrame]:
    """An earlier report's Fig. 7 of ``spec``'s run, if ``out`` has one (empty frames otherwise)."""
    import pandas as pd

    if not ((out / "fig07_tracks.csv").is_file() and (out / "fig07_track_points.csv").is_file()):
        return _empty_fig7()
    frame, point_frame = pd.read_csv(out / "fig07_tracks.csv"), pd.read_csv(out / "fig07_track_points.csv")
    if list(frame.columns) != list(FIG7_COLUMNS) or list(point_frame.columns) != list(FIG7_POINT_COLUMNS):
        return _empty_fig7()
    same_run = (frame[["algo", "label", "n_uavs", "seed"]] == [spec.algo, spec.label, spec.n_uavs, spec.seed]).all(axis=1)
    frame = frame[same_run].reset_index(drop=True)
    return frame, point_frame[point_frame["steps"].isin(frame["steps"])].reset_index(drop=True)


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
        "fig06_rewards.csv": _write_csv(fig6, r.out / "fig06_rewards.csv"),
        "fig06_rewards.png": figures.plot_rewards(fig6, r.out / "fig06_rewards.png", title),
    }


def _fig07(r: _Report) -> dict[str, Path]:
    """Fig. 7: tracks of a test episode from the snapshots of Fig. 6's run."""
    fig7 = _empty_fig7()
    if r.first is not None:
        first = r.first
        spec = next(
            s for s in r.specs if (s.algo, s.label, s.n_uavs, s.seed) == (first.algo, first.label, r.n0, r.grid.seeds[0])
        )
        fig7 = _fig7(r.out, spec, spec.run_dir(r.out / "runs"), r.evaluations)
    else:
        figures.plot_track_panels([], make_config(n_uavs=r.n0), r.out / "fig07_tracks.png")
    return {
        "fig07_tracks.png": r.out / "fig07_tracks.png",
        "fig07_tracks.csv": _write_csv(fig7[0], r.out / "fig07_tracks.csv"),
        "fig07_track_points.csv": _write_csv(fig7[1], r.out / "fig07_track_points.csv"),
    }


def _metric_figure(name: str, metric: str, ylabel: str, title: str) -> Callable[[_Report], dict[str, Path]]:
    """Figs. 8, 10, 11: every method at variant_n (main solid, Table 2 dashed, scripted dotted)."""

    def draw(r: _Report) -> dict[str, Path]:
        at_n = [Method(v.algo, v.label, r.n0) for v in r.variants if v.role in ("main", "paper")]
        at_n.sort(key=lambda m: (not get_algorithm(m.algo).trains, m.label == "paper"))

        def style(method: Method) -> dict[str, Any]:
            return {"ls": "--"} if method.label == "paper" else {}

        caption = f"{title}: n = {r.n0}, {len(r.grid.seeds)} seeds"
        return {name: figures.plot_metric(r.curves, at_n, metric, ylabel, r.out / name, caption, style=style)}

    return draw


def _fig09(r: _Report) -> dict[str, Path]:
    """Fig. 9: moving-average reward bands of the trained main methods."""
    methods = [Method(v.algo, v.label, r.n0) for v in r.trained_main]
    bands = figures.reward_bands(r.episodes, methods)
    title = f"Fig. 9: n = {r.n0}, mean and std over {len(r.grid.seeds)} seeds"
    return {
        "fig09_rewards.csv": _write_csv(bands, r.out / "fig09_rewards.csv"),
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
        r.curves,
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
        r.curves,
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
    evaluations = _of_grid(read_evaluations(runs), specs)
    episodes = _of_grid(read_episodes(runs), specs)
    written: dict[str, Path] = {}
    written["evaluations.csv"] = _write_csv(evaluations, out / "evaluations.csv")
    curves = figures.aggregate_curves(evaluations)
    written["curves.csv"] = _write_csv(curves, out / "curves.csv")
    written["summary.csv"] = _write_csv(figures.summary_table(evaluations), out / "summary.csv")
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


# ---------------------------------------------------------------------------------------------- RESULTS.md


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
        return _NOTES_PLACEHOLDER
    match = re.search(re.escape(NOTES_BEGIN) + r"\n?(.*?)\n?" + re.escape(NOTES_END), path.read_text(), flags=re.S)
    return match.group(1).strip("\n") if match else _NOTES_PLACEHOLDER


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
        f"<!-- Generated by sb3_demaddpg.experiments.paper.write_results_md from {rel.as_posix()}/; "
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


# ---------------------------------------------------------------------------------------------- command line


def _log_invocation(out: Path, started: float, results: Sequence[RunResult], command: str, workers: int, ok: bool) -> None:
    path = out / "grid_log.csv"
    old: list[dict[str, str]] = []
    if path.is_file():
        with path.open(newline="") as file:
            reader = csv.DictReader(file)
            old = list(reader) if reader.fieldnames != list(GRID_LOG_COLUMNS) else []
    rewrite = not path.is_file() or bool(old)  # a log of an older layout is rewritten in this one
    counts = {status: sum(r.status == status for r in results) for status in ("trained", "resumed", "skipped", "evaluated")}
    with path.open("w" if rewrite else "a", newline="") as file:
        writer = csv.DictWriter(
            file, fieldnames=list(GRID_LOG_COLUMNS), lineterminator="\n", restval="", extrasaction="ignore"
        )
        if rewrite:
            writer.writeheader()
            writer.writerows(old)
        writer.writerow(
            {
                "started": datetime.datetime.fromtimestamp(started).isoformat(timespec="seconds"),
                "elapsed_s": round(time.time() - started, 1),
                "workers": workers,
                "cpus": os.cpu_count(),
                "runs": len(results),
                **counts,
                "status": "ok" if ok else "failed",
                "command": command,
            }
        )


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """
    The command line (module docstring).

    :param argv: arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(
        prog="python -m sb3_demaddpg.experiments.paper",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--algos", nargs="+", default=list(DEFAULT_ALGOS), help="algorithm names")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--n", nargs="+", type=int, default=[8, 10, 12], dest="ns", help="numbers of UAVs (main variants)")
    parser.add_argument("--budget", type=int, default=200_000, help="env steps per trained run")
    parser.add_argument("--eval-interval", type=int, default=10_000, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=100, help="test episodes per evaluation")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--variant-n", type=int, default=8, help="n of the paper / biconnected variants and Figs. 6-11")
    parser.add_argument("--zoo-dir", default="zoo_configs", help="folder of <algo>.yml (rl-zoo format)")
    parser.add_argument("--env", nargs="*", default=[], metavar="KEY=VALUE", help="ClusterConfig fields for every run")
    parser.add_argument("--out", type=Path, default=Path("results/paper"))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--drop-buffers", action="store_true", help="delete the replay buffer of finished runs")
    parser.add_argument("--results-md", default="docs/RESULTS.md", help="the markdown file to write ('' for none)")
    parser.add_argument("--report-only", action="store_true", help="only write the CSVs, figures and markdown")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> dict[str, Path]:
    """
    Run the grid (resuming), then write its report.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :return: the files written, by name
    """
    args = parse_args(argv)
    grid = PaperGrid(
        algos=tuple(args.algos),
        seeds=tuple(args.seeds),
        ns=tuple(args.ns),
        budget=args.budget,
        eval_interval=args.eval_interval,
        variants=tuple(args.variants),
        variant_n=args.variant_n,
        eval_episodes=args.eval_episodes,
        zoo_dir=args.zoo_dir,
        env_overrides=parse_overrides(args.env),
    )
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    for v in grid.variant_list():
        print(f"{v.algo}/{v.label} ({v.role}): {v.settings.source}")
    if not args.report_only:
        specs = grid.specs()
        print(f"{len(specs)} runs under {out / 'runs'}, {args.workers} worker(s)", flush=True)
        started = time.time()
        raw = list(sys.argv[1:] if argv is None else argv)
        command = "python -m sb3_demaddpg.experiments.paper " + shlex.join(raw)
        results: list[RunResult] = []
        try:
            results = run_grid(specs, out / "runs", workers=args.workers, keep_buffer=not args.drop_buffers, verbose=1)
        finally:
            _log_invocation(out, started, results, command, args.workers, ok=len(results) == len(specs))
    written = write_report(out, grid)
    if args.results_md:
        written["RESULTS.md"] = write_results_md(out, args.results_md)
    import pandas as pd

    print("\n" + markdown_summary(pd.read_csv(out / "summary.csv")))
    print("\n" + "\n".join(f"  {p}" for p in written.values()))
    return written


if __name__ == "__main__":
    main()

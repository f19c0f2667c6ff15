"""Tables and figures of the experiments, from the runner's CSVs (pandas and matplotlib, imported lazily by callers).

Every x axis is env steps (one step moves every UAV of a cluster once); a secondary axis on top gives the training
episodes (finished cluster episodes, mean over seeds) of the figure's first trained method, since the number of
episodes per step depends on the policy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from sb3_demaddpg.experiments.reporting.stats import t_interval
from sb3_demaddpg.experiments.run.algorithms import ALGORITHMS
from uav_cluster.config import ClusterConfig

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

METRICS = ("success_rate", "mean_steps_to_connect", "exceed_rate", "mean_team_return")
"""The evaluation metrics that the curves and the summary aggregate over seeds."""

CURVE_COLUMNS = (
    "algo",
    "label",
    "n_uavs",
    "connectivity",
    "steps",
    "n_seeds",
    "episodes_mean",
    *(f"{m}_{s}" for m in METRICS for s in ("mean", "std")),
)
"""Columns of ``curves.csv``: the evaluations at each step, mean and std over seeds (std 0 with one seed)."""

SUMMARY_COLUMNS = (
    "algo",
    "label",
    "n_uavs",
    "connectivity",
    "steps",
    "n_seeds",
    *(f"{m}_{s}" for m in ("success_rate", "mean_steps_to_connect", "exceed_rate") for s in ("mean", "ci_low", "ci_high")),
    "n_seeds_with_success",
    "mean_team_return_mean",
    "wall_time_s_median",
    "train_time_s_median",
)
"""Columns of ``summary.csv``: the final evaluation of each run, mean and 95% t-interval over seeds."""

GROUP = ["algo", "label", "n_uavs", "connectivity"]


class Method(NamedTuple):
    """One line of a figure or table: an algorithm's variant at one n and connectivity target."""

    algo: str
    label: str
    n_uavs: int
    connectivity: str = "connected"


def method_name(algo: str, label: str, connectivity: str = "connected", n_uavs: int | None = None) -> str:
    """
    A display name: ``"DE-MADDPG (zoo)"``, ``"MADDPG (paper, biconnected)"``, ``"FlyToNavigator"``.

    :param algo: algorithm name
    :param label: variant label
    :param connectivity: the connectivity target
    :param n_uavs: added as ``", n = 8"`` when given
    """
    name = ALGORITHMS[algo].display_name if algo in ALGORITHMS else algo
    tags = [] if label in ("defaults", "default") and algo in ("fly_to_navigator", "random") else [label]
    if connectivity != "connected" and connectivity not in label:
        tags.append(connectivity)
    if n_uavs is not None:
        tags.append(f"n = {n_uavs}")
    return f"{name} ({', '.join(tags)})" if tags else name


def _select(frame: pd.DataFrame, method: Method) -> pd.DataFrame:
    mask = (
        (frame["algo"] == method.algo)
        & (frame["label"] == method.label)
        & (frame["n_uavs"] == method.n_uavs)
        & (frame["connectivity"] == method.connectivity)
    )
    return frame[mask]


# ---------------------------------------------------------------------------------------------- tables


def aggregate_curves(evaluations: pd.DataFrame) -> pd.DataFrame:
    """
    The evaluations of each method at each step over seeds (:data:`CURVE_COLUMNS`).

    :param evaluations: :func:`~sb3_demaddpg.experiments.read_evaluations`'s table
    """
    import pandas as pd

    if evaluations.empty:
        return pd.DataFrame(columns=list(CURVE_COLUMNS))
    grouped = evaluations.groupby([*GROUP, "steps"], sort=True)
    out = grouped.agg(n_seeds=("seed", "nunique"), episodes_mean=("episodes", "mean"))
    for metric in METRICS:
        out[f"{metric}_mean"] = grouped[metric].mean()
        out[f"{metric}_std"] = grouped[metric].std(ddof=0)
    return out.reset_index()[list(CURVE_COLUMNS)]


def final_evaluations(evaluations: pd.DataFrame) -> pd.DataFrame:
    """
    Each run's last evaluation if the run reached its budget (scripted runs: their one evaluation).

    :param evaluations: :func:`~sb3_demaddpg.experiments.read_evaluations`'s table
    """
    if evaluations.empty:
        return evaluations
    last = evaluations.sort_values("steps").groupby([*GROUP, "seed"], sort=False).tail(1)
    done = (last["steps"] >= last["budget"]) | (last["steps"] == 0)
    return last[done].sort_values([*GROUP, "seed"]).reset_index(drop=True)


_RANGES = {"success_rate": (0.0, 1.0), "exceed_rate": (0.0, 1.0), "mean_steps_to_connect": (0.0, math.inf)}


def summary_table(evaluations: pd.DataFrame) -> pd.DataFrame:
    """
    Success rate, mean steps to connect and exceed rate of the final evaluations, mean and 95% t-interval over
    seeds (:func:`~sb3_demaddpg.experiments.reporting.stats.t_interval`, clipped to the metric's range: [0, 1] for the
    rates), per method and n (:data:`SUMMARY_COLUMNS`). Mean steps to connect averages the seeds with at least one
    successful test episode.

    :param evaluations: :func:`~sb3_demaddpg.experiments.read_evaluations`'s table
    """
    import pandas as pd

    final = final_evaluations(evaluations)
    rows = []
    for key, group in final.groupby(GROUP, sort=True):
        row: dict[str, Any] = dict(zip(GROUP, key))
        row["steps"] = int(group["steps"].max())
        row["n_seeds"] = int(group["seed"].nunique())
        for metric in ("success_rate", "mean_steps_to_connect", "exceed_rate"):
            interval = t_interval(group[metric])
            low, high = _RANGES[metric]
            row[f"{metric}_mean"] = interval.mean
            row[f"{metric}_ci_low"] = min(max(interval.low, low), high)
            row[f"{metric}_ci_high"] = min(max(interval.high, low), high)
            if metric == "mean_steps_to_connect":
                row["n_seeds_with_success"] = interval.n
        row["mean_team_return_mean"] = float(group["mean_team_return"].mean())
        row["wall_time_s_median"] = float(group["wall_time_s"].median())
        row["train_time_s_median"] = float(group["train_time_s"].median())
        rows.append(row)
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def moving_average_rewards(episodes: pd.DataFrame, window: int = 50) -> pd.DataFrame:
    """
    One run's training episodes with the ``window``-episode moving average of the team return (column
    ``moving_average``; fewer episodes at the start).

    :param episodes: one run's rows of ``episodes.csv``
    :param window: episodes averaged
    """
    out = episodes.sort_values("episode").copy()
    out["moving_average"] = out["team_return"].rolling(window, min_periods=1).mean()
    return out


def reward_bands(episodes: pd.DataFrame, methods: Sequence[Method], window: int = 50, points: int = 101) -> pd.DataFrame:
    """
    Fig. 9's data: for each method, the ``window``-episode moving average of each seed, read at ``points`` env steps
    from 0 to the budget, and its mean and std over seeds.

    :param episodes: :func:`~sb3_demaddpg.experiments.read_episodes`'s table
    :param methods: the methods
    :param window: episodes averaged
    :param points: env-step grid points
    :return: columns algo, label, n_uavs, connectivity, steps, n_seeds, moving_average_mean, moving_average_std,
        episodes_mean
    """
    import pandas as pd

    frames = []
    for method in methods:
        rows = _select(episodes, method)
        if rows.empty:
            continue
        grid = np.linspace(0.0, float(rows["budget"].max()), points)
        curves, counts = [], []
        for _, run_rows in rows.groupby("seed"):
            run_rows = moving_average_rewards(run_rows, window)
            x = run_rows["steps"].to_numpy(float)
            curves.append(np.interp(grid, x, run_rows["moving_average"].to_numpy(float), left=np.nan, right=np.nan))
            counts.append(np.interp(grid, np.concatenate([[0.0], x]), np.arange(len(x) + 1, dtype=float)))
        stack = np.vstack(curves)
        finite = np.isfinite(stack)
        n_seeds = finite.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(n_seeds > 0, np.nansum(stack, axis=0) / np.maximum(n_seeds, 1), np.nan)
            var = np.where(n_seeds > 0, np.nansum((stack - mean) ** 2, axis=0) / np.maximum(n_seeds, 1), np.nan)
        frames.append(
            pd.DataFrame(
                {
                    **method._asdict(),
                    "steps": grid,
                    "n_seeds": n_seeds,
                    "moving_average_mean": mean,
                    "moving_average_std": np.sqrt(var),
                    "episodes_mean": np.vstack(counts).mean(axis=0),
                }
            )
        )
    columns = [*GROUP, "steps", "n_seeds", "moving_average_mean", "moving_average_std", "episodes_mean"]
    return pd.concat(frames, ignore_index=True)[columns] if frames else pd.DataFrame(columns=columns)


# ---------------------------------------------------------------------------------------------- plotting


def new_figure(
    ncols: int = 1, width: float = 6.4, height: float = 4.2, projection: str | None = None
) -> tuple[Figure, list[Axes]]:
    """
    A standalone Agg figure (not registered with pyplot) with ``ncols`` axes in a row.

    :param ncols: axes
    :param width: inches per axes
    :param height: inches
    :param projection: e.g. ``"3d"``
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # constrained layout crops 3D axes; those get fixed margins instead
    figure = Figure(figsize=(width * ncols, height), dpi=110, layout=None if projection == "3d" else "constrained")
    FigureCanvasAgg(figure)
    axes = [figure.add_subplot(1, ncols, i + 1, projection=projection) for i in range(ncols)]
    if projection == "3d":
        figure.subplots_adjust(left=0.02, right=0.95, bottom=0.04, top=0.86, wspace=0.15)
    return figure, axes


def save_figure(figure: Figure, path: str | Path) -> Path:
    """
    Save as PNG, creating the folder.

    :param figure: the figure
    :param path: the file
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(target, format="png")
    return target


def episodes_axis(ax: Axes, steps: Sequence[float], episodes: Sequence[float], label: str) -> None:
    """
    A secondary x axis on top that reads ``ax``'s env steps as training episodes (piecewise linear in the data).

    :param ax: axes whose x axis is env steps
    :param steps: env steps
    :param episodes: training episodes at those steps
    :param label: the secondary axis's label
    """
    s = np.asarray(steps, dtype=float)
    e = np.asarray(episodes, dtype=float)
    keep = np.isfinite(s) & np.isfinite(e)
    s, e = s[keep], e[keep]
    order = np.argsort(s, kind="stable")
    s, e = s[order], np.maximum.accumulate(e[order]) if len(e) else e
    s, first = np.unique(s, return_index=True)
    e = e[first]
    if len(s) < 2 or e[-1] <= e[0]:
        ax.text(0.99, 0.99, "no finished training episodes", transform=ax.transAxes, ha="right", va="top", fontsize=8)
        return
    e = e + np.arange(len(e)) * 1e-9 * e[-1]  # strictly increasing, so that the map can be inverted
    # Beyond the data (the axes' margins) the map goes on at the mean rate, so no tick piles up at an end
    rate, span = (e[-1] - e[0]) / (s[-1] - s[0]), 1e3 * (s[-1] - s[0])
    s = np.concatenate([[s[0] - span], s, [s[-1] + span]])
    e = np.concatenate([[e[0] - rate * span], e, [e[-1] + rate * span]])

    def forward(x: Any) -> Any:
        return np.interp(x, s, e)

    def inverse(y: Any) -> Any:
        return np.interp(y, e, s)

    secondary = ax.secondary_xaxis("top", functions=(forward, inverse))
    secondary.set_xlabel(label)


def _no_data(ax: Axes, what: str) -> None:
    text = getattr(ax, "text2D", ax.text)  # a 3D axes' text() takes (x, y, z, s)
    text(0.5, 0.5, f"no data: {what}", transform=ax.transAxes, ha="center", va="center")


def plot_rewards(rewards: pd.DataFrame, path: str | Path, title: str, window: int = 50) -> Path:
    """
    Fig. 6: the team return of every training episode of one run and its moving average, against env steps.

    :param rewards: :func:`moving_average_rewards`'s output
    :param path: the PNG
    :param title: the title
    :param window: the moving average's window (for the legend)
    """
    figure, (ax,) = new_figure()
    if rewards.empty:
        _no_data(ax, "no finished training episodes")
    else:
        ax.plot(rewards["steps"], rewards["team_return"], color="tab:green", lw=0.5, alpha=0.6, label="episode")
        ax.plot(rewards["steps"], rewards["moving_average"], color="tab:red", lw=1.6, label=f"{window}-episode average")
        ax.legend(loc="lower right")
        episodes_axis(ax, rewards["steps"], rewards["episode"], "training episodes")
    ax.set_xlabel("env steps")
    ax.set_ylabel("total reward per episode")
    ax.set_title(title)
    return save_figure(figure, path)


def plot_track_panels(panels: Sequence[tuple[str, np.ndarray]], config: ClusterConfig, path: str | Path) -> Path:
    """
    Fig. 7: the tracks of one test episode after increasing amounts of training, one 3D panel each.

    :param panels: (title, track (T, n, 3) in metres) per panel
    :param config: the env's config
    :param path: the PNG
    """
    from uav_cluster.render import plot_tracks

    figure, axes = new_figure(max(len(panels), 1), width=4.4, height=4.6, projection="3d")
    if not panels:
        _no_data(axes[0], "no model snapshots")
    for ax, (title, track) in zip(axes, panels):
        plot_tracks(track, config, ax=ax, title=title)
        ax.title.set_fontsize(9)
    return save_figure(figure, path)


Style = Callable[[Method], dict[str, Any]]


class Curve(NamedTuple):
    """
    One line of a curve plot: a metric at each evaluation, one value per seed.

    :param name: its legend text
    :param values: ``steps`` and ``value`` columns, a row per seed and evaluation; one row at 0 steps (a scripted
        method) or ``level`` draws a horizontal line at the mean
    :param style: extra ``plot`` keywords (``color`` by default: the name's colour, the same on every panel)
    :param level: draw the mean over every row as a horizontal line
    """

    name: str
    values: pd.DataFrame
    style: Mapping[str, Any] = {}
    level: bool = False


class Panel(NamedTuple):
    """One axes of a curve plot: its title and curves."""

    title: str
    curves: Sequence[Curve]


def t_band(values: pd.DataFrame, clip: tuple[float, float] | None = None) -> tuple[np.ndarray, ...]:
    """
    The steps, mean and 95% t band over seeds of a curve's values (:func:`~.stats.t_interval`; where one seed gives a
    step no interval, the band is the mean there).

    :param values: ``steps`` and ``value`` columns
    :param clip: the metric's range, to clip the band to
    """
    stats = [(steps, t_interval(group["value"])) for steps, group in values.groupby("steps", sort=True)]
    x = np.array([s for s, _ in stats], dtype=float)
    mean = np.array([i.mean for _, i in stats])
    low = np.array([i.low if np.isfinite(i.low) else i.mean for _, i in stats])
    high = np.array([i.high if np.isfinite(i.high) else i.mean for _, i in stats])
    if clip is not None:
        low, high = np.clip(low, *clip), np.clip(high, *clip)
    return x, mean, low, high


def plot_curves(
    panels: Sequence[Panel],
    path: str | Path,
    ylabel: str,
    clip: tuple[float, float] | None = None,
    columns: int = 4,
    episodes: tuple[Sequence[float], Sequence[float], str] | None = None,
    legend_below: bool | None = None,
) -> Path:
    """
    The one curve plot of the experiments: a metric against env steps on each panel, every curve's mean over seeds
    with its 95% t band (:func:`t_band`), scripted methods and references as horizontal lines. A name keeps its
    colour on every panel.

    :param panels: the axes, up to ``columns`` a row
    :param path: the PNG
    :param ylabel: the y label of each row's first axes
    :param clip: the metric's range (e.g. ``(0, 1)`` for a rate): the bands and the y axis stay inside it
    :param columns: axes per row
    :param episodes: a secondary axis of training episodes (steps, episodes, label) on a single panel
    :param legend_below: one legend below the panels (default: with several panels) instead of one per panel
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = max(1, math.ceil(len(panels) / columns))
    cols = max(1, min(columns, len(panels)))
    width = 4.6 * cols if len(panels) > 1 else 6.4
    figure = Figure(figsize=(width, 3.6 * rows + 0.6), dpi=110, layout="constrained")
    FigureCanvasAgg(figure)
    axes = [figure.add_subplot(rows, cols, k + 1) for k in range(max(1, len(panels)))]
    below = len(panels) > 1 if legend_below is None else legend_below
    colours: dict[str, str] = {}
    legend: dict[str, Any] = {}
    for ax, panel in zip(axes, panels):
        handles = _draw_panel(ax, panel, colours, clip)
        if handles and not below:
            ax.legend(list(handles.values()), list(handles), fontsize=8)
        for name, handle in handles.items():
            legend.setdefault(name, handle)
    for ax in axes[::cols]:
        ax.set_ylabel(ylabel)
    if not legend:
        _no_data(axes[0], "no evaluations")
    elif below:
        figure.legend(list(legend.values()), list(legend), loc="outside lower center", ncol=min(len(legend), 4), fontsize=9)
    if episodes is not None and len(axes) == 1:
        episodes_axis(axes[0], *episodes)
    return save_figure(figure, path)


def _draw_panel(ax: Axes, panel: Panel, colours: dict[str, str], clip: tuple[float, float] | None) -> dict[str, Any]:
    """One panel of :func:`plot_curves`: its curves (colours kept by name across panels); its legend handles."""
    handles: dict[str, Any] = {}
    for curve in (c for c in panel.curves if not c.values.empty):
        kwargs = {"color": colours.setdefault(curve.name, f"C{len(colours) % 10}"), **curve.style}
        values = curve.values
        if curve.level or (values["steps"].nunique() == 1 and float(values["steps"].iloc[0]) == 0):
            kwargs.setdefault("ls", ":")
            handles[curve.name] = ax.axhline(float(values["value"].mean()), **kwargs)
            continue
        x, mean, low, high = t_band(values, clip)
        (handles[curve.name],) = ax.plot(x, mean, marker=".", **kwargs)
        ax.fill_between(x, low, high, color=handles[curve.name].get_color(), alpha=0.2, lw=0)
    ax.set_title(panel.title, fontsize=10)
    ax.set_xlabel("env steps")
    ax.grid(alpha=0.3)
    if clip is not None:
        ax.set_ylim(clip[0] - 0.02 * (clip[1] - clip[0]), clip[1] + 0.02 * (clip[1] - clip[0]))
    return handles


def metric_curves(evaluations: pd.DataFrame, method: Method, metric: str) -> pd.DataFrame:
    """
    A method's metric at every evaluation of every seed, as a curve's values.

    :param evaluations: :func:`~sb3_demaddpg.experiments.read_evaluations`'s table
    :param method: the method
    :param metric: an evaluation column
    """
    rows = _select(evaluations, method)
    return rows[["steps", "seed", metric]].rename(columns={metric: "value"})


def plot_metric(
    evaluations: pd.DataFrame,
    methods: Sequence[Method],
    metric: str,
    ylabel: str,
    path: str | Path,
    title: str,
    style: Style | None = None,
    name: Callable[[Method], str] | None = None,
) -> Path:
    """
    An evaluation metric of several methods against env steps on one panel (:func:`plot_curves`), with the training
    episodes of the first trained method on top.

    :param evaluations: :func:`~sb3_demaddpg.experiments.read_evaluations`'s table
    :param methods: the lines
    :param metric: one of :data:`METRICS`
    :param ylabel: the y label
    :param path: the PNG
    :param title: the title
    :param style: extra ``plot`` keywords per method
    :param name: legend text per method (default: :func:`method_name`)
    """
    curves, episodes = [], None
    for method in methods:
        values = metric_curves(evaluations, method, metric)
        label = (name or (lambda m: method_name(m.algo, m.label, m.connectivity)))(method)
        curves.append(Curve(label, values, style(method) if style else {}))
        if episodes is None and values["steps"].nunique() > 1:
            rows = _select(evaluations, method)
            mean = rows.groupby("steps", sort=True)["episodes"].mean()
            if mean.max() > 0:
                first = f"training episodes of {method_name(method.algo, method.label, method.connectivity)} (mean over seeds)"
                episodes = (mean.index.to_numpy(float), mean.to_numpy(float), first)
    clip = _RANGES.get(metric)
    bounded = None if clip is None or not math.isfinite(clip[1]) else clip
    return plot_curves([Panel(title, curves)], path, ylabel, clip=bounded, episodes=episodes)


def plot_reward_bands(bands: pd.DataFrame, methods: Sequence[Method], path: str | Path, title: str, window: int = 50) -> Path:
    """
    Fig. 9: the ``window``-episode moving average of the training team return, mean and std over seeds.

    :param bands: :func:`reward_bands`'s output
    :param methods: the lines
    :param path: the PNG
    :param title: the title
    :param window: the moving average's window (for the label)
    """
    figure, (ax,) = new_figure()
    reference = None
    for method in methods:
        rows = _select(bands, method)
        rows = rows[rows["n_seeds"] > 0]
        if rows.empty:
            continue
        mean, std = rows["moving_average_mean"].to_numpy(float), rows["moving_average_std"].to_numpy(float)
        (line,) = ax.plot(rows["steps"], mean, label=method_name(method.algo, method.label, method.connectivity))
        ax.fill_between(rows["steps"], mean - std, mean + std, color=line.get_color(), alpha=0.2, lw=0)
        if reference is None:
            reference = (rows, method)
    if reference is None:
        _no_data(ax, "no finished training episodes")
    else:
        ax.legend(fontsize=8)
        rows, method = reference
        episodes_axis(
            ax,
            rows["steps"],
            rows["episodes_mean"],
            f"training episodes of {method_name(method.algo, method.label, method.connectivity)} (mean over seeds)",
        )
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"total reward, {window}-episode average")
    ax.set_title(title)
    return save_figure(figure, path)

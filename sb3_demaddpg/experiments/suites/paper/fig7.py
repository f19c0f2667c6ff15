"""Fig. 7: the tracks of a test episode after increasing amounts of training, from the model snapshots or from the
positions an earlier report kept in ``fig07_track_points.csv``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sb3_demaddpg.experiments.reporting import figures
from sb3_demaddpg.experiments.run.runner import EVAL_SEED
from sb3_demaddpg.experiments.run.spec import RunSpec
from uav_cluster.config import ClusterConfig, make_config
from uav_cluster.evaluation import rollout_track

if TYPE_CHECKING:
    import pandas as pd


def run_key(spec: RunSpec) -> tuple[str, str, int, str, int]:
    return (spec.algo, spec.label, spec.n_uavs, spec.connectivity, spec.seed)


def of_grid(frame: pd.DataFrame, specs: Sequence[RunSpec]) -> pd.DataFrame:
    keys = {run_key(s) for s in specs}
    if frame.empty:
        return frame
    mask = [tuple(row) in keys for row in frame[["algo", "label", "n_uavs", "connectivity", "seed"]].itertuples(index=False)]
    return frame[np.asarray(mask, dtype=bool)].reset_index(drop=True)


def write_csv(frame: pd.DataFrame, path: Path) -> Path:
    frame.to_csv(path, index=False, float_format="%.6g")
    return path


#: Fig. 7's two CSVs: one row per panel (snapshot), and the panels' tracks, one row per UAV and time step
FIG7_COLUMNS = ("algo", "label", "n_uavs", "seed", "steps", "episodes", "test_seed", "success", "length")
FIG7_POINT_COLUMNS = ("steps", "t", "uav", "x", "y", "z")


def empty_track_frames() -> tuple[pd.DataFrame, pd.DataFrame]:
    import pandas as pd

    return pd.DataFrame(columns=list(FIG7_COLUMNS)), pd.DataFrame(columns=list(FIG7_POINT_COLUMNS))


def track_frames(out: Path, spec: RunSpec, run_dir: Path, evaluations: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """
    Fig. 7 from the run's model snapshots: the first test episode of each, its outcome and its track, plotted.

    Without snapshots (a clone keeps the CSVs, not the models) the figure is drawn again from the tracks of an
    earlier report of the same run in ``fig07_tracks.csv`` / ``fig07_track_points.csv``.

    :return: the panels (:data:`FIG7_COLUMNS`) and their tracks (:data:`FIG7_POINT_COLUMNS`, metres)
    """
    snapshots = sorted((run_dir / "snapshots").glob("model_*.zip"), key=lambda p: int(p.stem.split("_")[-1]))
    frame, point_frame = (
        track_frames_from_snapshots(spec, snapshots, evaluations) if snapshots else track_frames_from_csv(out, spec)
    )
    panels = []
    for row in frame.itertuples():
        track = point_frame[point_frame["steps"] == row.steps].sort_values(["t", "uav"])
        outcome = f"connected in {row.length} steps" if row.success else "not connected"
        title = f"{int(row.steps):,} steps ({int(row.episodes):,} episodes)\n{outcome}"
        panels.append((title, track[["x", "y", "z"]].to_numpy().reshape(int(row.length) + 1, spec.n_uavs, 3)))
    config: ClusterConfig = make_config(**spec.test_env_kwargs)
    figures.plot_track_panels(panels, config, out / "fig07_tracks.png")
    return frame, point_frame


def track_frames_from_snapshots(
    spec: RunSpec, snapshots: list[Path], evaluations: pd.DataFrame
) -> tuple[pd.DataFrame, pd.DataFrame]:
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
        track, info = rollout_track(spec.policy(model), EVAL_SEED, **spec.env_kwargs)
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


def track_frames_from_csv(out: Path, spec: RunSpec) -> tuple[pd.DataFrame, pd.DataFrame]:
    """An earlier report's Fig. 7 of ``spec``'s run, if ``out`` has one (empty frames otherwise)."""
    import pandas as pd

    if not ((out / "fig07_tracks.csv").is_file() and (out / "fig07_track_points.csv").is_file()):
        return empty_track_frames()
    frame, point_frame = pd.read_csv(out / "fig07_tracks.csv"), pd.read_csv(out / "fig07_track_points.csv")
    if list(frame.columns) != list(FIG7_COLUMNS) or list(point_frame.columns) != list(FIG7_POINT_COLUMNS):
        return empty_track_frames()
    same_run = (frame[["algo", "label", "n_uavs", "seed"]] == [spec.algo, spec.label, spec.n_uavs, spec.seed]).all(axis=1)
    frame = frame[same_run].reset_index(drop=True)
    return frame, point_frame[point_frame["steps"].isin(frame["steps"])].reset_index(drop=True)

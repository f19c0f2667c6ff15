"""Reading an experiment back: every run folder's spec, evaluations and training episodes as tables."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

from sb3_demaddpg.experiments.run.files import read_json
from sb3_demaddpg.experiments.run.spec import EPISODE_COLUMNS, RUN_COLUMNS, RunSpec
from sb3_demaddpg.experiments.run.targets import EVAL_COLUMNS


def find_runs(out_dir: str | Path) -> list[tuple[RunSpec, Path]]:
    """
    Every run under ``out_dir`` (the folders with a ``spec.json``), sorted by folder.

    :param out_dir: the experiment's output folder
    """
    runs = []
    for path in sorted(Path(out_dir).glob("*/*/n*/seed*/spec.json")):
        data = read_json(path)
        assert data is not None
        runs.append((RunSpec.from_dict(data), path.parent))
    return runs


def _read_table(out_dir: str | Path, name: str, columns: Sequence[str]) -> pd.DataFrame:
    try:
        import pandas as pd
    except ImportError as error:  # pragma: no cover - pandas comes with the zoo extra
        raise ImportError("reading the experiment CSVs needs pandas: pip install 'sb3-demaddpg[zoo]'") from error
    frames = []
    for spec, folder in find_runs(out_dir):
        path = folder / name
        if not path.is_file() or path.stat().st_size == 0:
            continue
        frame = pd.read_csv(path)
        info = {
            "algo": spec.algo,
            "label": spec.label,
            "n_uavs": spec.n_uavs,
            "connectivity": spec.connectivity,
            "seed": spec.seed,
            "n_envs": spec.n_envs,
            "budget": spec.budget,
        }
        for i, (key, value) in enumerate(info.items()):
            frame.insert(i, key, value)
        frames.append(frame)
    if not frames:
        return pd.DataFrame(columns=[*RUN_COLUMNS, *columns])
    return pd.concat(frames, ignore_index=True)


def read_evaluations(out_dir: str | Path) -> pd.DataFrame:
    """
    Every run's ``evaluations.csv`` under ``out_dir`` in one table: :data:`RUN_COLUMNS` + :data:`EVAL_COLUMNS`.

    :param out_dir: the experiment's output folder
    """
    return _read_table(out_dir, "evaluations.csv", EVAL_COLUMNS)


def read_episodes(out_dir: str | Path) -> pd.DataFrame:
    """
    Every run's ``episodes.csv`` under ``out_dir`` in one table: :data:`RUN_COLUMNS` + :data:`EPISODE_COLUMNS`.

    :param out_dir: the experiment's output folder
    """
    return _read_table(out_dir, "episodes.csv", EPISODE_COLUMNS)

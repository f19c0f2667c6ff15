"""
The resumable experiment runner: train, evaluate every K env steps on the test env, write CSVs, checkpoint.

A run is a :class:`RunSpec`: (algorithm name, settings: hyperparameters + env keywords + n_envs, seed, budget in
env steps, evaluation interval K). :func:`run` trains it, evaluates the policy every K env steps with
:func:`uav_cluster.evaluate_cluster` on the test env (``boundary="fail"``, ``eval_episodes`` episodes from seed
:data:`EVAL_SEED` on, deterministic actions, no learning), and writes, in the run folder
``<out>/<algo>/<label>/n<n_uavs>/seed<seed>/``:

- ``evaluations.csv``: one row per evaluation, :data:`EVAL_COLUMNS`;
- ``episodes.csv``: one row per finished training episode (over all clusters), :data:`EPISODE_COLUMNS`;
- ``model.zip`` (the latest checkpoint; the final model once finished), ``replay_buffer.pkl`` (off-policy
  algorithms), ``snapshots/model_<steps>.zip`` (at the first evaluation at or after each of ``snapshot_steps``);
- ``spec.json`` (the run) and ``state.json`` (the checkpoint: steps, episodes, times; ``finished``).

Run again, :func:`run` skips a finished run (``steps >= budget``), and resumes an unfinished one (or one whose budget
was raised) from its checkpoint: model, replay buffer, step and episode counters and clocks, SB3's
``reset_num_timesteps=False``. CSV rows written after the checkpoint are dropped first, so the CSVs continue
without duplicates. A resumed run is the same experiment, not bit for bit the same numbers: the env restarts
from fresh episodes (seeded from the run's seed and the number of sessions) and the random generators are reseeded.
A folder that holds a run with other settings raises a ``ValueError`` rather than mixing the two.

Checkpoints are taken after the evaluations (every ``checkpoint_interval`` env steps, default: every evaluation,
and at the end), at the next point where the model and its buffer are consistent: the start of the next rollout.
:func:`run_grid` spreads runs over worker processes, one torch thread each.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import sys
import time
import traceback
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field, fields
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
import torch as th
from filelock import FileLock, Timeout
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from sb3_demaddpg.cluster.callbacks import EVAL_SEED  # the first test episode's seed; training seeds stay below it
from sb3_demaddpg.experiments.algorithms import AlgorithmAdapter, EpisodeRecord, get_algorithm
from sb3_demaddpg.experiments.configs import check_json
from uav_cluster.config import make_config
from uav_cluster.evaluation import evaluate_cluster

if TYPE_CHECKING:
    import pandas as pd


EVAL_COLUMNS = (
    "steps",  # env steps trained (SB3 num_timesteps of the joint view; one step moves every UAV of a cluster once)
    "episodes",  # training episodes finished so far, over all clusters
    "wall_time_s",  # seconds of this run so far (all sessions), when the evaluation point was reached
    "train_time_s",  # the same without the time spent evaluating, checkpointing and snapshotting
    "success_rate",  # the metrics of evaluate_cluster on the test env
    "mean_steps_to_connect",  # over the successful test episodes; nan if none
    "exceed_rate",
    "mean_team_return",
    "std_team_return",
)
"""Columns of ``evaluations.csv``."""

EPISODE_COLUMNS = (
    "episode",  # 1, 2, ... over all clusters, in the order they finished
    "steps",  # env steps trained when it finished
    "env",  # index of its cluster in the training VecEnv
    "length",  # its steps
    "team_return",  # global + sum of local rewards (the paper's total reward, Figs. 6 and 9)
    "success",  # 1 if the target was reached without a boundary failure, else 0
)
"""Columns of ``episodes.csv``."""

RUN_COLUMNS = ("algo", "label", "n_uavs", "connectivity", "seed", "n_envs", "budget")
"""Columns that :func:`read_evaluations` / :func:`read_episodes` add to say which run a row is from."""

_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
# Parts of a spec that may change between sessions of one run; everything else must match the folder's run
_MUTABLE = ("budget", "eval_interval", "snapshot_steps")


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


@dataclass(frozen=True)
class RunSpec:
    """
    One run of the experiment runner.

    :param algo: algorithm name (see :mod:`sb3_demaddpg.experiments.algorithms`), e.g. ``"demaddpg"``
    :param seed: the run's seed (model, training env; its clusters start from seeds ``seed .. seed + n_envs - 1``)
    :param budget: env steps to train (SB3 ``num_timesteps``; one step moves every UAV of a cluster once);
        a multiple of ``n_envs``. Ignored by scripted algorithms, which are evaluated once at 0 steps
    :param eval_interval: evaluate every ``eval_interval`` env steps (a multiple of ``n_envs``), and at the end
    :param label: the variant's name (letters, digits, ``_.+-``), part of the run folder
    :param hyperparams: keyword arguments of the algorithm (JSON values; rl-zoo strings for Python objects); the
        algorithm's runner defaults (``default_hyperparams``) are filled in
    :param env_kwargs: ClusterConfig fields of the training env; the test env is the same with ``boundary="fail"``
    :param n_envs: clusters trained in parallel; None: the algorithm's default
    :param eval_episodes: test episodes per evaluation
    :param snapshot_steps: keep a copy of the model at the first evaluation at or after each of these env steps
    """

    algo: str
    seed: int
    budget: int
    eval_interval: int
    label: str = "default"
    hyperparams: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int | None = None
    eval_episodes: int = 100
    snapshot_steps: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        adapter = get_algorithm(self.algo)
        if not (isinstance(self.label, str) and _LABEL.match(self.label)):
            raise ValueError(f"label must be letters, digits and '_.+-' (a folder name), got {self.label!r}")
        if not isinstance(self.hyperparams, Mapping):
            raise TypeError(f"hyperparams must be a mapping, got {type(self.hyperparams).__name__}")
        if not isinstance(self.env_kwargs, Mapping):
            raise TypeError(f"env_kwargs must be a mapping, got {type(self.env_kwargs).__name__}")
        hyperparams = check_json("hyperparams", {**adapter.default_hyperparams, **self.hyperparams})
        adapter.check_hyperparams(hyperparams)
        env_kwargs = check_json("env_kwargs", dict(self.env_kwargs))
        make_config(**env_kwargs)  # TypeError / ValueError naming a bad field
        n_envs = adapter.default_n_envs if self.n_envs is None else self.n_envs
        if not (_is_int(n_envs) and n_envs >= 1):
            raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
        if not (_is_int(self.seed) and 0 <= self.seed <= EVAL_SEED - n_envs):
            raise ValueError(
                f"seed must be an int in [0, {EVAL_SEED - n_envs}] (test episodes start at {EVAL_SEED}), got {self.seed!r}"
            )
        for name in ("budget", "eval_interval"):
            value = getattr(self, name)
            low = 0 if name == "budget" else 1
            if not (_is_int(value) and value >= low):
                raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
            if adapter.trains and value % n_envs:
                raise ValueError(
                    f"{name} must be a multiple of n_envs={n_envs} (one vectorised step moves every cluster once), got {value}"
                )
        if adapter.trains and self.budget < 1:
            raise ValueError(f"budget must be >= 1 env step for the trained algorithm {self.algo!r}, got {self.budget}")
        if not (_is_int(self.eval_episodes) and self.eval_episodes >= 1):
            raise ValueError(f"eval_episodes must be an int >= 1, got {self.eval_episodes!r}")
        snapshots = tuple(self.snapshot_steps)
        if not all(_is_int(s) and s >= 1 for s in snapshots):
            raise ValueError(f"snapshot_steps must be ints >= 1, got {self.snapshot_steps!r}")
        for name, value in (
            ("hyperparams", hyperparams),
            ("env_kwargs", env_kwargs),
            ("n_envs", int(n_envs)),
            ("seed", int(self.seed)),
            ("budget", int(self.budget)),
            ("eval_interval", int(self.eval_interval)),
            ("snapshot_steps", tuple(sorted({int(s) for s in snapshots}))),
        ):
            object.__setattr__(self, name, value)

    @property
    def adapter(self) -> AlgorithmAdapter:
        """The algorithm's adapter."""
        return get_algorithm(self.algo)

    @property
    def n_uavs(self) -> int:
        """UAVs per cluster."""
        return make_config(**self.env_kwargs).n_uavs

    @property
    def connectivity(self) -> str:
        """The connectivity target of the env."""
        return make_config(**self.env_kwargs).connectivity

    @property
    def test_env_kwargs(self) -> dict[str, Any]:
        """ClusterConfig fields of the test env: the training env's with ``boundary="fail"``."""
        return {**self.env_kwargs, "boundary": "fail"}

    def run_dir(self, out_dir: str | Path) -> Path:
        """
        The run's folder, ``<out_dir>/<algo>/<label>/n<n_uavs>/seed<seed>``.

        :param out_dir: the experiment's output folder
        """
        return Path(out_dir) / self.algo / self.label / f"n{self.n_uavs}" / f"seed{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        """The spec as JSON values."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        """
        A spec from :meth:`to_dict`'s output.

        :param data: the dict
        """
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown RunSpec field(s) {sorted(unknown)}")
        values = dict(data)
        if "snapshot_steps" in values:
            values["snapshot_steps"] = tuple(values["snapshot_steps"])
        return cls(**values)


class RunResult(NamedTuple):
    """What :func:`run` did."""

    spec: RunSpec
    run_dir: Path
    status: Literal["trained", "resumed", "skipped", "evaluated"]
    steps: int  # env steps trained
    episodes: int  # training episodes finished
    wall_time_s: float  # the run's wall time, all sessions
    final: dict[str, float]  # the last row of evaluations.csv


# ---------------------------------------------------------------------------------------------- files


def _read_json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    with path.open() as file:
        data = json.load(file)
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a JSON object")
    return data


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w") as file:
        json.dump(data, file, indent=2, sort_keys=True)
        file.write("\n")
    os.replace(tmp, path)


def _read_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def _write_rows(path: Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]], append: bool) -> None:
    new = not append or not path.is_file() or path.stat().st_size == 0
    with path.open("w" if not append else "a", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(columns), lineterminator="\n")
        if new:
            writer.writeheader()
        writer.writerows(rows)
        file.flush()
        os.fsync(file.fileno())


def _truncate_rows(path: Path, columns: Sequence[str], key: str, last: int) -> list[dict[str, str]]:
    """Keep the rows of ``path`` whose ``key`` is at most ``last``; return them."""
    rows = [row for row in _read_rows(path) if int(row[key]) <= last]
    _write_rows(path, columns, rows, append=False)
    return rows


def _float_row(row: Mapping[str, Any]) -> dict[str, float]:
    return {key: float(value) for key, value in row.items()}


def _check_same_run(stored: Mapping[str, Any], spec: RunSpec, run_dir: Path) -> None:
    new = spec.to_dict()
    diffs = [
        f"{key}: {stored.get(key)!r} there, {new[key]!r} now"
        for key in new
        if key not in _MUTABLE and stored.get(key) != new[key]
    ]
    if diffs:
        raise ValueError(
            f"{run_dir} holds a run with other settings ({'; '.join(diffs)}); give this variant another label "
            "or another output folder"
        )


class _Lock:
    """
    The run folder's lock file, held (an OS lock through ``filelock``) by the process that trains the run; the OS
    releases it when that process dies, so a crashed run's folder is free again.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = FileLock(path, timeout=0)

    def __enter__(self) -> _Lock:
        try:
            self._lock.acquire()
        except Timeout:
            raise RuntimeError(f"{self.path.parent} is being trained by another process (lock file {self.path})") from None
        return self

    def __exit__(self, *exc: object) -> None:
        self._lock.release()


def _session_seed(seed: int, session: int, n_envs: int) -> int:
    """The training seed of a run's ``session``-th session (0: the run's seed), below the test seeds."""
    if session == 0:
        return seed
    return int(np.random.SeedSequence([seed, session]).generate_state(1)[0]) % (EVAL_SEED - n_envs)


# ---------------------------------------------------------------------------------------------- one run


class _Session:
    """One process's share of a run: from a fresh model or a checkpoint to the budget (or a crash)."""

    def __init__(
        self,
        spec: RunSpec,
        run_dir: Path,
        state: dict[str, Any],
        keep_buffer: bool,
        checkpoint_interval: int | None,
        verbose: int,
    ) -> None:
        self.spec, self.run_dir, self.keep_buffer, self.verbose = spec, run_dir, keep_buffer, verbose
        self.checkpoint_interval = spec.eval_interval if checkpoint_interval is None else checkpoint_interval
        self.adapter = spec.adapter
        self.n = spec.n_uavs
        self.steps = int(state["steps"])
        self.episodes = int(state["episodes"])
        self.session = int(state["sessions"])
        self._wall0, self._overhead0 = float(state["wall_time_s"]), float(state["overhead_s"])
        self._start = time.perf_counter()
        self._overhead = 0.0
        # Rows written after the checkpoint (or, before the first checkpoint, any row) are redone
        self.eval_rows = _truncate_rows(run_dir / "evaluations.csv", EVAL_COLUMNS, "steps", self.steps if self.steps else -1)
        _truncate_rows(run_dir / "episodes.csv", EPISODE_COLUMNS, "episode", self.episodes)
        last_eval = int(self.eval_rows[-1]["steps"]) if self.eval_rows else 0
        self.next_eval = (last_eval // spec.eval_interval + 1) * spec.eval_interval
        self.last_checkpoint = self.steps
        self.checkpoint_due = False
        self.pending: list[dict[str, Any]] = []
        saved = {int(p.stem.split("_")[-1]) for p in (run_dir / "snapshots").glob("model_*.zip")}
        self.snapshot_targets = [s for s in spec.snapshot_steps if not any(t >= s for t in saved)]
        self.model: BaseAlgorithm | None = None
        self.tracker = self.adapter.episode_tracker(int(spec.n_envs or 1), self.n)

    # -- clocks

    def wall(self) -> float:
        return self._wall0 + time.perf_counter() - self._start

    def overhead(self) -> float:
        return self._overhead0 + self._overhead

    # -- model

    def build(self) -> BaseAlgorithm:
        spec, adapter = self.spec, self.adapter
        n_envs = int(spec.n_envs or 1)
        seed = _session_seed(spec.seed, self.session, n_envs)
        env = adapter.make_env(n_envs, seed, spec.env_kwargs)
        model_path = self.run_dir / "model.zip"
        if self.steps == 0:
            model = adapter.make_model(env, spec.hyperparams, spec.seed)
        else:
            if not model_path.is_file():
                raise RuntimeError(f"{self.run_dir}: state.json says {self.steps} steps but model.zip is missing")
            model = adapter.load_model(model_path, env, spec.hyperparams)
            if adapter.has_replay_buffer:
                buffer_path = self.run_dir / "replay_buffer.pkl"
                if not buffer_path.is_file():
                    raise RuntimeError(
                        f"{self.run_dir}: cannot resume without replay_buffer.pkl (removed when the run finished with "
                        "keep_buffer=False); delete the folder to start the run again"
                    )
                model.load_replay_buffer(buffer_path)  # type: ignore[attr-defined]
            model.set_random_seed(seed)
            if adapter.env_steps(model, self.n) != self.steps:
                raise RuntimeError(
                    f"{self.run_dir}: model.zip is at {adapter.env_steps(model, self.n)} env steps, state.json at {self.steps}"
                )
        self.model = model
        return model

    # -- callback hooks

    def on_step(self, infos: list[dict[str, Any]], dones: np.ndarray) -> bool:
        assert self.model is not None
        steps = self.adapter.env_steps(self.model, self.n)
        for record in self.tracker.update(infos, dones):
            self._add_episode(record, steps)
        if self.next_eval <= steps < self.spec.budget:
            self.evaluate(steps)
        return steps < self.spec.budget

    def on_rollout_start(self) -> None:
        if self.checkpoint_due:
            assert self.model is not None
            self.checkpoint(self.adapter.env_steps(self.model, self.n))

    def _add_episode(self, record: EpisodeRecord, steps: int) -> None:
        self.episodes += 1
        self.pending.append(
            {
                "episode": self.episodes,
                "steps": steps,
                "env": record.env,
                "length": record.length,
                "team_return": round(record.team_return, 6),
                "success": int(record.success),
            }
        )

    # -- evaluation, checkpoints

    def evaluate(self, steps: int) -> dict[str, float]:
        spec = self.spec
        wall, train = self.wall(), self.wall() - self.overhead()
        start = time.perf_counter()
        if self.model is None:
            policy = self.adapter.scripted_policy(spec.env_kwargs, spec.seed)
        else:
            policy = self.adapter.predictor(self.model, self.n)
        result = evaluate_cluster(policy, spec.eval_episodes, seed=EVAL_SEED, deterministic=True, **spec.test_env_kwargs)
        row = {
            "steps": steps,
            "episodes": self.episodes,
            "wall_time_s": round(wall, 3),
            "train_time_s": round(train, 3),
            "success_rate": result.success_rate,
            "mean_steps_to_connect": round(result.mean_steps_to_connect, 4),
            "exceed_rate": result.exceed_rate,
            "mean_team_return": round(result.mean_team_return, 4),
            "std_team_return": round(result.std_team_return, 4),
        }
        _write_rows(self.run_dir / "evaluations.csv", EVAL_COLUMNS, [row], append=True)
        self.eval_rows.append({k: str(v) for k, v in row.items()})
        self.next_eval = (steps // spec.eval_interval + 1) * spec.eval_interval
        if self.model is not None and self.snapshot_targets and steps >= self.snapshot_targets[0]:
            (self.run_dir / "snapshots").mkdir(exist_ok=True)
            self.model.save(self.run_dir / "snapshots" / f"model_{steps}.zip")
            self.snapshot_targets = [s for s in self.snapshot_targets if s > steps]
        self.checkpoint_due = self.checkpoint_due or steps - self.last_checkpoint >= self.checkpoint_interval
        if self.verbose:
            print(
                f"[{spec.algo}/{spec.label}/n{self.n}/seed{spec.seed}] steps={steps} episodes={self.episodes} "
                f"success={result.success_rate:.2f} steps_to_connect={result.mean_steps_to_connect:.1f} "
                f"exceed={result.exceed_rate:.2f} return={result.mean_team_return:.1f} wall={wall:.0f}s",
                flush=True,
            )
        self._overhead += time.perf_counter() - start
        return _float_row(row)

    def checkpoint(self, steps: int, finished: bool = False) -> None:
        start = time.perf_counter()
        _write_rows(self.run_dir / "episodes.csv", EPISODE_COLUMNS, self.pending, append=True)
        self.pending = []
        if self.model is not None:
            model_tmp = self.run_dir / "model.tmp.zip"
            self.model.save(model_tmp)
            if self.adapter.has_replay_buffer and (self.keep_buffer or not finished):
                buffer_tmp = self.run_dir / "replay_buffer.tmp.pkl"
                self.model.save_replay_buffer(buffer_tmp)  # type: ignore[attr-defined]
                os.replace(buffer_tmp, self.run_dir / "replay_buffer.pkl")
            os.replace(model_tmp, self.run_dir / "model.zip")
        self._overhead += time.perf_counter() - start
        self.steps, self.last_checkpoint, self.checkpoint_due = steps, steps, False
        self.write_state(finished)
        if finished and not self.keep_buffer:
            (self.run_dir / "replay_buffer.pkl").unlink(missing_ok=True)

    def write_state(self, finished: bool) -> None:
        _write_json(
            self.run_dir / "state.json",
            {
                "steps": self.steps,
                "episodes": self.episodes,
                "wall_time_s": round(self.wall(), 3),
                "overhead_s": round(self.overhead(), 3),
                "sessions": self.session + 1,
                "finished": finished,
                "budget": self.spec.budget,
            },
        )


class _RunCallback(BaseCallback):
    """Hands each step's infos to the session (episodes, evaluations) and checkpoints at rollout starts."""

    def __init__(self, session: _Session) -> None:
        super().__init__()
        self.session = session

    def _on_step(self) -> bool:
        return self.session.on_step(self.locals["infos"], self.locals["dones"])

    def _on_rollout_start(self) -> None:
        self.session.on_rollout_start()


_FRESH_STATE = {"steps": 0, "episodes": 0, "wall_time_s": 0.0, "overhead_s": 0.0, "sessions": 0, "finished": False}


def run(
    spec: RunSpec,
    out_dir: str | Path,
    keep_buffer: bool = True,
    checkpoint_interval: int | None = None,
    torch_threads: int | None = 1,
    progress_bar: bool = False,
    verbose: int = 0,
) -> RunResult:
    """
    Train and evaluate one run, resume it from its checkpoint, or skip it if it is finished (module docstring).

    :param spec: the run
    :param out_dir: the experiment's output folder (the run's folder is ``spec.run_dir(out_dir)``)
    :param keep_buffer: keep the replay buffer of a finished run, so that a larger budget can resume it later
    :param checkpoint_interval: env steps between checkpoints (taken at evaluations); None: every evaluation
    :param torch_threads: ``torch.set_num_threads`` for this process; None leaves it
    :param progress_bar: SB3's progress bar
    :param verbose: 1: a line per evaluation
    :return: what was done, and the last evaluation
    """
    if not isinstance(spec, RunSpec):
        raise TypeError(f"spec must be a RunSpec, got {type(spec).__name__}")
    if checkpoint_interval is not None and not (_is_int(checkpoint_interval) and checkpoint_interval >= 1):
        raise ValueError(f"checkpoint_interval must be None or an int >= 1, got {checkpoint_interval!r}")
    if torch_threads is not None:
        th.set_num_threads(torch_threads)
    run_dir = spec.run_dir(out_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    with _Lock(run_dir / "lock"):
        stored = _read_json(run_dir / "spec.json")
        if stored is not None:
            _check_same_run(stored, spec, run_dir)
        state = {**_FRESH_STATE, **(_read_json(run_dir / "state.json") or {})}
        trains = spec.adapter.trains
        if (state["finished"] and not trains) or (trains and 0 < spec.budget <= state["steps"]):
            rows = _read_rows(run_dir / "evaluations.csv")
            final = _float_row(rows[-1]) if rows else {}
            return RunResult(spec, run_dir, "skipped", state["steps"], state["episodes"], state["wall_time_s"], final)
        _write_json(run_dir / "spec.json", spec.to_dict())
        status: Literal["trained", "resumed", "evaluated"] = "resumed" if state["steps"] > 0 else "trained"
        session = _Session(spec, run_dir, state, keep_buffer, checkpoint_interval, verbose)
        if not trains:
            final = session.evaluate(0)
            session.checkpoint(0, finished=True)
            return RunResult(spec, run_dir, "evaluated", 0, 0, session.wall(), final)
        model = session.build()
        session.write_state(finished=False)  # counts the session, so that a crash before the first checkpoint reseeds
        if session.steps == 0:
            session.evaluate(0)  # the untrained policy
        remaining = spec.budget - session.steps
        model.learn(
            spec.adapter.sb3_timesteps(remaining, session.n),
            callback=_RunCallback(session),
            reset_num_timesteps=False,
            progress_bar=progress_bar,
        )
        steps = spec.adapter.env_steps(model, session.n)
        last = int(session.eval_rows[-1]["steps"]) if session.eval_rows else -1
        final = session.evaluate(steps) if last < steps else _float_row(session.eval_rows[-1])
        session.checkpoint(steps, finished=steps >= spec.budget)
        model.env.close()  # type: ignore[union-attr]
        return RunResult(spec, run_dir, status, steps, session.episodes, session.wall(), final)


# ---------------------------------------------------------------------------------------------- many runs


def _init_worker(torch_threads: int | None) -> None:
    if torch_threads is not None:
        th.set_num_threads(torch_threads)


def run_grid(
    specs: Sequence[RunSpec],
    out_dir: str | Path,
    workers: int = 1,
    keep_buffer: bool = True,
    checkpoint_interval: int | None = None,
    torch_threads: int | None = 1,
    verbose: int = 0,
) -> list[RunResult]:
    """
    :func:`run` every spec (finished runs are skipped, unfinished ones resumed), over ``workers`` processes.

    A failing run does not stop the others; once all are done, a ``RuntimeError`` lists the failures.

    :param specs: the runs; no two may share a run folder
    :param out_dir: the experiment's output folder
    :param workers: worker processes (1: in this process)
    :param keep_buffer: see :func:`run`
    :param checkpoint_interval: see :func:`run`
    :param torch_threads: torch threads of each worker
    :param verbose: 1: a line per evaluation and per finished run
    :return: the results, in the order of ``specs``
    """
    if not (_is_int(workers) and workers >= 1):
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    specs = list(specs)
    folders: dict[Path, RunSpec] = {}
    for spec in specs:
        if not isinstance(spec, RunSpec):
            raise TypeError(f"specs must be RunSpecs, got {type(spec).__name__}")
        folder = spec.run_dir(out_dir)
        if folder in folders:
            raise ValueError(f"two specs share the run folder {folder}: {folders[folder]} and {spec}")
        folders[folder] = spec
    kwargs: dict[str, Any] = {
        "keep_buffer": keep_buffer,
        "checkpoint_interval": checkpoint_interval,
        "torch_threads": torch_threads,
        "verbose": verbose,
    }
    results: list[RunResult | None] = [None] * len(specs)
    failures: list[str] = []

    def report(i: int, result: RunResult) -> None:
        results[i] = result
        if verbose:
            s = result.spec
            print(
                f"[{s.algo}/{s.label}/n{s.n_uavs}/seed{s.seed}] {result.status}: {result.steps} steps, "
                f"success {result.final.get('success_rate', math.nan):.2f}, {result.wall_time_s:.0f} s",
                flush=True,
            )

    if workers == 1:
        for i, spec in enumerate(specs):
            try:
                report(i, run(spec, out_dir, **kwargs))
            except Exception:
                failures.append(f"{spec.run_dir(out_dir)}:\n{traceback.format_exc()}")
                print(failures[-1], file=sys.stderr, flush=True)
    else:
        with ProcessPoolExecutor(
            workers, mp_context=get_context("spawn"), initializer=_init_worker, initargs=(torch_threads,)
        ) as pool:
            futures: dict[Future[RunResult], int] = {
                pool.submit(run, spec, out_dir, **kwargs): i for i, spec in enumerate(specs)
            }
            for future, i in futures.items():
                try:
                    report(i, future.result())
                except Exception as error:
                    failures.append(f"{specs[i].run_dir(out_dir)}: {type(error).__name__}: {error}")
                    print(failures[-1], file=sys.stderr, flush=True)
    if failures:
        raise RuntimeError(f"{len(failures)} of {len(specs)} run(s) failed:\n" + "\n".join(failures))
    return [r for r in results if r is not None]


# ---------------------------------------------------------------------------------------------- reading results


def find_runs(out_dir: str | Path) -> list[tuple[RunSpec, Path]]:
    """
    Every run under ``out_dir`` (the folders with a ``spec.json``), sorted by folder.

    :param out_dir: the experiment's output folder
    """
    runs = []
    for path in sorted(Path(out_dir).glob("*/*/n*/seed*/spec.json")):
        data = _read_json(path)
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

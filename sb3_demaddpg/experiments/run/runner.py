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

A run on a PettingZoo env (``spec.env_id``, :mod:`~sb3_demaddpg.experiments.run.targets`) lives in
``<out>/<algo>/<label>/<env_id, "+" for "/">/seed<seed>/``; each evaluation runs
:func:`~sb3_demaddpg.pettingzoo.evaluation.evaluate_teams` on the joint view of the same id and writes one row of
:data:`~sb3_demaddpg.experiments.run.targets.TEAM_EVAL_COLUMNS` per team.

Checkpoints are taken after the evaluations (every ``checkpoint_interval`` env steps, default: every evaluation,
and at the end), at the next point where the model and its buffer are consistent: the start of the next rollout.
Many runs: :mod:`~sb3_demaddpg.experiments.dispatch.pool`; the settings: :mod:`~sb3_demaddpg.experiments.run.spec`; the files:
:mod:`~sb3_demaddpg.experiments.run.files`; reading results back: :mod:`~sb3_demaddpg.experiments.run.readers`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch as th
from filelock import FileLock, Timeout
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_demaddpg.cluster.callbacks import EVAL_SEED  # the first test episode's seed; training seeds stay below it
from sb3_demaddpg.common.memory import retain_freed_memory
from sb3_demaddpg.experiments.run.files import float_row, read_json, read_rows, truncate_rows, write_json, write_rows
from sb3_demaddpg.experiments.run.spec import EPISODE_COLUMNS, MUTABLE_FIELDS, RunResult, RunSpec, is_int
from sb3_demaddpg.experiments.run.targets import EpisodeRecord


def final_row(rows: list[dict[str, Any]] | list[dict[str, str]]) -> dict[str, float]:
    """
    The last evaluation of ``evaluations.csv``'s rows as numbers: its row; on a PettingZoo env, the columns of its
    first team's row and every team's ``mean_return[<team>]``.

    :param rows: the rows, as written or as read back
    """
    if not rows:
        return {}
    if "team" not in rows[-1]:
        return float_row(rows[-1])
    last = [row for row in rows if row["steps"] == rows[-1]["steps"]]
    final = {key: float(value) for key, value in last[0].items() if key not in ("team", "members")}
    final.update({f"mean_return[{row['team']}]": float(row["mean_return"]) for row in last})
    return final


def check_same_run(stored: Mapping[str, Any], spec: RunSpec, run_dir: Path) -> None:
    """
    A ``ValueError`` where the run stored in ``run_dir`` (its ``spec.json``) has other settings than ``spec``.

    :param stored: the stored spec
    :param spec: the run
    :param run_dir: its folder, for the message
    """
    new = spec.to_dict()
    diffs = [
        f"{key}: {stored.get(key)!r} there, {new[key]!r} now"
        for key in new
        if key not in MUTABLE_FIELDS and stored.get(key) != new[key]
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
        on_checkpoint: Callable[[Path], None] | None = None,
    ) -> None:
        self.spec, self.run_dir, self.keep_buffer, self.verbose = spec, run_dir, keep_buffer, verbose
        self.on_checkpoint = on_checkpoint
        self.checkpoint_interval = spec.eval_interval if checkpoint_interval is None else checkpoint_interval
        self.adapter = spec.adapter
        self.target = spec.target
        self.n = spec.n_agents
        self.eval_columns = self.target.eval_columns
        self.steps = int(state["steps"])
        self.episodes = int(state["episodes"])
        self.session = int(state["sessions"])
        self._wall0, self._overhead0 = float(state["wall_time_s"]), float(state["overhead_s"])
        self._start = time.perf_counter()
        self._overhead = 0.0
        # Rows written after the checkpoint (or, before the first checkpoint, any row) are redone
        last = self.steps if self.steps else -1
        self.eval_rows = truncate_rows(run_dir / "evaluations.csv", self.eval_columns, "steps", last)
        truncate_rows(run_dir / "episodes.csv", EPISODE_COLUMNS, "episode", self.episodes)
        last_eval = int(self.eval_rows[-1]["steps"]) if self.eval_rows else 0
        self.next_eval = (last_eval // spec.eval_interval + 1) * spec.eval_interval
        self.last_checkpoint = self.steps
        self.checkpoint_due = False
        self.pending: list[dict[str, Any]] = []
        saved = {int(p.stem.split("_")[-1]) for p in (run_dir / "snapshots").glob("model_*.zip")}
        self.snapshot_targets = [s for s in spec.snapshot_steps if not any(t >= s for t in saved)]
        self.model: BaseAlgorithm | None = None
        self.tracker = self.target.tracker(self.adapter.view, int(spec.n_envs or 1))
        self.evaluator = self.target.evaluator(spec.eval_episodes, action_seed=spec.seed)

    def close(self) -> None:
        """Close the test env."""
        self.evaluator.close()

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
        assert adapter.view is not None, f"{adapter.name} does not train"
        env = self.target.make_env(adapter.view, n_envs, seed)
        model_path = self.run_dir / "model.zip"
        if self.steps == 0:
            model = adapter.make_model(env, spec.hyperparams, spec.seed)
        else:
            if not model_path.is_file():
                raise RuntimeError(f"{self.run_dir}: state.json says {self.steps} steps but model.zip is missing")
            model = adapter.load_model(model_path, env, spec.hyperparams, spec.seed)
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

    def on_step(self, infos: list[dict[str, Any]], dones: np.ndarray, rewards: np.ndarray) -> bool:
        assert self.model is not None
        steps = self.adapter.env_steps(self.model, self.n)
        for record in self.tracker.update(infos, dones, rewards):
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
        """Evaluate the policy on the test env, write its rows; the final row (:func:`final_row`)."""
        spec = self.spec
        wall, train = self.wall(), self.wall() - self.overhead()
        start = time.perf_counter()
        times = {"steps": steps, "episodes": self.episodes, "wall_time_s": round(wall, 3), "train_time_s": round(train, 3)}
        rows = [{**times, **row} for row in self.evaluator.rows(spec.policy(self.model))]
        write_rows(self.run_dir / "evaluations.csv", self.eval_columns, rows, append=True)
        self.eval_rows.extend({k: str(v) for k, v in row.items()} for row in rows)
        self._after_evaluation(steps)
        if self.verbose:
            print(
                f"[{spec.name}] steps={steps} episodes={self.episodes} {self.target.log_line(rows)} wall={wall:.0f}s",
                flush=True,
            )
        self._overhead += time.perf_counter() - start
        return final_row(rows)

    def _after_evaluation(self, steps: int) -> None:
        """The next evaluation point, a snapshot where one is due, and whether a checkpoint is."""
        self.next_eval = (steps // self.spec.eval_interval + 1) * self.spec.eval_interval
        if self.model is not None and self.snapshot_targets and steps >= self.snapshot_targets[0]:
            (self.run_dir / "snapshots").mkdir(exist_ok=True)
            self.model.save(self.run_dir / "snapshots" / f"model_{steps}.zip")
            self.snapshot_targets = [s for s in self.snapshot_targets if s > steps]
        self.checkpoint_due = self.checkpoint_due or steps - self.last_checkpoint >= self.checkpoint_interval

    def checkpoint(self, steps: int, finished: bool = False) -> None:
        start = time.perf_counter()
        write_rows(self.run_dir / "episodes.csv", EPISODE_COLUMNS, self.pending, append=True)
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
        if self.on_checkpoint is not None:
            self.on_checkpoint(self.run_dir)

    def write_state(self, finished: bool) -> None:
        write_json(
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
        return self.session.on_step(self.locals["infos"], self.locals["dones"], self.locals["rewards"])

    def _on_rollout_start(self) -> None:
        self.session.on_rollout_start()


_FRESH_STATE = {"steps": 0, "episodes": 0, "wall_time_s": 0.0, "overhead_s": 0.0, "sessions": 0, "finished": False}


def run_state(spec: RunSpec, out_dir: str | Path) -> Literal["finished", "unfinished", "new"]:
    """
    Whether :func:`run` would skip ``spec`` (``"finished"``), resume it (``"unfinished"``) or start it (``"new"``). A
    folder that holds a run with other settings raises the ``ValueError`` :func:`run` would.

    :param spec: the run
    :param out_dir: the experiment's output folder
    """
    run_dir = spec.run_dir(out_dir)
    stored = read_json(run_dir / "spec.json")
    if stored is None:
        return "new"
    check_same_run(stored, spec, run_dir)
    state = {**_FRESH_STATE, **(read_json(run_dir / "state.json") or {})}
    return "finished" if _is_finished(spec, state) else "unfinished"


def _is_finished(spec: RunSpec, state: Mapping[str, Any]) -> bool:
    """The runner's rule: a scripted run is finished once evaluated, a trained one once it trained its budget."""
    trains = spec.adapter.trains
    return bool((state["finished"] and not trains) or (trains and 0 < spec.budget <= state["steps"]))


def run(
    spec: RunSpec,
    out_dir: str | Path,
    keep_buffer: bool = True,
    checkpoint_interval: int | None = None,
    torch_threads: int | None = 1,
    progress_bar: bool = False,
    verbose: int = 0,
    on_checkpoint: Callable[[Path], None] | None = None,
    callback: BaseCallback | None = None,
    retain_memory: bool = True,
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
    :param on_checkpoint: called with the run folder after each checkpoint (its files are consistent then), the last
        one included (the Ray runner sends them to the driver's results folder)
    :param callback: an SB3 callback run after the runner's own on every step of training (e.g. the soak's
        memory and loss records, :mod:`~sb3_demaddpg.experiments.diagnostics.soak`)
    :param retain_memory: keep freed memory in this process for the next tensors
        (:func:`~sb3_demaddpg.common.memory.retain_freed_memory`; same results, less time in page faults)
    :return: what was done, and the last evaluation
    """
    if not isinstance(spec, RunSpec):
        raise TypeError(f"spec must be a RunSpec, got {type(spec).__name__}")
    if checkpoint_interval is not None and not (is_int(checkpoint_interval) and checkpoint_interval >= 1):
        raise ValueError(f"checkpoint_interval must be None or an int >= 1, got {checkpoint_interval!r}")
    if torch_threads is not None:
        th.set_num_threads(torch_threads)
    if retain_memory:
        retain_freed_memory()
    run_dir = spec.run_dir(out_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    with _Lock(run_dir / "lock"):
        stored = read_json(run_dir / "spec.json")
        if stored is not None:
            check_same_run(stored, spec, run_dir)
        state = {**_FRESH_STATE, **(read_json(run_dir / "state.json") or {})}
        trains = spec.adapter.trains
        if _is_finished(spec, state):
            final = final_row(read_rows(run_dir / "evaluations.csv"))
            return RunResult(spec, run_dir, "skipped", state["steps"], state["episodes"], state["wall_time_s"], final)
        write_json(run_dir / "spec.json", spec.to_dict())
        status: Literal["trained", "resumed", "evaluated"] = "resumed" if state["steps"] > 0 else "trained"
        session = _Session(spec, run_dir, state, keep_buffer, checkpoint_interval, verbose, on_checkpoint)
        if not trains:
            final = session.evaluate(0)
            session.checkpoint(0, finished=True)
            session.close()
            return RunResult(spec, run_dir, "evaluated", 0, 0, session.wall(), final)
        model = session.build()
        session.write_state(finished=False)  # counts the session, so that a crash before the first checkpoint reseeds
        if session.steps == 0:
            session.evaluate(0)  # the untrained policy
        remaining = spec.budget - session.steps
        model.learn(
            spec.adapter.sb3_timesteps(remaining, session.n),
            callback=_RunCallback(session) if callback is None else CallbackList([_RunCallback(session), callback]),
            reset_num_timesteps=False,
            progress_bar=progress_bar,
        )
        steps = spec.adapter.env_steps(model, session.n)
        last = int(session.eval_rows[-1]["steps"]) if session.eval_rows else -1
        final = session.evaluate(steps) if last < steps else final_row(session.eval_rows)
        session.checkpoint(steps, finished=steps >= spec.budget)
        model.env.close()  # type: ignore[union-attr]
        session.close()
        return RunResult(spec, run_dir, status, steps, session.episodes, session.wall(), final)

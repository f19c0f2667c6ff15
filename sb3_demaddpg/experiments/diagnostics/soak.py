"""
A soak of DE-MADDPG on the hold task: a long run with a small replay buffer, its memory and losses recorded, killed
with ``SIGKILL`` twice and resumed.

The run (:func:`soak_spec`): DE-MADDPG with the hold task's grid settings and ``local_weight=0.1``,
:data:`BUDGET` env steps, ``buffer_size=`` :data:`BUFFER_SIZE`, an evaluation (100 test episodes) every
:data:`EVAL_INTERVAL` env steps and a checkpoint every :data:`CHECKPOINT_INTERVAL`, on the seed :data:`SEED`, which
no tuning used. It is a run of the experiment runner (:func:`~sb3_demaddpg.experiments.run.runner.run`) in
``<out>/demaddpg/soak-hold-lw0.1/n8/seed<seed>/``, and :class:`SoakRecorder` adds to its folder:

- ``memory.csv``: at the first step at or after every :data:`MEMORY_INTERVAL` env steps (and at each session's
  start), the process's resident set size, the replay buffer's bytes (the filled part of its arrays, which numpy
  touches only as they fill, and their full size) and the difference;
- ``losses.csv``: the number of training rounds whose logged losses (``train/*``) held a NaN or an infinity, and the
  first step at which one did, per memory interval.

``drive`` runs the soak as a child process and kills it twice (:data:`KILLS`): once at a random moment (seeded by the
run's seed) and once while a checkpoint is being written (as soon as ``replay_buffer.tmp.pkl`` appears), each time
restarting it; then it lets it finish. ``kills.json`` records each kill, so that a ``drive`` that was itself
interrupted goes on with the kills still to do. ``report`` checks the figures and writes ``report.md``.

Usage::

    python -m sb3_demaddpg.experiments.diagnostics.soak drive --out results/soak > results/soak/drive.log 2>&1
    python -m sb3_demaddpg.experiments.diagnostics.soak report --out results/soak

The experiment trains one run (:data:`MAX_TRAINING_RUNS`), resumed as often as it is killed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_demaddpg.experiments.run.files import read_json, read_rows, write_json, write_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.tasks.suite import GRID_SEEDS, TUNING_SEED, probe_spec

SEED = 700
BUDGET = 1_000_000
BUFFER_SIZE = 200_000
LOCAL_WEIGHT = 0.1
EVAL_INTERVAL = 10_000
CHECKPOINT_INTERVAL = 25_000
MEMORY_INTERVAL = 100_000
MAX_TRAINING_RUNS = 1
LABEL = "lw0.1"
MEMORY_COLUMNS = ("steps", "session", "rss_mb", "buffer_mb", "buffer_allocated_mb", "rss_minus_buffer_mb")
LOSS_COLUMNS = ("steps", "session", "train_rounds", "nonfinite_rounds", "first_nonfinite_step")
# (kind, where): a kill at a random moment in [low, high] seconds after the session started, or while a checkpoint is
# written
KILLS: tuple[tuple[str, tuple[float, float] | None], ...] = (("random", (60.0, 600.0)), ("checkpoint", None))
# Targets the report checks (issue figures): from this step on, RSS minus the buffer's bytes stays within the band
MEMORY_FROM_STEP = 200_000
MEMORY_BAND_MB = 50.0
HIGH_SUCCESS, LOW_SUCCESS = 0.7, 0.5


def soak_spec(seed: int = SEED, budget: int = BUDGET) -> RunSpec:
    """
    The soak's run: the hold task's DE-MADDPG grid settings with ``local_weight`` and ``buffer_size`` set.

    :param seed: training seed; never the tuning seed nor a grid seed
    :param budget: env steps
    """
    if seed == TUNING_SEED or seed in GRID_SEEDS:
        raise ValueError(f"the soak's seed must not be the tuning seed {TUNING_SEED} nor a grid seed {GRID_SEEDS}")
    spec = probe_spec(
        "demaddpg", "hold", LABEL, {"local_weight": LOCAL_WEIGHT, "buffer_size": BUFFER_SIZE}, seed=seed, budget=budget
    )
    return dataclasses.replace(spec, label=f"soak-hold-{LABEL}", eval_interval=EVAL_INTERVAL)


def rss_bytes() -> int:
    """This process's resident set size, from ``/proc/self/statm`` (Linux)."""
    with open("/proc/self/statm") as file:
        return int(file.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def buffer_bytes(buffer: Any) -> tuple[int, int]:
    """
    The replay buffer's bytes: the filled part of its arrays, and their full size.

    :param buffer: an SB3 replay buffer (``buffer_size`` slots, ``pos`` and ``full``)
    """
    allocated = sum(value.nbytes for value in vars(buffer).values() if isinstance(value, np.ndarray))
    filled = buffer.buffer_size if buffer.full else buffer.pos
    return allocated * filled // buffer.buffer_size, allocated


class SoakRecorder(BaseCallback):
    """
    Writes ``memory.csv`` and ``losses.csv`` of the module docstring into the run folder.

    :param run_dir: the run's folder
    :param session: the runner's session number (``state.json``'s ``sessions`` before this one)
    :param interval: env steps between memory records
    """

    def __init__(self, run_dir: Path, session: int, interval: int = MEMORY_INTERVAL) -> None:
        super().__init__()
        self.run_dir, self.session, self.interval = run_dir, session, interval
        self.next_record = self.last_record = 0
        self.updates = 0
        self.rounds = self.nonfinite = 0
        self.first_nonfinite: int | None = None

    def _on_training_start(self) -> None:
        self.next_record = self.num_timesteps
        self.updates = self.model._n_updates
        self._record()

    def _on_training_end(self) -> None:
        if self.num_timesteps > self.last_record:
            self._record()

    def _on_rollout_start(self) -> None:
        # the losses of the training round that ended just before this rollout, where there was one
        if self.model._n_updates > self.updates:
            self.updates = self.model._n_updates
            losses = {k: v for k, v in self.model.logger.name_to_value.items() if k.startswith("train/") and "loss" in k}
            self.rounds += 1
            if not all(np.isfinite(value) for value in losses.values()):
                self.nonfinite += 1
                self.first_nonfinite = self.first_nonfinite or self.num_timesteps

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_record:
            self._record()
        return True

    def _record(self) -> None:
        steps = self.last_record = self.num_timesteps
        rss = rss_bytes() / 2**20
        filled, allocated = (value / 2**20 for value in buffer_bytes(self.model.replay_buffer))  # type: ignore[attr-defined]
        row = {
            "steps": steps,
            "session": self.session,
            "rss_mb": round(rss, 1),
            "buffer_mb": round(filled, 1),
            "buffer_allocated_mb": round(allocated, 1),
            "rss_minus_buffer_mb": round(rss - filled, 1),
        }
        write_rows(self.run_dir / "memory.csv", MEMORY_COLUMNS, [row], append=True)
        if steps > 0 or self.rounds:
            losses = {
                "steps": steps,
                "session": self.session,
                "train_rounds": self.rounds,
                "nonfinite_rounds": self.nonfinite,
                "first_nonfinite_step": "" if self.first_nonfinite is None else self.first_nonfinite,
            }
            write_rows(self.run_dir / "losses.csv", LOSS_COLUMNS, [losses], append=True)
            self.rounds = self.nonfinite = 0
            self.first_nonfinite = None
        self.next_record = (steps // self.interval + 1) * self.interval


def train(out: Path, seed: int = SEED, budget: int = BUDGET) -> None:
    """Train (or resume) the soak's run with its recorder."""
    from sb3_demaddpg.experiments.run.runner import run

    spec = soak_spec(seed, budget)
    run_dir = spec.run_dir(out)
    runs = [p for p in out.glob("demaddpg/*/*/*/spec.json") if p.parent != run_dir]
    if len(runs) + 1 > MAX_TRAINING_RUNS:
        raise RuntimeError(f"{out} holds other runs ({runs}); the soak trains at most {MAX_TRAINING_RUNS}")
    state = read_json(run_dir / "state.json") or {}
    recorder = SoakRecorder(run_dir, int(state.get("sessions", 0)))
    result = run(spec, out, checkpoint_interval=CHECKPOINT_INTERVAL, verbose=1, callback=recorder)
    print(f"{result.status}: {result.steps} steps in {result.wall_time_s:.0f} s", flush=True)


def _start(out: Path, seed: int, budget: int, log: Path) -> subprocess.Popen[bytes]:
    command = [
        sys.executable,
        "-m",
        "sb3_demaddpg.experiments.diagnostics.soak",
        "train",
        "--out",
        str(out),
        "--seed",
        str(seed),
    ]
    command += ["--budget", str(budget)]
    with log.open("ab") as file:
        return subprocess.Popen(command, stdout=file, stderr=subprocess.STDOUT)


def _kill_during_checkpoint(child: subprocess.Popen[bytes], run_dir: Path) -> dict[str, Any] | None:
    """Kill ``child`` as soon as it starts writing a replay buffer checkpoint; None if it finished first."""
    tmp = run_dir / "replay_buffer.tmp.pkl"
    tmp.unlink(missing_ok=True)
    while child.poll() is None:
        if tmp.exists():
            size = tmp.stat().st_size
            child.send_signal(signal.SIGKILL)
            child.wait()
            return {"written_bytes": size}
        time.sleep(0.02)
    return None


def drive(out: Path, seed: int = SEED, budget: int = BUDGET) -> None:
    """Run the soak in a child process, kill it as :data:`KILLS` says, restart it, and let it finish."""
    run_dir = soak_spec(seed, budget).run_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "train.log"
    kills_path = out / "kills.json"
    kills: list[dict[str, Any]] = list((read_json(kills_path) or {}).get("kills", []))
    rng = random.Random(seed)
    delays = [rng.uniform(*where) if where else None for _, where in KILLS]
    for index, (kind, _) in enumerate(KILLS):
        if index < len(kills):
            continue
        before = read_json(run_dir / "state.json") or {"steps": 0}
        child = _start(out, seed, budget, log)
        start = time.monotonic()
        if kind == "random":
            delay = delays[index]
            assert delay is not None
            while child.poll() is None and time.monotonic() - start < delay:
                time.sleep(0.1)
            if child.poll() is not None:
                raise RuntimeError(f"the soak ended (code {child.returncode}) before its {kind} kill; see {log}")
            child.send_signal(signal.SIGKILL)
            child.wait()
            detail: dict[str, Any] = {"after_s": round(delay, 1)}
        else:
            found = _kill_during_checkpoint(child, run_dir)
            if found is None:
                raise RuntimeError(f"the soak ended (code {child.returncode}) before its {kind} kill; see {log}")
            detail = {"after_s": round(time.monotonic() - start, 1), **found}
        after = read_json(run_dir / "state.json") or {"steps": 0}
        kills.append({"kind": kind, **detail, "checkpoint_steps_before": before["steps"], "checkpoint_steps": after["steps"]})
        write_json(kills_path, {"kills": kills})
        print(f"killed ({kind}): {kills[-1]}", flush=True)
    child = _start(out, seed, budget, log)
    if child.wait() != 0:
        raise RuntimeError(f"the soak's last session failed (code {child.returncode}); see {log}")


def check(out: Path, seed: int = SEED, budget: int = BUDGET) -> dict[str, Any]:
    """
    The soak's figures from its folder: memory from :data:`MEMORY_FROM_STEP` on (the last session's records), losses,
    the evaluations' stability and whether every evaluation point is present once.
    """
    spec = soak_spec(seed, budget)
    run_dir = spec.run_dir(out)
    memory = [row for row in read_rows(run_dir / "memory.csv") if int(row["steps"]) >= MEMORY_FROM_STEP]
    last_session = max((int(row["session"]) for row in memory), default=-1)
    memory = [row for row in memory if int(row["session"]) == last_session]
    diffs = [float(row["rss_minus_buffer_mb"]) for row in memory]
    losses = read_rows(run_dir / "losses.csv")
    losses = [row for row in losses if int(row["session"]) == max((int(r["session"]) for r in losses), default=-1)]
    evals = read_rows(run_dir / "evaluations.csv")
    steps = [int(row["steps"]) for row in evals]
    success = [float(row["success_rate"]) for row in evals]
    expected = sorted({*range(0, budget, spec.eval_interval), budget})
    high = next((i for i, value in enumerate(success) if value >= HIGH_SUCCESS), None)
    after_high = success[high:] if high is not None else []
    state = read_json(run_dir / "state.json") or {}
    return {
        "finished": bool(state.get("finished")),
        "steps": int(state.get("steps", 0)),
        "sessions": int(state.get("sessions", 0)),
        "wall_time_s": float(state.get("wall_time_s", 0.0)),
        "memory_rows": memory,
        "memory_range_mb": (max(diffs) - min(diffs)) if diffs else float("nan"),
        "memory_ok": bool(diffs) and max(diffs) - min(diffs) <= MEMORY_BAND_MB,
        "losses_from_step": min((int(row["steps"]) for row in losses), default=0),
        "train_rounds": sum(int(row["train_rounds"]) for row in losses),
        "nonfinite_rounds": sum(int(row["nonfinite_rounds"]) for row in losses),
        "evaluations": len(evals),
        "rows_once": len(steps) == len(set(steps)),
        "rows_all": sorted(steps) == expected,
        "first_high_step": steps[high] if high is not None else None,
        "min_after_high": min(after_high) if after_high else None,
        "stable": bool(after_high) and min(after_high) >= LOW_SUCCESS,
        "final_success": success[-1] if success else float("nan"),
        "max_success": max(success) if success else float("nan"),
        "kills": (read_json(out / "kills.json") or {}).get("kills", []),
    }


def report(out: Path, seed: int = SEED, budget: int = BUDGET) -> str:
    """The soak's page (``report.md``): the memory table, the checks and the kills."""
    facts = check(out, seed, budget)
    lines = [
        f"# Soak: DE-MADDPG on UAVClusterHold-v0, local_weight={LOCAL_WEIGHT}, buffer_size={BUFFER_SIZE:,}",
        "",
        f"Seed {seed}; {facts['steps']:,} of {budget:,} env steps, finished: {facts['finished']}; "
        f"{facts['sessions']} sessions; wall time {facts['wall_time_s']:.0f} s.",
        "",
        f"Memory from {MEMORY_FROM_STEP:,} env steps on (the last session's records):",
        "",
        "| env steps | RSS (MB) | buffer, filled (MB) | RSS - buffer (MB) |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {int(r['steps']):,} | {r['rss_mb']} | {r['buffer_mb']} | {r['rss_minus_buffer_mb']} |"
        for r in facts["memory_rows"]
    ]
    first = facts["first_high_step"]
    lines += [
        "",
        f"- RSS - buffer range: {facts['memory_range_mb']:.1f} MB (target at most {MEMORY_BAND_MB:.0f}): "
        f"{'met' if facts['memory_ok'] else 'missed'}.",
        f"- Training rounds with a NaN or infinite loss: {facts['nonfinite_rounds']} of {facts['train_rounds']}, the last "
        f"session's, from {facts['losses_from_step']:,} env steps on.",
        f"- Evaluations: {facts['evaluations']}; each point once: {facts['rows_once']}; every point present: "
        f"{facts['rows_all']}.",
        f"- Test success: final {facts['final_success']:.2f}, best {facts['max_success']:.2f}; first at or above "
        f"{HIGH_SUCCESS}: "
        + (
            f"{first:,} env steps, lowest after it {facts['min_after_high']:.2f} "
            f"(target at least {LOW_SUCCESS}): {'met' if facts['stable'] else 'missed'}."
            if first is not None
            else "never."
        ),
        "",
        "Kills (SIGKILL), each followed by a restart of the same command:",
        "",
    ]
    for kill in facts["kills"]:
        where = "while a checkpoint was written" if kill["kind"] == "checkpoint" else "at a random moment"
        lines.append(
            f"- {where}, {kill['after_s']} s into the session: the last checkpoint was at {kill['checkpoint_steps']:,} "
            "env steps"
            + (f" ({kill['written_bytes']:,} bytes of the buffer's temporary file written)" if "written_bytes" in kill else "")
            + "."
        )
    page = "\n".join(lines) + "\n"
    (out / "report.md").write_text(page)
    return page


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("command", choices=("train", "drive", "report"))
    parser.add_argument("--out", type=Path, default=Path("results/soak"))
    parser.add_argument("--seed", type=int, default=SEED)
    parser.add_argument("--budget", type=int, default=BUDGET)
    args = parser.parse_args(argv)
    if args.command == "train":
        train(args.out, args.seed, args.budget)
    elif args.command == "drive":
        drive(args.out, args.seed, args.budget)
    else:
        print(report(args.out, args.seed, args.budget), end="")


if __name__ == "__main__":
    main()

"""Hyperparameter sweep of both algorithms through the zoo's Optuna tuning, with the same candidates and seed.

One Optuna study per algorithm (a journal file, so it resumes) gets the same candidate settings enqueued as trials;
``python -m sb3_demaddpg.zoo train --optimize`` workers then run them: rl-zoo3's own tuning loop, with this
package's samplers, the test-env evaluation and the objective of the zoo (success rate, ties broken by fewer steps to
connect, at the last evaluation). Every trial is seeded with ``--seed``, so candidates and algorithms differ by their
hyperparameters only. A candidate names the sampler parameters it changes from ``SWEEP_BASE`` (the shared defaults
before the sweep; its winner is the shared defaults now).

Usage::

    python -m sb3_demaddpg.experiments.tuning.zoo_sweep --algos demaddpg maddpg --budget 400000 \\
        --eval-interval 20000 --seed 105 --workers 2 --out runs/tune

Rerun the same command after an interruption: finished trials are kept, an interrupted one is run again.

With ``--ray`` the workers are Ray tasks on a cluster (its nodes then share the studies through ``--storage``).
Across machines, give every host the same database (``--storage postgresql://user:password@host/db``, or
``sqlite:///sweep.db`` on one machine): one host prepares the studies and starts its workers, the others ``--join``
(start workers only, so that no candidate is enqueued twice). Workers record heartbeats; a trial whose worker died is
failed and enqueued again by a live worker once its heartbeats stop (:mod:`~sb3_demaddpg.experiments.tuning.studies`), and a
live trial of another host is never touched. With the default journal file (one machine, no heartbeats), a trial left
running by an interrupted sweep is failed and enqueued again when the sweep starts. Prints, per
algorithm, one row per candidate: its changes, success rate and steps to connect at the last evaluation, the lowest
success rate from ``--hold-from`` env steps on, and the trial's wall time.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from sb3_demaddpg.experiments.tuning.studies import CANDIDATE_ATTR, QUEUE_ONLY_ATTR, is_database, open_study, optuna_storage

# The sweep's base: the sampler's parameters (sb3_demaddpg.zoo._sample_shared) at the shared defaults of
# MultiAgentOffPolicyAlgorithm before the sweep. Its winner, "buf1M,tf2,g0.95", became the shared defaults.
SWEEP_BASE: dict[str, Any] = {
    "learning_rate": 3e-4,
    "critic_learning_rate": 1e-3,
    "batch_size_pow": 8,
    "buffer_size": 200_000,
    "tau": 0.005,
    "one_minus_gamma": 0.01,
    "net_arch": "small",
    "gumbel_temperature": 1.0,
    "discrete_gradient": "expected",
    "exploration_noise": 0.1,
    "train_freq": 1,
    "gradient_steps": 1,
    "share_parameters": False,
}
ALGO_PARAMS: dict[str, dict[str, Any]] = {"demaddpg": {"local_weight": 1.0}, "maddpg": {}}

# The sweep: what each candidate changes from the base. The suspects of the collapse study: the critics chasing
# their own targets (critic learning rate), the replay buffer forgetting the early, diverse experience once full
# (buffer size), and, once the UAVs are inside l_max where the local reward is 0, action gaps of the global critic
# too small for its errors (gamma: the value of connecting one step sooner grows as gamma falls). Half the update
# ratio (train_freq 2) halves the cost of a run.
CANDIDATES: dict[str, dict[str, Any]] = {
    "defaults": {},
    "clr3e-4,buf1M,tf2": {"critic_learning_rate": 3e-4, "buffer_size": 1_000_000, "train_freq": 2},
    "clr3e-4,buf1M,tf2,g0.95": {
        "critic_learning_rate": 3e-4,
        "buffer_size": 1_000_000,
        "train_freq": 2,
        "one_minus_gamma": 0.05,
    },
    "clr3e-4,buf1M": {"critic_learning_rate": 3e-4, "buffer_size": 1_000_000},
    "buf1M,tf2": {"buffer_size": 1_000_000, "train_freq": 2},
    "buf1M,tf2,g0.95": {"buffer_size": 1_000_000, "train_freq": 2, "one_minus_gamma": 0.05},
}


def candidate_params(algo: str, name: str) -> dict[str, Any]:
    """
    The full sampler parameters of candidate ``name`` for ``algo``.

    :param algo: ``"demaddpg"`` or ``"maddpg"``
    :param name: A key of ``CANDIDATES``
    """
    if algo not in ALGO_PARAMS:
        raise ValueError(f"algo must be one of {sorted(ALGO_PARAMS)}, got {algo!r}")
    if name not in CANDIDATES:
        raise ValueError(f"candidate must be one of {sorted(CANDIDATES)}, got {name!r}")
    return {**SWEEP_BASE, **ALGO_PARAMS[algo], **CANDIDATES[name]}


METRIC = "success_score"
"""What the sweep's trials measure (the zoo's objective on the UAV cluster)."""


def storage_url(out: Path, algo: str, storage: str | None = None) -> str:
    """``algo``'s storage: ``storage`` (a database URL, shared by the algorithms' studies), else ``<out>/<algo>.log``."""
    return storage if storage is not None else str(out / f"{algo}.log")


def storage_of(out: Path, algo: str, storage: str | None = None) -> optuna.storages.BaseStorage:
    """The Optuna storage of ``algo``'s study (:func:`storage_url`)."""
    return optuna_storage(storage_url(out, algo, storage))


def prepare_study(out: Path, algo: str, names: Sequence[str], storage: str | None = None) -> int:
    """
    Create (or reopen) the study of ``algo`` and enqueue the candidates it has not run, is not running and has not
    queued yet.

    On a journal file, a trial left running by an interrupted sweep is marked failed and its candidate enqueued again;
    on a database, the heartbeats decide (module docstring).

    :param out: the sweep's folder
    :param algo: the algorithm
    :param names: the candidates
    :param storage: a database URL; None: the journal file ``<out>/<algo>.log``
    :return: the number of trials the study must hold when the sweep is done
    """
    out.mkdir(parents=True, exist_ok=True)
    url = storage_url(out, algo, storage)
    optuna_store = optuna_storage(url)
    study = open_study(optuna_store, f"{algo}-sweep", METRIC)
    study.set_user_attr(QUEUE_ONLY_ATTR, True)  # no worker trains a trial the sampler draws once the queue is empty
    if not is_database(url):
        for trial in study.get_trials(deepcopy=False, states=[TrialState.RUNNING]):
            optuna_store.set_trial_state_values(trial._trial_id, TrialState.FAIL)
    queued = (TrialState.COMPLETE, TrialState.WAITING, TrialState.RUNNING)
    done = {t.user_attrs.get(CANDIDATE_ATTR) for t in study.get_trials(states=queued)}
    for name in names:
        if name not in done:
            study.enqueue_trial(candidate_params(algo, name), user_attrs={CANDIDATE_ATTR: name})
    return planned_trials(study)


def planned_trials(study: optuna.Study) -> int:
    """The trials a study will hold once its queue is empty: finished, running and waiting ones."""
    return len(study.get_trials(states=(TrialState.COMPLETE, TrialState.PRUNED, TrialState.WAITING, TrialState.RUNNING)))


def worker_command(
    algo: str, out: Path, total_trials: int, budget: int, eval_interval: int, seed: int, eval_episodes: int = 100,
    storage: str | None = None,
) -> list[str]:  # fmt: skip
    """The zoo's tuning command line of one worker."""
    return [
        sys.executable, "-m", "sb3_demaddpg.zoo", "train", "--algo", algo, "--env", "UAVCluster-v0", "-optimize",
        "--storage", storage_url(out, algo, storage), "--study-name", f"{algo}-sweep", "--max-total-trials", str(total_trials),
        "--n-trials", str(total_trials), "-n", str(budget), "--n-evaluations", str(budget // eval_interval),
        "--eval-episodes", str(eval_episodes), "--sampler", "random", "--pruner", "none", "--no-optim-plots",
        "--num-threads", "1",
        "--seed", str(seed), "--optimization-log-path", str(out / algo / "trials"), "-f", str(out / algo / "logs"),
        "--verbose", "0",
    ]  # fmt: skip


def lowest_success_from(out: Path, algo: str, number: int, start: int) -> float:
    """Lowest success rate of trial ``number`` at the evaluations from ``start`` env steps on (NaN: none)."""
    path = out / algo / "trials" / f"trial_{number}" / "evaluations.npz"
    if not path.exists():
        return float("nan")
    data = np.load(path)
    late = data["successes"].mean(axis=1)[data["timesteps"] >= start]
    return float(late.min()) if late.size else float("nan")


def table(out: Path, algo: str, hold_from: int, storage: str | None = None) -> str:
    """Markdown table of the finished trials of ``algo``'s study."""
    study = optuna.load_study(study_name=f"{algo}-sweep", storage=storage_of(out, algo, storage))
    rows = [
        f"| candidate | changes from the base | success | steps to connect | lowest success from {hold_from:,} | wall (s) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for trial in study.get_trials(states=[TrialState.COMPLETE]):
        name = trial.user_attrs.get(CANDIDATE_ATTR, f"trial {trial.number}")
        changes = ", ".join(f"{k}={v}" for k, v in CANDIDATES.get(name, {}).items()) or "(the base)"
        steps = trial.user_attrs.get("mean_steps_to_connect")
        assert trial.datetime_start is not None and trial.datetime_complete is not None
        wall = (trial.datetime_complete - trial.datetime_start).total_seconds()
        rows.append(
            f"| {name} | {changes} | {trial.user_attrs['success_rate']:.2f} | "
            f"{'-' if steps is None else f'{steps:.1f}'} | {lowest_success_from(out, algo, trial.number, hold_from):.2f} | "
            f"{wall:.0f} |"
        )
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algos", nargs="+", default=["demaddpg", "maddpg"], choices=sorted(ALGO_PARAMS))
    parser.add_argument("--candidates", nargs="+", default=list(CANDIDATES), choices=list(CANDIDATES))
    parser.add_argument("--budget", type=int, default=400_000, help="env steps per trial")
    parser.add_argument("--eval-interval", type=int, default=20_000, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--hold-from", type=int, default=100_000, help="env steps from which lowest success counts")
    parser.add_argument("--seed", type=int, default=105, help="seed of every trial")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (split over the algorithms)")
    parser.add_argument("--out", default="runs/tune")
    parser.add_argument("--zoo-args", default="", help="more arguments of the zoo's train command, one string")
    parser.add_argument("--report", action="store_true", help="print the tables only")
    parser.add_argument("--storage", default=None, help="a database URL for every study (default: <out>/<algo>.log)")
    parser.add_argument("--join", action="store_true", help="start workers on studies another host prepared")
    parser.add_argument(
        "--ray", default=None, metavar="ADDRESS", help="run the workers as Ray tasks ('local', 'auto', 'ray://<head>:10001')"
    )
    args = parser.parse_args(argv)
    if args.budget <= 0 or args.eval_interval <= 0 or args.budget % args.eval_interval:
        parser.error("--budget and --eval-interval must be positive, the budget a multiple of the interval")
    if args.workers < 1:
        parser.error("--workers must be at least 1")
    out = Path(args.out)
    if args.join and args.storage is None:
        parser.error("--join needs the --storage database the preparing host uses")
    if args.ray not in (None, "local") and args.storage is None:
        parser.error("--ray on a cluster needs a --storage database: the nodes cannot write this machine's journal files")
    if not args.report:
        if args.join:
            totals = {algo: planned_trials(open_study(args.storage, f"{algo}-sweep", METRIC)) for algo in args.algos}
        else:
            totals = {algo: prepare_study(out, algo, args.candidates, args.storage) for algo in args.algos}
        per_algo = max(1, args.workers // len(args.algos))
        commands = [
            worker_command(
                algo, out, totals[algo], args.budget, args.eval_interval, args.seed, args.eval_episodes, args.storage
            )
            + shlex.split(args.zoo_args)
            for algo in args.algos
            for _ in range(per_algo)
        ]
        if args.ray is None:
            codes = [worker.wait() for worker in [subprocess.Popen(command) for command in commands]]
        else:
            from sb3_demaddpg.experiments.dispatch.ray_tasks import run_commands_on_ray

            codes = run_commands_on_ray(commands, args.ray)
        if any(codes):
            raise SystemExit(f"a tuning worker failed (exit codes {codes})")
    text = "\n".join(f"\n### {algo}\n\n{table(out, algo, args.hold_from, args.storage)}" for algo in args.algos)
    print(text)
    return text


if __name__ == "__main__":
    main()

"""The learning grid of the new tasks: each learner tuned on the jamming task, then trained on every task over seeds.

Tasks: ``UAVClusterJam-v0``, ``UAVClusterHold-v0`` and ``UAVCluster-v0`` (:data:`GRID_TASKS`), and DE-MADDPG alone
on UAVCluster-v0 with neighbour sensing (``v0n``). Learners: DE-MADDPG, MADDPG and shared PPO (SuperSuit,
``black_death_v3`` where UAVs are lost). ``tasks_report`` evaluates the references (the planner, ``FlyToNavigator``,
random) on the same test episodes and writes the results page.

Two stages, each a resumable call of the experiment runner (rerun the same command after an interruption):

1. ``tune``: one Optuna study per learner (a journal file, ``<out>/tune/<learner>.log``) whose trials are that
   learner's :data:`CANDIDATES`, the same number for each, trained on the jamming task with the tuning seed
   (:data:`TUNING_SEED`) and scored as the zoo's sweep scores a trial (:func:`~sb3_demaddpg.cluster.success_score` at
   the last evaluation). A finished trial is never run again.
2. ``grid``: every learner with its best candidate on the jamming and hold tasks (and ``v0n``), and with its
   defaults on ``UAVCluster-v0`` (whose defaults were tuned there), over :data:`GRID_SEEDS`, which tuning never
   used.

``probe`` is no stage of the grid: runs of a learner's grid settings with hyperparameters changed (``--set``), on the
tuning seed to test a reading of a result, or on fresh seeds (``--seeds``, never the grid's) to confirm one, under
``<out>/probes/`` (label ``probe-<task>-<label>``). Probes choose nothing the grid runs.

Usage::

    python -m sb3_demaddpg.experiments.suites.tasks.suite tune --workers 2 --out results/tasks_learning
    python -m sb3_demaddpg.experiments.suites.tasks.suite grid --workers 2 --out results/tasks_learning
    python -m sb3_demaddpg.experiments.suites.tasks.suite grid --tasks v0 hold --out results/tasks_learning
    python -m sb3_demaddpg.experiments.suites.tasks.suite probe --algo demaddpg --task hold --set gamma=0.99 --label g0.99
    python -m sb3_demaddpg.experiments.suites.tasks.suite probe --algo demaddpg --task hold --set local_weight=0.1 \
        --label lw0.1 \
        --seeds 600 601 602

``--dry-run`` prints the runs a stage would make. Every training run (tuning, grid, probes, and the any-n runs
whose ``<out>/any_n/<task>/summary.json`` is there) is counted against :data:`MAX_TRAINING_RUNS`.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import optuna

from sb3_demaddpg.cluster.callbacks import score_of
from sb3_demaddpg.experiments.dispatch.pool import add_dispatch_arguments, dispatch_of, run_grid
from sb3_demaddpg.experiments.run.configs import parse_overrides
from sb3_demaddpg.experiments.run.files import read_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.tuning.candidates import journal_storage, record_candidates, recorded_best
from uav_cluster.config import make_config
from uav_cluster.tasks import task_fields

GRID_TASKS: dict[str, str] = {
    "jam": "UAVClusterJam-v0",
    "hold": "UAVClusterHold-v0",
    "v0": "UAVCluster-v0",
    "v0n": "UAVCluster-v0",
}
"""The tasks of the grid by their short name (the runs' label) and the registered id they start from."""
TASK_OVERRIDES: dict[str, dict[str, Any]] = {"v0n": {"observation": "neighbours"}}
"""Fields a task changes from its id: ``v0n`` is UAVCluster-v0's geometry with neighbour sensing (K = 4)."""
TASK_TITLES = {"v0n": "UAVCluster-v0 with neighbour sensing"}
LEARNERS = ("demaddpg", "maddpg", "ppo")
TASK_LEARNERS: dict[str, tuple[str, ...]] = {"v0n": ("demaddpg",)}
"""The learners of a task where not all: ``v0n`` answers one question (DE-MADDPG's steps against the references)."""
TUNING_TASK = "jam"
TUNING_SEED = 105
GRID_SEEDS = (500, 501, 502, 503, 504)
BUDGET = 200_000
EVAL_INTERVAL = 5_000
EVAL_EPISODES = 100
N_UAVS = 8
MAX_TRAINING_RUNS = 80
KEEP_BUFFERS = ("hold",)
"""Tasks whose finished runs keep their replay buffers: ``--hold-budget`` may extend them from where they ended."""

_SETS: dict[str, Any] = {"share_parameters": True, "policy_kwargs": {"set_encoder": "deepsets", "critic_encoder": "set"}}
_JOINT: dict[str, dict[str, Any]] = {
    "defaults": {},
    # one network for every UAV that reads the neighbour slots as a set, with order-free critics (on a development
    # seed it reached 0.95 on the jamming task at 560,000 env steps, where the defaults reached 0.83)
    "sets": _SETS,
    # the same with twice the updates per env step
    "sets,tf1": {**_SETS, "train_freq": 1},
    # the defaults' networks with four times the updates per env step (one per 8 env steps, not per 32)
    "tf1,gs2": {"train_freq": 1, "gradient_steps": 2},
}
CANDIDATES: dict[str, dict[str, dict[str, Any]]] = {
    "demaddpg": _JOINT,
    "maddpg": _JOINT,
    # Shared PPO: the runner's defaults (gamma 0.99); the joint algorithms' discount; with it a larger step; and
    # with it twice the epochs per rollout.
    "ppo": {
        "defaults": {},
        "g0.95": {"gamma": 0.95},
        "g0.95,lr1e-3": {"gamma": 0.95, "learning_rate": 1e-3},
        "g0.95,ep20": {"gamma": 0.95, "n_epochs": 20},
    },
}
"""Each learner's tuning candidates (hyperparameters over the runner's defaults): the same number for each."""

TUNED: dict[str, str] = {"demaddpg": "sets,tf1", "maddpg": "sets,tf1", "ppo": "defaults"}
"""Each learner's best candidate in the committed tuning studies (``results/tasks_learning/tune``), as the grid ran it."""


def tuned_hyperparams(algo: str, task: str) -> dict[str, Any]:
    """
    The hyperparameters the grid trains ``algo`` with on ``task``: its :data:`TUNED` candidate on the tasks with
    neighbour sensing (jamming, hold, ``v0n``), its defaults on ``UAVCluster-v0``.

    :param algo: one of :data:`LEARNERS`
    :param task: a key of :data:`GRID_TASKS`
    """
    if algo not in CANDIDATES:
        raise ValueError(f"algo must be one of {sorted(CANDIDATES)}, got {algo!r}")
    if task not in GRID_TASKS:
        raise ValueError(f"task must be one of {sorted(GRID_TASKS)}, got {task!r}")
    return dict(CANDIDATES[algo][candidate_of(task, TUNED[algo])])


def candidate_of(task: str, chosen: str) -> str:
    """The candidate the grid runs on ``task``: the tuning's ``chosen`` one, except the defaults on UAVCluster-v0."""
    return "defaults" if task == "v0" else chosen


def task_env_kwargs(task: str) -> dict[str, Any]:
    """The training env's fields of ``task`` (a key of :data:`GRID_TASKS`) at the grid's n, as JSON values."""
    return {**task_fields(GRID_TASKS[task]), **TASK_OVERRIDES.get(task, {}), "n_uavs": N_UAVS}


def task_title(task: str) -> str:
    """The heading of ``task`` in tables and figures."""
    return TASK_TITLES.get(task, GRID_TASKS[task])


def learners_of(task: str) -> tuple[str, ...]:
    """The learners the grid trains on ``task``."""
    return tuple(a for a in TASK_LEARNERS.get(task, LEARNERS) if a in LEARNERS)


def _spec(algo: str, task: str, seed: int, label: str, hyperparams: Mapping[str, Any], budget: int) -> RunSpec:
    return RunSpec(
        algo,
        seed=seed,
        budget=budget,
        eval_interval=EVAL_INTERVAL,
        label=label,
        hyperparams=dict(hyperparams),
        env_kwargs=task_env_kwargs(task),
        eval_episodes=EVAL_EPISODES,
    )


def tuning_specs(budget: int = BUDGET) -> list[RunSpec]:
    """The tuning runs: every candidate of every learner on the tuning task and seed (label ``tune-<candidate>``)."""
    return [
        _spec(algo, TUNING_TASK, TUNING_SEED, tuning_label(name), params, budget)
        for algo in LEARNERS
        for name, params in CANDIDATES[algo].items()
    ]


def tuning_label(candidate: str) -> str:
    """The run label of a tuning candidate."""
    return "tune-" + candidate.replace(",", "+")


def storage_of(out: Path, algo: str) -> optuna.storages.BaseStorage:
    """The journal storage of ``algo``'s tuning study under ``out``."""
    return journal_storage(out / "tune" / f"{algo}.log")


def trial_score(run_dir: Path) -> tuple[float, dict[str, float]]:
    """The zoo's score of a finished run (its last evaluation), and that evaluation's row."""
    rows = read_rows(run_dir / "evaluations.csv")
    if not rows:
        raise RuntimeError(f"{run_dir} has no evaluations")
    last = {key: float(value) for key, value in rows[-1].items() if value != ""}
    spec = json.loads((run_dir / "spec.json").read_text())
    max_steps = make_config(**spec["env_kwargs"]).max_steps
    return score_of(last["success_rate"], last["mean_steps_to_connect"], int(spec["eval_episodes"]), max_steps), last


def tune(out: Path, workers: int, budget: int = BUDGET, verbose: int = 1, **dispatch: Any) -> dict[str, str]:
    """
    Run the tuning stage (resumable) and record each candidate as a trial of its learner's study.

    :param out: the experiment's folder (runs under ``<out>/runs``, studies under ``<out>/tune``)
    :param workers: worker processes
    :param budget: env steps per trial
    :param dispatch: more :func:`~sb3_demaddpg.experiments.dispatch.pool.run_grid` keywords (``ray``, ``gpus_per_run``)
    :return: each learner's best candidate
    """
    specs = tuning_specs(budget)
    run_grid(specs, out / "runs", workers=workers, keep_buffer=False, verbose=verbose, **dispatch)
    best: dict[str, str] = {}
    for algo in LEARNERS:

        def score(name: str, algo: str = algo) -> tuple[float, dict[str, Any]]:
            spec = next(s for s in specs if s.algo == algo and s.label == tuning_label(name))
            value, last = trial_score(spec.run_dir(out / "runs"))
            return value, {key: last.get(key) for key in ("success_rate", "mean_steps_to_connect", "wall_time_s")}

        best[algo] = record_candidates(storage_of(out, algo), f"{algo}-{TUNING_TASK}", list(CANDIDATES[algo]), score)
    return best


def best_candidates(out: Path) -> dict[str, str]:
    """Each learner's best candidate, from the studies of a finished tuning stage."""
    return {
        algo: recorded_best(storage_of(out, algo), f"{algo}-{TUNING_TASK}", len(CANDIDATES[algo]), f"{algo} under {out}")
        for algo in LEARNERS
    }


def grid_specs(
    best: Mapping[str, str], seeds: Sequence[int] = GRID_SEEDS, budgets: Mapping[str, int] | None = None
) -> list[RunSpec]:
    """
    The grid's runs, task by task (jamming first), seed by seed.

    :param best: each learner's candidate on the jamming and hold tasks
    :param seeds: training seeds
    :param budgets: env steps per trained run of each task (default :data:`BUDGET`)
    """
    budgets = {**dict.fromkeys(GRID_TASKS, BUDGET), **(budgets or {})}
    specs = []
    for task in GRID_TASKS:
        for seed in seeds:
            for algo in learners_of(task):
                specs.append(_spec(algo, task, seed, task, CANDIDATES[algo][candidate_of(task, best[algo])], budgets[task]))
    return specs


def _keeps_buffer(spec: RunSpec) -> bool:
    return spec.label in KEEP_BUFFERS


def probe_spec(
    algo: str, task: str, label: str, overrides: Mapping[str, Any], seed: int = TUNING_SEED, budget: int = BUDGET
) -> RunSpec:
    """
    A probe: ``algo``'s grid settings on ``task`` (:func:`tuned_hyperparams`) with ``overrides``.

    :param algo: one of :data:`LEARNERS`
    :param task: a key of :data:`GRID_TASKS`
    :param label: names the probe (its folder's label is ``probe-<task>-<label>``)
    :param overrides: hyperparameters over the grid's
    :param seed: the training seed: the tuning seed to test a reading, others (never the grid's) to confirm one
    :param budget: env steps
    """
    if not overrides:
        raise ValueError("a probe needs at least one hyperparameter changed (--set key=value): else it is a grid run")
    if seed in GRID_SEEDS:
        raise ValueError(f"a probe's seed must not be one of the grid's seeds {GRID_SEEDS}, got {seed}")
    return _spec(algo, task, seed, f"probe-{task}-{label}", {**tuned_hyperparams(algo, task), **overrides}, budget)


def training_runs(out: Path) -> int:
    """
    The training runs of the whole experiment: the tuning's and the grid's, every probe under ``<out>/probes``, and
    one per any-n model (``<out>/any_n/<task>/summary.json``).

    :param out: the experiment's folder
    """
    planned = len(tuning_specs()) + len(grid_specs(dict.fromkeys(LEARNERS, "defaults")))
    return planned + len(list(out.glob("probes/*/*/*/*/spec.json"))) + len(list(out.glob("any_n/*/summary.json")))


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("stage", choices=("tune", "grid", "probe"))
    parser.add_argument("--out", type=Path, default=Path("results/tasks_learning"))
    add_dispatch_arguments(parser)
    parser.add_argument("--hold-budget", type=int, default=BUDGET, help="env steps per run on the hold task")
    parser.add_argument("--dry-run", action="store_true", help="print the runs and stop")
    parser.add_argument(
        "--tasks", nargs="+", choices=tuple(GRID_TASKS), default=tuple(GRID_TASKS), help="the grid's tasks, in this order"
    )
    parser.add_argument("--algo", choices=LEARNERS, help="probe: the learner")
    parser.add_argument("--task", choices=tuple(GRID_TASKS), help="probe: the task")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="probe: a hyperparameter")
    parser.add_argument("--label", help="probe: its name")
    parser.add_argument("--seeds", nargs="+", type=int, default=[TUNING_SEED], help="probe: training seeds")
    args = parser.parse_args(argv)
    if args.stage == "tune":
        specs = tuning_specs()
    elif args.stage == "grid":
        specs = grid_specs(best_candidates(args.out), budgets={"hold": args.hold_budget})
        specs = [spec for task in args.tasks for spec in specs if spec.label == task]
    else:
        missing = [f"--{name}" for name in ("algo", "task", "label") if getattr(args, name) is None]
        if missing:
            parser.error(f"probe needs {', '.join(missing)}")
        overrides = parse_overrides(args.set)
        specs = [probe_spec(args.algo, args.task, args.label, overrides, seed) for seed in args.seeds]
    trained = training_runs(args.out)
    new_probes = [s for s in specs if args.stage == "probe" and not (s.run_dir(args.out / "probes") / "spec.json").is_file()]
    if trained + len(new_probes) > MAX_TRAINING_RUNS:
        raise SystemExit(f"the experiment would make {trained + len(new_probes)} training runs, more than {MAX_TRAINING_RUNS}")
    if args.dry_run:
        folder = args.out / ("probes" if args.stage == "probe" else "runs")
        for spec in specs:
            print(spec.run_dir(folder), spec.budget, json.dumps(spec.hyperparams))
        print(f"{len(specs)} runs in this stage; {trained + len(new_probes)} training runs in the experiment")
        return
    if args.stage == "tune":
        for algo, name in tune(args.out, **dispatch_of(args)).items():
            print(f"{algo}: best candidate {name!r} ({CANDIDATES[algo][name]})")
    elif args.stage == "grid":
        # one pool for every task, so that no worker waits at a task's end; the hold task's replay buffers stay, so
        # that its budget can grow
        run_grid(specs, args.out / "runs", keep_buffer=_keeps_buffer, verbose=1, **dispatch_of(args))
    else:
        run_grid(specs, args.out / "probes", keep_buffer=False, verbose=1, **dispatch_of(args))


if __name__ == "__main__":
    main()

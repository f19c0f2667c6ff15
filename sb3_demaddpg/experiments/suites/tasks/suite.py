"""The learning grid of the new tasks: each learner tuned on the jamming task, then trained on every task over seeds.

Tasks: ``UAVClusterJam-v0``, ``UAVClusterHold-v0`` and ``UAVCluster-v0`` (:data:`GRID_TASKS`), and DE-MADDPG alone
on UAVCluster-v0 with neighbour sensing (``v0n``). Learners: DE-MADDPG, MADDPG and shared PPO (SuperSuit,
``black_death_v3`` where UAVs are lost). ``tasks_report`` evaluates the references (the planner, ``FlyToNavigator``,
random) on the same test episodes and writes the results page.

The stages of :class:`~sb3_demaddpg.experiments.suites.suite.Suite` (:data:`SUITE`):

1. ``tune``: one Optuna study per learner (a journal file, ``<out>/tune/<learner>.log``) whose trials are that
   learner's :data:`CANDIDATES`, the same number for each, trained on the jamming task with the tuning seed
   (:data:`TUNING_SEED`) and scored as the zoo's sweep scores a trial (:func:`~sb3_demaddpg.cluster.success_score` at
   the last evaluation). A finished trial is never run again.
2. ``grid``: every learner with its best candidate on the jamming and hold tasks (and ``v0n``), and with its
   defaults on ``UAVCluster-v0`` (whose defaults were tuned there), over :data:`GRID_SEEDS`, which tuning never
   used. The hold task's runs keep their replay buffers: ``--hold-budget`` extends them.
3. ``probe``: runs of a learner's grid settings with hyperparameters changed (``--set``), on the tuning seed to test
   a reading of a result, or on fresh seeds (``--seeds``, never the grid's) to confirm one, under ``<out>/probes/``
   (label ``probe-<task>-<label>``). Probes choose nothing the grid runs.
4. ``finished``, ``report``: the files to commit; the page (:mod:`~sb3_demaddpg.experiments.suites.tasks.report`).

Usage::

    python -m sb3_demaddpg.experiments.suites tasks tune --workers 2
    python -m sb3_demaddpg.experiments.suites tasks grid --workers 2
    python -m sb3_demaddpg.experiments.suites tasks grid --tasks v0 hold
    python -m sb3_demaddpg.experiments.suites tasks probe --algo demaddpg --task hold --set gamma=0.99 --label g0.99
    python -m sb3_demaddpg.experiments.suites tasks probe --algo demaddpg --task hold --set local_weight=0.1 \
        --label lw0.1 --seeds 600 601 602
    python -m sb3_demaddpg.experiments.suites tasks report --page docs/TASKS_RESULTS.md

``--dry-run`` prints the runs a stage would make. Every training run (tuning, grid, probes, and the any-n runs
whose ``<out>/any_n/<task>/summary.json`` is there) is counted against :data:`MAX_TRAINING_RUNS`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import optuna

from sb3_demaddpg.cluster.callbacks import score_of
from sb3_demaddpg.experiments.run.files import read_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.suite import Suite, SuiteTask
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
OUT = Path("results/tasks_learning")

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
"""Each learner's tuning candidates (hyperparameters over the runner's defaults): the same number for each. The one
the tuning chose is in the committed studies (``results/tasks_learning/tune``) and in ``zoo_configs/<algo>.yml``."""


def task_env_kwargs(task: str) -> dict[str, Any]:
    """The training env's fields of ``task`` (a key of :data:`GRID_TASKS`) at the grid's n, as JSON values."""
    return {**task_fields(GRID_TASKS[task]), **TASK_OVERRIDES.get(task, {}), "n_uavs": N_UAVS}


def task_title(task: str) -> str:
    """The heading of ``task`` in tables and figures."""
    return TASK_TITLES.get(task, GRID_TASKS[task])


def trial_score(run_dir: Path) -> tuple[float, dict[str, float]]:
    """The zoo's score of a finished run (its last evaluation), and that evaluation's row."""
    rows = read_rows(run_dir / "evaluations.csv")
    if not rows:
        raise RuntimeError(f"{run_dir} has no evaluations")
    last = {key: float(value) for key, value in rows[-1].items() if value != ""}
    spec = json.loads((run_dir / "spec.json").read_text())
    max_steps = make_config(**spec["env_kwargs"]).max_steps
    return score_of(last["success_rate"], last["mean_steps_to_connect"], int(spec["eval_episodes"]), max_steps), last


def success_trial(run_dir: Path) -> tuple[float, dict[str, Any]]:
    """
    A finished tuning run as a trial: the zoo's score of its last evaluation, and that evaluation's success rate,
    steps to connect and wall time as the trial's attributes.

    :param run_dir: the run's folder
    """
    value, last = trial_score(run_dir)
    return value, {key: last.get(key) for key in ("success_rate", "mean_steps_to_connect", "wall_time_s")}


def _study(algo: str, task: str) -> tuple[str, str]:
    return f"{algo}.log", f"{algo}-{task}"


def _extra_training_runs(out: Path) -> int:
    """One training run per any-n model (``<out>/any_n/<task>/summary.json``, ``benchmarks/any_n.py``)."""
    return len(list(out.glob("any_n/*/summary.json")))


def make_suite() -> Suite:
    """The suite of the module's constants (tests change a constant and make it again)."""
    return Suite(
        name="tasks",
        out=OUT,
        learners=LEARNERS,
        tasks={
            task: SuiteTask(
                env_kwargs=task_env_kwargs(task),
                title=task_title(task),
                learners=TASK_LEARNERS.get(task),
                tuned_on=None if task == "v0" else TUNING_TASK,
                keep_buffer=task in KEEP_BUFFERS,
            )
            for task in GRID_TASKS
        },
        seeds=GRID_SEEDS,
        tuning_seed=TUNING_SEED,
        tuning_tasks=(TUNING_TASK,),
        candidates=CANDIDATES,
        budget=BUDGET,
        eval_interval=EVAL_INTERVAL,
        eval_episodes=EVAL_EPISODES,
        max_training_runs=MAX_TRAINING_RUNS,
        score=success_trial,
        study=_study,
        extra_training_runs=_extra_training_runs,
    )


SUITE = make_suite()
"""The tasks suite."""


def learners_of(task: str) -> tuple[str, ...]:
    """The learners the grid trains on ``task``."""
    return SUITE.learners_of(task)


def tuning_label(candidate: str) -> str:
    """The run label of a tuning candidate."""
    return Suite.tuning_label(candidate)


def tuning_specs(budget: int = BUDGET) -> list[RunSpec]:
    """The tuning runs: every candidate of every learner on the tuning task and seed (label ``tune-<candidate>``)."""
    return SUITE.tuning_specs(budget)


def storage_of(out: Path, algo: str) -> optuna.storages.BaseStorage:
    """The journal storage of ``algo``'s tuning study under ``out``."""
    return SUITE.storage(out, algo, TUNING_TASK)


def tune(out: Path, workers: int, budget: int = BUDGET, verbose: int = 1, **dispatch: Any) -> dict[str, str]:
    """
    Run the tuning stage (resumable) and record each candidate as a trial of its learner's study.

    :param out: the experiment's folder (runs under ``<out>/runs``, studies under ``<out>/tune``)
    :param workers: worker processes
    :param budget: env steps per trial
    :param dispatch: more :func:`~sb3_demaddpg.experiments.dispatch.pool.run_grid` keywords (``ray``, ``gpus_per_run``)
    :return: each learner's best candidate
    """
    return SUITE.tune(out, workers, budget, verbose, **dispatch)[TUNING_TASK]


def best_candidates(out: Path = OUT) -> dict[str, str]:
    """Each learner's best candidate, from the studies of a finished tuning stage."""
    return SUITE.best_candidates(out)[TUNING_TASK]


def tuned_hyperparams(algo: str, task: str, out: Path = OUT) -> dict[str, Any]:
    """
    The hyperparameters the grid trains ``algo`` with on ``task``: its best candidate of the tuning under ``out`` on
    the tasks with neighbour sensing (jamming, hold, ``v0n``), its defaults on ``UAVCluster-v0``.

    :param algo: one of :data:`LEARNERS`
    :param task: a key of :data:`GRID_TASKS`
    :param out: the suite's folder, whose studies name the best candidates
    """
    return SUITE.tuned_hyperparams(algo, task, SUITE.needed_best(out, [task]) if task in SUITE.tasks else {})


def grid_specs(
    best: Mapping[str, str], seeds: Sequence[int] = GRID_SEEDS, budgets: Mapping[str, int] | None = None
) -> list[RunSpec]:
    """
    The grid's runs, task by task (jamming first), seed by seed.

    :param best: each learner's candidate on the jamming and hold tasks
    :param seeds: training seeds
    :param budgets: env steps per trained run of each task (default :data:`BUDGET`)
    """
    return SUITE.grid_specs({TUNING_TASK: dict(best)}, seeds=seeds, budgets=budgets)


def probe_spec(
    algo: str, task: str, label: str, overrides: Mapping[str, Any], seed: int = TUNING_SEED, budget: int = BUDGET,
    out: Path = OUT,
) -> RunSpec:  # fmt: skip
    """
    A probe: ``algo``'s grid settings on ``task`` (:func:`tuned_hyperparams`) with ``overrides``.

    :param algo: one of :data:`LEARNERS`
    :param task: a key of :data:`GRID_TASKS`
    :param label: names the probe (its folder's label is ``probe-<task>-<label>``)
    :param overrides: hyperparameters over the grid's
    :param seed: the training seed: the tuning seed to test a reading, others (never the grid's) to confirm one
    :param budget: env steps
    :param out: the suite's folder, whose studies name the best candidates
    """
    return SUITE.probe_spec(algo, task, label, overrides, SUITE.needed_best(out, [task]), seed, budget)


def training_runs(out: Path) -> int:
    """
    The training runs of the whole experiment: the tuning's and the grid's, every probe under ``<out>/probes``, and
    one per any-n model (``<out>/any_n/<task>/summary.json``).

    :param out: the experiment's folder
    """
    return SUITE.training_runs(out)


def main(argv: Sequence[str] | None = None) -> str:
    """
    The suite's command line (module docstring).

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    return SUITE.main(argv)


if __name__ == "__main__":
    main()

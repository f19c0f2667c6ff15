"""
DE-MADDPG's coordination on the UAV tasks: the options that should let it hold the network and close the gap to the
planner, each chosen on the tuning seed, then trained on fresh seeds.

Tasks: ``UAVClusterHold-v0``, ``UAVClusterJam-v0`` and ``UAVCluster-v0`` at n = 8, as the tasks suite trains them
(:mod:`~sb3_demaddpg.experiments.suites.tasks.suite`), and ``UAVClusterAll-v0`` (``all``: UAVCluster-v0's geometry,
every UAV seeing every other, the planner's whole input). Every run starts from DE-MADDPG's settings there: on the
tasks whose observations hold slots, the candidate the tasks suite chose on the jamming task (``sets,tf1``: one
network for every UAV, the neighbour slots read as a set, order-free critics, one update per 16 env steps); on
UAVCluster-v0, whose UAVs see only their own position, the defaults, as the tasks suite trains it. The candidates
change the same hyperparameters on every task: no per-task weight.

Candidates (:data:`CANDIDATES`), each trained on every tuning task with the tuning seed 105:

- ``defaults``: eq. (15)'s plain sum of the two critics (``decomposition="sum"``), the paper's;
- ``scaled``: each critic in units of its running own-move spread (``decomposition="scaled"``), one vote each;
- ``scaled,lw3``: the same with the local critic's vote three times the global one's (``local_weight=3``);
- ``scaled,lw3,n3``: step 2, the step-1 choice with 3-step returns (``n_steps=3``);
- ``scaled,lw3,demo``: step 4, the step-1 choice learning from the planner (:data:`DEMONSTRATIONS`: 20,000 of its
  transitions in the replay buffer from the start, and the critics' Q-filtered cloning of them).

One option is chosen for every task (the suite's ``shared_choice``): the pure-RL candidate with the best mean score
over hold, jam and v0 (:func:`chosen_candidate`); ``all`` is tuned on too, and measures each candidate there, but
does not choose. The grid (:func:`grid`) trains on :data:`GRID_SEEDS` (700-704), which no tuning used: the chosen
candidate on every task; the same with :data:`DEMONSTRATIONS` on :data:`DEMONSTRATION_TASKS`, in rows of their own
(label ``<task>-demo``); and shared PPO on the hold task at the tasks suite's settings there
(:data:`PPO_CANDIDATE`), the method DE-MADDPG is measured against.

The any-n hold model (one network for 4 to 64 UAVs, ``benchmarks/any_n.py``) trains the choice on
:data:`ANY_N_SEEDS`, each seed one training run of the suite.

Usage::

    python -m sb3_demaddpg.experiments.suites coordination tune --workers 2
    python -m sb3_demaddpg.experiments.suites coordination grid --workers 2
    python benchmarks/any_n.py --task hold --seeds 700 701 702 --budget 200000 --workers 2 \
        --hyperparams '{"train_freq": 1, "decomposition": "scaled", "local_weight": 3.0}' --out results/coordination/any_n/hold
    python -m sb3_demaddpg.experiments.suites coordination report

Every training run is counted against :data:`MAX_TRAINING_RUNS`, under its own folder :data:`OUT`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.suite import Suite, SuiteTask
from sb3_demaddpg.experiments.suites.tasks.suite import CANDIDATES as TASKS_CANDIDATES
from sb3_demaddpg.experiments.suites.tasks.suite import GRID_TASKS, N_UAVS, success_trial, task_env_kwargs
from uav_cluster.tasks import task_fields

TASKS = ("hold", "jam", "v0")
"""The tasks that choose the candidate, short names of the tasks suite's (:data:`~.tasks.suite.GRID_TASKS`)."""
ALL_UAVS_ID = "UAVClusterAll-v0"
TUNING_SEED = 105
GRID_SEEDS = (700, 701, 702, 703, 704)
BUDGET = 200_000
EVAL_INTERVAL = 5_000
EVAL_EPISODES = 100
MAX_TRAINING_RUNS = 80
OUT = Path("results/coordination")

BASE: dict[str, Any] = dict(TASKS_CANDIDATES["demaddpg"]["sets,tf1"])
"""DE-MADDPG's settings on the tasks with neighbour or all-UAV slots: the tasks suite's choice on the jamming task."""
FLAT_TASKS = ("v0",)
"""The tasks whose UAVs see their own position only (no slots for a set encoder): the defaults are their base."""
DEMONSTRATIONS: dict[str, Any] = {"demonstrations": 20_000, "bc_weight": 1.0}
"""Learning from the planner: 20,000 of its transitions (env steps, a tenth of the budget) recorded for each run
(:func:`~sb3_demaddpg.cluster.planner_demonstrations`), and the Q-filtered cloning term at weight 1 (the scaled
decomposition's values are in units of the critics' own-move spreads, so 1 is one vote)."""
CANDIDATES: dict[str, dict[str, dict[str, Any]]] = {
    "demaddpg": {
        "defaults": {},
        "scaled": {"decomposition": "scaled"},
        "scaled,lw3": {"decomposition": "scaled", "local_weight": 3.0},
        "scaled,lw3,n3": {"decomposition": "scaled", "local_weight": 3.0, "n_steps": 3},
        "scaled,lw3,demo": {"decomposition": "scaled", "local_weight": 3.0, **DEMONSTRATIONS},
    },
}
"""The candidates, over :data:`BASE`."""
DEMONSTRATION_TASKS = ("hold", "all")
"""The tasks whose grid trains the chosen candidate with :data:`DEMONSTRATIONS` too: the task that needs the team to
cooperate, and the view in which the planner's plan can be flown (its target has a row with demonstrations)."""
PPO_CANDIDATE = "defaults"
"""Shared PPO's candidate on the hold task: the tasks suite's choice (its committed study; a test reads it)."""
PPO_TASKS = ("hold",)
ANY_N_SEEDS = (700, 701, 702)
"""The any-n hold model's training seeds (``<out>/any_n/hold``)."""


def _tasks() -> dict[str, SuiteTask]:
    tasks = {task: SuiteTask(env_kwargs=task_env_kwargs(task), title=GRID_TASKS[task], tuned_on=task) for task in TASKS}
    tasks["all"] = SuiteTask(env_kwargs={**task_fields(ALL_UAVS_ID), "n_uavs": N_UAVS}, title=ALL_UAVS_ID, tuned_on="all")
    return tasks


def _base(algo: str, task: str) -> tuple[dict[str, Any], int | None]:
    if algo != "demaddpg":
        return {}, None  # shared PPO: the runner's settings, as the tasks suite trains it
    return ({} if task in FLAT_TASKS else dict(BASE)), None


def is_pure_rl(candidate: str) -> bool:
    """
    Whether a candidate learns from its own rollouts alone (no demonstrations).

    :param candidate: a name of :data:`CANDIDATES`
    """
    return "demonstrations" not in CANDIDATES["demaddpg"][candidate]


def chosen_candidate(scores: Mapping[str, Mapping[str, float]]) -> str:
    """
    The one candidate of every task: the best mean score over the tuning tasks, among the pure-RL candidates
    (:func:`is_pure_rl`) finished on all.

    :param scores: ``scores[candidate][task]``, the zoo's score of each finished tuning run
    """
    complete = {name: by_task for name, by_task in scores.items() if set(by_task) >= set(TASKS) and is_pure_rl(name)}
    if not complete:
        raise ValueError(f"no candidate has finished on every tuning task {TASKS}")
    return max(complete, key=lambda name: sum(complete[name][task] for task in TASKS) / len(TASKS))


def grid(suite: Suite, tasks: Sequence[str], best: Mapping[str, Mapping[str, str]]) -> list[RunSpec]:
    """
    The grid's runs (module docstring), task by task, seed by seed.

    :param suite: the coordination suite (or one with its tasks made smaller)
    :param tasks: the tasks, in this order
    :param best: the chosen candidate (the same on every task: the suite's ``shared_choice``)
    """
    specs = []
    for task in tasks:
        overrides = suite.candidates["demaddpg"][best[task]["demaddpg"]]
        for seed in suite.seeds:
            specs.append(suite.spec("demaddpg", task, seed, task, overrides))
            if task in DEMONSTRATION_TASKS:
                demonstrations = demonstration_overrides(suite)
                specs.append(suite.spec("demaddpg", task, seed, f"{task}-demo", {**overrides, **demonstrations}))
            if task in PPO_TASKS:
                specs.append(suite.spec("ppo", task, seed, task, TASKS_CANDIDATES["ppo"][PPO_CANDIDATE]))
    return specs


def demonstration_overrides(suite: Suite) -> dict[str, Any]:
    """
    The demonstration settings of ``suite``'s demonstration candidate (:data:`DEMONSTRATIONS` in the coordination
    suite; fewer where a test's suite records fewer).

    :param suite: the coordination suite (or one with its candidates made smaller)
    """
    candidate = next(c for c in suite.candidates["demaddpg"].values() if "demonstrations" in c)
    return {key: candidate[key] for key in DEMONSTRATIONS}


def any_n_runs(out: Path) -> int:
    """
    The any-n models' training runs under ``<out>/any_n``: every seed a summary names or a seed folder holds.

    :param out: the suite's folder
    """
    runs = 0
    for folder in (out / "any_n").glob("*"):
        seeds = {path.name.removeprefix("seed") for path in folder.glob("seed*") if path.is_dir()}
        summary = folder / "summary.json"
        if summary.is_file():
            seeds |= {str(seed) for seed in json.loads(summary.read_text())["seeds"]}
        runs += len(seeds)
    return runs


def _study(algo: str, task: str) -> tuple[str, str]:
    return f"{algo}-{task}.log", f"{algo}-{task}"


def make_suite() -> Suite:
    """The suite of the module's constants."""
    return Suite(
        name="coordination",
        out=OUT,
        learners=("demaddpg",),
        tasks=_tasks(),
        seeds=GRID_SEEDS,
        tuning_seed=TUNING_SEED,
        tuning_tasks=(*TASKS, "all"),
        candidates=CANDIDATES,
        budget=BUDGET,
        eval_interval=EVAL_INTERVAL,
        eval_episodes=EVAL_EPISODES,
        max_training_runs=MAX_TRAINING_RUNS,
        score=success_trial,
        study=_study,
        base=_base,
        task_in_tuning_label=True,
        grid=grid,
        shared_choice=chosen_candidate,
        extra_training_runs=any_n_runs,
    )


SUITE = make_suite()
"""The coordination suite."""

"""
MATD3 beside MADDPG, and DE-MADDPG with twin global critics, on the UAV tasks and four MPE2 scenarios.

Every run uses the settings and test episodes of the published grid it is compared with, so that its rows sit beside
the published ones:

- UAV tasks (:data:`UAV_TASKS`: ``UAVClusterJam-v0``, ``UAVClusterHold-v0``, n = 8): the tasks suite's grid
  (:mod:`~sb3_demaddpg.experiments.suites.tasks.suite`) trained MADDPG and DE-MADDPG with ``sets,tf1`` (one network
  for every UAV, the neighbour slots read as a set, order-free critics, one update per 16 env steps) on seeds
  :data:`UAV_SEEDS` (500-504), 200,000 env steps, 100 test episodes every 5,000 steps;
- MPE2 (:data:`MPE2_SCENARIOS`): the MPE2 suite's grid (:mod:`~sb3_demaddpg.experiments.suites.mpe2.suite`) trained
  MADDPG with its zoo entry (``zoo_configs/mpe2/maddpg.yml``, the shared defaults) on seeds :data:`MPE2_SEEDS`
  (801-805), 300,000 env steps, 100 test episodes every 25,000 steps.

The runs (:func:`grid`, made task by task, :data:`ORDER`):

1. MATD3 on the six tasks: MADDPG's settings there plus MATD3's own defaults (``policy_delay=2``,
   ``target_policy_noise=0.2``, ``target_noise_clip=0.5``; ``zoo_configs/mpe2/matd3.yml`` on MPE2), label as the
   published grid's;
2. DE-MADDPG with ``global_critics="twin"`` on ``UAVClusterHold-v0`` and ``simple_reference``, DE-MADDPG's grid
   settings there otherwise (label ``<grid label>-twin_global``);
3. MADDPG on ``simple_push`` again, the published grid's runs, for the head to head against MATD3 (the grid did not
   keep its models): their evaluations must equal the grid's in every column but the clocks;
4. MADDPG on ``UAVClusterHold-v0`` again, the same way: the models whose critics' over-estimation MATD3's and the
   twin global critics' are measured against (:mod:`~sb3_demaddpg.experiments.suites.matd3.overestimation`).

No run is tuned: the suite has no tuning seed. Its training runs are counted against :data:`MAX_TRAINING_RUNS`, in
its own folder :data:`OUT`.

Usage::

    python -m sb3_demaddpg.experiments.suites matd3 grid --workers 2
    python -m sb3_demaddpg.experiments.suites.matd3.overestimation
    git add -f $(python -m sb3_demaddpg.experiments.suites matd3 finished)
    python -m sb3_demaddpg.experiments.suites matd3 report
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.mpe2 import suite as mpe2_suite
from sb3_demaddpg.experiments.suites.suite import Suite, SuiteTask
from sb3_demaddpg.experiments.suites.tasks import suite as tasks_suite

UAV_TASKS = ("jam", "hold")
"""The UAV tasks, short names of the tasks suite's."""
MPE2_SCENARIOS = ("simple_spread_v4", "simple_speaker_listener_v4", "simple_reference_v3", "simple_push_v3")
UAV_SEEDS = tasks_suite.GRID_SEEDS
MPE2_SEEDS = mpe2_suite.GRID_SEEDS
UAV_SETTINGS: dict[str, Any] = dict(tasks_suite.CANDIDATES["maddpg"]["sets,tf1"])
"""MADDPG's and DE-MADDPG's settings on the UAV tasks in the tasks grid (over the runner's defaults)."""
MATD3_DEFAULTS: dict[str, Any] = {"policy_delay": 2, "target_policy_noise": 0.2, "target_noise_clip": 0.5}
"""MATD3's own keywords (its defaults, written out in every run's settings)."""
TWIN_GLOBAL: dict[str, Any] = {"global_critics": "twin"}
TWIN_TASKS = ("hold", "simple_reference_v3")
"""The tasks of DE-MADDPG with twin global critics."""
RERUNS: tuple[tuple[str, str], ...] = (("simple_push_v3", "maddpg"), ("hold", "maddpg"))
"""The published grid runs made again (task, algorithm), for the head to head and the over-estimation's reference."""
ORDER = ("jam", "hold", "simple_push_v3", "simple_reference_v3", "simple_spread_v4", "simple_speaker_listener_v4")
"""The order the tasks' runs are made in."""
MAX_TRAINING_RUNS = 50
OUT = Path("results/matd3")
LEARNERS = ("matd3", "demaddpg", "maddpg")


def _tasks() -> dict[str, SuiteTask]:
    uav = {
        task: SuiteTask(env_kwargs=tasks_suite.task_env_kwargs(task), title=tasks_suite.task_title(task)) for task in UAV_TASKS
    }
    mpe = {s: SuiteTask(env_id=mpe2_suite.env_id_of(s), env_kwargs=mpe2_suite.ENV_KWARGS, title=s) for s in MPE2_SCENARIOS}
    return {**uav, **mpe}


def grid_label(task: str) -> str:
    """The published grid's label of ``task``'s runs: the task's name (tasks grid) or ``grid`` (MPE2 grid)."""
    return task if task in UAV_TASKS else mpe2_suite.SUITE.grid_label or "grid"


def spec_of(suite: Suite, algo: str, task: str, seed: int, overrides: Mapping[str, Any], label: str | None = None) -> RunSpec:
    """
    One run: ``algo`` on ``task`` at its published grid's settings (hyperparameters, envs, budget, evaluations), with
    ``overrides``.

    :param suite: the MATD3 suite (or one with its tasks made smaller)
    :param algo: ``"matd3"``, ``"demaddpg"`` or ``"maddpg"``
    :param task: a task's short name
    :param seed: the training seed
    :param overrides: hyperparameters over the grid's
    :param label: the run's label (None: the published grid's)
    """
    the = suite.tasks[task]
    if task in UAV_TASKS:
        hyperparams: dict[str, Any] = dict(UAV_SETTINGS)
        n_envs, budget = None, tasks_suite.BUDGET
        eval_interval, eval_episodes = tasks_suite.EVAL_INTERVAL, tasks_suite.EVAL_EPISODES
    else:
        hyperparams, n_envs = mpe2_suite.zoo_settings(algo, task)
        budget, eval_interval, eval_episodes = mpe2_suite.BUDGET, mpe2_suite.EVAL_INTERVAL, mpe2_suite.EVAL_EPISODES
    if algo == "matd3" and task in UAV_TASKS:
        hyperparams.update(MATD3_DEFAULTS)
    return RunSpec(
        algo,
        seed=seed,
        budget=the.budget or budget,
        eval_interval=eval_interval,
        label=label or grid_label(task),
        hyperparams={**hyperparams, **overrides},
        env_kwargs=dict(the.env_kwargs),
        n_envs=n_envs,
        eval_episodes=eval_episodes,
        env_id=the.env_id,
    )


def seeds_of(task: str) -> tuple[int, ...]:
    """The published grid's seeds of ``task``."""
    return UAV_SEEDS if task in UAV_TASKS else MPE2_SEEDS


def grid(suite: Suite, tasks: Sequence[str], best: Mapping[str, Mapping[str, str]]) -> list[RunSpec]:
    """
    The suite's runs (module docstring), task by task in the order :data:`ORDER` gives them: on each task MATD3, then
    the twin global critics, then the reruns, so that the runs compared with each other finish close together (the
    over-estimation and the head to head need their models, which are not committed).

    :param suite: the MATD3 suite (or one with its tasks made smaller)
    :param tasks: the tasks
    :param best: unused (nothing is tuned)
    """
    specs = []
    for task in sorted(tasks, key=lambda t: ORDER.index(t) if t in ORDER else len(ORDER)):
        seeds = seeds_of(task)
        specs += [spec_of(suite, "matd3", task, seed, {}) for seed in seeds]
        if task in TWIN_TASKS:
            specs += [spec_of(suite, "demaddpg", task, seed, TWIN_GLOBAL, f"{grid_label(task)}-twin_global") for seed in seeds]
        specs += [spec_of(suite, algo, task, seed, {}) for rerun, algo in RERUNS if rerun == task for seed in seeds]
    return specs


def _no_score(run_dir: Path) -> tuple[float, dict[str, Any]]:
    raise RuntimeError("the matd3 suite tunes nothing")


def _study(algo: str, task: str) -> tuple[str, str]:
    return f"{algo}-{task}.log", f"{algo}-{task}"


def make_suite() -> Suite:
    """The suite of the module's constants."""
    return Suite(
        name="matd3",
        out=OUT,
        learners=LEARNERS,
        tasks=_tasks(),
        seeds=UAV_SEEDS,
        tuning_seed=None,
        tuning_tasks=(),
        candidates={algo: {"defaults": {}} for algo in LEARNERS},
        budget=tasks_suite.BUDGET,
        eval_interval=tasks_suite.EVAL_INTERVAL,
        eval_episodes=tasks_suite.EVAL_EPISODES,
        max_training_runs=MAX_TRAINING_RUNS,
        score=_no_score,
        study=_study,
        grid=grid,
        keep_all_buffers=False,
    )


SUITE = make_suite()
"""The MATD3 suite."""

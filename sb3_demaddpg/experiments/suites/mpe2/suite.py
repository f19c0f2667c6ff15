"""The MPE2 suite benchmark: MADDPG, DE-MADDPG and shared PPO on every MPE2 scenario, against random moves.

Every scenario of the team table (``sb3_demaddpg/pettingzoo/teams.yml``, the ids ``PettingZoo/mpe2-<scenario>-v0``) with
25-step episodes and the scenario's default arguments; every team learns (competitive scenarios are self-play).
Learners (:data:`LEARNERS`):

- ``maddpg``, ``demaddpg``: the entry of ``zoo_configs/mpe2/<algo>.yml`` (the algorithms' shared defaults, 8 envs;
  MADDPG on each agent's own reward);
- ``ppo``: shared PPO, one network for every agent (SuperSuit, with padding and an agent indicator,
  :func:`~sb3_demaddpg.pettingzoo.shared.shared_team_vec_env`), the runner's defaults (8 envs).

and the reference ``random`` (uniform moves, evaluated once per seed). Each run trains :data:`BUDGET` env steps and
is evaluated every :data:`EVAL_INTERVAL` steps on :data:`EVAL_EPISODES` test episodes from seed 1,000,000 on, with
every team's return summed over its members and per member.

The stages of :class:`~sb3_demaddpg.experiments.suites.suite.Suite` (:data:`SUITE`):

1. ``tune``: on :data:`TUNED_SCENARIOS` only, every learner's :data:`CANDIDATES` (the same number for each) on the
   tuning seed :data:`TUNING_SEED`, each recorded as a trial of an Optuna study per learner and scenario (journal
   files under ``<out>/tune``), scored by the team's summed return averaged over the last :data:`SCORE_EVALUATIONS`
   evaluations.
2. ``grid``: every scenario, learner and seed of :data:`GRID_SEEDS` (never the tuning seed), with the best candidate
   on the tuned scenarios and the defaults on the others; and random on the same seeds.
3. ``finished``: the files of every finished run (settings, state, evaluations), the ones to commit: an unfinished
   run is not, since its model and replay buffer are not committed and it could not resume elsewhere.
4. ``report``: the page (:mod:`~sb3_demaddpg.experiments.suites.mpe2.report`).

Usage::

    python -m sb3_demaddpg.experiments.suites mpe2 tune --workers 2
    python -m sb3_demaddpg.experiments.suites mpe2 grid --workers 2
    python -m sb3_demaddpg.experiments.suites mpe2 grid --tasks simple_tag_v4
    git add -f $(python -m sb3_demaddpg.experiments.suites mpe2 finished)
    python -m sb3_demaddpg.experiments.suites mpe2 report --page docs/MPE2_RESULTS.md

``--dry-run`` prints the runs a stage would make. The experiment makes at most :data:`MAX_TRAINING_RUNS` training
runs, tuning included.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import yaml

from sb3_demaddpg.experiments.run.files import read_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.suite import Suite, SuiteTask
from sb3_demaddpg.pettingzoo.ids import pettingzoo_id
from sb3_demaddpg.pettingzoo.teams import TEAMS_FILE

SCENARIOS: tuple[str, ...] = tuple(yaml.safe_load(TEAMS_FILE.read_text()))
"""Every MPE2 scenario of the team table, in its order."""
LEARNERS = ("maddpg", "demaddpg", "ppo")
REFERENCES = ("random",)
TUNED_SCENARIOS = ("simple_spread_v4", "simple_speaker_listener_v4")
TUNING_SEED = 800
GRID_SEEDS = (801, 802, 803, 804, 805)
BUDGET = 300_000
EVAL_INTERVAL = 25_000
EVAL_EPISODES = 100
SCORE_EVALUATIONS = 3
MAX_TRAINING_RUNS = 200
ZOO_DIR = Path("zoo_configs/mpe2")
OUT = Path("results/mpe2")
ENV_KWARGS: dict[str, Any] = {"max_cycles": 25}
"""The env keywords every run shares (the zoo entries' teams come with the ids)."""

_JOINT: dict[str, dict[str, Any]] = {
    "defaults": {},
    # the actor as fast as the critic
    "lr1e-3": {"learning_rate": 1e-3},
    # openai/maddpg's batch of 1,024 transitions and target update rate of 0.01
    "bs1024,tau0.01": {"batch_size": 1024, "tau": 0.01},
}
CANDIDATES: dict[str, dict[str, dict[str, Any]]] = {
    "maddpg": _JOINT,
    "demaddpg": _JOINT,
    # Shared PPO: the runner's defaults (gamma 0.99), the joint algorithms' discount, and a larger step
    "ppo": {"defaults": {}, "g0.95": {"gamma": 0.95}, "lr1e-3": {"learning_rate": 1e-3}},
}
"""Each learner's sweep candidates (hyperparameters over its defaults): the same number for each."""


def env_id_of(scenario: str) -> str:
    """The PettingZoo id of an MPE2 scenario (``simple_tag_v4`` -> ``PettingZoo/mpe2-simple_tag_v4-v0``)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario must be one of {list(SCENARIOS)}, got {scenario!r}")
    return pettingzoo_id(f"mpe2.{scenario}")


def zoo_settings(algo: str, scenario: str) -> tuple[dict[str, Any], int]:
    """
    The hyperparameters and ``n_envs`` of ``algo``'s zoo entry for ``scenario`` (``zoo_configs/mpe2/<algo>.yml``).

    :param algo: ``"maddpg"`` or ``"demaddpg"``
    :param scenario: one of :data:`SCENARIOS`
    """
    path = ZOO_DIR / f"{algo}.yml"
    entries = yaml.safe_load(path.read_text())
    entry = dict(entries[env_id_of(scenario)])
    for key in ("n_timesteps", "policy", "env_kwargs"):
        entry.pop(key, None)
    return entry, int(entry.pop("n_envs"))


def defaults_of(algo: str, scenario: str) -> tuple[dict[str, Any], int | None]:
    """The hyperparameters and ``n_envs`` a learner starts from on a scenario: its zoo entry, or the runner's defaults."""
    if algo in ("maddpg", "demaddpg"):
        return zoo_settings(algo, scenario)
    return {}, None


def learning_return(rows: Sequence[Mapping[str, str]], steps: int | None = None) -> float:
    """
    The summed return of the learning teams at one evaluation of ``evaluations.csv``: over its teams that are not
    fixed, the sum of each team's return summed over its members.

    :param rows: the run's rows
    :param steps: the evaluation (None: the last)
    """
    if not rows:
        raise ValueError("the run has no evaluations")
    at = rows[-1]["steps"] if steps is None else str(steps)
    values = [float(row["mean_return"]) for row in rows if row["steps"] == at and row["fixed"] == "0"]
    if not values:
        raise ValueError(f"the run has no evaluation at {at} steps")
    return float(np.sum(values))


def trial_score(run_dir: Path) -> tuple[float, dict[str, Any]]:
    """
    A sweep trial's value: the learning team's summed return averaged over the last :data:`SCORE_EVALUATIONS`
    evaluations of a finished run; and its attributes (that return at the end, the wall time).

    :param run_dir: the run's folder
    """
    rows = read_rows(run_dir / "evaluations.csv")
    steps = sorted({int(row["steps"]) for row in rows})
    if not steps or not json.loads((run_dir / "state.json").read_text())["finished"]:
        raise RuntimeError(f"{run_dir} is not finished")
    last = steps[-SCORE_EVALUATIONS:]
    value = float(np.mean([learning_return(rows, s) for s in last]))
    wall = float(next(row["wall_time_s"] for row in reversed(rows)))
    return value, {"final_return": learning_return(rows), "wall_time_s": wall, "steps": last}


def _study(algo: str, scenario: str) -> tuple[str, str]:
    return f"{algo}-{scenario}.log", f"{algo}-{scenario}"


SUITE = Suite(
    name="mpe2",
    out=OUT,
    learners=LEARNERS,
    tasks={
        scenario: SuiteTask(
            env_id=env_id_of(scenario),
            env_kwargs=ENV_KWARGS,
            title=scenario,
            tuned_on=scenario if scenario in TUNED_SCENARIOS else None,
        )
        for scenario in SCENARIOS
    },
    seeds=GRID_SEEDS,
    tuning_seed=TUNING_SEED,
    tuning_tasks=TUNED_SCENARIOS,
    candidates=CANDIDATES,
    budget=BUDGET,
    eval_interval=EVAL_INTERVAL,
    eval_episodes=EVAL_EPISODES,
    max_training_runs=MAX_TRAINING_RUNS,
    score=trial_score,
    study=_study,
    base=lambda algo, scenario: defaults_of(algo, scenario),
    references=REFERENCES,
    grid_label="grid",
)
"""The MPE2 suite."""


def tuning_label(candidate: str) -> str:
    """The run label of a sweep candidate."""
    return Suite.tuning_label(candidate)


def tuning_specs() -> list[RunSpec]:
    """The sweep's runs: every candidate of every learner on each tuned scenario, with the tuning seed."""
    return SUITE.tuning_specs()


def storage_of(out: Path, algo: str, scenario: str) -> optuna.storages.BaseStorage:
    """The journal storage of ``algo``'s sweep on ``scenario`` under ``out``."""
    return SUITE.storage(out, algo, scenario)


def tune(out: Path, workers: int, verbose: int = 1, **dispatch: Any) -> dict[str, dict[str, str]]:
    """
    Run the sweep (resumable) and record each candidate as a trial of its learner's study on each tuned scenario.

    :param out: the experiment's folder (runs under ``<out>/runs``, studies under ``<out>/tune``)
    :param workers: worker processes
    :param dispatch: more :func:`~sb3_demaddpg.experiments.dispatch.pool.run_grid` keywords (``ray``, ``gpus_per_run``)
    :return: the best candidate of each tuned scenario and learner
    """
    return SUITE.tune(out, workers, verbose=verbose, **dispatch)


def best_candidates(out: Path) -> dict[str, dict[str, str]]:
    """The best candidate of each tuned scenario and learner, from the studies of a finished sweep."""
    return SUITE.best_candidates(out)


def grid_specs(
    best: Mapping[str, Mapping[str, str]], scenarios: Sequence[str] = SCENARIOS, seeds: Sequence[int] = GRID_SEEDS
) -> list[RunSpec]:
    """
    The grid's runs, scenario by scenario, seed by seed: every learner and reference.

    :param best: the best candidate of each tuned scenario and learner (:func:`best_candidates`)
    :param scenarios: the scenarios
    :param seeds: the training seeds
    """
    return SUITE.grid_specs(best, scenarios, seeds)


def training_runs() -> int:
    """The training runs of the whole experiment: the sweep's and the grid's learners."""
    return SUITE.training_runs(OUT)


def finished_files(out: Path) -> list[Path]:
    """The settings, state and evaluations of every finished run under ``<out>/runs``."""
    return SUITE.finished_files(out)


def main(argv: Sequence[str] | None = None) -> str:
    """
    The suite's command line (module docstring).

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    return SUITE.main(argv)


if __name__ == "__main__":
    main()

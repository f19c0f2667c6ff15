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

Two stages, each a resumable call of the experiment runner (rerun the same command after an interruption):

1. ``tune``: on :data:`TUNED_SCENARIOS` only, every learner's :data:`CANDIDATES` (the same number for each) on the
   tuning seed :data:`TUNING_SEED`, each recorded as a trial of an Optuna study per learner and scenario (journal
   files under ``<out>/tune``), scored by the team's summed return averaged over the last :data:`SCORE_EVALUATIONS`
   evaluations.
2. ``grid``: every scenario, learner and seed of :data:`GRID_SEEDS` (never the tuning seed), with the best candidate
   on the tuned scenarios and the defaults on the others; and random on the same seeds.

Usage::

    python -m sb3_demaddpg.experiments.suites.mpe2.suite tune --workers 2 --out results/mpe2
    python -m sb3_demaddpg.experiments.suites.mpe2.suite grid --workers 2 --out results/mpe2
    python -m sb3_demaddpg.experiments.suites.mpe2.suite grid --scenarios simple_tag_v4 --out results/mpe2

``finished`` prints the files of every finished run (settings, state, evaluations), the ones to commit: an unfinished
run is not, since its model and replay buffer are not committed and it could not resume elsewhere::

    git add -f $(python -m sb3_demaddpg.experiments.suites.mpe2.suite finished --out results/mpe2)

``--dry-run`` prints the runs a stage would make. The experiment makes at most :data:`MAX_TRAINING_RUNS` training
runs, tuning included.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import yaml

from sb3_demaddpg.experiments.dispatch.pool import add_dispatch_arguments, dispatch_of, run_grid
from sb3_demaddpg.experiments.run.files import read_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.tuning.candidates import journal_storage, record_candidates, recorded_best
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


def candidate_of(scenario: str, best: Mapping[str, str], algo: str) -> str:
    """The candidate the grid runs: the sweep's best on a tuned scenario, the defaults elsewhere."""
    return best[algo] if scenario in TUNED_SCENARIOS else "defaults"


def _spec(algo: str, scenario: str, seed: int, label: str, candidate: str) -> RunSpec:
    if algo in REFERENCES:
        return RunSpec(algo, seed=seed, budget=0, eval_interval=EVAL_INTERVAL, label=label, env_kwargs=ENV_KWARGS,
                       eval_episodes=EVAL_EPISODES, env_id=env_id_of(scenario))  # fmt: skip
    hyperparams, n_envs = defaults_of(algo, scenario)
    return RunSpec(
        algo,
        seed=seed,
        budget=BUDGET,
        eval_interval=EVAL_INTERVAL,
        label=label,
        hyperparams={**hyperparams, **CANDIDATES[algo][candidate]},
        env_kwargs=ENV_KWARGS,
        n_envs=n_envs,
        eval_episodes=EVAL_EPISODES,
        env_id=env_id_of(scenario),
    )


def tuning_label(candidate: str) -> str:
    """The run label of a sweep candidate."""
    return "tune-" + candidate.replace(",", "+")


def tuning_specs() -> list[RunSpec]:
    """The sweep's runs: every candidate of every learner on each tuned scenario, with the tuning seed."""
    return [
        _spec(algo, scenario, TUNING_SEED, tuning_label(name), name)
        for scenario in TUNED_SCENARIOS
        for algo in LEARNERS
        for name in CANDIDATES[algo]
    ]


def storage_of(out: Path, algo: str, scenario: str) -> optuna.storages.BaseStorage:
    """The journal storage of ``algo``'s sweep on ``scenario`` under ``out``."""
    return journal_storage(out / "tune" / f"{algo}-{scenario}.log")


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


def tune(out: Path, workers: int, verbose: int = 1, **dispatch: Any) -> dict[str, dict[str, str]]:
    """
    Run the sweep (resumable) and record each candidate as a trial of its learner's study on each tuned scenario.

    :param out: the experiment's folder (runs under ``<out>/runs``, studies under ``<out>/tune``)
    :param workers: worker processes
    :param dispatch: more :func:`~sb3_demaddpg.experiments.dispatch.pool.run_grid` keywords (``ray``, ``gpus_per_run``)
    :return: the best candidate of each tuned scenario and learner
    """
    specs = tuning_specs()
    run_grid(specs, out / "runs", workers=workers, keep_buffer=False, verbose=verbose, **dispatch)
    best: dict[str, dict[str, str]] = {}
    for scenario in TUNED_SCENARIOS:
        best[scenario] = {}
        for algo in LEARNERS:

            def score(name: str, algo: str = algo, scenario: str = scenario) -> tuple[float, dict[str, Any]]:
                spec = next(
                    s for s in specs if s.algo == algo and s.label == tuning_label(name) and s.env_id == env_id_of(scenario)
                )
                return trial_score(spec.run_dir(out / "runs"))

            storage = storage_of(out, algo, scenario)
            best[scenario][algo] = record_candidates(storage, f"{algo}-{scenario}", list(CANDIDATES[algo]), score)
    return best


def best_candidates(out: Path) -> dict[str, dict[str, str]]:
    """The best candidate of each tuned scenario and learner, from the studies of a finished sweep."""
    return {
        scenario: {
            algo: recorded_best(
                storage_of(out, algo, scenario), f"{algo}-{scenario}", len(CANDIDATES[algo]), f"{algo} on {scenario}"
            )
            for algo in LEARNERS
        }
        for scenario in TUNED_SCENARIOS
    }


def grid_specs(
    best: Mapping[str, Mapping[str, str]], scenarios: Sequence[str] = SCENARIOS, seeds: Sequence[int] = GRID_SEEDS
) -> list[RunSpec]:
    """
    The grid's runs, scenario by scenario, seed by seed: every learner and reference.

    :param best: the best candidate of each tuned scenario and learner (:func:`best_candidates`)
    :param scenarios: the scenarios
    :param seeds: the training seeds
    """
    if TUNING_SEED in seeds:
        raise ValueError(f"the grid's seeds must not include the tuning seed {TUNING_SEED}")
    specs = []
    for scenario in scenarios:
        for seed in seeds:
            for algo in (*LEARNERS, *REFERENCES):
                candidate = "defaults" if algo in REFERENCES else candidate_of(scenario, best.get(scenario, {}), algo)
                specs.append(_spec(algo, scenario, seed, "grid", candidate))
    return specs


def training_runs() -> int:
    """The training runs of the whole experiment: the sweep's and the grid's learners."""
    return len(tuning_specs()) + len(GRID_SEEDS) * len(SCENARIOS) * len(LEARNERS)


def finished_files(out: Path) -> list[Path]:
    """The settings, state and evaluations of every finished run under ``<out>/runs``."""
    files = []
    for state in sorted((out / "runs").glob("*/*/PettingZoo+*/seed*/state.json")):
        if json.loads(state.read_text()).get("finished"):
            files += [state.parent / "spec.json", state, state.parent / "evaluations.csv"]
    return files


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("stage", choices=("tune", "grid", "finished"))
    parser.add_argument("--out", type=Path, default=Path("results/mpe2"))
    add_dispatch_arguments(parser)
    parser.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=SCENARIOS, help="the grid's, in this order")
    parser.add_argument("--dry-run", action="store_true", help="print the runs and stop")
    args = parser.parse_args(argv)
    if args.stage == "finished":
        print("\n".join(map(str, finished_files(args.out))))
        return
    if training_runs() > MAX_TRAINING_RUNS:
        raise SystemExit(f"the experiment would make {training_runs()} training runs, more than {MAX_TRAINING_RUNS}")
    if args.stage == "tune":
        specs = tuning_specs()
    else:
        tuned = [s for s in args.scenarios if s in TUNED_SCENARIOS]
        best = best_candidates(args.out) if tuned else {}
        specs = grid_specs(best, args.scenarios)
    if args.dry_run:
        for spec in specs:
            print(spec.run_dir(args.out / "runs"), spec.budget, json.dumps(spec.hyperparams))
        print(f"{len(specs)} runs in this stage; {training_runs()} training runs in the experiment")
        return
    if args.stage == "tune":
        for scenario, learners in tune(args.out, **dispatch_of(args)).items():
            for algo, name in learners.items():
                print(f"{scenario} {algo}: best candidate {name!r} ({CANDIDATES[algo][name]})")
    else:
        run_grid(specs, args.out / "runs", keep_buffer=False, verbose=1, **dispatch_of(args))


if __name__ == "__main__":
    main()

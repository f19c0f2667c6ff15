"""
Sweeps over named candidates, recorded as Optuna studies: each finished run of a candidate becomes one trial of its
learner's study (a journal file, so that a study survives an interruption and the next call adds only what is
missing), and the study's best trial names the candidate a grid then runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import optuna
from optuna.distributions import IntDistribution
from optuna.trial import FrozenTrial, TrialState

from sb3_demaddpg.experiments.tuning.studies import optuna_storage

MAX_CANDIDATES = 100
"""The range of a trial's parameter, the candidate's index: fixed, so that candidates added later keep the study's."""


def journal_storage(path: Path) -> optuna.storages.BaseStorage:
    """
    An Optuna journal storage in the ``.log`` file ``path``, its folder made (:func:`.studies.optuna_storage`).

    :param path: the journal file
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    return optuna_storage(str(path))


def record_candidates(
    storage: optuna.storages.BaseStorage,
    study_name: str,
    candidates: Sequence[str],
    score: Callable[[str], tuple[float, dict[str, Any]]],
    direction: Literal["minimize", "maximize"] = "maximize",
) -> str:
    """
    Add a trial for each candidate the study does not hold yet, and return the best candidate.

    :param storage: the study's storage
    :param study_name: the study
    :param candidates: the candidates' names, in a fixed order (a trial's parameter is the candidate's index)
    :param score: a candidate's value and the user attributes to keep with it (its run must be finished)
    :param direction: the study's direction
    :return: the best trial's candidate
    """
    study = optuna.create_study(study_name=study_name, storage=storage, load_if_exists=True, direction=direction)
    recorded = {trial.user_attrs["candidate"] for trial in study.get_trials(states=[TrialState.COMPLETE])}
    for index, name in enumerate(candidates):
        if name in recorded:
            continue
        value, attrs = score(name)
        study.add_trial(
            optuna.trial.create_trial(
                params={"candidate": index},
                distributions={"candidate": IntDistribution(0, MAX_CANDIDATES - 1)},
                value=value,
                user_attrs={**attrs, "candidate": name},
            )
        )
    return str(study.best_trial.user_attrs["candidate"])


def recorded_values(storage: optuna.storages.BaseStorage, study_name: str, n_candidates: int, what: str) -> dict[str, float]:
    """
    Each candidate's value in a study that holds a trial for every one of its ``n_candidates`` candidates.

    :param storage: the study's storage
    :param study_name: the study
    :param n_candidates: how many candidates it must hold
    :param what: the sweep's learner, in words, for the error of an unfinished one
    """
    trials = _complete(storage, study_name, n_candidates, what)
    return {str(trial.user_attrs["candidate"]): float(trial.value) for trial in trials if trial.value is not None}


def _complete(storage: optuna.storages.BaseStorage, study_name: str, n_candidates: int, what: str) -> list[FrozenTrial]:
    """The complete trials of a study that must hold ``n_candidates``."""
    try:
        trials = optuna.load_study(study_name=study_name, storage=storage).get_trials(states=[TrialState.COMPLETE])
    except KeyError:
        trials = []
    if len(trials) < n_candidates:
        raise RuntimeError(f"the tuning of {what} is not finished ({len(trials)} of {n_candidates} trials): run it first")
    return trials


def recorded_best(storage: optuna.storages.BaseStorage, study_name: str, n_candidates: int, what: str) -> str:
    """
    The best candidate of a study that holds a trial for every one of its ``n_candidates`` candidates.

    :param storage: the study's storage
    :param study_name: the study
    :param n_candidates: how many candidates it must hold
    :param what: the sweep's learner, in words, for the error of an unfinished one
    """
    _complete(storage, study_name, n_candidates, what)
    return str(optuna.load_study(study_name=study_name, storage=storage).best_trial.user_attrs["candidate"])

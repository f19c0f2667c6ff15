"""A run of the experiment runner: its settings (:class:`RunSpec`), validated at construction, and the columns of its CSVs."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_demaddpg.cluster.callbacks import EVAL_SEED  # the first test episode's seed; training seeds stay below it
from sb3_demaddpg.experiments.run.algorithms import ALGORITHMS, AlgorithmAdapter, get_algorithm
from sb3_demaddpg.experiments.run.configs import check_json
from sb3_demaddpg.experiments.run.targets import EnvTarget, env_target, families_in_words, players_of
from sb3_demaddpg.pettingzoo.shared import TeamEnvFacts

EPISODE_COLUMNS = (
    "episode",  # 1, 2, ... over all clusters, in the order they finished
    "steps",  # env steps trained when it finished
    "env",  # index of its cluster in the training VecEnv
    "length",  # its steps
    "team_return",  # global + sum of local rewards (the paper's total reward, Figs. 6 and 9)
    "success",  # 1 if the target was reached without a boundary failure, else 0
)
"""Columns of ``episodes.csv``."""

RUN_COLUMNS = ("algo", "label", "n_uavs", "connectivity", "seed", "n_envs", "budget")
"""Columns that :func:`read_evaluations` / :func:`read_episodes` add to say which run a row is from."""

_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
# Parts of a spec that may change between sessions of one run; everything else must match the folder's run
MUTABLE_FIELDS = ("budget", "eval_interval", "snapshot_steps")


def is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


@dataclass(frozen=True)
class RunSpec:
    """
    One run of the experiment runner.

    :param algo: algorithm name (see :mod:`sb3_demaddpg.experiments.run.algorithms`), e.g. ``"demaddpg"``
    :param seed: the run's seed (model, training env; its clusters start from seeds ``seed .. seed + n_envs - 1``)
    :param budget: env steps to train (SB3 ``num_timesteps``; one step moves every UAV of a cluster once);
        a multiple of ``n_envs``. Ignored by scripted algorithms, which are evaluated once at 0 steps
    :param eval_interval: evaluate every ``eval_interval`` env steps, and at the end; where it is not a multiple of
        ``n_envs``, at the first vectorised step at or after each multiple of it
    :param label: the variant's name (letters, digits, ``_.+-``), part of the run folder
    :param hyperparams: keyword arguments of the algorithm (JSON values; rl-zoo strings for Python objects); the
        algorithm's runner defaults (``default_hyperparams``) are filled in
    :param env_kwargs: ClusterConfig fields of the training env; the test env is the same with ``boundary="fail"``.
        With ``env_id``: the keywords of ``gym.make(env_id)``, the same for the training and the test env
    :param n_envs: clusters trained in parallel; None: the algorithm's default
    :param eval_episodes: test episodes per evaluation
    :param snapshot_steps: keep a copy of the model at the first evaluation at or after each of these env steps
    :param env_id: None: the UAV cluster (``env_kwargs`` are ClusterConfig fields). A PettingZoo id
        (``PettingZoo/<module>-v0``, :mod:`~sb3_demaddpg.experiments.run.targets`): the run trains on that env, and each
        evaluation writes every team's return
    """

    algo: str
    seed: int
    budget: int
    eval_interval: int
    label: str = "default"
    hyperparams: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int | None = None
    eval_episodes: int = 100
    snapshot_steps: tuple[int, ...] = ()
    env_id: str | None = None

    def __post_init__(self) -> None:
        adapter = get_algorithm(self.algo)
        hyperparams, env_kwargs = self._checked_settings(adapter)
        target = self._checked_target(adapter, env_kwargs)
        n_envs = self._checked_counts(adapter)
        for name, value in (
            ("hyperparams", hyperparams),
            ("env_kwargs", env_kwargs),
            ("n_envs", int(n_envs)),
            ("seed", int(self.seed)),
            ("budget", int(self.budget)),
            ("eval_interval", int(self.eval_interval)),
            ("snapshot_steps", tuple(sorted({int(s) for s in self.snapshot_steps}))),
        ):
            object.__setattr__(self, name, value)
        self.__dict__["target"] = target  # the cached_property's value

    def _checked_settings(self, adapter: AlgorithmAdapter) -> tuple[dict[str, Any], dict[str, Any]]:
        """The label, and the hyperparameters (the adapter's defaults filled in) and env keywords as JSON values."""
        if not (isinstance(self.label, str) and _LABEL.match(self.label)):
            raise ValueError(f"label must be letters, digits and '_.+-' (a folder name), got {self.label!r}")
        if not isinstance(self.hyperparams, Mapping):
            raise TypeError(f"hyperparams must be a mapping, got {type(self.hyperparams).__name__}")
        if not isinstance(self.env_kwargs, Mapping):
            raise TypeError(f"env_kwargs must be a mapping, got {type(self.env_kwargs).__name__}")
        hyperparams = check_json("hyperparams", {**adapter.default_hyperparams, **self.hyperparams})
        adapter.check_hyperparams(hyperparams)
        return hyperparams, check_json("env_kwargs", dict(self.env_kwargs))

    def _checked_target(self, adapter: AlgorithmAdapter, env_kwargs: dict[str, Any]) -> EnvTarget:
        """The env target of the run, one the algorithm plays, with the env's check of its keywords."""
        target = env_target(self.env_id, env_kwargs)  # a TypeError / ValueError naming a bad id or keyword
        if target.family not in adapter.families:
            raise ValueError(
                f"algorithm {self.algo!r} runs on {families_in_words(adapter.families)} only, not on {target.describe_env()}; "
                f"{players_of(target.family, ALGORITHMS)} do"
            )
        target.check()
        return target

    def _checked_counts(self, adapter: AlgorithmAdapter) -> int:
        """The checks of ``n_envs``, the seed, the budget, the evaluations and the snapshots; the run's ``n_envs``."""
        n_envs = adapter.default_n_envs if self.n_envs is None else self.n_envs
        if not (is_int(n_envs) and n_envs >= 1):
            raise ValueError(f"n_envs must be an int >= 1, got {n_envs!r}")
        if not (is_int(self.seed) and 0 <= self.seed <= EVAL_SEED - n_envs):
            raise ValueError(
                f"seed must be an int in [0, {EVAL_SEED - n_envs}] (test episodes start at {EVAL_SEED}), got {self.seed!r}"
            )
        for name, low in (("budget", 0), ("eval_interval", 1)):
            value = getattr(self, name)
            if not (is_int(value) and value >= low):
                raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
        if adapter.trains and self.budget % n_envs:
            why = "one vectorised step moves every cluster once"
            raise ValueError(f"budget must be a multiple of n_envs={n_envs} ({why}), got {self.budget}")
        if adapter.trains and self.budget < 1:
            raise ValueError(f"budget must be >= 1 env step for the trained algorithm {self.algo!r}, got {self.budget}")
        if not (is_int(self.eval_episodes) and self.eval_episodes >= 1):
            raise ValueError(f"eval_episodes must be an int >= 1, got {self.eval_episodes!r}")
        if not all(is_int(s) and s >= 1 for s in tuple(self.snapshot_steps)):
            raise ValueError(f"snapshot_steps must be ints >= 1, got {self.snapshot_steps!r}")
        return int(n_envs)

    @cached_property
    def target(self) -> EnvTarget:
        """What the run trains and is evaluated on (:mod:`~sb3_demaddpg.experiments.run.targets`)."""
        return env_target(self.env_id, self.env_kwargs)

    @property
    def adapter(self) -> AlgorithmAdapter:
        """The algorithm's adapter."""
        return get_algorithm(self.algo)

    @property
    def n_uavs(self) -> int:
        """UAVs per cluster (a run on the UAV cluster)."""
        return self._cluster_config("n_uavs").n_uavs

    @property
    def connectivity(self) -> str:
        """The connectivity target of the env (a run on the UAV cluster)."""
        return self._cluster_config("connectivity").connectivity

    def _cluster_config(self, name: str) -> Any:
        try:
            return self.target.cluster_config
        except AttributeError:
            raise AttributeError(
                f"{name} is a UAV cluster's; this run is on {self.target.describe_env()} (see n_agents and team_facts)"
            ) from None

    @property
    def team_facts(self) -> TeamEnvFacts:
        """The agents and teams of the PettingZoo env (a run with an ``env_id``)."""
        return self.target.team_facts

    @property
    def n_agents(self) -> int:
        """Agents moved by one env step: the UAVs of a cluster, or the agents of the PettingZoo env's joint view."""
        return self.target.n_agents

    @property
    def name(self) -> str:
        """The run's short name in log lines: ``<algo>/<label>/<n<n_uavs> or env>/seed<seed>``."""
        return self.run_dir("").as_posix()

    @property
    def test_env_kwargs(self) -> dict[str, Any]:
        """The keywords of the test env: on the UAV cluster, the training env's ClusterConfig fields with
        ``boundary="fail"``."""
        return self.target.test_env_kwargs

    def policy(self, model: BaseAlgorithm | None) -> Any:
        """
        What an evaluation of this run runs: ``model`` as a policy of the test env's joint view, or, for a scripted
        algorithm (``model`` None), its policy.

        :param model: the run's model
        """
        return self.target.policy(self.adapter, model, self.seed)

    def run_dir(self, out_dir: str | Path) -> Path:
        """
        The run's folder, ``<out_dir>/<algo>/<label>/n<n_uavs>/seed<seed>``; on a PettingZoo env,
        ``<out_dir>/<algo>/<label>/<env_id, "+" for "/">/seed<seed>``.

        :param out_dir: the experiment's output folder
        """
        return Path(out_dir) / self.algo / self.label / self.target.folder / f"seed{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        """The spec as JSON values."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunSpec:
        """
        A spec from :meth:`to_dict`'s output.

        :param data: the dict
        """
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown RunSpec field(s) {sorted(unknown)}")
        values = dict(data)
        if "snapshot_steps" in values:
            values["snapshot_steps"] = tuple(values["snapshot_steps"])
        return cls(**values)


class RunResult(NamedTuple):
    """What :func:`run` did."""

    spec: RunSpec
    run_dir: Path
    status: Literal["trained", "resumed", "skipped", "evaluated"]
    steps: int  # env steps trained
    episodes: int  # training episodes finished
    wall_time_s: float  # the run's wall time, all sessions
    final: dict[str, float]  # the last row of evaluations.csv

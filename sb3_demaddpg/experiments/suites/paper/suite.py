"""The paper grid: its variants (``main``, ``paper``, ``biconnected``) and the runs they make (:class:`PaperGrid`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_demaddpg.experiments.run.algorithms import get_algorithm
from sb3_demaddpg.experiments.run.configs import ZOO_ENV_ID, Settings, paper_settings, read_zoo_settings
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.suites.suite import Suite, SuiteTask
from uav_cluster.config import make_config

DEFAULT_ALGOS = ("demaddpg", "maddpg", "ppo", "fly_to_navigator", "random")
VARIANTS = ("main", "paper", "biconnected")
TABLE2_ALGOS = ("demaddpg", "maddpg")
"""The algorithms of the ``paper`` and ``biconnected`` variants."""
SNAPSHOT_FRACTIONS = (0.05, 0.15, 0.5, 1.0)
"""Fig. 7's model snapshots, as fractions of the budget (the paper: 500, 1,000, 3,000, 10,000 of 20,000 episodes)."""
GRID_LOG_COLUMNS = (
    "started",
    "elapsed_s",
    "workers",
    "cpus",
    "runs",
    "trained",
    "resumed",
    "skipped",
    "evaluated",
    "status",
    "command",
)


@dataclass(frozen=True)
class Variant:
    """One (algorithm, label) of the grid with its settings and role (``main``, ``paper``, ``biconnected``)."""

    algo: str
    label: str
    role: str
    settings: Settings
    ns: tuple[int, ...]


@dataclass(frozen=True)
class PaperGrid:
    """
    The paper reproduction's runs.

    :param algos: algorithm names
    :param seeds: seeds, the same for every method
    :param ns: numbers of UAVs of the main variants
    :param budget: env steps per trained run
    :param eval_interval: env steps between evaluations
    :param variants: which of :data:`VARIANTS`
    :param variant_n: n of the ``paper`` and ``biconnected`` variants (and of Figs. 6-11)
    :param eval_episodes: test episodes per evaluation
    :param zoo_dir: the folder of the zoo YAML files
    :param env_overrides: ClusterConfig fields for every run (not ``n_uavs``: see ``ns``)
    """

    algos: tuple[str, ...] = DEFAULT_ALGOS
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    ns: tuple[int, ...] = (8, 10, 12)
    budget: int = 200_000
    eval_interval: int = 10_000
    variants: tuple[str, ...] = VARIANTS
    variant_n: int = 8
    eval_episodes: int = 100
    zoo_dir: str = "zoo_configs"
    env_overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for algo in self.algos:
            get_algorithm(algo)
        unknown = set(self.variants) - set(VARIANTS)
        if unknown:
            raise ValueError(f"variants must be among {VARIANTS}, got {sorted(unknown)}")
        for name in ("algos", "seeds", "ns", "variants"):
            if not getattr(self, name):
                raise ValueError(f"{name} must not be empty")
            if len(set(getattr(self, name))) != len(getattr(self, name)):
                raise ValueError(f"{name} has duplicates: {getattr(self, name)}")
        if "n_uavs" in self.env_overrides:
            raise ValueError("env_overrides may not set n_uavs; the grid's ns (--n) and variant_n (--variant-n) do")
        make_config(**self.env_overrides)

    def main_settings(self, algo: str) -> tuple[str, Settings]:
        """
        The label and settings of ``algo``'s main variant: the zoo entry, else the defaults.

        :param algo: algorithm name
        """
        adapter = get_algorithm(algo)
        if not adapter.trains:
            return "defaults", Settings(source="scripted controller")
        zoo = read_zoo_settings(algo, self.zoo_dir)
        if zoo is not None:
            return "zoo", zoo
        path = Path(self.zoo_dir) / f"{algo}.yml"
        why = f"no {ZOO_ENV_ID} entry in {path}" if path.is_file() else f"{path} not found"
        return "defaults", Settings(source=f"defaults of {algo} and of the runner ({why})")

    def variant_list(self) -> list[Variant]:
        """Every (algorithm, label) of the grid."""
        out = []
        for algo in self.algos:
            label, settings = self.main_settings(algo)
            if "main" in self.variants:
                out.append(Variant(algo, label, "main", settings, tuple(self.ns)))
        for algo in (a for a in self.algos if a in TABLE2_ALGOS):
            label, settings = self.main_settings(algo)
            if "paper" in self.variants:
                out.append(Variant(algo, "paper", "paper", paper_settings(), (self.variant_n,)))
            if "biconnected" in self.variants:
                bi = settings.updated({"connectivity": "biconnected"}, source=f"{settings.source}, connectivity='biconnected'")
                out.append(Variant(algo, f"{label}-biconnected", "biconnected", bi, (self.variant_n,)))
        return out

    def snapshot_steps(self) -> tuple[int, ...]:
        """Fig. 7's snapshot points: :data:`SNAPSHOT_FRACTIONS` of the budget, rounded up to evaluation points."""
        k = self.eval_interval
        return tuple(sorted({max(k, math.ceil(f * self.budget / k) * k) for f in SNAPSHOT_FRACTIONS}))

    def specs(self) -> list[RunSpec]:
        """The runs: the main comparison at ``variant_n`` first, seed by seed, then the other n, then the variants."""
        variants = self.variant_list()
        keyed: list[tuple[tuple[int, int], int, RunSpec]] = []
        for v in variants:
            trains = get_algorithm(v.algo).trains
            for n in v.ns:
                for seed in self.seeds:
                    spec = RunSpec(
                        v.algo,
                        seed=seed,
                        budget=self.budget if trains else 0,
                        eval_interval=self.eval_interval,
                        label=v.label,
                        hyperparams=v.settings.hyperparams,
                        env_kwargs={**v.settings.env_kwargs, **self.env_overrides, "n_uavs": n},
                        n_envs=v.settings.n_envs,
                        eval_episodes=self.eval_episodes,
                        snapshot_steps=self.snapshot_steps() if trains else (),
                    )
                    order = (0 if v.role == "main" and n == self.variant_n else 1 if v.role == "main" else 2, seed)
                    keyed.append((order, len(keyed), spec))
        return [spec for *_, spec in sorted(keyed, key=lambda item: (item[0], item[1]))]


MAX_TRAINING_RUNS = 65
"""The paper suite's cap: its grid's trained runs (3 learners at 3 n, and 2 variants of 2 algorithms, over 5 seeds)."""


def _grid(suite: Suite, variants: Sequence[str], best: Mapping[str, Mapping[str, str]]) -> list[RunSpec]:
    return PaperGrid(variants=tuple(variants)).specs()  # no tuning: every run has its zoo settings


def _no_score(run_dir: Path) -> tuple[float, dict[str, Any]]:
    raise RuntimeError("the paper suite has no tuning")


def _no_study(algo: str, task: str) -> tuple[str, str]:
    raise RuntimeError("the paper suite has no tuning")


SUITE = Suite(
    name="paper",
    out=Path("results/paper"),
    learners=(*TABLE2_ALGOS, "ppo"),
    tasks={variant: SuiteTask(title=variant) for variant in VARIANTS},
    seeds=PaperGrid.seeds,
    tuning_seed=None,
    tuning_tasks=(),
    candidates={algo: {"defaults": {}} for algo in (*TABLE2_ALGOS, "ppo")},
    budget=PaperGrid.budget,
    eval_interval=PaperGrid.eval_interval,
    eval_episodes=PaperGrid.eval_episodes,
    max_training_runs=MAX_TRAINING_RUNS,
    score=_no_score,
    study=_no_study,
    references=("fly_to_navigator", "random"),
    grid=_grid,
    keep_all_buffers=True,
)
"""The paper suite: its tasks are the grid's variants (``main``, ``paper``, ``biconnected``), its settings the zoo's
and Table 2's (``python -m sb3_demaddpg.experiments.paper`` runs the same grid with every option of the paper's)."""

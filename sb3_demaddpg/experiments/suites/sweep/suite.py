"""
The sweep of the shared defaults: both algorithms, the same candidates and tuning seed, on UAVCluster-v0 at n = 8.

A candidate names the zoo sampler's parameters it changes from :data:`SWEEP_BASE` (the shared defaults before the
sweep; the winner of the sweep of ``results/tune``, ``buf1M,tf2,g0.95``, made through the zoo's tuning, is the shared
defaults now), converted to the algorithm's keywords by the zoo's converters. It is a tuning-only suite
(:class:`~sb3_demaddpg.experiments.suites.suite.Suite`): its ``tune`` stage trains every candidate of both algorithms
with the tuning seed through the experiment runner and records each finished run as a trial of the algorithm's study
(``<out>/tune/<algo>.log``, study ``<algo>-sweep``), scored as the tasks suite scores a trial (the success score at the
last evaluation); it has no grid. Every worker and Ray option of the runner applies (``--workers``, ``--ray``).

Usage::

    python -m sb3_demaddpg.experiments.suites sweep tune --workers 2
    python -m sb3_demaddpg.experiments.suites sweep report
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sb3_demaddpg.experiments.suites.suite import Suite, SuiteTask
from sb3_demaddpg.experiments.suites.tasks.suite import success_trial
from sb3_demaddpg.zoo import convert_demaddpg_params, convert_maddpg_params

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
"""Each candidate's sampler parameters over :data:`SWEEP_BASE`."""

LEARNERS = ("demaddpg", "maddpg")
TUNING_SEED = 105
BUDGET = 400_000
EVAL_INTERVAL = 20_000
EVAL_EPISODES = 100
N_UAVS = 8
MAX_TRAINING_RUNS = 12
"""The sweep's cap: every candidate of both algorithms once."""
OUT = Path("results/sweep")
_CONVERTERS = {"demaddpg": convert_demaddpg_params, "maddpg": convert_maddpg_params}


def candidate_params(algo: str, name: str) -> dict[str, Any]:
    """
    The full sampler parameters of candidate ``name`` for ``algo``.

    :param algo: ``"demaddpg"`` or ``"maddpg"``
    :param name: a key of :data:`CANDIDATES`
    """
    if algo not in ALGO_PARAMS:
        raise ValueError(f"algo must be one of {sorted(ALGO_PARAMS)}, got {algo!r}")
    if name not in CANDIDATES:
        raise ValueError(f"candidate must be one of {sorted(CANDIDATES)}, got {name!r}")
    return {**SWEEP_BASE, **ALGO_PARAMS[algo], **CANDIDATES[name]}


def candidate_hyperparams(algo: str, name: str) -> dict[str, Any]:
    """
    The algorithm's keywords of candidate ``name`` (the zoo's converter of its sampler parameters).

    :param algo: ``"demaddpg"`` or ``"maddpg"``
    :param name: a key of :data:`CANDIDATES`
    """
    return _CONVERTERS[algo](candidate_params(algo, name))


def _study(algo: str, task: str) -> tuple[str, str]:
    return f"{algo}.log", f"{algo}-sweep"


SUITE = Suite(
    name="sweep",
    out=OUT,
    learners=LEARNERS,
    tasks={"v0": SuiteTask(env_kwargs={"n_uavs": N_UAVS}, title="UAVCluster-v0")},
    seeds=(),
    tuning_seed=TUNING_SEED,
    tuning_tasks=("v0",),
    candidates={algo: {name: candidate_hyperparams(algo, name) for name in CANDIDATES} for algo in LEARNERS},
    budget=BUDGET,
    eval_interval=EVAL_INTERVAL,
    eval_episodes=EVAL_EPISODES,
    max_training_runs=MAX_TRAINING_RUNS,
    score=success_trial,
    study=_study,
)
"""The sweep suite (a tuning stage, no grid)."""

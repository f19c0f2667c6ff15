"""
Experiments, in wings:

- :mod:`~sb3_demaddpg.experiments.run`: one resumable runner (train, evaluate every K env steps on the test env, write
  CSVs, checkpoint) over an env target, and the algorithms it knows by name;
- :mod:`~sb3_demaddpg.experiments.dispatch`: many runs, on a local pool or on Ray;
- :mod:`~sb3_demaddpg.experiments.tuning`: candidates and Optuna studies;
- :mod:`~sb3_demaddpg.experiments.reporting`: statistics, figures, the gap to the planner;
- :mod:`~sb3_demaddpg.experiments.suites`: the paper, tasks, MPE2 and learn suites;
- :mod:`~sb3_demaddpg.experiments.diagnostics`: analyses of trained models and long runs.

The module paths from before the wings (``sb3_demaddpg.experiments.tasks_grid``, ...) stay importable and runnable
with ``python -m`` (:mod:`~sb3_demaddpg.experiments._moved`).

```python
from sb3_demaddpg.experiments import RunSpec, run_grid, read_evaluations

specs = [RunSpec("demaddpg", seed=s, budget=200_000, eval_interval=20_000, env_kwargs={"n_uavs": 8}) for s in range(5)]
run_grid(specs, "runs/learn", workers=2)  # run it again: finished runs are skipped, unfinished ones resumed
print(read_evaluations("runs/learn").groupby("steps").success_rate.mean())
```
"""

from sb3_demaddpg.cluster.shared import SharedPolicyAdapter, make_shared_ppo_env
from sb3_demaddpg.experiments import _moved
from sb3_demaddpg.experiments.dispatch.pool import run_grid
from sb3_demaddpg.experiments.run.algorithms import ALGORITHMS, AlgorithmAdapter, get_algorithm, register_algorithm
from sb3_demaddpg.experiments.run.configs import PAPER_TABLE2, Settings, paper_settings, parse_overrides, read_zoo_settings
from sb3_demaddpg.experiments.run.readers import find_runs, read_episodes, read_evaluations
from sb3_demaddpg.experiments.run.runner import EVAL_SEED, run
from sb3_demaddpg.experiments.run.spec import EPISODE_COLUMNS, RunResult, RunSpec
from sb3_demaddpg.experiments.run.targets import EVAL_COLUMNS
from sb3_demaddpg.pettingzoo.shared import shared_policy_vec_env

_moved.install()

__all__ = [
    "ALGORITHMS",
    "EPISODE_COLUMNS",
    "EVAL_COLUMNS",
    "EVAL_SEED",
    "PAPER_TABLE2",
    "AlgorithmAdapter",
    "RunResult",
    "RunSpec",
    "Settings",
    "SharedPolicyAdapter",
    "find_runs",
    "get_algorithm",
    "make_shared_ppo_env",
    "paper_settings",
    "parse_overrides",
    "read_episodes",
    "read_evaluations",
    "read_zoo_settings",
    "register_algorithm",
    "run",
    "run_grid",
    "shared_policy_vec_env",
]

"""
Experiments: one resumable runner (train, evaluate every K env steps on the test env, write CSVs, checkpoint),
the algorithms it knows by name, and the paper reproduction (``python -m sb3_demaddpg.experiments.paper``).

```python
from sb3_demaddpg.experiments import RunSpec, run_grid, read_evaluations

specs = [RunSpec("demaddpg", seed=s, budget=200_000, eval_interval=20_000, env_kwargs={"n_uavs": 8}) for s in range(5)]
run_grid(specs, "runs/learn", workers=2)  # run it again: finished runs are skipped, unfinished ones resumed
print(read_evaluations("runs/learn").groupby("steps").success_rate.mean())
```
"""

from sb3_demaddpg.cluster.shared import SharedPolicyAdapter, make_shared_ppo_env
from sb3_demaddpg.experiments.algorithms import ALGORITHMS, AlgorithmAdapter, get_algorithm, register_algorithm
from sb3_demaddpg.experiments.configs import PAPER_TABLE2, Settings, paper_settings, parse_overrides, read_zoo_settings
from sb3_demaddpg.experiments.grid import run_grid
from sb3_demaddpg.experiments.readers import find_runs, read_episodes, read_evaluations
from sb3_demaddpg.experiments.runner import EVAL_SEED, run
from sb3_demaddpg.experiments.spec import EPISODE_COLUMNS, RunResult, RunSpec
from sb3_demaddpg.experiments.targets import EVAL_COLUMNS
from sb3_demaddpg.pettingzoo.shared import shared_policy_vec_env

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

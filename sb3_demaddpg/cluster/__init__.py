"""The UAV-cluster glue: everything of ``sb3_demaddpg`` that knows :mod:`uav_cluster`.

The generic algorithm code (``common/``, ``maddpg/``, ``demaddpg/``) sees only spaces, infos and what an env declares
(``action_chart``, ``episode_flags``); the batched VecEnv over ``uav_cluster.ClusterSim`` and the evaluation callback
on the task's own metrics live here. The zoo and the experiments build on them.
"""

from sb3_demaddpg.cluster.callbacks import EVAL_SEED, ClusterEvalCallback, success_score
from sb3_demaddpg.cluster.demonstrations import planner_demonstrations, record_demonstrations
from sb3_demaddpg.cluster.vec_env import ClusterVecEnv, make_cluster_vec_env

__all__ = [
    "EVAL_SEED",
    "ClusterEvalCallback",
    "ClusterVecEnv",
    "make_cluster_vec_env",
    "planner_demonstrations",
    "record_demonstrations",
    "success_score",
]

"""DE-MADDPG and MADDPG for Stable-Baselines3."""

import uav_cluster  # noqa: F401  (registers the Gymnasium ids)

from sb3_demaddpg.vec_env import ClusterVecEnv, make_cluster_vec_env
from sb3_demaddpg.version import __version__

__all__ = ["ClusterVecEnv", "__version__", "make_cluster_vec_env"]

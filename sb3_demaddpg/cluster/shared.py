"""
Shared-policy training on the UAV cluster: every UAV of ``n_envs`` clusters as one entry of an SB3 VecEnv
(:func:`make_shared_ppo_env`, through SuperSuit), and a per-agent model as a joint-view policy
(:class:`SharedPolicyAdapter`) for :func:`uav_cluster.evaluate_cluster`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

import uav_cluster
from sb3_demaddpg.pettingzoo.shared import shared_policy_vec_env


def make_shared_ppo_env(n_envs: int, seed: int, **env_kwargs: Any) -> VecEnv:
    """
    ``n_envs`` clusters of ``uav_cluster.parallel_env(**env_kwargs)`` as one SB3 VecEnv with one entry per UAV
    (``n_envs * n_uavs`` entries; cluster c holds entries ``c * n .. c * n + n - 1``), through SuperSuit; with
    ``black_death_v3`` where UAVs are lost (``losses > 0``). A number of UAVs drawn per episode (``min_uavs``) is
    refused: SuperSuit needs every agent at each reset.

    :param n_envs: clusters
    :param seed: cluster c starts from seed ``seed + c``
    :param env_kwargs: ClusterConfig fields
    """
    parallel_env = uav_cluster.parallel_env(**env_kwargs)
    config = parallel_env.config
    if config.min_uavs:
        raise ValueError(
            f"min_uavs={config.min_uavs}: SuperSuit's per-agent VecEnv needs every agent at each reset, and black_death_v3 "
            "keeps agents that leave, not agents absent from the start; train shared PPO at one n_uavs"
        )
    return shared_policy_vec_env(parallel_env, n_envs, seed, black_death=config.losses > 0)


class SharedPolicyAdapter:
    """
    A per-agent (parameter-shared) SB3 model as a joint-view policy for :func:`uav_cluster.evaluate_cluster`:
    ``predict`` maps joint observations (B, n, obs_dim) or (n, obs_dim) to the model's action of every row.

    :param model: an SB3 model trained on one agent's observation and action spaces
    :param n_uavs: agents per cluster
    """

    def __init__(self, model: BaseAlgorithm, n_uavs: int) -> None:
        self.model = model
        self.n_uavs = n_uavs
        self.obs_dim = int(model.observation_space.shape[0])  # type: ignore[index]

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """
        Every agent's action from its own row, as SB3's ``predict``.

        :return: actions (B, n) discrete or (B, n, act_dim) continuous (no batch axis for one joint observation)
        """
        obs = np.asarray(observation)
        if obs.shape[-2:] != (self.n_uavs, self.obs_dim) or obs.ndim not in (2, 3):
            raise ValueError(f"observation must have shape ({self.n_uavs}, {self.obs_dim}) or (batch, ...), got {obs.shape}")
        actions, _ = self.model.predict(obs.reshape(-1, self.obs_dim), deterministic=deterministic)
        per_agent = tuple(self.model.action_space.shape or ())
        return np.asarray(actions).reshape(*obs.shape[:-1], *per_agent), state

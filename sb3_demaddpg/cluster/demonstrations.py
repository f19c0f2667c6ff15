"""
Demonstrations of a privileged controller (the planner) in a UAV task, stored as the algorithms store their own rollouts.

:func:`record_demonstrations` flies a :class:`~uav_cluster.evaluation.PrivilegedController` (by default
:class:`~uav_cluster.planner.CentralPlanner`) in a :class:`~sb3_demaddpg.cluster.ClusterVecEnv` and writes every
transition into a :class:`~sb3_demaddpg.common.buffers.MultiAgentReplayBuffer`: the observation before the step, the
next observation (the terminal one where an episode ended), the action one-hot, the team reward, the done flag, the
local and global rewards from the step infos, and the alive masks at s and s' where UAVs can leave. A model built
with ``demonstrations=`` that buffer starts learning with them in its replay buffer.

:func:`planner_demonstrations` records them for a model on a copy of its training env, in env steps: what the
experiments' runner does for a run whose hyperparameters hold ``demonstrations: <env steps>``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_demaddpg.cluster.vec_env import ClusterVecEnv
from sb3_demaddpg.common.buffers import MultiAgentReplayBuffer
from uav_cluster.evaluation import PrivilegedController


def record_demonstrations(
    env: ClusterVecEnv, n_steps: int, controller: PrivilegedController | None = None, seed: int | None = None
) -> MultiAgentReplayBuffer:
    """
    Fly ``controller`` in ``env`` for ``n_steps`` vectorised steps and return its transitions.

    :param env: the UAV task to fly, in its discrete action mode (the training id, as the model trains on); its number
        of clusters is the buffer's ``n_envs``, and a model that takes the demonstrations must train on as many
    :param n_steps: vectorised steps (``n_steps * env.num_envs`` transitions)
    :param controller: the privileged controller (None: ``CentralPlanner()``, the planner extra)
    :param seed: seeds ``env`` before its first reset (None: as it is)
    :return: a buffer of exactly the recorded transitions (``buffer_size = n_steps * env.num_envs``)
    """
    if not isinstance(env, ClusterVecEnv):
        raise ValueError(
            f"env must be a ClusterVecEnv (a UAV task the planner can fly, make_cluster_vec_env), got {type(env).__name__}"
        )
    if env.config.action_mode != "discrete":
        raise ValueError(
            f"demonstrations are recorded in the discrete action mode, as the algorithms store one-hot moves; "
            f"env has action_mode={env.config.action_mode!r}"
        )
    if not isinstance(n_steps, int | np.integer) or isinstance(n_steps, bool) or n_steps < 1:
        raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
    if controller is None:
        from uav_cluster.planner import CentralPlanner

        controller = CentralPlanner()
    n_envs = env.num_envs
    leave = env.agents_can_leave
    buffer = MultiAgentReplayBuffer(
        int(n_steps) * n_envs, env.observation_space, env.action_space, device="cpu", n_envs=n_envs, agents_leave=leave
    )
    if seed is not None:
        env.seed(seed)
    obs = np.asarray(env.reset())
    alive = np.stack([info["alive"] for info in env.reset_infos]).astype(bool)
    controller.begin(env.sim, np.arange(n_envs))
    moves = np.eye(int(env.action_space.nvec.max()), dtype=np.float32)  # type: ignore[attr-defined]
    for _ in range(int(n_steps)):
        actions = np.asarray(controller.act(env.sim))
        buffer_action = moves[actions]
        buffer_action[~alive] = 0.0  # a departed UAV's action is stored as zeros, as the algorithms store it
        stepped, rewards, dones, infos = env.step(actions)
        new_obs = np.asarray(stepped)
        if leave:
            buffer.set_obs_alive(alive)
        buffer.add(obs, _next_observations(new_obs, dones, infos), buffer_action, rewards, dones, infos)
        alive = np.stack([info["alive"] for info in infos]).astype(bool)
        done = np.flatnonzero(dones)
        if done.size:
            alive[done] = np.stack([env.reset_infos[i]["alive"] for i in done]).astype(bool)
            controller.begin(env.sim, done)
        obs = new_obs
    return buffer


def planner_demonstrations(env: Any, env_steps: Any, seed: int) -> MultiAgentReplayBuffer:
    """
    The planner's demonstrations for a model that trains on ``env``: ``env_steps`` transitions, flown in a fresh copy
    of ``env`` (same config and number of clusters) so that ``env`` itself is not stepped.

    :param env: the model's training env, a :class:`~sb3_demaddpg.cluster.ClusterVecEnv`
    :param env_steps: transitions to record (env steps: one step of one cluster), a multiple of ``env.num_envs``
    :param seed: seeds the copy's clusters (cluster i starts from ``seed + i``)
    """
    if not isinstance(env, ClusterVecEnv):
        raise ValueError(
            "demonstrations are flown by the planner in a UAV task: the training env must be a ClusterVecEnv, "
            f"got {type(env).__name__}"
        )
    if not isinstance(env_steps, int | np.integer) or isinstance(env_steps, bool) or env_steps < env.num_envs:
        raise ValueError(f"demonstrations must be an int of env steps >= the {env.num_envs} clusters, got {env_steps!r}")
    if env_steps % env.num_envs:
        raise ValueError(
            f"demonstrations must be a multiple of the {env.num_envs} clusters (every cluster flies as many steps), "
            f"got {env_steps}"
        )
    copy = ClusterVecEnv(env.num_envs, config=env.config)
    try:
        return record_demonstrations(copy, int(env_steps) // env.num_envs, seed=seed)
    finally:
        copy.close()


def _next_observations(new_obs: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
    """The next observations as the buffer stores them: the terminal observation where an episode ended."""
    next_obs = new_obs.copy()
    for i in np.flatnonzero(dones):
        next_obs[i] = infos[i]["terminal_observation"]
    return next_obs

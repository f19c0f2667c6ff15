"""
# UAV cluster: rebuild a connected communication network

A cluster of ``n`` UAVs loses its communication network at the failure instant t0. Each UAV
knows only its own position relative to a *virtual navigator*, the point that keeps flying the
cluster's last common velocity v_o(t0) from its last common barycentre p_o(t0). The UAVs must
move so that the network of links (two UAVs are linked when they are at most ``comm_range``
apart) becomes connected again, inside a cube that moves with the navigator.

| | |
|---|---|
| Import | ``import uav_cluster``; ``gym.make("uav_cluster:UAVCluster-v0")`` |
| Gymnasium ids | ``UAVCluster-v0`` (training: walls rebound), ``UAVClusterTest-v0`` (test: a wall ends it); see Tasks |
| PettingZoo | ``uav_cluster.parallel_env(**config)``, ``uav_cluster.env(**config)`` (AEC) |
| Batched core | ``uav_cluster.ClusterSim(config, num_clusters)`` |
| Agents | ``n_uavs`` (default 8; 2..128) |
| Joint observation | ``Box(-1, 1, (n, 3), float32)``: positions relative to the navigator, cluster frame, / half the cube |
| Joint action | ``MultiDiscrete([6] * n)`` (default); ``Box(-1, 1, (n, 3), float32)`` for ``"polar"`` / ``"cartesian"`` |
| Reward | global (eq. 19) + sum of local (eq. 20); the parts in ``info["global_reward"]``, ``info["local_rewards"]`` |

## Model

Positions live in the cluster frame of the paper (eq. 1-6; :mod:`uav_cluster.frames`): x along
v_o(t0), z down in the vertical plane, y to the right. An action is a UAV's velocity relative to
the navigator in that frame; ``info["world_velocity_commands"]`` is the NED velocity a UAV's
flight controller would be sent (``v = v_o + M^T v'``). Initial positions are uniform in the
cube, redrawn while the network is already connected. An episode ends when the target is
reached (``terminated``, ``is_success``), when a UAV hits the wall of the test env
(``terminated``, not a success, even if the network connected in the same step), or after
``max_steps`` steps (``truncated``).

Discrete actions: 0 = +x, 1 = -x, 2 = +y, 3 = -y, 4 = +z (down), 5 = -z (up), at ``v_max``.

Rewards of UAV i at distance d_i from the navigator, with l_max = ``shaping_radius`` (default:
the link range): ``-exp(d_i / sigma1)`` if d_i > l_max and it did not get closer,
``exp(d_i / sigma2)`` if d_i > l_max and it got closer (with ``shaping="progress"``, the default,
times the fraction of ``v_max * dt`` it flew inwards, so that creeping in earns nothing extra),
0 inside l_max (eq. 18); plus ``r_c``
if it tried to leave the cube (eq. 20). The global reward is ``r2`` on the step the target is
reached (eq. 19). ``sigma1 <= sigma2`` is enforced: otherwise flying in and out of l_max earns
reward forever.

## Arguments

Every field of :class:`~uav_cluster.config.ClusterConfig` is a keyword of every face; its docstring
is the one list of the fields, their defaults (the task ``UAVCluster-v0``) and what each allows.

## The planner

``uav_cluster.CentralPlanner()`` is a near-optimal centralised planner with full information
(:mod:`uav_cluster.planner`; Clarabel from the extra ``[planner]``): the reference every
results table measures an optimality gap against. It is a
:class:`~uav_cluster.evaluation.PrivilegedController`, which
:func:`~uav_cluster.evaluation.evaluate_cluster` shows the simulator instead of observations.

## Scenario hooks

One step (:meth:`ClusterSim.step`) serves every task; disturbances (what an episode draws at reset,
which links are down, which UAVs are alive), the observation and its published layout, and the
task's reward, termination and success are the hooks of :mod:`uav_cluster.scenario`.

## Tasks

``UAVClusterJam-v0`` / ``UAVClusterJamTest-v0`` (jamming) and ``UAVClusterHold-v0`` /
``UAVClusterHoldTest-v0`` (UAV loss, a network to hold) observe with
``observation="neighbours"``: rows of ``5 + 4 K`` values (:class:`uav_cluster.scenario.NeighbourSensing`).
Each registered id is a frozen set of fields (:mod:`uav_cluster.tasks`); keywords override them.
The jamming task adds a jammer that crosses the cluster where it gathers (SINR links, every episode
certified solvable by a rally formation, :mod:`uav_cluster.formations`), a 5 m separation and
neighbour sensing. The hold task runs to the horizon while two UAVs are lost, with the same
separation and sensing; its success is the survivors connected at the horizon.
``UAVClusterAll-v0`` / ``UAVClusterAllTest-v0`` are UAVCluster-v0's geometry with
``observation="all"``: rows of ``5 + 4 (n - 1)`` values, every other UAV of the episode in a slot,
nearest first (:class:`uav_cluster.scenario.AllUAVs`). There a UAV sees what the planner sees, so
the gap to the planner measures the learner, not missing information.

## Version history

- v0: initial release (paper Table 1 defaults).
- ``UAVClusterJam-v0``, ``UAVClusterHold-v0`` (and their test ids): initial release.
- ``UAVClusterAll-v0`` (and its test id): initial release.
"""

import gymnasium as gym

from uav_cluster.config import ClusterConfig, RadioModel, make_config
from uav_cluster.controllers import FlyToNavigator, RandomController
from uav_cluster.evaluation import ClusterEvaluation, PrivilegedController, evaluate_cluster
from uav_cluster.gym_env import UAVClusterEnv
from uav_cluster.planner import CentralPlanner
from uav_cluster.scenario import (
    AllUAVs,
    ConnectOnce,
    Disturbance,
    HoldNetwork,
    Jammer,
    LinkDropout,
    NeighbourSensing,
    Observation,
    ObservationLayout,
    OwnPosition,
    Task,
    UAVLoss,
)
from uav_cluster.sim import ClusterSim, ClusterStep, StepResult
from uav_cluster.tasks import TASKS, task_config

__all__ = [
    "TASKS",
    "AllUAVs",
    "CentralPlanner",
    "ClusterConfig",
    "ClusterEvaluation",
    "ClusterSim",
    "ClusterStep",
    "ConnectOnce",
    "Disturbance",
    "FlyToNavigator",
    "HoldNetwork",
    "Jammer",
    "LinkDropout",
    "NeighbourSensing",
    "Observation",
    "ObservationLayout",
    "OwnPosition",
    "PrivilegedController",
    "RadioModel",
    "RandomController",
    "StepResult",
    "Task",
    "UAVClusterEnv",
    "UAVLoss",
    "evaluate_cluster",
    "make_config",
    "task_config",
]

for _env_id, _kwargs in TASKS.items():
    if _env_id not in gym.registry:
        # No max_episode_steps: ClusterConfig.max_steps alone truncates.
        gym.register(id=_env_id, entry_point="uav_cluster.gym_env:UAVClusterEnv", kwargs=_kwargs)

# PettingZoo faces (after the registration above, as they import nothing of it).
from uav_cluster.parallel_env import UAVClusterParallelEnv, env, parallel_env  # noqa: E402

__all__ += ["UAVClusterParallelEnv", "env", "parallel_env"]

"""The registered tasks: each Gymnasium id is a frozen set of :class:`~uav_cluster.config.ClusterConfig` fields.

A task's fields never change once released (a different task is a new id); keywords of ``gym.make`` and of every face
override them. Each task has a training id (walls rebound, collisions are punished) and a test id (a wall or a
collision ends the episode as a failure).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from uav_cluster.config import ClusterConfig, make_config
from uav_cluster.radio import RadioModel

__all__ = ["ALL_UAVS", "HOLDING", "JAMMING", "TASKS", "task_config", "task_fields"]

#: UAVCluster-v0's geometry with a jammer that crosses the cluster where it gathers, a 5 m separation and neighbour
#: sensing. The noise power makes the radio's range 30 m, as ``comm_range`` is on UAVCluster-v0.
JAMMING: dict[str, Any] = {
    "comm_range": RadioModel.with_range(30.0),
    "jammer_power_w": 0.04,
    "jammer_window": (10, 40),
    "jammer_offset": 10.0,
    "separation": 5.0,
    "observation": "neighbours",
    "neighbour_slots": 4,
}

#: Hold the survivors' network to the horizon while two UAVs are lost, with a 5 m separation and neighbour sensing.
HOLDING: dict[str, Any] = {
    "task": "hold",
    "max_steps": 200,
    "losses": 2,
    "loss_window": (40, 120),
    "separation": 5.0,
    "observation": "neighbours",
    "neighbour_slots": 4,
}

#: UAVCluster-v0's geometry, each UAV seeing every UAV's relative position (the planner's whole input there).
ALL_UAVS: dict[str, Any] = {"observation": "all"}

#: Every registered id and its fields (over the ClusterConfig defaults).
TASKS: dict[str, dict[str, Any]] = {
    "UAVCluster-v0": {"boundary": "rebound"},
    "UAVClusterTest-v0": {"boundary": "fail"},
    "UAVClusterJam-v0": {**JAMMING, "boundary": "rebound"},
    "UAVClusterJamTest-v0": {**JAMMING, "boundary": "fail"},
    "UAVClusterHold-v0": {**HOLDING, "boundary": "rebound"},
    "UAVClusterHoldTest-v0": {**HOLDING, "boundary": "fail"},
    "UAVClusterAll-v0": {**ALL_UAVS, "boundary": "rebound"},
    "UAVClusterAllTest-v0": {**ALL_UAVS, "boundary": "fail"},
}


def task_config(env_id: str, **overrides: Any) -> ClusterConfig:
    """
    The config of a registered task, with some fields overridden (as ``gym.make(env_id, **overrides)`` makes it).

    :param env_id: one of :data:`TASKS`
    :param overrides: ClusterConfig fields
    """
    if env_id not in TASKS:
        raise ValueError(f"env_id must be one of {sorted(TASKS)}, got {env_id!r}")
    return make_config(ClusterConfig(**TASKS[env_id]), **overrides)


def task_fields(env_id: str) -> dict[str, Any]:
    """
    The fields of a registered task as JSON values: a RadioModel as a dict of its fields, pairs as lists.
    ``make_config(**task_fields(env_id))`` equals ``task_config(env_id)``.

    :param env_id: one of :data:`TASKS`
    """
    if env_id not in TASKS:
        raise ValueError(f"env_id must be one of {sorted(TASKS)}, got {env_id!r}")
    return {
        key: asdict(value) if isinstance(value, RadioModel) else list(value) if isinstance(value, tuple) else value
        for key, value in TASKS[env_id].items()
    }

"""Scenario hooks: the named extension points that :meth:`ClusterSim.step <uav_cluster.sim.ClusterSim.step>` calls.

The step is one definition of the dynamics for every task. A task changes it only through these hooks, as a VMAS
scenario does through ``BaseScenario`` and an MPE2 scenario through its ``Scenario`` class:

- :class:`Disturbance`: what an episode draws at reset (:meth:`Disturbance.reset`, from a random stream of its own,
  so that one seed gives the same initial positions on every task), what takes links down in a step
  (:meth:`Disturbance.links_up`), the interference each UAV receives (:meth:`Disturbance.interference`), and which
  UAVs are alive (:meth:`Disturbance.alive`). :class:`LinkDropout` (``ClusterConfig.link_dropout``),
  :class:`UAVLoss` (``losses``) and :class:`Jammer` (``jammer_power_w``) are the ones there are.
- :class:`Observation`: what a UAV observes, with its published :class:`ObservationLayout` (own part, neighbour
  slots, masks), so that an algorithm can tell a set observation from a flat one. :class:`OwnPosition` is the
  paper's; :class:`NeighbourSensing` adds the interference, the alive flag and the linked neighbours;
  :class:`AllUAVs` the same with every other UAV of the episode in place of the linked neighbours.
- :class:`Task`: the reward, termination and success of a step. :class:`ConnectOnce` is the paper's (eq. 18-20, the
  episode ends at the first connection); :class:`HoldNetwork` runs to the horizon, terminates only on failure, and
  the simulator truncates it at ``max_steps``.

Every hook is batch-first: positions ``(B, n, 3)``, masks ``(B, n)`` and ``(B, n, n)``, flags ``(B,)``. The alive
mask is respected by the graph (a dead UAV has no link and is no part of the target), the rewards (0), the
observations (a row of zeros) and the dynamics (it no longer moves).

Adding a disturbance is one subclass with :meth:`Disturbance.from_config` reading its ``ClusterConfig`` field, listed
in :data:`DISTURBANCES`; the step is not edited.


The package: :mod:`.hooks` (the hooks' base classes and their inputs), :mod:`.disturbances`, :mod:`.observations`
and :mod:`.objectives` (the tasks); :func:`build_scenario` picks a config's hooks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uav_cluster.scenario.disturbances import DISTURBANCES, JAMMER_DRAW_CHUNK, MAX_JAMMER_DRAWS, Jammer, LinkDropout, UAVLoss
from uav_cluster.scenario.hooks import (
    Disturbance,
    Observation,
    ObservationInputs,
    ObservationLayout,
    Scenario,
    StepView,
    Task,
    TaskInputs,
    TaskOutcome,
)
from uav_cluster.scenario.objectives import ConnectOnce, HoldNetwork
from uav_cluster.scenario.observations import INTERFERENCE_DB_MAX, AllUAVs, NeighbourSensing, OwnPosition

if TYPE_CHECKING:
    from uav_cluster.config import ClusterConfig

__all__ = [
    "DISTURBANCES",
    "INTERFERENCE_DB_MAX",
    "JAMMER_DRAW_CHUNK",
    "MAX_JAMMER_DRAWS",
    "AllUAVs",
    "ConnectOnce",
    "Disturbance",
    "HoldNetwork",
    "Jammer",
    "LinkDropout",
    "NeighbourSensing",
    "Observation",
    "ObservationInputs",
    "ObservationLayout",
    "OwnPosition",
    "Scenario",
    "StepView",
    "Task",
    "TaskInputs",
    "TaskOutcome",
    "UAVLoss",
    "build_scenario",
]


def build_scenario(config: ClusterConfig, num_clusters: int) -> Scenario:
    """The hooks a config asks for: every disturbance of :data:`DISTURBANCES` its fields turn on, the observation
    (``observation``) and the task (``task``)."""
    disturbances = [d for cls in DISTURBANCES if (d := cls.from_config(config, num_clusters)) is not None]
    normalized = config.observation_units == "normalized"
    observation: Observation
    if config.observation == "neighbours":
        observation = NeighbourSensing(config.half_extent, config.link_range, config.neighbour_slots, normalized)
    elif config.observation == "all":
        observation = AllUAVs(config.half_extent, config.n_uavs, normalized)
    else:
        observation = OwnPosition(config.half_extent, normalized)
    task = HoldNetwork(config) if config.task == "hold" else ConnectOnce(config)
    return Scenario(disturbances, observation, task)

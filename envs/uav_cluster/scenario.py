"""Scenario hooks: the named extension points that :meth:`ClusterSim.step <uav_cluster.sim.ClusterSim.step>` calls.

The step is one definition of the dynamics for every task. A task changes it only through these hooks, as a VMAS
scenario does through ``BaseScenario`` and an MPE2 scenario through its ``Scenario`` class:

- :class:`Disturbance`: what an episode draws at reset (:meth:`Disturbance.reset`, from a random stream of its own,
  so that one seed gives the same initial positions on every task), what takes links down in a step
  (:meth:`Disturbance.links_up`), and which UAVs are alive (:meth:`Disturbance.alive`). :class:`LinkDropout`
  (``ClusterConfig.link_dropout``) is the first one.
- :class:`Observation`: what a UAV observes, with its published :class:`ObservationLayout` (own part, neighbour
  slots, masks), so that an algorithm can tell a set observation from a flat one. :class:`OwnPosition` is the
  paper's.
- :class:`Task`: the reward, termination and success of a step. :class:`ConnectOnce` is the paper's (eq. 18-20, the
  episode ends at the first connection); a task that runs to a horizon terminates only on failure, and the
  simulator truncates it at ``max_steps``.

Every hook is batch-first: positions ``(B, n, 3)``, masks ``(B, n)`` and ``(B, n, n)``, flags ``(B,)``. The alive
mask is respected by the graph (a dead UAV has no link and is no part of the target), the rewards (0), the
observations (a row of zeros) and the dynamics (it no longer moves).

Adding a disturbance is one subclass with :meth:`Disturbance.from_config` reading its ``ClusterConfig`` field, listed
in :data:`DISTURBANCES`; the step is not edited.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np

from uav_cluster import rewards

if TYPE_CHECKING:
    from uav_cluster.config import ClusterConfig

__all__ = [
    "DISTURBANCES",
    "ConnectOnce",
    "Disturbance",
    "LinkDropout",
    "Observation",
    "ObservationLayout",
    "OwnPosition",
    "Scenario",
    "StepView",
    "Task",
    "TaskInputs",
    "TaskOutcome",
    "build_scenario",
]


class StepView(NamedTuple):
    """What the disturbance hooks see of the clusters at the start of a step (read-only views, batch-first)."""

    positions: np.ndarray  # (B, n, 3) metres, cluster frame, before the move
    steps: np.ndarray  # (B,) int64: steps taken so far in the episode (0 on the first step)
    alive: np.ndarray  # (B, n) bool: alive before this step
    generators: Sequence[np.random.Generator]  # the clusters' main streams (initial positions)
    disturbance_generators: Sequence[np.random.Generator]  # the clusters' disturbance streams


class Disturbance:
    """
    Something outside the UAVs' control that acts on the clusters. Every hook is a no-op by default.

    A disturbance object belongs to one simulator; it may keep per-cluster state drawn in :meth:`reset`.
    """

    #: The :class:`~uav_cluster.config.ClusterConfig` field that turns it on (documentation and error messages).
    config_field: ClassVar[str] = ""

    @classmethod
    def from_config(cls, config: ClusterConfig, num_clusters: int) -> Disturbance | None:
        """The disturbance a config asks for, or None where its field leaves it off."""
        raise NotImplementedError

    def reset(self, indices: np.ndarray, generators: Sequence[np.random.Generator]) -> None:
        """
        Draw what the new episodes of the listed clusters need (jammer placements, loss schedules, ...).

        :param indices: the clusters that start an episode
        :param generators: their disturbance streams, one per listed cluster
        """

    def links_up(self, view: StepView) -> np.ndarray | None:
        """Links that stay up in this step, ``(B, n, n)`` bool and symmetric; None: every link in range is up."""
        return None

    def alive(self, view: StepView) -> np.ndarray | None:
        """UAVs alive during this step, ``(B, n)`` bool (a loss applies at the start of a step); None: no change."""
        return None


class LinkDropout(Disturbance):
    """
    Each link in range is down during a step with probability ``p``, independently per link, step and cluster.

    The draws come from the clusters' main streams, one per pair (i < j) in row order, as ``UAVCluster-v0`` has always
    drawn them, so its trajectories with dropout are those of earlier releases.

    :param probability: p in (0, 1)
    :param n_uavs: UAVs per cluster
    :param num_clusters: clusters per simulator
    """

    config_field = "link_dropout"

    def __init__(self, probability: float, n_uavs: int, num_clusters: int) -> None:
        self.probability = probability
        self._upper = np.triu_indices(n_uavs, 1)
        self._mask = np.zeros((num_clusters, n_uavs, n_uavs), dtype=bool)

    @classmethod
    def from_config(cls, config: ClusterConfig, num_clusters: int) -> LinkDropout | None:
        return cls(config.link_dropout, config.n_uavs, num_clusters) if config.link_dropout > 0.0 else None

    def links_up(self, view: StepView) -> np.ndarray:
        rows, cols = self._upper
        up = np.stack([rng.random(len(rows)) >= self.probability for rng in view.generators])  # (B, pairs)
        mask = self._mask
        mask[:, rows, cols] = up
        mask[:, cols, rows] = up
        return mask


#: Every disturbance the simulator knows, in the order its hooks are called.
DISTURBANCES: tuple[type[Disturbance], ...] = (LinkDropout,)


@dataclass(frozen=True)
class ObservationLayout:
    """
    How a UAV's observation vector is laid out: its own part, then ``slots`` neighbour slots of ``slot_dim``
    features, then one presence flag per slot where ``mask`` is set.

    :param own: features of the UAV's own part
    :param slots: K, the number of neighbour slots (0: a flat observation)
    :param slot_dim: features per slot
    :param mask: whether each slot has a presence flag
    """

    own: int
    slots: int = 0
    slot_dim: int = 0
    mask: bool = False

    def __post_init__(self) -> None:
        for name in ("own", "slots", "slot_dim"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise ValueError(f"ObservationLayout.{name} must be an int >= 0, got {value!r}")
        if self.slots and not self.slot_dim:
            raise ValueError(f"ObservationLayout.slot_dim must be >= 1 where slots = {self.slots}, got 0")

    @property
    def size(self) -> int:
        """Length of the observation vector."""
        return self.own + self.slots * self.slot_dim + (self.slots if self.mask else 0)

    @property
    def is_set(self) -> bool:
        """Whether the observation holds a set of slots (for a set encoder) rather than a flat vector."""
        return self.slots > 0

    def split(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """
        The parts of observations of shape ``(..., size)``.

        :return: own ``(..., own)``, slots ``(..., slots, slot_dim)``, mask ``(..., slots)`` or None
        """
        obs = np.asarray(observations)
        if obs.shape[-1:] != (self.size,):
            raise ValueError(f"observations must have a last axis of size {self.size}, got shape {obs.shape}")
        lead = obs.shape[:-1]
        end = self.own + self.slots * self.slot_dim
        slots = obs[..., self.own : end].reshape(*lead, self.slots, self.slot_dim)
        return obs[..., : self.own], slots, obs[..., end:] if self.mask else None


class Observation:
    """What each UAV observes. :attr:`layout` is published through the faces (``env.observation_layout``)."""

    layout: ObservationLayout

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest value of each feature, ``(layout.size,)`` each: the faces' observation spaces."""
        raise NotImplementedError

    def observe(self, positions: np.ndarray, alive: np.ndarray | None) -> np.ndarray:
        """
        Every UAV's observation.

        :param positions: ``(B, n, 3)`` metres, cluster frame, after the step
        :param alive: ``(B, n)`` bool, or None when every UAV is alive
        :return: ``(B, n, layout.size)`` float32
        """
        raise NotImplementedError


class OwnPosition(Observation):
    """
    The paper's observation: a UAV's own position relative to the navigator, in the cluster frame.

    :param half_extent: h; positions are divided by it where ``normalized``
    :param normalized: positions in [-1, 1] (divided by h) rather than metres
    """

    layout = ObservationLayout(own=3)

    def __init__(self, half_extent: float, normalized: bool) -> None:
        self.half_extent = half_extent
        self.normalized = normalized

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        bound = 1.0 if self.normalized else self.half_extent
        return np.full(3, -bound, dtype=np.float32), np.full(3, bound, dtype=np.float32)

    def observe(self, positions: np.ndarray, alive: np.ndarray | None) -> np.ndarray:
        obs = positions / self.half_extent if self.normalized else positions
        obs = obs.astype(np.float32)
        if alive is not None:
            obs *= alive[:, :, None]
        return obs


class TaskInputs(NamedTuple):
    """What the task sees of a step, after the move (batch-first)."""

    distance: np.ndarray  # (B, n) d_i(t) to the navigator, metres
    delta: np.ndarray  # (B, n) d_i(t) - d_i(t - 1), metres
    exceeded: np.ndarray  # (B, n) bool: the UAV tried to leave S in this step
    target_met: np.ndarray  # (B,) bool: the alive UAVs meet the connectivity target
    boundary_failure: np.ndarray  # (B,) bool
    steps: np.ndarray  # (B,) int64: steps taken in the episode, this one included
    alive: np.ndarray | None  # (B, n) bool, or None when every UAV is alive


class TaskOutcome(NamedTuple):
    """The task's verdict on a step (batch-first)."""

    local_rewards: np.ndarray  # (B, n) float64
    global_reward: np.ndarray  # (B,) float64
    terminated: np.ndarray  # (B,) bool
    success: np.ndarray  # (B,) bool


class Task:
    """The reward, termination and success of a step; the simulator truncates at ``max_steps`` what does not terminate."""

    def outcome(self, step: TaskInputs) -> TaskOutcome:
        raise NotImplementedError


class ConnectOnce(Task):
    """
    The paper's task: reach the connectivity target once. Eq. (18) shaping plus r_c (eq. 20) locally, R2 globally on
    the step the target is reached without a boundary failure (eq. 19); the episode ends there or at a failure.

    :param config: the reward coefficients and shaping mode
    """

    def __init__(self, config: ClusterConfig) -> None:
        self.l_max, self.sigma1, self.sigma2 = config.l_max, config.sigma1, config.sigma2
        self.max_step = config.v_max * config.dt if config.shaping == "progress" else None
        self.r_c, self.r2 = config.r_c, config.r2

    def outcome(self, step: TaskInputs) -> TaskOutcome:
        shaping = rewards.shaping_reward(step.distance, step.delta, self.l_max, self.sigma1, self.sigma2, self.max_step)
        local = rewards.local_reward(shaping, step.exceeded, self.r_c)
        if step.alive is not None:
            local = np.where(step.alive, local, 0.0)
        success = step.target_met & ~step.boundary_failure
        return TaskOutcome(local, rewards.global_reward(success, self.r2), success | step.boundary_failure, success)


@dataclass
class Scenario:
    """The hooks one simulator calls: its disturbances, observation and task."""

    disturbances: list[Disturbance]
    observation: Observation
    task: Task


def build_scenario(config: ClusterConfig, num_clusters: int) -> Scenario:
    """The hooks a config asks for: every disturbance of :data:`DISTURBANCES` its fields turn on, the paper's
    observation and task."""
    disturbances = [d for cls in DISTURBANCES if (d := cls.from_config(config, num_clusters)) is not None]
    observation = OwnPosition(config.half_extent, config.observation_units == "normalized")
    return Scenario(disturbances, observation, ConnectOnce(config))

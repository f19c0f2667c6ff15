"""The scenario hooks' base classes: a disturbance, an observation with its layout, a task, and what each step hands them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from uav_cluster.config import ClusterConfig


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

    def reset(
        self,
        indices: np.ndarray,
        generators: Sequence[np.random.Generator],
        positions: np.ndarray,
        present: np.ndarray | None = None,
    ) -> None:
        """
        Draw what the new episodes of the listed clusters need (jammer placements, loss schedules, ...).

        :param indices: the clusters that start an episode
        :param generators: their disturbance streams, one per listed cluster
        :param positions: their initial positions, ``(len(indices), n, 3)`` metres, cluster frame
        :param present: ``(len(indices), n)`` bool, the UAVs of each episode where their number is drawn
            (``min_uavs``; UAVs 0 .. m - 1), or None for all of them
        """

    def copy_episodes(self, source: Disturbance, source_indices: np.ndarray, indices: np.ndarray) -> None:
        """
        Give the listed clusters the episodes ``source`` (the same disturbance of another simulator) drew for its
        clusters ``source_indices``: a planner replays an episode in a private simulator this way.
        """

    def links_up(self, view: StepView) -> np.ndarray | None:
        """Links that stay up in this step, ``(B, n, n)`` bool and symmetric; None: every link in range is up."""
        return None

    def interference(self, positions: np.ndarray, steps: np.ndarray) -> np.ndarray | None:
        """
        Interference power each UAV receives, ``(B, n)`` watts; None: none.

        :param positions: ``(B, n, 3)`` metres, cluster frame, at ``steps``
        :param steps: ``(B,)`` the step of the episode the positions are at (0 at reset)
        """
        return None

    def alive(self, view: StepView) -> np.ndarray | None:
        """UAVs alive during this step, ``(B, n)`` bool (a loss applies at the start of a step); None: no change."""
        return None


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


class ObservationInputs(NamedTuple):
    """What the observation hook sees of the clusters (batch-first)."""

    positions: np.ndarray  # (B, n, 3) metres, cluster frame
    alive: np.ndarray | None  # (B, n) bool, or None when every UAV is alive
    links: np.ndarray | None  # (B, n, n) bool: the links up now, where the observation asks for them (needs_links)
    interference_db: np.ndarray | None  # (B, n): received interference in dB above the noise floor; None: none
    squared_distances: np.ndarray | None = None  # (B, n, n) between the UAVs, where the simulator has them


class Observation:
    """What each UAV observes. :attr:`layout` is published through the faces (``env.observation_layout``)."""

    layout: ObservationLayout
    #: whether :meth:`observe` reads the links (the simulator then keeps them, also after a reset)
    needs_links: ClassVar[bool] = False

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest value of each feature, ``(layout.size,)`` each: the faces' observation spaces."""
        raise NotImplementedError

    def observe(self, inputs: ObservationInputs) -> np.ndarray:
        """
        Every UAV's observation; a dead UAV's row is zeros.

        :param inputs: the positions after the step, the alive mask, the links and the interference
        :return: ``(B, n, layout.size)`` float32
        """
        raise NotImplementedError


class TaskInputs(NamedTuple):
    """What the task sees of a step, after the move (batch-first)."""

    distance: np.ndarray  # (B, n) d_i(t) to the navigator, metres
    delta: np.ndarray  # (B, n) d_i(t) - d_i(t - 1), metres
    exceeded: np.ndarray  # (B, n) bool: the UAV tried to leave S in this step
    target_met: np.ndarray  # (B,) bool: the alive UAVs meet the connectivity target
    boundary_failure: np.ndarray  # (B,) bool
    steps: np.ndarray  # (B,) int64: steps taken in the episode, this one included
    alive: np.ndarray | None  # (B, n) bool, or None when every UAV is alive
    collided: np.ndarray | None  # (B, n) bool: closer than the separation to another UAV; None without separation
    collision_failure: np.ndarray  # (B,) bool: a collision in the test env (boundary="fail"); False without separation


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


@dataclass
class Scenario:
    """The hooks one simulator calls: its disturbances, observation and task."""

    disturbances: list[Disturbance]
    observation: Observation
    task: Task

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
  paper's; :class:`NeighbourSensing` adds the interference, the alive flag and the linked neighbours.
- :class:`Task`: the reward, termination and success of a step. :class:`ConnectOnce` is the paper's (eq. 18-20, the
  episode ends at the first connection); :class:`HoldNetwork` runs to the horizon, terminates only on failure, and
  the simulator truncates it at ``max_steps``.

Every hook is batch-first: positions ``(B, n, 3)``, masks ``(B, n)`` and ``(B, n, n)``, flags ``(B,)``. The alive
mask is respected by the graph (a dead UAV has no link and is no part of the target), the rewards (0), the
observations (a row of zeros) and the dynamics (it no longer moves).

Adding a disturbance is one subclass with :meth:`Disturbance.from_config` reading its ``ClusterConfig`` field, listed
in :data:`DISTURBANCES`; the step is not edited.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np

from uav_cluster import graph, rewards
from uav_cluster.formations import SPACING_SLACK, formation_geometry, formation_margin, rally_certificate

if TYPE_CHECKING:
    from uav_cluster.config import ClusterConfig

__all__ = [
    "DISTURBANCES",
    "INTERFERENCE_DB_MAX",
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


def _copy_rows(target: np.ndarray, source: np.ndarray, source_indices: np.ndarray, indices: np.ndarray) -> None:
    target[np.asarray(indices, dtype=np.int64)] = source[np.asarray(source_indices, dtype=np.int64)]


class UAVLoss(Disturbance):
    """
    ``count`` distinct UAVs of each episode are lost, each at a step drawn uniformly in ``window`` from the
    disturbance stream. A loss applies at the start of its step: from then on the UAV has no link, no reward, no part
    in the target, and does not move.

    :param count: UAVs lost per episode
    :param window: (first, last) step of the losses
    :param n_uavs: UAVs per cluster
    :param num_clusters: clusters per simulator
    """

    config_field = "losses"
    #: the loss step of a UAV that survives the episode
    NEVER = np.iinfo(np.int64).max

    def __init__(self, count: int, window: tuple[int, int], n_uavs: int, num_clusters: int) -> None:
        self.count, self.window, self.n_uavs = count, window, n_uavs
        #: (B, n): the step at which each UAV is lost, :attr:`NEVER` for survivors
        self.loss_steps = np.full((num_clusters, n_uavs), self.NEVER, dtype=np.int64)

    @classmethod
    def from_config(cls, config: ClusterConfig, num_clusters: int) -> UAVLoss | None:
        return cls(config.losses, config.loss_window, config.n_uavs, num_clusters) if config.losses else None

    def reset(
        self,
        indices: np.ndarray,
        generators: Sequence[np.random.Generator],
        positions: np.ndarray,
        present: np.ndarray | None = None,
    ) -> None:
        first, last = self.window
        for row, (i, rng) in enumerate(zip(indices, generators)):
            among = self.n_uavs if present is None else int(present[row].sum())  # the episode's UAVs are 0 .. m - 1
            lost = rng.choice(among, size=self.count, replace=False)
            self.loss_steps[i] = self.NEVER
            self.loss_steps[i, lost] = rng.integers(first, last + 1, size=self.count)

    def copy_episodes(self, source: Disturbance, source_indices: np.ndarray, indices: np.ndarray) -> None:
        assert isinstance(source, UAVLoss)
        _copy_rows(self.loss_steps, source.loss_steps, source_indices, indices)

    def alive(self, view: StepView) -> np.ndarray:
        return self.loss_steps > (view.steps + 1)[:, None]  # the step being taken is steps + 1


#: Jammer placements drawn at once per cluster while looking for a solvable one.
JAMMER_DRAW_CHUNK = 8
#: Placements drawn per episode at most before a reset gives up (the jammer is too strong for the geometry).
MAX_JAMMER_DRAWS = 256


class Jammer(Disturbance):
    """
    A jammer: a point in the world frame transmitting ``power_w``, which interferes at every receiver through the
    Friis loss of the cluster's radio (eq. 7). Per episode it is placed at ``p_o(t0) + v_o t_j + o``: t_j is ``dt``
    times a step drawn uniformly in ``window`` and o is uniform in the ball of radius ``offset`` (drawn in the cluster
    frame). In the cluster frame it starts at ``|v_o| t_j e_x + o`` and drifts along -x at ``|v_o|``.

    Every episode is solvable: a placement is kept only where :func:`uav_cluster.formations.rally_certificate` finds
    a formation with the minimum separation that every UAV reaches, with all its links up under the jamming, within
    ``max_steps``; otherwise it is drawn again. :attr:`draws` and :attr:`redraws` count the placements drawn and
    rejected. The certificate proves a connection, which is the success of ``task="connect"``; with ``task="hold"``
    it does not prove the network held to the horizon. A separation so large that the formation's links exceed the
    range (no placement could be certified) is refused with a ``ValueError`` naming ``separation``.

    :param config: the task (radio, navigator, window, offset, the certificate's geometry)
    :param num_clusters: clusters per simulator
    """

    config_field = "jammer_power_w"

    def __init__(self, config: ClusterConfig, num_clusters: int) -> None:
        geometry = formation_geometry(config)
        longest = geometry.spacing + 2.0 * geometry.deviation
        if longest > config.link_range:
            # spacing = max(sqrt(2) sep, sep + 2 e) + slack and longest = spacing + 2 e must stay within the range
            e, reach = geometry.deviation, config.link_range - SPACING_SLACK
            most = min((reach - 2.0 * e) / math.sqrt(2.0), reach - 4.0 * e)
            raise ValueError(
                f"ClusterConfig.separation must be at most {most:.2f} m with a jammer and action_mode="
                f"{config.action_mode!r}, got {config.separation}: the rally formation that certifies an episode solvable "
                f"would have links up to {longest:.2f} m, beyond the {config.link_range:.3g} m range"
            )
        if formation_margin(config, geometry) < 0.0:
            raise ValueError(
                f"ClusterConfig.cube_size {config.cube_size} m is too small for a jammer with n_uavs={config.n_uavs} and "
                f"separation {config.separation} m: the rally formation that certifies an episode solvable "
                f"({2 * float(np.abs(geometry.offsets).max()):.1f} m across) does not fit in the cube"
            )
        self.config = config
        self.power_w = config.jammer_power_w
        self.radio = config.radio
        self.speed = math.sqrt(sum(v * v for v in config.navigator_velocity))
        #: (B, 3): each cluster's jammer in the cluster frame at t0
        self.start = np.zeros((num_clusters, 3))
        self.draws = 0
        self.redraws = 0

    @classmethod
    def from_config(cls, config: ClusterConfig, num_clusters: int) -> Jammer | None:
        return cls(config, num_clusters) if config.jammer_power_w > 0.0 else None

    def _draw(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``count`` placements at t0 in the cluster frame, (count, 3)."""
        first, last = self.config.jammer_window
        t_j = rng.integers(first, last + 1, size=count) * self.config.dt
        direction = rng.normal(size=(count, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        radius = self.config.jammer_offset * rng.random(count) ** (1.0 / 3.0)
        placement = direction * radius[:, None]
        placement[:, 0] += self.speed * t_j
        return placement

    def reset(
        self,
        indices: np.ndarray,
        generators: Sequence[np.random.Generator],
        positions: np.ndarray,
        present: np.ndarray | None = None,
    ) -> None:
        if present is not None:  # the certificate of m UAVs, for each number m of UAVs among the episodes
            counts = present.sum(axis=1)
            for m in np.unique(counts):
                rows = np.flatnonzero(counts == m)
                self._reset_formations(indices[rows], [generators[int(r)] for r in rows], positions[rows, :m], int(m))
            return
        self._reset_formations(indices, generators, positions, self.config.n_uavs)

    def _reset_formations(
        self, indices: np.ndarray, generators: Sequence[np.random.Generator], positions: np.ndarray, n_uavs: int
    ) -> None:
        """:meth:`reset` of episodes of ``n_uavs`` UAVs each (``positions`` (k, n_uavs, 3))."""
        config = self.config if n_uavs == self.config.n_uavs else self.config.replace(n_uavs=n_uavs, min_uavs=0, losses=0)
        pending = np.arange(len(indices))  # the listed clusters still without a placement
        for _ in range(0, MAX_JAMMER_DRAWS, JAMMER_DRAW_CHUNK):
            placements = np.stack([self._draw(generators[int(k)], JAMMER_DRAW_CHUNK) for k in pending])  # (k, chunk, 3)
            solvable = rally_certificate(positions[pending], config, placements).steps > 0  # (k, chunk)
            found = solvable.any(axis=1)
            first = np.argmax(solvable, axis=1)
            self.start[np.asarray(indices)[pending[found]]] = placements[found, first[found]]
            self.draws += int(np.where(found, first + 1, JAMMER_DRAW_CHUNK).sum())
            self.redraws += int(np.where(found, first, JAMMER_DRAW_CHUNK).sum())
            pending = pending[~found]
            if pending.size == 0:
                return
        raise ValueError(
            f"no solvable jammer placement in {MAX_JAMMER_DRAWS} draws: ClusterConfig.jammer_power_w "
            f"({self.power_w} W) jams every formation this start can reach in max_steps = {self.config.max_steps}; "
            "use a weaker jammer, a longer horizon or a later jammer_window"
        )

    def copy_episodes(self, source: Disturbance, source_indices: np.ndarray, indices: np.ndarray) -> None:
        assert isinstance(source, Jammer)
        _copy_rows(self.start, source.start, source_indices, indices)

    def positions(self, steps: np.ndarray) -> np.ndarray:
        """Each cluster's jammer in the cluster frame at the given steps, (B, 3) metres."""
        position = self.start.copy()
        position[:, 0] -= self.speed * self.config.dt * np.asarray(steps)
        return position

    def interference(self, positions: np.ndarray, steps: np.ndarray) -> np.ndarray:
        offset = positions - self.positions(steps)[:, None, :]
        return self.radio.interference_w(self.power_w, np.einsum("bnc,bnc->bn", offset, offset))


#: Every disturbance the simulator knows, in the order its hooks are called (and draw from the disturbance stream).
DISTURBANCES: tuple[type[Disturbance], ...] = (LinkDropout, UAVLoss, Jammer)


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


#: The received interference a UAV measures saturates at this many dB above the noise floor (its sensor's range).
INTERFERENCE_DB_MAX = 40.0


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
        self._divisor = np.array(half_extent, dtype=np.float64)  # a ufunc's operand as it is

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        bound = 1.0 if self.normalized else self.half_extent
        return np.full(3, -bound, dtype=np.float32), np.full(3, bound, dtype=np.float32)

    def observe(self, inputs: ObservationInputs) -> np.ndarray:
        positions, alive = inputs.positions, inputs.alive
        obs = positions / self._divisor if self.normalized else positions
        obs = obs.astype(np.float32)
        if alive is not None:
            obs *= alive[:, :, None]
        return obs


class NeighbourSensing(Observation):
    """
    A UAV's own position, the interference it receives, its alive flag, and the UAVs it has a link to.

    Row layout (:class:`ObservationLayout` ``own=5, slots=K, slot_dim=3, mask=True``): position relative to the
    navigator (3; / h where normalized); received interference in dB above the noise floor, saturating at
    :data:`INTERFERENCE_DB_MAX` (/ that where normalized); alive flag; then K slots, the linked neighbours nearest
    first, each its position relative to the UAV (/ the link range where normalized, so in [-1, 1]); then K
    presence flags. Empty slots are zeros with flag 0; a dead UAV's row is zeros. A UAV hears a neighbour only while
    their link is up, so it observes nothing it could not know.

    :param half_extent: h
    :param link_range: d_max in metres
    :param slots: K
    :param normalized: features scaled to [-1, 1] / [0, 1] rather than metres and dB
    """

    needs_links = True

    def __init__(self, half_extent: float, link_range: float, slots: int, normalized: bool) -> None:
        self.layout = ObservationLayout(own=5, slots=slots, slot_dim=3, mask=True)
        self.half_extent, self.link_range, self.slots, self.normalized = half_extent, link_range, slots, normalized
        self._scales = (half_extent, INTERFERENCE_DB_MAX, link_range) if normalized else (1.0, 1.0, 1.0)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        position, interference, neighbour = (
            (1.0, 1.0, 1.0) if self.normalized else (self.half_extent, INTERFERENCE_DB_MAX, self.link_range)
        )
        k = self.slots
        low = np.concatenate([np.full(3, -position), [0.0, 0.0], np.full(3 * k, -neighbour), np.zeros(k)])
        high = np.concatenate([np.full(3, position), [interference, 1.0], np.full(3 * k, neighbour), np.ones(k)])
        return low.astype(np.float32), high.astype(np.float32)

    def observe(self, inputs: ObservationInputs) -> np.ndarray:
        positions, alive, links = np.ascontiguousarray(inputs.positions), inputs.alive, inputs.links
        assert links is not None  # needs_links
        b, n, _ = positions.shape
        k = self.slots
        position_scale, db_scale, neighbour_scale = self._scales
        obs = np.zeros((b, n, self.layout.size), dtype=np.float32)
        obs[:, :, :3] = positions / position_scale
        if inputs.interference_db is not None:
            obs[:, :, 3] = np.minimum(inputs.interference_db, INTERFERENCE_DB_MAX) / db_scale
        obs[:, :, 4] = 1.0
        if k:
            squared = inputs.squared_distances
            if squared is None:
                squared = graph.squared_distances_bl(np.ascontiguousarray(positions.transpose(2, 1, 0))).transpose(2, 0, 1)
            # Linked neighbours nearest first, per (cluster, UAV i): in (B, n, n) memory order for the sort.
            masked = np.ascontiguousarray(np.where(links, squared, np.inf))
            order = np.argsort(masked, axis=-1, kind="stable")[:, :, :k]
            width = order.shape[-1]  # min(k, n)
            # Gathers by flat index: (cluster, UAV i, slot) -> UAV j.
            base = np.arange(b)[:, None, None] * n
            # The linked neighbours sort first, so slot s is taken where s < the UAV's number of links.
            present = np.arange(width) < links.sum(axis=-1)[..., None]  # (B, n, width)
            relative = np.take(positions.reshape(-1, 3), (base + order).reshape(-1), axis=0).reshape(b, n, width, 3)
            relative -= positions[:, :, None, :]  # j as seen from i
            relative *= (present * (1.0 / neighbour_scale))[..., None]
            obs[:, :, 5 : 5 + 3 * width] = relative.reshape(b, n, 3 * width)
            obs[:, :, 5 + 3 * k : 5 + 3 * k + width] = present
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
    collided: np.ndarray | None  # (B, n) bool: closer than the separation to another UAV; None without separation
    collision_failure: np.ndarray  # (B,) bool: a collision in the test env (boundary="fail"); False without separation


class TaskOutcome(NamedTuple):
    """The task's verdict on a step (batch-first)."""

    local_rewards: np.ndarray  # (B, n) float64
    global_reward: np.ndarray  # (B,) float64
    terminated: np.ndarray  # (B,) bool
    success: np.ndarray  # (B,) bool


def _failure(step: TaskInputs) -> np.ndarray:
    """A wall or a collision in the test env, (B,) bool; without a separation (``collided`` None) no collision."""
    return step.boundary_failure if step.collided is None else step.boundary_failure | step.collision_failure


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
        self.r_c, self.r2, self.r_sep = config.r_c, config.r2, config.r_sep
        # The formulas with their coefficients, made once for every step.
        self._shaping = rewards.ShapingReward(self.l_max, self.sigma1, self.sigma2, self.max_step)
        self._local = rewards.LocalReward(self.r_c)
        self._global = rewards.GlobalReward(self.r2)

    def local_rewards(self, step: TaskInputs) -> np.ndarray:
        """Eq. (18) shaping, r_c for trying to leave S (eq. 20), r_sep for a collision; 0 for a dead UAV."""
        local = self._local(self._shaping(step.distance, step.delta), step.exceeded)
        if step.collided is not None:
            local = np.where(step.collided, local + self.r_sep, local)
        if step.alive is not None:
            local = np.where(step.alive, local, 0.0)
        return local

    def outcome(self, step: TaskInputs) -> TaskOutcome:
        failure = _failure(step)
        success = step.target_met > failure  # met and not failed (bools)
        return TaskOutcome(self.local_rewards(step), self._global(success), success | failure, success)


class HoldNetwork(ConnectOnce):
    """
    Keep the alive UAVs' network at the target until the horizon. The local rewards are :class:`ConnectOnce`'s;
    the global reward is ``r_hold`` in every step the target is met without a failure. A failure (a wall or a
    collision in the test env) terminates; otherwise the simulator truncates at ``max_steps``, and the episode is a
    success where the target is met on that last step.

    :param config: the reward coefficients, shaping mode and horizon
    """

    def __init__(self, config: ClusterConfig) -> None:
        super().__init__(config)
        self.r_hold, self.horizon = config.r_hold, config.max_steps

    def outcome(self, step: TaskInputs) -> TaskOutcome:
        failure = _failure(step)
        held = step.target_met & ~failure
        success = held & (step.steps >= self.horizon)
        return TaskOutcome(self.local_rewards(step), np.where(held, self.r_hold, 0.0), failure, success)


@dataclass
class Scenario:
    """The hooks one simulator calls: its disturbances, observation and task."""

    disturbances: list[Disturbance]
    observation: Observation
    task: Task


def build_scenario(config: ClusterConfig, num_clusters: int) -> Scenario:
    """The hooks a config asks for: every disturbance of :data:`DISTURBANCES` its fields turn on, the observation
    (``observation``) and the task (``task``)."""
    disturbances = [d for cls in DISTURBANCES if (d := cls.from_config(config, num_clusters)) is not None]
    normalized = config.observation_units == "normalized"
    observation: Observation
    if config.observation == "neighbours":
        observation = NeighbourSensing(config.half_extent, config.link_range, config.neighbour_slots, normalized)
    else:
        observation = OwnPosition(config.half_extent, normalized)
    task = HoldNetwork(config) if config.task == "hold" else ConnectOnce(config)
    return Scenario(disturbances, observation, task)

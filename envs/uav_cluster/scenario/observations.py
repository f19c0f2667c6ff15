"""What a UAV observes: its own position (the paper's), or that with the interference, its alive flag and other UAVs."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uav_cluster import graph

if TYPE_CHECKING:
    pass

from uav_cluster.scenario.hooks import Observation, ObservationInputs, ObservationLayout

#: The received interference a UAV measures saturates at this many dB above the noise floor (its sensor's range).
INTERFERENCE_DB_MAX = 40.0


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


class AllUAVs(NeighbourSensing):
    """
    A UAV's own position, the interference it receives, its alive flag, and every other UAV in the episode, nearest
    first, as MPE's agents see each other: the layout of :class:`NeighbourSensing` with ``n_uavs - 1`` slots, each
    other UAV's position relative to the UAV (/ 2 h where normalized, so in [-1, 1]) with a presence flag (0 for a UAV
    lost or absent). On UAVCluster-v0's geometry every UAV sees all the planner's input, so no central planner is needed
    to fly its plan.

    :param half_extent: h
    :param n_uavs: n, the most UAVs of an episode
    :param normalized: features scaled to [-1, 1] / [0, 1] rather than metres and dB
    """

    needs_links = False

    def __init__(self, half_extent: float, n_uavs: int, normalized: bool) -> None:
        super().__init__(half_extent, 2.0 * half_extent, n_uavs - 1, normalized)

    def observe(self, inputs: ObservationInputs) -> np.ndarray:
        b, n, _ = inputs.positions.shape
        seen = ~np.eye(n, dtype=bool)[None]  # every pair but a UAV and itself
        if inputs.alive is not None:
            seen = seen & inputs.alive[:, :, None] & inputs.alive[:, None, :]
        return super().observe(inputs._replace(links=np.broadcast_to(seen, (b, n, n))))

"""What takes links down or UAVs out: random link dropout, UAV losses and the jammer."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from uav_cluster.formations import SPACING_SLACK, formation_geometry, formation_margin, rally_certificate

if TYPE_CHECKING:
    from uav_cluster.config import ClusterConfig

from uav_cluster.scenario.hooks import Disturbance, StepView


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

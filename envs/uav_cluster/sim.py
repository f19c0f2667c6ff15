"""The batched simulator: B clusters of n UAVs stepped together. The only place the dynamics live.

State of cluster b: the positions R'_i of its UAVs relative to the virtual navigator in the
cluster frame (eq. 5). The navigator flies p_o(t0) + v_o(t0) t, so the cluster frame does not
rotate and a UAV's relative velocity v'_i (eq. 6, the action) integrates directly:
``R'_i(t + dt) = R'_i(t) + v'_i dt``. The world position and NED velocity command follow from
:mod:`uav_cluster.frames`.

Arrays at the interface are batch-first, ``(B, n, 3)``; internally the batch is the last axis,
``(3, n, B)``, so numpy's inner loops run over clusters. :meth:`ClusterSim.step` is the one
definition of a step for any B (a single cluster is B = 1; :mod:`uav_cluster.graph` searches the
graphs of small batches as bit sets). What a task adds, disturbances, losses, observations,
rewards and ends, comes in through the hooks of :mod:`uav_cluster.scenario`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, TypeVar

import numpy as np

from uav_cluster import graph
from uav_cluster.config import MAX_RESET_DRAWS, MAX_START_MET_FRACTION, N_DISCRETE_ACTIONS, ClusterConfig
from uav_cluster.frames import cluster_to_world, cluster_velocity_to_world, polar_direction, world_to_cluster_matrix
from uav_cluster.scenario import (
    Disturbance,
    ObservationInputs,
    ObservationLayout,
    Scenario,
    StepView,
    TaskInputs,
    TaskOutcome,
    build_scenario,
)

#: Unit directions of the discrete moves in the cluster frame: +x, -x, +y, -y, +z, -z. They are the
#: distinct directions of the paper's grid beta in {-pi/2, 0, pi/2} x zeta in {0, pi/2, pi, 3pi/2}.
DISCRETE_DIRECTIONS = np.array(
    [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
)

SeedLike = int | Sequence[int] | None
D = TypeVar("D", bound=Disturbance)
#: spawn_key of the disturbance streams' seed sequences (the main stream's is empty)
DISTURBANCE_SPAWN_KEY = 1


def relative_velocities(actions: np.ndarray, config: ClusterConfig) -> np.ndarray:
    """
    Velocities v'_i relative to the navigator, in the cluster frame (m/s), of actions of any shape.

    :param actions: ``"discrete"``: ints in [0, 6), any shape S; ``"polar"`` / ``"cartesian"``:
        floats in [-1, 1], shape S + (3,)
    :param config: the action mode and v_max
    :return: shape S + (3,)
    """
    a = np.asarray(actions)
    mode = config.action_mode
    if mode == "discrete":
        _check_discrete(a)
        return DISCRETE_DIRECTIONS[a] * config.v_max
    if a.ndim < 1 or a.shape[-1] != 3:
        raise ValueError(f"{mode} actions must have a last axis of size 3, got shape {a.shape}")
    if a.dtype.kind != "f":
        raise ValueError(f"{mode} actions must be floats, got dtype {a.dtype}")
    low, high = np.minimum.reduce(a, axis=None), np.maximum.reduce(a, axis=None)
    if not (low >= -1.0 and high <= 1.0):  # also catches NaN
        raise ValueError(f"{mode} actions must be finite and in [-1, 1], got values in [{low}, {high}]")
    a = a.astype(np.float64)
    if mode == "polar":
        # (v, beta, zeta) of section 4.4: v in [0, v_max], beta in [-pi/2, pi/2], zeta in [0, 2 pi]
        speed = (a[..., 0] + 1.0) * (0.5 * config.v_max)
        return polar_direction(a[..., 1] * (np.pi / 2.0), (a[..., 2] + 1.0) * np.pi) * speed[..., None]
    norm = np.sqrt(np.einsum("...c,...c->...", a, a))[..., None]
    return a * (config.v_max / np.maximum(norm, 1.0))


#: Up to this many values, Python's min, max and any on a list cost less than numpy's reductions (a single cluster).
_FEW = 64
#: The unsigned integer type of each width in bytes.
_UNSIGNED = {np.dtype(f"u{width}").itemsize: np.dtype(f"u{width}") for width in (1, 2, 4, 8)}


def _check_discrete(actions: np.ndarray) -> None:
    """Raise unless ``actions`` are integers in [0, 6)."""
    dtype = actions.dtype
    if dtype.kind not in "iu":
        raise ValueError(f"discrete actions must be integers, got dtype {dtype}")
    if not actions.size:
        return
    if actions.size <= _FEW:
        codes = actions.ravel().tolist()
        outside = min(codes) < 0 or max(codes) >= N_DISCRETE_ACTIONS
    elif dtype.isnative:  # one reduction: seen as unsigned integers of the same width, negative values are the largest
        outside = np.maximum.reduce(actions.view(_UNSIGNED[dtype.itemsize]), axis=None) >= N_DISCRETE_ACTIONS
    else:
        outside = actions.min() < 0 or actions.max() >= N_DISCRETE_ACTIONS
    if outside:
        raise ValueError(
            f"discrete actions must be in [0, {N_DISCRETE_ACTIONS}), got values in [{actions.min()}, {actions.max()}]"
        )


def ned_velocity_commands(actions: np.ndarray, config: ClusterConfig) -> np.ndarray:
    """
    The world (NED) velocity a UAV's flight controller is commanded for each action: ``v_o + M^T v'``.

    :param actions: as :func:`relative_velocities`, e.g. one UAV's move from an exported actor
    :param config: the action mode, v_max and the navigator's velocity v_o(t0)
    :return: NED velocities in m/s, shape of the actions' velocities (S + (3,))
    """
    v_o = np.asarray(config.navigator_velocity)
    return cluster_velocity_to_world(relative_velocities(actions, config), v_o, world_to_cluster_matrix(v_o))


class StepResult(NamedTuple):
    """What one step of B clusters returns; leading dimension B everywhere."""

    observations: np.ndarray  # (B, n, obs_dim) float32
    local_rewards: np.ndarray  # (B, n) float64, eq. (20)
    global_reward: np.ndarray  # (B,) float64, eq. (19)
    terminated: np.ndarray  # (B,) bool: target reached or boundary failure
    truncated: np.ndarray  # (B,) bool: max_steps reached without termination
    success: np.ndarray  # (B,) bool: target reached without boundary failure
    connected: np.ndarray  # (B,) bool
    n_components: np.ndarray  # (B,) int64
    exceeded: np.ndarray  # (B, n) bool: the UAV tried to leave S in this step
    boundary_failure: np.ndarray  # (B,) bool: boundary="fail" and some UAV hit the wall
    steps: np.ndarray  # (B,) int64: steps taken in the episode, this one included
    metrics_computed: np.ndarray  # (B,) bool: where the two costly metrics below are filled in
    algebraic_connectivity: np.ndarray  # (B,) float64, NaN where not computed
    biconnected: np.ndarray  # (B,) bool, False where not computed
    target_met: np.ndarray  # (B,) bool: the alive UAVs meet the connectivity target now
    collided: np.ndarray  # (B, n) bool: closer than the separation to another alive UAV (never without separation)
    collision_failure: np.ndarray  # (B,) bool: a collision in the test env (boundary="fail")
    alive: np.ndarray  # (B, n) bool: alive during this step


class _Links(NamedTuple):
    """The communication graph of a step (:meth:`ClusterSim._link_graph`)."""

    pair_links: np.ndarray | None  # (pairs, B) where the graph is kept per pair (large n)
    adj: np.ndarray | None  # (n, n, B) otherwise
    collided_bl: np.ndarray | None  # (n, B) UAVs closer than the separation (tasks with one)
    collision_failure: np.ndarray  # (B,)
    n_components: np.ndarray  # (B,)
    connected: np.ndarray  # (B,)
    target_met: np.ndarray  # (B,)


class ClusterStep(NamedTuple):
    """What one step of a single cluster returns (:meth:`ClusterSim.step_single`): the fields of
    :class:`StepResult` without the batch axis, flags and counts as Python scalars."""

    observations: np.ndarray  # (n, 3) float32
    local_rewards: np.ndarray  # (n,) float64, eq. (20)
    global_reward: float  # eq. (19)
    terminated: bool
    truncated: bool
    success: bool
    connected: bool
    n_components: int
    exceeded: np.ndarray  # (n,) bool
    boundary_failure: bool
    steps: int
    metrics_computed: bool
    algebraic_connectivity: float  # NaN where not computed
    biconnected: bool  # False where not computed
    target_met: bool
    collided: np.ndarray  # (n,) bool
    collision_failure: bool
    alive: np.ndarray  # (n,) bool


class ClusterSim:
    """
    B independent clusters of one :class:`ClusterConfig`.

    Each cluster has its own random generators, so cluster b of a batch follows exactly the
    trajectory a single-cluster simulator would with the same seed: a main stream (initial
    positions, and link dropout as it has always drawn it) and a disturbance stream for what the
    scenario's disturbances draw at reset, so that one seed gives the same initial positions on
    every task. There is no automatic reset: after an episode ends, ``reset(indices=...)`` starts
    the next one of those clusters.

    :param config: the task parameters
    :param num_clusters: B, the number of clusters stepped in one call
    """

    def __init__(self, config: ClusterConfig, num_clusters: int = 1) -> None:
        if not isinstance(config, ClusterConfig):
            raise TypeError(f"config must be a ClusterConfig, got {type(config).__name__}")
        if not (isinstance(num_clusters, (int, np.integer)) and not isinstance(num_clusters, bool) and num_clusters >= 1):
            raise ValueError(f"num_clusters must be an int >= 1, got {num_clusters!r}")
        self.config = config
        self.num_clusters = int(num_clusters)
        self.n_uavs = config.n_uavs
        self._h = config.half_extent
        self._range = config.link_range
        self._matrix = world_to_cluster_matrix(np.asarray(config.navigator_velocity))
        #: The hooks the step calls (:mod:`uav_cluster.scenario`).
        self.scenario: Scenario = build_scenario(config, self.num_clusters)
        #: One random generator per cluster; a face may put its own generator in place.
        self.generators: list[np.random.Generator] = [np.random.default_rng() for _ in range(self.num_clusters)]
        #: One disturbance stream per cluster, seeded with the main stream by :meth:`seed`.
        self.disturbance_generators: list[np.random.Generator] = [np.random.default_rng() for _ in range(self.num_clusters)]
        n, b = self.n_uavs, self.num_clusters
        self._pos = np.zeros((3, n, b))  # (3, n, B) metres, cluster frame
        self._dist = np.zeros((n, b))  # (n, B) distance to the navigator at the last step
        self._alive = np.ones((b, n), dtype=bool)  # (B, n)
        self._all_alive = True
        #: (B, n) the UAVs of each episode (min_uavs): the others are absent from its start, as lost ones
        self._present = np.ones((b, n), dtype=bool)
        self._steps = np.zeros(b, dtype=np.int64)
        self._no_metric = np.full(b, np.nan)  # algebraic connectivity where not computed
        self._needs_reset = np.ones(b, dtype=bool)
        self._any_needs_reset = True  # whether some cluster of _needs_reset has no running episode
        # Constants of the step as 0-d arrays, which a ufunc takes without converting a Python number on every call.
        self._c_dt = np.array(config.dt, dtype=np.float64)
        self._c_h = np.array(self._h, dtype=np.float64)
        self._c_two_h = np.array(2.0 * self._h, dtype=np.float64)
        self._c_one = np.array(1, dtype=np.int64)
        self._c_max_steps = np.array(config.max_steps, dtype=np.int64)
        self._velocities = np.zeros((3, n, b))  # last commanded relative velocities, cluster frame
        self._last_moves: np.ndarray | None = None  # the last discrete actions, (B, n), for world_velocity_commands
        # Jamming (SINR links), separation and the links an observation reads.
        disturbances = self.scenario.disturbances
        self._interferers = [d for d in disturbances if type(d).interference is not Disturbance.interference]
        self._radio = config.radio if self._interferers else None
        self._interference_db = np.zeros((b, n))  # (B, n) received interference, dB above the noise floor
        self._separation_sq = config.separation**2 if config.separation > 0.0 else None
        self._exempt = np.zeros((n, n, b), dtype=bool)  # pairs that started closer than the separation
        self._keep_links = self.scenario.observation.needs_links
        # The squared distances are kept for the SINR links, the separation and the observation.
        self._needs_squared = bool(self._interferers) or self._separation_sq is not None or self._keep_links
        self._links = np.zeros((n, n, b), dtype=bool)  # (n, n, B) links up now, kept where the observation reads them
        self._squared = np.zeros((n, n, b))  # (n, n, B) squared distances now, kept where needed
        # Large swarms of the plain tasks keep their graph per pair (i < j): half the distances, a sparse search.
        self._pair_graph = (
            n >= graph.SPARSE_MIN_N
            and not self._interferers
            and self._separation_sq is None
            and not self._keep_links
            and config.connectivity == "connected"
        )
        self._nav_position = np.asarray(config.navigator_position)
        self._nav_velocity = np.asarray(config.navigator_velocity)
        # Navigator positions of every step of an episode, as navigator_positions computes them.
        self._navigator_track: np.ndarray | None = None
        if config.max_steps <= 100_000:
            t = np.arange(config.max_steps + 1) * config.dt
            self._navigator_track = self._nav_position + t[:, None] * self._nav_velocity
        # NED commands of the discrete moves. A command's component is one product v_max M_kj (the
        # other two are products with 0), plus v_o: the same in any summation order, except for the
        # sign of a zero, which survives only where a component of v_o is -0.0.
        self._move_table: np.ndarray | None = None  # (3, 6): v' of each discrete move
        self._move_world_velocities: np.ndarray | None = None
        self._move_flown: np.ndarray | None = None  # (6,): distance_flown of each move's command
        self._action_shape = (b, n) if config.action_mode == "discrete" else (b, n, 3)
        self._check_start_density()
        if config.action_mode == "discrete":
            moves = relative_velocities(np.arange(N_DISCRETE_ACTIONS), config)  # (6, 3)
            self._move_table = np.ascontiguousarray(moves.T)
            if not any(v == 0.0 and math.copysign(1.0, v) < 0.0 for v in self._nav_velocity):
                self._move_world_velocities = cluster_velocity_to_world(moves, self._nav_velocity, self._matrix)
                # As distance_flown computes it from looked-up commands (rows of the same values, the same layout).
                self._move_flown = self._flown(self._move_world_velocities[None])[0]

    # ------------------------------------------------------------------ reset

    def seed(self, seed: SeedLike, indices: Sequence[int] | np.ndarray | None = None) -> None:
        """
        Reseed clusters: an int gives the k-th listed cluster ``seed + k``; a sequence gives one
        seed per listed cluster; None draws fresh entropy. A cluster's disturbance stream is
        seeded from the same seed (an independent child of it).
        """
        idx = self._indices(indices)
        if seed is None:
            seeds: list[int | None] = [None] * len(idx)
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + k for k in range(len(idx))]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != len(idx):
                raise ValueError(
                    f"seed must be an int, None or one seed per cluster reset ({len(idx)}), got {len(seeds)} seeds"
                )
        for i, s in zip(idx, seeds):
            self.generators[i] = np.random.default_rng(s)
            self.disturbance_generators[i] = disturbance_stream(s)

    def reset(self, seed: SeedLike = None, indices: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """
        Start new episodes at the failure instant t0 for the given clusters (all by default).

        UAVs are placed uniformly in the cube; a cluster whose draw already meets the connectivity
        target is drawn again (up to ``MAX_RESET_DRAWS`` times). Then each disturbance draws the episode's own
        randomness from the disturbance streams. With ``min_uavs``, the episode's number of UAVs m is drawn first,
        uniformly in [min_uavs, n_uavs]; UAVs m .. n - 1 are absent (placed, but alive 0 from the start).

        :param seed: reseed those clusters first (see :meth:`seed`); None keeps their streams
        :param indices: clusters to reset; None means all
        :return: the observations of all clusters, (B, n, obs_dim) float32
        """
        idx = self._indices(indices)
        if seed is not None:
            self.seed(seed, idx)
        h, n = self._h, self.n_uavs
        if idx.size == 0:
            return self.observations()
        if self.config.min_uavs:
            counts = np.array([self.generators[i].integers(self.config.min_uavs, n + 1) for i in idx])
            self._present = self._present.copy()
            self._present[idx] = np.arange(n) < counts[:, None]
        pending = idx
        for _ in range(MAX_RESET_DRAWS):
            draws = np.stack([self.generators[i].uniform(-h, h, size=(n, 3)) for i in pending], axis=-1)  # (n, 3, k)
            draws = draws.transpose(1, 0, 2)  # (3, n, k)
            self._pos[:, :, pending] = draws
            again = self._start_met(draws, self._present[pending].T if self.config.min_uavs else None)
            pending = pending[again]
            if pending.size == 0:
                break
        else:
            raise ValueError(
                f"every one of {MAX_RESET_DRAWS} random placements of n_uavs={n} UAVs in a {self.config.cube_size} m cube "
                f"already meets the '{self.config.connectivity}' target with link range {self._range:.3g} m: "
                f"{self._cube_advice()}"
            )
        return self.set_positions(self._pos[:, :, idx].transpose(2, 1, 0), idx)

    #: Placements sampled (from a fixed seed, not the clusters' streams) to judge how often starts are already connected.
    _DENSITY_SAMPLES = 64

    def _start_met_fraction(self, cube_size: float) -> float:
        h = cube_size / 2.0
        sample = np.random.default_rng(0).uniform(-h, h, size=(3, self.n_uavs, self._DENSITY_SAMPLES))
        return float(self._start_met(sample).mean())

    def _check_start_density(self) -> None:
        """Refuse a task whose random starts almost always meet the target already: its resets would redraw for long."""
        fraction = self._start_met_fraction(self.config.cube_size)
        if fraction > MAX_START_MET_FRACTION:
            raise ValueError(
                f"ClusterConfig.cube_size {self.config.cube_size} m is too small for n_uavs={self.n_uavs} and a "
                f"{self._range:.3g} m link range: {fraction:.0%} of random starts already meet the "
                f"'{self.config.connectivity}' target (at most {MAX_START_MET_FRACTION:.0%} allowed); {self._cube_advice()}"
            )

    def _cube_advice(self) -> str:
        """Which cube_size would work: the smallest of 1.1^k times the cube where at most half the starts meet the target."""
        cube = self.config.cube_size
        for _ in range(60):
            cube *= 1.1
            if self._start_met_fraction(cube) <= 0.5:
                return f"use cube_size >= {math.ceil(cube)} m (there at most half of the random starts do)"
        return "use a larger cube_size or a shorter link range"

    def set_positions(
        self,
        positions: np.ndarray,
        indices: Sequence[int] | np.ndarray | None = None,
        copy_from: tuple[ClusterSim, np.ndarray] | None = None,
    ) -> np.ndarray:
        """
        Start episodes from given positions instead of random ones (scenarios, tests); the
        disturbances draw their episodes as in :meth:`reset`.

        :param positions: positions relative to the navigator in the cluster frame, metres,
            shape (len(indices), n, 3), inside the cube
        :param indices: clusters to set; None means all
        :param copy_from: a simulator of the same task and its clusters (one per listed cluster) whose
            disturbances' episodes (jammers, losses) and UAVs (``min_uavs``) these episodes take instead of drawing
            their own; without it each cluster keeps the UAVs of its last reset
        :return: the observations of all clusters, (B, n, obs_dim) float32
        """
        idx = self._indices(indices)
        p = np.asarray(positions, dtype=np.float64)
        if p.shape != (len(idx), self.n_uavs, 3):
            raise ValueError(f"positions must have shape {(len(idx), self.n_uavs, 3)}, got {p.shape}")
        if not np.isfinite(p).all() or np.abs(p).max() > self._h:
            raise ValueError(f"positions must be finite and inside the cube [-{self._h}, {self._h}]^3")
        self._pos[:, :, idx] = p.transpose(2, 1, 0)
        self._dist[:, idx] = np.sqrt((self._pos[:, :, idx] ** 2).sum(axis=0))
        self._steps[idx] = 0
        self._needs_reset[idx] = False
        self._any_needs_reset = bool(np.logical_or.reduce(self._needs_reset))
        self._velocities[:, :, idx] = 0.0
        if copy_from is not None:  # the origin's episodes, with their UAVs
            self._present = self._present.copy()
            self._present[idx] = copy_from[0]._present[np.asarray(copy_from[1], dtype=np.int64)]
        self._alive = self._alive.copy()
        self._alive[idx] = self._present[idx]
        self._all_alive = bool(self._alive.all())
        self._last_moves = None
        if copy_from is None:
            streams = [self.disturbance_generators[i] for i in idx]
            for disturbance in self.scenario.disturbances:
                if self.config.min_uavs:  # the episodes' UAVs; a disturbance of fixed n is called as before
                    disturbance.reset(idx, streams, p, self._present[idx])
                else:
                    disturbance.reset(idx, streams, p)
        else:
            origin, origin_indices = copy_from
            if len(origin.scenario.disturbances) != len(self.scenario.disturbances):
                raise ValueError("copy_from must be a simulator of a task with the same disturbances")
            for mine, theirs in zip(self.scenario.disturbances, origin.scenario.disturbances):
                mine.copy_episodes(theirs, np.asarray(origin_indices, dtype=np.int64), idx)
        if self._separation_sq is not None or self._interferers or self._keep_links:
            self._start_links(idx)
        return self.observations()

    def _start_links(self, idx: np.ndarray) -> None:
        """The separation exemptions, interference and links of episodes that start (no dropout: it is drawn per step)."""
        pos = self._pos[:, :, idx]
        squared = graph.squared_distances_bl(pos)
        if self._keep_links:
            self._squared[:, :, idx] = squared
        if self._separation_sq is not None:
            self._exempt[:, :, idx] = (squared < self._separation_sq) & graph.off_diagonal(self.n_uavs)
        adj = graph.adjacency_from_squared_bl(squared, self._range)
        interference = self._interference(self._pos, self._steps)
        if interference is not None:
            adj &= self._sinr_links(squared, interference[:, idx])
        if not self._alive[idx].all():  # an absent UAV has no link, so nobody hears it at the start
            alive_bl = self._alive[idx].T
            adj &= alive_bl[:, None, :] & alive_bl[None, :, :]
        self._links[:, :, idx] = adj

    def _indices(self, indices: Sequence[int] | np.ndarray | None) -> np.ndarray:
        if indices is None:
            return np.arange(self.num_clusters)
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.num_clusters):
            raise IndexError(f"cluster indices must be in [0, {self.num_clusters}), got {idx.tolist()}")
        return idx

    # ------------------------------------------------------------------ step

    def decode_actions(self, actions: np.ndarray) -> np.ndarray:
        """
        Validate actions of the configured action mode and return relative velocities v'_i.

        :param actions: ``"discrete"``: ints in [0, 6), shape (B, n); otherwise floats in
            [-1, 1], shape (B, n, 3)
        :return: velocities relative to the navigator in the cluster frame, (B, n, 3), m/s
        """
        return self._decode_bl(actions).transpose(2, 1, 0)

    def _decode_bl(self, actions: np.ndarray) -> np.ndarray:
        """:meth:`decode_actions` in the batch-last layout, (3, n, B)."""
        a = np.asarray(actions)
        if a.shape != self._action_shape:
            names = "(num_clusters, n_uavs)" if self.config.action_mode == "discrete" else "(num_clusters, n_uavs, 3)"
            raise ValueError(f"{self.config.action_mode} actions must have shape {names} = {self.action_shape}, got {a.shape}")
        if self._move_table is not None:
            _check_discrete(a)
            return self._move_table.take(a.T, axis=1)  # (3, n, B): relative_velocities of each move, looked up
        return relative_velocities(a, self.config).transpose(2, 1, 0)

    def step(self, actions: np.ndarray, compute_metrics: bool = False) -> StepResult:
        """
        Move every UAV of every cluster once: the one definition of the dynamics, with the
        scenario's hooks (:mod:`uav_cluster.scenario`) called at their points.

        :param actions: see :meth:`decode_actions`
        :param compute_metrics: compute algebraic connectivity (and biconnectivity, unless it is
            the target) for every cluster; otherwise only for clusters whose episode ends
        """
        if self._any_needs_reset:
            raise RuntimeError(
                f"clusters {np.flatnonzero(self._needs_reset).tolist()} have no running episode: call reset(indices=...) first"
            )
        b = self.num_clusters
        pos, velocities, exceeded, boundary_failure, view, alive = self._move(actions)
        steps = self._steps + self._c_one
        alive_bl = None if alive is None else alive.T  # (n, B)
        links = self._link_graph(pos, steps, view, alive_bl)
        collided = None if links.collided_bl is None else links.collided_bl.T
        outcome, terminated, truncated, done, any_done = self._outcome(
            pos, velocities, exceeded, boundary_failure, steps, alive, links, collided
        )
        metrics_mask, algebraic, biconnected = self._metrics(links, alive_bl, done, any_done, compute_metrics)
        return StepResult(
            observations=self.observations(),
            local_rewards=outcome.local_rewards,
            global_reward=outcome.global_reward,
            terminated=terminated,
            truncated=truncated,
            success=outcome.success,
            connected=links.connected,
            n_components=links.n_components,
            exceeded=exceeded.T,
            boundary_failure=boundary_failure,
            steps=steps.copy(),
            metrics_computed=metrics_mask,
            algebraic_connectivity=algebraic,
            biconnected=biconnected,
            target_met=links.target_met,
            collided=np.zeros((b, self.n_uavs), dtype=bool) if collided is None else collided,
            collision_failure=links.collision_failure,
            alive=self._alive.copy(),
        )

    def _move(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, StepView | None, np.ndarray | None]:
        """
        The step's move: the velocities of the actions (a lost UAV's zero), the new positions (reflected off the walls,
        or held at them where leaving fails), who tried to leave, which clusters failed at a wall, the disturbances'
        view of the step and who is alive (losses apply at its start).
        """
        h = self._h
        b = self.num_clusters
        velocities = self._decode_bl(actions)  # (3, n, B)
        self._last_moves = np.array(actions) if self._move_world_velocities is not None else None
        view = self._step_view() if self.scenario.disturbances else None
        alive = self._update_alive(view)  # (B, n) or None: losses apply at the start of the step
        if alive is not None:
            velocities = velocities * alive.T[None]  # a lost UAV no longer moves

        pos = self._pos + velocities * self._c_dt  # (3, n, B)
        boundary_failure: np.ndarray = np.zeros(b, dtype=bool)
        exceeded: np.ndarray
        if _within(pos, h):
            exceeded = np.zeros((self.n_uavs, b), dtype=bool)
        else:
            outside = np.abs(pos) > self._c_h
            exceeded = np.logical_or.reduce(outside, axis=0)  # (n, B), eq. (20): s'_i not in S
            if self.config.boundary == "rebound":
                # Reflect off the walls: 2 h - p above, -2 h - p below; v_max * dt <= h keeps a reflected UAV inside.
                np.subtract(np.copysign(self._c_two_h, pos), pos, out=pos, where=outside)
            else:
                np.clip(pos, -h, h, out=pos)
                boundary_failure = np.logical_or.reduce(exceeded, axis=0)
        return pos, velocities, exceeded, boundary_failure, view, alive

    def _link_graph(self, pos: np.ndarray, steps: np.ndarray, view: StepView | None, alive_bl: np.ndarray | None) -> _Links:
        """The communication graph (eq. 11) of the alive UAVs after the move, the links the disturbances take down,
        the collisions and the target."""
        pair_links: np.ndarray | None = None  # (pairs, B) where the graph is kept per pair (large n)
        adj: np.ndarray | None = None  # (n, n, B) otherwise
        collided_bl: np.ndarray | None = None
        collision_failure = np.zeros(self.num_clusters, dtype=bool)
        if self._pair_graph:
            pair_links = graph.pair_squared_distances_bl(pos) <= self._range * self._range
            rows, cols = graph.pairs(self.n_uavs)
            for disturbance in self.scenario.disturbances:
                assert view is not None  # made whenever there are disturbances
                up = disturbance.links_up(view)
                if up is not None:
                    pair_links &= up[:, rows, cols].T
            if alive_bl is not None:
                pair_links &= alive_bl[rows] & alive_bl[cols]  # a lost UAV has no link
            n_components = graph.n_components_pairs(pair_links, self.n_uavs)
            if alive_bl is not None:
                n_components -= self.n_uavs - alive_bl.sum(axis=0)  # each lost UAV is a component of its own
        else:
            adj = self._adjacency(pos, steps, view, alive_bl)
            if self._separation_sq is not None:
                collided_bl, collision_failure = self._collisions(self._squared, alive_bl)
            n_components = graph.n_components_bl(adj, alive_bl)
        connected = n_components == self._c_one
        if self.config.connectivity == "biconnected":
            assert adj is not None  # the pair graph is for the connected target only
            target_met = graph.biconnected_bl(adj, alive_bl)
        else:
            target_met = connected
        return _Links(pair_links, adj, collided_bl, collision_failure, n_components, connected, target_met)

    def _outcome(
        self, pos: np.ndarray, velocities: np.ndarray, exceeded: np.ndarray, boundary_failure: np.ndarray,
        steps: np.ndarray, alive: np.ndarray | None, links: _Links, collided: np.ndarray | None,
    ) -> tuple[TaskOutcome, np.ndarray, np.ndarray, np.ndarray, bool]:  # fmt: skip
        """The task's rewards, termination and success; the horizon truncates the rest. Keeps the step's state."""
        squares = pos * pos
        dist = squares[0] + squares[1]
        dist += squares[2]
        np.sqrt(dist, out=dist)  # (n, B)
        outcome = self.scenario.task.outcome(
            TaskInputs(
                dist.T,
                (dist - self._dist).T,
                exceeded.T,
                links.target_met,
                boundary_failure,
                steps,
                alive,
                collided,
                links.collision_failure,
            )
        )
        self._pos = pos
        self._dist = dist
        self._steps = steps
        self._velocities = velocities
        terminated = outcome.terminated
        done = terminated | (steps >= self._c_max_steps)
        truncated = done ^ terminated  # the horizon without termination
        any_done = _any(done)
        self._needs_reset = done
        self._any_needs_reset = any_done
        return outcome, terminated, truncated, done, any_done

    def _metrics(
        self, links: _Links, alive_bl: np.ndarray | None, done: np.ndarray, any_done: bool, compute_metrics: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The costly metrics (algebraic connectivity, biconnectivity) where asked for or where an episode ended."""
        b = self.num_clusters
        metrics_mask = np.ones(b, dtype=bool) if compute_metrics else done
        algebraic = self._no_metric.copy()
        biconnected = np.zeros(b, dtype=bool)
        if compute_metrics or any_done:
            if links.adj is not None:
                sub = links.adj[:, :, metrics_mask]
            else:
                assert links.pair_links is not None
                sub = graph.pairs_to_adjacency(links.pair_links[:, metrics_mask], self.n_uavs)
            sub_alive = None if alive_bl is None else alive_bl[:, metrics_mask]
            algebraic[metrics_mask] = graph.algebraic_connectivity_bl(sub, sub_alive)
            if self.config.connectivity == "biconnected":
                biconnected[metrics_mask] = links.target_met[metrics_mask]
            else:
                biconnected[metrics_mask] = graph.biconnected_bl(sub, sub_alive)
        return metrics_mask, algebraic, biconnected

    def _adjacency(self, pos: np.ndarray, steps: np.ndarray, view: StepView | None, alive_bl: np.ndarray | None) -> np.ndarray:
        """
        The links up after a move, (n, n, B): eq. (11), then the links the disturbances take down, the SINR under
        interference and the lost UAVs. Keeps the squared distances (for the separation) and the links (for the
        observation) where they are needed.
        """
        squared = graph.squared_distances_bl(pos) if self._needs_squared else None
        if squared is None:
            adj = graph.adjacency_bl(pos, self._range)
        else:
            adj = graph.adjacency_from_squared_bl(squared, self._range)
        if squared is not None:
            self._squared = squared
        for disturbance in self.scenario.disturbances:
            assert view is not None  # made whenever there are disturbances
            up = disturbance.links_up(view)
            if up is not None:
                adj &= up.transpose(1, 2, 0)
        interference = self._interference(pos, steps) if self._interferers else None
        if interference is not None:
            assert squared is not None
            adj &= self._sinr_links(squared, interference)
        if alive_bl is not None:
            adj &= alive_bl[:, None, :] & alive_bl[None, :, :]  # a lost UAV has no link
        if self._keep_links:
            self._links = adj
        return adj

    def _interference(self, pos_bl: np.ndarray, steps: np.ndarray) -> np.ndarray | None:
        """Interference at every UAV of every cluster, (n, B) watts, from the disturbances; keeps it in dB for the
        observations. None without interferers."""
        if not self._interferers:
            return None
        positions = pos_bl.transpose(2, 1, 0)
        total = np.zeros((self.num_clusters, self.n_uavs))  # (B, n)
        for interferer in self._interferers:
            power = interferer.interference(positions, steps)
            if power is not None:
                total = total + power
        assert self._radio is not None
        self._interference_db = 10.0 * np.log10(1.0 + total / self._radio.noise_power_w)
        return np.asarray(total).T

    def _sinr_links(self, squared: np.ndarray, interference: np.ndarray) -> np.ndarray:
        """
        Links whose SINR clears the threshold at both ends (radio module), (n, n, M), from squared distances
        (n, n, M) and interference (n, M). A receiver without interference keeps eq. (11)'s decision exactly.
        """
        assert self._radio is not None
        reach = self._radio.jammed_range_sq(interference)  # (n, M)
        clear = interference == 0.0
        if not clear.any():  # every receiver jammed: up where d^2 is within the shorter of the two ranges
            return squared <= np.minimum(reach[:, None, :], reach[None, :, :])
        up = (squared <= reach[:, None, :]) | clear[:, None, :]
        up &= (squared <= reach[None, :, :]) | clear[None, :, :]
        return up

    def _collisions(self, squared: np.ndarray | None, alive_bl: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray]:
        """UAVs closer than the separation to another alive UAV, (n, B) or None, and the test env's failures (B,)."""
        failure = np.zeros(self.num_clusters, dtype=bool)
        if self._separation_sq is None:
            return None, failure
        assert squared is not None
        close = (squared < self._separation_sq) & graph.off_diagonal(self.n_uavs)
        if alive_bl is not None:
            close &= alive_bl[:, None, :] & alive_bl[None, :, :]
        self._exempt &= close  # a pair that started too close is exempt until it first separates
        collided = (close & ~self._exempt).any(axis=1)  # (n, B)
        if self.config.boundary == "fail":
            failure = collided.any(axis=0)
        return collided, failure

    def disturbance(self, kind: type[D]) -> D | None:
        """The scenario's disturbance of a class (e.g. ``Jammer``), or None where the config leaves it off."""
        return next((d for d in self.scenario.disturbances if isinstance(d, kind)), None)

    def distance_flown(self, world_velocities: np.ndarray | None = None) -> np.ndarray:
        """
        Distance each UAV flew in the last step in the world frame, ``|v_o + M^T v'| dt``, (B, n) metres; 0 for a lost UAV.

        :param world_velocities: :meth:`world_velocity_commands`, where the caller has them already (the distances of
            discrete moves are looked up instead, the same values)
        """
        if self._move_flown is not None and self._last_moves is not None and self._all_alive:
            return self._move_flown.take(self._last_moves)  # the distances of the moves' commands, looked up
        wv = self.world_velocity_commands() if world_velocities is None else world_velocities
        flown = self._flown(wv)
        return flown if self._all_alive else flown * self._alive

    def _flown(self, world_velocities: np.ndarray) -> np.ndarray:
        """``|v| dt`` of world velocities (B, n, 3), (B, n)."""
        return np.sqrt(np.einsum("bnc,bnc->bn", world_velocities, world_velocities)) * self.config.dt

    @property
    def interference_db(self) -> np.ndarray:
        """Interference each UAV receives now, dB above the noise floor, (B, n) (zeros without a jammer)."""
        return self._interference_db.copy()

    def _step_view(self) -> StepView:
        return StepView(self._pos.transpose(2, 1, 0), self._steps, self._alive, self.generators, self.disturbance_generators)

    def _update_alive(self, view: StepView | None) -> np.ndarray | None:
        """The alive mask of this step from the disturbances' alive hooks; None while every UAV is alive."""
        if view is not None:
            for disturbance in self.scenario.disturbances:
                alive = disturbance.alive(view)
                if alive is not None:
                    self._alive = self._alive & alive
                    self._all_alive = bool(self._alive.all())
        return None if self._all_alive else self._alive

    def step_single(self, action: np.ndarray, compute_metrics: bool = False) -> ClusterStep:
        """
        Move every UAV of the only cluster once: :meth:`step` of a simulator with num_clusters == 1,
        without the batch axis, flags and counts as Python scalars.

        :param action: ``"discrete"``: ints in [0, 6), shape (n,); otherwise floats in [-1, 1], shape (n, 3)
        :param compute_metrics: compute algebraic connectivity and biconnectivity even if the
            episode goes on
        """
        if self.num_clusters != 1:
            raise ValueError(f"step_single steps a simulator of one cluster, this one has num_clusters={self.num_clusters}")
        a = np.asarray(action)
        if a.shape != self._action_shape[1:]:
            names = "(n_uavs,)" if self.config.action_mode == "discrete" else "(n_uavs, 3)"
            mode = self.config.action_mode
            raise ValueError(f"{mode} action must have shape {names} = {self._action_shape[1:]}, got {a.shape}")
        r = self.step(a[None], compute_metrics)
        # per-cluster fields (of size 1) as Python scalars (.item()), per-UAV ones as arrays
        return ClusterStep._make([field.item() if field.ndim == 1 else field[0] for field in r])

    def _start_met(self, pos_bl: np.ndarray, present_bl: np.ndarray | None = None) -> np.ndarray:
        """
        Whether random starts (3, n, k) already meet the target, by eq. (11) alone (the same on every task).

        :param present_bl: (n, k) the UAVs of each episode (``min_uavs``), or None for all of them
        """
        if present_bl is not None:
            adj = graph.adjacency_bl(pos_bl, self._range)
            if self.config.connectivity == "biconnected":
                return graph.biconnected_bl(adj, present_bl)
            return graph.connected_bl(adj, present_bl)
        if self.config.connectivity == "biconnected":
            return graph.biconnected_bl(graph.adjacency_bl(pos_bl, self._range))
        if self.n_uavs >= graph.SPARSE_MIN_N and pos_bl.shape[2] >= graph.PAIR_MIN_M:  # many starts at once
            links = graph.pair_squared_distances_bl(pos_bl) <= self._range * self._range
            return graph.n_components_pairs(links, self.n_uavs) == 1
        return graph.connected_bl(graph.adjacency_bl(pos_bl, self._range))

    # ------------------------------------------------------------------ views

    @property
    def action_shape(self) -> tuple[int, ...]:
        """Shape of the actions :meth:`step` takes: (B, n) discrete, (B, n, 3) otherwise."""
        return self._action_shape

    @property
    def observation_layout(self) -> ObservationLayout:
        """How a UAV's observation row is laid out (own part, neighbour slots, masks)."""
        return self.scenario.observation.layout

    @property
    def steps(self) -> np.ndarray:
        """Steps taken in the current episode of each cluster, (B,)."""
        return self._steps.copy()

    @property
    def alive(self) -> np.ndarray:
        """Which UAVs are alive, (B, n) bool (all True unless a disturbance removes UAVs)."""
        return self._alive.copy()

    @property
    def links(self) -> np.ndarray | None:
        """
        The links up now, (B, n, n) bool, with everything the task takes down (interference, lost UAVs), where the
        observation reads them (neighbour sensing); None otherwise.
        """
        return self._links.transpose(2, 0, 1).copy() if self._keep_links else None

    @property
    def positions(self) -> np.ndarray:
        """Positions relative to the navigator in the cluster frame, metres, (B, n, 3)."""
        return self._pos.transpose(2, 1, 0).copy()

    @property
    def velocities(self) -> np.ndarray:
        """Relative velocities v'_i commanded in the last step, cluster frame, m/s, (B, n, 3)."""
        return self._velocities.transpose(2, 1, 0).copy()

    @property
    def world_to_cluster_matrix(self) -> np.ndarray:
        """M = M2(beta) M3(zeta) of the navigator's velocity (eq. 2)."""
        return self._matrix.copy()

    def observations(self) -> np.ndarray:
        """Every cluster's joint observation, (B, n, obs_dim) float32, from the scenario's observation hook."""
        inputs = ObservationInputs(
            self._pos.transpose(2, 1, 0),
            None if self._all_alive else self._alive,
            self._links.transpose(2, 0, 1) if self._keep_links else None,
            self._interference_db if self._interferers else None,
            self._squared.transpose(2, 0, 1) if self._keep_links else None,
        )
        return self.scenario.observation.observe(inputs)

    def navigator_positions(self) -> np.ndarray:
        """World (NED) position of each cluster's virtual navigator now, (B, 3)."""
        if self._navigator_track is not None:
            return self._navigator_track.take(self._steps, axis=0)
        t = self._steps * self.config.dt
        return self._nav_position + t[:, None] * self._nav_velocity

    def world_positions(self) -> np.ndarray:
        """World (NED) positions of the UAVs, (B, n, 3)."""
        return cluster_to_world(self._pos.transpose(2, 1, 0), self.navigator_positions()[:, None, :], self._matrix)

    def world_velocity_commands(self) -> np.ndarray:
        """World (NED) velocity each UAV was commanded to fly in the last step, (B, n, 3)."""
        if self._last_moves is not None and self._move_world_velocities is not None and self._all_alive:
            return self._move_world_velocities.take(self._last_moves, axis=0)  # the commands of the moves, looked up
        return cluster_velocity_to_world(self._velocities.transpose(2, 1, 0), self._nav_velocity, self._matrix)


def _within(values: np.ndarray, bound: float) -> bool:
    """Whether all values (any shape) are in [-bound, bound]."""
    if values.size <= _FEW:
        listed = values.ravel().tolist()
        return max(listed) <= bound and min(listed) >= -bound
    return bool(np.maximum.reduce(np.abs(values), axis=None) <= bound)


def _any(flags: np.ndarray) -> bool:
    """Whether any of the flags (B,) is set."""
    return any(flags.tolist()) if flags.size <= _FEW else bool(np.logical_or.reduce(flags))


def disturbance_stream(seed: int | None) -> np.random.Generator:
    """The disturbance stream of a cluster seeded with ``seed``: a child of the seed independent of ``default_rng(seed)``."""
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(DISTURBANCE_SPAWN_KEY,)))

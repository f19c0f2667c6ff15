"""The batched simulator: B clusters of n UAVs stepped together. The only place the dynamics live.

State of cluster b: the positions R'_i of its UAVs relative to the virtual navigator in the
cluster frame (eq. 5). The navigator flies p_o(t0) + v_o(t0) t, so the cluster frame does not
rotate and a UAV's relative velocity v'_i (eq. 6, the action) integrates directly:
``R'_i(t + dt) = R'_i(t) + v'_i dt``. The world position and NED velocity command follow from
:mod:`uav_cluster.frames`.

Arrays at the interface are batch-first, ``(B, n, 3)``; internally the batch is the last axis,
``(3, n, B)``, so numpy's inner loops run over clusters. A simulator of one cluster (B = 1) steps
through a lean path with far fewer numpy calls (:meth:`ClusterSim.step_single`); it computes the
same numbers with the same floating-point operations as the batched path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from uav_cluster import graph, rewards
from uav_cluster.config import MAX_RESET_DRAWS, N_DISCRETE_ACTIONS, ClusterConfig
from uav_cluster.frames import cluster_to_world, cluster_velocity_to_world, polar_direction, world_to_cluster_matrix

#: Unit directions of the discrete moves in the cluster frame: +x, -x, +y, -y, +z, -z. They are the
#: distinct directions of the paper's grid beta in {-pi/2, 0, pi/2} x zeta in {0, pi/2, pi, 3pi/2}.
DISCRETE_DIRECTIONS = np.array(
    [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]
)

SeedLike = int | Sequence[int] | None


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
        if a.dtype.kind not in "iu":
            raise _discrete_dtype_error(a)
        if a.size and (a.min() < 0 or a.max() >= N_DISCRETE_ACTIONS):
            raise _discrete_range_error(a)
        return DISCRETE_DIRECTIONS[a] * config.v_max
    if a.ndim < 1 or a.shape[-1] != 3:
        raise ValueError(f"{mode} actions must have a last axis of size 3, got shape {a.shape}")
    if a.dtype.kind != "f":
        raise ValueError(f"{mode} actions must be floats, got dtype {a.dtype}")
    low, high = a.min(), a.max()
    if not (low >= -1.0 and high <= 1.0):  # also catches NaN
        raise ValueError(f"{mode} actions must be finite and in [-1, 1], got values in [{low}, {high}]")
    a = a.astype(np.float64)
    if mode == "polar":
        # (v, beta, zeta) of section 4.4: v in [0, v_max], beta in [-pi/2, pi/2], zeta in [0, 2 pi]
        speed = (a[..., 0] + 1.0) * (0.5 * config.v_max)
        return polar_direction(a[..., 1] * (np.pi / 2.0), (a[..., 2] + 1.0) * np.pi) * speed[..., None]
    norm = np.sqrt(np.einsum("...c,...c->...", a, a))[..., None]
    return a * (config.v_max / np.maximum(norm, 1.0))


def _discrete_dtype_error(actions: np.ndarray) -> ValueError:
    return ValueError(f"discrete actions must be integers, got dtype {actions.dtype}")


def _discrete_range_error(actions: np.ndarray) -> ValueError:
    return ValueError(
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

    observations: np.ndarray  # (B, n, 3) float32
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


class ClusterSim:
    """
    B independent clusters of one :class:`ClusterConfig`.

    Each cluster has its own random generator, so cluster b of a batch follows exactly the
    trajectory a single-cluster simulator would with the same seed. There is no automatic reset:
    after an episode ends, ``reset(indices=...)`` starts the next one of those clusters.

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
        #: One random generator per cluster; a face may put its own generator in place.
        self.generators: list[np.random.Generator] = [np.random.default_rng() for _ in range(self.num_clusters)]
        n, b = self.n_uavs, self.num_clusters
        self._pos = np.zeros((3, n, b))  # (3, n, B) metres, cluster frame
        self._dist = np.zeros((n, b))  # (n, B) distance to the navigator at the last step
        self._steps = np.zeros(b, dtype=np.int64)
        self._needs_reset = np.ones(b, dtype=bool)
        self._velocities = np.zeros((3, n, b))  # last commanded relative velocities, cluster frame
        self._nav_position = np.asarray(config.navigator_position)
        self._nav_velocity = np.asarray(config.navigator_velocity)
        self._init_single_path()

    #: Views of ``_pos`` kept by the single-cluster path: a pickle would turn them into copies, so they are made anew
    _POSITION_VIEWS = ("_pos_columns", "_pos_rows", "_pos_batch_first")

    def _make_position_views(self) -> None:
        pos = self._pos[:, :, 0]  # (3, n), C-contiguous
        self._pos_columns, self._pos_rows = pos[:, :, None], pos[:, None, :]
        self._pos_batch_first = self._pos.transpose(2, 1, 0)  # (1, n, 3)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in self._POSITION_VIEWS:
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if "_single_pos" in state:
            self._make_position_views()

    def _init_single_path(self) -> None:
        """Constants and scratch arrays of :meth:`_step_one`, each value computed as the batched path computes it."""
        cfg, n = self.config, self.n_uavs
        # Navigator positions of every step of an episode, as navigator_positions computes them.
        self._navigator_track: np.ndarray | None = None
        if cfg.max_steps <= 100_000:
            t = np.arange(cfg.max_steps + 1) * cfg.dt
            self._navigator_track = self._nav_position + t[:, None] * self._nav_velocity
        self._world_velocity_rows: np.ndarray | None = None  # world_velocity_commands of the last step, once
        if self.num_clusters != 1:
            return
        self._single_shape = self.action_shape[1:]
        self._discrete = cfg.action_mode == "discrete"
        self._move_velocities = DISCRETE_DIRECTIONS * cfg.v_max  # (6, 3): v' of each discrete move
        self._move_velocities_bl = np.ascontiguousarray(self._move_velocities.T)[:, :, None]  # (3, 6, 1)
        self._move_steps = np.ascontiguousarray((self._move_velocities * cfg.dt).T)  # (3, 6): v' dt
        # NED commands of the moves. A command's component is one product v_max M_kj (the other two
        # are products with 0), plus v_o: the same in any summation order, except for the sign of a
        # zero, which survives only where a component of v_o is -0.0.
        self._move_world_velocities: np.ndarray | None = None
        if not any(v == 0.0 and math.copysign(1.0, v) < 0.0 for v in cfg.navigator_velocity):
            self._move_world_velocities = cluster_velocity_to_world(self._move_velocities, self._nav_velocity, self._matrix)
        # The state is stepped in place; the scratch arrays and their views are made once.
        self._single_pos = self._pos
        self._make_position_views()
        self._scratch_squares = np.empty((3, n))
        self._scratch_norms = np.empty(n)
        self._scratch_diff = np.empty((3, n, n))
        self._scratch_sq = np.empty((n, n))
        self._scratch_reach = np.empty((n, n), dtype=bool)
        self._identity = np.eye(n, dtype=bool)
        # Scalar operands as 0-d arrays (numpy converts a Python float on every call); same values.
        self._c_h = np.array(self._h)
        self._c_neg_h = np.array(-self._h)
        self._c_two_h = np.array(2.0 * self._h)
        self._c_range_sq = np.array(self._range * self._range)
        self._c_zero = np.array(0.0)
        self._c_minus_one = np.array(-1.0)
        self._c_l_max = np.array(cfg.l_max)
        self._c_neg_max_step = np.array(-(cfg.v_max * cfg.dt))
        self._c_r_c = np.array(cfg.r_c)
        self._c_no_penalty = np.array(cfg.r_c * 0.0)
        self._retreat_coefficients = np.array([1.0 / cfg.sigma2, 1.0 / cfg.sigma1])  # eq. (18), indexed by delta >= 0
        self._paper_signs = np.array([1.0, -1.0])
        # Adding r_c * 0 (no UAV left S) to a reward changes no bit of it unless r_c * 0 is +0.0.
        self._penalty_free = math.copysign(1.0, cfg.r_c * 0.0) < 0.0
        self._r2 = float(cfg.r2)
        self._running_flag = np.zeros(1, dtype=bool)

    # ------------------------------------------------------------------ reset

    def seed(self, seed: SeedLike, indices: Sequence[int] | np.ndarray | None = None) -> None:
        """
        Reseed clusters: an int gives the k-th listed cluster ``seed + k``; a sequence gives one
        seed per listed cluster; None draws fresh entropy.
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

    def reset(self, seed: SeedLike = None, indices: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """
        Start new episodes at the failure instant t0 for the given clusters (all by default).

        UAVs are placed uniformly in the cube; a cluster whose draw already meets the connectivity
        target is drawn again (up to 100 times).

        :param seed: reseed those clusters first (see :meth:`seed`); None keeps their streams
        :param indices: clusters to reset; None means all
        :return: the observations of all clusters, (B, n, 3) float32
        """
        idx = self._indices(indices)
        if seed is not None:
            self.seed(seed, idx)
        h, n = self._h, self.n_uavs
        if idx.size == 0:
            return self.observations()
        pending = idx
        for _ in range(MAX_RESET_DRAWS):
            draws = np.stack([self.generators[i].uniform(-h, h, size=(n, 3)) for i in pending], axis=-1)  # (n, 3, k)
            draws = draws.transpose(1, 0, 2)  # (3, n, k)
            self._pos[:, :, pending] = draws
            again = self._target_met_bl(graph.adjacency_bl(draws, self._range))
            pending = pending[again]
            if pending.size == 0:
                break
        else:
            raise ValueError(
                f"every one of {MAX_RESET_DRAWS} random placements of n_uavs={n} UAVs in a {self.config.cube_size} m cube "
                f"already meets the '{self.config.connectivity}' target with link range {self._range:.3g} m: "
                "the task is trivial; use a larger cube, a shorter range or more UAVs"
            )
        return self.set_positions(self._pos[:, :, idx].transpose(2, 1, 0), idx)

    def set_positions(self, positions: np.ndarray, indices: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """
        Start episodes from given positions instead of random ones (scenarios, tests).

        :param positions: positions relative to the navigator in the cluster frame, metres,
            shape (len(indices), n, 3), inside the cube
        :param indices: clusters to set; None means all
        :return: the observations of all clusters, (B, n, 3) float32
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
        self._velocities[:, :, idx] = 0.0
        self._world_velocity_rows = None
        return self.observations()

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
        if a.shape != self.action_shape:
            names = "(num_clusters, n_uavs)" if self.config.action_mode == "discrete" else "(num_clusters, n_uavs, 3)"
            raise ValueError(f"{self.config.action_mode} actions must have shape {names} = {self.action_shape}, got {a.shape}")
        if self.config.action_mode == "discrete":
            return relative_velocities(a.T, self.config).transpose(2, 0, 1)
        return relative_velocities(a, self.config).transpose(2, 1, 0)

    def step(self, actions: np.ndarray, compute_metrics: bool = False) -> StepResult:
        """
        Move every UAV of every cluster once.

        :param actions: see :meth:`decode_actions`
        :param compute_metrics: compute algebraic connectivity (and biconnectivity, unless it is
            the target) for every cluster; otherwise only for clusters whose episode ends
        """
        if self._needs_reset.any():
            raise RuntimeError(
                f"clusters {np.flatnonzero(self._needs_reset).tolist()} have no running episode: call reset(indices=...) first"
            )
        if self.num_clusters > 1:
            return self._step_batched(actions, compute_metrics)
        a = np.asarray(actions)
        if a.shape != self.action_shape:
            self._decode_bl(a)  # raises the shape error
        one = self._step_one(a[0], compute_metrics)
        done = np.array([one.terminated or one.truncated])
        self._needs_reset = done
        return StepResult(
            observations=one.observations[None],
            local_rewards=one.local_rewards[None],
            global_reward=np.array([one.global_reward]),
            terminated=np.array([one.terminated]),
            truncated=np.array([one.truncated]),
            success=np.array([one.success]),
            connected=np.array([one.connected]),
            n_components=np.array([one.n_components], dtype=np.int64),
            exceeded=one.exceeded[None],
            boundary_failure=np.array([one.boundary_failure]),
            steps=np.array([one.steps], dtype=np.int64),
            metrics_computed=np.ones(1, dtype=bool) if compute_metrics else done,
            algebraic_connectivity=np.array([one.algebraic_connectivity]),
            biconnected=np.array([one.biconnected]),
        )

    def step_single(self, action: np.ndarray, compute_metrics: bool = False) -> ClusterStep:
        """
        Move every UAV of the only cluster once: :meth:`step` of a simulator with num_clusters == 1,
        without the batch axis. Every number equals that of ``step(action[None])``.

        :param action: ``"discrete"``: ints in [0, 6), shape (n,); otherwise floats in [-1, 1], shape (n, 3)
        :param compute_metrics: compute algebraic connectivity and biconnectivity even if the
            episode goes on
        """
        if self.num_clusters != 1:
            raise ValueError(f"step_single steps a simulator of one cluster, this one has num_clusters={self.num_clusters}")
        if self._needs_reset[0]:
            raise RuntimeError("clusters [0] have no running episode: call reset(indices=...) first")
        a = np.asarray(action)
        if a.shape != self._single_shape:
            names = "(n_uavs,)" if self.config.action_mode == "discrete" else "(n_uavs, 3)"
            raise ValueError(f"{self.config.action_mode} action must have shape {names} = {self._single_shape}, got {a.shape}")
        one = self._step_one(a, compute_metrics)
        # An array of the simulator's own: the one step() leaves here is also a StepResult's metrics_computed.
        flag = self._running_flag
        flag[0] = one.terminated or one.truncated
        self._needs_reset = flag
        return one

    def _step_one(self, action: np.ndarray, compute_metrics: bool) -> ClusterStep:
        """
        The step of the only cluster: the floating-point operations of :meth:`_step_batched` on
        (3, n) arrays, in place where possible, the graph searched as bit sets, Python scalars for
        arrays of size 1.

        :param action: the joint action, shape already checked
        """
        cfg = self.config
        n = self.n_uavs
        if self._pos is not self._single_pos:  # _step_batched replaced the state
            self._single_pos[...] = self._pos
            self._pos = self._single_pos
        pos = self._pos_columns[:, :, 0]
        if self._discrete:
            if action.dtype.kind not in "iu":
                raise _discrete_dtype_error(action)
            codes = action.tolist()
            if min(codes) < 0 or max(codes) >= N_DISCRETE_ACTIONS:
                raise _discrete_range_error(action)
            velocities = self._move_velocities_bl.take(action, axis=1)  # (3, n, 1)
            pos += self._move_steps.take(action, axis=1)
            if self._move_world_velocities is not None:
                self._world_velocity_rows = self._move_world_velocities.take(action, axis=0)
        else:
            rows = relative_velocities(action, cfg)  # (n, 3)
            velocities = rows.T[:, :, None]
            pos += rows.T * cfg.dt
            self._world_velocity_rows = None
        outside: np.ndarray = np.abs(pos) > self._c_h
        left = bool(np.count_nonzero(outside))
        boundary_failure = False
        if not left:
            exceeded: np.ndarray = np.zeros(n, dtype=bool)
        else:
            exceeded = np.asarray(outside.any(axis=0))  # eq. (20): s'_i not in S
            if cfg.boundary == "rebound":
                # Reflect off the walls in place: 2 h - p above, -2 h - p below, as the batched path.
                np.subtract(np.copysign(self._c_two_h, pos), pos, out=pos, where=outside)
            else:
                np.clip(pos, self._c_neg_h, self._c_h, out=pos)
                boundary_failure = True

        # Squared distances summed as graph.squared_distances_bl sums them; the zero diagonal gives I + A.
        diff = np.subtract(self._pos_columns, self._pos_rows, out=self._scratch_diff)  # (3, n, n)
        np.multiply(diff, diff, out=diff)
        sq = np.add(diff[0], diff[1], out=self._scratch_sq)
        sq += diff[2]
        reach = np.less_equal(sq, self._c_range_sq, out=self._scratch_reach)
        if cfg.link_dropout > 0.0:
            reach &= self._link_mask_bl()[:, :, 0] | self._identity
        rows_bits = graph.bit_rows(reach)
        n_components = graph.n_components_bits(rows_bits)
        connected = n_components == 1
        biconnected_target = cfg.connectivity == "biconnected"
        target_met = graph.biconnected_bits(rows_bits) if biconnected_target else connected
        success = target_met and not boundary_failure

        # Rewards: eq. (18) shaping as rewards.shaping_reward, rewritten as magnitude * factor with the
        # same products: factor = -delta / max_step (approach) or -1 (retreat), times (d > l_max).
        squares = np.multiply(pos, pos, out=self._scratch_squares)
        norms = np.add(squares[0], squares[1], out=self._scratch_norms)
        norms += squares[2]
        dist = np.sqrt(norms)  # (n,)
        delta = dist - self._dist[:, 0]
        retreat = delta >= self._c_zero
        magnitude = np.exp(dist * self._retreat_coefficients.take(retreat))
        if cfg.shaping == "paper":
            factor = self._paper_signs.take(retreat)
        else:
            factor = delta / self._c_neg_max_step
            np.copyto(factor, self._c_minus_one, where=retreat)
        factor *= dist > self._c_l_max
        local = magnitude * factor
        if left:
            local += self._c_r_c * exceeded  # rewards.local_reward
        elif not self._penalty_free:
            local += self._c_no_penalty
        global_reward = self._r2 if success else 0.0

        steps = self._steps.item() + 1
        self._steps[0] = steps
        self._dist = dist[:, None]
        self._velocities = velocities
        terminated = success or boundary_failure
        truncated = steps >= cfg.max_steps and not terminated

        metrics = compute_metrics or terminated or truncated
        algebraic = math.nan
        biconnected = False
        if metrics:
            adj = reach & ~self._identity
            algebraic = float(graph.algebraic_connectivity_bl(adj[:, :, None])[0])
            biconnected = target_met if biconnected_target else graph.biconnected_bits(rows_bits)

        obs = pos / self._c_h if cfg.observation_units == "normalized" else pos
        return ClusterStep(
            obs.astype(np.float32).T,
            local,
            global_reward,
            terminated,
            truncated,
            success,
            connected,
            n_components,
            exceeded,
            boundary_failure,
            steps,
            metrics,
            algebraic,
            biconnected,
        )

    def _step_batched(self, actions: np.ndarray, compute_metrics: bool) -> StepResult:
        """:meth:`step` of any number of clusters, batch-last."""
        cfg = self.config
        h = self._h
        b = self.num_clusters
        velocities = self._decode_bl(actions)  # (3, n, B)
        self._world_velocity_rows = None
        pos = self._pos + velocities * cfg.dt  # (3, n, B)
        boundary_failure: np.ndarray = np.zeros(b, dtype=bool)
        exceeded: np.ndarray
        if np.abs(pos).max() <= h:
            exceeded = np.zeros((self.n_uavs, b), dtype=bool)
        else:
            exceeded = np.asarray((np.abs(pos) > h).any(axis=0))  # (n, B), eq. (20): s'_i not in S
            if cfg.boundary == "rebound":
                # Reflect off the walls; v_max * dt <= h keeps a reflected UAV inside.
                pos = np.where(pos > h, 2.0 * h - pos, pos)
                pos = np.where(pos < -h, -2.0 * h - pos, pos)
            else:
                np.clip(pos, -h, h, out=pos)
                boundary_failure = np.asarray(exceeded.any(axis=0))

        # Communication graph (eq. 11) and the connectivity target.
        adj = graph.adjacency_bl(pos, self._range)  # (n, n, B)
        if cfg.link_dropout > 0.0:
            adj &= self._link_mask_bl()
        reach = graph.closure_bl(adj)
        n_components = graph.n_components_from_closure_bl(reach)
        connected = n_components == 1
        biconnected_target = cfg.connectivity == "biconnected"
        target_met = graph.biconnected_bl(adj) if biconnected_target else connected
        success = target_met & ~boundary_failure

        # Rewards: eq. (18) shaping, eq. (20) local, eq. (19) global.
        dist = np.sqrt(np.einsum("cnb,cnb->nb", pos, pos))  # (n, B)
        max_step = cfg.v_max * cfg.dt if cfg.shaping == "progress" else None
        shaping = rewards.shaping_reward(dist, dist - self._dist, cfg.l_max, cfg.sigma1, cfg.sigma2, max_step)
        local = rewards.local_reward(shaping, exceeded, cfg.r_c)
        global_r = rewards.global_reward(success, cfg.r2)

        self._pos = pos
        self._dist = dist
        self._steps += 1
        self._velocities = velocities
        terminated = success | boundary_failure
        truncated = (self._steps >= cfg.max_steps) & ~terminated
        done = terminated | truncated
        self._needs_reset = done

        metrics_mask = np.ones(b, dtype=bool) if compute_metrics else done
        algebraic = np.full(b, np.nan)
        biconnected = np.zeros(b, dtype=bool)
        if metrics_mask.any():
            sub = adj[:, :, metrics_mask]
            algebraic[metrics_mask] = graph.algebraic_connectivity_bl(sub)
            biconnected[metrics_mask] = target_met[metrics_mask] if biconnected_target else graph.biconnected_bl(sub)

        return StepResult(
            observations=self.observations(),
            local_rewards=local.T,
            global_reward=global_r,
            terminated=terminated,
            truncated=truncated,
            success=success,
            connected=connected,
            n_components=n_components,
            exceeded=exceeded.T,
            boundary_failure=boundary_failure,
            steps=self._steps.copy(),
            metrics_computed=metrics_mask,
            algebraic_connectivity=algebraic,
            biconnected=biconnected,
        )

    def _link_mask_bl(self) -> np.ndarray:
        """Links up in this step under link_dropout: symmetric, one draw per pair and cluster."""
        n = self.n_uavs
        iu = np.triu_indices(n, 1)
        up = np.stack([rng.random(len(iu[0])) >= self.config.link_dropout for rng in self.generators], axis=-1)  # (pairs, B)
        mask = np.zeros((n, n, self.num_clusters), dtype=bool)
        mask[iu] = up
        mask[iu[1], iu[0]] = up
        return mask

    def _target_met_bl(self, adj_bl: np.ndarray) -> np.ndarray:
        if self.config.connectivity == "biconnected":
            return graph.biconnected_bl(adj_bl)
        return graph.connected_bl(adj_bl)

    # ------------------------------------------------------------------ views

    @property
    def action_shape(self) -> tuple[int, ...]:
        """Shape of the actions :meth:`step` takes: (B, n) discrete, (B, n, 3) otherwise."""
        b, n = self.num_clusters, self.n_uavs
        return (b, n) if self.config.action_mode == "discrete" else (b, n, 3)

    @property
    def steps(self) -> np.ndarray:
        """Steps taken in the current episode of each cluster, (B,)."""
        return self._steps.copy()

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
        """Every cluster's joint observation, (B, n, 3) float32 (normalised or metres, as configured)."""
        obs = self._pos.transpose(2, 1, 0)
        if self.config.observation_units == "normalized":
            obs = obs / self._h
        return obs.astype(np.float32)

    def navigator_positions(self) -> np.ndarray:
        """World (NED) position of each cluster's virtual navigator now, (B, 3)."""
        if self._navigator_track is not None:
            return self._navigator_track[self._steps]
        t = self._steps * self.config.dt
        return self._nav_position + t[:, None] * self._nav_velocity

    def world_positions(self) -> np.ndarray:
        """World (NED) positions of the UAVs, (B, n, 3)."""
        if self.num_clusters == 1 and self._navigator_track is not None and self._pos is self._single_pos:
            # cluster_to_world of the only cluster, with the navigator's position looked up
            return self._pos_batch_first @ self._matrix + self._navigator_track[self._steps.item()]
        return cluster_to_world(self._pos.transpose(2, 1, 0), self.navigator_positions()[:, None, :], self._matrix)

    def world_velocity_commands(self) -> np.ndarray:
        """World (NED) velocity each UAV was commanded to fly in the last step, (B, n, 3)."""
        rows = self._world_velocity_rows
        if rows is not None:
            # Looked up by step_single; handed out once, so that every call returns a new array.
            self._world_velocity_rows = None
            return rows[None]
        return cluster_velocity_to_world(self._velocities.transpose(2, 1, 0), self._nav_velocity, self._matrix)

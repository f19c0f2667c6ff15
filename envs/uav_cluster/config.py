"""Parameters of the UAV-cluster task (paper Table 1 and eq. 18-20).

The defaults define the task ``UAVCluster-v0``; they never change. A different task is a new id.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal, get_args

import numpy as np

from uav_cluster.radio import RadioModel

__all__ = ["ClusterConfig", "RadioModel", "make_config"]

ActionMode = Literal["discrete", "polar", "cartesian"]
BoundaryMode = Literal["rebound", "fail"]
ConnectivityTarget = Literal["connected", "biconnected"]
ObservationUnits = Literal["normalized", "metres"]
ShapingMode = Literal["progress", "paper"]
TaskKind = Literal["connect", "hold"]
ObservationKind = Literal["own", "neighbours", "all"]
#: The default K of ``observation="neighbours"``
NEIGHBOUR_SLOTS = 4

#: Number of discrete moves: +x, -x, +y, -y, +z, -z of the cluster frame at v_max.
N_DISCRETE_ACTIONS = 6
#: Redraws of a cluster's initial positions allowed before a reset gives up.
MAX_RESET_DRAWS = 1000
#: A simulator refuses a task whose random starts meet the target this often already (a reset would redraw too long).
MAX_START_MET_FRACTION = 0.95
MIN_UAVS, MAX_UAVS = 2, 128


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_vector3(value: Any) -> bool:
    try:
        return len(value) == 3 and all(_is_number(float(v)) for v in value)
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class ClusterConfig:
    """
    One UAV cluster rebuilding its communication network after a failure at t0.

    The one list of the task's fields: every face (``UAVClusterEnv``, ``parallel_env``, ``ClusterVecEnv``) takes them
    as keywords. The defaults, shown in the signature, are the task ``UAVCluster-v0``.

    :param n_uavs: number of UAVs n (2..128; the paper uses 8, 10, 12), or a pair ``(min, max)`` of ints with
        2 <= min <= max <= 128: each episode then has a number of UAVs drawn uniformly in [min, max]
        (``min_uavs = min``, ``n_uavs = max``). ``(8, 8)`` draws 8 every episode; the draw of a single value takes
        nothing from the cluster's random stream, so its episodes are those of ``n_uavs=8``, but the config still
        declares that UAVs may be absent (``min_uavs > 0``: alive masks are stored and masked as for a drawn number)
    :param cube_size: edge of the cubic state space S in metres, centred on the virtual navigator
    :param v_max: maximum speed of a UAV relative to the navigator, m/s
    :param dt: duration of one step in seconds; ``v_max * dt`` may not exceed half the cube
    :param comm_range: link range d_max in metres, or a :class:`RadioModel` whose
        ``max_range()`` (eq. 10) gives it (or a mapping of its fields, as JSON and YAML write one)
    :param shaping_radius: l_max of the shaping reward (eq. 18) in metres; ``None`` means the
        link range
    :param shaping: ``"progress"``: eq. (18) with the approach reward weighted by the fraction of
        ``v_max * dt`` the UAV covered towards the navigator (full for a straight approach at full
        speed), so that creeping inwards earns nothing extra; ``"paper"``: eq. (18) as written,
        which rewards any approach, however slow, with ``exp(d / sigma2)`` per step (a policy can
        farm it by approaching slowly; see the README)
    :param max_steps: steps after which an episode is truncated
    :param action_mode: ``"discrete"``: 6 moves at v_max along +-x, +-y, +-z of the cluster frame
        (the distinct velocities of the paper's beta x zeta grid, 5.1);
        ``"polar"``: (v, beta, zeta) from [-1, 1]^3 mapped to v in [0, v_max],
        beta in [-pi/2, pi/2], zeta in [0, 2 pi] (4.4); ``"cartesian"``: a velocity vector from
        [-1, 1]^3 times v_max, scaled down to norm v_max where longer
    :param boundary: ``"rebound"`` (training env: a UAV leaving S is reflected back inside and
        punished with r_c) or ``"fail"`` (test env: it stops at the wall, is punished with r_c,
        and the episode ends as a failure, even if the network connects in the same step)
    :param connectivity: the target: ``"connected"`` (the paper) or ``"biconnected"`` (its
        future work: no single UAV whose loss disconnects the network)
    :param link_dropout: probability that a link in range is down during a step (symmetric,
        independent per link and step), in [0, 1)
    :param sigma1: eq. (18) coefficient of the punishment ``-exp(d / sigma1)`` for not
        approaching the navigator while outside l_max; ``0 < sigma1 <= sigma2``
    :param sigma2: eq. (18) coefficient of the reward ``exp(d / sigma2)`` for approaching
    :param r2: R2 of eq. (19), the global reward on the step the target is reached (>= 0)
    :param r_c: r_c of eq. (20), added to the local reward of a UAV that tries to leave S (<= 0)
    :param navigator_velocity: the navigator's world (NED) velocity v_o(t0) in m/s: non-zero and
        not vertical (|beta| < pi/2), so that the cluster frame is defined
    :param navigator_position: the navigator's world (NED) position p_o(t0) in metres
    :param observation_units: ``"normalized"`` (positions divided by half the cube, in [-1, 1])
        or ``"metres"``
    :param task: ``"connect"``: the paper's, reach the target once (the episode ends there);
        ``"hold"``: keep the alive UAVs' network at the target until the horizon ``max_steps``
        (a truncation), ``r_hold`` per step held; success is the target met at the horizon
    :param observation: ``"own"``: the paper's, a UAV's own position; ``"neighbours"``: also its
        received interference, its alive flag and up to ``neighbour_slots`` neighbours it has a
        link to, nearest first, as relative positions with a presence mask
        (:class:`uav_cluster.scenario.NeighbourSensing`); ``"all"``: the same with every other UAV of the episode,
        linked or not, in ``n_uavs - 1`` slots (:class:`uav_cluster.scenario.AllUAVs`)
    :param neighbour_slots: K, the neighbour slots of ``observation="neighbours"`` (an int >= 0). With K = 0 a UAV
        observes its own position, its received interference and its alive flag, and no neighbour (the jamming task's
        sensing without the links); with ``observation="own"`` it is unused; with ``observation="all"`` it must stay at
        its default
    :param separation: minimum separation in metres (0: none), below the link range. Two alive
        UAVs closer than it after a step collide: ``r_sep`` each in the training env
        (``boundary="rebound"``), the end of the episode as a failure in the test env
        (``boundary="fail"``). A pair that starts closer is exempt until it first separates
    :param r_sep: added to the local reward of a UAV that collides (<= 0)
    :param r_hold: global reward of each step in which the target is met, ``task="hold"`` (>= 0)
    :param jammer_power_w: transmit power of a jammer in watts (0: no jammer). It interferes
        through the Friis loss of ``comm_range``'s radio (a RadioModel, or the default radio with
        the noise power that gives that range); a link is up where the SINR clears the
        threshold at both ends
    :param jammer_window: (first, last) step: the jammer is placed per episode at
        ``p_o(t0) + v_o t_j + o``, t_j = ``dt`` times a step drawn uniformly in the window,
        ``|o| <= jammer_offset``; in the cluster frame it drifts along -x at ``|v_o|``
    :param jammer_offset: r, the radius of the offset o in metres (>= 0)
    :param losses: UAVs lost per episode (0 .. n_uavs - 2), drawn from the disturbance stream
        with their steps uniform in ``loss_window``; a loss applies at the start of its step
    :param loss_window: (first, last) step of the losses, 1 <= first <= last <= max_steps
    :param min_uavs: 0, every episode has ``n_uavs`` UAVs; else each episode draws its number of UAVs m uniformly in
        [min_uavs, n_uavs] from the cluster's stream (2 <= min_uavs <= n_uavs): UAVs 0 .. m - 1 fly, the others are
        absent from the start (arrays padded to n_uavs, alive 0, as a lost UAV)
    """

    n_uavs: int = 8
    cube_size: float = 100.0
    v_max: float = 2.0
    dt: float = 1.0
    comm_range: float | RadioModel = 30.0
    shaping_radius: float | None = None
    shaping: ShapingMode = "progress"
    max_steps: int = 200
    action_mode: ActionMode = "discrete"
    boundary: BoundaryMode = "rebound"
    connectivity: ConnectivityTarget = "connected"
    link_dropout: float = 0.0
    sigma1: float = 50.0
    sigma2: float = 100.0
    r2: float = 100.0
    r_c: float = -10.0
    navigator_velocity: tuple[float, float, float] = (2.0, 1.0, -0.5)
    navigator_position: tuple[float, float, float] = (0.0, 0.0, -100.0)
    observation_units: ObservationUnits = "normalized"
    task: TaskKind = "connect"
    observation: ObservationKind = "own"
    neighbour_slots: int = NEIGHBOUR_SLOTS
    separation: float = 0.0
    r_sep: float = -10.0
    r_hold: float = 1.0
    jammer_power_w: float = 0.0
    jammer_window: tuple[int, int] = (10, 40)
    jammer_offset: float = 10.0
    losses: int = 0
    loss_window: tuple[int, int] = (40, 120)
    min_uavs: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.n_uavs, tuple | list):  # (min, max): a number of UAVs drawn per episode
            if len(self.n_uavs) != 2 or self.min_uavs != 0:
                self._fail("n_uavs", "an int, or a pair (min, max) of ints (then min_uavs must be left at 0)")
            low, high = self.n_uavs
            if not (_is_int(low) and _is_int(high) and MIN_UAVS <= low <= high <= MAX_UAVS):
                self._fail("n_uavs", f"a pair (min, max) of ints with {MIN_UAVS} <= min <= max <= {MAX_UAVS}")
            object.__setattr__(self, "min_uavs", low)
            object.__setattr__(self, "n_uavs", high)
        if isinstance(self.comm_range, Mapping):  # a RadioModel's fields, as JSON and YAML write it
            unknown = set(self.comm_range) - {f.name for f in fields(RadioModel)}
            if unknown:
                raise ValueError(
                    f"ClusterConfig.comm_range as a mapping takes RadioModel's fields "
                    f"{[f.name for f in fields(RadioModel)]}, got unknown {sorted(unknown)}"
                )
            object.__setattr__(self, "comm_range", RadioModel(**self.comm_range))
        self._check_geometry()
        self._check_modes()
        self._check_rewards()
        self._check_navigator()
        self._check_disturbances()

    def _fail(self, name: str, allowed: str) -> None:
        raise ValueError(f"ClusterConfig.{name} must be {allowed}, got {getattr(self, name)!r}")

    def _check_geometry(self) -> None:
        """n_uavs, the cube, the step, the link range, l_max and the horizon."""
        if not (isinstance(self.n_uavs, int) and not isinstance(self.n_uavs, bool) and MIN_UAVS <= self.n_uavs <= MAX_UAVS):
            self._fail("n_uavs", f"an int in [{MIN_UAVS}, {MAX_UAVS}]")
        for name in ("cube_size", "v_max", "dt"):
            if not (_is_number(getattr(self, name)) and getattr(self, name) > 0):
                self._fail(name, "a finite number > 0")
        if self.v_max * self.dt > self.half_extent:
            raise ValueError(
                f"ClusterConfig.v_max * dt ({self.v_max * self.dt}) must be at most half the cube "
                f"({self.half_extent}), so that one step never crosses more than one wall"
            )
        if not (isinstance(self.comm_range, RadioModel) or (_is_number(self.comm_range) and self.comm_range > 0)):
            self._fail("comm_range", "a finite range in metres > 0 or a RadioModel")
        if self.shaping_radius is not None and not (_is_number(self.shaping_radius) and self.shaping_radius > 0):
            self._fail("shaping_radius", "None or a finite number > 0")
        if not (isinstance(self.max_steps, int) and not isinstance(self.max_steps, bool) and self.max_steps >= 1):
            self._fail("max_steps", "an int >= 1")

    def _check_modes(self) -> None:
        """The Literal fields and link_dropout."""
        for name, mode_type in (
            ("action_mode", ActionMode),
            ("boundary", BoundaryMode),
            ("connectivity", ConnectivityTarget),
            ("observation_units", ObservationUnits),
            ("shaping", ShapingMode),
            ("task", TaskKind),
            ("observation", ObservationKind),
        ):
            if getattr(self, name) not in get_args(mode_type):
                self._fail(name, "one of " + ", ".join(repr(m) for m in get_args(mode_type)))
        if not (_is_number(self.link_dropout) and 0.0 <= self.link_dropout < 1.0):
            self._fail("link_dropout", "a probability in [0, 1)")

    def _check_rewards(self) -> None:
        """sigma1, sigma2, r2 and r_c (eq. 18-20)."""
        for name in ("sigma1", "sigma2"):
            if not (_is_number(getattr(self, name)) and getattr(self, name) > 0):
                self._fail(name, "a finite number > 0")
        if self.sigma1 > self.sigma2:
            raise ValueError(
                f"ClusterConfig.sigma1 ({self.sigma1}) must be <= sigma2 ({self.sigma2}): otherwise the "
                "punishment exp(d/sigma1) for retreating is smaller than the reward exp(d/sigma2) for "
                "approaching, and a UAV earns shaping reward by flying in and out forever (eq. 18)"
            )
        if self.max_distance / self.sigma1 > 700.0:
            self._fail("sigma1", f"large enough that exp(d / sigma1) stays finite for d up to {self.max_distance:.1f} m")
        if not (_is_number(self.r2) and self.r2 >= 0):
            self._fail("r2", "a finite number >= 0")
        if not (_is_number(self.r_c) and self.r_c <= 0):
            self._fail("r_c", "a finite number <= 0 (a punishment, added as in eq. 20)")
        if not (_is_number(self.r_sep) and self.r_sep <= 0):
            self._fail("r_sep", "a finite number <= 0 (a punishment for a collision)")
        if not (_is_number(self.r_hold) and self.r_hold >= 0):
            self._fail("r_hold", "a finite number >= 0")

    def _check_navigator(self) -> None:
        """The navigator's velocity and position, stored as tuples of floats."""
        for name in ("navigator_velocity", "navigator_position"):
            if not _is_vector3(getattr(self, name)):
                self._fail(name, "a sequence of 3 finite numbers (north, east, down)")
        object.__setattr__(self, "navigator_velocity", tuple(float(v) for v in self.navigator_velocity))
        object.__setattr__(self, "navigator_position", tuple(float(v) for v in self.navigator_position))
        speed = math.sqrt(sum(v * v for v in self.navigator_velocity))
        if speed == 0.0:
            self._fail("navigator_velocity", "non-zero (the cluster frame's x axis is its direction)")
        if math.hypot(self.navigator_velocity[0], self.navigator_velocity[1]) <= 1e-9 * speed:
            self._fail("navigator_velocity", "not vertical (|beta| < pi/2), so that the heading is defined")

    def _check_disturbances(self) -> None:
        """Neighbour slots, separation, the jammer and the losses."""
        if not (_is_int(self.neighbour_slots) and self.neighbour_slots >= 0):
            self._fail("neighbour_slots", "an int >= 0 (K, the neighbour slots of observation='neighbours')")
        if self.observation == "all" and self.neighbour_slots != NEIGHBOUR_SLOTS:
            self._fail(
                "neighbour_slots",
                f"left at its default {NEIGHBOUR_SLOTS} with observation='all', whose slots are every other UAV "
                f"(n_uavs - 1 = {self.n_uavs - 1})",
            )
        if not (_is_number(self.separation) and 0.0 <= self.separation < self.link_range):
            self._fail("separation", f"a finite number in [0, {self.link_range:.6g}) m, below the link range")
        if not (_is_number(self.jammer_power_w) and self.jammer_power_w >= 0):
            self._fail("jammer_power_w", "a finite number >= 0 (watts; 0: no jammer)")
        if not (_is_number(self.jammer_offset) and self.jammer_offset >= 0):
            self._fail("jammer_offset", "a finite number >= 0 (metres)")
        for name in ("jammer_window", "loss_window"):
            object.__setattr__(self, name, self._window(name))
        self._check_losses()

    def _check_losses(self) -> None:
        """The UAVs an episode draws and loses, and the window of the losses."""
        if not (_is_int(self.min_uavs) and (self.min_uavs == 0 or 2 <= self.min_uavs <= self.n_uavs)):
            self._fail("min_uavs", f"0 (every episode has n_uavs UAVs) or an int in [2, n_uavs] = [2, {self.n_uavs}]")
        fewest = self.min_uavs or self.n_uavs
        if not (_is_int(self.losses) and 0 <= self.losses <= fewest - 2):
            name = "min_uavs" if self.min_uavs else "n_uavs"
            self._fail("losses", f"an int in [0, {name} - 2] = [0, {fewest - 2}], so that two UAVs survive")
        for name in ("neighbour_slots", "losses", "min_uavs"):  # numpy integers are stored as ints
            object.__setattr__(self, name, int(getattr(self, name)))
        first, last = self.loss_window
        if self.losses and first < 1:
            self._fail("loss_window", "a (first, last) step window with first >= 1 (a loss applies at the start of a step)")
        if self.losses and last > self.max_steps:
            raise ValueError(
                f"ClusterConfig.max_steps ({self.max_steps}), the horizon, must be at least the last step of "
                f"loss_window {self.loss_window}"
            )

    def _window(self, name: str) -> tuple[int, int]:
        value = getattr(self, name)
        try:
            first, last = value
        except (TypeError, ValueError):
            self._fail(name, "a pair (first, last) of ints with 0 <= first <= last")
        if not (_is_int(first) and _is_int(last) and 0 <= first <= last):
            self._fail(name, "a pair (first, last) of ints with 0 <= first <= last")
        return int(first), int(last)

    @property
    def radio(self) -> RadioModel:
        """The radio of the SINR links: ``comm_range`` if it is a RadioModel, else the default radio with that range."""
        if isinstance(self.comm_range, RadioModel):
            return self.comm_range
        return RadioModel.with_range(float(self.comm_range))

    @property
    def half_extent(self) -> float:
        """Half the cube's edge: S is [-h, h]^3 in the cluster frame."""
        return self.cube_size / 2.0

    @property
    def max_distance(self) -> float:
        """Largest distance from the navigator inside S (half the cube's diagonal)."""
        return math.sqrt(3.0) * self.half_extent

    @property
    def link_range(self) -> float:
        """The link range d_max in metres (eq. 10-11)."""
        if isinstance(self.comm_range, RadioModel):
            return self.comm_range.max_range()
        return float(self.comm_range)

    @property
    def l_max(self) -> float:
        """The radius l_max of the shaping reward (eq. 18)."""
        return self.link_range if self.shaping_radius is None else float(self.shaping_radius)

    @property
    def farming_break_even_gamma(self) -> float:
        """
        Discount factor below which approaching and then retreating pays (eq. 18).

        An approach at distance d earns at most ``exp(d / sigma2)``; the retreat one step later
        costs ``gamma * exp(d / sigma1)``. For every d > l_max the pair loses when
        ``gamma >= exp(-l_max (1/sigma1 - 1/sigma2))``, the value returned (1.0 when
        sigma1 = sigma2: break-even only without discounting). This holds for both shaping
        modes; the other way to farm eq. (18), approaching slowly, is closed by
        ``shaping="progress"`` only.
        """
        return math.exp(-self.l_max * (1.0 / self.sigma1 - 1.0 / self.sigma2))

    def replace(self, **changes: Any) -> ClusterConfig:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise TypeError(f"unknown ClusterConfig field(s): {sorted(unknown)}; known: {[f.name for f in fields(self)]}")
        return ClusterConfig(**{**{f.name: getattr(self, f.name) for f in fields(self)}, **changes})

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (a RadioModel stays a RadioModel)."""
        return (
            {f.name: getattr(self, f.name) for f in fields(self)} if isinstance(self.comm_range, RadioModel) else asdict(self)
        )


def make_config(config: ClusterConfig | None = None, **kwargs: Any) -> ClusterConfig:
    """A ClusterConfig from an optional base config and field keywords (unknown keys raise TypeError)."""
    base = config if config is not None else ClusterConfig()
    if config is not None and not isinstance(config, ClusterConfig):
        raise TypeError(f"config must be a ClusterConfig or None, got {type(config).__name__}")
    return base.replace(**kwargs) if kwargs else base

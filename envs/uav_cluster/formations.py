"""Rally formations: a certificate that an episode is solvable, and a plan that solves it.

A rally formation is the ``n`` points of the cubic lattice ``(Z + 1/2)^3`` nearest its centre, scaled to a spacing
``s``; neighbouring points are ``s`` apart, so the formation is connected through links of length ``s``. The spacing
keeps the minimum separation even where the UAVs miss their points by their *deviation* e (0 for continuous moves,
which stop on a point; ``v_max dt (1 + sqrt(3) / 2)`` for discrete moves, which reach a point only to the nearest
move and then step away and back): ``s = max(sqrt(2) separation, separation + 2 e) + SPACING_SLACK``, and every link
of the formation as flown is at most ``s + 2 e`` long. The factor sqrt(2) lets synchronised straight flights to the
points keep the separation (:func:`uav_cluster.planner.synchronised_rally`).

:func:`rally_certificate` tries the centres of a 3 x 3 x 3 grid in the cube. For each it assigns UAVs to points
(greedily: the UAV farthest from the centre takes its nearest free point first), takes the step by which the last
UAV arrives, and, with a jammer, the first step from then on at which the jammer is far enough from the whole
formation for every link of length ``s + 2 e`` to be up at both ends (:meth:`RadioModel.jammed_range_sq`). The
earliest centre wins. A certificate is sufficient, not necessary: it proves that a connected formation with the
separation is reachable in time with the jammed region avoided; it does not check the paths for collisions, which a
planner's flight in the simulator does (:mod:`uav_cluster.planner`).
"""

from __future__ import annotations

import math
from functools import cache
from typing import NamedTuple

import numpy as np

from uav_cluster.config import ClusterConfig

__all__ = [
    "SPACING_SLACK",
    "RallyCertificate",
    "formation_geometry",
    "formation_margin",
    "lattice_offsets",
    "rally_certificate",
]

#: Metres added to the spacing of a rally formation beyond the separation and the deviations.
SPACING_SLACK = 0.5
_STEP_TOLERANCE = 1e-9


@cache
def lattice_offsets(n: int) -> np.ndarray:
    """
    The ``n`` points of ``(Z + 1/2)^3`` nearest the origin (ties broken by coordinates), unit spacing, ``(n, 3)``.

    :param n: number of points (>= 1)
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n must be an int >= 1, got {n!r}")
    k = math.ceil((n ** (1.0 / 3.0)) / 2.0) + 1
    axis = np.arange(-k, k) + 0.5
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    order = np.lexsort((grid[:, 2], grid[:, 1], grid[:, 0], np.round((grid**2).sum(axis=1), 9)))
    points = grid[order[:n]]
    points.setflags(write=False)
    return points


class FormationGeometry(NamedTuple):
    """The rally formation of a task."""

    spacing: float  # s, metres between neighbouring points
    deviation: float  # e, how far a UAV may be from its point once there, metres
    offsets: np.ndarray  # (n, 3): the points around the centre, metres
    radius: float  # largest distance of a point from the centre


def formation_geometry(config: ClusterConfig) -> FormationGeometry:
    """The spacing, deviation and points of a task's rally formation (module docstring)."""
    step = config.v_max * config.dt
    deviation = step * (1.0 + math.sqrt(3.0) / 2.0) if config.action_mode == "discrete" else 0.0
    spacing = max(math.sqrt(2.0) * config.separation, config.separation + 2.0 * deviation) + SPACING_SLACK
    offsets = lattice_offsets(config.n_uavs) * spacing
    return FormationGeometry(spacing, deviation, offsets, float(np.sqrt((offsets**2).sum(axis=1)).max()))


class RallyCertificate(NamedTuple):
    """The best rally formation of each episode."""

    steps: np.ndarray  # (P, M) int: the step by which it stands with every link up; -1 where none does in max_steps
    arrival_steps: np.ndarray  # (P, M) int: the step by which every UAV is at its point
    goals: np.ndarray  # (P, M, n, 3): the points flown to (discrete: rounded to whole moves from the start)
    centres: np.ndarray  # (P, M, 3)


def formation_margin(config: ClusterConfig, geometry: FormationGeometry | None = None) -> float:
    """How far the rally formation can move from the navigator along each axis and stay inside the cube, metres
    (negative: it does not fit even centred, and a certificate's goals would leave the cube)."""
    geometry = formation_geometry(config) if geometry is None else geometry
    rounding = config.v_max * config.dt / 2.0 if config.action_mode == "discrete" else 0.0
    return config.half_extent - float(np.abs(geometry.offsets).max()) - rounding - 1e-6


def _centres(config: ClusterConfig, geometry: FormationGeometry) -> np.ndarray:
    """Centres of the 3 x 3 x 3 grid whose formations stay inside the cube, (C, 3); the navigator alone where the
    formation only fits centred (or not at all: see :func:`formation_margin`)."""
    a = formation_margin(config, geometry)
    if a <= 0.0:
        return np.zeros((1, 3))
    axis = np.array([0.0, -a, a])
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)


def _travel_steps(offsets: np.ndarray, config: ClusterConfig) -> tuple[np.ndarray, np.ndarray]:
    """Steps to fly ``offsets`` (..., 3) and the offsets actually flown (discrete: whole moves)."""
    step = config.v_max * config.dt
    if config.action_mode == "discrete":
        moves = np.rint(offsets / step)
        return np.abs(moves).sum(axis=-1).astype(np.int64), moves * step
    length = np.sqrt((offsets**2).sum(axis=-1))
    return np.ceil(length / step - _STEP_TOLERANCE).astype(np.int64), offsets


def _assign(starts: np.ndarray, slots: np.ndarray, config: ClusterConfig) -> tuple[np.ndarray, np.ndarray]:
    """
    Greedy assignment of UAVs to the points of each problem: the UAV farthest from the centre first.

    :param starts: (Q, n, 3)
    :param slots: (Q, n, 3)
    :return: the arrival step of the last UAV (Q,), and each UAV's goal (Q, n, 3)
    """
    q, n, _ = starts.shape
    cost, _ = _travel_steps(slots[:, None, :, :] - starts[:, :, None, :], config)  # (Q, UAV, slot)
    centre = slots.mean(axis=1, keepdims=True)
    order = np.argsort(-((starts - centre) ** 2).sum(axis=-1), axis=1, kind="stable")  # (Q, n)
    free = np.ones((q, n), dtype=bool)
    chosen = np.zeros((q, n), dtype=np.int64)
    rows = np.arange(q)
    big = np.iinfo(np.int64).max
    for k in range(n):
        uav = order[:, k]
        slot = np.where(free, cost[rows, uav], big).argmin(axis=1)
        chosen[rows, uav] = slot
        free[rows, slot] = False
    targets = np.take_along_axis(slots, chosen[..., None], axis=1)
    steps, flown = _travel_steps(targets - starts, config)
    return steps.max(axis=1), starts + flown


def _first_clear_step(
    arrival: np.ndarray, centres: np.ndarray, jammers: np.ndarray, clearance: float, config: ClusterConfig
) -> np.ndarray:
    """
    The first step >= arrival at which a jammer that starts at ``jammers`` is at least ``clearance`` from the centre.

    :param arrival: (P, C) int
    :param centres: (C, 3)
    :param jammers: (P, M, 3) at t0, cluster frame
    :return: (P, M, C)
    """
    speed = math.sqrt(sum(v * v for v in config.navigator_velocity)) * config.dt  # metres per step along -x
    lateral = ((centres[None, None, :, 1:] - jammers[:, :, None, 1:]) ** 2).sum(axis=-1)  # (P, M, C)
    half = np.sqrt(np.maximum(clearance**2 - lateral, 0.0))
    ahead = jammers[:, :, None, 0] - centres[None, None, :, 0]  # the jammer's lead along x at t0
    leave = (ahead + half) / speed  # the step after which it is clear behind
    enter = (ahead - half) / speed
    arrive = arrival[:, None, :]
    jammed = (lateral < clearance**2) & (arrive > enter) & (arrive < leave)
    return np.where(jammed, np.ceil(leave - _STEP_TOLERANCE).astype(np.int64), arrive)


def rally_certificate(starts: np.ndarray, config: ClusterConfig, jammers: np.ndarray | None = None) -> RallyCertificate:
    """
    The earliest rally formation of each episode (module docstring).

    :param starts: (P, n, 3) positions at t0, cluster frame, metres
    :param config: the task: separation, action mode, radio, jammer power, horizon
    :param jammers: (P, M, 3): M candidate jammers of each episode at t0 in the cluster frame
        (:class:`uav_cluster.scenario.Jammer`), or None without jamming (M = 1)
    :return: the certificate of each episode and candidate, leading dimensions (P, M)
    """
    p = np.asarray(starts, dtype=np.float64)
    n_problems, n, _ = p.shape
    geometry = formation_geometry(config)
    centres = _centres(config, geometry)
    c = centres.shape[0]
    slots = centres[:, None, :] + geometry.offsets[None]  # (C, n, 3)
    arrival, goals = _assign(np.repeat(p, c, axis=0), np.tile(slots, (n_problems, 1, 1)), config)
    arrival = arrival.reshape(n_problems, c)
    goals = goals.reshape(n_problems, c, n, 3)
    longest = geometry.spacing + 2.0 * geometry.deviation
    radio = config.radio
    m = 1 if jammers is None else np.asarray(jammers).shape[1]
    if longest > config.link_range:
        ready = np.full((n_problems, m, c), -1, dtype=np.int64)
    elif jammers is None or config.jammer_power_w == 0.0:
        ready = np.repeat(arrival[:, None, :], m, axis=1)
    else:
        # Every link up to `longest` is up at a receiver whose jammer is at least `far` away (jammed_range_sq).
        noise = radio.noise_power_w
        tolerable = noise * ((radio.max_range() / longest) ** 2 - 1.0)  # interference at which the range is `longest`
        scale = float(radio.interference_w(config.jammer_power_w, np.ones(())))
        far = math.sqrt(scale / tolerable) if tolerable > 0 else math.inf
        clearance = far + geometry.radius + geometry.deviation
        ready = _first_clear_step(arrival, centres, np.asarray(jammers, dtype=np.float64), clearance, config)
    ready = np.where((ready >= 0) & (ready <= config.max_steps), np.maximum(ready, 1), -1)
    best = np.where(ready > 0, ready, np.iinfo(np.int64).max).argmin(axis=2)  # (P, M)
    rows = np.arange(n_problems)[:, None]
    return RallyCertificate(
        steps=np.take_along_axis(ready, best[..., None], axis=2)[..., 0],
        arrival_steps=arrival[rows, best],
        goals=goals[rows, best],
        centres=centres[best],
    )

"""
The plans of a batch of episodes: the best formation per episode, flown in a private simulator with the episode's own
disturbances; the flights to goals, the rally and the exhaustive check of small clusters.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import product
from typing import NamedTuple

import numpy as np

from uav_cluster.config import ClusterConfig
from uav_cluster.controllers import FlyToNavigator
from uav_cluster.formations import formation_geometry, rally_certificate
from uav_cluster.gym_env import action_space
from uav_cluster.planner.bounds import (
    _STEP_TOLERANCE,
    CONTINUOUS_SLACK,
    _canonical,
    bottleneck_lower_bound,
    minimum_spanning_tree_edges,
    moves_lower_bound,
)
from uav_cluster.planner.socp import _best_trees, _candidate_trees, round_to_lattice, solve_tree_formations
from uav_cluster.scenario import Jammer
from uav_cluster.sim import ClusterSim


class PlannedEpisodes(NamedTuple):
    """The planner's choice for a batch of episodes, with its bounds (one entry per episode)."""

    kind: np.ndarray  # (E,) str: "formation" (continuous), "lattice" (discrete), "rally" or "fly_to"
    goals: np.ndarray  # (E, n, 3) metres: the points flown to ("fly_to": the formation it connects in)
    synchronised_steps: np.ndarray  # (E,) int: 0: each UAV flies at full speed; K > 0: all fly in step, arriving at step K
    steps: np.ndarray  # (E,) int: the first step the chosen plan meets the target, as flown; -1 where none succeeds
    success: np.ndarray  # (E,) bool: the chosen plan succeeds as flown
    planned_time: np.ndarray  # (E,) seconds: the best formation's time, plain or with margins (see plan_episodes)
    guaranteed_steps: np.ndarray  # (E,) int: the step by which the planned formation is reached
    relaxed_steps: np.ndarray  # (E,) int: discrete moves: the L1 relaxation on the chosen tree; else = guaranteed
    lower_bound_steps: np.ndarray  # (E,) int: no policy connects earlier (bottleneck bound; for discrete moves, the L1 one)
    fly_to_steps: np.ndarray  # (E,) int: FlyToNavigator's steps, -1 where it does not connect
    fly_to_actions: np.ndarray  # (max_steps, E, n) or (max_steps, E, n, 3): FlyToNavigator's flight, to replay
    trees: np.ndarray  # (E, n - 1, 2): the tree of the best formation


def _check_config(config: ClusterConfig) -> None:
    if not isinstance(config, ClusterConfig):
        raise TypeError(f"config must be a ClusterConfig, got {type(config).__name__}")
    if config.link_dropout != 0.0:
        raise ValueError(
            f"the planner plans for links that are up whenever in range: ClusterConfig.link_dropout must be 0, "
            f"got {config.link_dropout!r}"
        )
    if config.connectivity != "connected":
        raise ValueError(
            f"the planner plans connected formations: ClusterConfig.connectivity must be 'connected', "
            f"got {config.connectivity!r}"
        )
    if config.min_uavs:
        raise ValueError(
            f"the planner plans episodes of n_uavs UAVs: ClusterConfig.min_uavs must be 0, got {config.min_uavs} "
            "(plan each number of UAVs with its own config)"
        )
    if config.action_mode == "discrete" and config.link_range <= 2.0 * config.v_max * config.dt:
        raise ValueError(
            f"discrete plans shorten links by 2 v_max dt = {2 * config.v_max * config.dt}: the link range "
            f"{config.link_range} must be longer"
        )


def _steps_of(time: np.ndarray, dt: float) -> np.ndarray:
    return np.maximum(1, np.ceil(time / dt - _STEP_TOLERANCE)).astype(np.int64)


def plan_episodes(
    starts: np.ndarray,
    config: ClusterConfig,
    improve_from: int = 3,
    max_rounds: int = 10,
    episodes: tuple[ClusterSim, np.ndarray] | None = None,
) -> PlannedEpisodes:
    """
    Plan and verify a batch of episodes that start from ``starts``.

    Continuous moves (``"polar"``, ``"cartesian"``): the Euclidean SOCP with the link range and the
    cube shortened by :data:`CONTINUOUS_SLACK`; each UAV flies straight to its point at up to
    v_max and stops there, so the formation stands after ``ceil(T / dt)`` steps
    (``guaranteed_steps``). Discrete moves: the L1 SOCP with the margins of the module docstring,
    rounded to moves; the same is also tried with half the link margin and with none, and
    ``relaxed_steps`` is the L1 relaxation without margins on the chosen tree, the least steps of
    any discrete plan through that tree. With a jammer, losses, a separation or the hold task, the
    rally formation is one more plan. Every plan, and FlyToNavigator, is flown in a private
    simulator from the same start, with the same jammer and losses; each episode keeps the plan
    that succeeds and first meets the target.

    :param starts: (E, n, 3) positions at t0 in the cluster frame, metres, inside the cube
    :param config: the task; ``link_dropout`` must be 0 and the target ``"connected"``
    :param improve_from: formations of each episode improved on their own minimum spanning trees
    :param max_rounds: rounds of that improvement at most
    :param episodes: the simulator and clusters whose episodes these are, to copy their jammers and losses from;
        None: no disturbances
    """
    _check_config(config)
    p = np.asarray(starts, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (config.n_uavs, 3):
        raise ValueError(f"starts must have shape (episodes, {config.n_uavs}, 3), got {p.shape}")
    n_episodes = p.shape[0]
    cfg = config.replace(boundary="fail")
    v, dt, d, h = config.v_max, config.dt, config.link_range, config.half_extent
    disturbed = config.jammer_power_w > 0 or config.losses > 0
    if disturbed and episodes is None:
        raise ValueError("a task with a jammer or losses needs episodes=(sim, indices) to plan its episodes as drawn")
    source = episodes if disturbed else None

    # FlyToNavigator's flight: its steps, actions and the formation it first connects in.
    fly_to = FlyToNavigator(action_space(cfg), action_mode=None if cfg.action_mode == "discrete" else cfg.action_mode)
    fly = _fly(cfg, p, lambda sim, obs: fly_to.predict(obs)[0], source)
    fly_trees = minimum_spanning_tree_edges(fly.formations)

    candidates = _candidate_trees(p, fly_trees)
    lower = _steps_of(bottleneck_lower_bound(p, d, v), dt)
    goal_sets: list[tuple[np.ndarray, str, np.ndarray | None]]  # goals, kind, synchronised arrival step (or None)
    if cfg.action_mode == "discrete":
        step_length = v * dt
        lower = np.maximum(lower, moves_lower_bound(p, d, step_length))
        time, formation, tree = _best_trees(
            p, candidates, v, d - 2 * step_length, h - step_length, "l1", improve_from, max_rounds
        )
        plans = [round_to_lattice(p, formation, step_length)]
        for link in (d - step_length, d):  # the same tree with smaller margins: verified by flight
            loose = solve_tree_formations(p, tree, v, link, h - step_length, "l1")
            plans.append(round_to_lattice(p, loose.formations, step_length))
        relaxed = _steps_of(solve_tree_formations(p, tree, v, d, h, "l1").times, dt)
        guaranteed = plans[0][1]
        goal_sets = [(p + step_length * z, "lattice", None) for z, _ in plans]
    else:
        time, formation, tree = _best_trees(
            p, candidates, v, d - CONTINUOUS_SLACK, h - CONTINUOUS_SLACK, "l2", improve_from, max_rounds
        )
        guaranteed = _steps_of(time, dt)
        relaxed = guaranteed
        goal_sets = [(formation, "formation", None)]
    if disturbed or config.separation > 0 or config.task != "connect":
        jammer = None if source is None else source[0].disturbance(Jammer)
        jammers = None if jammer is None or source is None else jammer.start[np.asarray(source[1])][:, None, :]
        certificate = rally_certificate(p, cfg, jammers)
        goal_sets.append((certificate.goals[:, 0], "rally", None))
        synchronised, arrival = synchronised_rally(p, certificate.centres[:, 0], cfg)
        goal_sets.append((synchronised, "rally", arrival))
    if config.losses > 0:
        lower = np.full(n_episodes, -1, dtype=np.int64)

    # Each plan in turn, FlyToNavigator's flight last; a later one is kept only where it is strictly better.
    best = Flight(np.zeros(n_episodes, dtype=bool), np.full(n_episodes, -1, dtype=np.int64), fly.formations.copy(), None)
    chosen_kind = np.full(n_episodes, "fly_to", dtype=object)
    goals_out = fly.formations.copy()
    sync_out = np.zeros(n_episodes, dtype=np.int64)
    flights = [(_fly(cfg, p, _towards(goals, p, sync), source), goals, kind, sync) for goals, kind, sync in goal_sets]
    for flown, goals, kind, sync in [*flights, (fly, fly.formations, "fly_to", None)]:
        better = _better(flown, best)
        if sync is not None:
            sync_out[better] = sync[better]
        keep = better[:, None, None]
        best = Flight(
            np.where(better, flown.success, best.success),
            np.where(better, flown.first_steps, best.first_steps),
            np.where(keep, flown.formations, best.formations),
            None,
        )
        goals_out[better], chosen_kind[better] = goals[better], kind
        if sync is None:
            sync_out[better] = 0
    return PlannedEpisodes(
        kind=chosen_kind.astype(str),
        goals=goals_out,
        synchronised_steps=sync_out,
        steps=np.where(best.success, best.first_steps, -1),
        success=best.success,
        planned_time=time,
        guaranteed_steps=guaranteed,
        relaxed_steps=relaxed,
        lower_bound_steps=lower,
        fly_to_steps=np.where(fly.success, fly.first_steps, -1),
        fly_to_actions=fly.actions if fly.actions is not None else np.zeros(0),
        trees=tree,
    )


class Flight(NamedTuple):
    """What :func:`_fly` saw of each episode."""

    success: np.ndarray  # (E,) bool
    first_steps: np.ndarray  # (E,) int: the first step the target was met without a failure, -1 never
    formations: np.ndarray  # (E, n, 3): the positions then (the start where never)
    actions: np.ndarray | None  # (steps, E, ...) the actions of every step


def _better(flight: Flight, best: Flight) -> np.ndarray:
    """Episodes where ``flight`` beats ``best``: it succeeds where best does not, or meets the target earlier."""
    earlier = (flight.first_steps > 0) & ((best.first_steps < 0) | (flight.first_steps < best.first_steps))
    return (flight.success & ~best.success) | (flight.success & best.success & earlier)


def goal_actions(positions: np.ndarray, goals: np.ndarray, config: ClusterConfig) -> np.ndarray:
    """
    The actions that fly each UAV towards its goal: the next move along its lattice path
    (discrete; at the goal, a move towards the centre and back), or a straight flight at up to
    v_max that stops on the goal (continuous).

    :param positions: (B, n, 3) now, cluster frame, metres
    :param goals: (B, n, 3)
    :return: (B, n) ints or (B, n, 3) float32 in the configured action mode
    """
    offset = np.asarray(goals, dtype=np.float64) - np.asarray(positions, dtype=np.float64)
    v, dt = config.v_max, config.dt
    if config.action_mode == "discrete":
        remaining = np.rint(offset / (v * dt))  # whole moves left along each axis
        here = np.asarray(positions, dtype=np.float64)
        arrived: np.ndarray = np.asarray(~remaining.any(axis=-1))
        # Not there yet: along the axis with the most moves left. There: towards the centre, and back next step.
        heading = np.where(arrived[..., None], -here, remaining)
        axis = np.abs(np.where(arrived[..., None], here, remaining)).argmax(axis=-1)
        toward = np.take_along_axis(heading, axis[..., None], axis=-1)[..., 0]
        return (2 * axis + (toward < 0)).astype(np.int64)  # moves +x, -x, +y, -y, +z, -z
    distance = np.sqrt((offset**2).sum(axis=-1, keepdims=True))
    direction = offset / np.maximum(distance, 1e-300)
    speed = np.minimum(v, distance / dt)  # full speed, or just onto the goal
    if config.action_mode == "cartesian":
        return np.clip(direction * (speed / v), -1.0, 1.0).astype(np.float32)
    beta = np.arcsin(np.clip(-direction[..., 2], -1.0, 1.0))
    zeta = np.mod(np.arctan2(direction[..., 1], direction[..., 0]), 2 * np.pi)
    fraction = speed[..., 0] / v
    polar = np.stack([2.0 * fraction - 1.0, beta / (np.pi / 2), zeta / np.pi - 1.0], axis=-1)
    return np.clip(polar, -1.0, 1.0).astype(np.float32)


def _fly(
    config: ClusterConfig,
    starts: np.ndarray,
    act: Callable[[ClusterSim, np.ndarray], np.ndarray],
    source: tuple[ClusterSim, np.ndarray] | None = None,
) -> Flight:
    """
    Fly every episode from its start with ``act(sim, observations) -> actions`` until each has ended once.

    :param source: the simulator and clusters to copy each episode's disturbances (jammer, losses) from
    """
    sim = ClusterSim(config, starts.shape[0])
    obs = sim.set_positions(starts, copy_from=source)
    success = np.zeros(starts.shape[0], dtype=bool)
    first = np.full(starts.shape[0], -1, dtype=np.int64)
    formations = starts.copy()
    log = []
    running = np.ones(starts.shape[0], dtype=bool)
    while running.any():
        actions = act(sim, obs)
        log.append(actions)
        result = sim.step(actions)
        met = running & result.target_met & ~result.boundary_failure & ~result.collision_failure & (first < 0)
        first[met] = result.steps[met]
        formations[met] = sim.positions[met]
        done = result.terminated | result.truncated
        success |= running & done & result.success
        running &= ~done
        obs = _restart(sim, done) if done.any() and running.any() else result.observations
    return Flight(success, first, formations, np.stack(log))


def _towards(
    goals: np.ndarray, starts: np.ndarray, synchronised: np.ndarray | None
) -> Callable[[ClusterSim, np.ndarray], np.ndarray]:
    """The actions of :func:`goal_actions` for :func:`_fly`, to the goals or along the synchronised flights."""
    return lambda sim, obs: goal_actions(sim.positions, waypoints(starts, goals, synchronised, sim.steps), sim.config)


def waypoints(starts: np.ndarray, goals: np.ndarray, synchronised: np.ndarray | None, steps: np.ndarray) -> np.ndarray:
    """
    Where each UAV flies in the next step: its goal, or, where ``synchronised[e] = K > 0``, the point a fraction
    ``min(1, (steps + 1) / K)`` of the way from its start, so that every UAV of the episode flies its straight line
    in step with the others and all arrive at step K.

    :param starts: (E, n, 3)
    :param goals: (E, n, 3)
    :param synchronised: (E,) int, or None: every UAV flies straight at its goal
    :param steps: (E,) steps taken so far
    """
    if synchronised is None or not np.any(synchronised > 0):
        return goals
    fraction = np.where(synchronised > 0, np.minimum(1.0, (steps + 1) / np.maximum(synchronised, 1)), 1.0)
    return starts + (goals - starts) * fraction[:, None, None]


def synchronised_rally(starts: np.ndarray, centres: np.ndarray, config: ClusterConfig) -> tuple[np.ndarray, np.ndarray]:
    """
    The rally formation around given centres, with the assignment that minimises the sum of squared distances
    (``scipy.optimize.linear_sum_assignment``), to be flown in step (:func:`waypoints`): with that assignment
    synchronised straight flights keep the UAVs apart when starts and points are at least sqrt(2) times the separation
    apart (Turpin, Michael and Kumar's CAPT), which the formation's spacing is.

    :param starts: (E, n, 3)
    :param centres: (E, 3)
    :return: the goals (E, n, 3) (discrete: rounded to whole moves) and the step K by which all arrive (E,)
    """
    from scipy.optimize import linear_sum_assignment

    offsets = formation_geometry(config).offsets
    goals = np.empty_like(starts)
    for e in range(starts.shape[0]):
        slots = centres[e] + offsets
        cost = ((starts[e][:, None, :] - slots[None, :, :]) ** 2).sum(axis=-1)
        rows, cols = linear_sum_assignment(cost)
        goals[e, rows] = slots[cols]
    step = config.v_max * config.dt
    if config.action_mode == "discrete":
        moves = np.rint((goals - starts) / step)
        return starts + moves * step, np.maximum(1, np.abs(moves).sum(axis=-1).max(axis=1)).astype(np.int64)
    length = np.sqrt(((goals - starts) ** 2).sum(axis=-1)).max(axis=1)
    return goals, np.maximum(1, np.ceil(length / step - _STEP_TOLERANCE)).astype(np.int64)


def _restart(sim: ClusterSim, done: np.ndarray) -> np.ndarray:
    """Start finished clusters again where they stand, with their own jammer and losses (throw-away episodes until a
    batch ends, drawing nothing); the observations."""
    idx = np.flatnonzero(done)
    return sim.set_positions(sim.positions[done], idx, copy_from=(sim, idx))


def exhaustive_formation(start: np.ndarray, config: ClusterConfig, max_uavs: int = 7) -> tuple[float, np.ndarray]:
    """
    The least time to a connected formation over every spanning tree (Prüfer sequences), for
    small n: the exact optimum of continuous moves, ``ceil(T / dt)`` steps, to measure the
    planner's candidate search against. Trees with an edge longer than the best time found so far
    allows (``|p_i - p_j| > d + 2 v_max T``) are skipped.

    :param start: (n, 3)
    :param config: the task (link range, v_max, cube)
    :param max_uavs: refuse larger n (there are n^(n-2) trees)
    :return: the time in seconds and the formation (n, 3)
    """
    p = np.asarray(start, dtype=np.float64)
    n = p.shape[0]
    if not (2 <= n <= max_uavs):
        raise ValueError(f"exhaustive_formation enumerates n^(n-2) trees: n must be in [2, {max_uavs}], got {n}")
    d, v, h = config.link_range, config.v_max, config.half_extent
    upper_tree = minimum_spanning_tree_edges(p)
    best = solve_tree_formations(p[None], upper_tree[None], v, d, h)
    best_time, best_formation = float(best.times[0]), best.formations[0]
    distances = np.sqrt(((p[:, None] - p[None]) ** 2).sum(axis=-1))
    trees = [_prufer_tree(seq, n) for seq in product(range(n), repeat=max(n - 2, 0))]
    batch = 2048
    for start_index in range(0, len(trees), batch):
        chunk = [
            t for t in trees[start_index : start_index + batch] if distances[t[:, 0], t[:, 1]].max() <= d + 2 * v * best_time
        ]
        if not chunk:
            continue
        solved = solve_tree_formations(np.repeat(p[None], len(chunk), axis=0), np.stack(chunk), v, d, h)
        k = int(solved.times.argmin())
        if solved.times[k] < best_time:
            best_time, best_formation = float(solved.times[k]), solved.formations[k]
    return best_time, best_formation


def _prufer_tree(sequence: tuple[int, ...], n: int) -> np.ndarray:
    degree = np.ones(n, dtype=np.int64)
    for node in sequence:
        degree[node] += 1
    edges = []
    for node in sequence:
        leaf = int(np.flatnonzero(degree == 1)[0])
        edges.append((leaf, node))
        degree[leaf] -= 1
        degree[node] -= 1
    last = np.flatnonzero(degree == 1)
    edges.append((int(last[0]), int(last[1])))
    return _canonical(np.array(edges))

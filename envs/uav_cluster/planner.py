"""A near-optimal centralised planner: the reference every results table measures against.

The planner knows every UAV's position at t0. It computes a connected formation that the cluster
reaches in (close to) the least time and flies it. Steps to connect of any method divided by the
planner's on the same episodes is the method's optimality gap.

**The problem.** A formation ``q`` is connected when some spanning tree of the UAVs has all its
edges no longer than the link range ``d``. For a fixed tree the least time ``T`` in which the
UAVs can reach such a formation is a second-order cone program (SOCP)::

    minimise T  such that  |q_i - p_i| <= v_max T   for every UAV i,
                           |q_i - q_j| <= d          for every edge (i, j) of the tree,
                           q_i in the state space S  (the cube).

Over all trees the problem is combinatorial; the planner solves it for a set of candidate trees
and keeps the best: the minimum spanning tree of the start, the star around each UAV, the tree
that :class:`~uav_cluster.controllers.FlyToNavigator` connects through, and then, from the best
formations, the minimum spanning tree of the formation itself until that stops improving (a
formation is feasible for its own minimum spanning tree, so each round is no worse). Every
candidate of an episode, and every episode of a batch, is one block of a single sparse conic
problem solved by Clarabel (the optional extra ``[planner]``), so the per-problem cost of the
solver's set-up is paid once per batch.

**Discrete moves.** In k of the six moves a UAV reaches the lattice points ``p + v_max dt z`` with
integer ``z``, ``|z|_1 <= k`` and ``|z|_1 = k`` modulo 2 (there is no hover: an early arrival
oscillates one move around its point). The planner solves the SOCP with the L1 ball, the link
range shortened to ``d - 2 v_max dt`` and the cube shrunk by ``v_max dt``, rounds each UAV's
offset to the nearest lattice point and then fixes its parity by moving the coordinate that
rounded worst to its other neighbour. Each UAV then ends within ``v_max dt`` (Euclidean) of its
planned point, so every tree edge is at most ``d`` long and every point is inside the cube.
**Guarantee:** with links up whenever in range (no dropout), the cluster is connected at step
``K = max_i |z_i|_1 <= floor(T / dt + 1.5)``, and no UAV touches a wall on the way.

**What is flown.** The planner flies its candidate plans in a private simulator and keeps, per
episode, the one that connects first; :class:`FlyToNavigator`'s own flight is one of them, so
the planner is never slower than it. Without disturbances the simulator is deterministic, so
the evaluation flies exactly what the planner chose.

**Tasks with jamming, losses, a separation or a horizon.** The planner also flies the rally
formation of :func:`uav_cluster.formations.rally_certificate` for the episode's own jammer: a
compact lattice formation with the separation, reached by assignment, that waits where needed
until the jammer is far enough for all its links to be up. Every plan is flown in the private
simulator with the episode's own jammer and losses (copied from the evaluated simulator), so a
chosen plan's outcome is the evaluation's. Each episode keeps a plan that succeeds (reaches the
target, or holds it at the horizon, without a wall or a collision), the one that first meets the
target. **Guarantee:** on a jamming task every episode has a certified rally formation (the env
redraws a jammer until it has one), so the planner's plan connects unless the rally flight
collides on the way; its success rate is measured, not assumed. The lower bounds below hold with
a jammer (it only takes links down), not with losses (fewer UAVs may connect sooner), and are -1
there.

**Lower bounds.** In every connected formation some link crosses every cut of the UAVs, and each
end of it moved at most ``v_max t``; so ``t >= (lambda - d) / (2 v_max)``, with ``lambda`` the
longest edge of the start's minimum spanning tree (the largest cut distance). This holds for
every policy in every action mode, since one step moves a UAV at most ``v_max dt``. For discrete
moves a UAV's displacement lies in an L1 ball, which makes a diagonal gap up to sqrt(3) times
longer to close: :func:`moves_lower_bound` is the same cut argument with that length. With the
planner's own steps the bound brackets each episode's optimum.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import product
from types import ModuleType
from typing import Literal, NamedTuple

import numpy as np

from uav_cluster.config import ClusterConfig
from uav_cluster.controllers import FlyToNavigator
from uav_cluster.evaluation import PrivilegedController
from uav_cluster.formations import formation_geometry, rally_certificate
from uav_cluster.gym_env import action_space
from uav_cluster.scenario import Jammer
from uav_cluster.sim import ClusterSim

__all__ = [
    "CentralPlanner",
    "FormationSolution",
    "PlannedEpisodes",
    "bottleneck_lower_bound",
    "exhaustive_formation",
    "minimum_spanning_tree_edges",
    "moves_lower_bound",
    "plan_episodes",
    "round_to_lattice",
    "solve_tree_formations",
]

Norm = Literal["l2", "l1"]
#: Slack in metres taken off the link range and the cube for continuous plans, so that float32
#: actions and the solver's tolerance never decide a link that the plan needs.
CONTINUOUS_SLACK = 1e-3
#: Relative tolerance in turning a plan's time into whole steps.
_STEP_TOLERANCE = 1e-9
_SIGNS = np.array(list(product((-1.0, 1.0), repeat=3)))  # (8, 3): the facets of the L1 ball


def _require_clarabel() -> ModuleType:
    try:
        import clarabel
    except ImportError as error:  # pragma: no cover - the extra is in the tests extra and the lock
        raise ImportError("the planner solves its formations with Clarabel: pip install 'sb3-demaddpg[planner]'") from error
    return clarabel


# ---------------------------------------------------------------------------------------- trees


def minimum_spanning_tree_edges(positions: np.ndarray) -> np.ndarray:
    """
    The edges of the Euclidean minimum spanning tree of each set of points (ties go to the lower index).

    :param positions: (..., n, 3)
    :return: (..., n - 1, 2) int64, each edge (i, j) with i < j, in lexicographic order
    """
    p = np.asarray(positions, dtype=np.float64)
    lead, n = p.shape[:-2], p.shape[-2]
    edges, _ = _prim(_distances(p))
    edges.sort(axis=-1)
    order = np.lexsort((edges[..., 1], edges[..., 0]), axis=-1)
    edges = np.take_along_axis(edges, order[..., None], axis=1)
    return edges.reshape(*lead, n - 1, 2)


def _prim(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Prim's algorithm on m symmetric weight matrices at once, (m, n, n).

    :return: the tree edges (m, n - 1, 2) as (parent, child) in the order they join, and the heaviest edge (m,)
    """
    m, n = weights.shape[:2]
    rows = np.arange(m)
    in_tree = np.zeros((m, n), dtype=bool)
    in_tree[:, 0] = True
    best = weights[:, 0].copy()  # weight of each node's lightest edge to the tree
    parent = np.zeros((m, n), dtype=np.int64)
    edges = np.empty((m, n - 1, 2), dtype=np.int64)
    heaviest = np.zeros(m)
    for k in range(n - 1):
        node = np.where(in_tree, np.inf, best).argmin(axis=1)  # (m,)
        edges[:, k, 0], edges[:, k, 1] = parent[rows, node], node
        heaviest = np.maximum(heaviest, best[rows, node])
        in_tree[rows, node] = True
        closer = weights[rows, node] < best
        best = np.where(closer, weights[rows, node], best)
        parent = np.where(closer, node[:, None], parent)
    return edges, heaviest


def _canonical(edges: np.ndarray) -> np.ndarray:
    """Edges as (min, max) pairs in lexicographic order: one array per tree."""
    e = np.sort(np.asarray(edges, dtype=np.int64), axis=-1)
    return e[np.lexsort((e[:, 1], e[:, 0]))]


def _star(n: int, centre: int) -> np.ndarray:
    others = np.delete(np.arange(n), centre)
    return _canonical(np.stack([np.full(n - 1, centre), others], axis=-1))


def _distances(positions: np.ndarray) -> np.ndarray:
    """Pairwise Euclidean distances of each set of points, (..., n, 3) -> (m, n, n) with the sets flattened."""
    p = np.asarray(positions, dtype=np.float64)
    flat = p.reshape(-1, *p.shape[-2:])
    return np.sqrt(((flat[:, :, None, :] - flat[:, None, :, :]) ** 2).sum(axis=-1))


def bottleneck_lower_bound(positions: np.ndarray, link_range: float, speed: float) -> np.ndarray:
    """
    A lower bound on the time any policy needs to connect UAVs that start at ``positions``.

    Every cut of the UAVs must be crossed by a link of length at most ``link_range``, and each of
    its ends moves at most ``speed * t``; the hardest cut is the longest edge ``lambda`` of the
    minimum spanning tree, so ``t >= max(0, (lambda - link_range) / (2 speed))``.

    :param positions: start positions, (..., n, 3), metres
    :param link_range: d in metres
    :param speed: v_max in m/s
    :return: seconds, (...,)
    """
    p = np.asarray(positions, dtype=np.float64)
    _, longest = _prim(_distances(p))
    return np.maximum(0.0, (longest.reshape(p.shape[:-2]) - link_range) / (2.0 * speed))


def _l1_ball_distance(vectors: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Euclidean distance of each vector (..., 3) from the L1 ball of ``radius`` (...,), by projecting onto it."""
    a = np.abs(vectors)
    inside = a.sum(axis=-1) <= radius
    # The projection of a onto {x >= 0, sum x = r} is max(a - theta, 0) for the theta that makes it sum to r.
    ranked = -np.sort(-a, axis=-1)
    cumulative = np.cumsum(ranked, axis=-1)
    k = np.arange(1, 4)
    thetas = (cumulative - radius[..., None]) / k
    valid = ranked > thetas
    count = valid.sum(axis=-1, keepdims=True)  # the largest k with ranked_k > theta_k
    theta = np.take_along_axis(thetas, np.maximum(count - 1, 0), axis=-1)
    projected = np.maximum(a - theta, 0.0)
    distance = np.sqrt(((a - projected) ** 2).sum(axis=-1))
    return np.where(inside, 0.0, distance)


def moves_lower_bound(positions: np.ndarray, link_range: float, step_length: float) -> np.ndarray:
    """
    A lower bound on the steps any policy of discrete moves needs to connect UAVs that start at ``positions``.

    In k moves of length ``step_length`` along the axes a UAV's displacement lies in the L1 ball of radius
    ``k * step_length``, so the ends of a link (i, j) need ``k >= r_ij / (2 step_length)``, where r_ij is the least
    L1 length of a change of ``p_i - p_j`` that brings it within ``link_range`` (a diagonal gap costs up to sqrt(3)
    times its Euclidean length). Every cut must be crossed by a link, so the bound is the longest edge of the
    minimum spanning tree under r, in whole steps (at least 1). It is never below :func:`bottleneck_lower_bound`.

    :param positions: start positions, (E, n, 3), metres
    :param link_range: d in metres
    :param step_length: v_max dt in metres
    :return: steps, (E,) int
    """
    p = np.asarray(positions, dtype=np.float64)
    n = p.shape[-2]
    gaps = p[..., :, None, :] - p[..., None, :, :]  # (E, n, n, 3)
    low = np.zeros(gaps.shape[:-1])
    high = np.abs(gaps).sum(axis=-1)  # moving the whole gap always suffices
    for _ in range(60):  # bisection on r: the distance from the L1 ball of radius r falls as r grows
        middle = 0.5 * (low + high)
        reached = _l1_ball_distance(gaps, middle) <= link_range
        high = np.where(reached, middle, high)
        low = np.where(reached, low, middle)
    _, bottleneck = _prim(high.reshape(-1, n, n))  # the longest edge of the minimum spanning tree under r
    steps = np.ceil(bottleneck / (2.0 * step_length) - _STEP_TOLERANCE)
    return np.maximum(1, steps).astype(np.int64).reshape(p.shape[:-2])


# ------------------------------------------------------------------------------------ the SOCP


class FormationSolution(NamedTuple):
    """The least-time formation of each (start, tree) problem."""

    times: np.ndarray  # (K,) seconds: the longest reach of the formation divided by the speed
    formations: np.ndarray  # (K, n, 3) metres, inside the cube
    solver_times: np.ndarray  # (K,) seconds: the SOCP's own optimum T (within its tolerance)


def solve_tree_formations(
    starts: np.ndarray,
    trees: np.ndarray,
    speed: float,
    link_range: float,
    half_extent: float,
    norm: Norm = "l2",
    chunk: int = 32,
) -> FormationSolution:
    """
    Solve the least-time formation SOCP of K (start, tree) problems, ``chunk`` of them at a time
    as one sparse conic problem (the time per problem is least for a few dozen).

    Problem k minimises T_k subject to ``||q_i - p_i|| <= speed T_k`` (``norm``: Euclidean, or the
    L1 norm of discrete moves), ``|q_i - q_j|_2 <= link_range`` on the tree's edges and
    ``|q_i|_inf <= half_extent``. The blocks share nothing, so minimising the sum of the T_k
    minimises each.

    :param starts: (K, n, 3) start positions, metres
    :param trees: (K, n - 1, 2) int edges, a spanning tree per problem
    :param speed: the reach per second, m/s
    :param link_range: the longest allowed edge, metres
    :param half_extent: the cube is [-half_extent, half_extent]^3
    :param norm: ``"l2"`` or ``"l1"``
    :param chunk: problems per call of the solver
    """
    p = np.asarray(starts, dtype=np.float64)
    edges = np.asarray(trees, dtype=np.int64)
    if p.ndim != 3 or p.shape[-1] != 3:
        raise ValueError(f"starts must have shape (K, n, 3), got {p.shape}")
    k_problems, n = p.shape[:2]
    if edges.shape != (k_problems, n - 1, 2):
        raise ValueError(f"trees must have shape {(k_problems, n - 1, 2)}, got {edges.shape}")
    if norm not in ("l2", "l1"):
        raise ValueError(f"norm must be 'l2' or 'l1', got {norm!r}")
    if not (link_range > 0 and half_extent > 0 and speed > 0):
        raise ValueError("speed, link_range and half_extent must be > 0")
    parts = [
        _solve_block(p[i : i + chunk], edges[i : i + chunk], speed, link_range, half_extent, norm)
        for i in range(0, k_problems, chunk)
    ]
    return FormationSolution(*(np.concatenate(field) for field in zip(*parts)))


def _solve_block(
    p: np.ndarray, edges: np.ndarray, speed: float, link_range: float, half_extent: float, norm: Norm
) -> FormationSolution:
    """:func:`solve_tree_formations` of one block of problems, in one call of Clarabel."""
    clarabel = _require_clarabel()
    from scipy.sparse import coo_matrix, csc_matrix

    k_problems, n = p.shape[:2]

    width = 3 * n + 1  # variables per problem: q (n x 3, row-major), then T
    base = np.arange(k_problems)[:, None, None] * width  # (K, 1, 1)
    q_index = base + np.arange(3 * n).reshape(1, n, 3)  # (K, n, 3)
    t_index = base[:, 0, 0] + 3 * n  # (K,)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    rhs: list[np.ndarray] = []
    n_rows = 0

    def add(row: np.ndarray, col: np.ndarray, val: np.ndarray | float) -> None:
        row, col = np.broadcast_arrays(row, col)
        rows.append(row.ravel())
        cols.append(col.ravel())
        vals.append(np.broadcast_to(val, row.shape).ravel().astype(np.float64))

    # Nonnegative cone: the cube, +q <= h and -q <= h; for L1, s . (q_i - p_i) <= speed T for the 8 sign vectors s.
    box = n_rows + np.arange(2 * 3 * n * k_problems).reshape(k_problems, 2, n, 3)
    add(box[:, 0], q_index, 1.0)
    add(box[:, 1], q_index, -1.0)
    rhs.append(np.full(box.size, half_extent))
    n_rows += box.size
    if norm == "l1":
        facet = n_rows + np.arange(k_problems * n * 8).reshape(k_problems, n, 8)
        add(facet[..., None], q_index[:, :, None, :], _SIGNS[None, None])
        add(facet, t_index[:, None, None], -speed)
        rhs.append(np.einsum("kic,sc->kis", p, _SIGNS).ravel())
        n_rows += facet.size
    n_nonneg = n_rows

    # Second-order cones of size 4, (s0, s1, s2, s3) with s0 >= |(s1, s2, s3)|, written s = b - A x.
    if norm == "l2":
        reach = n_rows + np.arange(k_problems * n * 4).reshape(k_problems, n, 4)
        add(reach[..., 0], t_index[:, None], -speed)  # s0 = speed T
        add(reach[..., 1:], q_index, -1.0)  # s_c = q_ic - p_ic
        rhs.append(np.concatenate([np.zeros((k_problems, n, 1)), -p], axis=-1).ravel())
        n_rows += reach.size
    link = n_rows + np.arange(k_problems * (n - 1) * 4).reshape(k_problems, n - 1, 4)
    q_i = np.take_along_axis(q_index, edges[..., 0:1].repeat(3, axis=-1), axis=1)  # (K, n-1, 3)
    q_j = np.take_along_axis(q_index, edges[..., 1:2].repeat(3, axis=-1), axis=1)
    add(link[..., 1:], q_i, -1.0)  # s_c = q_ic - q_jc
    add(link[..., 1:], q_j, 1.0)
    link_rhs = np.zeros((k_problems, n - 1, 4))
    link_rhs[..., 0] = link_range  # s0 = d
    rhs.append(link_rhs.ravel())
    n_rows += link.size
    n_cones = (n_rows - n_nonneg) // 4

    n_vars = k_problems * width
    a_matrix = csc_matrix(
        coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_rows, n_vars))
    )
    objective = np.zeros(n_vars)
    objective[t_index] = 1.0
    cones = [clarabel.NonnegativeConeT(n_nonneg)] + [clarabel.SecondOrderConeT(4)] * n_cones
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(csc_matrix((n_vars, n_vars)), objective, a_matrix, np.concatenate(rhs), cones, settings)
    solution = solver.solve()
    if solution.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
        raise RuntimeError(f"the formation SOCP of {k_problems} problems ended with status {solution.status}")
    x = np.asarray(solution.x).reshape(k_problems, width)
    formations = np.clip(x[:, : 3 * n].reshape(k_problems, n, 3), -half_extent, half_extent)
    offsets = formations - p
    reach = np.abs(offsets).sum(axis=-1) if norm == "l1" else np.sqrt((offsets**2).sum(axis=-1))
    return FormationSolution(reach.max(axis=-1) / speed, formations, x[:, -1])


# ------------------------------------------------------------------------------- candidate trees


def _tree_key(edges: np.ndarray) -> bytes:
    return _canonical(edges).tobytes()


def _best_trees(
    starts: np.ndarray,
    candidates: list[list[np.ndarray]],
    speed: float,
    link_range: float,
    half_extent: float,
    norm: Norm,
    improve_from: int,
    max_rounds: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Solve every episode's candidate trees, then improve its best ``improve_from`` formations by
    local search until none improves (or ``max_rounds``): each round tries the formation's own
    minimum spanning tree and, for the episode's best formation, every single edge swap that
    reconnects the two halves by their closest pair in the formation; a formation moves to its
    best neighbour where that is faster.

    :return: per episode the best time (E,), formation (E, n, 3) and tree (E, n - 1, 2)
    """
    n_episodes, n = starts.shape[:2]
    owner = np.concatenate([np.full(len(trees), e) for e, trees in enumerate(candidates)])
    trees = np.stack([tree for episode in candidates for tree in episode])
    solved = solve_tree_formations(starts[owner], trees, speed, link_range, half_extent, norm)
    seen = [{_tree_key(t) for t in episode} for episode in candidates]

    best_time = np.full(n_episodes, np.inf)
    best_formation = np.zeros((n_episodes, n, 3))
    best_tree = np.zeros((n_episodes, n - 1, 2), dtype=np.int64)
    chains: list[tuple[int, float, np.ndarray, np.ndarray, bool]] = []  # (episode, time, formation, tree, swaps)
    for e in range(n_episodes):
        mine = np.flatnonzero(owner == e)
        order = mine[np.argsort(solved.times[mine], kind="stable")]
        best_time[e], best_formation[e], best_tree[e] = solved.times[order[0]], solved.formations[order[0]], trees[order[0]]
        chains += [
            (e, float(solved.times[k]), solved.formations[k], trees[k], rank == 0)
            for rank, k in enumerate(order[:improve_from])
        ]

    for _ in range(max_rounds):
        owners, new_trees = _unseen_neighbours(starts, chains, seen)
        if not new_trees:
            break
        chain_of = np.array(owners)
        episodes = np.array([chains[c][0] for c in owners])
        improved = solve_tree_formations(starts[episodes], np.stack(new_trees), speed, link_range, half_extent, norm)
        next_chains = []
        for c, (e, time, _, _, swaps) in enumerate(chains):
            mine = np.flatnonzero(chain_of == c)
            if mine.size == 0:
                continue
            k = mine[improved.times[mine].argmin()]
            if improved.times[k] < time - 1e-9:
                next_chains.append((e, float(improved.times[k]), improved.formations[k], new_trees[k], swaps))
                if improved.times[k] < best_time[e]:
                    best_time[e], best_formation[e], best_tree[e] = improved.times[k], improved.formations[k], new_trees[k]
        chains = next_chains
    return best_time, best_formation, best_tree


def _unseen_neighbours(
    starts: np.ndarray, chains: list[tuple[int, float, np.ndarray, np.ndarray, bool]], seen: list[set[bytes]]
) -> tuple[list[int], list[np.ndarray]]:
    """Every chain's neighbouring trees not tried yet in its episode (marked tried), and the chain of each."""
    owners: list[int] = []
    new_trees: list[np.ndarray] = []
    for c, (e, _, formation, tree, swaps) in enumerate(chains):
        for neighbour in _neighbours(starts[e], formation, tree, swaps):
            key = _tree_key(neighbour)
            if key not in seen[e]:
                seen[e].add(key)
                owners.append(c)
                new_trees.append(neighbour)
    return owners, new_trees


def _neighbours(start: np.ndarray, formation: np.ndarray, tree: np.ndarray, swaps: bool) -> list[np.ndarray]:
    """
    The formation's minimum spanning tree and, with ``swaps``, each tree edge swapped for another
    pair across its cut: the closest in the formation, and the closest at the start.
    """
    out = [minimum_spanning_tree_edges(formation)]
    if not swaps:
        return out
    n = formation.shape[0]
    for points in (formation, start):
        distances = np.sqrt(((points[:, None] - points[None]) ** 2).sum(axis=-1))
        for k in range(n - 1):
            a, b = int(tree[k, 0]), int(tree[k, 1])
            rest = np.delete(tree, k, axis=0)
            side = _component(rest, n, a)
            across = np.where(side[:, None] & ~side[None, :], distances, np.inf)
            across[a, b] = across[b, a] = np.inf  # another pair than the one removed
            i, j = np.unravel_index(across.argmin(), across.shape)
            if np.isfinite(across[i, j]):
                out.append(_canonical(np.vstack([rest, [[i, j]]])))
    return out


def _component(edges: np.ndarray, n: int, node: int) -> np.ndarray:
    """(n,) bool: the nodes reached from ``node`` over ``edges``."""
    reached = np.zeros(n, dtype=bool)
    reached[node] = True
    grew = True
    while grew:
        ends = reached[edges]
        cross = ends[:, 0] != ends[:, 1]
        grew = bool(cross.any())
        reached[edges[cross].ravel()] = True
    return reached


def _candidate_trees(starts: np.ndarray, extra_trees: np.ndarray | None) -> list[list[np.ndarray]]:
    """The minimum spanning tree, every star and the extra tree of each episode, without repeats."""
    n = starts.shape[1]
    msts = minimum_spanning_tree_edges(starts)
    stars = [_star(n, c) for c in range(n)]
    candidates = []
    for e in range(starts.shape[0]):
        trees = [msts[e], *stars] + ([] if extra_trees is None else [_canonical(extra_trees[e])])
        unique = {_tree_key(t): t for t in trees}
        candidates.append(list(unique.values()))
    return candidates


# ------------------------------------------------------------------------------ discrete moves


def round_to_lattice(starts: np.ndarray, formations: np.ndarray, step_length: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Round planned offsets to the lattice of discrete moves, with every UAV's parity matched.

    Each offset ``(q_i - p_i) / step_length`` is rounded to the nearest integer vector ``z_i``;
    ``K = max(1, max_i |z_i|_1)``; where ``|z_i|_1`` and K differ in parity, the coordinate that
    rounded worst moves to its other neighbour. Then every UAV can be at ``p_i + step_length z_i``
    after exactly K moves, within ``step_length`` (Euclidean, and in each coordinate) of ``q_i``.

    :param starts: (E, n, 3)
    :param formations: (E, n, 3) planned points
    :param step_length: v_max dt, metres
    :return: the integer offsets z (E, n, 3) and K (E,)
    """
    u = (np.asarray(formations, dtype=np.float64) - np.asarray(starts, dtype=np.float64)) / step_length
    z = np.rint(u)
    k = np.maximum(1, np.abs(z).sum(axis=-1).max(axis=-1)).astype(np.int64)  # (E,)
    wrong_parity = (np.abs(z).sum(axis=-1).astype(np.int64) - k[:, None]) % 2 == 1  # (E, n)
    residual = u - z
    worst = np.abs(residual).argmax(axis=-1)  # (E, n)
    r = np.take_along_axis(residual, worst[..., None], axis=-1)[..., 0]
    # Move to the other neighbouring integer: up if the value lies above its rounding, else down.
    step = np.where(r >= 0.0, 1.0, -1.0)
    bump = np.zeros_like(z)
    np.put_along_axis(bump, worst[..., None], (step * wrong_parity)[..., None], axis=-1)
    z = z + bump
    return z.astype(np.int64), k


# ------------------------------------------------------------------------------------- plans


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


# --------------------------------------------------------------------------- the exact optimum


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


# ------------------------------------------------------------------------ privileged controllers


class CentralPlanner(PrivilegedController):
    """
    The near-optimal centralised planner as a privileged controller: when recorded episodes
    start it plans them (:func:`plan_episodes`) from every UAV's position, then flies each plan,
    or replays FlyToNavigator's flight where that connects first. Clusters without a plan (the
    throw-away episodes of a batch) fly straight at the navigator.

    :param improve_from: see :func:`plan_episodes`
    :param max_rounds: see :func:`plan_episodes`
    """

    def __init__(self, improve_from: int = 3, max_rounds: int = 10) -> None:
        self.improve_from = improve_from
        self.max_rounds = max_rounds
        self.history: list[PlannedEpisodes] = []  # every batch planned, in order
        self._goals: np.ndarray | None = None  # (B, n, 3)
        self._starts: np.ndarray | None = None  # (B, n, 3)
        self._synchronised: np.ndarray | None = None  # (B,)
        self._replay: np.ndarray | None = None  # (B,) bool: replay FlyToNavigator
        self._replay_actions: np.ndarray | None = None  # (T, B, ...) its actions

    def begin(self, sim: ClusterSim, indices: np.ndarray) -> None:
        """Plan the episodes that start in ``indices``."""
        idx = np.asarray(indices, dtype=np.int64)
        b = sim.num_clusters
        if self._goals is None or self._goals.shape[0] != b:
            self._goals = np.zeros((b, sim.n_uavs, 3))
            self._starts = np.zeros((b, sim.n_uavs, 3))
            self._synchronised = np.zeros(b, dtype=np.int64)
            self._replay = np.zeros(b, dtype=bool)
            self._replay_actions = None
        assert self._replay is not None
        if idx.size == 0:
            return
        planned = plan_episodes(sim.positions[idx], sim.config, self.improve_from, self.max_rounds, episodes=(sim, idx))
        self.history.append(planned)
        assert self._starts is not None and self._synchronised is not None
        self._goals[idx] = planned.goals
        self._starts[idx] = sim.positions[idx]
        self._synchronised[idx] = planned.synchronised_steps
        self._replay[idx] = planned.kind == "fly_to"
        log = planned.fly_to_actions
        if self._replay_actions is None or self._replay_actions.shape[0] < log.shape[0]:
            grown = np.zeros((log.shape[0], b, *log.shape[2:]), dtype=log.dtype)
            if self._replay_actions is not None:
                grown[: self._replay_actions.shape[0]] = self._replay_actions
            self._replay_actions = grown
        self._replay_actions[:, idx] = 0
        self._replay_actions[: log.shape[0], idx] = log

    def act(self, sim: ClusterSim) -> np.ndarray:
        """The planned actions of every cluster of ``sim``."""
        if self._goals is None or self._replay is None or self._goals.shape[0] != sim.num_clusters:
            raise RuntimeError("CentralPlanner.act before begin: evaluate it with uav_cluster.evaluate_cluster")
        assert self._starts is not None and self._synchronised is not None
        targets = waypoints(self._starts, self._goals, self._synchronised, sim.steps)
        actions = goal_actions(sim.positions, targets, sim.config)
        if self._replay.any():
            assert self._replay_actions is not None
            replay = np.flatnonzero(self._replay)
            step = np.minimum(sim.steps[replay], self._replay_actions.shape[0] - 1)
            actions[replay] = self._replay_actions[step, replay]
        return actions


def steps_ratio(method_steps: np.ndarray, method_success: np.ndarray, planner_steps: np.ndarray) -> float:
    """
    The optimality gap: a method's mean steps to connect over the episodes where both it and the
    planner connect, divided by the planner's mean over the same episodes (NaN where there are none).

    :param method_steps: (E,) steps of the method on the test episodes
    :param method_success: (E,) bool
    :param planner_steps: (E,) the planner's steps on the same episodes, -1 where it does not connect
    """
    both = np.asarray(method_success, dtype=bool) & (np.asarray(planner_steps) > 0)
    if not both.any():
        return math.nan
    return float(np.asarray(method_steps)[both].mean() / np.asarray(planner_steps)[both].mean())

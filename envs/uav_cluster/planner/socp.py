"""
The formations of candidate spanning trees, solved as one second-order cone program (Clarabel), the local search over
trees, and the rounding to the lattice of discrete moves.
"""

from __future__ import annotations

from types import ModuleType
from typing import NamedTuple

import numpy as np

from uav_cluster.planner.bounds import _SIGNS, Norm, _canonical, _star, minimum_spanning_tree_edges


def _require_clarabel() -> ModuleType:
    try:
        import clarabel
    except ImportError as error:  # pragma: no cover - the extra is in the tests extra and the lock
        raise ImportError("the planner solves its formations with Clarabel: pip install 'sb3-demaddpg[planner]'") from error
    return clarabel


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

"""Communication-graph logic of the cluster (paper eq. 11 and the connectivity test P(A)).

Every public function is batched over leading dimensions: an adjacency matrix of shape
``(..., n, n)`` gives results of shape ``(...)``. There is no Python loop over UAVs or pairs.
Internally the batch is moved to the last axis, ``(n, n, M)``, so that every numpy operation
runs its inner loop over the M graphs; the simulator keeps that layout and calls the ``*_bl``
("batch-last") functions directly.

For a single graph, where the per-call overhead of numpy dominates, the ``*_bits`` functions work
on its rows as Python ints (:func:`bit_rows`): a breadth-first search over bit sets. The batch-last
functions take that route themselves for batches of at most ``_BITS_MAX_M`` graphs, and keep the
answers for the graphs they saw last (by the bytes of the adjacency, up to ``_MEMO_MAX_N`` nodes):
a cluster's links change one by one, so most steps search a graph they searched before.

An optional ``alive_bl`` mask ``(n, M)`` restricts a graph to its alive nodes: a node that is not
alive has no link and need not be reached.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import cache
from typing import Any

import numpy as np

# Transitive closure uses boolean broadcasting over (n, n, n, M) for small graphs in large
# batches, and batched matrix products otherwise (large n, or a few graphs where the per-call
# overhead of numpy dominates).
_BROADCAST_MAX_N = 16
_BROADCAST_MIN_M = 8
# Up to this many graphs, the bit-set searches of each graph beat the batched numpy operations.
_BITS_MAX_M = 2
# The bit-set searches keep their answers for graphs of at most this many nodes, for this many graphs at most.
_MEMO_MAX_N = 16
_MEMO_SIZE = 4096
#: From this many nodes on, components are found by scipy's sparse search and biconnectivity by Tarjan's depth-first
#: search, both linear in the links, instead of the cubic squarings and node removals.
SPARSE_MIN_N = 17
#: Pair distances loop over the rows from this many graphs on (fewer: the full matrix, then its upper triangle).
PAIR_MIN_M = 16


def _to_batch_last(adjacency: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
    adj = np.asarray(adjacency)
    if adj.ndim < 2 or adj.shape[-1] != adj.shape[-2]:
        raise ValueError(f"adjacency must have shape (..., n, n), got {adj.shape}")
    lead = adj.shape[:-2]
    n = adj.shape[-1]
    flat = adj.reshape(-1, n, n).astype(bool, copy=False)
    return np.ascontiguousarray(flat.transpose(1, 2, 0)), lead


@cache
def _off_diagonal(n: int) -> np.ndarray:
    """(n, n, 1) mask that is False on the diagonal."""
    mask = ~np.eye(n, dtype=bool)[:, :, None]
    mask.setflags(write=False)
    return mask


@cache
def _earlier(n: int) -> np.ndarray:
    """(n, n, 1) mask, True at (j, i) where j < i."""
    mask = np.triu(np.ones((n, n), dtype=bool), 1)[:, :, None]
    mask.setflags(write=False)
    return mask


def _squaring_rounds(n: int) -> int:
    """Number of squarings of (I + A) after which every path of length <= n - 1 is covered."""
    return max(1, math.ceil(math.log2(max(n - 1, 1))))


def adjacency(positions: np.ndarray, link_range: float) -> np.ndarray:
    """
    Adjacency matrix of eq. (11): ``a_ij = 1`` iff ``d_ij <= link_range`` and ``i != j``.

    :param positions: UAV positions, shape (..., n, 3), in metres
    :param link_range: maximum link distance d_max in metres
    :return: symmetric boolean adjacency, shape (..., n, n)
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim < 2 or p.shape[-1] != 3:
        raise ValueError(f"positions must have shape (..., n, 3), got {p.shape}")
    lead, n = p.shape[:-2], p.shape[-2]
    p_bl = np.ascontiguousarray(p.reshape(-1, n, 3).transpose(2, 1, 0))  # (3, n, M)
    adj_bl = adjacency_bl(p_bl, link_range)
    return adj_bl.transpose(2, 0, 1).reshape(*lead, n, n)


def squared_distances_bl(positions_bl: np.ndarray) -> np.ndarray:
    """
    Pairwise squared distances of batch-last positions (3, n, M), shape (n, n, M).

    Each entry is ``(x_i - x_j)^2 + (y_i - y_j)^2``, then ``+ (z_i - z_j)^2``, in that order: eq. (11) decides on these
    exact values (no Gram-matrix shortcut, whose rounding would flip links near the range).
    """
    diff = positions_bl[:, :, None, :] - positions_bl[:, None, :, :]  # (3, n, n, M)
    diff *= diff
    squares = diff[0] + diff[1]
    squares += diff[2]
    return squares


def pair_squared_distances_bl(positions_bl: np.ndarray) -> np.ndarray:
    """
    Squared distances of the pairs i < j of batch-last positions (3, n, M), in the order of ``np.triu_indices(n, 1)``,
    shape (n (n - 1) / 2, M): the entries (i, j) of :func:`squared_distances_bl`, bit for bit and of the same dtype,
    at half the work.
    """
    n, m = positions_bl.shape[1], positions_bl.shape[2]
    if m < PAIR_MIN_M:  # a few graphs: one vectorised pass beats a Python loop over the rows
        rows, cols = pairs(n)
        return squared_distances_bl(positions_bl)[rows, cols]
    out = np.empty((n * (n - 1) // 2, m), dtype=positions_bl.dtype)
    start = 0
    for i in range(n - 1):
        diff = positions_bl[:, i + 1 :, :] - positions_bl[:, i : i + 1, :]  # (x_j - x_i)^2 == (x_i - x_j)^2 exactly
        diff *= diff
        block = out[start : start + n - 1 - i]
        np.add(diff[0], diff[1], out=block)
        block += diff[2]
        start += n - 1 - i
    return out


def adjacency_bl(positions_bl: np.ndarray, link_range: float) -> np.ndarray:
    """Adjacency (eq. 11) of batch-last positions (3, n, M), shape (n, n, M)."""
    return adjacency_from_squared_bl(squared_distances_bl(positions_bl), link_range)


def adjacency_from_squared_bl(squared_bl: np.ndarray, link_range: float) -> np.ndarray:
    """Adjacency (eq. 11) from batch-last squared distances (n, n, M)."""
    adj = squared_bl <= link_range * link_range
    adj &= _off_diagonal(squared_bl.shape[0])
    return adj


def off_diagonal(n: int) -> np.ndarray:
    """(n, n, 1) read-only mask that is False on the diagonal, for batch-last pair arrays."""
    return _off_diagonal(n)


def closure_bl(adj_bl: np.ndarray) -> np.ndarray:
    """
    Reachability (transitive closure with self-loops) of batch-last adjacency (n, n, M).

    Entry (i, j) is True iff j can be reached from i. The matrix P(A) = I + A + ... + A^(n-1) of
    the paper is non-zero exactly where this is True; it is computed by ceil(log2(n - 1))
    boolean squarings of (I + A).
    """
    n, _, m = adj_bl.shape
    reach = adj_bl | ~_off_diagonal(n)
    if n <= _BROADCAST_MAX_N and m >= _BROADCAST_MIN_M:
        for _ in range(_squaring_rounds(n)):
            # (i, k) reachable iff some j has (i, j) and (j, k): the j axis is reduced.
            reach = np.logical_or.reduce(reach[:, :, None, :] & reach[None, :, :, :], axis=1)
        return reach
    # Path counts of small graphs fit a float64 (at most n^(2n)); larger ones are kept 0/1 in float32.
    small = n <= _BROADCAST_MAX_N
    r = reach.transpose(2, 0, 1).astype(np.float64 if small else np.float32)  # (M, n, n)
    for _ in range(_squaring_rounds(n)):
        r = r @ r
        if not small:
            np.minimum(r, 1.0, out=r)
    return np.ascontiguousarray(r.transpose(1, 2, 0) > 0)


def _restrict(adj_bl: np.ndarray, alive_bl: np.ndarray | None) -> np.ndarray:
    """The adjacency without the links of nodes that are not alive."""
    return adj_bl if alive_bl is None else adj_bl & alive_bl[:, None, :] & alive_bl[None, :, :]


def _first_seeds(alive_bl: np.ndarray | None, n: int, m: int) -> np.ndarray:
    """(n, M): the first alive node of each graph (node 0 without a mask), with every dead node counted as reached."""
    reached = np.zeros((n, m), dtype=bool)
    if alive_bl is None:
        reached[0] = True
        return reached
    reached[alive_bl.argmax(axis=0), np.arange(m)] = alive_bl.any(axis=0)
    return reached | ~alive_bl


def connected_bl(adj_bl: np.ndarray, alive_bl: np.ndarray | None = None) -> np.ndarray:
    """Whether each batch-last graph (n, n, M) is connected, shape (M,); with ``alive_bl``, its alive nodes.

    A breadth-first search from the first (alive) node run on all graphs at once; it stops when no
    frontier grows, after at most n - 1 rounds.
    """
    n, _, m = adj_bl.shape
    if n >= SPARSE_MIN_N and m > _BITS_MAX_M:
        return (n_components_bl(adj_bl, alive_bl) == 1) & (True if alive_bl is None else alive_bl.any(axis=0))
    adj_bl = _restrict(adj_bl, alive_bl)
    reached = _first_seeds(alive_bl, n, m)  # (n, M)
    for _ in range(n - 1):
        grown = np.logical_or.reduce(adj_bl & reached[None, :, :], axis=1)
        grown |= reached
        if np.array_equal(grown, reached):
            break
        reached = grown
    connected = np.asarray(reached.all(axis=0))
    return connected if alive_bl is None else connected & alive_bl.any(axis=0)


def n_components_bl(adj_bl: np.ndarray, alive_bl: np.ndarray | None = None) -> np.ndarray:
    """Number of connected components of each batch-last graph (n, n, M), counting alive nodes only; (M,) int64."""
    n, _, m = adj_bl.shape
    adj_bl = _restrict(adj_bl, alive_bl)
    if m <= _BITS_MAX_M:
        counts = np.array([_n_components_one(adj_bl[:, :, k]) for k in range(m)], dtype=np.int64)
    elif n >= SPARSE_MIN_N:
        i, j, k = np.nonzero(adj_bl & _earlier(n))
        counts = _sparse_components(i, j, k, n, m)
    else:
        counts = n_components_from_closure_bl(closure_bl(adj_bl)).astype(np.int64)
    if alive_bl is not None:
        counts -= n - alive_bl.sum(axis=0)  # each node that is not alive is a component of its own
    return counts


def n_components_pairs(links: np.ndarray, n: int) -> np.ndarray:
    """
    Number of connected components of M graphs of n nodes given by their links per pair, ``(n (n - 1) / 2, M)`` bool in
    the order of ``np.triu_indices(n, 1)`` (:func:`pair_squared_distances_bl`); (M,) int64, every node counted.
    """
    rows, cols = pairs(n)
    p, k = np.nonzero(links)
    return _sparse_components(rows[p], cols[p], k, n, links.shape[1])


def pairs_to_adjacency(links: np.ndarray, n: int) -> np.ndarray:
    """The batch-last adjacency (n, n, M) of links per pair (n (n - 1) / 2, M) (:func:`n_components_pairs`)."""
    rows, cols = pairs(n)
    adj = np.zeros((n, n, links.shape[1]), dtype=bool)
    adj[rows, cols] = links
    adj[cols, rows] = links
    return adj


@cache
def pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The pairs i < j of n nodes, ``np.triu_indices(n, 1)`` (read-only): the order of the per-pair arrays."""
    rows, cols = np.triu_indices(n, 1)
    rows.setflags(write=False)
    cols.setflags(write=False)
    return rows, cols


def _sparse_components(i: np.ndarray, j: np.ndarray, k: np.ndarray, n: int, m: int) -> np.ndarray:
    """
    Components of M graphs of n nodes from their links (i, j) in graph k, counting every node: one sparse graph of
    M n nodes, searched by ``scipy.sparse.csgraph.connected_components`` in time linear in the links; (M,) int64.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    offset = k * n
    links = coo_matrix((np.ones(i.size, dtype=np.int8), (offset + i, offset + j)), shape=(m * n, m * n))
    _, labels = connected_components(links.tocsr(), directed=False)
    ordered = np.sort(labels.reshape(m, n), axis=1)
    return 1 + (ordered[:, 1:] != ordered[:, :-1]).sum(axis=1).astype(np.int64)


def n_components_from_closure_bl(reach_bl: np.ndarray) -> np.ndarray:
    """Number of connected components from a closure (n, n, M), shape (M,) int.

    A component is counted at its lowest-numbered node: node i is one unless some node j < i
    reaches it.
    """
    n = reach_bl.shape[0]
    not_first = np.logical_or.reduce(reach_bl & _earlier(n), axis=0)  # (n, M)
    return n - not_first.sum(axis=0)


def biconnected_bl(adj_bl: np.ndarray, alive_bl: np.ndarray | None = None) -> np.ndarray:
    """Whether each batch-last graph (n, n, M) is biconnected, shape (M,); with ``alive_bl``, its alive nodes.

    Biconnected means connected with no articulation point: removing any one node leaves the
    rest connected (for n = 2: the single edge is present; a single node is not biconnected,
    as in networkx). Below :data:`SPARSE_MIN_N` nodes all n single-node removals of all M graphs
    are tested as one batch; from there on, Tarjan's depth-first search runs on each graph.
    """
    n, _, m = adj_bl.shape
    adj_bl = _restrict(adj_bl, alive_bl)
    if m <= _BITS_MAX_M:
        return np.array(
            [_biconnected_one(adj_bl[:, :, k], None if alive_bl is None else alive_bl[:, k]) for k in range(m)], dtype=bool
        )
    if n < 2:
        return np.zeros(m, dtype=bool)
    if n >= SPARSE_MIN_N:
        alive_or_all = np.ones((n, m), dtype=bool) if alive_bl is None else alive_bl
        return np.array([_biconnected_dfs(adj_bl[:, :, k], alive_or_all[:, k]) for k in range(m)], dtype=bool)
    keep = ~np.eye(n, dtype=bool)  # keep[v, i]: node i survives the removal of v
    # (n, n, v, M): the graph without node v, as graph number (v, M) of the batch.
    removed = adj_bl[:, :, None, :] & keep.T[:, None, :, None] & keep.T[None, :, :, None]
    removed = removed.reshape(n, n, n * m)
    alive = np.ones((n, m), dtype=bool) if alive_bl is None else alive_bl
    # Search from the first alive node other than v; the nodes that are not alive count as reached.
    candidates = alive[:, None, :] & keep[:, :, None]  # (node, v, M)
    seeds = np.zeros((n, n, m), dtype=bool)
    v_index, m_index = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    seeds[candidates.argmax(axis=0), v_index, m_index] = candidates.any(axis=0)
    reached = (seeds | ~alive[:, None, :]).reshape(n, n * m)
    for _ in range(n - 2):
        grown = np.logical_or.reduce(removed & reached[None, :, :], axis=1)
        grown |= reached
        if np.array_equal(grown, reached):
            break
        reached = grown
    # The removed node counts as reached; every other node must be.
    reached = reached.reshape(n, n, m) | ~keep.T[:, :, None]
    return connected_bl(adj_bl, alive_bl) & reached.all(axis=(0, 1)) & (alive.sum(axis=0) >= 2)


def _biconnected_dfs(adj: np.ndarray, alive: np.ndarray) -> bool:
    """
    Whether one graph (n, n) is biconnected on its alive nodes: Tarjan's depth-first search for articulation points,
    in time linear in the links (a connected graph of >= 2 nodes with no articulation point; 2 linked nodes are).
    """
    nodes = np.flatnonzero(alive)
    if nodes.size < 2:
        return False
    rows, cols = np.nonzero(adj)
    neighbours = np.split(cols, np.searchsorted(rows, np.arange(1, adj.shape[0])))
    root = int(nodes[0])
    discovered = [-1] * adj.shape[0]
    low = [0] * adj.shape[0]
    discovered[root] = 0
    clock, root_children = 1, 0
    stack = [(root, -1, iter(neighbours[root].tolist()))]
    while stack:
        v, parent, pending = stack[-1]
        for w in pending:
            if discovered[w] < 0:
                discovered[w] = low[w] = clock
                clock += 1
                stack.append((w, v, iter(neighbours[w].tolist())))
                break
            if w != parent and discovered[w] < low[v]:
                low[v] = discovered[w]
        else:
            stack.pop()
            if stack:
                u = stack[-1][0]
                low[u] = min(low[u], low[v])
                if u == root:
                    root_children += 1
                elif low[v] >= discovered[u]:
                    return False  # u is an articulation point
    return clock == nodes.size and root_children < 2


def algebraic_connectivity_bl(adj_bl: np.ndarray, alive_bl: np.ndarray | None = None) -> np.ndarray:
    """Second-smallest eigenvalue of the graph Laplacian of each graph (n, n, M), shape (M,); with ``alive_bl``, of
    the graph of its alive nodes.

    It is > 0 iff the graph is connected; 0.0 for a single node. A node that is not alive is isolated and adds one
    zero to the Laplacian's eigenvalues, so the alive graph's value is eigenvalue number (dead nodes + 1).
    """
    n, _, m = adj_bl.shape
    adj_bl = _restrict(adj_bl, alive_bl)
    if n < 2:
        return np.zeros(m)
    a = adj_bl.transpose(2, 0, 1).astype(np.float64)  # (M, n, n)
    laplacian = -a
    laplacian[:, np.arange(n), np.arange(n)] = a.sum(axis=-1)
    eigenvalues = np.linalg.eigvalsh(laplacian)  # (M, n), ascending
    if alive_bl is None:
        return eigenvalues[:, 1]
    dead = n - alive_bl.sum(axis=0)
    value = np.take_along_axis(eigenvalues, np.minimum(dead + 1, n - 1)[:, None], axis=1)[:, 0]
    return np.where(n - dead >= 2, value, 0.0)


_components_memo: dict[bytes, int] = {}
_biconnected_memo: dict[tuple[bytes, bytes | None], bool] = {}


def _remembered(memo: dict, key: object, compute: Callable[[], object]) -> Any:
    """``memo[key]``, computed and kept where it is missing (the memo starts afresh once it holds ``_MEMO_SIZE``)."""
    value = memo.get(key)
    if value is None:
        value = compute()
        if len(memo) >= _MEMO_SIZE:
            memo.clear()
        memo[key] = value
    return value


def _n_components_one(adj: np.ndarray) -> int:
    """:func:`n_components_bits` of one graph (n, n), kept for the graphs seen last."""
    if adj.shape[0] > _MEMO_MAX_N or adj.dtype != np.bool_:
        return n_components_bits(bit_rows(adj))
    return _remembered(_components_memo, adj.tobytes(), lambda: n_components_bits(bit_rows(adj)))


def _biconnected_one(adj: np.ndarray, alive: np.ndarray | None) -> bool:
    """:func:`biconnected_bits` of one graph (n, n) on its alive nodes (n,), kept for the graphs seen last."""

    def compute() -> bool:
        return biconnected_bits(bit_rows(adj), None if alive is None else bit_rows(alive[None, :])[0])

    if adj.shape[0] > _MEMO_MAX_N or adj.dtype != np.bool_ or (alive is not None and alive.dtype != np.bool_):
        return compute()
    return _remembered(_biconnected_memo, (adj.tobytes(), None if alive is None else alive.tobytes()), compute)


def bit_rows(matrix: np.ndarray) -> list[int]:
    """Rows of one boolean matrix (n, m) as Python ints: bit j of row i is entry (i, j)."""
    n, m = matrix.shape
    width = -(-m // 8)  # bytes per row
    # Rows of whole bytes pack as one flat stream, which is faster than packing along axis 1.
    data = np.packbits(matrix, axis=None if m % 8 == 0 else 1, bitorder="little").tobytes()
    if width == 1:
        return list(data)
    return [int.from_bytes(data[i * width : (i + 1) * width], "little") for i in range(n)]


def _reached_bits(rows: Sequence[int], start: int, allowed: int) -> int:
    """Nodes reachable from the node set ``start`` through nodes of ``allowed`` (bit sets of :func:`bit_rows`)."""
    reached = todo = start
    while todo:
        node = todo & -todo
        todo ^= node
        grown = rows[node.bit_length() - 1] & allowed & ~reached
        reached |= grown
        todo |= grown
    return reached


def n_components_bits(rows: Sequence[int]) -> int:
    """Number of connected components of one graph given by its :func:`bit_rows` (self-loops allowed)."""
    everyone = remaining = (1 << len(rows)) - 1
    count = 0
    while remaining:
        remaining &= ~_reached_bits(rows, remaining & -remaining, everyone)  # the lowest remaining node's component
        count += 1
    return count


def biconnected_bits(rows: Sequence[int], alive: int | None = None) -> bool:
    """Whether one graph given by its :func:`bit_rows` is biconnected, as :func:`biconnected_bl` decides.

    :param alive: the bit set of the nodes that count (links of the others must be absent); None: every node
    """
    everyone = (1 << len(rows)) - 1 if alive is None else alive
    if everyone.bit_count() < 2:
        return False
    if _reached_bits(rows, everyone & -everyone, everyone) != everyone:
        return False
    todo = everyone
    while todo:
        v = todo & -todo
        todo ^= v
        others = everyone & ~v
        if _reached_bits(rows, others & -others, others) != others:
            return False
    return True


def _batched(fn, adjacency: np.ndarray) -> np.ndarray:
    adj_bl, lead = _to_batch_last(adjacency)
    return fn(adj_bl).reshape(lead)


def is_connected(adjacency: np.ndarray) -> np.ndarray:
    """Whether each graph is connected (every entry of P(A) non-zero), shape (...)."""
    return _batched(connected_bl, adjacency)


def n_components(adjacency: np.ndarray) -> np.ndarray:
    """Number of connected components of each graph, shape (...)."""
    return _batched(n_components_bl, adjacency)


def is_biconnected(adjacency: np.ndarray) -> np.ndarray:
    """Whether each graph is biconnected (two node-disjoint paths between every pair), shape (...)."""
    return _batched(biconnected_bl, adjacency)


def algebraic_connectivity(adjacency: np.ndarray) -> np.ndarray:
    """Algebraic connectivity (Fiedler value) of each graph, shape (...)."""
    return _batched(algebraic_connectivity_bl, adjacency)

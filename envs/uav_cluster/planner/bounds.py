"""The planner's lower bounds on the steps to connect, and the spanning trees it starts from."""

from __future__ import annotations

from itertools import product
from typing import Literal

import numpy as np

Norm = Literal["l2", "l1"]

#: Slack in metres taken off the link range and the cube for continuous plans, so that float32
#: actions and the solver's tolerance never decide a link that the plan needs.
CONTINUOUS_SLACK = 1e-3

#: Relative tolerance in turning a plan's time into whole steps.
_STEP_TOLERANCE = 1e-9

_SIGNS = np.array(list(product((-1.0, 1.0), repeat=3)))  # (8, 3): the facets of the L1 ball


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

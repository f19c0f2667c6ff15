"""Graph functions against networkx on random graphs, and batching."""

import networkx as nx
import numpy as np
import pytest

from uav_cluster import graph


def _random_graphs(rng: np.random.Generator, n: int, count: int, p: float) -> np.ndarray:
    upper = np.triu(rng.random((count, n, n)) < p, 1)
    return upper | upper.transpose(0, 2, 1)


@pytest.mark.parametrize("n", range(1, 41))
def test_graph_functions_match_networkx(n: int) -> None:
    rng = np.random.default_rng(n)
    # Edge probabilities around the connectivity threshold ln(n)/n give both outcomes often.
    probabilities = np.clip(np.array([0.5, 1.0, 1.5, 2.5]) * np.log(max(n, 2)) / max(n, 2), 0.02, 0.95)
    adj = np.concatenate([_random_graphs(rng, n, 25, p) for p in probabilities])  # 100 graphs per n
    connected = graph.is_connected(adj)
    components = graph.n_components(adj)
    biconnected = graph.is_biconnected(adj)
    algebraic = graph.algebraic_connectivity(adj)
    mismatches = 0
    for k, a in enumerate(adj):
        g = nx.from_numpy_array(a.astype(int))
        expected_connected = nx.is_connected(g)
        mismatches += connected[k] != expected_connected
        mismatches += components[k] != nx.number_connected_components(g)
        mismatches += biconnected[k] != nx.is_biconnected(g)
        if n >= 2:
            expected_fiedler = nx.algebraic_connectivity(g, method="tracemin_lu") if expected_connected else 0.0
            mismatches += not np.isclose(algebraic[k], expected_fiedler, atol=1e-6)
    assert mismatches == 0
    # Both outcomes occur, so the comparison above is not vacuous (except for trivial sizes).
    if n >= 4:
        assert 0 < connected.sum() < len(adj)


def test_closure_is_p_of_a() -> None:
    """The closure is non-zero exactly where P(A) = I + A + ... + A^(n-1) is (section 3.3)."""
    rng = np.random.default_rng(0)
    for n in (3, 8, 20):
        adj = _random_graphs(rng, n, 30, 2.0 / n)
        a = adj.astype(np.float64)
        p_of_a = np.broadcast_to(np.eye(n), a.shape).copy()
        power = p_of_a.copy()
        for _ in range(n - 1):
            power = np.minimum(power @ a, 1.0)
            p_of_a += power
        closure = graph.closure_bl(np.ascontiguousarray(adj.transpose(1, 2, 0))).transpose(2, 0, 1)
        np.testing.assert_array_equal(closure, p_of_a > 0)


def test_small_and_large_batches_agree() -> None:
    rng = np.random.default_rng(3)
    adj = _random_graphs(rng, 8, 64, 0.3)
    batch_last = np.ascontiguousarray(adj.transpose(1, 2, 0))
    together = graph.closure_bl(batch_last)  # broadcasting path
    one_by_one = np.concatenate([graph.closure_bl(batch_last[:, :, k : k + 1]) for k in range(64)], axis=-1)  # matmul path
    np.testing.assert_array_equal(together, one_by_one)


def test_adjacency_eq_11() -> None:
    positions = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [30.0, 30.0, 0.0], [0.0, 0.0, 30.0001]])
    adj = graph.adjacency(positions, 30.0)
    expected = np.array([[0, 1, 0, 0], [1, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 0]], dtype=bool)
    np.testing.assert_array_equal(adj, expected)  # d <= d_max links, exactly at range included
    assert graph.is_connected(adj) == np.False_
    assert graph.n_components(adj) == 2


def test_leading_dimensions_are_kept() -> None:
    rng = np.random.default_rng(0)
    positions = rng.uniform(-20, 20, size=(2, 3, 5, 3))
    adj = graph.adjacency(positions, 25.0)
    assert adj.shape == (2, 3, 5, 5)
    assert graph.is_connected(adj).shape == (2, 3)
    np.testing.assert_array_equal(graph.is_connected(adj)[1, 2], graph.is_connected(adj[1, 2]))


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="adjacency"):
        graph.is_connected(np.zeros((3, 4), dtype=bool))
    with pytest.raises(ValueError, match="positions"):
        graph.adjacency(np.zeros((4, 2)), 1.0)


def test_bit_set_searches_match_the_batched_functions() -> None:
    rng = np.random.default_rng(0)
    for n in (2, 3, 8, 11, 17):
        for density in (0.05, 0.2, 0.5):
            upper = np.triu(rng.random((n, n)) < density, 1)
            adj = upper | upper.T
            rows = graph.bit_rows(adj | np.eye(n, dtype=bool))
            assert graph.n_components_bits(rows) == int(graph.n_components(adj))
            assert graph.biconnected_bits(rows) == bool(graph.is_biconnected(adj))

"""Large swarms: the graph kept per pair and searched sparsely decides exactly as eq. (11) and the full matrices do."""

from __future__ import annotations

import numpy as np
import pytest

from uav_cluster import ClusterConfig, ClusterSim, graph

N = 24  # above graph.SPARSE_MIN_N: the pair graph and the sparse searches


@pytest.mark.parametrize("m", [3, 40])  # fewer graphs than the row loop's threshold, and more
def test_pair_distances_are_the_full_matrix_bit_for_bit(m: int) -> None:
    positions = np.random.default_rng(m).uniform(-50.0, 50.0, size=(3, N, m))
    rows, cols = graph.pairs(N)
    full = graph.squared_distances_bl(positions)
    pairs = graph.pair_squared_distances_bl(positions)
    assert pairs.shape == (N * (N - 1) // 2, m)
    assert pairs.tobytes() == np.ascontiguousarray(full[rows, cols]).tobytes()


def test_components_of_pairs_match_the_adjacency() -> None:
    rng = np.random.default_rng(1)
    positions = rng.uniform(-30.0, 30.0, size=(3, N, 50))
    links = graph.pair_squared_distances_bl(positions) <= 30.0 * 30.0
    adjacency = graph.adjacency_bl(positions, 30.0)
    np.testing.assert_array_equal(graph.pairs_to_adjacency(links, N), adjacency)
    components = graph.n_components_pairs(links, N)
    np.testing.assert_array_equal(components, graph.n_components_bl(adjacency))
    assert components.min() == 1 < components.max()  # both outcomes occur


@pytest.mark.parametrize(("start", "linked"), [(0.0, True), (2 * np.spacing(30.0), False)])
def test_links_at_the_range_decide_as_eq_11(start: float, linked: bool) -> None:
    # Two chains of 12 UAVs 1 m apart, x = -41 .. -30 and start .. start + 11: the gap is exactly the range, or 2 ulps
    # more (both differences are exact in floating point).
    x = np.concatenate([np.arange(-41.0, -29.0), start + np.arange(12.0)])
    positions = np.zeros((1, N, 3))
    positions[0, :, 0] = x
    sim = ClusterSim(ClusterConfig(n_uavs=N, action_mode="cartesian"), 1)
    assert sim._pair_graph
    sim.set_positions(positions)
    result = sim.step(np.zeros((1, N, 3)))
    assert bool(result.connected[0]) is linked
    assert result.n_components[0] == (1 if linked else 2)
    assert bool(graph.is_connected(graph.adjacency(sim.positions[0], 30.0))) is linked


@pytest.mark.parametrize("action_mode", ["discrete", "cartesian"])
def test_the_pair_graph_steps_as_the_full_graph(action_mode: str) -> None:
    # Neighbour sensing needs the full links, so that simulator keeps them; its dynamics are the same task's.
    task = ClusterConfig(n_uavs=N, cube_size=70.0, action_mode=action_mode, boundary="fail")
    plain, full = ClusterSim(task, 6), ClusterSim(task.replace(observation="neighbours"), 6)
    assert plain._pair_graph and not full._pair_graph
    rng = np.random.default_rng(5)
    np.testing.assert_array_equal(plain.reset(seed=3), full.reset(seed=3)[:, :, :3])
    ends = metrics = 0
    for t in range(300):
        actions = rng.integers(0, 6, (6, N)) if action_mode == "discrete" else rng.uniform(-1, 1, (6, N, 3))
        compute = t % 7 == 0
        a, b = plain.step(actions, compute_metrics=compute), full.step(actions, compute_metrics=compute)
        for field in ("local_rewards", "global_reward", "terminated", "truncated", "success", "connected", "n_components"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
        np.testing.assert_array_equal(a.metrics_computed, b.metrics_computed)
        np.testing.assert_array_equal(a.biconnected, b.biconnected)
        np.testing.assert_allclose(a.algebraic_connectivity, b.algebraic_connectivity, rtol=1e-12, atol=1e-12)
        done = np.flatnonzero(a.terminated | a.truncated)
        ends += done.size
        metrics += int(a.metrics_computed.sum())
        if done.size:
            np.testing.assert_array_equal(plain.reset(indices=done), full.reset(indices=done)[:, :, :3])
    assert ends > 0 and metrics > ends


def test_a_cube_whose_starts_are_almost_always_connected_is_refused_with_advice() -> None:
    with pytest.raises(ValueError, match=r"ClusterConfig.cube_size 60.0 m is too small .* use cube_size >= \d+ m") as refused:
        ClusterSim(ClusterConfig(n_uavs=64, cube_size=60.0))
    advised = float(str(refused.value).rsplit("cube_size >= ", 1)[1].split(" m")[0])
    ClusterSim(ClusterConfig(n_uavs=64, cube_size=advised)).reset(seed=0)  # the advice works
    # The dense benchmark row (83% of starts connected) is allowed and resets
    sim = ClusterSim(ClusterConfig(n_uavs=128, cube_size=100.0), 4)
    sim.reset(seed=0)
    assert not graph.is_connected(graph.adjacency(sim.positions, 30.0)).any()  # every start redrawn until not connected

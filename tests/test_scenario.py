"""Scenario hooks: a disturbance, a task or an observation plugs into the one step without editing it."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from uav_cluster import ClusterConfig, ClusterSim, UAVClusterEnv, graph
from uav_cluster.parallel_env import UAVClusterParallelEnv
from uav_cluster.scenario import (
    DISTURBANCES,
    ConnectOnce,
    Disturbance,
    LinkDropout,
    ObservationLayout,
    StepView,
    Task,
    TaskInputs,
    TaskOutcome,
)


class LoseUAV(Disturbance):
    """UAV ``index`` of every cluster is lost at the start of step ``at`` (counted from 1)."""

    def __init__(self, index: int, at: int) -> None:
        self.index, self.at = index, at

    def alive(self, view: StepView) -> np.ndarray:
        alive = np.ones_like(view.alive)
        alive[view.steps + 1 >= self.at, self.index] = False
        return alive


class DrawAtReset(Disturbance):
    """Draws one number per episode from the disturbance stream and takes no link down."""

    def __init__(self, num_clusters: int) -> None:
        self.draws = np.full(num_clusters, np.nan)

    def reset(self, indices: np.ndarray, generators, positions: np.ndarray) -> None:
        self.draws[indices] = [rng.random() for rng in generators]


class Hold(Task):
    """A task that runs to the horizon: success is the target met at the current step, no termination."""

    def __init__(self, config: ClusterConfig) -> None:
        self.paper = ConnectOnce(config)

    def outcome(self, step: TaskInputs) -> TaskOutcome:
        paper = self.paper.outcome(step)
        return TaskOutcome(paper.local_rewards, paper.global_reward, step.boundary_failure.copy(), paper.success)


def _line(n: int, gap: float) -> np.ndarray:
    p = np.zeros((n, 3))
    p[:, 1] = (np.arange(n) - (n - 1) / 2) * gap
    return p


def test_link_dropout_is_the_first_registered_disturbance() -> None:
    assert DISTURBANCES[0] is LinkDropout
    assert ClusterSim(ClusterConfig(), 2).scenario.disturbances == []
    (dropout,) = ClusterSim(ClusterConfig(link_dropout=0.25), 2).scenario.disturbances
    assert isinstance(dropout, LinkDropout) and dropout.probability == 0.25


def test_link_dropout_takes_links_down_at_its_rate() -> None:
    # Five UAVs 10 m apart on a line: 7 pairs in range; each is down in a step with probability 0.5.
    sim = ClusterSim(ClusterConfig(n_uavs=5, link_dropout=0.5, max_steps=1000), 1)
    sim.set_positions(_line(5, 10.0)[None])
    sim.seed(0)
    up = []
    for _ in range(400):
        view = sim._step_view()
        (mask,) = sim.scenario.disturbances[0].links_up(view)
        assert (mask == mask.T).all() and not mask.diagonal().any()
        up.append(mask[np.triu_indices(5, 1)])
    assert abs(np.mean(up) - 0.5) < 0.03


def test_a_lost_uav_is_in_no_edge_reward_target_or_observation() -> None:
    # UAVs 0-3 within range of each other, UAV 4 far away: connected once UAV 4 is lost at step 3.
    positions = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0], [45, 45, 45]], dtype=float)
    sim = ClusterSim(ClusterConfig(n_uavs=5, action_mode="cartesian", max_steps=50), 1)
    sim.scenario.disturbances.append(LoseUAV(index=4, at=3))
    sim.set_positions(positions[None])
    hover = np.zeros((1, 5, 3))
    toward = hover.copy()
    toward[0, 4] = -1.0  # UAV 4 tries to fly in
    for _ in range(2):
        r = sim.step(toward)
        assert not r.connected[0] and r.n_components[0] == 2 and r.local_rewards[0, 4] != 0.0
    before = sim.positions[0, 4]
    r = sim.step(toward)
    assert sim.alive[0].tolist() == [True, True, True, True, False]
    assert r.connected[0] and r.n_components[0] == 1 and r.success[0] and r.terminated[0]
    assert r.local_rewards[0, 4] == 0.0 and r.global_reward[0] == 100.0
    assert (r.observations[0, 4] == 0.0).all() and (r.observations[0, :4] != 0.0).any()
    np.testing.assert_array_equal(sim.positions[0, 4], before)  # a lost UAV no longer moves
    assert (sim.world_velocity_commands()[0, 4] == np.asarray(sim.config.navigator_velocity)).all()
    # The survivors' graph is complete (K4, lambda_2 = 4); the isolated lost UAV would make it 0
    assert r.algebraic_connectivity[0] == pytest.approx(4.0) and r.metrics_computed[0]


@pytest.mark.parametrize("b", [1, 6])
@pytest.mark.parametrize(("n", "density"), [(7, 0.45), (24, 0.12)])  # 24: the sparse search and Tarjan's DFS
def test_graph_of_the_alive_nodes_matches_networkx(b: int, n: int, density: float) -> None:
    rng = np.random.default_rng(3)
    for _ in range(30):
        adj = rng.random((b, n, n)) < density
        adj = np.triu(adj, 1)
        adj = adj | adj.transpose(0, 2, 1)
        alive = rng.random((b, n)) < 0.75
        adj_bl, alive_bl = np.ascontiguousarray(adj.transpose(1, 2, 0)), np.ascontiguousarray(alive.T)
        components = graph.n_components_bl(adj_bl, alive_bl)
        connected = graph.connected_bl(adj_bl, alive_bl)
        biconnected = graph.biconnected_bl(adj_bl, alive_bl)
        algebraic = graph.algebraic_connectivity_bl(adj_bl, alive_bl)
        for k in range(b):
            g = nx.from_numpy_array(adj[k].astype(int)).subgraph(np.flatnonzero(alive[k]))
            assert components[k] == nx.number_connected_components(g)
            assert connected[k] == (g.number_of_nodes() > 0 and nx.is_connected(g))
            assert biconnected[k] == (g.number_of_nodes() >= 2 and nx.is_biconnected(g))
            linked = g.number_of_nodes() >= 2 and nx.is_connected(g)
            expected = nx.algebraic_connectivity(g, method="tracemin_lu") if linked else 0
            assert algebraic[k] == pytest.approx(expected, abs=1e-9)


def test_disturbance_draws_leave_the_initial_positions_alone() -> None:
    plain = ClusterSim(ClusterConfig(), 3)
    disturbed = ClusterSim(ClusterConfig(), 3)
    disturbed.scenario.disturbances.append(DrawAtReset(3))
    for episode in range(3):
        np.testing.assert_array_equal(plain.reset(seed=10 * episode), disturbed.reset(seed=10 * episode))
    draws = disturbed.scenario.disturbances[0].draws.copy()
    # Reproducible, one independent stream per cluster, and the same for a cluster alone (B = 1)
    again = ClusterSim(ClusterConfig(), 3)
    again.scenario.disturbances.append(DrawAtReset(3))
    again.reset(seed=20)
    np.testing.assert_array_equal(again.scenario.disturbances[0].draws, draws)
    assert len(set(draws.tolist())) == 3
    alone = ClusterSim(ClusterConfig(), 1)
    alone.scenario.disturbances.append(DrawAtReset(1))
    alone.reset(seed=21)
    assert alone.scenario.disturbances[0].draws[0] == draws[1]


@pytest.mark.parametrize("face", [UAVClusterEnv, UAVClusterParallelEnv])
def test_faces_seed_the_disturbance_stream(face) -> None:
    draws = []
    for _ in range(2):
        env = face()
        env.sim.scenario.disturbances.append(DrawAtReset(1))
        env.reset(seed=5)
        draws.append(env.sim.scenario.disturbances[0].draws[0])
        env.reset()
        draws.append(env.sim.scenario.disturbances[0].draws[0])
    sim = ClusterSim(ClusterConfig(), 1)
    sim.scenario.disturbances.append(DrawAtReset(1))
    sim.reset(seed=5)
    assert draws[0] == draws[2] == sim.scenario.disturbances[0].draws[0] and draws[1] == draws[3] != draws[0]


def test_a_task_that_runs_to_the_horizon_needs_no_edit_to_the_step() -> None:
    sim = ClusterSim(ClusterConfig(n_uavs=3, max_steps=5, action_mode="cartesian"), 2)
    sim.scenario.task = Hold(sim.config)
    sim.set_positions(np.stack([_line(3, 10.0), _line(3, 40.0)]))
    for step in range(1, 6):
        r = sim.step(np.zeros((2, 3, 3)))
        assert r.success.tolist() == [True, False] and not r.terminated.any()
        assert r.truncated.tolist() == [step == 5] * 2
        assert r.global_reward.tolist() == [100.0, 0.0]


def test_observation_layout_is_published_and_splits() -> None:
    flat = ObservationLayout(own=3)
    assert flat.size == 3 and not flat.is_set
    for face in (ClusterSim(ClusterConfig(), 1), UAVClusterEnv(), UAVClusterParallelEnv()):
        assert face.observation_layout == flat
    layout = ObservationLayout(own=4, slots=2, slot_dim=3, mask=True)
    assert layout.size == 4 + 6 + 2 and layout.is_set
    obs = np.arange(2 * 12, dtype=np.float32).reshape(2, 12)
    own, slots, mask = layout.split(obs)
    assert own.shape == (2, 4) and slots.shape == (2, 2, 3) and mask is not None and mask.shape == (2, 2)
    np.testing.assert_array_equal(slots[1, 1], obs[1, 7:10])
    np.testing.assert_array_equal(mask[0], obs[0, 10:])
    with pytest.raises(ValueError, match="last axis of size 12"):
        layout.split(obs[:, :11])
    with pytest.raises(ValueError, match=r"ObservationLayout\.slot_dim"):
        ObservationLayout(own=3, slots=2)
    with pytest.raises(ValueError, match=r"ObservationLayout\.own"):
        ObservationLayout(own=-1)

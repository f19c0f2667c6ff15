"""The centralised planner: feasible formations, exact on tiny cases, discrete rounding, bounds, the privileged hook."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from uav_cluster import ClusterSim, FlyToNavigator, evaluate_cluster, make_config
from uav_cluster.evaluation import PrivilegedController
from uav_cluster.graph import adjacency, is_connected
from uav_cluster.gym_env import UAVClusterEnv
from uav_cluster.planner import (
    CONTINUOUS_SLACK,
    CentralPlanner,
    bottleneck_lower_bound,
    exhaustive_formation,
    goal_actions,
    minimum_spanning_tree_edges,
    moves_lower_bound,
    plan_episodes,
    round_to_lattice,
    solve_tree_formations,
    steps_ratio,
)

TEST_SEED = 1_000_000  # the test episodes of every results table


def _starts(n: int, episodes: int, seed: int, **config) -> np.ndarray:
    sim = ClusterSim(make_config(n_uavs=n, **config), episodes)
    sim.reset(seed=seed)
    return sim.positions


def _edge_lengths(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(E, n - 1) lengths of each episode's tree edges."""
    ends = [np.take_along_axis(points, edges[..., k : k + 1].repeat(3, axis=-1), axis=1) for k in (0, 1)]
    return np.linalg.norm(ends[0] - ends[1], axis=-1)


def test_minimum_spanning_tree_matches_networkx():
    rng = np.random.default_rng(3)
    points = rng.uniform(-50, 50, size=(20, 9, 3))
    edges = minimum_spanning_tree_edges(points)
    for p, tree in zip(points, edges):
        graph = nx.Graph()
        for i in range(len(p)):
            for j in range(i + 1, len(p)):
                graph.add_edge(i, j, weight=float(np.linalg.norm(p[i] - p[j])))
        expected = nx.minimum_spanning_tree(graph).size(weight="weight")
        assert np.linalg.norm(p[tree[:, 0]] - p[tree[:, 1]], axis=-1).sum() == pytest.approx(expected, rel=1e-12)
        assert nx.is_tree(nx.Graph([tuple(e) for e in tree.tolist()]))


@pytest.mark.parametrize("norm", ["l2", "l1"])
def test_tree_formations_are_feasible(norm):
    """Every UAV reaches its point within T, every tree edge is a link, every point is in the cube."""
    starts = _starts(8, 12, seed=11)
    trees = minimum_spanning_tree_edges(starts)
    solved = solve_tree_formations(starts, trees, speed=2.0, link_range=30.0, half_extent=50.0, norm=norm)
    offsets = solved.formations - starts
    reach = np.abs(offsets).sum(-1) if norm == "l1" else np.linalg.norm(offsets, axis=-1)
    assert np.all(reach <= 2.0 * solved.times[:, None] + 1e-9)
    assert np.all(_edge_lengths(solved.formations, trees) <= 30.0 + 1e-6)
    assert np.all(np.abs(solved.formations) <= 50.0)
    assert np.allclose(solved.times, solved.solver_times, atol=1e-5)
    # Optimal, not just feasible: no UAV could be slower without loss, so the longest reach sets T.
    assert np.allclose(reach.max(-1), 2.0 * solved.times)


def test_planned_formation_is_connected_and_reachable():
    cfg = make_config(action_mode="cartesian")
    starts = _starts(8, 20, seed=12)
    planned = plan_episodes(starts, cfg)
    chosen = planned.kind == "formation"
    assert chosen.mean() > 0.9
    goals = planned.goals[chosen]
    assert is_connected(adjacency(goals, cfg.link_range)).all()
    reach = np.linalg.norm(goals - starts[chosen], axis=-1).max(-1)
    assert np.all(reach <= cfg.v_max * planned.planned_time[chosen] + 1e-9)
    assert np.all(planned.guaranteed_steps[chosen] == np.maximum(1, np.ceil(planned.planned_time[chosen] / cfg.dt - 1e-9)))


def test_socp_matches_closed_form_for_two_uavs():
    """Two UAVs meet halfway: T = (|p1 - p2| - d) / (2 v)."""
    rng = np.random.default_rng(5)
    starts = rng.uniform(-40, 40, size=(10, 2, 3))
    trees = np.zeros((10, 1, 2), dtype=np.int64)
    trees[:, 0, 1] = 1
    solved = solve_tree_formations(starts, trees, speed=2.0, link_range=30.0, half_extent=50.0)
    expected = np.maximum(0.0, (np.linalg.norm(starts[:, 0] - starts[:, 1], axis=-1) - 30.0) / 4.0)
    np.testing.assert_allclose(solved.times, expected, atol=1e-6)


def _brute_force_three(p: np.ndarray, d: float, v: float) -> float:
    """Least time over the 3 trees of 3 UAVs (stars), by a grid search over the centre's point, zoomed in 12 times."""
    best = math.inf
    for centre in range(3):
        leaves = [k for k in range(3) if k != centre]
        middle, half = p[centre].copy(), 50.0
        for _ in range(12):
            axis = np.linspace(-half, half, 21)
            grid = middle + np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
            # The centre flies to q, each leaf straight towards q until it is within d.
            need = [np.linalg.norm(grid - p[centre], axis=-1)]
            need += [np.maximum(0.0, np.linalg.norm(grid - p[k], axis=-1) - d) for k in leaves]
            times = np.max(need, axis=0) / v
            middle, half = grid[times.argmin()], half / 4.0
        best = min(best, float(times.min()))
    return best


def test_planner_matches_brute_force_for_three_uavs():
    """For n = 3 the candidate trees are every tree, so the planner's T is the optimum."""
    cfg = make_config(n_uavs=3, action_mode="cartesian")
    rng = np.random.default_rng(8)
    starts = rng.uniform(-30, 30, size=(6, 3, 3))  # far from the walls, which then do not bind
    starts = starts[~is_connected(adjacency(starts, cfg.link_range))]
    planned = plan_episodes(starts, cfg)
    for p, time in zip(starts, planned.planned_time):
        assert time == pytest.approx(_brute_force_three(p, cfg.link_range - CONTINUOUS_SLACK, cfg.v_max), abs=1e-4)


def test_planner_reaches_the_exhaustive_optimum_at_n5():
    cfg = make_config(n_uavs=5, action_mode="cartesian")
    starts = _starts(5, 6, seed=21)
    planned = plan_episodes(starts, cfg)
    tight = cfg.replace(comm_range=cfg.link_range - CONTINUOUS_SLACK, cube_size=cfg.cube_size - 2 * CONTINUOUS_SLACK)
    for k, p in enumerate(starts):
        optimum, formation = exhaustive_formation(p, tight)
        assert is_connected(adjacency(formation, tight.link_range + 1e-6))
        assert planned.planned_time[k] >= optimum - 1e-6
        assert planned.planned_time[k] == pytest.approx(optimum, rel=1e-6)
        assert bottleneck_lower_bound(p, cfg.link_range, cfg.v_max) <= optimum + 1e-9


def test_rounded_discrete_plan_connects_by_its_guaranteed_step():
    """Plan with the L1 ball, links d - 2 v dt and the cube less v dt; the rounded moves connect by step K."""
    cfg = make_config(boundary="fail")
    v, dt, d, h = cfg.v_max, cfg.dt, cfg.link_range, cfg.half_extent
    step = v * dt
    starts = _starts(8, 40, seed=31)
    trees = minimum_spanning_tree_edges(starts)
    solved = solve_tree_formations(starts, trees, v, d - 2 * step, h - step, norm="l1")
    z, k = round_to_lattice(starts, solved.formations, step)
    lattice = starts + step * z
    assert np.all(np.abs(z).sum(-1) <= k[:, None])
    assert np.all((k[:, None] - np.abs(z).sum(-1)) % 2 == 0)  # parity: each UAV is on its point at step K
    assert np.all(np.linalg.norm(lattice - solved.formations, axis=-1) <= step + 1e-9)
    assert np.all(_edge_lengths(lattice, trees) <= d + 1e-9)
    assert np.all(k <= np.floor(solved.times / dt + 1.5))
    # Fly the moves: connected by step K at the latest, never at a wall.
    sim = ClusterSim(cfg, len(starts))
    sim.set_positions(starts)
    connected_at = np.full(len(starts), -1)
    for t in range(1, int(k.max()) + 1):
        result = sim.step(goal_actions(sim.positions, lattice, cfg))
        assert not result.exceeded.any()
        newly = (connected_at < 0) & result.connected
        connected_at[newly] = t
        done = result.terminated | result.truncated
        if done.any():
            sim.set_positions(sim.positions[done], np.flatnonzero(done))
    assert np.all((connected_at > 0) & (connected_at <= k))


@pytest.mark.parametrize("action_mode", ["discrete", "cartesian", "polar"])
def test_planner_never_slower_than_fly_to_navigator(action_mode):
    """On every test episode; what evaluate_cluster flies is what the planner verified."""
    n_episodes = 60
    env = UAVClusterEnv(action_mode=action_mode)
    fly_to = FlyToNavigator(env.action_space, action_mode=None if action_mode == "discrete" else action_mode)
    scripted = evaluate_cluster(fly_to, n_episodes, seed=TEST_SEED, action_mode=action_mode)
    planner = CentralPlanner()
    planned = evaluate_cluster(planner, n_episodes, seed=TEST_SEED, action_mode=action_mode)
    assert planned.success.all() and scripted.success.all()
    assert np.all(planned.steps <= scripted.steps)
    assert planned.mean_steps_to_connect < 0.8 * scripted.mean_steps_to_connect
    (history,) = planner.history
    np.testing.assert_array_equal(planned.steps, history.steps)
    np.testing.assert_array_equal(scripted.steps, history.fly_to_steps)
    assert np.all(history.lower_bound_steps <= planned.steps)
    assert np.all(history.relaxed_steps <= history.guaranteed_steps)
    assert np.all(history.steps <= history.guaranteed_steps)
    assert planned.exceed_rate == 0.0


def test_lower_bound_never_exceeds_achieved_steps():
    """The bottleneck bound holds for any policy: the planner, the script and random moves."""
    cfg = make_config()
    starts = _starts(8, 30, seed=41)
    planned = plan_episodes(starts, cfg)
    assert np.all(planned.lower_bound_steps <= planned.steps)
    assert np.all(planned.lower_bound_steps <= planned.fly_to_steps)
    # FlyToNavigator with every other move random connects no earlier than the bound either.
    rng = np.random.default_rng(0)
    sim = ClusterSim(cfg.replace(boundary="rebound"), len(starts))
    fly_to = FlyToNavigator(UAVClusterEnv().action_space)
    obs = sim.set_positions(starts)
    first = np.full(len(starts), -1)
    for t in range(1, 201):
        moves, _ = fly_to.predict(obs)
        noisy = np.where(rng.random(moves.shape) < 0.5, rng.integers(0, 6, size=moves.shape), moves)
        result = sim.step(noisy)
        obs = result.observations
        first[(first < 0) & result.connected] = t
        done = result.terminated | result.truncated
        if done.any():
            obs = sim.set_positions(sim.positions[done], np.flatnonzero(done))
    assert (first > 0).sum() >= 20
    assert np.all(planned.lower_bound_steps[first > 0] <= first[first > 0])


def test_moves_bound_counts_the_l1_length_of_a_gap():
    """Along an axis the moves bound is the Euclidean one; across a diagonal the six moves need sqrt(3) times longer."""
    axis = np.array([[[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]]])
    assert moves_lower_bound(axis, 30.0, 2.0)[0] == 5  # (50 - 30) / (2 * 2)
    side = 60.0 / math.sqrt(3.0)  # a 60 m diagonal gap: the closest point of the 30 m ball to 0 in L1 is the diagonal
    diagonal = np.array([[[0.0, 0.0, 0.0], [side, side, side]]])
    assert bottleneck_lower_bound(diagonal, 30.0, 2.0)[0] == pytest.approx(7.5)
    assert moves_lower_bound(diagonal, 30.0, 2.0)[0] == math.ceil(math.sqrt(3.0) * 30.0 / 4.0)  # 13 moves, not 8
    starts = _starts(8, 50, seed=51)
    euclidean = np.maximum(1, np.ceil(bottleneck_lower_bound(starts, 30.0, 2.0) - 1e-9))
    assert np.all(moves_lower_bound(starts, 30.0, 2.0) >= euclidean)


def test_lower_bound_is_tight_for_two_uavs():
    p = np.array([[[0.0, 0.0, 0.0], [50.0, 0.0, 0.0]]])
    assert bottleneck_lower_bound(p, 30.0, 2.0)[0] == pytest.approx(5.0)


class _Scripted(PrivilegedController):
    """Flies at the navigator from the simulator's positions: FlyToNavigator through the privileged hook."""

    def __init__(self) -> None:
        self.begun: list[np.ndarray] = []

    def begin(self, sim, indices):
        self.begun.append(np.asarray(indices))

    def act(self, sim):
        return goal_actions(sim.positions, np.zeros_like(sim.positions), sim.config)


def test_privileged_hook_sees_the_simulator():
    controller = _Scripted()
    result = evaluate_cluster(controller, 10, seed=TEST_SEED, action_mode="cartesian", batch_size=4)
    assert [b.tolist() for b in controller.begun] == [[0, 1, 2, 3], [0, 1, 2, 3], [0, 1]]
    env = UAVClusterEnv(action_mode="cartesian")
    scripted = evaluate_cluster(FlyToNavigator(env.action_space, "cartesian"), 10, seed=TEST_SEED, action_mode="cartesian")
    np.testing.assert_array_equal(result.steps, scripted.steps)


def test_privileged_controller_refuses_predict():
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    with pytest.raises(TypeError, match="full state"):
        CentralPlanner().predict(np.zeros((8, 3)))
    with pytest.raises(TypeError, match="full state"):
        evaluate_policy(CentralPlanner(), Monitor(UAVClusterEnv()), n_eval_episodes=1)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("link_dropout", 0.1, "link_dropout must be 0"), ("connectivity", "biconnected", "connectivity must be 'connected'")],
)
def test_planner_refuses_what_it_cannot_guarantee(field, value, match):
    cfg = make_config(**{field: value})
    with pytest.raises(ValueError, match=match):
        plan_episodes(_starts(8, 2, seed=1), cfg)


def test_plan_refuses_wrong_shapes():
    with pytest.raises(ValueError, match="starts must have shape"):
        plan_episodes(np.zeros((2, 5, 3)), make_config())
    with pytest.raises(ValueError, match="exhaustive_formation enumerates"):
        exhaustive_formation(np.zeros((9, 3)), make_config(n_uavs=9))


def test_steps_ratio_uses_episodes_both_connect():
    method_steps = np.array([20, 30, 99, 10])
    method_success = np.array([True, True, False, True])
    planner_steps = np.array([10, 10, 10, -1])
    assert steps_ratio(method_steps, method_success, planner_steps) == pytest.approx(2.5)
    assert math.isnan(steps_ratio(method_steps, np.zeros(4, dtype=bool), planner_steps))

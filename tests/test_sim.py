"""ClusterSim: dynamics, boundary rules, termination, seeding, validation."""

import copy
import math
import pickle

import numpy as np
import pytest

from uav_cluster import ClusterConfig, ClusterSim, RadioModel
from uav_cluster.sim import DISCRETE_DIRECTIONS, ned_velocity_commands


def _sim(b: int = 1, **kwargs) -> ClusterSim:
    return ClusterSim(ClusterConfig(**kwargs), b)


def _spread(n: int) -> np.ndarray:
    """n UAVs on a line 40 m apart along y: no links."""
    p = np.zeros((n, 3))
    p[:, 1] = np.linspace(-40, 40, n) if n > 1 else 0
    p[:, 2] = np.arange(n) * 0.0
    return p


def test_reset_places_uavs_in_cube_disconnected() -> None:
    sim = _sim(64)
    obs = sim.reset(seed=0)
    assert obs.shape == (64, 8, 3) and obs.dtype == np.float32
    assert np.abs(obs).max() <= 1.0
    assert np.abs(sim.positions).max() <= 50.0
    result = sim.step(np.zeros((64, 8), dtype=np.int64))
    assert result.steps.tolist() == [1] * 64


def test_reset_redraws_connected_placements() -> None:
    # A 20 m cube with a 30 m range is connected at every draw: reset must refuse.
    with pytest.raises(ValueError, match="n_uavs=4"):
        _sim(1, n_uavs=4, cube_size=20.0).reset(seed=0)
    # A 60 m cube is often connected at the first draw; every accepted draw is disconnected.
    sim = _sim(200, n_uavs=3, cube_size=60.0)
    sim.reset(seed=1)
    from uav_cluster import graph

    assert not graph.is_connected(graph.adjacency(sim.positions, 30.0)).any()


def test_discrete_moves_and_integration() -> None:
    sim = _sim(1, n_uavs=6, dt=0.5)
    start = _spread(6)
    sim.set_positions(start[None])
    result = sim.step(np.arange(6)[None])
    np.testing.assert_allclose(sim.positions[0], start + DISCRETE_DIRECTIONS * 2.0 * 0.5)
    np.testing.assert_allclose(sim.velocities[0], DISCRETE_DIRECTIONS * 2.0)
    np.testing.assert_allclose(result.observations[0], (start + DISCRETE_DIRECTIONS) / 50.0, atol=1e-6)


@pytest.mark.parametrize("mode", ["polar", "cartesian"])
def test_continuous_speed_limit(mode: str) -> None:
    sim = _sim(1, n_uavs=4, action_mode=mode)
    sim.set_positions(_spread(4)[None])
    rng = np.random.default_rng(0)
    for _ in range(20):
        actions = rng.uniform(-1, 1, size=(1, 4, 3))
        speeds = np.linalg.norm(sim.decode_actions(actions), axis=-1)
        assert (speeds <= 2.0 + 1e-12).all()
    if mode == "polar":
        # v = 1 -> v_max; beta = 0, zeta = 0 -> +x; beta = 1 -> pi/2 -> up (-z).
        v = sim.decode_actions(np.array([[[1.0, 0.0, -1.0], [1.0, 1.0, 0.3], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]]))[0]
        np.testing.assert_allclose(v[0], [2.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(v[1], [0.0, 0.0, -2.0], atol=1e-12)
        np.testing.assert_allclose(v[2], 0.0, atol=1e-12)
        np.testing.assert_allclose(v[3], [-1.0, 0.0, 0.0], atol=1e-12)  # zeta = pi
    else:
        v = sim.decode_actions(np.array([[[1.0, 1.0, 1.0], [0.5, 0.0, 0.0], [0.0, -0.2, 0.0], [0.0, 0.0, 0.0]]]))[0]
        np.testing.assert_allclose(np.linalg.norm(v[0]), 2.0)
        np.testing.assert_allclose(v[1], [1.0, 0.0, 0.0])
        np.testing.assert_allclose(v[2], [0.0, -0.4, 0.0])


def test_rebound_reflects_and_punishes() -> None:
    sim = _sim(1, n_uavs=3)
    start = _spread(3)
    start[0] = [49.5, -40.0, 0.0]
    sim.set_positions(start[None])
    result = sim.step(np.array([[0, 0, 0]]))  # all +x
    np.testing.assert_allclose(sim.positions[0, 0], [48.5, -40.0, 0.0])  # 51.5 reflected
    assert result.exceeded[0].tolist() == [True, False, False]
    assert not result.terminated[0] and not result.boundary_failure[0]
    d = np.linalg.norm(sim.positions[0], axis=-1)
    d0 = np.linalg.norm(start, axis=-1)
    # Progress-weighted eq. (18): an approach earns exp(d / sigma2) times the fraction of v_max * dt flown inwards.
    expected_shaping = np.where(d < d0, np.exp(d / 100) * (d0 - d) / 2.0, -np.exp(d / 50)) * (d > 30)
    np.testing.assert_allclose(result.local_rewards[0], expected_shaping + np.array([-10.0, 0.0, 0.0]))
    assert result.global_reward[0] == 0.0


def test_fail_boundary_takes_precedence_over_connection() -> None:
    sim = _sim(1, n_uavs=3, boundary="fail")
    start = np.array([[49.0, 0.0, 0.0], [40.0, 0.0, 0.0], [40.0, 31.0, 0.0]])  # 3rd not linked yet
    sim.set_positions(start[None])
    result = sim.step(np.array([[0, 1, 3]]))  # UAV 0 hits the wall, UAV 2 joins
    assert result.connected[0]
    assert result.boundary_failure[0] and result.terminated[0] and not result.success[0]
    assert result.global_reward[0] == 0.0
    assert result.exceeded[0].tolist() == [True, False, False]
    np.testing.assert_allclose(sim.positions[0, 0], [50.0, 0.0, 0.0])  # stopped at the wall
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(np.array([[0, 0, 0]]))


def test_success_terminates_with_global_reward_and_metrics() -> None:
    sim = _sim(1, n_uavs=3)
    sim.set_positions(np.array([[[0.0, 0.0, 0.0], [25.0, 0.0, 0.0], [0.0, 31.0, 0.0]]]))
    result = sim.step(np.array([[0, 1, 3]]))
    assert result.success[0] and result.terminated[0] and not result.truncated[0]
    assert result.global_reward[0] == 100.0
    assert result.n_components[0] == 1
    assert result.metrics_computed[0] and result.algebraic_connectivity[0] > 0
    assert not result.biconnected[0]  # a path of 3 UAVs has an articulation point


def test_truncation_at_max_steps() -> None:
    sim = _sim(1, n_uavs=2, max_steps=3)
    sim.set_positions(np.array([[[0.0, -45.0, 0.0], [0.0, 45.0, 0.0]]]))
    for _t in range(3):
        result = sim.step(np.array([[0, 1]]))  # shuffle along x, never meet
    assert result.truncated[0] and not result.terminated[0] and result.steps[0] == 3


def test_biconnected_target() -> None:
    sim = _sim(1, n_uavs=3, connectivity="biconnected")
    sim.set_positions(np.array([[[0.0, 0.0, 0.0], [20.0, 0.0, 0.0], [0.0, -31.0, 0.0]]]))
    for _ in range(2):
        result = sim.step(np.array([[0, 1, 2]]))  # a path B - A - C: connected, not biconnected
        assert result.connected[0] and not result.success[0] and not result.terminated[0]
    result = sim.step(np.array([[0, 1, 2]]))  # B and C link: a triangle
    assert result.success[0] and result.biconnected[0] and result.global_reward[0] == 100.0


def test_link_dropout_removes_links() -> None:
    always = _sim(200, n_uavs=2, link_dropout=0.0)
    often = _sim(200, n_uavs=2, link_dropout=0.9)
    pair = np.tile(np.array([[[0.0, 0.0, 0.0], [0.0, 10.0, 0.0]]]), (200, 1, 1))
    for sim in (always, often):
        sim.seed(0)
        sim.set_positions(pair)
    linked_always = always.step(np.zeros((200, 2), dtype=np.int64)).connected
    linked_often = often.step(np.zeros((200, 2), dtype=np.int64)).connected
    assert linked_always.all()
    assert 0.03 < linked_often.mean() < 0.2  # about 1 - 0.9


def test_same_seed_same_trajectory_and_batch_equals_single() -> None:
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 6, size=(30, 4, 8))
    batch = _sim(4, link_dropout=0.2)
    batch.reset(seed=10)
    initial = batch.positions
    singles = [_sim(1, link_dropout=0.2) for _ in range(4)]
    for k, s in enumerate(singles):
        s.reset(seed=10 + k)
    np.testing.assert_array_equal(batch.positions, np.concatenate([s.positions for s in singles]))
    for t in range(30):
        if batch._needs_reset.any():
            break
        rb = batch.step(actions[t])
        for k, s in enumerate(singles):
            rs = s.step(actions[t, k : k + 1])
            np.testing.assert_array_equal(rb.observations[k], rs.observations[0])
            np.testing.assert_array_equal(rb.local_rewards[k], rs.local_rewards[0])
            assert rb.connected[k] == rs.connected[0]
    assert t > 5  # the comparison ran over several steps
    again = _sim(4, link_dropout=0.2)
    again.reset(seed=10)
    np.testing.assert_array_equal(again.positions, initial)
    different = _sim(4, link_dropout=0.2)
    different.reset(seed=11)
    assert not np.array_equal(different.positions, initial)


def test_world_positions_and_commands() -> None:
    cfg = ClusterConfig(n_uavs=2)
    sim = ClusterSim(cfg, 1)
    sim.set_positions(np.array([[[10.0, 0.0, 0.0], [0.0, 0.0, 0.0]]]))
    sim.step(np.array([[0, 4]]))  # +x, +z (down) of the cluster frame
    m = sim.world_to_cluster_matrix
    v_o = np.array(cfg.navigator_velocity)
    navigator = np.array(cfg.navigator_position) + v_o * 1.0
    np.testing.assert_allclose(sim.world_positions()[0], navigator + sim.positions[0] @ m)
    commands = sim.world_velocity_commands()[0]
    np.testing.assert_allclose(commands[0] - v_o, 2.0 * v_o / np.linalg.norm(v_o))  # along the navigator's velocity
    assert (commands[1] - v_o) @ np.array([0.0, 0.0, 1.0]) > 0  # +z of the cluster frame has a downward part


@pytest.mark.parametrize("mode", ["discrete", "polar", "cartesian"])
def test_ned_velocity_commands_match_the_simulator(mode: str) -> None:
    cfg = ClusterConfig(n_uavs=4, action_mode=mode)
    sim = ClusterSim(cfg, 2)
    sim.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 6, (2, 4)) if mode == "discrete" else rng.uniform(-1, 1, (2, 4, 3))
    sim.step(actions)
    np.testing.assert_allclose(sim.world_velocity_commands(), ned_velocity_commands(actions, cfg))
    # One UAV's action alone, as its control module sees it.
    np.testing.assert_allclose(ned_velocity_commands(actions[1, 2], cfg), sim.world_velocity_commands()[1, 2])


def test_radio_model_sets_range() -> None:
    radio = RadioModel()
    cfg = ClusterConfig(comm_range=radio)
    assert math.isclose(cfg.link_range, radio.max_range())
    assert cfg.l_max == cfg.link_range
    assert ClusterConfig(shaping_radius=20.0).l_max == 20.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_uavs", 1),
        ("n_uavs", 129),
        ("n_uavs", 8.0),
        ("cube_size", -1.0),
        ("v_max", 0.0),
        ("v_max", 60.0),
        ("dt", float("nan")),
        ("comm_range", 0.0),
        ("shaping_radius", -3.0),
        ("max_steps", 0),
        ("action_mode", "grid"),
        ("boundary", "wrap"),
        ("connectivity", "triconnected"),
        ("link_dropout", 1.0),
        ("sigma1", 0.0),
        ("sigma1", 200.0),
        ("r2", -1.0),
        ("r_c", 5.0),
        ("navigator_velocity", (0.0, 0.0, 0.0)),
        ("navigator_velocity", (0.0, 0.0, 3.0)),
        ("navigator_velocity", (1.0, 2.0)),
        ("navigator_position", (0.0, float("inf"), 0.0)),
        ("observation_units", "feet"),
        ("shaping", "linear"),
    ],
)
def test_invalid_config_is_refused_by_name(field: str, value) -> None:
    with pytest.raises(ValueError, match=field if field != "v_max" or value != 60.0 else "v_max"):
        ClusterConfig(**{field: value})


def test_farming_guard() -> None:
    cfg = ClusterConfig()
    assert cfg.sigma1 < cfg.sigma2
    # An approach from d to d - 2 followed by a retreat loses at any d > l_max for gamma >= break-even.
    gamma = cfg.farming_break_even_gamma
    for d in np.linspace(cfg.l_max + 2.0, cfg.max_distance, 50):
        gain = math.exp((d - 2.0) / cfg.sigma2)
        assert gain - gamma * math.exp(d / cfg.sigma1) <= 1e-12
    assert ClusterConfig(sigma1=70.0, sigma2=70.0).farming_break_even_gamma == 1.0
    with pytest.raises(TypeError, match="unknown"):
        cfg.replace(n_uav=3)


def test_bad_actions_are_refused() -> None:
    sim = _sim(2, n_uavs=3)
    sim.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        sim.step(np.zeros((2, 4), dtype=np.int64))
    with pytest.raises(ValueError, match="integers"):
        sim.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"\[0, 6\)"):
        sim.step(np.full((2, 3), 6))
    with pytest.raises(ValueError, match=r"\[0, 6\)"):
        sim.step(np.full((2, 3), -1))
    cont = _sim(1, n_uavs=3, action_mode="cartesian")
    cont.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        cont.step(np.full((1, 3, 3), np.nan))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        cont.step(np.full((1, 3, 3), 1.5))
    with pytest.raises(ValueError, match="floats"):
        cont.step(np.zeros((1, 3, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="num_clusters"):
        ClusterSim(ClusterConfig(), 0)


def _same(x, y) -> bool:
    x, y = np.asarray(x), np.asarray(y)
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


@pytest.mark.parametrize("mode", ["discrete", "polar", "cartesian"])
@pytest.mark.parametrize("boundary", ["rebound", "fail"])
@pytest.mark.parametrize("connectivity", ["connected", "biconnected"])
@pytest.mark.parametrize("dropout", [0.0, 0.3])
def test_one_cluster_equals_its_twin_in_a_batch(mode: str, boundary: str, connectivity: str, dropout: float) -> None:
    # The graph of one cluster is searched as bit sets, that of a batch of three with numpy: the same numbers.
    kwargs = {
        "n_uavs": 5,
        "cube_size": 60.0,
        "action_mode": mode,
        "boundary": boundary,
        "connectivity": connectivity,
        "link_dropout": dropout,
        "max_steps": 30,
        "r_c": 0.0 if dropout else -10.0,
    }
    one, batch = _sim(1, **kwargs), _sim(3, **kwargs)
    rng = np.random.default_rng(0)
    for episode in range(4):
        assert _same(one.reset(seed=episode), batch.reset(seed=[episode, 100 + episode, 200 + episode])[:1])
        for _ in range(30):
            if mode == "discrete":
                actions = rng.integers(0, 6, (3, 5))
            else:
                actions = rng.uniform(-1, 1, (3, 5, 3))
                actions[rng.random((3, 5, 3)) < 0.2] = -1.0
            metrics = bool(rng.random() < 0.2)
            r_one, r_batch = one.step(actions[:1], compute_metrics=metrics), batch.step(actions, compute_metrics=metrics)
            for field in r_one._fields:
                assert _same(getattr(r_one, field), getattr(r_batch, field)[:1]), field
            for view in ("positions", "velocities"):
                assert _same(getattr(one, view), getattr(batch, view)[:1]), view
            assert _same(one.world_positions(), batch.world_positions()[:1])
            assert _same(one.world_velocity_commands(), batch.world_velocity_commands()[:1])
            if (r_batch.terminated | r_batch.truncated).any():
                break


def test_step_single_equals_step() -> None:
    one, batch = _sim(1, n_uavs=6), _sim(1, n_uavs=6)
    one.reset(seed=4)
    batch.reset(seed=4)
    for action in np.random.default_rng(1).integers(0, 6, (40, 6)):
        step, result = one.step_single(action), batch.step(action[None])
        for field in result._fields:
            assert _same(getattr(step, field), getattr(result, field)[0]), field
        if step.terminated or step.truncated:
            break
    fresh = _sim(1, n_uavs=6)
    fresh.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(n_uavs,\) = \(6,\)"):
        fresh.step_single(np.zeros(5, dtype=np.int64))
    with pytest.raises(ValueError, match=r"\[0, 6\)"):
        fresh.step_single(np.full(6, 6))
    with pytest.raises(ValueError, match="num_clusters=2"):
        _sim(2).step_single(np.zeros(8, dtype=np.int64))


@pytest.mark.parametrize("copier", [lambda x: pickle.loads(pickle.dumps(x)), copy.deepcopy], ids=["pickle", "deepcopy"])
@pytest.mark.parametrize("b", [1, 3])
def test_copies_step_as_the_original(copier, b: int) -> None:
    # SuperSuit's concat_vec_envs and SubprocVecEnv copy envs: a copy made mid-episode goes on as the original does
    sim = _sim(b, max_steps=30)
    sim.reset(seed=4)
    rng = np.random.default_rng(0)
    sim.step(rng.integers(0, 6, (b, 8)))
    twin = copier(sim)
    for _ in range(40):
        action = rng.integers(0, 6, (b, 8))
        a, c = sim.step(action), twin.step(action)
        for field in a._fields:
            np.testing.assert_array_equal(getattr(a, field), getattr(c, field), err_msg=field)
        np.testing.assert_array_equal(sim.world_positions(), twin.world_positions())
        finished = a.terminated | a.truncated
        if finished.any():
            sim.reset(indices=np.flatnonzero(finished))  # each copy draws from its own copy of the generators
            twin.reset(indices=np.flatnonzero(finished))
    assert sim.positions is not twin.positions and not np.shares_memory(sim._pos, twin._pos)

"""The registered tasks: SINR links under jamming, UAV losses, neighbour sensing, separation, the hold task, energy,
validation, API conformance of every id, jammer solvability and the planner on the jamming task."""

from __future__ import annotations

import math
import warnings
from typing import Any

import gymnasium as gym
import networkx as nx
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import api_test, parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import uav_cluster
from uav_cluster import (
    TASKS,
    CentralPlanner,
    ClusterConfig,
    ClusterSim,
    FlyToNavigator,
    Jammer,
    ObservationLayout,
    RadioModel,
    UAVClusterEnv,
    UAVLoss,
    evaluate_cluster,
    graph,
    task_config,
)
from uav_cluster.formations import formation_geometry, lattice_offsets, rally_certificate
from uav_cluster.gym_env import action_space
from uav_cluster.scenario import INTERFERENCE_DB_MAX, JAMMER_DRAW_CHUNK, MAX_JAMMER_DRAWS
from uav_cluster.sim import disturbance_stream, ned_velocity_commands

HOLD_IDS = [env_id for env_id in TASKS if TASKS[env_id].get("task") == "hold"]
#: Losses early in the episode, so that the API checkers see agents leave in their first cycles.
EARLY_LOSSES = {"losses": 3, "loss_window": (1, 3)}


def _hover(sim: ClusterSim) -> np.ndarray:
    """Zero cartesian actions: every UAV keeps its place relative to the navigator."""
    return np.zeros(sim.action_shape)


def _expected_links(
    positions: np.ndarray, jammer: np.ndarray, power: float, radio: RadioModel
) -> tuple[np.ndarray, np.ndarray]:
    """
    Links of one cluster by the per-pair SINR (eq. 8-9 with the jammer's interference) at both ends, and a mask of the
    pairs whose SINR is within 1e-9 (relative) of the threshold at either end.
    """
    n = positions.shape[0]
    threshold = radio.snr_threshold_db
    interference = radio.interference_w(power, ((positions - jammer) ** 2).sum(axis=1))
    distance = np.sqrt(((positions[:, None] - positions[None]) ** 2).sum(axis=-1))
    up = np.zeros((n, n), dtype=bool)
    near = np.zeros((n, n), dtype=bool)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            at_i = float(radio.sinr_db(distance[i, j], interference[i]))
            at_j = float(radio.sinr_db(distance[i, j], interference[j]))
            up[i, j] = at_i >= threshold and at_j >= threshold
            near[i, j] = min(abs(at_i - threshold), abs(at_j - threshold)) <= 1e-9 * abs(threshold)
    return up, near


def _components(adjacency: np.ndarray, alive: np.ndarray | None = None) -> int:
    g = nx.from_numpy_array(adjacency.astype(int))
    if alive is not None:
        g = g.subgraph(np.flatnonzero(alive))
    return nx.number_connected_components(g)


# ----------------------------------------------------------------------------- radio and SINR links


def test_radio_ranges() -> None:
    assert RadioModel.with_range(30.0).max_range() == pytest.approx(30.0, abs=1e-12)
    assert RadioModel.with_range(30.0, tx_power_w=0.2).max_range() == pytest.approx(30.0, abs=1e-12)
    assert RadioModel().max_range() == pytest.approx(31.43, abs=0.01)
    assert task_config("UAVClusterJam-v0").link_range == pytest.approx(30.0, abs=1e-12)
    # With no interference the SINR is the SNR, and the jammed range is eq. 10's.
    radio = RadioModel.with_range(30.0)
    assert float(radio.jammed_range_sq(0.0)) == pytest.approx(900.0, rel=1e-12)
    assert float(radio.sinr_db(12.0, 0.0)) == pytest.approx(float(radio.snr_db(12.0)), rel=1e-12)


@pytest.mark.parametrize(
    "config",
    [
        task_config("UAVClusterJam-v0", action_mode="cartesian"),
        # The hold task never terminates on connection, so the same episode steps on while the jammer drifts.
        ClusterConfig(
            comm_range=RadioModel.with_range(30.0),
            jammer_power_w=0.04,
            action_mode="cartesian",
            observation="neighbours",
            task="hold",
        ),
    ],
    ids=["jam-task", "hold-config"],
)
def test_sinr_links_match_the_per_pair_sinr(config: ClusterConfig) -> None:
    b, n = 16, 8
    sim = ClusterSim(config, b)
    radio, power = config.radio, config.jammer_power_w
    rng = np.random.default_rng(0)
    steps = 3 if config.task == "hold" else 1
    counted = linked = 0
    for _ in range(6):
        sim.set_positions(rng.uniform(-20.0, 20.0, (b, n, 3)))
        jammer = sim.disturbance(Jammer)
        assert jammer is not None
        direction = rng.normal(size=(b, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        jammer.start[:] = direction * rng.uniform(30.0, 150.0, (b, 1))  # from links mostly down to mostly up
        for _ in range(steps):
            r = sim.step(_hover(sim))
            q = jammer.positions(sim.steps)  # where the jammer is at this step
            np.testing.assert_allclose(q[:, 0], jammer.start[:, 0] - sim.steps * jammer.speed * config.dt, rtol=1e-12)
            positions = sim.positions
            for k in range(b):
                links = sim._links[:, :, k]
                assert (links == links.T).all() and not links.diagonal().any()
                up, near = _expected_links(positions[k], q[k], power, radio)
                np.testing.assert_array_equal(links[~near], up[~near])
                counted += int((~near).sum())
                linked += int(up[~near].sum())
                if not near.any():
                    assert r.n_components[k] == _components(up)
                    assert r.connected[k] == (_components(up) == 1)
                # The interference feature: dB above the noise floor, saturated, / its maximum.
                interference = radio.interference_w(power, ((positions[k] - q[k]) ** 2).sum(axis=1))
                db = np.minimum(10.0 * np.log10(1.0 + interference / radio.noise_power_w), INTERFERENCE_DB_MAX)
                np.testing.assert_allclose(r.observations[k, :, 3], db / INTERFERENCE_DB_MAX, rtol=1e-5, atol=1e-6)
    # The layouts exercise both outcomes.
    assert 0.1 * counted < linked < 0.9 * counted


def test_jammer_only_takes_links_down() -> None:
    config = task_config("UAVClusterJam-v0", action_mode="cartesian")
    sim = ClusterSim(config, 8)
    rng = np.random.default_rng(1)
    sim.set_positions(rng.uniform(-20.0, 20.0, (8, 8, 3)))
    sim.disturbance(Jammer).start[:] = [60.0, 0.0, 0.0]
    sim.step(_hover(sim))
    plain = graph.adjacency(sim.positions, config.link_range)  # (B, n, n)
    links = sim._links.transpose(2, 0, 1)
    assert not (links & ~plain).any() and (plain & ~links).any()


def test_links_without_a_jammer_are_eq_11() -> None:
    rng = np.random.default_rng(2)
    positions = rng.uniform(-25.0, 25.0, (6, 8, 3))
    positions[0, 0], positions[0, 1] = [0.0, 0.0, 0.0], [30.0, 0.0, 0.0]  # exactly at the range: linked (d <= d_max)
    positions[0, 2] = [-30.0, 0.0, 1e-6]  # just beyond it from UAV 0
    config = ClusterConfig(comm_range=30.0, action_mode="cartesian", observation="neighbours", task="hold")
    sim = ClusterSim(config, 6)
    assert sim.disturbance(Jammer) is None
    sim.set_positions(positions)
    for _ in range(2):
        r = sim.step(_hover(sim))
        expected = graph.adjacency(sim.positions, 30.0)
        np.testing.assert_array_equal(sim._links.transpose(2, 0, 1), expected)
        assert expected[0, 0, 1] and not expected[0, 0, 2]
        assert r.n_components.tolist() == [_components(a) for a in expected]
        assert (sim.interference_db == 0.0).all() and (r.observations[:, :, 3] == 0.0).all()
    # A RadioModel range without a jammer: eq. 11 with its max_range().
    radio_config = config.replace(comm_range=RadioModel.with_range(30.0))
    radio_sim = ClusterSim(radio_config, 6)
    radio_sim.set_positions(positions)
    radio_sim.step(_hover(radio_sim))
    np.testing.assert_array_equal(radio_sim._links.transpose(2, 0, 1), graph.adjacency(positions, radio_config.link_range))


# ----------------------------------------------------------------------------- losses


def _loss_layouts() -> np.ndarray:
    """Cluster 0: a chain whose middle UAV 2 is its cut vertex. Cluster 1: a chain of UAVs 0-3, UAV 4 far away."""
    chain = np.array([[40.0, y, 0.0] for y in (-36.0, -18.0, 0.0, 18.0, 36.0)])
    split = np.array([[40.0, -27.0, 0.0], [40.0, -9.0, 0.0], [40.0, 9.0, 0.0], [40.0, 27.0, 0.0], [-40.0, 0.0, 0.0]])
    return np.stack([chain, split])


def test_a_lost_uav_is_in_no_edge_reward_target_or_neighbour_slot() -> None:
    config = ClusterConfig(
        n_uavs=5,
        action_mode="cartesian",
        task="hold",
        max_steps=10,
        losses=1,
        loss_window=(1, 10),
        r_hold=2.5,
        observation="neighbours",
        neighbour_slots=4,
    )
    sim = ClusterSim(config, 2)
    sim.set_positions(_loss_layouts())
    loss = sim.disturbance(UAVLoss)
    assert loss is not None
    loss.loss_steps[:] = UAVLoss.NEVER
    loss.loss_steps[0, 2] = 3
    loss.loss_steps[1, 4] = 3
    lost = [2, 4]
    actions = _hover(sim)
    actions[0, 2] = [0.0, 0.0, 1.0]  # the UAV to be lost moves (down) until its loss
    layout = sim.observation_layout
    for step in range(1, 6):
        before = sim.positions
        r = sim.step(actions)
        after = sim.positions
        for k, gone in enumerate(lost):
            own, slots, mask = layout.split(r.observations[k])
            assert mask is not None
            dead = step >= 3
            assert r.alive[k, gone] == (not dead) and r.alive[k].sum() == (4 if dead else 5)
            assert own[:, 4].tolist() == [0.0 if (dead and i == gone) else 1.0 for i in range(5)]
            if dead:
                assert r.local_rewards[k, gone] == 0.0
                assert (r.observations[k, gone] == 0.0).all()
                assert not sim._links[gone, :, k].any() and not sim._links[:, gone, k].any()
                np.testing.assert_array_equal(after[k, gone], before[k, gone])  # it no longer moves
                assert sim.distance_flown()[k, gone] == 0.0
            else:
                assert r.local_rewards[k, gone] != 0.0  # outside l_max: eq. (18) punishes or rewards it
            # Every present slot is a linked, alive neighbour, nearest first; the lost UAV is in none.
            for i in np.flatnonzero(r.alive[k]):
                neighbours = [j for j in range(5) if sim._links[i, j, k]]
                assert all(r.alive[k, j] for j in neighbours)
                neighbours.sort(key=lambda j: float(((after[k, j] - after[k, i]) ** 2).sum()))
                assert mask[i].sum() == len(neighbours)
                seen = slots[i, : len(neighbours)] * config.link_range
                np.testing.assert_allclose(seen, after[k, neighbours] - after[k, i], atol=1e-4)
                if dead:
                    assert not np.isclose(seen, after[k, gone] - after[k, i], atol=1e-3).all(axis=1).any()
        # Cluster 0: the cut vertex gone, two components. Cluster 1: the far UAV gone, the rest connected.
        assert r.n_components.tolist() == ([2, 1] if step >= 3 else [1, 2])
        assert r.target_met.tolist() == ([False, True] if step >= 3 else [True, False])
        assert r.global_reward.tolist() == ([0.0, 2.5] if step >= 3 else [2.5, 0.0])
        assert not r.terminated.any() and not r.truncated.any()


def test_loss_schedules_are_drawn_in_the_window() -> None:
    config = ClusterConfig(losses=3, loss_window=(5, 9), max_steps=20)
    sim = ClusterSim(config, 32)
    sim.reset(seed=0)
    loss_steps = sim.disturbance(UAVLoss).loss_steps
    finite = loss_steps != UAVLoss.NEVER
    assert (finite.sum(axis=1) == 3).all()
    assert loss_steps[finite].min() >= 5 and loss_steps[finite].max() <= 9
    assert len(np.unique(loss_steps[finite])) > 1


def test_seeded_disturbances_are_reproducible_and_batch_equals_single() -> None:
    config = task_config("UAVClusterJam-v0", losses=2, loss_window=(5, 50))
    for seed in (0, 11):
        batch = ClusterSim(config, 4)
        batch.reset(seed=seed)
        twin = ClusterSim(config, 4)
        twin.reset(seed=seed)
        np.testing.assert_array_equal(batch.disturbance(Jammer).start, twin.disturbance(Jammer).start)
        np.testing.assert_array_equal(batch.disturbance(UAVLoss).loss_steps, twin.disturbance(UAVLoss).loss_steps)
        for k in range(4):
            alone = ClusterSim(config, 1)
            alone.reset(seed=seed + k)
            np.testing.assert_array_equal(alone.positions[0], batch.positions[k])
            np.testing.assert_array_equal(alone.disturbance(Jammer).start[0], batch.disturbance(Jammer).start[k])
            np.testing.assert_array_equal(alone.disturbance(UAVLoss).loss_steps[0], batch.disturbance(UAVLoss).loss_steps[k])
            # The faces draw the same episode from the same seed.
            env = gym.make("UAVClusterJam-v0", losses=2, loss_window=(5, 50)).unwrapped
            env.reset(seed=seed + k)
            np.testing.assert_array_equal(env.sim.disturbance(Jammer).start[0], batch.disturbance(Jammer).start[k])
            np.testing.assert_array_equal(env.sim.disturbance(UAVLoss).loss_steps[0], batch.disturbance(UAVLoss).loss_steps[k])
        starts = batch.disturbance(Jammer).start
        assert len({tuple(s) for s in starts}) == 4  # one independent stream per cluster


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_same_seed_same_initial_positions_on_every_task(seed: int) -> None:
    reference = gym.make("UAVCluster-v0").unwrapped
    reference.reset(seed=seed)
    for env_id in TASKS:
        env = gym.make(env_id).unwrapped
        env.reset(seed=seed)
        np.testing.assert_array_equal(env.sim.positions, reference.sim.positions, err_msg=env_id)


# ----------------------------------------------------------------------------- neighbour sensing


#: Five UAVs along x with small offsets: pair (2, 4) is exactly 30 m apart (linked), (0, 3) is beyond the range.
SENSING = np.array([[-25.0, 1.0, 0.0], [-13.0, -2.0, 1.0], [0.0, 0.0, 0.0], [8.0, 3.0, -1.0], [30.0, 0.0, 0.0]])


@pytest.mark.parametrize("slots", [0, 2, 4, 6])
def test_neighbour_sensing_layout_and_slots(slots: int) -> None:
    env = UAVClusterEnv(n_uavs=5, action_mode="cartesian", observation="neighbours", neighbour_slots=slots, task="hold")
    layout = env.observation_layout
    assert layout == ObservationLayout(own=5, slots=slots, slot_dim=3, mask=True)
    assert env.observation_space.shape == (5, 5 + 4 * slots) == (5, layout.size)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5, 5 + 4 * slots) and env.observation_space.contains(obs)
    observed = [env.sim.set_positions(SENSING[None])[0]]
    observed.append(env.step(np.zeros((5, 3), dtype=np.float32))[0])
    h, link_range = env.config.half_extent, env.config.link_range
    squared = ((SENSING[:, None] - SENSING[None]) ** 2).sum(axis=-1)
    assert squared[2, 4] == 900.0
    for obs in observed:
        assert env.observation_space.contains(obs)
        own, slot_values, mask = layout.split(obs)
        assert mask is not None and slot_values.shape == (5, slots, 3)
        np.testing.assert_allclose(own[:, :3], SENSING / h, rtol=1e-6)
        assert (own[:, 3] == 0.0).all() and (own[:, 4] == 1.0).all()
        for i in range(5):
            linked = sorted((j for j in range(5) if j != i and squared[i, j] <= link_range**2), key=lambda j: squared[i, j])
            shown = linked[:slots]
            assert mask[i].tolist() == [1.0] * len(shown) + [0.0] * (slots - len(shown))
            np.testing.assert_allclose(slot_values[i, : len(shown)], (SENSING[shown] - SENSING[i]) / link_range, atol=1e-6)
            assert (slot_values[i, len(shown) :] == 0.0).all()  # padding
    _, slot_values, mask = layout.split(observed[0])
    if slots >= 4:  # UAV 2 hears everyone, UAV 0 not UAV 3 (33 m) nor UAV 4
        assert mask[2].sum() == 4 and mask[0].sum() == 2


@pytest.mark.parametrize("units", ["normalized", "metres"])
def test_neighbour_observations_stay_in_their_space(units: str) -> None:
    env = gym.make("UAVClusterJam-v0", observation_units=units)
    faces = [env.unwrapped, uav_cluster.parallel_env(**TASKS["UAVClusterJam-v0"], observation_units=units)]
    assert all(face.observation_layout == ObservationLayout(own=5, slots=4, slot_dim=3, mask=True) for face in faces)
    space = env.observation_space
    env.action_space.seed(0)
    obs, _ = env.reset(seed=3)
    seen_interference = 0.0
    for _ in range(60):
        assert space.contains(obs), (obs.min(axis=0), obs.max(axis=0))
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        seen_interference = max(seen_interference, float(obs[:, 3].max()))
        if terminated or truncated:
            obs, _ = env.reset()
    assert seen_interference > 0.0


# ----------------------------------------------------------------------------- separation


def _separation_sim(boundary: str, separation: float, positions: np.ndarray) -> ClusterSim:
    config = ClusterConfig(n_uavs=3, action_mode="cartesian", separation=separation, r_sep=-7.0, boundary=boundary)
    sim = ClusterSim(config, 1)
    sim.set_positions(positions[None])
    return sim


#: UAV 1 approaches UAV 0 along -x from 7 m (5 m after step 1: not closer than 5; 3 m after step 2); UAV 2 closes in
#: to link with UAV 0 in step 2 (31 m, then 29 m).
APPROACH = np.array([[0.0, 0.0, 0.0], [7.0, 0.0, 0.0], [-33.0, 0.0, 0.0]])


def _approach_actions() -> np.ndarray:
    actions = np.zeros((1, 3, 3))
    actions[0, 1] = [-1.0, 0.0, 0.0]
    actions[0, 2] = [1.0, 0.0, 0.0]
    return actions


def test_a_collision_costs_r_sep_in_the_training_env() -> None:
    sim = _separation_sim("rebound", 5.0, APPROACH)
    free = _separation_sim("rebound", 0.0, APPROACH)
    for step in (1, 2):
        r = sim.step(_approach_actions())
        f = free.step(_approach_actions())
        collided = [False, False, False] if step == 1 else [True, True, False]
        assert r.collided[0].tolist() == collided and not f.collided.any()
        np.testing.assert_allclose(r.local_rewards[0] - f.local_rewards[0], np.where(collided, -7.0, 0.0), atol=1e-12)
        assert not r.collision_failure[0]
    # The network connected in step 2: in the training env that is a success despite the collision.
    assert r.connected[0] and r.success[0] and r.terminated[0] and r.global_reward[0] == 100.0


def test_a_collision_fails_the_test_env() -> None:
    sim = _separation_sim("fail", 5.0, APPROACH)
    r = sim.step(_approach_actions())
    assert not r.collided.any() and not r.terminated[0]
    r = sim.step(_approach_actions())
    assert r.collided[0].tolist() == [True, True, False]
    assert r.collision_failure[0] and r.terminated[0] and not r.truncated[0]
    assert r.target_met[0] and not r.success[0] and r.global_reward[0] == 0.0
    # Through the Gymnasium face.
    env = UAVClusterEnv(n_uavs=3, action_mode="cartesian", separation=5.0, boundary="fail")
    env.reset(seed=0)
    env.sim.set_positions(APPROACH[None])
    for _ in range(2):
        _, _, terminated, truncated, info = env.step(_approach_actions()[0].astype(np.float32))
    assert terminated and not truncated and info["collision_failure"] and not info["is_success"]
    assert info["collided"].tolist() == [True, True, False]


@pytest.mark.parametrize("boundary", ["rebound", "fail"])
def test_a_pair_that_starts_too_close_is_exempt_until_it_separates(boundary: str) -> None:
    start = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [-45.0, 0.0, 0.0]])
    sim = _separation_sim(boundary, 5.0, start)
    # UAV 1: hover (3 m), closer (1 m), away (3 m), away (5 m: separated), back (3 m: a collision).
    moves = [0.0, -1.0, 1.0, 1.0, -1.0]
    for step, move in enumerate(moves, start=1):
        actions = np.zeros((1, 3, 3))
        actions[0, 1, 0] = move
        r = sim.step(actions)
        gap = sim.positions[0, 1, 0] - sim.positions[0, 0, 0]
        assert gap == [3.0, 1.0, 3.0, 5.0, 3.0][step - 1]
        collides = step == 5
        assert r.collided[0].tolist() == [collides, collides, False]
        assert r.collision_failure[0] == (collides and boundary == "fail")
        assert r.terminated[0] == (collides and boundary == "fail")


# ----------------------------------------------------------------------------- hold task and horizon


def _hold_env(start: np.ndarray) -> UAVClusterEnv:
    env = UAVClusterEnv(n_uavs=3, action_mode="cartesian", task="hold", max_steps=5, r_hold=2.5)
    env.reset(seed=0)
    env.sim.set_positions(start[None])
    return env


@pytest.mark.parametrize(
    ("gap", "last_move", "held"),
    [
        (29.0, 0.0, [True] * 5),  # held throughout
        (29.0, 1.0, [True] * 4 + [False]),  # lost at the last step
        (31.0, -1.0, [False] * 4 + [True]),  # met only at the last step
    ],
)
def test_hold_runs_to_the_horizon_and_succeeds_on_its_last_step(gap: float, last_move: float, held: list[bool]) -> None:
    env = _hold_env(np.array([[0.0, -10.0, 0.0], [0.0, 0.0, 0.0], [0.0, gap, 0.0]]))
    for step in range(1, 6):
        action = np.zeros((3, 3), dtype=np.float32)
        if step == 5:
            action[2, 1] = last_move
        _, reward, terminated, truncated, info = env.step(action)
        assert info["target_met"] == held[step - 1]
        assert info["global_reward"] == (2.5 if held[step - 1] else 0.0)
        assert reward == pytest.approx(info["global_reward"] + info["local_rewards"].sum(), rel=1e-12)
        assert not terminated  # neither at the first connection nor at the horizon
        assert truncated == (step == 5)
        assert info["is_success"] == (step == 5 and held[-1])


def test_a_hold_id_truncates_at_its_horizon() -> None:
    env = gym.make("UAVClusterHold-v0", action_mode="cartesian")
    env.reset(seed=4)
    hover = np.zeros((8, 3), dtype=np.float32)
    for step in range(1, 201):
        _, _, terminated, truncated, info = env.step(hover)
        assert not terminated and truncated == (step == 200)
    assert info["alive"].sum() == 6  # the two losses of the task happened
    assert info["is_success"] == info["target_met"]


def test_a_wall_terminates_the_hold_test_env() -> None:
    env = UAVClusterEnv(n_uavs=3, action_mode="cartesian", task="hold", max_steps=5, boundary="fail")
    env.reset(seed=0)
    env.sim.set_positions(np.array([[49.0, 0.0, 0.0], [39.0, 0.0, 0.0], [29.0, 0.0, 0.0]])[None])
    _, _, terminated, truncated, info = env.step(np.tile(np.float32([1.0, 0.0, 0.0]), (3, 1)))
    assert terminated and not truncated and info["boundary_failure"] and not info["is_success"]
    assert info["global_reward"] == 0.0


def test_the_connect_horizon_is_a_truncation() -> None:
    env = UAVClusterEnv(n_uavs=3, action_mode="cartesian", max_steps=3)
    env.reset(seed=0)
    env.sim.set_positions(np.array([[-40.0, 0.0, 0.0], [0.0, 0.0, 0.0], [40.0, 0.0, 0.0]])[None])
    for step in range(1, 4):
        _, _, terminated, truncated, info = env.step(np.zeros((3, 3), dtype=np.float32))
        assert not terminated and truncated == (step == 3) and not info["is_success"]


# ----------------------------------------------------------------------------- energy


@pytest.mark.parametrize("mode", ["discrete", "polar", "cartesian"])
def test_distance_flown_is_the_world_speed_times_dt(mode: str) -> None:
    env = UAVClusterEnv(action_mode=mode, dt=0.5, max_steps=15)
    env.action_space.seed(1)
    env.reset(seed=1)
    for _ in range(15):
        action = env.action_space.sample()
        _, _, terminated, truncated, info = env.step(action)
        commands = ned_velocity_commands(action, env.config)
        np.testing.assert_allclose(info["world_velocity_commands"], commands, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(info["distance_flown"], np.linalg.norm(commands, axis=-1) * 0.5, rtol=1e-12)
        if terminated or truncated:
            break


def test_evaluation_distance_flown_sums_the_per_step_means() -> None:
    config = task_config("UAVClusterTest-v0", action_mode="cartesian")
    policy = FlyToNavigator(action_space(config), action_mode="cartesian")
    evaluation = evaluate_cluster(policy, 3, seed=0, config=config)
    assert (evaluation.distance_flown > 0).all()
    for episode in range(3):
        env = UAVClusterEnv(config=config)
        obs, _ = env.reset(seed=episode)  # evaluate_cluster's episode k is seed + k
        total, steps, done = 0.0, 0, False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
            total += float(info["distance_flown"].mean())
            steps += 1
            done = terminated or truncated
        assert evaluation.steps[episode] == steps and evaluation.success[episode] == info["is_success"]
        assert evaluation.distance_flown[episode] == pytest.approx(total, rel=1e-12)
    assert evaluation.mean_distance_flown == pytest.approx(evaluation.distance_flown.mean(), rel=1e-12)


def test_a_lost_uav_flies_no_distance() -> None:
    config = ClusterConfig(n_uavs=4, action_mode="cartesian", losses=1, loss_window=(1, 1), max_steps=5, task="hold")
    sim = ClusterSim(config, 1)
    sim.reset(seed=0)
    (gone,) = np.flatnonzero(sim.disturbance(UAVLoss).loss_steps[0] == 1)
    sim.step(np.full(sim.action_shape, 0.5))
    flown = sim.distance_flown()[0]
    assert flown[gone] == 0.0 and (np.delete(flown, gone) > 0.0).all()


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("fields", "name"),
    [
        ({"n_uavs": 4, "losses": 3}, "losses"),
        ({"losses": -1}, "losses"),
        ({"losses": 1.0}, "losses"),
        ({"neighbour_slots": -1}, "neighbour_slots"),
        ({"neighbour_slots": 2.5}, "neighbour_slots"),
        ({"jammer_power_w": -0.01}, "jammer_power_w"),
        ({"jammer_power_w": math.inf}, "jammer_power_w"),
        ({"jammer_power_w": math.nan}, "jammer_power_w"),
        ({"losses": 1, "max_steps": 100}, "max_steps"),  # loss_window ends at step 120
        ({"losses": 1, "loss_window": (5, 30), "max_steps": 29}, "max_steps"),
        ({"separation": 30.0}, "separation"),
        ({"separation": 31.0}, "separation"),
        ({"separation": -1.0}, "separation"),
        ({"comm_range": RadioModel.with_range(20.0), "separation": 25.0}, "separation"),
    ],
)
def test_bad_values_are_refused_by_name(fields: dict[str, Any], name: str) -> None:
    with pytest.raises(ValueError, match=rf"ClusterConfig\.{name}\b"):
        ClusterConfig(**fields)


def test_numpy_integers_are_accepted_where_the_config_accepts_them() -> None:
    # ClusterConfig validates neighbour_slots and losses as "an int" and accepts numpy integers for both.
    config = ClusterConfig(observation="neighbours", neighbour_slots=np.int64(2), losses=np.int64(1))
    sim = ClusterSim(config, 1)
    assert sim.observation_layout == ObservationLayout(own=5, slots=2, slot_dim=3, mask=True)
    assert sim.reset(seed=0).shape == (1, 8, 5 + 4 * 2)


def test_good_edge_values_are_accepted() -> None:
    ClusterConfig(max_steps=100)  # the loss window does not matter without losses
    ClusterConfig(losses=1, loss_window=(5, 30), max_steps=30)
    ClusterConfig(n_uavs=4, losses=2)
    ClusterConfig(separation=29.999, neighbour_slots=0, jammer_power_w=0.0)
    with pytest.raises(ValueError, match=r"ClusterConfig\.max_steps\b"):
        gym.make("UAVClusterHold-v0", max_steps=100)
    with pytest.raises(ValueError, match=r"ClusterConfig\.losses\b"):
        uav_cluster.parallel_env(**TASKS["UAVClusterHold-v0"], n_uavs=3)


# ----------------------------------------------------------------------------- API conformance of every id


@pytest.mark.parametrize("env_id", list(TASKS))
def test_gymnasium_and_sb3_checkers(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make(env_id).unwrapped, skip_render_check=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(env_id), warn=True)
    assert [str(w.message) for w in caught if "unconventional shape" not in str(w.message)] == []


def _agents_leave(env_id: str) -> dict[str, Any]:
    return {**TASKS[env_id], **(EARLY_LOSSES if env_id in HOLD_IDS else {})}


@pytest.mark.parametrize("env_id", list(TASKS))
def test_pettingzoo_checkers(env_id: str) -> None:
    fields = _agents_leave(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(uav_cluster.parallel_env(**fields), num_cycles=60)
        api_test(uav_cluster.env(**fields), num_cycles=60)
    remarks = {str(w.message) for w in caught if w.category is not DeprecationWarning}
    if env_id in HOLD_IDS:
        # A lost agent's last observation is zeros, which PettingZoo remarks on; nothing else.
        assert "Observation numpy array is all zeros." in remarks
        remarks.discard("Observation numpy array is all zeros.")
    assert remarks == set()


@pytest.mark.parametrize("env_id", HOLD_IDS)
def test_a_lost_agent_leaves_the_parallel_env(env_id: str) -> None:
    par = uav_cluster.parallel_env(**{**TASKS[env_id], "max_steps": 10, "loss_window": (1, 10), "action_mode": "cartesian"})
    par.reset(seed=0)
    loss = par.sim.disturbance(UAVLoss)
    loss.loss_steps[0] = UAVLoss.NEVER
    loss.loss_steps[0, 2] = 3
    loss.loss_steps[0, 5] = 3
    hover = np.zeros(3, dtype=np.float32)  # no wall, no collision: the episode runs to the horizon
    for step in range(1, 11):
        live = list(par.agents)
        obs, rewards, terminations, truncations, infos = par.step(dict.fromkeys(live, hover))
        assert list(obs) == list(rewards) == list(terminations) == list(truncations) == list(infos) == live
        if step < 3:
            assert live == par.possible_agents and not any(terminations.values())
        elif step == 3:
            for gone in ("uav_2", "uav_5"):
                assert rewards[gone] == 0.0 and terminations[gone] and not truncations[gone]
                assert not infos[gone]["alive"] and (obs[gone] == 0.0).all()
                assert infos[gone]["local_reward"] == 0.0 and infos[gone]["distance_flown"] == 0.0
            others = [a for a in live if a not in ("uav_2", "uav_5")]
            assert all(infos[a]["alive"] and not terminations[a] and obs[a][4] == 1.0 for a in others)
            assert par.agents == others
        else:
            assert len(live) == 6 and "uav_2" not in live and "uav_5" not in live
            assert truncations == dict.fromkeys(live, step == 10) and not any(terminations.values())
    assert par.agents == []
    # A step for an agent that has left is refused.
    par.reset(seed=1)
    par.sim.disturbance(UAVLoss).loss_steps[0] = UAVLoss.NEVER
    par.sim.disturbance(UAVLoss).loss_steps[0, 0] = 1
    par.step(dict.fromkeys(par.agents, hover))
    assert "uav_0" not in par.agents
    with pytest.raises(ValueError, match="uav_0"):
        par.step(dict.fromkeys(par.possible_agents, hover))


# ----------------------------------------------------------------------------- jammer solvability


def test_jammer_draws_are_counted_and_every_kept_placement_is_certified() -> None:
    config = task_config("UAVClusterJam-v0", max_steps=60)  # a short horizon: some placements are redrawn
    sim = ClusterSim(config, 16)
    jammer = sim.disturbance(Jammer)
    redraws = 0
    for episode in range(3):
        sim.reset(seed=100 * episode)
        assert jammer.draws - jammer.redraws == 16 * (episode + 1)  # one kept per cluster and episode
        certificate = rally_certificate(sim.positions, config, jammer.start[:, None, :])
        assert certificate.steps.shape == (16, 1) and (certificate.steps > 0).all()
        assert (certificate.steps <= config.max_steps).all()
        redraws = jammer.redraws
        # The placement: |v_o| t_j along x, t_j in the window, plus an offset of at most jammer_offset.
        lateral = np.linalg.norm(jammer.start[:, 1:], axis=1)
        first, last = config.jammer_window
        assert (lateral <= config.jammer_offset + 1e-9).all()
        assert (jammer.start[:, 0] >= jammer.speed * first * config.dt - config.jammer_offset - 1e-9).all()
        assert (jammer.start[:, 0] <= jammer.speed * last * config.dt + config.jammer_offset + 1e-9).all()
    assert redraws > 0


def test_the_kept_jammer_is_the_first_solvable_draw() -> None:
    config = task_config("UAVClusterJam-v0", max_steps=60)
    seen_redraw = False
    for seed in range(12):
        sim = ClusterSim(config, 1)
        sim.reset(seed=seed)
        jammer = sim.disturbance(Jammer)
        # Replay the disturbance stream: chunks of candidates until one is certified.
        stream = disturbance_stream(seed)
        draws = 0
        kept = None
        while kept is None:
            candidates = jammer._draw(stream, JAMMER_DRAW_CHUNK)
            solvable = rally_certificate(sim.positions, config, candidates[None]).steps[0] > 0
            if solvable.any():
                first = int(np.argmax(solvable))
                kept, draws = candidates[first], draws + first + 1
            else:
                draws += JAMMER_DRAW_CHUNK
        np.testing.assert_array_equal(jammer.start[0], kept)
        assert jammer.draws == draws and jammer.redraws == draws - 1
        seen_redraw |= draws > 1
    assert seen_redraw


def test_an_unsolvable_jammer_is_refused_at_reset() -> None:
    sim = ClusterSim(task_config("UAVClusterJam-v0", jammer_power_w=1e6), 2)
    with pytest.raises(ValueError, match="jammer_power_w") as error:
        sim.reset(seed=0)
    assert str(MAX_JAMMER_DRAWS) in str(error.value)
    env = gym.make("UAVClusterJamTest-v0", jammer_power_w=1e6)
    with pytest.raises(ValueError, match="jammer_power_w"):
        env.reset(seed=0)


def test_lattice_offsets_are_connected_and_distinct() -> None:
    for n in range(2, 129):
        points = lattice_offsets(n)
        assert points.shape == (n, 3)
        assert len({tuple(p) for p in points.tolist()}) == n
        distance = np.sqrt(((points[:, None] - points[None]) ** 2).sum(axis=-1))
        off = ~np.eye(n, dtype=bool)
        assert distance[off].min() == pytest.approx(1.0)  # unit spacing: the formation keeps its spacing apart
        g = nx.from_numpy_array(((distance <= 1.0 + 1e-9) & off).astype(int))
        assert nx.is_connected(g), n
    # The formation of a task keeps the separation and links at its spacing.
    geometry = formation_geometry(task_config("UAVClusterJam-v0"))
    assert task_config("UAVClusterJam-v0").separation < geometry.spacing < task_config("UAVClusterJam-v0").link_range


# ----------------------------------------------------------------------------- the planner on jamming episodes


def test_the_planner_beats_fly_to_navigator_on_jamming_episodes_as_verified() -> None:
    config = task_config("UAVClusterJamTest-v0")
    planner = CentralPlanner()
    planned = evaluate_cluster(planner, 20, seed=0, config=config)
    fly = evaluate_cluster(FlyToNavigator(action_space(config)), 20, seed=0, config=config)
    assert planned.success_rate >= fly.success_rate
    assert not (fly.success & ~planned.success).any()  # FlyToNavigator's flight is one of the planner's plans
    (history,) = planner.history
    np.testing.assert_array_equal(history.success, planned.success)  # the plan is flown as verified
    np.testing.assert_array_equal(history.steps[planned.success], planned.connect_steps[planned.success])
    np.testing.assert_array_equal(planned.steps[planned.success], planned.connect_steps[planned.success])
    assert planned.success_rate > 0.5


@pytest.mark.parametrize(("action_mode", "allowed", "refused"), [("discrete", 14.5, 14.6), ("cartesian", 20.8, 20.9)])
def test_a_separation_too_wide_for_a_certified_formation_is_refused(action_mode: str, allowed: float, refused: float) -> None:
    # The rally formation's links grow with the separation; past the range no jammer placement could be certified.
    ClusterSim(task_config("UAVClusterJam-v0", action_mode=action_mode, separation=allowed), 1)  # constructed
    with pytest.raises(ValueError, match=r"ClusterConfig.separation must be at most \d+\.\d+ m with a jammer"):
        ClusterSim(task_config("UAVClusterJam-v0", action_mode=action_mode, separation=refused), 1)


def test_a_cube_too_small_for_the_certified_formation_is_refused() -> None:
    config = task_config("UAVClusterJam-v0", n_uavs=128, separation=14.0)  # 128 points 22 m apart: about 110 m across
    with pytest.raises(ValueError, match=r"ClusterConfig.cube_size 100.0 m is too small for a jammer .* does not fit"):
        ClusterSim(config, 1)

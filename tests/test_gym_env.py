"""The Gymnasium face: conformance, registration, info contract, validation."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import uav_cluster
from uav_cluster import UAVClusterEnv

MODES = ["discrete", "polar", "cartesian"]


@pytest.mark.parametrize("env_id", ["UAVCluster-v0", "UAVClusterTest-v0"])
@pytest.mark.parametrize("mode", MODES)
def test_checkers(env_id: str, mode: str) -> None:
    env = gym.make(env_id, action_mode=mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        gym_check_env(env.unwrapped, skip_render_check=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(UAVClusterEnv(action_mode=mode, boundary=env.unwrapped.config.boundary), warn=True)
    # The only remark is about the (n, 3) joint observation, which the multi-agent policies expect.
    assert [str(w.message) for w in caught if "unconventional shape" not in str(w.message)] == []


def test_ids_and_defaults() -> None:
    train = gym.make("UAVCluster-v0")
    test = gym.make("UAVClusterTest-v0", n_uavs=10)
    assert train.unwrapped.config.boundary == "rebound" and test.unwrapped.config.boundary == "fail"
    assert test.unwrapped.config.n_uavs == 10
    assert train.spec.max_episode_steps is None  # max_steps alone truncates
    assert train.observation_space.shape == (8, 3) and train.action_space == gym.spaces.MultiDiscrete([6] * 8)
    cont = gym.make("UAVCluster-v0", action_mode="polar")
    assert cont.action_space == gym.spaces.Box(-1, 1, (8, 3), np.float32)


def test_make_without_prior_import() -> None:
    code = (
        "import gymnasium as gym; env = gym.make('uav_cluster:UAVCluster-v0', n_uavs=10); "
        "obs, _ = env.reset(seed=0); print(obs.shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(10, 3)"


def test_info_contract_and_team_reward() -> None:
    env = UAVClusterEnv(n_uavs=5)
    _, info = env.reset(seed=3)
    assert info["world_positions"].shape == (5, 3)
    rng = np.random.default_rng(0)
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(rng.integers(0, 6, 5))
        assert info["local_rewards"].shape == (5,) and info["exceeded"].shape == (5,)
        assert reward == pytest.approx(info["global_reward"] + info["local_rewards"].sum())
        assert info["world_positions"].shape == (5, 3) and info["world_velocity_commands"].shape == (5, 3)
        assert isinstance(info["is_success"], bool) and isinstance(info["n_components"], int)
        if terminated or truncated:
            assert "algebraic_connectivity" in info and "biconnected" in info
            _obs, info = env.reset()
    # World positions are the navigator's position plus the rotated relative positions.
    m = env.sim.world_to_cluster_matrix
    navigator = env.sim.navigator_positions()[0]
    np.testing.assert_allclose(info["world_positions"], navigator + env.sim.positions[0] @ m)


def test_seeding() -> None:
    a, b = UAVClusterEnv(), UAVClusterEnv()
    np.testing.assert_array_equal(a.reset(seed=5)[0], b.reset(seed=5)[0])
    assert not np.array_equal(a.reset(seed=6)[0], b.reset(seed=5)[0])
    actions = np.random.default_rng(1).integers(0, 6, size=(50, 8))
    a.reset(seed=9)
    b.reset(seed=9)
    for act in actions:
        ra, rb = a.step(act), b.step(act)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1] == rb[1]
        if ra[2] or ra[3]:
            break


def test_metres_observations() -> None:
    env = UAVClusterEnv(observation_units="metres")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.high.max() == 50.0
    np.testing.assert_allclose(obs, env.sim.positions[0], atol=1e-4)


def test_bad_actions_and_arguments() -> None:
    env = UAVClusterEnv(n_uavs=4)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.step(np.zeros(5, dtype=np.int64))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.zeros(4, dtype=np.float32))
    with pytest.raises(ValueError, match=r"\[0, 6\)"):
        env.step(np.array([0, 1, 2, 7]))
    cont = UAVClusterEnv(n_uavs=4, action_mode="cartesian")
    cont.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        cont.step(np.full((4, 3), np.nan, dtype=np.float32))
    with pytest.raises(TypeError, match="unknown ClusterConfig field"):
        UAVClusterEnv(n_uav=4)
    with pytest.raises(ValueError, match="render_mode"):
        UAVClusterEnv(render_mode="video")
    with pytest.raises(ValueError, match="n_uavs"):
        gym.make("UAVCluster-v0", n_uavs=0)


def test_package_exports() -> None:
    for name in uav_cluster.__all__:
        assert hasattr(uav_cluster, name)

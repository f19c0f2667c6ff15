"""Action charts: polar (spherical) actions learnt in a cartesian chart and sent in the env's coordinates."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_demaddpg import DEMADDPG, MADDPG, make_cluster_vec_env
from sb3_demaddpg.common.charts import SphericalChart, chart_actions, make_chart
from uav_cluster import ClusterConfig, UAVClusterEnv
from uav_cluster.sim import relative_velocities


def test_spherical_chart_sends_the_cartesian_velocity_in_polar_coordinates() -> None:
    rng = np.random.default_rng(0)
    latent = rng.uniform(-1.0, 1.0, size=(4000, 3))
    latent[:100] *= 1e-3  # slow moves
    latent[100:200, :2] = 0.0  # vertical moves: any heading
    latent[200] = 0.0  # stop
    latent[201] = [0.0, 0.0, 1.0]
    polar = SphericalChart()(th.as_tensor(latent, dtype=th.float64)).numpy()
    assert np.isfinite(polar).all() and np.abs(polar).max() <= 1.0
    sent = relative_velocities(polar, ClusterConfig(action_mode="polar"))
    meant = relative_velocities(latent, ClusterConfig(action_mode="cartesian"))
    np.testing.assert_allclose(sent, meant, atol=1e-12)


def test_spherical_chart_is_continuous_across_the_heading_seam() -> None:
    # Headings just either side of +x (zeta = 0 = 2 pi) are neighbours in the latent, ends of the box in the env.
    eps = 1e-4
    latent = th.tensor([[1.0, -eps, 0.0], [1.0, eps, 0.0]], dtype=th.float64)
    polar = SphericalChart()(latent)
    assert polar[0, 2] > 0.999 and polar[1, 2] < -0.999


def test_make_chart_refuses_what_it_cannot_map() -> None:
    box3 = spaces.Box(-1.0, 1.0, shape=(4, 3))
    assert isinstance(make_chart("spherical", box3), SphericalChart)
    with pytest.raises(ValueError, match="action_chart must be None or one of"):
        make_chart("polar", box3)
    with pytest.raises(ValueError, match="3 coordinates per agent"):
        make_chart("spherical", spaces.Box(-1.0, 1.0, shape=(4, 2)))
    with pytest.raises(ValueError, match="3 coordinates per agent"):
        make_chart("spherical", spaces.MultiDiscrete([6] * 4))


@pytest.mark.parametrize("mode, expected", [("polar", "spherical"), ("cartesian", None), ("discrete", None)])
def test_algorithms_take_the_chart_the_env_declares(mode: str, expected: str | None) -> None:
    assert UAVClusterEnv(action_mode=mode).action_chart == expected
    for algo in (DEMADDPG, MADDPG):
        assert algo("MlpPolicy", make_cluster_vec_env(2, n_uavs=3, action_mode=mode)).policy.action_chart == expected
        single = make_vec_env(UAVClusterEnv, n_envs=1, env_kwargs={"n_uavs": 3, "action_mode": mode})
        assert algo("MlpPolicy", single).policy.action_chart == expected
    # An explicit choice wins, and the user's policy_kwargs are not modified
    kwargs: dict = {"action_chart": None}
    model = DEMADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=3, action_mode=mode), policy_kwargs=kwargs)
    assert model.policy.action_chart is None and kwargs == {"action_chart": None}


def test_exploration_is_in_the_chart_and_the_env_gets_its_coordinates() -> None:
    env = make_cluster_vec_env(4, n_uavs=3, action_mode="polar", seed=0)
    model = DEMADDPG("MlpPolicy", env, learning_starts=0, seed=0)
    model._last_obs = env.reset()
    env_action, buffer_action = model._sample_action(learning_starts=0, n_envs=4)
    np.testing.assert_allclose(env_action, chart_actions(model.policy.chart, buffer_action), atol=1e-6)
    assert np.abs(buffer_action).max() <= 1.0 and not np.allclose(env_action, buffer_action)


def test_chart_survives_save_load_and_export(tmp_path) -> None:
    env = make_cluster_vec_env(4, n_uavs=3, action_mode="polar", seed=0)
    model = MADDPG("MlpPolicy", env, learning_starts=20, seed=0).learn(120)
    obs = env.reset()
    actions, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "m.zip")
    loaded = MADDPG.load(tmp_path / "m.zip", env=make_cluster_vec_env(4, n_uavs=3, action_mode="cartesian"))
    assert loaded.policy.action_chart == "spherical"  # kept from the file, not taken from the new env
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)
    exported = model.policy.export_actor(2)
    np.testing.assert_allclose(exported(th.as_tensor(obs[:, 2])).numpy(), actions[:, 2], atol=1e-6)

"""ClusterVecEnv: SB3's VecEnv contract and step-for-step equality with a DummyVecEnv."""

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor

from sb3_demaddpg import ClusterVecEnv, make_cluster_vec_env
from uav_cluster import FlyToNavigator, UAVClusterEnv


@pytest.mark.parametrize("mode", ["discrete", "cartesian"])
@pytest.mark.parametrize("boundary", ["rebound", "fail"])
def test_same_transitions_as_dummy_vec_env(mode: str, boundary: str) -> None:
    n_envs, kwargs = 4, {"n_uavs": 4, "cube_size": 80.0, "action_mode": mode, "boundary": boundary, "max_steps": 40}
    batched = make_cluster_vec_env(n_envs, seed=3, **kwargs)
    dummy = make_vec_env(UAVClusterEnv, n_envs=n_envs, seed=3, env_kwargs=kwargs)
    assert isinstance(batched, VecEnv)
    np.testing.assert_array_equal(batched.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(150):
        if mode == "discrete":
            actions = rng.integers(0, 6, size=(n_envs, 4))
        else:
            actions = rng.uniform(-1, 1, size=(n_envs, 4, 3)).astype(np.float32)
        obs_b, rew_b, done_b, info_b = batched.step(actions)
        obs_d, rew_d, done_d, info_d = dummy.step(actions)
        np.testing.assert_array_equal(obs_b, obs_d)
        np.testing.assert_allclose(rew_b, rew_d, rtol=1e-6)
        np.testing.assert_array_equal(done_b, done_d)
        for ib, id_ in zip(info_b, info_d):
            np.testing.assert_allclose(ib["local_rewards"], id_["local_rewards"])
            assert ib["global_reward"] == id_["global_reward"] and ib["is_success"] == id_["is_success"]
            if "episode" in id_:
                episodes += 1
                assert ib["episode"]["l"] == id_["episode"]["l"]
                assert ib["episode"]["r"] == pytest.approx(id_["episode"]["r"], rel=1e-5)
                assert ib["TimeLimit.truncated"] == id_["TimeLimit.truncated"]
                np.testing.assert_array_equal(ib["terminal_observation"], id_["terminal_observation"])
    assert episodes >= n_envs  # resets of single clusters were compared too


def test_vec_env_contract() -> None:
    env = ClusterVecEnv(3, n_uavs=5)
    env.seed(0)
    obs = env.reset()
    assert obs.shape == (3, 5, 3) and obs.dtype == np.float32
    assert len(env.reset_infos) == 3
    env.step_async(np.zeros((3, 5), dtype=np.int64))
    obs, rewards, dones, infos = env.step_wait()
    assert rewards.shape == (3,) and dones.shape == (3,) and len(infos) == 3
    assert env.get_attr("n_uavs") == [5, 5, 5]
    assert env.get_attr("config", indices=[1])[0].n_uavs == 5
    assert env.env_is_wrapped(Monitor) == [True, True, True]
    with pytest.raises(AttributeError, match="frozen"):
        env.set_attr("n_uavs", 3)
    with pytest.raises(AttributeError, match="no_such"):
        env.get_attr("no_such")
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 5), dtype=np.int64))
    with pytest.raises(ValueError, match="num_envs"):
        ClusterVecEnv(0)
    env.close()


def test_seeding_reproduces_and_vec_monitor_agrees() -> None:
    a, b = make_cluster_vec_env(2, seed=11), make_cluster_vec_env(2, seed=11)
    np.testing.assert_array_equal(a.reset(), b.reset())
    fly = FlyToNavigator(a.action_space)
    a = make_cluster_vec_env(2, seed=11)
    with pytest.warns(UserWarning, match="overwritten"):  # VecMonitor knows the infos are Monitor's
        monitored = VecMonitor(make_cluster_vec_env(2, seed=11))
    obs, _obs_m = a.reset(), monitored.reset()
    seen = 0
    while seen < 4:
        actions = fly.predict(obs)[0]
        obs, _, _dones, infos = a.step(actions)
        _obs_m, _, _, infos_m = monitored.step(actions)
        for info, info_m in zip(infos, infos_m):
            if "episode" in info:
                seen += 1
                assert info["episode"]["l"] == info_m["episode"]["l"]
                assert info["episode"]["r"] == pytest.approx(info_m["episode"]["r"], rel=1e-5)
                assert info["is_success"]


def test_dummy_vec_env_reference_is_not_wrapped_twice() -> None:
    dummy = DummyVecEnv([lambda: Monitor(UAVClusterEnv())])
    assert dummy.env_is_wrapped(Monitor) == [True]

"""Scripted controllers and evaluate_cluster."""

import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from uav_cluster import FlyToNavigator, RandomController, UAVClusterEnv, evaluate_cluster


@pytest.mark.parametrize("n_uavs", [8, 10, 12])
@pytest.mark.parametrize("mode", ["discrete", "polar", "cartesian"])
def test_fly_to_navigator_always_succeeds_on_test_env(n_uavs: int, mode: str) -> None:
    env = UAVClusterEnv(n_uavs=n_uavs, action_mode=mode)
    controller = FlyToNavigator(env.action_space, action_mode=None if mode == "discrete" else mode)
    result = evaluate_cluster(controller, n_episodes=300, seed=0, n_uavs=n_uavs, action_mode=mode)
    assert result.success_rate == 1.0
    assert result.exceed_rate == 0.0
    assert 5 < result.mean_steps_to_connect < 60
    assert (result.steps == result.steps[result.success]).all()


def test_random_controller_fails_the_test_env() -> None:
    env = UAVClusterEnv()
    result = evaluate_cluster(RandomController(env.action_space, seed=0), n_episodes=200, seed=0)
    assert result.success_rate < 0.05 and result.exceed_rate > 0.9
    assert np.isnan(result.mean_steps_to_connect) or result.success_rate > 0


def test_evaluate_cluster_is_reproducible_and_batch_independent() -> None:
    env = UAVClusterEnv(boundary="rebound")
    first = evaluate_cluster(RandomController(env.action_space, seed=1), n_episodes=40, seed=7, boundary="rebound")
    again = evaluate_cluster(RandomController(env.action_space, seed=1), n_episodes=40, seed=7, boundary="rebound")
    np.testing.assert_array_equal(first.team_return, again.team_return)
    fly = FlyToNavigator(env.action_space)
    whole = evaluate_cluster(fly, n_episodes=30, seed=3)
    chunked = evaluate_cluster(fly, n_episodes=30, seed=3, batch_size=7)
    np.testing.assert_array_equal(whole.steps, chunked.steps)
    np.testing.assert_allclose(whole.team_return, chunked.team_return)
    assert set(whole.summary()) >= {"success_rate", "mean_steps_to_connect", "exceed_rate", "mean_team_return"}


def test_episode_metrics_match_a_gym_rollout() -> None:
    """evaluate_cluster's episode k is the Gymnasium env's episode with seed + k."""
    env = UAVClusterEnv(boundary="fail")
    fly = FlyToNavigator(env.action_space)
    result = evaluate_cluster(fly, n_episodes=5, seed=20)
    for k in range(5):
        obs, _ = env.reset(seed=20 + k)
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(fly.predict(obs)[0])
            total += reward
            steps += 1
            done = terminated or truncated
        assert steps == result.steps[k] and info["is_success"] == result.success[k]
        assert total == pytest.approx(result.team_return[k])


def test_sb3_evaluate_policy_runs_controllers() -> None:
    vec = make_vec_env(UAVClusterEnv, n_envs=4, seed=0, env_kwargs={"boundary": "fail"})
    mean_reward, _ = evaluate_policy(FlyToNavigator(vec.action_space), vec, n_eval_episodes=8)
    assert mean_reward > 0
    evaluate_policy(RandomController(vec.action_space, seed=0), vec, n_eval_episodes=4)


def test_controller_input_checks() -> None:
    box = UAVClusterEnv(action_mode="polar").action_space
    with pytest.raises(ValueError, match="action_mode"):
        FlyToNavigator(box)
    fly = FlyToNavigator(UAVClusterEnv().action_space)
    with pytest.raises(ValueError, match="observation"):
        fly.predict(np.zeros((3, 5, 3)))
    single, _ = fly.predict(np.full((8, 3), 0.5, dtype=np.float32))
    assert single.shape == (8,)


def test_an_evaluation_prints_as_its_summary_and_keeps_its_fields() -> None:
    result = evaluate_cluster(FlyToNavigator(UAVClusterEnv().action_space), n_episodes=40, seed=0)
    printed = str(result)
    assert printed == repr(result) and len(printed.splitlines()) == 1
    assert printed.startswith("ClusterEvaluation(n_episodes=40, success_rate=1, mean_steps_to_connect=")
    assert "per episode: success, steps, exceeded, team_return" in printed and "[" not in printed
    assert result._asdict()["steps"].shape == (40,) and result.summary()["n_episodes"] == 40
    assert result._fields[:3] == ("n_episodes", "success_rate", "mean_steps_to_connect")

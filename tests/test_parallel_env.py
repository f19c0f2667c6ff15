"""The PettingZoo face: API conformance, seeding, and the same transitions as the Gymnasium face."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test
from pettingzoo.utils import parallel_to_aec, wrappers

import uav_cluster
from uav_cluster import ClusterConfig, UAVClusterEnv, UAVClusterParallelEnv
from uav_cluster.parallel_env import env, parallel_env

ACTION_MODES = ["discrete", "polar", "cartesian"]
SHARED_KEYS = ("global_reward", "is_success", "connected", "n_components", "boundary_failure")
# Short episodes, so that the API tests also walk through the end of episodes.
FAST = {"max_steps": 40}

Policy = Callable[[np.ndarray, np.random.Generator, str], np.ndarray]


def _toward_navigator(obs: np.ndarray, rng: np.random.Generator, mode: str) -> np.ndarray:
    """Joint action flying every UAV to the navigator (with some random moves), so that episodes succeed."""
    n = obs.shape[0]
    if mode == "discrete":
        axis = np.abs(obs).argmax(axis=1)
        action = 2 * axis + (obs[np.arange(n), axis] > 0)
        random = rng.random(n) < 0.2
        return np.where(random, rng.integers(0, 6, n), action).astype(np.int64)
    if mode == "cartesian":
        direction = -obs / np.maximum(np.linalg.norm(obs, axis=1, keepdims=True), 1e-9)
        return np.clip(direction + rng.normal(0.0, 0.2, (n, 3)), -1.0, 1.0).astype(np.float32)
    return rng.uniform(-1.0, 1.0, (n, 3)).astype(np.float32)


def _straight_ahead(obs: np.ndarray, rng: np.random.Generator, mode: str) -> np.ndarray:
    """Joint action flying every UAV along +x at full speed, so that it reaches the wall."""
    n = obs.shape[0]
    if mode == "discrete":
        return np.zeros(n, dtype=np.int64)
    if mode == "cartesian":
        return np.tile(np.array([1.0, 0.0, 0.0], dtype=np.float32), (n, 1))
    # polar: v = v_max, beta = 0, zeta = 0
    return np.tile(np.array([1.0, 0.0, -1.0], dtype=np.float32), (n, 1))


def _random(obs: np.ndarray, rng: np.random.Generator, mode: str) -> np.ndarray:
    n = obs.shape[0]
    if mode == "discrete":
        return rng.integers(0, 6, n)
    return rng.uniform(-1.0, 1.0, (n, 3))  # float64 on purpose: any float dtype is accepted


# ----------------------------------------------------------------------------- PettingZoo's checkers


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("boundary", ["rebound", "fail"])
@pytest.mark.parametrize("action_mode", ACTION_MODES)
def test_parallel_api(action_mode: str, boundary: str) -> None:
    parallel_api_test(parallel_env(action_mode=action_mode, boundary=boundary, **FAST), num_cycles=100)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("action_mode", ACTION_MODES)
def test_aec_api(action_mode: str) -> None:
    api_test(parallel_to_aec(parallel_env(action_mode=action_mode, **FAST)), num_cycles=100)
    api_test(env(action_mode=action_mode, **FAST), num_cycles=100)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("action_mode", ACTION_MODES)
def test_seed(action_mode: str) -> None:
    parallel_seed_test(lambda: parallel_env(action_mode=action_mode, link_dropout=0.2, **FAST))
    seed_test(lambda: env(action_mode=action_mode, link_dropout=0.2, **FAST), num_cycles=50)


def test_exports_and_metadata() -> None:
    assert uav_cluster.parallel_env is parallel_env
    assert uav_cluster.env is env
    assert uav_cluster.UAVClusterParallelEnv is UAVClusterParallelEnv
    assert {"UAVClusterParallelEnv", "env", "parallel_env"} <= set(uav_cluster.__all__)
    par = parallel_env()
    assert par.metadata["name"] == "uav_cluster_v0"
    assert par.metadata["is_parallelizable"] is True
    assert set(par.metadata["render_modes"]) == {"rgb_array", "human"}


def test_aec_form_wrappers() -> None:
    aec = env()
    assert isinstance(aec, wrappers.OrderEnforcingWrapper)
    assert isinstance(aec.unwrapped, UAVClusterParallelEnv)
    aec.reset(seed=0)
    with pytest.raises(AssertionError, match="not in action space"):
        aec.step(6)
    continuous = env(action_mode="cartesian")
    continuous.reset(seed=0)
    for _ in range(continuous.num_agents - 1):
        continuous.step(np.full(3, 2.0, dtype=np.float32))  # stored until the last agent acts
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):  # never clipped silently
        continuous.step(np.zeros(3, dtype=np.float32))


# ----------------------------------------------------------------------------- spaces, agents, state


@pytest.mark.parametrize("action_mode", ACTION_MODES)
def test_spaces_and_agents(action_mode: str) -> None:
    par = parallel_env(n_uavs=5, action_mode=action_mode)
    assert par.possible_agents == [f"uav_{i}" for i in range(5)]
    obs, infos = par.reset(seed=3)
    assert par.agents == par.possible_agents
    for agent in par.agents:
        space = par.observation_space(agent)
        assert isinstance(space, spaces.Box) and space.shape == (3,) and space.dtype == np.float32
        assert np.all(space.low == -1.0) and np.all(space.high == 1.0)
        assert obs[agent].shape == (3,) and obs[agent].dtype == np.float32 and space.contains(obs[agent])
        assert infos[agent]["world_position"].shape == (3,)
        if action_mode == "discrete":
            assert par.action_space(agent) == spaces.Discrete(6)
        else:
            assert par.action_space(agent) == spaces.Box(-1.0, 1.0, (3,), np.float32)
    # Distinct space objects per agent, so that seeding one leaves the others alone.
    assert par.action_space("uav_0") is not par.action_space("uav_1")
    with pytest.raises(KeyError, match="uav_5"):
        par.action_space("uav_5")


@pytest.mark.parametrize("units", ["normalized", "metres"])
def test_state_is_the_flattened_joint_observation(units: str) -> None:
    par = parallel_env(n_uavs=6, observation_units=units)
    bound = 1.0 if units == "normalized" else par.config.half_extent
    assert par.state_space.shape == (18,) and par.state_space.dtype == np.float32
    assert np.all(par.state_space.high == bound) and np.all(par.state_space.low == -bound)
    obs, _ = par.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(5):
        state = par.state()
        assert state.shape == (18,) and state.dtype == np.float32 and par.state_space.contains(state)
        np.testing.assert_array_equal(state, np.concatenate([obs[a] for a in par.possible_agents]))
        scale = par.config.half_extent if units == "normalized" else 1.0
        np.testing.assert_allclose(state * scale, par.sim.positions[0].reshape(-1), rtol=1e-6, atol=1e-4)
        obs, *_ = par.step({a: int(rng.integers(6)) for a in par.agents})


# ----------------------------------------------------------------------------- same transitions as UAVClusterEnv


def _run_both(config: dict[str, Any], policies: list[Policy], seed: int) -> set[str]:
    """Step UAVClusterEnv and the parallel env side by side with the same actions; return the outcomes seen."""
    gym_env = UAVClusterEnv(**config)
    par = parallel_env(**config)
    mode = gym_env.config.action_mode
    rng = np.random.default_rng(seed + 1000)
    outcomes: set[str] = set()
    for episode, policy in enumerate(policies):
        # Seed the first episode only: the later ones check that both streams continue alike.
        episode_seed = seed if episode == 0 else None
        g_obs, g_info = gym_env.reset(seed=episode_seed)
        p_obs, p_info = par.reset(seed=episode_seed)
        np.testing.assert_array_equal(np.stack([p_obs[a] for a in par.possible_agents]), g_obs)
        np.testing.assert_array_equal(np.stack([p_info[a]["world_position"] for a in par.agents]), g_info["world_positions"])
        while True:
            joint = policy(g_obs, rng, mode)
            g_obs, g_reward, g_term, g_trunc, g_info = gym_env.step(joint)
            agents = par.agents
            p_obs, p_reward, p_term, p_trunc, p_info = par.step({a: joint[i] for i, a in enumerate(agents)})
            assert list(p_obs) == agents
            np.testing.assert_array_equal(np.stack([p_obs[a] for a in agents]), g_obs)
            local = np.array([p_info[a]["local_reward"] for a in agents])
            np.testing.assert_array_equal(local, g_info["local_rewards"])
            global_reward = g_info["global_reward"]
            assert all(p_info[a]["global_reward"] == global_reward for a in agents)
            np.testing.assert_array_equal([p_reward[a] for a in agents], g_info["local_rewards"] + global_reward)
            assert g_reward == pytest.approx(global_reward + local.sum(), rel=1e-12, abs=1e-12)
            assert set(p_term.values()) == {g_term} and set(p_trunc.values()) == {g_trunc}
            np.testing.assert_array_equal([p_info[a]["exceeded"] for a in agents], g_info["exceeded"])
            for key in (*SHARED_KEYS, "algebraic_connectivity", "biconnected"):
                assert (key in p_info[agents[0]]) == (key in g_info), key
                if key in g_info:
                    assert all(p_info[a][key] == g_info[key] for a in agents), key
            np.testing.assert_array_equal(np.stack([p_info[a]["world_position"] for a in agents]), g_info["world_positions"])
            np.testing.assert_array_equal(
                np.stack([p_info[a]["world_velocity_command"] for a in agents]), g_info["world_velocity_commands"]
            )
            np.testing.assert_array_equal(par.state(), g_obs.reshape(-1))
            if g_term or g_trunc:
                assert par.agents == []
                if g_info["is_success"] or g_info["boundary_failure"]:
                    outcomes.add("success" if g_info["is_success"] else "boundary_failure")
                outcomes.add("truncated" if g_trunc else "terminated")
                break
            assert par.agents == par.possible_agents
    np.testing.assert_array_equal(par.track, gym_env.track)
    return outcomes


@pytest.mark.parametrize("link_dropout", [0.0, 0.3])
@pytest.mark.parametrize("action_mode", ACTION_MODES)
def test_same_transitions_as_gym_env(action_mode: str, link_dropout: float) -> None:
    config = {"action_mode": action_mode, "link_dropout": link_dropout, "max_steps": 80}
    outcomes = _run_both({**config, "boundary": "fail"}, [_toward_navigator, _straight_ahead, _random], seed=11)
    outcomes |= _run_both({**config, "boundary": "rebound"}, [_random, _toward_navigator], seed=12)
    # The runs went through every way an episode ends (the polar policy flies at random and never connects).
    expected = {"boundary_failure", "terminated", "truncated"} | ({"success"} if action_mode != "polar" else set())
    assert expected <= outcomes


def test_seeding() -> None:
    par = parallel_env()
    first, _ = par.reset(seed=5)
    again, _ = par.reset(seed=5)
    other, _ = par.reset(seed=6)
    assert all(np.array_equal(first[a], again[a]) for a in par.agents)
    assert not all(np.array_equal(first[a], other[a]) for a in par.agents)
    # The seed is gymnasium's: the parallel env and UAVClusterEnv start alike, and so does a fresh env.
    np.testing.assert_array_equal(np.stack(list(first.values())), UAVClusterEnv().reset(seed=5)[0])
    np.testing.assert_array_equal(np.stack(list(parallel_env().reset(seed=5)[0].values())), np.stack(list(first.values())))


# ----------------------------------------------------------------------------- bad input and configuration


def test_config_keywords() -> None:
    par = parallel_env(config=ClusterConfig(n_uavs=3, max_steps=7), boundary="fail")
    assert par.config == ClusterConfig(n_uavs=3, max_steps=7, boundary="fail")
    assert par.max_num_agents == 3
    with pytest.raises(TypeError, match="n_uav"):
        parallel_env(n_uav=3)
    with pytest.raises(ValueError, match="n_uavs"):
        parallel_env(n_uavs=1)
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="ansi")
    assert env(n_uavs=4).unwrapped.config.n_uavs == 4


def test_bad_actions_raise() -> None:
    par = parallel_env(n_uavs=3, max_steps=2)
    with pytest.raises(RuntimeError, match="reset"):
        par.step(dict.fromkeys(par.possible_agents, 0))
    par.reset(seed=0)
    with pytest.raises(ValueError, match=r"missing \['uav_2'\]"):
        par.step({"uav_0": 0, "uav_1": 0})
    with pytest.raises(ValueError, match=r"not live \['uav_9'\]"):
        par.step({"uav_0": 0, "uav_1": 0, "uav_2": 0, "uav_9": 0})
    with pytest.raises(ValueError, match="uav_1 must be an integer"):
        par.step({"uav_0": 0, "uav_1": 1.0, "uav_2": 0})
    with pytest.raises(ValueError, match="uav_2 must have shape"):
        par.step({"uav_0": 0, "uav_1": 1, "uav_2": [0]})
    with pytest.raises(ValueError, match=r"\[0, 6\)"):
        par.step({"uav_0": 0, "uav_1": 6, "uav_2": 0})
    with pytest.raises(TypeError, match="dict"):
        par.step([0, 0, 0])  # type: ignore[arg-type]
    # A rejected action does not advance the episode: it still ends after max_steps = 2 steps.
    assert par.step({a: np.int32(1) for a in par.agents})[3] == dict.fromkeys(par.possible_agents, False)
    assert par.step(dict.fromkeys(par.agents, 1))[3] == dict.fromkeys(par.possible_agents, True)
    assert par.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        par.step({})

    box = parallel_env(n_uavs=2, action_mode="polar")
    box.reset(seed=0)
    with pytest.raises(ValueError, match="uav_0 must have shape"):
        box.step({"uav_0": np.zeros(2), "uav_1": np.zeros(3)})
    with pytest.raises(ValueError, match=r"NaN|finite"):
        box.step({"uav_0": np.array([0.0, np.nan, 0.0]), "uav_1": np.zeros(3)})
    with pytest.raises(ValueError, match="floats"):
        box.step({"uav_0": np.zeros(3, dtype=np.int64), "uav_1": np.zeros(3, dtype=np.int64)})


def test_copies_and_supersuit_step_as_the_original() -> None:
    # SuperSuit's concat_vec_envs copies the env it is given; a copy must step as the original
    import copy
    import pickle

    from sb3_demaddpg.cluster.shared import make_shared_ppo_env

    rng = np.random.default_rng(0)
    original = parallel_env(n_uavs=5, max_steps=25)
    original.reset(seed=3)
    copies = [pickle.loads(pickle.dumps(original)), copy.deepcopy(original)]
    for _ in range(10):
        actions = {agent: int(rng.integers(6)) for agent in original.agents}
        expected = original.step(actions)
        for twin in copies:
            for got, want in zip(twin.step(actions), expected):  # obs, rewards, terminations, truncations, infos
                for agent in want:
                    if isinstance(want[agent], dict):
                        assert got[agent].keys() == want[agent].keys()
                        for key in want[agent]:
                            np.testing.assert_array_equal(got[agent][key], want[agent][key], err_msg=key)
                    else:
                        np.testing.assert_array_equal(got[agent], want[agent])
    assert expected[4]["uav_0"]["n_components"] > 1

    # Every entry of the SuperSuit VecEnv of 2 clusters (cluster c from seed 7 + c) steps as a fresh parallel env
    vec = make_shared_ppo_env(2, seed=7, n_uavs=5, max_steps=25)
    singles = [parallel_env(n_uavs=5, max_steps=25) for _ in range(2)]
    obs = vec.reset()
    for c, single in enumerate(singles):
        single_obs, _ = single.reset(seed=7 + c)
        np.testing.assert_array_equal(obs[5 * c : 5 * c + 5], np.stack([single_obs[a] for a in single.agents]))
    for _ in range(10):
        joint = rng.integers(0, 6, 10)
        obs, rewards, dones, infos = vec.step(joint)
        for c, single in enumerate(singles):
            single_obs, single_rewards, *_, single_infos = single.step({f"uav_{i}": int(joint[5 * c + i]) for i in range(5)})
            np.testing.assert_array_equal(obs[5 * c : 5 * c + 5], np.stack([single_obs[f"uav_{i}"] for i in range(5)]))
            np.testing.assert_allclose(rewards[5 * c : 5 * c + 5], [single_rewards[f"uav_{i}"] for i in range(5)], rtol=1e-6)
            assert infos[5 * c]["n_components"] == single_infos["uav_0"]["n_components"]
        assert not dones.any()

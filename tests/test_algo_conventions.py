"""SB3 conventions: save/load, set_env, callbacks, TensorBoard, progress bar, device, seeding, VecNormalize, export."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from joint_envs import FAST, GatherEnv, make_gather_vec_env
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback, StopTrainingOnRewardThreshold
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3
from sb3_demaddpg.common.buffers import MultiAgentReplayBuffer

th.set_num_threads(1)
TESTS_DIR = os.path.dirname(__file__)


@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG, MATD3])
def test_save_load_fresh_process_and_inplace(algo, tmp_path):
    env = make_gather_vec_env(2, discrete=True)
    model = algo("MlpPolicy", env, **FAST).learn(150)
    path = tmp_path / "model.zip"
    model.save(path)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(50, 3, 2)).astype(np.float32)
    np.save(tmp_path / "obs.npy", obs)
    expected, _ = model.predict(obs)
    code = (
        f"import numpy as np, sb3_demaddpg; m = sb3_demaddpg.{algo.__name__}.load({str(path)!r}); "
        f"np.save({str(tmp_path / 'act.npy')!r}, m.predict(np.load({str(tmp_path / 'obs.npy')!r}))[0])"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    np.testing.assert_array_equal(np.load(tmp_path / "act.npy"), expected)

    loaded = algo.load(path, env=env)
    # targets and optimisers came back
    for key, value in model.policy.state_dict().items():
        th.testing.assert_close(loaded.policy.state_dict()[key], value)
    for name in loaded._get_torch_save_params()[0][1:]:
        original = model.get_parameters()[name]["state"]
        restored = loaded.get_parameters()[name]["state"]
        assert original.keys() == restored.keys() and len(original) > 0
        for k in original:
            th.testing.assert_close(restored[k]["exp_avg"], original[k]["exp_avg"])
    assert loaded.share_parameters == model.share_parameters
    loaded.learn(60, reset_num_timesteps=False)


def test_save_load_keeps_algorithm_options(tmp_path):
    model = DEMADDPG(
        "MlpPolicy",
        make_gather_vec_env(1, discrete=False),
        local_critics="single",
        local_weight=0.3,
        share_parameters=True,
        **FAST,
    )
    model.save(tmp_path / "m")
    loaded = DEMADDPG.load(tmp_path / "m")
    assert (loaded.local_critics, loaded.local_weight, loaded.share_parameters) == ("single", 0.3, True)
    assert loaded.local_critic.n_critics == 1 and loaded.actor.n_nets == 1
    maddpg = MADDPG("MlpPolicy", make_gather_vec_env(1), reward="individual", share_parameters=True, **FAST)
    maddpg.save(tmp_path / "m2")
    loaded2 = MADDPG.load(tmp_path / "m2")
    assert loaded2.reward == "individual" and loaded2.critic.agent_id


def test_replay_buffer_save_load_resume(tmp_path):
    env = make_gather_vec_env(2, discrete=True)
    model = DEMADDPG("MlpPolicy", env, **FAST).learn(100)
    model.save(tmp_path / "m")
    model.save_replay_buffer(tmp_path / "rb")
    loaded = DEMADDPG.load(tmp_path / "m", env=env)
    loaded.load_replay_buffer(tmp_path / "rb")
    assert isinstance(loaded.replay_buffer, MultiAgentReplayBuffer)
    for field in ("observations", "next_observations", "actions", "rewards", "local_rewards", "global_rewards", "dones"):
        np.testing.assert_array_equal(getattr(loaded.replay_buffer, field), getattr(model.replay_buffer, field))
    pos = loaded.replay_buffer.pos
    loaded.learn(40, reset_num_timesteps=False)
    assert loaded.replay_buffer.pos == pos + 20 and loaded.num_timesteps == 140


@pytest.mark.parametrize("fill", [10, 250])
def test_replay_buffer_pickles_only_its_filled_rows(fill):
    import pickle

    space = spaces.Box(-1, 1, (3, 2), dtype=np.float32)
    buffer = MultiAgentReplayBuffer(200 if fill > 200 else 100_000, space, spaces.MultiDiscrete([4] * 3), "cpu", n_envs=2)
    rng = np.random.default_rng(0)
    for _ in range(fill):
        infos = [{"local_rewards": rng.random(3), "global_reward": 1.0, "TimeLimit.truncated": True}] * 2
        action = np.eye(4, dtype=np.float32)[rng.integers(0, 4, (2, 3))]
        buffer.add(rng.random((2, 3, 2)), rng.random((2, 3, 2)), action, rng.random(2), np.ones(2), infos)
    data = pickle.dumps(buffer)
    loaded = pickle.loads(data)
    if fill < 200:  # 10 of 50,000 rows: the file holds the 10
        assert not buffer.full and len(data) < 100_000
    else:
        assert buffer.full and buffer.pos == 50
    assert (loaded.pos, loaded.full) == (buffer.pos, buffer.full)
    for field in MultiAgentReplayBuffer._STORAGE:
        np.testing.assert_array_equal(getattr(loaded, field), getattr(buffer, field))
    loaded.add(*(np.zeros((2, 3, 2)),) * 2, np.zeros((2, 3, 4), np.float32), np.zeros(2), np.zeros(2), infos)
    assert loaded.pos == buffer.pos + 1


def test_set_env_and_subproc_vec_env():
    model = MADDPG("MlpPolicy", make_gather_vec_env(2), **FAST).learn(60)
    env = SubprocVecEnv([lambda: GatherEnv(), lambda: GatherEnv()])
    try:
        model.set_env(env)
        model.learn(60)
    finally:
        env.close()
    with pytest.raises((ValueError, AssertionError)):
        model.set_env(make_gather_vec_env(2, n_agents=4))


def test_callbacks_checkpoint_eval_success_and_stop(tmp_path):
    model = DEMADDPG("MlpPolicy", make_gather_vec_env(2), **FAST)
    checkpoint = CheckpointCallback(save_freq=50, save_path=str(tmp_path / "ckpt"), save_replay_buffer=True)
    stop = StopTrainingOnRewardThreshold(reward_threshold=-1e9)
    eval_cb = EvalCallback(
        make_gather_vec_env(1, seed=5),
        eval_freq=50,
        n_eval_episodes=3,
        callback_on_new_best=stop,
        log_path=str(tmp_path),
        verbose=0,
    )
    model.learn(1_000, callback=[checkpoint, eval_cb])
    assert model.num_timesteps < 1_000  # stopped by the reward threshold
    assert len(eval_cb.evaluations_successes) >= 1 and len(eval_cb.evaluations_successes[0]) == 3
    assert any(name.endswith(".zip") for name in os.listdir(tmp_path / "ckpt"))
    assert any("replay_buffer" in name for name in os.listdir(tmp_path / "ckpt"))


@pytest.mark.parametrize("algo", [DEMADDPG, MADDPG, MATD3])
def test_tensorboard_tags(algo, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    model = algo("MlpPolicy", make_gather_vec_env(2), tensorboard_log=str(tmp_path), **FAST)
    model.learn(300, log_interval=1, progress_bar=True)
    run_dir = tmp_path / os.listdir(tmp_path)[0]
    acc = EventAccumulator(str(run_dir))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    expected = {
        "rollout/success_rate",
        "rollout/ep_len_mean",
        "rollout/ep_rew_mean",
        "rollout/ep_global_reward_mean",
        "rollout/ep_local_reward_mean",
        "rollout/exceed_rate",
        "train/actor_loss",
    }
    expected |= {"train/global_critic_loss", "train/local_critic_loss"} if algo is DEMADDPG else {"train/critic_loss"}
    assert expected <= tags, expected - tags
    # the decomposition adds up to the team return
    last = {tag: acc.Scalars(tag)[-1].value for tag in ("rollout/ep_rew_mean", "rollout/ep_global_reward_mean")}
    local = acc.Scalars("rollout/ep_local_reward_mean")[-1].value
    assert last["rollout/ep_rew_mean"] == pytest.approx(last["rollout/ep_global_reward_mean"] + local, abs=1e-3)


def test_device_auto():
    model = DEMADDPG("MlpPolicy", make_gather_vec_env(1), device="auto", **FAST)
    expected = "cuda" if th.cuda.is_available() else "cpu"
    assert model.device.type == expected
    assert all(p.device.type == expected for p in model.policy.parameters())


@pytest.mark.parametrize("discrete", [True, False])
def test_seed_makes_runs_reproducible(discrete):
    def run(seed: int):
        model = DEMADDPG("MlpPolicy", make_gather_vec_env(2, seed=seed, discrete=discrete), **{**FAST, "seed": seed})
        model.learn(200)
        return [p.detach().clone() for p in model.policy.parameters()]

    first, second, other = run(3), run(3), run(4)
    assert all(th.equal(a, b) for a, b in zip(first, second))
    assert not all(th.equal(a, b) for a, b in zip(first, other))


def test_vec_normalize():
    with pytest.raises(ValueError, match="norm_reward"):
        DEMADDPG("MlpPolicy", VecNormalize(make_gather_vec_env(2)), **FAST)
    model = DEMADDPG("MlpPolicy", VecNormalize(make_gather_vec_env(2), norm_reward=False), **FAST).learn(100)
    with pytest.raises(ValueError, match="norm_reward"):
        model.set_env(VecNormalize(make_gather_vec_env(2)))


@pytest.mark.parametrize("share_parameters", [False, True])
@pytest.mark.parametrize("discrete", [True, False])
def test_export_actor_matches_policy(discrete, share_parameters, tmp_path):
    env = make_gather_vec_env(1, discrete=discrete)
    model = MADDPG("MlpPolicy", env, share_parameters=share_parameters, **FAST).learn(80)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(40, 3, 2)).astype(np.float32)
    actions, _ = model.predict(obs)
    for i in range(3):
        module = model.policy.export_actor(i)
        module.save(str(tmp_path / f"actor{i}.pt"))
        reloaded = th.jit.load(str(tmp_path / f"actor{i}.pt"))
        out = reloaded(th.as_tensor(obs[:, i])).numpy()
        if discrete:
            np.testing.assert_array_equal(out, actions[:, i])
            assert reloaded(th.as_tensor(obs[0, i])).item() == actions[0, i]
        else:
            np.testing.assert_allclose(out, actions[:, i], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="agent"):
        model.policy.export_actor(3)


def test_action_noise_shape():
    env = make_gather_vec_env(2, discrete=False)
    good = NormalActionNoise(mean=np.zeros((3, 2)), sigma=0.2 * np.ones((3, 2)))
    DEMADDPG("MlpPolicy", env, action_noise=good, **FAST).learn(80)
    bad = NormalActionNoise(mean=np.zeros(6), sigma=0.2 * np.ones(6))
    with pytest.raises(ValueError, match=r"action_noise.*\(3, 2\)"):
        DEMADDPG("MlpPolicy", env, action_noise=bad, **FAST)
    with pytest.raises(ValueError, match="action_noise"):
        DEMADDPG("MlpPolicy", make_gather_vec_env(1, discrete=True), action_noise=good, **FAST)


class _FlatEnv(gym.Env):
    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


BOX_OBS = spaces.Box(-1, 1, (3, 2), np.float32)


@pytest.mark.parametrize(
    "observation_space,action_space,match",
    [
        (spaces.Box(-1, 1, (6,), np.float32), spaces.MultiDiscrete([5] * 3), "observation_space"),
        (BOX_OBS, spaces.Discrete(5), "action_space"),
        (BOX_OBS, spaces.MultiDiscrete([5, 1, 4]), "action_space"),  # an agent with one move has no choice
        (BOX_OBS, spaces.MultiDiscrete([5] * 4), "action_space"),
        (BOX_OBS, spaces.Box(-1, 1, (4, 2), np.float32), "action_space"),
        (BOX_OBS, spaces.Box(-1, 1, (6,), np.float32), "action_space"),
    ],
)
def test_bad_spaces_are_refused(observation_space, action_space, match):
    env = DummyVecEnv([lambda: _FlatEnv(observation_space, action_space)])
    for algo in (DEMADDPG, MADDPG):
        with pytest.raises(ValueError, match=match):
            algo("MlpPolicy", env, **FAST)


def test_bad_hyperparameters_are_refused():
    env = make_gather_vec_env(1)
    cases = [
        (MADDPG, {"reward": "local"}, "reward"),
        (DEMADDPG, {"local_critic": "sac"}, "local_critic"),
        (DEMADDPG, {"joint_actions": "all"}, "joint_actions"),
        (DEMADDPG, {"local_weight": -1.0}, "local_weight"),
        (DEMADDPG, {"tau": 1.5}, "tau"),
        (MADDPG, {"gamma": 1.5}, "gamma"),
        (MADDPG, {"gumbel_temperature": 0.0}, "gumbel_temperature"),
        (MADDPG, {"exploration_noise": 2.0}, "exploration_noise"),
        (MADDPG, {"max_grad_norm": 0.0}, "max_grad_norm"),
        (MADDPG, {"batch_size": 0}, "batch_size"),
        (MADDPG, {"policy_kwargs": {"net_arch": {"actor": [8]}}}, "net_arch"),
        (DEMADDPG, {"policy_kwargs": {"net_arch": {"pi": [-4]}}}, r"net_arch\['pi'\] must be a list of hidden layer sizes"),
        (MADDPG, {"policy_kwargs": {"net_arch": [64, 0]}}, r"net_arch\['pi'\] must be"),
        (DEMADDPG, {"policy_kwargs": {"net_arch": {"local_qf": [8.5]}}}, r"net_arch\['local_qf'\]"),
    ]
    for algo, kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            algo("MlpPolicy", env, **{**FAST, **kwargs})
    with pytest.raises(TypeError):
        DEMADDPG("MlpPolicy", env, learning_rat=1e-3)  # a typo is not silently ignored


def test_missing_decomposed_rewards_are_refused():
    env = make_gather_vec_env(1, decomposed=False)
    for algo, kwargs in ((DEMADDPG, {}), (MADDPG, {"reward": "individual"})):
        model = algo("MlpPolicy", env, **FAST, **kwargs)
        with pytest.raises(ValueError, match=r"local_rewards.*global_reward"):
            model.learn(10)
    MADDPG("MlpPolicy", env, reward="team", **FAST).learn(60)  # the team reward needs no decomposition


def test_replay_buffer_layout_and_timeouts():
    obs_space = spaces.Box(-1, 1, (3, 2), np.float32)
    buffer = MultiAgentReplayBuffer(10, obs_space, spaces.MultiDiscrete([5] * 3), device="cpu", n_envs=2)
    assert buffer.observations.shape == (5, 2, 3, 2) and buffer.actions.shape == (5, 2, 3, 5)
    assert buffer.local_rewards.shape == (5, 2, 3) and buffer.global_rewards.shape == (5, 2)
    assert buffer.observations.flags["C_CONTIGUOUS"]
    one_hot = np.eye(5, dtype=np.float32)[np.zeros((2, 3), dtype=int)]
    infos = [
        {"local_rewards": np.ones(3), "global_reward": 2.0, "TimeLimit.truncated": True},
        {"local_rewards": np.ones(3), "global_reward": 2.0},
    ]
    buffer.add(np.zeros((2, 3, 2)), np.zeros((2, 3, 2)), one_hot, np.array([5.0, 5.0]), np.array([1.0, 1.0]), infos)
    samples = buffer._get_samples(np.zeros(200, dtype=int))
    env0 = samples.dones[:, 0] == 0  # the truncated env's transitions are not terminal
    assert 0 < env0.sum() < 200
    np.testing.assert_array_equal(samples.local_rewards.numpy(), 1.0)
    np.testing.assert_array_equal(samples.global_rewards.numpy(), 2.0)
    with pytest.raises(ValueError, match="action"):
        buffer.add(np.zeros((2, 3, 2)), np.zeros((2, 3, 2)), np.zeros((2, 3)), np.zeros(2), np.zeros(2), infos)
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        MultiAgentReplayBuffer(10, obs_space, spaces.MultiDiscrete([5] * 3), optimize_memory_usage=True)


def test_predict_refuses_an_observation_that_is_not_finite():
    env = make_gather_vec_env(2)
    model = MADDPG("MlpPolicy", env, **FAST)
    obs = env.reset()
    model.predict(obs)  # finite: fine
    obs[1, 0, 1] = np.nan
    with pytest.raises(ValueError, match=r"observation must be finite; it holds nan at index \[1, 0, 1\]"):
        model.predict(obs)
    obs[1, 0, 1] = np.inf
    with pytest.raises(ValueError, match="observation must be finite"):
        model.policy.predict(obs)


@pytest.mark.parametrize("saver, loader", [(DEMADDPG, MADDPG), (MADDPG, DEMADDPG), (MADDPG, MATD3), (MATD3, MADDPG)])
def test_load_names_the_algorithm_a_file_holds(saver, loader, tmp_path):
    env = make_gather_vec_env(1)
    saver("MlpPolicy", env, **FAST).save(tmp_path / "model")
    with pytest.raises(ValueError, match=f"holds a {saver.__name__} model .*load it with {saver.__name__}.load, not"):
        loader.load(tmp_path / "model.zip", env=env)
    assert isinstance(saver.load(tmp_path / "model", env=env), saver)  # the suffix may be left out, as in SB3


def test_the_former_local_critic_spelling_is_a_deprecated_alias(tmp_path):
    import json
    import zipfile

    env = make_gather_vec_env(1, discrete=False)
    with pytest.warns(DeprecationWarning, match="local_critic='ddpg' is deprecated: use local_critics='single'"):
        model = DEMADDPG("MlpPolicy", env, local_critic="ddpg", **FAST)
    assert model.local_critics == "single" and model.local_critic.n_critics == 1
    with pytest.raises(ValueError, match=r"local_critic \(deprecated: local_critics\) must be 'ddpg' or 'td3', got 'sac'"):
        DEMADDPG("MlpPolicy", env, local_critic="sac", **FAST)
    with pytest.raises(ValueError, match="local_critic='td3' and local_critics='single' disagree"):
        DEMADDPG("MlpPolicy", env, local_critic="td3", local_critics="single", **FAST)
    with pytest.raises(ValueError, match="local_critics must be 'single' or 'twin', got 'td3'"):
        DEMADDPG("MlpPolicy", env, local_critics="td3", **FAST)  # type: ignore[arg-type]
    # A zip written before the rename names the mode local_critic_mode, in the former spelling
    model.save(tmp_path / "new.zip")
    with zipfile.ZipFile(tmp_path / "new.zip") as new, zipfile.ZipFile(tmp_path / "old.zip", "w") as old:
        for item in new.infolist():
            content = new.read(item)
            if item.filename == "data":
                data = json.loads(content)
                del data["local_critics"]
                data["local_critic_mode"] = "ddpg"
                content = json.dumps(data).encode()
            old.writestr(item, content)
    loaded = DEMADDPG.load(tmp_path / "old.zip")
    assert loaded.local_critics == "single" and loaded.local_critic.n_critics == 1
    assert "local_critic_mode" not in loaded.__dict__

"""Both algorithms x every action mode x 1/4 envs x shared/per-agent networks x MADDPG reward modes."""

import numpy as np
import pytest
import torch as th
from joint_envs import FAST, make_gather_vec_env

from sb3_demaddpg import DEMADDPG, MADDPG

th.set_num_threads(1)

CONFIGS = [
    (DEMADDPG, {}),
    (DEMADDPG, {"local_critic": "td3"}),
    (DEMADDPG, {"joint_actions": "policy"}),
    (MADDPG, {"reward": "team"}),
    (MADDPG, {"reward": "individual"}),
]


@pytest.mark.parametrize("algo,kwargs", CONFIGS, ids=lambda x: getattr(x, "__name__", str(x)))
@pytest.mark.parametrize("discrete", [True, False], ids=["discrete", "box"])
@pytest.mark.parametrize("n_envs", [1, 4])
@pytest.mark.parametrize("share_parameters", [False, True], ids=["per_agent", "shared"])
def test_learn_predict(algo, kwargs, discrete, n_envs, share_parameters):
    env = make_gather_vec_env(n_envs, discrete=discrete)
    model = algo("MlpPolicy", env, share_parameters=share_parameters, **FAST, **kwargs)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(120)
    assert model._n_updates > 0
    # every network was updated
    assert all(not th.equal(b, p) for b, p in zip(before, model.policy.parameters()))
    obs = env.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (n_envs, *env.action_space.shape)
    assert env.action_space.contains(action[0])
    # unbatched observation
    single, _ = model.predict(obs[0])
    assert single.shape == env.action_space.shape
    np.testing.assert_allclose(single, action[0], rtol=1e-5, atol=1e-6)
    # the buffer stores one-hot discrete actions / [-1, 1] continuous actions
    stored = model.replay_buffer.actions[: model.replay_buffer.pos]
    assert stored.shape[1:] == (n_envs, 3, 5 if discrete else 2)
    if discrete:
        np.testing.assert_array_equal(stored.sum(-1), 1.0)
        assert set(np.unique(stored)) == {0.0, 1.0}
    else:
        assert np.all(np.abs(stored) <= 1.0)

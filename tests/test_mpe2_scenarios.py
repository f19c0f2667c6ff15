"""Every locked MPE2 scenario by its PettingZoo id: both algorithms train, save, reload in a fresh process, act the same."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from joint_envs import fresh_process_json
from stable_baselines3.common.env_util import make_vec_env

from sb3_demaddpg import DEMADDPG, MADDPG, pettingzoo_id
from sb3_demaddpg.pettingzoo.teams import TEAMS_FILE

th.set_num_threads(1)

SCENARIOS = [
    "simple_v3",
    "simple_spread_v4",
    "simple_reference_v3",
    "simple_speaker_listener_v4",
    "simple_adversary_v3",
    "simple_tag_v4",
    "simple_push_v3",
    "simple_crypto_v3",
    "simple_world_comm_v3",
    "collect_treasure_v1",
    "simple_formation_v2",
    "simple_line_v2",
]

RELOAD = """
import json, sys
import numpy as np
from sb3_demaddpg import DEMADDPG, MADDPG
obs = np.asarray(json.loads(sys.argv[1]), dtype=np.float32)
actions = {}
for name, algo in (("maddpg", MADDPG), ("demaddpg", DEMADDPG)):
    model = algo.load(sys.argv[2] + "/" + name + ".zip", buffer_size=1)
    actions[name] = model.predict(obs)[0].tolist()
print(json.dumps(actions))
"""


def test_the_list_is_the_team_table():
    assert sorted(SCENARIOS) == sorted(yaml.safe_load(TEAMS_FILE.read_text()))


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_scenario_trains_saves_and_reloads_in_a_fresh_process(scenario, tmp_path):
    env_id = pettingzoo_id(f"mpe2.{scenario}")
    continuous = SCENARIOS.index(scenario) % 2 == 1  # half the scenarios with Box actions
    env_kwargs = {"max_cycles": 25, "continuous_actions": continuous}
    env = make_vec_env(env_id, n_envs=2, seed=0, env_kwargs=env_kwargs)
    joint = env.envs[0].unwrapped
    assert joint.action_space.shape[0] == joint.observation_space.shape[0] == len(joint.possible_agents)
    obs = env.reset()
    expected = {}
    for name, algo in (("maddpg", MADDPG), ("demaddpg", DEMADDPG)):
        model = algo("MlpPolicy", env, learning_starts=100, batch_size=32, buffer_size=1_000, seed=0).learn(300)
        assert model._n_updates > 0 and model.team_names == list(joint.team_names)
        actions, _ = model.predict(obs)
        assert all(env.action_space.contains(row) for row in actions)
        expected[name] = actions.tolist()
        model.save(tmp_path / name)
    reloaded = fresh_process_json(RELOAD, json.dumps(obs.tolist()), str(tmp_path))
    for name in expected:
        np.testing.assert_allclose(reloaded[name], expected[name], rtol=1e-6, atol=1e-6)
    assert gym.spec(env_id).kwargs == {"module": f"mpe2.{scenario}"}

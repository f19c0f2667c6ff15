"""Runs that learn from the planner: ``demonstrations: <env steps>`` in a run's hyperparameters, recorded for the run."""

import pickle

import numpy as np
import pytest
import torch as th

from sb3_demaddpg import make_cluster_vec_env
from sb3_demaddpg.cluster import planner_demonstrations, record_demonstrations
from sb3_demaddpg.experiments import RunSpec, run, runner

th.set_num_threads(1)

ENV = {"n_uavs": 3, "max_steps": 12}
FAST = {"learning_starts": 40, "batch_size": 32, "policy_kwargs": "dict(net_arch=[32])"}


def test_planner_demonstrations_fly_a_copy_of_the_training_env():
    env = make_cluster_vec_env(4, seed=0, **ENV)
    before = np.asarray(env.reset()).copy()
    demos = planner_demonstrations(env, 40, seed=3)
    assert demos.size() == 10 and demos.n_envs == 4
    # the training env was not stepped: its next step starts from its reset, as that of a twin never recorded from
    twin = make_cluster_vec_env(4, seed=0, **ENV)
    assert np.array_equal(np.asarray(twin.reset()), before)
    moves = np.zeros((4, 3), dtype=np.int64)
    assert np.array_equal(np.asarray(env.step(moves)[0]), np.asarray(twin.step(moves)[0]))
    same = record_demonstrations(make_cluster_vec_env(4, **ENV), 10, seed=3)
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "local_rewards", "global_rewards"):
        assert np.array_equal(getattr(demos, name), getattr(same, name)), name


@pytest.mark.parametrize(
    ("env_steps", "match"),
    [(41, "a multiple of the 4 clusters"), (2, r"int of env steps >= the 4 clusters"), (True, "int of env steps")],
)
def test_planner_demonstrations_refuse_a_count_by_name(env_steps, match):
    with pytest.raises(ValueError, match=match):
        planner_demonstrations(make_cluster_vec_env(4, **ENV), env_steps, seed=0)


def test_planner_demonstrations_need_a_uav_task():
    with pytest.raises(ValueError, match="must be a ClusterVecEnv"):
        planner_demonstrations(object(), 40, seed=0)


def test_a_run_with_demonstrations_starts_with_them_and_resumes_with_them(tmp_path, monkeypatch):
    hyperparams = {**FAST, "demonstrations": 80, "bc_weight": 1.0}
    spec = RunSpec("demaddpg", seed=5, budget=240, eval_interval=80, hyperparams=hyperparams, env_kwargs=ENV,
                   n_envs=4, eval_episodes=4)  # fmt: skip
    original = runner._Session.evaluate

    class Crash(Exception):
        pass

    def crashing(self, steps):
        row = original(self, steps)
        if steps == 160:
            raise Crash  # the run stops after its checkpoint at 80 env steps
        return row

    monkeypatch.setattr(runner._Session, "evaluate", crashing)
    with pytest.raises(Crash):
        run(spec, tmp_path)
    monkeypatch.setattr(runner._Session, "evaluate", original)
    result = run(spec, tmp_path)  # a saved model holds no demonstrations: the resumed session records them again
    assert result.status == "resumed" and result.steps == 240
    with (result.run_dir / "replay_buffer.pkl").open("rb") as file:
        buffer = pickle.load(file)
    demos = planner_demonstrations(make_cluster_vec_env(4, **ENV), 80, seed=5)
    # the replay buffer starts with the planner's 20 vectorised steps, then the model's own rollouts
    assert np.array_equal(buffer.observations[:20], demos.observations)
    assert np.array_equal(buffer.actions[:20], demos.actions)
    assert not np.array_equal(buffer.actions[20:40], demos.actions)


def test_a_resumed_run_with_demonstrations_needs_its_seed(tmp_path):
    spec = RunSpec("demaddpg", seed=5, budget=80, eval_interval=80, hyperparams={**FAST, "demonstrations": 40},
                   env_kwargs=ENV, n_envs=4, eval_episodes=2)  # fmt: skip
    result = run(spec, tmp_path)
    with pytest.raises(ValueError, match="resumes with its seed"):
        spec.adapter.load_model(result.run_dir / "model.zip", make_cluster_vec_env(4, **ENV), spec.hyperparams)

"""The planner's demonstrations: recorded as the algorithms store their own rollouts, and prefilled into a model's buffer."""

import numpy as np
import pytest

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, make_cluster_vec_env
from sb3_demaddpg.cluster import record_demonstrations
from sb3_demaddpg.common.buffers import MultiAgentReplayBuffer
from uav_cluster import PrivilegedController

HOLD = {"n_uavs": 4, "cube_size": 60.0, "max_steps": 30, "task": "hold", "losses": 2, "loss_window": (2, 12)}


class FixedMoves(PrivilegedController):
    """Every UAV of cluster b makes move (b + step) mod 6: a privileged controller whose actions are known."""

    def __init__(self) -> None:
        self.begun: list[list[int]] = []

    def begin(self, sim, indices):
        self.begun.append([int(i) for i in indices])

    def act(self, sim):
        return (np.arange(sim.num_clusters)[:, None] + sim.steps[:, None] + np.zeros(sim.n_uavs, dtype=np.int64)) % 6


@pytest.mark.parametrize("fields", [{"n_uavs": 4}, HOLD], ids=["v0", "hold with losses"])
def test_a_recorded_step_is_the_step_taken_through_the_vec_env(fields):
    """The rows the recorder writes equal what a model's own rollout stores for the same actions on the same env."""
    controller = FixedMoves()
    demos = record_demonstrations(make_cluster_vec_env(3, **fields), 40, controller=controller, seed=0)
    assert demos.size() == 40 and demos.n_envs == 3
    model = DEMADDPG("MlpPolicy", make_cluster_vec_env(3, **fields), learning_starts=10_000, buffer_size=120, seed=0)
    # the model's own rollout, its actions replaced by the controller's moves
    replay = FixedMoves()
    sim = model.env.sim  # type: ignore[attr-defined]

    def moves(*args, **kwargs):
        action = replay.act(sim)
        buffer_action = np.eye(6, dtype=np.float32)[action]
        if model._last_alive is not None:
            buffer_action[~model._last_alive] = 0.0
        return action, buffer_action

    model._sample_action = moves  # type: ignore[method-assign]
    model.learn(120)
    ours = model.replay_buffer
    assert ours.size() == 40
    for name in ours._storage(ours.__dict__):
        np.testing.assert_array_equal(getattr(demos, name)[:40], getattr(ours, name)[:40], err_msg=name)
    assert demos.agents_leave == bool(fields.get("losses"))
    # the controller is told of every episode that starts: all at the reset, then each one after its predecessor ended
    ended = sorted(int(i) for i in np.flatnonzero(demos.dones[:40].any(axis=0)))
    assert controller.begun[0] == [0, 1, 2] and sorted({i for b in controller.begun[1:] for i in b}) == ended


def test_demonstrations_prefill_the_buffer_and_end_as_truncations():
    env = make_cluster_vec_env(2, n_uavs=4, seed=1)
    demos = record_demonstrations(env, 25, controller=FixedMoves())
    model = MADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=4, seed=2), demonstrations=demos, buffer_size=200, seed=0)
    buffer = model.replay_buffer
    assert buffer.pos == 25 and not buffer.full
    np.testing.assert_array_equal(buffer.observations[:25], demos.observations[:25])
    np.testing.assert_array_equal(buffer.timeouts[24], np.maximum(demos.timeouts[24], 1.0 - demos.dones[24]))
    model.learn(20)  # goes on after them
    assert buffer.pos == 35 and (buffer.observations[25:35] != 0).any()
    assert "demonstrations" in model._excluded_save_params()


def test_demonstrations_must_match_the_model():
    demos = record_demonstrations(make_cluster_vec_env(2, n_uavs=4), 10, controller=FixedMoves(), seed=0)
    with pytest.raises(ValueError, match=r"number of envs 2, this model has 3"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(3, n_uavs=4), demonstrations=demos)
    with pytest.raises(ValueError, match=r"observation space .* this model has"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=5), demonstrations=demos)
    with pytest.raises(ValueError, match=r"action space \(action mode\)"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=4, action_mode="cartesian"), demonstrations=demos)
    with pytest.raises(ValueError, match=r"demonstrations hold 20 transitions, more than buffer_size=10"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=4), demonstrations=demos, buffer_size=10)
    with pytest.raises(ValueError, match=r"demonstrations must be a MultiAgentReplayBuffer or None, got list"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=4), demonstrations=[1])


def test_the_recorder_refuses_what_the_planner_cannot_fly():
    from mpe2 import simple_tag_v4
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_demaddpg import PettingZooJointEnv

    with pytest.raises(ValueError, match=r"env must be a ClusterVecEnv"):
        record_demonstrations(make_vec_env(lambda: PettingZooJointEnv(simple_tag_v4.parallel_env()), 1), 5)
    with pytest.raises(ValueError, match=r"discrete action mode.*'cartesian'"):
        record_demonstrations(make_cluster_vec_env(1, n_uavs=4, action_mode="cartesian"), 5)
    with pytest.raises(ValueError, match=r"n_steps must be an int >= 1"):
        record_demonstrations(make_cluster_vec_env(1, n_uavs=4), 0)


def test_the_planner_records_its_flight():
    demos = record_demonstrations(make_cluster_vec_env(2, n_uavs=4, seed=3), 30)
    assert isinstance(demos, MultiAgentReplayBuffer) and demos.size() == 30
    assert demos.dones[:30].sum() >= 1  # the planner connects within 30 steps
    assert np.allclose(demos.actions[:30].sum(axis=-1), 1.0)  # one move per UAV, one-hot


@pytest.mark.parametrize("cls", [MADDPG, DEMADDPG, MATD3])
def test_the_cloning_term_is_the_q_filtered_cross_entropy_on_demonstrations(cls, tmp_path):
    import torch as th
    from stable_baselines3.common.logger import configure

    demos = record_demonstrations(make_cluster_vec_env(2, n_uavs=3), 30, controller=FixedMoves(), seed=0)
    kwargs = {"demonstrations": demos, "learning_starts": 16, "batch_size": 8, "seed": 0}
    model = cls("MlpPolicy", make_cluster_vec_env(2, n_uavs=3), bc_weight=0.5, **kwargs)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(40)
    model.logger.dump(model.num_timesteps)
    assert "train/bc_loss" in (tmp_path / "progress.csv").read_text().splitlines()[0]
    data = model.replay_buffer.sample(8)
    np.random.seed(3)
    with_cloning = model._actor_loss(data.observations, data.actions)
    model.bc_weight = 0.0
    without = model._actor_loss(data.observations, data.actions)
    np.random.seed(3)
    demo = demos.sample(8)
    with th.no_grad():
        logits = model.actor.raw(demo.observations) / model.gumbel_temperature
        values = model._category_values(demo.observations, demo.actions, None, update_spreads=False)
        p = th.softmax(logits, dim=-1)
        keep = ((demo.actions * values).sum(-1) > (p * values).sum(-1)).float()  # (batch, n)
        cross_entropy = -(demo.actions * th.log_softmax(logits, dim=-1)).sum(-1)
        per_agent = (cross_entropy * keep).sum(0) / keep.sum(0).clamp(min=1)
    th.testing.assert_close(with_cloning - without, 0.5 * per_agent.sum(), rtol=1e-5, atol=1e-6)


def test_the_cloning_term_needs_demonstrations_and_the_expected_gradient():
    demos = record_demonstrations(make_cluster_vec_env(1, n_uavs=3), 5, controller=FixedMoves(), seed=0)
    with pytest.raises(ValueError, match=r"bc_weight > 0 clones demonstrations: give demonstrations="):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=3), bc_weight=1.0)
    with pytest.raises(ValueError, match=r"bc_weight > 0 .* discrete_gradient='expected'.*'gumbel'"):
        DEMADDPG(
            "MlpPolicy", make_cluster_vec_env(1, n_uavs=3), bc_weight=1.0, demonstrations=demos, discrete_gradient="gumbel"
        )
    with pytest.raises(ValueError, match=r"bc_weight"):
        DEMADDPG("MlpPolicy", make_cluster_vec_env(1, n_uavs=3), bc_weight=-1.0, demonstrations=demos)


def test_a_loaded_model_clones_again_only_with_its_demonstrations(tmp_path):
    demos = record_demonstrations(make_cluster_vec_env(2, n_uavs=3), 30, controller=FixedMoves(), seed=0)
    kwargs = {"learning_starts": 16, "batch_size": 8, "seed": 0}
    model = DEMADDPG("MlpPolicy", make_cluster_vec_env(2, n_uavs=3), demonstrations=demos, bc_weight=0.5, **kwargs)
    model.learn(40)
    model.save(tmp_path / "model.zip")
    loaded = DEMADDPG.load(tmp_path / "model.zip", env=make_cluster_vec_env(2, n_uavs=3))
    assert loaded.bc_weight == 0.5 and loaded.demonstrations is None  # the zip holds the weight, not the buffer
    with pytest.raises(ValueError, match=r"load it with demonstrations="):
        loaded.learn(20, reset_num_timesteps=False)
    again = DEMADDPG.load(tmp_path / "model.zip", env=make_cluster_vec_env(2, n_uavs=3), demonstrations=demos)
    again.learn(20, reset_num_timesteps=False)
    assert again.num_timesteps == 60

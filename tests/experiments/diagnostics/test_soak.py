"""The soak's recorder and checks: memory and loss records written into a run folder, the figures read back."""

from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_demaddpg import DEMADDPG, make_cluster_vec_env
from sb3_demaddpg.experiments import EVAL_COLUMNS, RunSpec
from sb3_demaddpg.experiments.diagnostics import soak
from sb3_demaddpg.experiments.run.files import read_rows, write_rows
from sb3_demaddpg.experiments.run.runner import run

th.set_num_threads(1)

FAST = {"learning_starts": 40, "batch_size": 32, "buffer_size": 800, "policy_kwargs": "dict(net_arch=[32])"}


def test_the_buffer_bytes_are_its_filled_part():
    model = DEMADDPG("MlpPolicy", make_cluster_vec_env(4, n_uavs=3, max_steps=12), buffer_size=800, learning_starts=40)
    buffer = model.replay_buffer
    allocated = sum(v.nbytes for v in vars(buffer).values() if isinstance(v, np.ndarray))
    assert soak.buffer_bytes(buffer) == (0, allocated)
    model.learn(100)
    slots = model.num_timesteps // 4  # of the buffer's 200
    assert 0 < slots < 200 and soak.buffer_bytes(buffer) == (allocated * slots // 200, allocated)
    model.learn(1000)
    assert buffer.full and soak.buffer_bytes(buffer) == (allocated, allocated)


def test_the_recorder_writes_memory_and_losses_through_the_runner(tmp_path: Path):
    spec = RunSpec(
        "demaddpg", 0, 400, 100, hyperparams=FAST, env_kwargs={"n_uavs": 3, "max_steps": 12}, n_envs=4, eval_episodes=5
    )
    run_dir = spec.run_dir(tmp_path)
    run(spec, tmp_path, callback=soak.SoakRecorder(run_dir, session=0, interval=160))
    memory = read_rows(run_dir / "memory.csv")
    assert [int(row["steps"]) for row in memory] == [0, 160, 320, 400]  # the start, each interval, the end
    assert all(float(row["rss_mb"]) > 50 for row in memory)
    assert float(memory[0]["buffer_mb"]) == 0.0 < float(memory[-1]["buffer_mb"]) <= float(memory[-1]["buffer_allocated_mb"])
    losses = read_rows(run_dir / "losses.csv")
    assert [int(row["steps"]) for row in losses] == [160, 320, 400]
    assert sum(int(row["train_rounds"]) for row in losses) > 0 and all(row["nonfinite_rounds"] == "0" for row in losses)


def test_the_checks_find_a_missing_or_repeated_evaluation_and_a_drop(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(soak, "EVAL_INTERVAL", 96)
    spec = soak.soak_spec(budget=288)
    run_dir = spec.run_dir(tmp_path)
    run_dir.mkdir(parents=True)

    def evaluations(points: list[tuple[int, float]]) -> dict:
        rows = [{**dict.fromkeys(EVAL_COLUMNS, 0), "steps": s, "success_rate": v} for s, v in points]
        write_rows(run_dir / "evaluations.csv", EVAL_COLUMNS, rows, append=False)
        return soak.check(tmp_path, budget=288)

    good = evaluations([(0, 0.0), (96, 0.8), (192, 0.6), (288, 0.9)])
    assert good["rows_once"] and good["rows_all"] and good["stable"] and good["first_high_step"] == 96
    repeated = evaluations([(0, 0.0), (96, 0.8), (96, 0.8), (192, 0.6), (288, 0.9)])
    assert not repeated["rows_once"] and not repeated["rows_all"]
    assert not evaluations([(0, 0.0), (192, 0.8), (288, 0.9)])["rows_all"]
    assert not evaluations([(0, 0.0), (96, 0.8), (192, 0.4), (288, 0.9)])["stable"]


def test_the_soak_refuses_a_tuning_or_grid_seed():
    with pytest.raises(ValueError, match="must not be the tuning seed"):
        soak.soak_spec(seed=105)
    assert soak.soak_spec().hyperparams["buffer_size"] == soak.BUFFER_SIZE

"""The runner on Ray: a local Ray instance runs a grid as run_grid's own pool does, resumes a killed run, refuses bad input."""

import csv
import json
import os
import re
import signal
import socket
import subprocess
import threading
import time

import pytest

from sb3_demaddpg.experiments import RunSpec, run_grid
from sb3_demaddpg.experiments.dispatch.ray_tasks import check_address, read_folder, write_folder

pytestmark = pytest.mark.xdist_group("ray")  # one Ray instance per xdist worker that runs these tests

FAST = {"learning_starts": 0, "batch_size": 32, "buffer_size": 4000}
TIME_COLUMNS = ("wall_time_s", "train_time_s")


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="the ray extra is part of the tests extra")  # never skipped under make test
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    yield ray
    ray.shutdown()


def spec(algo="demaddpg", seed=0, budget=480, hyperparams=None):
    return RunSpec(
        algo,
        seed=seed,
        budget=budget,
        eval_interval=160,
        hyperparams={**FAST, **(hyperparams or {})},
        env_kwargs={"n_uavs": 4},
        n_envs=4,
        eval_episodes=3,
    )


def table(path, drop=TIME_COLUMNS):
    with path.open() as file:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(file)]


def test_a_grid_on_ray_writes_the_csvs_of_the_same_grid_in_one_process(ray_local, tmp_path):
    specs = [spec(algo, seed) for algo in ("demaddpg", "maddpg") for seed in (0, 1)]
    on_ray = run_grid(specs, tmp_path / "ray", ray="local")
    here = run_grid(specs, tmp_path / "here", workers=1)
    assert [r.status for r in on_ray] == ["trained"] * 4
    assert [r.run_dir for r in on_ray] == [s.run_dir(tmp_path / "ray") for s in specs]
    for s in specs:
        ray_dir, own_dir = s.run_dir(tmp_path / "ray"), s.run_dir(tmp_path / "here")
        assert table(ray_dir / "evaluations.csv") == table(own_dir / "evaluations.csv")
        assert table(ray_dir / "episodes.csv") == table(own_dir / "episodes.csv")
        assert json.loads((ray_dir / "spec.json").read_text()) == json.loads((own_dir / "spec.json").read_text())
        assert (ray_dir / "model.zip").is_file() and (ray_dir / "replay_buffer.pkl").is_file()
    assert [r.final["success_rate"] for r in on_ray] == [r.final["success_rate"] for r in here]
    # run again: every run is skipped, from the driver's folder
    assert [r.status for r in run_grid(specs, tmp_path / "ray", ray="local")] == ["skipped"] * 4
    assert all((s.run_dir(tmp_path / "ray") / "replay_buffer.pkl").is_file() for s in specs)  # left where they were


def _kill_the_task_once_it_checkpointed(run_dir, killed):
    """Kill the Ray worker that trains the run once the driver holds one of its checkpoints."""
    deadline = time.time() + 120
    while time.time() < deadline:
        state = run_dir / "state.json"
        if state.is_file() and json.loads(state.read_text())["steps"] > 0:
            pids = subprocess.run(["pgrep", "-f", "ray::_task"], capture_output=True, text=True).stdout.split()
            if pids:
                for pid in pids:
                    os.kill(int(pid), signal.SIGKILL)
                killed.append(pids)
                return
        time.sleep(0.05)


def test_a_killed_worker_s_run_resumes_from_its_checkpoint_with_every_evaluation_once(ray_local, tmp_path):
    long = spec(budget=3200, hyperparams={"train_freq": 1})
    killed: list[list[str]] = []
    watcher = threading.Thread(target=_kill_the_task_once_it_checkpointed, args=(long.run_dir(tmp_path), killed))
    watcher.start()
    (result,) = run_grid([long], tmp_path, ray="local")
    watcher.join()
    assert killed, "the watcher found no Ray task to kill"
    assert result.status == "resumed" and result.steps == 3200
    state = json.loads((result.run_dir / "state.json").read_text())
    assert state["finished"] and state["sessions"] == 2
    steps = [int(row["steps"]) for row in table(result.run_dir / "evaluations.csv")]
    assert steps == list(range(0, 3201, 160))
    episodes = [int(row["episode"]) for row in table(result.run_dir / "episodes.csv")]
    assert episodes == list(range(1, len(episodes) + 1))


def test_a_run_on_ray_refuses_a_folder_with_other_settings(ray_local, tmp_path):
    run_grid([spec(budget=160)], tmp_path, ray="local")
    folder = re.escape(str(spec().run_dir(tmp_path)))  # the driver's folder, not a node's copy
    with pytest.raises(RuntimeError, match=rf"{folder} holds a run with other settings \(hyperparams: \{{'batch_size': 32"):
        run_grid([spec(budget=160, hyperparams={"batch_size": 16})], tmp_path, ray="local")


def test_an_address_that_does_not_answer_fails_within_seconds_and_names_it():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]  # closed once the socket is
    start = time.perf_counter()
    with pytest.raises(ConnectionError, match=f"no Ray Client server answers at ray://127.0.0.1:{port}"):
        run_grid([spec()], "unused", ray=f"ray://127.0.0.1:{port}")
    assert time.perf_counter() - start < 10
    for bad in ("127.0.0.1:6379", "ray://nohost", "ray://:10001"):
        with pytest.raises(ValueError, match=r"ray must be 'local', 'auto' or 'ray://<host>:<port>'"):
            check_address(bad)
    with pytest.raises(ValueError, match="gpus_per_run=1 asks Ray for GPUs"):
        run_grid([spec()], "unused", gpus_per_run=1)


def test_a_run_folder_travels_as_its_files(tmp_path):
    folder = tmp_path / "run"
    (folder / "snapshots").mkdir(parents=True)
    (folder / "model.zip").write_bytes(b"model")
    (folder / "snapshots" / "model_10.zip").write_bytes(b"early")
    (folder / "lock").write_bytes(b"")
    files = read_folder(folder)
    assert files == {"model.zip": b"model", "snapshots/model_10.zip": b"early"}
    copy = tmp_path / "copy"
    write_folder(copy, files)
    (copy / "replay_buffer.pkl").write_bytes(b"gone next time")
    write_folder(copy, {"model.zip": b"newer"})
    assert read_folder(copy) == {"model.zip": b"newer"}


def test_a_suites_tuning_on_ray_records_every_candidate_once(ray_local, tmp_path):
    import dataclasses

    import optuna

    from sb3_demaddpg.experiments.suites.suite import SuiteTask
    from sb3_demaddpg.experiments.suites.sweep.suite import SUITE

    small = {algo: {name: {**c, **FAST} for name, c in list(SUITE.candidates[algo].items())[:2]} for algo in SUITE.learners}
    suite = dataclasses.replace(
        SUITE, learners=("maddpg",), candidates={"maddpg": small["maddpg"]}, budget=128, eval_interval=64, eval_episodes=3,
        tasks={"v0": SuiteTask(env_kwargs={"n_uavs": 3, "max_steps": 10})},
    )  # fmt: skip
    best = suite.tune(tmp_path, workers=2, verbose=0, ray="local")
    study = optuna.load_study(study_name="maddpg-sweep", storage=suite.storage(tmp_path, "maddpg", "v0"))
    complete = study.get_trials(states=[optuna.trial.TrialState.COMPLETE])
    assert sorted(t.user_attrs["candidate"] for t in complete) == sorted(small["maddpg"]) and len(study.trials) == 2
    assert best["v0"]["maddpg"] in small["maddpg"]
    suite.tune(tmp_path, workers=2, verbose=0, ray="local")  # finished: nothing run or recorded again
    assert len(optuna.load_study(study_name="maddpg-sweep", storage=suite.storage(tmp_path, "maddpg", "v0")).trials) == 2


def test_without_ray_the_pool_works_and_ray_asks_for_the_extra(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ImportError, match=r"needs Ray: pip install 'sb3-demaddpg\[ray\]'"):
        run_grid([spec(budget=160)], tmp_path, ray="local")
    assert [r.status for r in run_grid([spec(budget=160)], tmp_path, workers=1)] == ["trained"]

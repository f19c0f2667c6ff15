"""Optuna studies several workers share: SQLite with heartbeats, no duplicate trials, a dead worker's trial retried."""

import os
import pickle
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from sb3_demaddpg.experiments.tuning.studies import METRIC_ATTR, open_study, optuna_storage

# A worker like the zoo's: it opens the study through open_study and optimizes until MaxTrialsCallback says stop. Its
# objective runs only the enqueued trials (a trial drawn by the sampler, once the queue is empty, is pruned)
WORKER = textwrap.dedent(
    """
    import os, sys, time
    import optuna
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState
    from sb3_demaddpg.experiments.tuning.studies import open_study, optuna_storage

    url, total, sleep = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(optuna_storage(url, heartbeat_interval=1, grace_period=2), "sweep", "score")

    def objective(trial):
        if "candidate" not in trial.user_attrs:
            raise optuna.TrialPruned("the queue is empty")
        trial.set_user_attr("worker", os.getpid())
        time.sleep(sleep)
        return trial.suggest_float("x", 0.0, 100.0)  # the enqueued value

    counted = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.PRUNED)
    study.optimize(objective, callbacks=[MaxTrialsCallback(total, states=counted)])
    """
)


def start_worker(url: str, total: int, sleep: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", WORKER, url, str(total), str(sleep)])


def enqueue(url: str, n: int) -> optuna.Study:
    study = open_study(url, "sweep", "score")
    for x in range(n):
        study.enqueue_trial({"x": float(x)}, user_attrs={"candidate": f"c{x}"})
    return study


def candidates_of(study: optuna.Study, state: TrialState) -> list[str]:
    return sorted(t.user_attrs["candidate"] for t in study.get_trials(states=[state]))


def test_storages_and_the_refusal_of_a_study_with_another_direction_or_metric(tmp_path: Path) -> None:
    assert isinstance(optuna_storage(str(tmp_path / "a.log")), optuna.storages.JournalStorage)
    database = optuna_storage(f"sqlite:///{tmp_path / 'a.db'}", heartbeat_interval=7, grace_period=30)
    assert isinstance(database, optuna.storages.RDBStorage) and database.get_heartbeat_interval() == 7
    for bad in ("", "study.json", None):
        with pytest.raises(ValueError, match=r"storage must be a journal file path ending in \.log"):
            optuna_storage(bad)  # type: ignore[arg-type]
    url = f"sqlite:///{tmp_path / 'b.db'}"
    study = open_study(url, "s", "success_score")
    assert study.user_attrs[METRIC_ATTR] == "success_score" and study.direction.name == "MAXIMIZE"
    assert open_study(url, "s", "success_score").study_name == "s"
    with pytest.raises(ValueError, match=r"study 's' exists with direction 'maximize' and metric 'success_score'; this sweep "
                       r"minimizes 'success_score'"):  # fmt: skip
        open_study(url, "s", "success_score", direction="minimize")
    with pytest.raises(ValueError, match=r"this sweep maximizes 'mean_reward'"):
        open_study(url, "s", "mean_reward")
    optuna.create_study(study_name="older", storage=url)  # no metric recorded: it takes the sweep's
    assert open_study(url, "older", "mean_reward", direction="minimize").user_attrs[METRIC_ATTR] == "mean_reward"
    with pytest.raises(ValueError, match="metric 'mean_reward'; this sweep minimizes 'success_score'"):
        open_study(url, "older", "success_score", direction="minimize")


def test_a_study_another_worker_creates_between_the_look_and_the_create_is_loaded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    storage = optuna_storage(str(tmp_path / "race.log"))
    first = open_study(storage, "s", "success_score")  # the other worker's, made first
    first.enqueue_trial({"x": 1.0})
    real = optuna.get_all_study_summaries
    looks = []

    def before_it_exists(*args, **kwargs):  # this worker looked before the other one created the study
        looks.append(1)
        return [] if len(looks) == 1 else real(*args, **kwargs)

    monkeypatch.setattr(optuna, "get_all_study_summaries", before_it_exists)
    study = open_study(storage, "s", "success_score")
    assert len(looks) == 2 and study.user_attrs[METRIC_ATTR] == "success_score"
    assert len(study.get_trials(deepcopy=False)) == 1  # the same study, with the other worker's trial


def test_a_sqlite_transaction_holds_the_write_lock_from_its_first_read_also_unpickled(tmp_path: Path) -> None:
    path = tmp_path / "sweep.db"
    storage = optuna_storage(f"sqlite:///{path}")
    for copy in (storage, pickle.loads(pickle.dumps(storage))):
        with copy.engine.connect() as connection:  # type: ignore[attr-defined]
            connection.exec_driver_sql("SELECT count(*) FROM trials").scalar()
            other = sqlite3.connect(path, timeout=0)
            with pytest.raises(sqlite3.OperationalError, match="locked"):
                other.execute("BEGIN IMMEDIATE")  # another writer must wait for this reader's transaction
            other.close()
        assert copy.get_all_studies() == []  # the storage itself still reads and writes
    with sqlite3.connect(path, timeout=0) as other:
        other.execute("BEGIN IMMEDIATE")  # free once the transactions ended


def test_workers_on_one_sqlite_study_run_every_queued_trial_once_and_train_nothing_else(tmp_path: Path) -> None:
    # Four workers racing for 40 short trials: each pops trials between the others' reads and writes, and counts
    # trials for MaxTrialsCallback while another takes the last waiting one
    url = f"sqlite:///{tmp_path / 'sweep.db'}"
    enqueue(url, 40)
    workers = [start_worker(url, 40, 0.01) for _ in range(4)]
    assert [w.wait(timeout=240) for w in workers] == [0] * 4
    study = optuna.load_study(study_name="sweep", storage=url)
    assert candidates_of(study, TrialState.COMPLETE) == sorted(f"c{x}" for x in range(40))  # each once
    others = [t for t in study.trials if t.state != TrialState.COMPLETE]
    assert all(t.state == TrialState.PRUNED and not t.params and "candidate" not in t.user_attrs for t in others)
    assert len({t.user_attrs["worker"] for t in study.get_trials(states=[TrialState.COMPLETE])}) >= 2


def test_a_dead_workers_trial_is_retried_by_a_live_one_once_its_heartbeats_stop(tmp_path: Path) -> None:
    path = tmp_path / "sweep.db"
    url = f"sqlite:///{path}"
    study = enqueue(url, 3)
    doomed = start_worker(url, 3, 60.0)

    def heartbeats() -> int:  # Optuna takes a running trial without any heartbeat for a live one
        with sqlite3.connect(path, timeout=60) as database:
            return database.execute("SELECT count(*) FROM trial_heartbeats").fetchone()[0]

    deadline = time.time() + 60
    while not heartbeats() and time.time() < deadline:
        time.sleep(0.1)
    (running,) = study.get_trials(states=[TrialState.RUNNING])
    os.kill(doomed.pid, signal.SIGKILL)
    doomed.wait()
    # within the grace period the trial still counts as live
    assert study.get_trials(states=[TrialState.RUNNING])[0].number == running.number
    time.sleep(3)  # past the grace period of 2 s
    assert start_worker(url, 3, 0.1).wait(timeout=120) == 0
    assert candidates_of(study, TrialState.COMPLETE) == ["c0", "c1", "c2"]
    (failed,) = study.get_trials(states=[TrialState.FAIL])
    assert failed.number == running.number
    complete = study.get_trials(states=[TrialState.COMPLETE])
    retried = [t for t in complete if t.system_attrs.get("failed_trial") == failed.number]
    assert len(retried) == 1 and retried[0].user_attrs["candidate"] == running.user_attrs["candidate"]


@pytest.mark.parametrize("storage", ["notadb://x/y", "study.txt", ""])
def test_a_storage_of_no_known_form_is_refused_naming_the_forms(storage):
    with pytest.raises(
        ValueError, match=r"storage must be a journal file path ending in \.log, or a database URL: sqlite:///"
    ):
        optuna_storage(storage)

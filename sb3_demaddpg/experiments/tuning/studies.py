"""
Optuna studies that several hosts can share: a journal file for one machine, or a database (SQLite, PostgreSQL,
MySQL) for many, with heartbeats.

- ``<path>.log``: Optuna's journal file. One machine's workers share it; it has no heartbeats, so a trial whose
  worker died stays RUNNING until the sweep's next start on that machine fails it (``tune``'s study preparation).
- A database URL (``sqlite:///study.db``, ``postgresql://user:password@host/db``): an ``RDBStorage`` whose workers
  record a heartbeat every :data:`HEARTBEAT_S` seconds. A trial without one for :data:`GRACE_S` seconds is failed by
  the next worker that asks for a trial, on any host, and a retry callback enqueues it again with
  the same parameters (at most :data:`MAX_RETRY` times; Optuna's ``RetryHeartbeatStaleTrialCallback``). A live
  trial of another host is never touched. Optuna counts only a trial with a heartbeat as stale: a worker killed
  between taking a trial and its first heartbeat (the heartbeat thread's start) leaves that trial RUNNING.
- SQLite (:class:`SQLiteStorage`): every transaction takes the database's write lock when it begins (``BEGIN
  IMMEDIATE``), so Optuna's read-then-write steps are atomic: two workers cannot both pop one enqueued trial.
  SQLite ignores the row locks (``SELECT ... FOR UPDATE``) Optuna relies on elsewhere, and Python's ``sqlite3``
  begins a transaction only at the first write, so without this a worker that reads a WAITING trial between another
  worker's read and write runs it a second time. Every connection waits up to :data:`SQLITE_TIMEOUT_S` seconds for
  the lock (SQLite's ``busy_timeout``) instead of failing at once with "database is locked"; a wait longer than that
  still raises ``sqlalchemy.exc.OperationalError``. SQLite suits the workers of one machine or a shared disk with
  working locks; across machines use PostgreSQL.

:func:`open_study` refuses a study that exists with another direction or metric.
"""

from __future__ import annotations

from typing import Any, Literal

import optuna
import sqlalchemy
from optuna.storages.journal import JournalFileBackend

try:  # Optuna 4.9 renamed the callback
    from optuna.storages import RetryHeartbeatStaleTrialCallback as RetryCallback
except ImportError:  # pragma: no cover - Optuna before 4.9
    from optuna.storages import RetryFailedTrialCallback as RetryCallback

HEARTBEAT_S = 60
"""Seconds between a running trial's heartbeats (database storages)."""
GRACE_S = 180
"""Seconds without a heartbeat after which a running trial counts as dead."""
MAX_RETRY = 3
"""Times a dead trial's parameters are enqueued again."""
SQLITE_TIMEOUT_S = 60.0
"""Seconds an SQLite connection waits for the database's lock."""
STORAGE_FORMS = "a journal file path ending in .log, or a database URL: sqlite:///<file>.db, postgresql://<user>@<host>/<db>"
"""The forms of a storage, for the messages that refuse another."""
METRIC_ATTR = "metric"
"""The study's user attribute that names what its values measure."""


class SQLiteStorage(optuna.storages.RDBStorage):
    """
    Optuna's ``RDBStorage`` on SQLite whose transactions each hold the database's write lock from their first
    statement (``BEGIN IMMEDIATE``), also in a copy unpickled on another process (a Ray task's). The arguments are
    ``RDBStorage``'s.
    """

    def __init__(self, url: str, **kwargs: Any) -> None:
        if not url.startswith("sqlite"):
            raise ValueError(f"SQLiteStorage takes an sqlite:/// URL, got {url!r}")
        super().__init__(url, **kwargs)
        _begin_immediate(self.engine)

    def __setstate__(self, state: dict[Any, Any]) -> None:
        super().__setstate__(state)
        _begin_immediate(self.engine)


def _begin_immediate(engine: sqlalchemy.engine.Engine) -> None:
    """Make every transaction of ``engine`` (pysqlite) begin with ``BEGIN IMMEDIATE`` (SQLAlchemy's pysqlite recipe)."""

    def no_implicit_begin(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # sqlite3 emits no BEGIN of its own; the listener below does

    def begin(connection: sqlalchemy.engine.Connection) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    sqlalchemy.event.listen(engine, "connect", no_implicit_begin)
    sqlalchemy.event.listen(engine, "begin", begin)
    engine.dispose()  # the connections opened while the tables were made lack the first listener


def is_database(storage: str) -> bool:
    """Whether ``storage`` is a database URL (``<dialect>://...``) rather than a journal file."""
    return "://" in storage


def optuna_storage(
    storage: str, heartbeat_interval: int = HEARTBEAT_S, grace_period: int = GRACE_S, max_retry: int = MAX_RETRY
) -> optuna.storages.BaseStorage:
    """
    The Optuna storage of ``storage`` (module docstring): a journal file for a ``.log`` path, an ``RDBStorage`` with
    heartbeats and retries for a database URL.

    :param storage: a ``.log`` path or a database URL
    :param heartbeat_interval: seconds between heartbeats (database)
    :param grace_period: seconds without a heartbeat before a trial counts as dead (database)
    :param max_retry: times a dead trial is enqueued again (database)
    """
    if not isinstance(storage, str) or not storage:
        raise ValueError(f"storage must be {STORAGE_FORMS}, got {storage!r}")
    if not is_database(storage):
        if not storage.endswith(".log"):
            raise ValueError(f"storage must be {STORAGE_FORMS}, got {storage!r}")
        return optuna.storages.JournalStorage(JournalFileBackend(storage))
    kwargs: dict[str, Any] = {
        "heartbeat_interval": heartbeat_interval,
        "grace_period": grace_period,
        "heartbeat_stale_trial_callback": RetryCallback(max_retry=max_retry),
    }
    try:
        dialect = sqlalchemy.engine.make_url(storage).get_dialect()
    except (sqlalchemy.exc.ArgumentError, sqlalchemy.exc.NoSuchModuleError) as error:
        raise ValueError(f"storage must be {STORAGE_FORMS}, got {storage!r} ({error})") from None
    except ImportError as error:  # a known database whose driver is not installed
        raise ValueError(f"storage {storage!r} needs its database driver: {error}") from None
    if dialect.name == "sqlite":
        return SQLiteStorage(storage, engine_kwargs={"connect_args": {"timeout": SQLITE_TIMEOUT_S}}, **kwargs)
    return optuna.storages.RDBStorage(storage, **kwargs)


def open_study(
    storage: str | optuna.storages.BaseStorage,
    study_name: str,
    metric: str,
    direction: Literal["minimize", "maximize"] = "maximize",
    **kwargs: Any,
) -> optuna.Study:
    """
    Load the study ``study_name``, or create it with ``direction`` and ``metric`` (a user attribute); a
    ``ValueError`` naming both where it exists with another direction or metric. A study that records no metric (one
    written by rl-zoo3 itself or before metrics were recorded) is taken as measuring ``metric``, and records it.

    :param storage: a ``.log`` path, a database URL (:func:`optuna_storage`) or an Optuna storage
    :param study_name: the study
    :param metric: what the trials' values measure, e.g. ``"success_score"``
    :param direction: ``"maximize"`` or ``"minimize"``
    :param kwargs: more ``optuna.create_study`` keywords (``sampler``, ``pruner``)
    """
    if isinstance(storage, str):
        storage = optuna_storage(storage)
    names = {summary.study_name: summary for summary in optuna.get_all_study_summaries(storage, include_best_trial=False)}
    if study_name in names:
        existing = names[study_name]
        stored_direction = existing.direction.name.lower()
        stored_metric = existing.user_attrs.get(METRIC_ATTR, metric)  # a study written without one takes this one's
        if stored_direction != direction or stored_metric != metric:
            raise ValueError(
                f"study {study_name!r} exists with direction {stored_direction!r} and metric {stored_metric!r}; this sweep "
                f"{direction}s {metric!r}: give it another --study-name (or another storage)"
            )
        study = optuna.load_study(study_name=study_name, storage=storage, **kwargs)
        if METRIC_ATTR not in existing.user_attrs:
            study.set_user_attr(METRIC_ATTR, metric)
        return study
    try:
        study = optuna.create_study(study_name=study_name, storage=storage, direction=direction, **kwargs)
    except optuna.exceptions.DuplicatedStudyError:  # another worker created it between the look above and here
        return open_study(storage, study_name, metric, direction, **kwargs)
    study.set_user_attr(METRIC_ATTR, metric)
    return study

"""
Many runs on a Ray cluster: each run of :func:`~sb3_demaddpg.experiments.run.runner.run` is a Ray task, and the driver's
results folder stays the one place a run lives, whether or not the nodes share a disk.

- **Where a run lives.** A task trains in a fresh folder on its node. After each checkpoint (model, replay buffer,
  CSVs, state: a consistent set) it sends the run folder's files to a :class:`RunStore` actor, which keeps the
  latest set of every run; the driver writes each set it receives into ``<out_dir>/<run folder>``, replacing the
  last. A task that starts (or starts again, on any node, after its worker died: Ray retries it) takes the store's
  latest set, or the driver's folder as it was at submission, so it resumes from the last checkpoint with its
  replay buffer. The run folders' layout, the skipping of finished runs and the stored-settings check are the
  runner's own.
- **Resources.** A task asks for ``torch_threads`` CPUs and ``gpus_per_run`` GPUs.
- **Addresses.** ``"local"`` starts a Ray instance in this process (no dashboard, usage stats off, on 127.0.0.1);
  ``"auto"`` joins the cluster this node belongs to (``ray start``); ``"ray://host:port"`` connects through Ray
  Client (``ray[client]``). An address that does not answer fails within seconds, naming it.

Every node needs this package and its dependencies installed, as on the driver.
"""

from __future__ import annotations

import functools
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sb3_demaddpg.experiments.run.files import read_json
from sb3_demaddpg.experiments.run.runner import check_same_run
from sb3_demaddpg.experiments.run.spec import RunResult, RunSpec

if TYPE_CHECKING:
    pass

CONNECT_TIMEOUT_S = 5.0
"""Seconds a ``ray://`` address has to accept a connection."""
POLL_S = 2.0
"""Seconds between the driver's collections of the runs' checkpoints."""
MAX_RETRIES = 3
"""Times Ray starts a run's task again after its worker or node died."""
_SKIP = ("lock",)  # files a run folder holds that stay on their node


def _ray() -> Any:
    try:
        import ray
    except ImportError as error:
        raise ImportError("running a grid on Ray needs Ray: pip install 'sb3-demaddpg[ray]'") from error
    return ray


def read_folder(folder: Path) -> dict[str, bytes]:
    """
    Every file of a run folder (subfolders included, the lock file aside), by its path relative to the folder.

    :param folder: the run folder
    """
    if not folder.is_dir():
        return {}
    return {
        path.relative_to(folder).as_posix(): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file() and path.name not in _SKIP and not path.name.endswith(".tmp")
    }


def write_folder(folder: Path, files: dict[str, bytes]) -> None:
    """
    Make ``folder`` hold exactly ``files`` (the lock file aside): each written through a temporary file and moved
    into place, and files the set no longer has removed.

    :param folder: the run folder
    :param files: its files by relative path
    """
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
    for path in folder.rglob("*"):
        if path.is_file() and path.name not in _SKIP and path.relative_to(folder).as_posix() not in files:
            path.unlink()


def check_address(address: str) -> str:
    """
    ``address`` where it is ``"local"``, ``"auto"`` or ``"ray://host:port"``; for the last, a ``ConnectionError``
    naming it unless it accepts a TCP connection within :data:`CONNECT_TIMEOUT_S` seconds.

    :param address: the Ray address
    """
    if address in ("local", "auto"):
        return address
    if not (isinstance(address, str) and address.startswith("ray://")):
        raise ValueError(f"ray must be 'local', 'auto' or 'ray://<host>:<port>', got {address!r}")
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"ray must be 'local', 'auto' or 'ray://<host>:<port>', got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as error:
        raise ConnectionError(
            f"no Ray Client server answers at {address} within {CONNECT_TIMEOUT_S:.0f} s ({error}); start the head with "
            "`ray start --head --ray-client-server-port <port>` or check the address"
        ) from None
    return address


def connect(address: str, num_cpus: int | None = None) -> None:
    """
    Connect this process to Ray (nothing if it is connected already).

    :param address: ``"local"``, ``"auto"`` or ``"ray://host:port"`` (:func:`check_address`)
    :param num_cpus: CPUs of a ``"local"`` instance (None: Ray counts them)
    """
    check_address(address)
    if address == "local":
        # Ray turns 127.0.0.1 into this host's outward address, and its servers (GCS, raylet, workers) listen on every
        # interface, unless it runs as a one-machine instance: then all of them listen on 127.0.0.1. Read at its import.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    ray = _ray()
    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address == "local":
        ray.init(num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    else:
        try:
            ray.init(address=address, log_to_driver=False)
        except ConnectionError as error:
            raise ConnectionError(f"cannot connect to the Ray cluster at {address!r}: {error}") from error


@functools.cache
def _store_class() -> Any:
    ray = _ray()

    @ray.remote(num_cpus=0)
    class RunStore:
        """The latest checkpoint (a run folder's files) of every run, until the driver takes it."""

        def __init__(self) -> None:
            self.latest: dict[str, dict[str, bytes]] = {}
            self.new: set[str] = set()

        def seed(self, run: str, files: dict[str, bytes]) -> None:
            self.latest.setdefault(run, files)

        def get(self, run: str) -> dict[str, bytes]:
            return self.latest.get(run, {})

        def put(self, run: str, files: dict[str, bytes]) -> None:
            self.latest[run] = files
            self.new.add(run)

        def take(self) -> dict[str, dict[str, bytes]]:
            runs, self.new = self.new, set()
            return {run: self.latest[run] for run in runs}

        def forget(self, run: str) -> None:
            self.latest.pop(run, None)

    return RunStore


def _starting_set(folder: Path, spec: RunSpec) -> dict[str, bytes]:
    """
    The files a run's task starts from: all of its folder's, or, for a run that is finished at this budget (its task
    only skips it), its settings, state and CSVs, so that a grid of finished runs does not load their buffers.
    """
    state = read_json(folder / "state.json") or {}
    if state.get("finished") and (not spec.adapter.trains or 0 < spec.budget <= int(state.get("steps", 0))):
        return {name: data for name, data in read_folder(folder).items() if name.endswith((".json", ".csv"))}
    return read_folder(folder)


def _task(
    spec: RunSpec, run: str, store: Any, keep_buffer: bool, checkpoint_interval: int | None, torch_threads: int | None,
    verbose: int,
) -> RunResult:  # fmt: skip
    """One run in a fresh folder of its node, its checkpoints sent to the store."""
    ray = _ray()
    from sb3_demaddpg.experiments.run.runner import run as run_one

    local = Path(tempfile.mkdtemp(prefix="sb3_demaddpg_run_"))
    try:
        run_dir = spec.run_dir(local)
        write_folder(run_dir, ray.get(store.get.remote(run)))

        def send(folder: Path) -> None:
            ray.get(store.put.remote(run, read_folder(folder)))

        return run_one(
            spec, local, keep_buffer=keep_buffer, checkpoint_interval=checkpoint_interval, torch_threads=torch_threads,
            verbose=verbose, on_checkpoint=send,
        )  # fmt: skip
    finally:
        shutil.rmtree(local, ignore_errors=True)


def run_on_ray(
    specs: Sequence[RunSpec],
    out_dir: str | Path,
    address: str,
    keep: Sequence[bool],
    checkpoint_interval: int | None = None,
    torch_threads: int | None = 1,
    gpus_per_run: float = 0.0,
    num_cpus: int | None = None,
    verbose: int = 0,
    report: Callable[[int, RunResult], None] | None = None,
) -> list[str]:
    """
    Every spec as a Ray task (module docstring); the driver writes each checkpoint into ``out_dir``.

    :param specs: the runs (no two sharing a folder: :func:`~sb3_demaddpg.experiments.dispatch.pool.run_grid` checks it)
    :param out_dir: the driver's results folder
    :param address: ``"local"``, ``"auto"`` or ``"ray://host:port"``
    :param keep: each run's ``keep_buffer``
    :param checkpoint_interval: see :func:`~sb3_demaddpg.experiments.run.runner.run`
    :param torch_threads: torch threads of each run, and the CPUs its task asks for
    :param gpus_per_run: GPUs each task asks for
    :param num_cpus: CPUs of a ``"local"`` instance
    :param verbose: see :func:`~sb3_demaddpg.experiments.run.runner.run`
    :param report: called with each finished run's index and result (its ``run_dir`` the driver's folder)
    :return: the failures' messages
    """
    connect(address, num_cpus)  # before Ray's first import
    ray = _ray()
    out_dir = Path(out_dir)
    store = _store_class().remote()
    remote = ray.remote(_task).options(num_cpus=torch_threads or 1, num_gpus=gpus_per_run, max_retries=MAX_RETRIES)
    failures: list[str] = []
    pending = {}
    for i, spec in enumerate(specs):
        name = spec.run_dir("").as_posix()
        try:  # a folder of another run is refused here, naming the driver's folder
            stored = read_json(out_dir / name / "spec.json")
            if stored is not None:
                check_same_run(stored, spec, out_dir / name)
        except ValueError as error:
            failures.append(f"{spec.run_dir(out_dir)}: {type(error).__name__}: {error}")
            continue
        ray.get(store.seed.remote(name, _starting_set(out_dir / name, spec)))
        pending[remote.remote(spec, name, store, keep[i], checkpoint_interval, torch_threads, verbose)] = i

    def collect() -> None:
        for name, files in ray.get(store.take.remote()).items():
            write_folder(out_dir / name, files)

    while pending:
        done, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
        collect()
        for ref in done:
            i = pending.pop(ref)
            ray.get(store.forget.remote(specs[i].run_dir("").as_posix()))  # its last set is in out_dir now
            try:
                result = ray.get(ref)
            except Exception as error:  # the task's own exception, or its worker lost past MAX_RETRIES
                failures.append(f"{specs[i].run_dir(out_dir)}: {type(error).__name__}: {error}")
                continue
            if report is not None:
                report(i, result._replace(run_dir=specs[i].run_dir(out_dir)))
    collect()
    return failures


def _command(command: list[str]) -> int:
    """One command line on a node, its exit status."""
    import subprocess

    return subprocess.run(command, check=False).returncode

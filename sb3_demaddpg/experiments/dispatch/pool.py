"""
Many runs: :func:`run_grid` spreads them over worker processes, one torch thread each, finished ones skipped; or, with
``ray``, over a Ray cluster (:mod:`~sb3_demaddpg.experiments.dispatch.ray_tasks`).
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch as th

if TYPE_CHECKING:
    pass

from sb3_demaddpg.experiments.run.runner import run
from sb3_demaddpg.experiments.run.spec import RunResult, RunSpec, is_int


def _init_worker(torch_threads: int | None) -> None:
    if torch_threads is not None:
        th.set_num_threads(torch_threads)


def _run_pool(
    specs: list[RunSpec],
    out_dir: str | Path,
    workers: int,
    keeps: list[bool],
    kwargs: dict[str, Any],
    report: Callable[[int, RunResult], None],
) -> list[str]:
    """Every spec in this process (one worker) or a pool of spawned processes; the failures' messages."""
    failures: list[str] = []
    if workers == 1:
        for i, spec in enumerate(specs):
            try:
                report(i, run(spec, out_dir, keep_buffer=keeps[i], **kwargs))
            except Exception:
                failures.append(f"{spec.run_dir(out_dir)}:\n{traceback.format_exc()}")
                print(failures[-1], file=sys.stderr, flush=True)
        return failures
    torch_threads = kwargs["torch_threads"]
    context = get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker, initargs=(torch_threads,)) as pool:
        futures: dict[Future[RunResult], int] = {
            pool.submit(run, spec, out_dir, keep_buffer=keeps[i], **kwargs): i for i, spec in enumerate(specs)
        }
        for future, i in futures.items():
            try:
                report(i, future.result())
            except Exception as error:
                failures.append(f"{specs[i].run_dir(out_dir)}: {type(error).__name__}: {error}")
                print(failures[-1], file=sys.stderr, flush=True)
    return failures


def _checked_specs(specs: Sequence[RunSpec], out_dir: str | Path) -> list[RunSpec]:
    """The specs as a list; a ``TypeError`` for one that is not a spec, a ``ValueError`` for two that share a folder."""
    folders: dict[Path, RunSpec] = {}
    for spec in specs:
        if not isinstance(spec, RunSpec):
            raise TypeError(f"specs must be RunSpecs, got {type(spec).__name__}")
        folder = spec.run_dir(out_dir)
        if folder in folders:
            raise ValueError(f"two specs share the run folder {folder}: {folders[folder]} and {spec}")
        folders[folder] = spec
    return list(specs)


def run_grid(
    specs: Sequence[RunSpec],
    out_dir: str | Path,
    workers: int = 1,
    keep_buffer: bool | Callable[[RunSpec], bool] = True,
    checkpoint_interval: int | None = None,
    torch_threads: int | None = 1,
    verbose: int = 0,
    ray: str | None = None,
    gpus_per_run: float = 0.0,
) -> list[RunResult]:
    """
    :func:`run` every spec (finished runs are skipped, unfinished ones resumed), over ``workers`` processes.

    A failing run does not stop the others; once all are done, a ``RuntimeError`` lists the failures.

    :param specs: the runs; no two may share a run folder
    :param out_dir: the experiment's output folder
    :param workers: worker processes (1: in this process); with ``ray="local"``, the CPUs of the local Ray instance
    :param keep_buffer: see :func:`run`; or a function of the spec, for a grid that keeps the buffers of some runs
    :param checkpoint_interval: see :func:`run`
    :param torch_threads: torch threads of each worker
    :param verbose: 1: a line per evaluation and per finished run
    :param ray: None: the local process pool. ``"local"``, ``"auto"`` or ``"ray://host:port"``: every run a Ray task
        (:func:`~sb3_demaddpg.experiments.dispatch.ray_tasks.run_on_ray`), its checkpoints written into ``out_dir``
    :param gpus_per_run: GPUs each run's Ray task asks for (Ray only)
    :return: the results, in the order of ``specs``
    """
    if not (is_int(workers) and workers >= 1):
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    specs = _checked_specs(specs, out_dir)
    keeps = [bool(keep_buffer(spec) if callable(keep_buffer) else keep_buffer) for spec in specs]
    kwargs: dict[str, Any] = {
        "checkpoint_interval": checkpoint_interval,
        "torch_threads": torch_threads,
        "verbose": verbose,
    }
    results: list[RunResult | None] = [None] * len(specs)

    def report(i: int, result: RunResult) -> None:
        results[i] = result
        if verbose:
            s = result.spec
            figure = s.target.summary(result.final)
            print(f"[{s.name}] {result.status}: {result.steps} steps, {figure}, {result.wall_time_s:.0f} s", flush=True)

    if gpus_per_run and ray is None:
        raise ValueError(f"gpus_per_run={gpus_per_run} asks Ray for GPUs; give ray as well, or leave it 0")
    if ray is not None:
        from sb3_demaddpg.experiments.dispatch.ray_tasks import run_on_ray

        failures = run_on_ray(
            specs, out_dir, ray, keeps, checkpoint_interval, torch_threads, gpus_per_run,
            num_cpus=workers if ray == "local" else None, verbose=verbose, report=report,
        )  # fmt: skip
        for failure in failures:
            print(failure, file=sys.stderr, flush=True)
    else:
        failures = _run_pool(specs, out_dir, workers, keeps, kwargs, report)
    if failures:
        raise RuntimeError(f"{len(failures)} of {len(specs)} run(s) failed:\n" + "\n".join(failures))
    return [r for r in results if r is not None]


def add_dispatch_arguments(parser: argparse.ArgumentParser, workers: int = 2) -> None:
    """
    The options of where a grid's runs go: ``--workers``, ``--ray`` and ``--gpus-per-run`` (:func:`dispatch_of`).

    :param parser: the command's parser
    :param workers: the default of ``--workers``
    """
    parser.add_argument("--workers", type=int, default=workers, help="worker processes (with --ray local: its CPUs)")
    parser.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run every run as a Ray task: 'local' (a Ray instance in this process), 'auto' (the cluster this node is in) "
        "or 'ray://<head>:10001' (Ray Client)",
    )
    parser.add_argument("--gpus-per-run", type=float, default=0.0, help="GPUs each run's Ray task asks for")


def dispatch_of(args: argparse.Namespace) -> dict[str, Any]:
    """The :func:`run_grid` keywords of :func:`add_dispatch_arguments`' options."""
    return {"workers": args.workers, "ray": args.ray, "gpus_per_run": args.gpus_per_run}

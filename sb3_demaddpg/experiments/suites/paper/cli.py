"""
Reproduce the paper's section 5.3 (Figs. 6-12): DE-MADDPG against MADDPG at equal budgets, beside baselines.

Usage::

    python -m sb3_demaddpg.experiments.suites.paper.cli [--algos demaddpg maddpg ppo fly_to_navigator random]
        [--seeds 0 1 2 3 4] [--n 8 10 12] [--budget 200000] [--eval-interval 10000] [--out results/paper]
        [--workers 2] [--variants main paper biconnected] [--variant-n 8] [--zoo-dir zoo_configs]
        [--results-md docs/RESULTS.md] [--report-only]

The grid, all through the resumable runner (run it again after an interruption: finished runs are skipped,
unfinished ones resume from their checkpoint), every run with the same seeds, budget (env steps) and evaluations
(100 test episodes from seed 1,000,000 every ``--eval-interval`` env steps):

- ``main``: every algorithm at every n. DEMADDPG / MADDPG take the ``UAVCluster-v0`` entry of
  ``<zoo-dir>/<algo>.yml`` (label ``zoo``) or, if there is none, the algorithm's defaults (label ``defaults``);
  PPO is independent PPO with parameter sharing (SuperSuit over ``uav_cluster.parallel_env``, label ``defaults``);
  ``fly_to_navigator`` and ``random`` are scripted (evaluated once).
- ``paper``: DEMADDPG and MADDPG with the paper's Table 2 over their defaults (label ``paper``), at ``--variant-n``.
- ``biconnected``: DEMADDPG and MADDPG with the main settings and ``connectivity="biconnected"`` (label
  ``<main label>-biconnected``), at ``--variant-n``.

Written to ``--out`` (the runs themselves under ``<out>/runs/``):

- ``evaluations.csv``: every evaluation of every run of the grid (``RUN_COLUMNS`` + ``EVAL_COLUMNS`` of the runner);
- ``curves.csv``: per method and env step, mean and std over seeds (``figures.CURVE_COLUMNS``);
- ``summary.csv``: per method and n, the final success rate, steps to connect and exceed rate, mean and 95%
  t-interval over seeds (``figures.SUMMARY_COLUMNS``);
- ``fig06_rewards.csv`` / ``.png``: one run's team return per training episode, with its 50-episode moving average;
- ``fig07_tracks.csv`` / ``.png``: the tracks of the first test episode after increasing amounts of training
  (the model snapshots at :data:`SNAPSHOT_FRACTIONS` of the budget), the positions in ``fig07_track_points.csv``
  (the figure is drawn again from them where the snapshots are gone);
- ``fig08_steps_to_connect.png``: mean steps of the successful test episodes against training;
- ``fig09_rewards.csv`` / ``.png``: the 50-episode moving average of the training team return, mean and std over
  seeds;
- ``fig10_exceed_rate.png``, ``fig11_success_rate.png``: exceed rate and success rate against training;
- ``fig12_success_rate_n.png``: success rate against training for each n;
- ``fig13_biconnected.png``: success rate against training, connected vs bi-connected target;
- ``settings.json`` (each method's hyperparameters and their source), ``grid.json`` (the grid's flags);
- ``grid_log.csv``: each invocation: start, wall time, workers, runs trained / resumed / skipped, the command;

and ``--results-md`` (default ``docs/RESULTS.md``) from them (:func:`write_results_md`), keeping its hand-written notes.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import os
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from sb3_demaddpg.experiments.dispatch.pool import add_dispatch_arguments, dispatch_of, run_grid
from sb3_demaddpg.experiments.run.configs import parse_overrides
from sb3_demaddpg.experiments.run.spec import RunResult

if TYPE_CHECKING:
    pass
from sb3_demaddpg.experiments.suites.paper.page import markdown_summary, write_results_md
from sb3_demaddpg.experiments.suites.paper.report import write_report
from sb3_demaddpg.experiments.suites.paper.suite import DEFAULT_ALGOS, GRID_LOG_COLUMNS, VARIANTS, PaperGrid


def _log_invocation(out: Path, started: float, results: Sequence[RunResult], command: str, workers: int, ok: bool) -> None:
    path = out / "grid_log.csv"
    old: list[dict[str, str]] = []
    if path.is_file():
        with path.open(newline="") as file:
            reader = csv.DictReader(file)
            old = list(reader) if reader.fieldnames != list(GRID_LOG_COLUMNS) else []
    rewrite = not path.is_file() or bool(old)  # a log of an older layout is rewritten in this one
    counts = {status: sum(r.status == status for r in results) for status in ("trained", "resumed", "skipped", "evaluated")}
    with path.open("w" if rewrite else "a", newline="") as file:
        writer = csv.DictWriter(
            file, fieldnames=list(GRID_LOG_COLUMNS), lineterminator="\n", restval="", extrasaction="ignore"
        )
        if rewrite:
            writer.writeheader()
            writer.writerows(old)
        writer.writerow(
            {
                "started": datetime.datetime.fromtimestamp(started).isoformat(timespec="seconds"),
                "elapsed_s": round(time.time() - started, 1),
                "workers": workers,
                "cpus": os.cpu_count(),
                "runs": len(results),
                **counts,
                "status": "ok" if ok else "failed",
                "command": command,
            }
        )


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """
    The command line (module docstring).

    :param argv: arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(
        prog="python -m sb3_demaddpg.experiments.paper",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--algos", nargs="+", default=list(DEFAULT_ALGOS), help="algorithm names")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--n", nargs="+", type=int, default=[8, 10, 12], dest="ns", help="numbers of UAVs (main variants)")
    parser.add_argument("--budget", type=int, default=200_000, help="env steps per trained run")
    parser.add_argument("--eval-interval", type=int, default=10_000, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=100, help="test episodes per evaluation")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--variant-n", type=int, default=8, help="n of the paper / biconnected variants and Figs. 6-11")
    parser.add_argument("--zoo-dir", default="zoo_configs", help="folder of <algo>.yml (rl-zoo format)")
    parser.add_argument("--env", nargs="*", default=[], metavar="KEY=VALUE", help="ClusterConfig fields for every run")
    parser.add_argument("--out", type=Path, default=Path("results/paper"))
    add_dispatch_arguments(parser)
    parser.add_argument("--drop-buffers", action="store_true", help="delete the replay buffer of finished runs")
    parser.add_argument("--results-md", default="docs/RESULTS.md", help="the markdown file to write ('' for none)")
    parser.add_argument("--report-only", action="store_true", help="only write the CSVs, figures and markdown")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> dict[str, Path]:
    """
    Run the grid (resuming), then write its report.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :return: the files written, by name
    """
    args = parse_args(argv)
    grid = PaperGrid(
        algos=tuple(args.algos),
        seeds=tuple(args.seeds),
        ns=tuple(args.ns),
        budget=args.budget,
        eval_interval=args.eval_interval,
        variants=tuple(args.variants),
        variant_n=args.variant_n,
        eval_episodes=args.eval_episodes,
        zoo_dir=args.zoo_dir,
        env_overrides=parse_overrides(args.env),
    )
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    for v in grid.variant_list():
        print(f"{v.algo}/{v.label} ({v.role}): {v.settings.source}")
    if not args.report_only:
        specs = grid.specs()
        print(f"{len(specs)} runs under {out / 'runs'}, {args.workers} worker(s)", flush=True)
        started = time.time()
        raw = list(sys.argv[1:] if argv is None else argv)
        command = "python -m sb3_demaddpg.experiments.paper " + shlex.join(raw)
        results: list[RunResult] = []
        try:
            results = run_grid(specs, out / "runs", keep_buffer=not args.drop_buffers, verbose=1, **dispatch_of(args))
        finally:
            _log_invocation(out, started, results, command, args.workers, ok=len(results) == len(specs))
    written = write_report(out, grid)
    if args.results_md:
        written["RESULTS.md"] = write_results_md(out, args.results_md)
    import pandas as pd

    print("\n" + markdown_summary(pd.read_csv(out / "summary.csv")))
    print("\n" + "\n".join(f"  {p}" for p in written.values()))
    return written


if __name__ == "__main__":
    main()

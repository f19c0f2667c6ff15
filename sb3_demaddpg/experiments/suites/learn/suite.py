"""Learning benchmark: train algorithms over seeds through the resumable experiment runner and print markdown tables.

Every run trains ``--budget`` env steps (one step moves every UAV of one cluster once; SB3's ``num_timesteps``) and is
evaluated every ``--eval-interval`` env steps on 100 test episodes (``uav_cluster.evaluate_cluster``, test env,
seeds from 1,000,000). Runs live in ``<out>/<algo>/<label>/n<n>/seed<seed>/``; rerun the same command after an
interruption (or with a larger budget) and finished runs are skipped, unfinished ones resumed.

Settings: ``--base defaults`` (the algorithms' defaults), ``zoo`` (the ``UAVCluster-v0`` entry of
``zoo_configs/<algo>.yml``) or ``paper`` (Table 2 over the defaults), then ``--set key=value`` overrides
(hyperparameters, ClusterConfig fields, ``n_envs``). The label names the variant's folder: give each setting its own.

Usage::

    python -m sb3_demaddpg.experiments.suites.learn.suite --algos demaddpg maddpg --seeds 100 101 102 103 104 --n 8 \\
        --budget 400000 --eval-interval 20000 --workers 2 --label defaults
    python -m sb3_demaddpg.experiments.suites.learn.suite --algos demaddpg --label tau005 --set tau=0.005 \\
        --set learning_starts=5000

Prints: per algorithm / variant / n, the final success rate (mean and min over seeds), mean steps to connect and
median wall time; then the mean success rate at every evaluation point. ``--plot curves.png`` draws the curves.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from sb3_demaddpg.experiments import (
    RunSpec,
    Settings,
    paper_settings,
    parse_overrides,
    read_evaluations,
    read_zoo_settings,
    run_grid,
)
from sb3_demaddpg.experiments.dispatch.pool import add_dispatch_arguments, dispatch_of
from sb3_demaddpg.experiments.reporting.figures import Method, method_name, plot_metric


def base_settings(base: str, algo: str, zoo_dir: str) -> Settings:
    """
    The settings ``--base`` names for ``algo``.

    :param base: ``"defaults"``, ``"zoo"`` or ``"paper"``
    :param algo: algorithm name
    :param zoo_dir: folder of the zoo YAML files
    """
    if base == "defaults":
        return Settings()
    if base == "paper":
        return paper_settings()
    zoo = read_zoo_settings(algo, zoo_dir)
    if zoo is None:
        raise ValueError(f"--base zoo: {Path(zoo_dir) / (algo + '.yml')} has no UAVCluster-v0 entry")
    return zoo


def tables(evaluations: pd.DataFrame) -> str:
    """
    The two markdown tables (module docstring).

    :param evaluations: ``read_evaluations`` of the runs
    """
    keys = ["algo", "label", "n_uavs"]
    final = evaluations.sort_values("steps").groupby([*keys, "seed"]).tail(1)
    lines = [
        "| algo | label | n | seeds | env steps | final success (mean) | final success (min) | steps to connect | "
        "median wall time (s) | median train time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (algo, label, n), group in final.groupby(keys):
        lines.append(
            f"| {algo} | {label} | {n} | {group['seed'].nunique()} | {int(group['steps'].min()):,} | "
            f"{group['success_rate'].mean():.3f} | {group['success_rate'].min():.2f} | "
            f"{group['mean_steps_to_connect'].mean():.1f} | {group['wall_time_s'].median():.0f} | "
            f"{group['train_time_s'].median():.0f} |"
        )
    curves = evaluations.groupby([*keys, "steps"])["success_rate"].mean().unstack(keys)
    names = [f"{a}/{lab}/n{n}" for a, lab, n in curves.columns]
    lines += ["", "Mean test success rate over seeds at each evaluation:", ""]
    lines += [f"| env steps | {' | '.join(names)} |", "|---|" + "---|" * len(names)]
    for steps, row in curves.iterrows():
        lines.append(f"| {int(steps):,} | " + " | ".join("" if pd.isna(v) else f"{v:.2f}" for v in row) + " |")
    return "\n".join(lines)


def plot(evaluations: pd.DataFrame, path: Path) -> Path:
    """
    Test success rate against env steps, mean over seeds with a 95% t band, one line per algorithm / label / n.

    :param evaluations: ``read_evaluations`` of the runs
    :param path: the PNG
    """
    keys = evaluations[["algo", "label", "n_uavs", "connectivity"]].drop_duplicates()
    methods = [Method(a, lab, int(n), c) for a, lab, n, c in keys.itertuples(index=False)]
    several_n = len({m.n_uavs for m in methods}) > 1
    return plot_metric(
        evaluations,
        methods,
        "success_rate",
        "test success rate (100 episodes)",
        path,
        "Learning curves (mean over seeds, band: 95% t-interval)",
        name=lambda m: method_name(m.algo, m.label, m.connectivity, m.n_uavs if several_n else None),
    )


def main(argv: Sequence[str] | None = None) -> str:
    """
    Run the grid and print the tables.

    :param argv: arguments (default: ``sys.argv[1:]``)
    :return: the tables
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["demaddpg"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[100, 101, 102, 103, 104])
    parser.add_argument("--n", nargs="+", type=int, default=[8], dest="ns", help="numbers of UAVs")
    parser.add_argument("--budget", type=int, default=200_000, help="env steps per run")
    parser.add_argument("--eval-interval", type=int, default=20_000, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--base", choices=("defaults", "zoo", "paper"), default="defaults")
    parser.add_argument("--zoo-dir", default="zoo_configs")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides")
    parser.add_argument("--label", default=None, help="variant name (default: --base)")
    parser.add_argument("--out", type=Path, default=Path("runs/learn"))
    add_dispatch_arguments(parser)
    parser.add_argument("--drop-buffers", action="store_true", help="delete the replay buffer of finished runs")
    parser.add_argument("--plot", type=Path, default=None, help="write the success-rate curves to this PNG")
    args = parser.parse_args(argv)

    overrides = parse_overrides(args.overrides)
    if "n_uavs" in overrides:
        raise ValueError("set the number of UAVs with --n, not --set n_uavs=...")
    specs = []
    for algo in args.algos:
        settings = base_settings(args.base, algo, args.zoo_dir).updated(overrides)
        for n in args.ns:
            for seed in args.seeds:
                specs.append(
                    RunSpec(
                        algo,
                        seed=seed,
                        budget=args.budget,
                        eval_interval=args.eval_interval,
                        label=args.label or args.base,
                        hyperparams=settings.hyperparams,
                        env_kwargs={**settings.env_kwargs, "n_uavs": n},
                        n_envs=settings.n_envs,
                        eval_episodes=args.eval_episodes,
                    )
                )
    run_grid(specs, args.out, keep_buffer=not args.drop_buffers, verbose=1, **dispatch_of(args))
    wanted = {(s.algo, s.label, s.n_uavs, s.seed) for s in specs}
    evaluations = read_evaluations(args.out)
    mask = [tuple(k) in wanted for k in evaluations[["algo", "label", "n_uavs", "seed"]].itertuples(index=False)]
    text = tables(evaluations[mask])
    print("\n" + text)
    if args.plot is not None:
        plot(evaluations[mask], args.plot)
        print(f"\nlearning curves: {args.plot}")
    return text


if __name__ == "__main__":
    main()

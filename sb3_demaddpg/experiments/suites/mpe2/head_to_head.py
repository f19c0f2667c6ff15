"""Head to head on the MPE2 grid's competitive scenarios: every team played by each method, against each other method.

In the grid every team of a competitive scenario learns against itself (self-play), so a method's returns there are
those against its own opponents: DE-MADDPG's adversaries against DE-MADDPG's prey, and so on. Here the final models of
the grid's runs meet: for each scenario with two or more learning teams, each training seed, and each assignment of
a method (MADDPG, DE-MADDPG, shared PPO, random moves) to every team, the teams' agents take their moves from their
method's model of that seed, on the grid's test episodes (:data:`~sb3_demaddpg.cluster.callbacks.EVAL_SEED` on,
random moves seeded by the seed). The assignment of one method to every team is the grid's own last evaluation.

Rows go to ``<out>/head_to_head.csv`` (:data:`COLUMNS`), one per team of each env, seed and assignment; a rerun
skips what is there. It needs the grid's models (``model.zip`` of the finished runs, not committed)::

    python -m sb3_demaddpg.experiments.suites.mpe2.head_to_head --out results/mpe2
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_demaddpg.cluster.callbacks import EVAL_SEED
from sb3_demaddpg.experiments.run.files import read_rows, write_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.run.targets import make_team_test_env, team_env_facts
from sb3_demaddpg.experiments.suites.mpe2 import suite as grid
from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams

METHODS = (*grid.REFERENCES, *grid.LEARNERS)
COLUMNS = (
    "env_id",
    "seed",
    "assignment",  # who plays every team, "<team>=<method>" joined by spaces, in the env's team order
    "team",
    "method",  # the method that plays this team
    "mean_return",  # the mean over test episodes of the team's return summed over its members
    "mean_return_per_member",  # the same divided by the number of members
)
"""Columns of ``head_to_head.csv``."""


def competitive(scenarios: Sequence[str] = grid.SCENARIOS) -> list[str]:
    """The scenarios with two or more learning teams."""
    return [s for s in scenarios if len(team_env_facts(grid.env_id_of(s), grid.ENV_KWARGS).team_names) > 1]


def assignment_name(teams: Sequence[str], methods: Sequence[str]) -> str:
    """``"adversaries=maddpg agents=random"``: the method of every team, in the env's team order."""
    return " ".join(f"{team}={method}" for team, method in zip(teams, methods))


def trained_policy(spec: RunSpec, runs: Path) -> Any:
    """The final model of a finished run as a joint-view policy; ``"random"`` for a run without a model."""
    run_dir = spec.run_dir(runs)
    state_file = run_dir / "state.json"
    if not (state_file.is_file() and json.loads(state_file.read_text()).get("finished")):
        raise FileNotFoundError(f"{run_dir} is not a finished run")
    if spec.budget == 0:
        return "random"
    if not (run_dir / "model.zip").is_file():
        raise FileNotFoundError(f"{run_dir / 'model.zip'}: the run's final model is needed (models are not committed)")
    model = spec.adapter.load_model(run_dir / "model.zip", None, {**spec.hyperparams, "device": "cpu"})
    return spec.policy(model)


def head_to_head(out: Path, specs: Sequence[RunSpec], verbose: int = 1) -> Path:
    """
    Play every assignment of the runs' methods to the teams, for each env and seed of ``specs`` with two or more
    learning teams whose runs are all finished; append the rows that are not in ``<out>/head_to_head.csv`` yet.

    :param out: the experiment's folder (the runs under ``<out>/runs``)
    :param specs: the runs, one method per algorithm on each env and seed (a run of budget 0 plays random moves);
        the test episodes are those of the runs' evaluations
    :param verbose: print each assignment's returns
    :return: the CSV's path
    """
    path = out / "head_to_head.csv"
    done = {(r["env_id"], r["seed"], r["assignment"]) for r in read_rows(path)}
    groups: dict[tuple[str, int], dict[str, RunSpec]] = {}
    for spec in specs:
        if spec.env_id is None:
            raise ValueError(f"{spec.name}: head to head needs runs on a PettingZoo env")
        groups.setdefault((spec.env_id, spec.seed), {})[spec.algo] = spec
    for (env_id, seed), by_algo in groups.items():
        first = next(iter(by_algo.values()))
        teams = first.team_facts.team_names
        if len(teams) < 2:
            continue
        try:
            policies = {algo: trained_policy(spec, out / "runs") for algo, spec in by_algo.items()}
        except FileNotFoundError as error:
            if verbose:
                print(f"[{env_id} seed{seed}] skipped: {error}", flush=True)
            continue
        env = make_team_test_env(env_id, first.env_kwargs)
        for methods in itertools.product(list(by_algo), repeat=len(teams)):
            name = assignment_name(teams, methods)
            if (env_id, str(seed), name) in done:
                continue
            playing = {team: policies[method] for team, method in zip(teams, methods)}
            returns = evaluate_teams(playing, env, first.eval_episodes, EVAL_SEED, action_seed=seed)
            rows = [
                {
                    "env_id": env_id,
                    "seed": seed,
                    "assignment": name,
                    "team": team,
                    "method": method,
                    "mean_return": round(returns[team].mean, 4),
                    "mean_return_per_member": round(returns[team].mean_per_member, 4),
                }
                for team, method in zip(teams, methods)
            ]
            write_rows(path, COLUMNS, rows, append=True)
            if verbose:
                print(f"[{env_id} seed{seed}] {name}: " + " ".join(f"{r['mean_return']:.1f}" for r in rows), flush=True)
        env.close()
    return path


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/mpe2"))
    parser.add_argument("--scenarios", nargs="+", choices=grid.SCENARIOS, default=None, help="default: every competitive one")
    args = parser.parse_args(argv)
    scenarios = competitive(args.scenarios or grid.SCENARIOS)
    best = grid.best_candidates(args.out) if set(scenarios) & set(grid.TUNED_SCENARIOS) else {}
    head_to_head(args.out, grid.grid_specs(best, scenarios))


if __name__ == "__main__":
    main()

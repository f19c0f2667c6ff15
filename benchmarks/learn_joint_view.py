"""
Learning on MPE2 scenarios whose agents differ, through their PettingZoo ids: MADDPG and DE-MADDPG against random moves.

Each run trains one algorithm on ``PettingZoo/mpe2-<scenario>-v0`` (the zoo entry's hyperparameters: the algorithms'
shared defaults, 8 envs; ``--opponents agents`` has that team move at random, so that the others learn against a
fixed team) and evaluates it on 50 episodes from seed 1,000,000 with
:func:`sb3_demaddpg.pettingzoo.evaluation.evaluate_teams`, which gives each team's return summed over its members and per
member. Runs go two at a time; each writes ``<out>/<scenario>[_random_<team>]/<algo>/seed<seed>.json``, and a run
finished with the same number of steps is not run again.

    python benchmarks/learn_joint_view.py --seeds 700 701 702 703 704 --steps 300000
    python benchmarks/learn_joint_view.py --scenario simple_world_comm_v3 --opponents agents \\
        --seeds 700 701 702 703 704 --steps 300000
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, pettingzoo_id
from sb3_demaddpg.experiments.reporting.stats import t_interval
from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams

ALGOS = {"maddpg": (MADDPG, {"reward": "individual"}), "matd3": (MATD3, {"reward": "individual"}), "demaddpg": (DEMADDPG, {})}
EVAL_SEED = 1_000_000
EVAL_EPISODES = 50


def _env_kwargs(opponents: list[str]) -> dict[str, Any]:
    return {"max_cycles": 25, **({"opponents": dict.fromkeys(opponents, "random")} if opponents else {})}


def _folder(out: str, scenario: str, opponents: list[str]) -> Path:
    return Path(out) / (scenario + "".join(f"_random_{team}" for team in opponents))


def _run(job: tuple[str, str, int, int, str, list[str]]) -> str:
    scenario, algo, seed, steps, out, opponents = job
    path = _folder(out, scenario, opponents) / algo / f"seed{seed}.json"
    if path.is_file() and json.loads(path.read_text())["steps"] == steps:
        return f"{path} (done before)"
    th.set_num_threads(1)
    env_id = pettingzoo_id(f"mpe2.{scenario}")
    env = make_vec_env(env_id, n_envs=8, seed=seed, env_kwargs=_env_kwargs(opponents))
    cls, kwargs = ALGOS[algo]
    start = time.perf_counter()
    model = cls("MlpPolicy", env, seed=seed, **kwargs).learn(steps)
    seconds = time.perf_counter() - start
    teams = evaluate_teams(model, gym.make(env_id, **_env_kwargs(opponents)).unwrapped, EVAL_EPISODES, EVAL_SEED)
    record = {
        "scenario": scenario,
        "opponents": opponents,
        "algo": algo,
        "seed": seed,
        "steps": steps,
        "seconds": seconds,
        "teams": {team: {"sum": r.mean, "per_member": r.mean_per_member} for team, r in teams.items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1))
    return str(path)


def _random(scenario: str, opponents: list[str]) -> dict[str, Any]:
    env_id = pettingzoo_id(f"mpe2.{scenario}")
    teams = evaluate_teams("random", gym.make(env_id, **_env_kwargs(opponents)).unwrapped, EVAL_EPISODES, EVAL_SEED)
    return {team: {"sum": r.mean, "per_member": r.mean_per_member} for team, r in teams.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="results/joint_view/learn")
    parser.add_argument("--scenario", default="simple_speaker_listener_v4")
    parser.add_argument("--seeds", type=int, nargs="+", default=[700, 701, 702])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--opponents", nargs="*", default=[], help="teams that move at random (they do not learn)")
    args = parser.parse_args()
    jobs = [(args.scenario, algo, seed, args.steps, args.out, args.opponents) for algo in ALGOS for seed in args.seeds]
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        for done in pool.imap_unordered(_run, jobs):
            print("wrote", done, flush=True)
    baseline = _random(args.scenario, args.opponents)
    folder = _folder(args.out, args.scenario, args.opponents)
    records = [json.loads((folder / algo / f"seed{seed}.json").read_text()) for algo in ALGOS for seed in args.seeds]
    teams = list(baseline)
    fixed = f", {', '.join(args.opponents)} moving at random" if args.opponents else ""
    print(f"\n{args.scenario}{fixed}: {args.steps} steps, seeds {args.seeds}; {EVAL_EPISODES} test episodes", end="")
    print(f" from seed {EVAL_SEED}")
    print("(each team's return summed over its members, per member in brackets; mean over seeds, 95% t-interval)\n")
    print("| learner | " + " | ".join(teams) + " | minutes per run |")
    print("|---|" + "---|" * (len(teams) + 1))
    cells = [f"{baseline[t]['sum']:.1f} ({baseline[t]['per_member']:.1f})" for t in teams]
    print("| random moves | " + " | ".join(cells) + " | - |")
    for algo in ALGOS:
        rows = sorted((r for r in records if r["algo"] == algo), key=lambda r: r["seed"])
        cells = []
        for team in teams:
            interval = t_interval([r["teams"][team]["sum"] for r in rows])
            per_member = sum(r["teams"][team]["per_member"] for r in rows) / len(rows)
            cells.append(f"{interval.mean:.1f} [{interval.low:.1f}, {interval.high:.1f}] ({per_member:.1f})")
        minutes = sum(r["seconds"] for r in rows) / len(rows) / 60
        print(f"| {algo} | " + " | ".join(cells) + f" | {minutes:.1f} |")
    for algo in ALGOS:
        rows = sorted((r for r in records if r["algo"] == algo), key=lambda r: r["seed"])
        per_seed = "; ".join(f"{r['seed']}: " + ", ".join(f"{r['teams'][t]['sum']:.1f}" for t in teams) for r in rows)
        print(f"\n{algo} per seed ({', '.join(teams)}): {per_seed}", end="")
    print()


if __name__ == "__main__":
    main()

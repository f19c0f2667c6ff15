"""Two revisions side by side after a restructuring: seeded runs, saved models and the MPE2 joint view are unchanged.

Each revision runs in its own process with its own ``sb3_demaddpg`` and ``uav_cluster`` (``<tree>`` and
``<tree>/envs`` first on ``PYTHONPATH``; each worker checks that both packages come from its tree, not from the
editable install), on the same machine, in one job, one process at a time, torch on one thread. The script runs
itself as the worker (``--worker <check>``) and compares what the workers write. Checks (``--checks``, default all):

- ``runs``: seeded runs of the experiment runner's public API (``RunSpec``, ``run``): DE-MADDPG, MADDPG and shared
  PPO (``demaddpg``, ``maddpg``, ``ppo``) on ``UAVCluster-v0`` and ``UAVClusterHold-v0`` (the task's fields at
  n = 8, as ``tasks_grid.task_env_kwargs`` builds them; the runner's defaults) and on
  ``PettingZoo/mpe2-simple_tag_v4-v0`` (``max_cycles`` 25; the joint algorithms with their entry of the tree's
  ``zoo_configs/mpe2/<algo>.yml``, shared PPO with the runner's defaults, as ``mpe2_grid`` builds its specs),
  ``--budget`` env steps, an evaluation at half of it and at the end. Every cell of ``evaluations.csv`` (but
  ``wall_time_s`` and ``train_time_s``; NaN equals NaN), every cell of ``episodes.csv`` and ``spec.json`` must be
  equal.
- ``zips``: the old revision's ``model.zip`` of each of those runs, loaded in each tree through the runner's adapter
  (``get_algorithm(algo).load_model``; the run's policy: ``RunSpec.policy`` where the tree has env targets, else the
  adapter's ``predictor`` / ``team_predictor``): the per-episode results of 100 test
  episodes (``evaluate_cluster`` from the test seed, deterministic; ``evaluate_teams`` on the joint view) and the
  deterministic actions on one batch of observations, collected once in the old tree (the observations the policy
  met in those test episodes, a seeded random rollout of the joint view for the MPE2 run, and seeded samples of the
  observation space) and saved to an ``.npz``, so that both trees act on the same inputs. Actions must be equal
  exactly (values, shape and dtype).
- ``mpe2``: every ``PettingZoo/mpe2-<scenario>-v0`` id the package registers (the scenarios of ``teams.yml``):
  ``gym.make(id, max_cycles=25)``, ``reset(seed=0)``, 50 steps of ``action_space.seed(0)`` samples (a finished
  episode is reset without a seed): observations, rewards, terminated / truncated and the reset and step infos must
  be equal (nested dicts and lists of arrays and numbers; ``np.array_equal`` with NaN equal to NaN).

Usage, with the revision before a change checked out beside the working tree::

    git worktree add /tmp/old_rev <commit>
    python benchmarks/compare_house.py --old /tmp/old_rev [--new .] [--checks runs zips mpe2] [--budget 20000]
        [--eval-episodes 20] [--seed 3] [--work DIR]

It prints a table per check and exits non-zero if anything differs. ``zips`` alone still trains the old tree's runs
(it needs their models). ``--work`` keeps the workers' files (the run folders) in ``DIR``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

CHECKS = ("runs", "zips", "mpe2")
ALGOS = ("demaddpg", "maddpg", "ppo")
MPE2_RUN = "PettingZoo/mpe2-simple_tag_v4-v0"
ENVS = ("UAVCluster-v0", "UAVClusterHold-v0", MPE2_RUN)
LABELS = {"UAVCluster-v0": "v0", "UAVClusterHold-v0": "hold", MPE2_RUN: "simple_tag"}
"""The runs' labels: both cluster tasks have the run folder ``n8``, so the label tells them apart."""
N_UAVS = 8
MPE2_KWARGS: dict[str, Any] = {"max_cycles": 25}
IGNORED_COLUMNS = ("wall_time_s", "train_time_s")
ZIP_EPISODES = 100
OBS_EVERY = 4  # the zips batch keeps every 4th step of the cluster's test episodes (all 100 episodes of each)
OBS_SAMPLES = 256  # seeded samples of the observation space added to each batch
RANDOM_EPISODES = 4  # episodes of seeded random moves of the joint view added to the MPE2 run's batch
ROLLOUT_STEPS = 50


# -- the workers: run in the tree under test


def _check_tree(tree: Path) -> dict[str, str]:
    """Torch on one thread, and ``sb3_demaddpg`` and ``uav_cluster`` imported from ``tree``, or exit loudly."""
    import torch as th

    th.set_num_threads(1)
    import sb3_demaddpg
    import uav_cluster

    files = {"sb3_demaddpg": str(sb3_demaddpg.__file__), "uav_cluster": str(uav_cluster.__file__)}
    expected = {
        "sb3_demaddpg": tree / "sb3_demaddpg" / "__init__.py",
        "uav_cluster": tree / "envs" / "uav_cluster" / "__init__.py",
    }
    for name, file in files.items():
        if Path(file).resolve() != expected[name].resolve():
            sys.exit(f"worker for {tree}: {name} was imported from {file}, not {expected[name]} (PYTHONPATH did not win)")
    return files


def _zoo_settings(tree: Path, algo: str, env_id: str) -> tuple[dict[str, Any], int | None]:
    """The hyperparameters and n_envs of an MPE2 run, as ``mpe2_grid`` builds them (zoo entry; PPO: the defaults)."""
    if algo == "ppo":
        return {}, None
    import yaml

    entry = dict(yaml.safe_load((tree / "zoo_configs" / "mpe2" / f"{algo}.yml").read_text())[env_id])
    for key in ("n_timesteps", "policy", "env_kwargs"):
        entry.pop(key, None)
    return entry, int(entry.pop("n_envs"))


def _specs(tree: Path, budget: int, eval_episodes: int, seed: int) -> list[tuple[str, str, Any]]:
    """(algo, env, RunSpec) of every run of the ``runs`` check."""
    from sb3_demaddpg.experiments import RunSpec
    from uav_cluster.tasks import task_fields

    specs = []
    for env in ENVS:
        for algo in ALGOS:
            common: dict[str, Any] = {
                "seed": seed,
                "budget": budget,
                "eval_interval": max(budget // 2, 1),
                "label": LABELS[env],
            }
            if env.startswith("PettingZoo/"):
                hyperparams, n_envs = _zoo_settings(tree, algo, env)
                spec = RunSpec(algo, **common, hyperparams=hyperparams, env_kwargs=MPE2_KWARGS, n_envs=n_envs,
                               eval_episodes=eval_episodes, env_id=env)  # fmt: skip
            else:
                env_kwargs = {**task_fields(env), "n_uavs": N_UAVS}
                spec = RunSpec(algo, **common, env_kwargs=env_kwargs, eval_episodes=eval_episodes)
            specs.append((algo, env, spec))
    return specs


def _work_runs(args: argparse.Namespace) -> dict[str, Any]:
    from sb3_demaddpg.experiments import run

    runs = []
    for algo, env, spec in _specs(args.tree, args.budget, args.eval_episodes, args.seed):
        start = time.perf_counter()
        result = run(spec, args.out / "runs", torch_threads=1)
        seconds = time.perf_counter() - start
        print(f"[{args.tree}] {spec.name}: {result.status}, {result.steps} steps, {seconds:.0f} s", flush=True)
        runs.append({"algo": algo, "env": env, "dir": str(result.run_dir.relative_to(args.out)), "seconds": seconds})
    return {"runs": runs}


class _Recorder:
    """A policy that passes every call through and keeps every ``every``-th observation it is shown."""

    def __init__(self, policy: Any, every: int) -> None:
        self.policy, self.every, self.calls = policy, every, 0
        self.seen: list[np.ndarray] = []

    def predict(self, observation: np.ndarray, *args: Any, **kwargs: Any) -> tuple[np.ndarray, Any]:
        if self.calls % self.every == 0:
            self.seen.append(np.array(observation, copy=True))
        self.calls += 1
        return self.policy.predict(observation, *args, **kwargs)


def _samples(space: Any, shape: tuple[int, ...]) -> np.ndarray:
    space.seed(0)
    return np.stack([space.sample() for _ in range(OBS_SAMPLES)]).reshape(-1, *shape)


def _cluster_zip(spec: Any, model: Any, batch: np.ndarray | None) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """The per-episode results of the test episodes, and the batch where ``batch`` is None (collected here)."""
    from sb3_demaddpg.experiments import EVAL_SEED
    from uav_cluster.config import make_config
    from uav_cluster.evaluation import evaluate_cluster
    from uav_cluster.gym_env import observation_space

    policy = _policy(spec, model)
    recorder = _Recorder(policy, OBS_EVERY)
    result = evaluate_cluster(recorder if batch is None else policy, ZIP_EPISODES, seed=EVAL_SEED, deterministic=True,
                              **spec.test_env_kwargs)  # fmt: skip
    fields = ("success", "steps", "exceeded", "team_return", "connect_steps", "held_fraction", "distance_flown", "collided")
    episodes = {name: np.asarray(getattr(result, name)) for name in fields}
    if batch is None:
        seen = np.concatenate(recorder.seen)
        space = observation_space(make_config(**spec.test_env_kwargs))
        batch = np.concatenate([seen, _samples(space, seen.shape[1:]).astype(seen.dtype)])
        return episodes, batch
    return episodes, None


def _team_zip(spec: Any, model: Any, batch: np.ndarray | None) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """The per-episode team returns of the test episodes, and the batch where ``batch`` is None (collected here)."""
    import gymnasium as gym

    from sb3_demaddpg.experiments import EVAL_SEED
    from sb3_demaddpg.team_evaluation import evaluate_teams

    policy = _policy(spec, model)
    recorder = _Recorder(policy, 1)
    env: Any = gym.make(spec.env_id, **spec.env_kwargs)
    teams = evaluate_teams(recorder if batch is None else policy, env.unwrapped, ZIP_EPISODES, EVAL_SEED, deterministic=True)
    episodes = {f"returns[{team}]": np.asarray(result.returns) for team, result in teams.items()}
    if batch is None:
        random = []
        obs, _ = env.reset(seed=EVAL_SEED)
        env.action_space.seed(0)
        for _ in range(RANDOM_EPISODES):
            done = False
            while not done:
                random.append(obs)
                obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
                done = terminated or truncated
            obs, _ = env.reset()
        seen = np.stack(recorder.seen)
        space = _samples(env.observation_space, seen.shape[1:])
        batch = np.concatenate([seen, np.stack(random), np.nan_to_num(space).astype(seen.dtype)])
    env.close()
    return episodes, batch


def _policy(spec: Any, model: Any) -> Any:
    """The model as its run's joint-view policy: ``spec.policy`` where the tree has env targets, else the adapter's."""
    if hasattr(spec, "policy"):
        return spec.policy(model)
    adapter = _adapter(spec.algo)
    if spec.env_id is None:
        return adapter.predictor(model, spec.n_uavs)
    return adapter.team_predictor(model, spec.team_facts)


def _adapter(algo: str) -> Any:
    # the old path, which a restructuring keeps importable
    from sb3_demaddpg.experiments.algorithms import get_algorithm

    return get_algorithm(algo)


def _work_zips(args: argparse.Namespace) -> dict[str, Any]:
    """Each old run's model in this tree: test episodes, and actions on the saved batch (collected if there is none)."""
    from sb3_demaddpg.experiments import RunSpec

    with open(args.runs / "runs.pkl", "rb") as f:
        runs = pickle.load(f)["runs"]
    collect = not args.obs.is_file()
    batches = {} if collect else dict(np.load(args.obs))
    results = []
    for entry in runs:
        run_dir = args.runs / entry["dir"]
        spec = RunSpec.from_dict(json.loads((run_dir / "spec.json").read_text()))
        model = _adapter(spec.algo).load_model(run_dir / "model.zip", None, spec.hyperparams)
        key = f"{spec.algo}__{spec.label}"
        zip_of = _cluster_zip if spec.env_id is None else _team_zip
        episodes, batch = zip_of(spec, model, None if collect else batches[key])
        if collect:
            batches[key] = batch
        policy = _policy(spec, model)
        actions, _ = policy.predict(batches[key], deterministic=True)
        results.append({"algo": entry["algo"], "env": entry["env"], "episodes": episodes, "actions": np.asarray(actions),
                        "observations": len(batches[key])})  # fmt: skip
    if collect:
        np.savez(args.obs, **batches)
    return {"zips": results}


def _plain(value: Any) -> Any:
    """A step's output as builtins and numpy values only (the parent unpickles it without either tree's package)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, (np.ndarray, np.generic, bool, int, float, str, type(None))):
        return value
    return f"<{type(value).__name__}> {value!r}"


def _work_mpe2(args: argparse.Namespace) -> dict[str, Any]:
    import gymnasium as gym

    rollouts = {}
    for env_id in [name for name in gym.registry if name.startswith("PettingZoo/mpe2-")]:
        env = gym.make(env_id, max_cycles=25)
        obs, info = env.reset(seed=0)
        env.action_space.seed(0)
        record: dict[str, list[Any]] = {"observations": [obs], "rewards": [], "flags": [], "infos": [info], "resets": []}
        for step in range(ROLLOUT_STEPS):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            record["observations"].append(obs)
            record["rewards"].append(reward)
            record["flags"].append((terminated, truncated))
            record["infos"].append(info)
            if terminated or truncated:
                obs, info = env.reset()
                record["resets"].append(step)
                record["observations"].append(obs)
                record["infos"].append(info)
        env.close()
        rollouts[env_id] = _plain(record)
    return {"mpe2": rollouts}


WORKERS = {"runs": _work_runs, "zips": _work_zips, "mpe2": _work_mpe2}


def _worker(args: argparse.Namespace) -> None:
    args.tree = args.tree.resolve()
    files = _check_tree(args.tree)
    result = {"files": files, **WORKERS[args.worker](args)}
    with open(args.out / f"{args.worker}.pkl", "wb") as f:
        pickle.dump(result, f)


# -- the parent: runs the workers, compares


def _run_worker(check: str, tree: Path, out: Path, args: argparse.Namespace, **paths: Path) -> dict[str, Any]:
    """Run ``check``'s worker in ``tree`` (its own code first on PYTHONPATH), writing into ``out``; its results."""
    out.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, str(Path(__file__).resolve()), "--worker", check, "--tree", str(tree), "--out", str(out)]
    command += ["--budget", str(args.budget), "--eval-episodes", str(args.eval_episodes), "--seed", str(args.seed)]
    for name, path in paths.items():
        command += [f"--{name}", str(path)]
    threads = dict.fromkeys(("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"), "1")
    env = {**os.environ, **threads, "PYTHONPATH": os.pathsep.join([str(tree), str(tree / "envs")])}
    start = time.perf_counter()
    subprocess.run(command, check=True, env=env, cwd=out)
    args.timings.append((f"{check} in {tree}", time.perf_counter() - start))
    with open(out / f"{check}.pkl", "rb") as f:
        result = pickle.load(f)
    for name, file in result["files"].items():
        if not Path(file).resolve().is_relative_to(tree):
            raise RuntimeError(f"the {check} worker of {tree} imported {name} from {file}")
    return result


def first_difference(a: Any, b: Any, path: str = "") -> str | None:
    """Where two nested values (dicts, lists, tuples, arrays, numbers) first differ, or None (NaN equals NaN)."""
    where = path or "value"
    if type(a) is not type(b):
        return f"{where}: type {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict):
        if list(a) != list(b):
            return f"{where}: keys {list(a)} vs {list(b)}"
        return next((d for k in a if (d := first_difference(a[k], b[k], f"{path}[{k!r}]")) is not None), None)
    if isinstance(a, (list, tuple)):
        if len(a) != len(b):
            return f"{where}: length {len(a)} vs {len(b)}"
        return next(
            (d for i, (x, y) in enumerate(zip(a, b)) if (d := first_difference(x, y, f"{path}[{i}]")) is not None), None
        )
    if isinstance(a, (np.ndarray, np.generic)):
        if a.shape != b.shape or a.dtype != b.dtype:
            return f"{where}: {a.dtype}{list(a.shape)} vs {b.dtype}{list(b.shape)}"
        try:
            same = np.array_equal(a, b, equal_nan=True)
        except TypeError:  # no NaN in strings or objects
            same = np.array_equal(a, b)
        return None if same else f"{where}: values differ"
    if isinstance(a, float) and math.isnan(a) and math.isnan(b):
        return None
    return None if a == b else f"{where}: {a!r} vs {b!r}"


def _same_cell(a: str, b: str) -> bool:
    if a == b:
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    return x == y or (math.isnan(x) and math.isnan(y))


def compare_csv(a: Path, b: Path, ignore: tuple[str, ...] = ()) -> tuple[int, str | None]:
    """Rows of ``a``, and the first cell where ``b`` differs (``row <i>: <column> (<a> vs <b>)``), or None."""
    tables = []
    for path in (a, b):
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            tables.append((list(reader.fieldnames or []), list(reader)))
    (columns, rows), (other_columns, other_rows) = tables
    if columns != other_columns:
        return len(rows), f"columns {columns} vs {other_columns}"
    if len(rows) != len(other_rows):
        return len(rows), f"{len(rows)} rows vs {len(other_rows)}"
    for i, (row, other) in enumerate(zip(rows, other_rows)):
        for column in columns:
            if column not in ignore and not _same_cell(row[column], other[column]):
                return len(rows), f"row {i + 1}: {column} ({row[column]} vs {other[column]})"
    return len(rows), None


def _compare_runs(old: dict[str, Any], new: dict[str, Any], old_out: Path, new_out: Path) -> int:
    print("## runs: evaluations.csv (but the clocks), episodes.csv and spec.json of each run\n")
    print("| algorithm | env | evaluations rows | episodes rows | equal | first difference |")
    print("|---|---|---|---|---|---|")
    failures = 0
    for a, b in zip(old["runs"], new["runs"]):
        old_dir, new_dir = old_out / a["dir"], new_out / b["dir"]
        eval_rows, diff = compare_csv(old_dir / "evaluations.csv", new_dir / "evaluations.csv", IGNORED_COLUMNS)
        episode_rows, episode_diff = compare_csv(old_dir / "episodes.csv", new_dir / "episodes.csv")
        old_spec, new_spec = (json.loads((d / "spec.json").read_text()) for d in (old_dir, new_dir))
        spec_diff = first_difference(old_spec, new_spec, "spec.json")
        diffs = [f"evaluations.csv {diff}" if diff else None, f"episodes.csv {episode_diff}" if episode_diff else None]
        diffs += [f"run folder {a['dir']} vs {b['dir']}" if a["dir"] != b["dir"] else None, spec_diff]
        first = next((d for d in diffs if d), None)
        failures += first is not None
        print(f"| {a['algo']} | {a['env']} | {eval_rows} | {episode_rows} | {'no' if first else 'yes'} | {first or ''} |")
    return failures


def _compare_zips(old: dict[str, Any], new: dict[str, Any]) -> int:
    print(f"\n## zips: the old runs' model.zip in each tree, {ZIP_EPISODES} test episodes and actions on one batch\n")
    print("| algorithm | env | test episodes | observations | episodes equal | actions equal | first difference |")
    print("|---|---|---|---|---|---|---|")
    failures = 0
    for a, b in zip(old["zips"], new["zips"]):
        episodes = first_difference(a["episodes"], b["episodes"], "episodes")
        actions = first_difference(a["actions"], b["actions"], "actions")
        failures += episodes is not None or actions is not None
        cells = ["no" if d else "yes" for d in (episodes, actions)]
        print(f"| {a['algo']} | {a['env']} | {ZIP_EPISODES} | {a['observations']} | " + " | ".join(cells)
              + f" | {episodes or actions or ''} |")  # fmt: skip
    return failures


def _compare_mpe2(old: dict[str, Any], new: dict[str, Any]) -> int:
    print(f"\n## mpe2: {ROLLOUT_STEPS} seeded steps of every registered MPE2 id in the joint view (max_cycles 25)\n")
    print("| env id | steps | resets | observations | rewards | terminated, truncated | infos | first difference |")
    print("|---|---|---|---|---|---|---|---|")
    failures = 0
    for env_id in dict.fromkeys([*old["mpe2"], *new["mpe2"]]):
        a, b = old["mpe2"].get(env_id), new["mpe2"].get(env_id)
        if a is None or b is None:
            failures += 1
            print(f"| {env_id} | | | | | | | registered in the {'new' if a is None else 'old'} tree only |")
            continue
        diffs = [first_difference(a[key], b[key], key) for key in ("observations", "rewards", "flags", "infos")]
        resets = first_difference(a["resets"], b["resets"], "resets")
        first = next((d for d in [resets, *diffs] if d), None)
        failures += first is not None
        cells = " | ".join("DIFFER" if d else "equal" for d in diffs)
        print(f"| {env_id} | {len(a['rewards'])} | {len(a['resets'])} | {cells} | {first or ''} |")
    return failures


def _compare(args: argparse.Namespace, work: Path) -> int:
    old_tree, new_tree = args.old.resolve(), args.new.resolve()
    failures = 0
    results: dict[str, dict[str, Any]] = {}
    if "runs" in args.checks or "zips" in args.checks:
        results["old runs"] = _run_worker("runs", old_tree, work / "old", args)
    if "runs" in args.checks:
        results["new runs"] = _run_worker("runs", new_tree, work / "new", args)
    if "zips" in args.checks:
        obs = work / "observations.npz"
        results["old zips"] = _run_worker("zips", old_tree, work / "old", args, runs=work / "old", obs=obs)
        results["new zips"] = _run_worker("zips", new_tree, work / "new", args, runs=work / "old", obs=obs)
    if "mpe2" in args.checks:
        results["old mpe2"] = _run_worker("mpe2", old_tree, work / "old", args)
        results["new mpe2"] = _run_worker("mpe2", new_tree, work / "new", args)
    first = next(iter(results.values()))["files"]
    last = results[next(name for name in reversed(results) if name.startswith("new"))]["files"]
    print(f"\nold: {', '.join(first.values())}\nnew: {', '.join(last.values())}\n")
    if "runs" in args.checks:
        failures += _compare_runs(results["old runs"], results["new runs"], work / "old", work / "new")
    if "zips" in args.checks:
        failures += _compare_zips(results["old zips"], results["new zips"])
    if "mpe2" in args.checks:
        failures += _compare_mpe2(results["old mpe2"], results["new mpe2"])
    times = ", ".join(f"{name} {seconds:.0f} s" for name, seconds in args.timings)
    print(f"\nwall time: {time.perf_counter() - args.start:.0f} s ({times})")
    return failures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old", type=Path, help="work tree of the old revision")
    parser.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1], help="work tree of the new one")
    parser.add_argument("--checks", nargs="+", choices=CHECKS, default=list(CHECKS), help="what to compare")
    parser.add_argument("--budget", type=int, default=20_000, help="env steps of each run (a multiple of 16)")
    parser.add_argument("--eval-episodes", type=int, default=20, help="test episodes of each evaluation of a run")
    parser.add_argument("--seed", type=int, default=3, help="the runs' seed")
    parser.add_argument("--work", type=Path, help="keep the workers' files here (default: a temporary folder)")
    # the worker's side
    parser.add_argument("--worker", choices=CHECKS, help=argparse.SUPPRESS)
    parser.add_argument("--tree", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--runs", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--obs", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        _worker(args)
        return
    if args.old is None:
        parser.error("--old is required")
    if args.budget < 16 or args.budget % 16:
        parser.error(f"--budget must be a multiple of 16 (the joint algorithms' clusters), got {args.budget}")
    args.start, args.timings = time.perf_counter(), []
    if args.work is not None:
        args.work.mkdir(parents=True, exist_ok=True)
        failures = _compare(args, args.work.resolve())
    else:
        with tempfile.TemporaryDirectory(prefix="compare_house_") as tmp:
            failures = _compare(args, Path(tmp))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()

"""The simulator of two or more revisions side by side: trajectories equal exactly, and the speed of a step.

Each revision runs in its own process with its own ``uav_cluster`` (``<tree>/envs`` first on ``PYTHONPATH``), on the
same machine, in one job, so that no golden file made on another CPU (whose ``exp`` may round differently) is needed.
Every action mode, boundary, connectivity target and link dropout of ``UAVCluster-v0``'s fields, a number of UAVs drawn
per episode (``n_uavs=(4, 16)``, alone and on two tasks' fields), and every registered
task (each id of the new revision's ``uav_cluster.TASKS`` with its frozen fields, in each action mode it accepts), is
stepped with B = 1 (through ``UAVClusterEnv``, the Gymnasium face) and B = 5 (``ClusterSim.step``, done clusters
reset), under the same seeded actions. Positions, world positions and velocity commands, links, observations, every
field of the step's result (graphs, flags, step counts, metrics), the reset and step infos must be equal, and rewards
equal bit for bit; fields and info keys that the new revision adds are not compared. An old revision that does not
have a case (a task registered later) is shown as ``-`` for it.
Then ``UAVClusterEnv.step`` and ``ClusterSim.step`` (n = 8 at B = 1, 64 and 1024, swarms of 32 and 128 UAVs in cubes
scaled to n = 8's density and in the 100 m cube, with resets timed apart, and the tasks) are timed in each revision,
in alternating rounds (every old revision, then the new one), and the medians and their ratios printed. The load
average of the machine is printed before and after: the timings are shared with whatever else runs (``--clock cpu``
times by the CPU time of the timing thread, which leaves out the time other jobs hold the core).

Usage, with the revisions before a change checked out beside the working tree::

    git worktree add /tmp/old_rev <commit>
    python benchmarks/compare_revisions.py --old /tmp/old_rev [--old /tmp/other_rev ...] [--new .] [--steps 2000]
        [--rounds 5] [--clock cpu]

It exits non-zero if any trajectory differs.
"""

from __future__ import annotations

import argparse
import itertools
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CASES: list[dict] = (
    [
        {"n_uavs": 6, "action_mode": mode, "boundary": boundary, "connectivity": target, "link_dropout": dropout}
        for mode, boundary, target, dropout in itertools.product(
            ("discrete", "polar", "cartesian"), ("rebound", "fail"), ("connected", "biconnected"), (0.0, 0.2)
        )
    ]
    + [
        # Large swarms: the graph kept per pair and searched sparsely (n >= graph.SPARSE_MIN_N in the new revision)
        {"n_uavs": 24, "action_mode": mode, "boundary": "fail", "connectivity": target, "link_dropout": dropout}
        for mode, target, dropout in itertools.product(("discrete", "cartesian"), ("connected", "biconnected"), (0.0, 0.2))
    ]
    + [
        # A number of UAVs drawn per episode from 4 to 16 (the rest absent), alone and on a registered task's fields
        {"n_uavs": (4, 16), "action_mode": mode, "boundary": "fail", "connectivity": "connected", "link_dropout": dropout}
        for mode, dropout in itertools.product(("discrete", "cartesian"), (0.0, 0.2))
    ]
    + [{"env_id": env_id, "n_uavs": (4, 16)} for env_id in ("UAVClusterJam-v0", "UAVClusterHold-v0")]
)

#: Action modes each registered task is stepped in (where its config accepts the mode).
TASK_MODES = ("discrete", "polar", "cartesian")

_WORKER = r"""
import pickle, sys, time
import numpy as np
import uav_cluster
from uav_cluster import ClusterConfig, ClusterSim, UAVClusterEnv

cases, steps, out, what = pickle.loads(bytes.fromhex(sys.argv[1])), int(sys.argv[2]), sys.argv[3], sys.argv[4]
clock = time.thread_time if sys.argv[5] == "cpu" else time.perf_counter
BASE = {"n_uavs": 6, "cube_size": 60.0, "max_steps": 40}

def config_of(case):
    # A registered task with its frozen fields (None where this revision does not have it), or fields over BASE.
    case = dict(case)
    env_id = case.pop("env_id", None)
    if env_id is None:
        return ClusterConfig(**{**BASE, **case})
    if env_id not in getattr(uav_cluster, "TASKS", {}):
        return None
    try:
        return uav_cluster.task_config(env_id, **case)
    except ValueError:  # a mode the task refuses (e.g. a separation its rally formation cannot certify)
        return "refused"

def actions(rng, mode, shape):
    if mode == "discrete":
        return rng.integers(0, 6, shape)
    a = rng.uniform(-1.0, 1.0, (*shape, 3))
    a[rng.random(a.shape) < 0.2] = -1.0  # edges of the action box
    a[rng.random(a.shape) < 0.1] = 1.0
    return a

def views(sim):
    # What a revision shows of the state besides the step's result (links only where it keeps them)
    shown = {"positions": sim.positions, "world_positions": sim.world_positions(),
             "world_velocity_commands": sim.world_velocity_commands()}
    if getattr(sim, "links", None) is not None:
        shown["links"] = sim.links
    return shown

def gym_face(config, steps):
    env = UAVClusterEnv(config=config)
    rng = np.random.default_rng(1)
    obs, info = env.reset(seed=0)
    rows = [("reset", obs, info)]
    for t in range(steps):
        obs, reward, term, trunc, info = env.step(actions(rng, config.action_mode, (env.sim.n_uavs,)))
        rows.append((obs, reward, term, trunc, views(env.sim), {k: np.asarray(v) for k, v in info.items()}))
        if term or trunc:
            obs, info = env.reset(seed=t + 1)
            rows.append(("reset", obs, info))
    return rows

def batched(config, steps, b=5):
    sim = ClusterSim(config, b)
    rng = np.random.default_rng(2)
    rows = [("reset", sim.reset(seed=10))]
    for t in range(steps):
        r = sim.step(actions(rng, config.action_mode, (b, sim.n_uavs)), compute_metrics=bool(rng.random() < 0.1))
        rows.append({**r._asdict(), **views(sim)})
        done = np.flatnonzero(r.terminated | r.truncated)
        if done.size:
            rows.append(("reset", sim.reset(seed=1000 + t, indices=done)))
    return rows

def trajectories(case, steps):
    config = config_of(case)
    if config is None or config == "refused":
        return config
    return gym_face(config, steps), batched(config, steps)

def rate(fn, seconds=1.0):
    fn()
    best = []
    for _ in range(5):
        calls, start = 0, clock()
        while (elapsed := clock() - start) < seconds / 5:
            for _ in range(10):
                fn()
            calls += 10
        best.append(elapsed / calls)
    return float(np.median(best))

def speed():
    env = UAVClusterEnv()
    env.reset(seed=0)
    moves = np.random.default_rng(0).integers(0, 6, (256, 8))
    k = [0]
    def env_step():
        k[0] += 1
        *_, term, trunc, _ = env.step(moves[k[0] % 256])
        if term or trunc:
            env.reset()
    out = {"UAVClusterEnv.step, n = 8": rate(env_step)}
    for b in (1, 64, 1024):
        sim = ClusterSim(ClusterConfig(), b)
        sim.reset(seed=0)
        acts = np.random.default_rng(0).integers(0, 6, (16, b, 8))
        def sim_step(sim=sim, acts=acts, k=[0]):
            k[0] += 1
            r = sim.step(acts[k[0] % 16])
            done = np.flatnonzero(r.terminated | r.truncated)
            if done.size:
                sim.reset(indices=done)
        out[f"ClusterSim.step, n = 8, B = {b}"] = rate(sim_step) / b  # per cluster-step
    # Large swarms, random moves, the connected target; resets timed apart (per cluster reset)
    for n, b, cube in ((32, 1024, 100 * 4 ** (1 / 3)), (32, 1024, 100.0), (128, 64, 100 * 16 ** (1 / 3)), (128, 64, 100.0)):
        step_s, reset_s = swarm(n, b, cube)
        out[f"ClusterSim.step, n = {n}, B = {b}, {cube:.0f} m cube"] = step_s / (b * n)  # per UAV-step
        out[f"ClusterSim.reset, n = {n}, {cube:.0f} m cube, per cluster"] = reset_s
    for env_id in ("UAVClusterJam-v0", "UAVClusterHold-v0"):  # where the revision has the task
        if env_id in getattr(uav_cluster, "TASKS", {}):
            step_s, _ = swarm(8, 1024, None, config=uav_cluster.task_config(env_id))
            out[f"ClusterSim.step, {env_id}, n = 8, B = 1024"] = step_s / (1024 * 8)
    return out

def swarm(n, b, cube, seconds=1.5, config=None):
    sim = ClusterSim(config or ClusterConfig(n_uavs=n, cube_size=cube), b)
    sim.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 6, (16, b, n))
    step_t = reset_t = 0.0
    steps = resets = 0
    start = clock()
    while clock() - start < seconds:
        t = clock()
        r = sim.step(acts[steps % 16])
        step_t += clock() - t
        steps += 1
        done = np.flatnonzero(r.terminated | r.truncated)
        if done.size:
            t = clock()
            sim.reset(indices=done)
            reset_t += clock() - t
            resets += done.size
    return step_t / steps, reset_t / max(resets, 1)

result = {"file": uav_cluster.__file__, "tasks": sorted(getattr(uav_cluster, "TASKS", {}))}
if what == "trajectories":
    result["runs"] = [trajectories(c, steps) for c in cases]
elif what == "speed":
    result["speed"] = speed()
with open(out, "wb") as f:
    pickle.dump(result, f)
"""


def _run(tree: Path, what: str, steps: int, out: Path, cases: list[dict] | None = None, clock: str = "wall") -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree / "envs"), os.environ.get("PYTHONPATH", "")]))
    args = [sys.executable, "-c", _WORKER, pickle.dumps(cases or []).hex(), str(steps), str(out), what, clock]
    subprocess.run(args, check=True, env=env, cwd=tempfile.gettempdir())
    with open(out, "rb") as f:
        result = pickle.load(f)
    if not result["file"].startswith(str(tree.resolve())):
        raise RuntimeError(f"{tree} imported uav_cluster from {result['file']}")
    return result


def _revision(tree: Path) -> str:
    """The commit of a work tree, ``+`` where its files differ from it."""
    git = ["git", "-C", str(tree)]
    try:
        commit = subprocess.run([*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run([*git, "status", "--porcelain", "--", "envs"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return str(tree)
    return commit.stdout.strip() + (" + working tree" if dirty.stdout.strip() else "")


def _same(a: object, b: object) -> bool:
    """
    Exact equality of an old revision's output ``a`` and a new one's ``b``; floats compared bit for bit (NaN equals NaN
    of the same bits). A dict of the new revision (an info, a step's fields) may add keys; every key of the old one
    must be equal.
    """
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() <= b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    x, y = np.asarray(a), np.asarray(b)
    if x.shape != y.shape or x.dtype != y.dtype:
        return False
    if x.dtype.kind == "f":
        return x.tobytes() == y.tobytes()
    return bool(np.array_equal(x, y))


def _label(case: dict) -> str:
    if "env_id" in case:
        return ", ".join([case["env_id"], *(f"{key} = {value}" for key, value in case.items() if key != "env_id")])
    return (
        f"n = {case['n_uavs']}, {case['action_mode']}, {case['boundary']}, {case['connectivity']}, "
        f"dropout {case['link_dropout']}"
    )


def _differing(old: object, new: object) -> str:
    """The number of steps that differ, ``-`` where the old revision has no such case."""
    if old is None or old == "refused" or new is None or new == "refused":
        return "-"
    (old_gym, old_batch), (new_gym, new_batch) = old, new
    differing = sum(not _same(x, y) for x, y in zip(old_gym + old_batch, new_gym + new_batch))
    return str(differing + abs(len(old_gym) - len(new_gym)) + abs(len(old_batch) - len(new_batch)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old", type=Path, action="append", required=True, help="work tree of an old revision (repeatable)")
    parser.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1], help="work tree of the new one")
    parser.add_argument("--steps", type=int, default=2000, help="steps per face and case")
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds per revision, alternating")
    parser.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="time by the wall clock, or by the CPU time of the timing thread (steadier where other jobs share the cores)",
    )
    args = parser.parse_args()
    names = [_revision(tree) for tree in args.old]
    print(f"load average (1, 5, 15 min) at the start: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        tasks = _run(args.new, "tasks", 0, Path(tmp) / "tasks.pkl")["tasks"]
        cases = CASES + [{"env_id": env_id, "action_mode": mode} for env_id in tasks for mode in TASK_MODES]
        new = _run(args.new, "trajectories", args.steps, Path(tmp) / "new.pkl", cases)
        olds = [_run(tree, "trajectories", args.steps, Path(tmp) / f"old{k}.pkl", cases) for k, tree in enumerate(args.old)]
        for name, old in zip(names, olds):
            print(f"old: {old['file']} ({name})")
        print(f"new: {new['file']} ({_revision(args.new)})\n")
        print(f"| case | B = 1 steps (gym face) | B = 5 steps | {' | '.join(f'differing steps vs {n}' for n in names)} |")
        print(f"|---|---|---|{'---|' * len(names)}")
        failures = 0
        for k, case in enumerate(cases):
            if new["runs"][k] == "refused":
                print(f"| {_label(case)} | (refused by the task's config) | | {' | '.join('-' for _ in names)} |")
                continue
            differing = [_differing(old["runs"][k], new["runs"][k]) for old in olds]
            failures += sum(int(d) for d in differing if d != "-")
            print(f"| {_label(case)} | {args.steps} | {args.steps} | {' | '.join(differing)} |")
        timings: dict[str, list[list[float]]] = {}  # name -> one list per revision (olds, then new) of round timings
        for k in range(args.rounds):
            rounds = [
                _run(tree, "speed", 0, Path(tmp) / f"speed{k}_{i}.pkl", clock=args.clock)["speed"]
                for i, tree in enumerate(args.old)
            ]
            rounds.append(_run(args.new, "speed", 0, Path(tmp) / f"speed{k}_new.pkl", clock=args.clock)["speed"])
            for name in rounds[-1]:
                per_revision = timings.setdefault(name, [[] for _ in rounds])
                for i, speeds in enumerate(rounds):
                    per_revision[i].append(speeds.get(name, np.nan))
    print(
        f"\nSpeed, median of {args.rounds} alternating rounds ({args.clock} clock): microseconds per env step, per "
        "cluster-step (n = 8), per UAV-step (swarms, with M UAV-steps/s) or per cluster reset"
    )
    print(f"| what | {' | '.join(names)} | new | {' | '.join(f'new / {n}' for n in names)} |")
    print(f"|---|{'---|' * (2 * len(names) + 1)}")
    for name, per_revision in timings.items():
        medians = [float(np.median(t)) * 1e6 for t in per_revision]
        new_med = medians[-1]
        ratios = [f"{new_med / m:.2f}" if m > 0 and new_med > 0 else "-" for m in medians[:-1]]  # NaN: not timed
        per_uav = "B = 1024," in name or "B = 64," in name or (name.endswith("n = 8, B = 1024") and "UAVCluster" in name)
        throughput = ""
        if per_uav and all(m > 0 for m in medians):
            throughput = f" ({' -> '.join(f'{1 / m:.2f}' for m in medians)} M/s)"
        print(f"| {name}{throughput} | {' | '.join(f'{m:.3f}' for m in medians)} | {' | '.join(ratios)} |")
    print(f"\nload average (1, 5, 15 min) at the end: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{failures} differing steps")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()

"""The simulator of two revisions side by side: trajectories equal exactly, and the speed of a step.

Each revision runs in its own process with its own ``uav_cluster`` (``<tree>/envs`` first on ``PYTHONPATH``), on the
same machine, in one job, so that no golden file made on another CPU (whose ``exp`` may round differently) is needed.
Every action mode, boundary, connectivity target and link dropout is stepped with B = 1 (through
``UAVClusterEnv``, the Gymnasium face) and B = 5 (``ClusterSim.step``, done clusters reset), under the same seeded
actions. Positions, world positions and velocity commands, observations, graphs (components, connectivity,
biconnectivity, algebraic connectivity), flags and step counts must be equal, and rewards equal bit for bit; info keys
that the new revision adds are not compared.
Then ``UAVClusterEnv.step`` and ``ClusterSim.step`` (n = 8, and swarms of 32 and 128 UAVs in cubes scaled to n = 8's
density and in the 100 m cube, with resets timed apart) are timed in each revision, alternately, and the ratios
printed.

Usage, with the revision before a change checked out beside the working tree::

    git worktree add /tmp/old_rev <commit>
    python benchmarks/compare_revisions.py --old /tmp/old_rev [--new .] [--steps 2000]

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

CASES = [
    {"n_uavs": 6, "action_mode": mode, "boundary": boundary, "connectivity": target, "link_dropout": dropout}
    for mode, boundary, target, dropout in itertools.product(
        ("discrete", "polar", "cartesian"), ("rebound", "fail"), ("connected", "biconnected"), (0.0, 0.2)
    )
] + [
    # Large swarms: the graph kept per pair and searched sparsely (n >= graph.SPARSE_MIN_N in the new revision)
    {"n_uavs": 24, "action_mode": mode, "boundary": "fail", "connectivity": target, "link_dropout": dropout}
    for mode, target, dropout in itertools.product(("discrete", "cartesian"), ("connected", "biconnected"), (0.0, 0.2))
]

_WORKER = r"""
import pickle, sys, time
import numpy as np
import uav_cluster
from uav_cluster import ClusterConfig, ClusterSim, UAVClusterEnv

cases, steps, out, what = pickle.loads(bytes.fromhex(sys.argv[1])), int(sys.argv[2]), sys.argv[3], sys.argv[4]
FIELDS = ("observations", "local_rewards", "global_reward", "terminated", "truncated", "success", "connected",
          "n_components", "exceeded", "boundary_failure", "steps", "metrics_computed", "algebraic_connectivity",
          "biconnected")
BASE = {"n_uavs": 6, "cube_size": 60.0, "max_steps": 40}

def actions(rng, mode, shape):
    if mode == "discrete":
        return rng.integers(0, 6, shape)
    a = rng.uniform(-1.0, 1.0, (*shape, 3))
    a[rng.random(a.shape) < 0.2] = -1.0  # edges of the action box
    a[rng.random(a.shape) < 0.1] = 1.0
    return a

def gym_face(case, steps):
    env = UAVClusterEnv(**{**BASE, **case})
    rng = np.random.default_rng(1)
    obs, info = env.reset(seed=0)
    rows = [("reset", obs, info["world_positions"])]
    for t in range(steps):
        obs, reward, term, trunc, info = env.step(actions(rng, case["action_mode"], (env.sim.n_uavs,)))
        rows.append((obs, reward, term, trunc, env.sim.positions, {k: np.asarray(v) for k, v in info.items()}))
        if term or trunc:
            obs, info = env.reset(seed=t + 1)
            rows.append(("reset", obs, info["world_positions"]))
    return rows

def batched(case, steps, b=5):
    sim = ClusterSim(ClusterConfig(**{**BASE, **case}), b)
    rng = np.random.default_rng(2)
    rows = [("reset", sim.reset(seed=10))]
    for t in range(steps):
        r = sim.step(actions(rng, case["action_mode"], (b, sim.n_uavs)), compute_metrics=bool(rng.random() < 0.1))
        views = (sim.positions, sim.world_positions(), sim.world_velocity_commands())
        rows.append(tuple(getattr(r, f) for f in FIELDS) + views)
        done = np.flatnonzero(r.terminated | r.truncated)
        if done.size:
            rows.append(("reset", sim.reset(seed=1000 + t, indices=done)))
    return rows

def rate(fn, seconds=1.0):
    fn()
    best = []
    for _ in range(5):
        calls, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < seconds / 5:
            fn(); calls += 1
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
    for env_id in ("UAVClusterJam-v0", "UAVClusterHold-v0"):  # where both revisions have the task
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
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        t = time.perf_counter()
        r = sim.step(acts[steps % 16])
        step_t += time.perf_counter() - t
        steps += 1
        done = np.flatnonzero(r.terminated | r.truncated)
        if done.size:
            t = time.perf_counter()
            sim.reset(indices=done)
            reset_t += time.perf_counter() - t
            resets += done.size
    return step_t / steps, reset_t / max(resets, 1)

result = {"file": uav_cluster.__file__}
if what == "trajectories":
    result["runs"] = [(gym_face(c, steps), batched(c, steps)) for c in cases]
else:
    result["speed"] = speed()
with open(out, "wb") as f:
    pickle.dump(result, f)
"""


def _run(tree: Path, what: str, steps: int, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree / "envs"), os.environ.get("PYTHONPATH", "")]))
    args = [sys.executable, "-c", _WORKER, pickle.dumps(CASES).hex(), str(steps), str(out), what]
    subprocess.run(args, check=True, env=env, cwd=tempfile.gettempdir())
    with open(out, "rb") as f:
        result = pickle.load(f)
    if not result["file"].startswith(str(tree.resolve())):
        raise RuntimeError(f"{tree} imported uav_cluster from {result['file']}")
    return result


def _same(a: object, b: object) -> bool:
    """
    Exact equality of an old revision's output ``a`` and a new one's ``b``; floats compared bit for bit (NaN equals NaN
    of the same bits). An info dict of the new revision may add keys; every key of the old one must be equal.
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old", type=Path, required=True, help="work tree of the old revision")
    parser.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1], help="work tree of the new one")
    parser.add_argument("--steps", type=int, default=2000, help="steps per face and case")
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds per revision, alternating")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = _run(args.old, "trajectories", args.steps, Path(tmp) / "old.pkl")
        new = _run(args.new, "trajectories", args.steps, Path(tmp) / "new.pkl")
        print(f"old: {old['file']}\nnew: {new['file']}\n")
        print("| n | action mode | boundary | target | dropout | B = 1 steps (gym face) | B = 5 steps | differing steps |")
        print("|---|---|---|---|---|---|---|---|")
        failures = 0
        for case, (old_gym, old_batch), (new_gym, new_batch) in zip(CASES, old["runs"], new["runs"]):
            differing = sum(not _same(x, y) for x, y in zip(old_gym + old_batch, new_gym + new_batch))
            differing += abs(len(old_gym) - len(new_gym)) + abs(len(old_batch) - len(new_batch))
            failures += differing
            print(f"| {' | '.join(str(v) for v in case.values())} | {args.steps} | {args.steps} | {differing} |")
        timings: dict[str, list[tuple[float, float]]] = {}
        for k in range(args.rounds):
            o = _run(args.old, "speed", 0, Path(tmp) / f"old_speed{k}.pkl")["speed"]
            n = _run(args.new, "speed", 0, Path(tmp) / f"new_speed{k}.pkl")["speed"]
            for name in o:
                timings.setdefault(name, []).append((o[name], n[name]))
    print(
        f"\nSpeed, median of {args.rounds} alternating rounds: microseconds per env step, per cluster-step (n = 8), "
        "per UAV-step (swarms, with M UAV-steps/s) or per cluster reset"
    )
    print("| what | old | new | new / old |\n|---|---|---|---|")
    for name, pairs in timings.items():
        o_med, n_med = np.median([p[0] for p in pairs]) * 1e6, np.median([p[1] for p in pairs]) * 1e6
        if not (o_med > 0 and n_med > 0):  # no reset happened in the timed window
            print(f"| {name} | {o_med:.3f} | {n_med:.3f} | - |")
            continue
        per_uav = "B = 1024," in name or "B = 64," in name or (name.endswith("n = 8, B = 1024") and "UAVCluster" in name)
        throughput = f" ({1 / o_med:.2f} M/s -> {1 / n_med:.2f} M/s)" if per_uav else ""
        print(f"| {name}{throughput} | {o_med:.3f} | {n_med:.3f} | {n_med / o_med:.2f} |")
    print(f"\n{failures} differing steps")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()

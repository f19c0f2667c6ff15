"""Speed of the simulator and its faces, and the scripted controllers' metrics.

Prints, in one run:
1. ClusterSim throughput (UAV-steps per second, every StepResult field computed) for
   B in {1, 64, 1024} clusters and n in {8, 12, 32} UAVs;
2. microseconds per UAVClusterEnv.step (info dict included);
3. B clusters as SB3's DummyVecEnv of UAVClusterEnvs against one ClusterVecEnv, and the
   ClusterVecEnv's overhead over the bare ClusterSim;
4. evaluate_cluster of FlyToNavigator and RandomController on the test env, n = 8, 10, 12;
5. swarms: n = 8 (B = 1024), 32 (B = 1024) and 128 (B = 64) with random moves and the connected target, in a cube
   scaled to n = 8's density, ``100 (n / 8)^(1/3)`` m, and in the 100 m cube; end-of-episode metrics included,
   the time of resets apart; and the tasks of ``uav_cluster.TASKS`` at n = 8, B = 1024.

Usage: ``python benchmarks/bench_env.py [--quick] [--swarms]``
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

from sb3_demaddpg import make_cluster_vec_env
from uav_cluster import (
    TASKS,
    ClusterConfig,
    ClusterSim,
    FlyToNavigator,
    RandomController,
    UAVClusterEnv,
    evaluate_cluster,
    graph,
    task_config,
)


def _rate(step: Callable[[], None], min_time: float) -> float:
    """Calls per second of ``step``, median of 5 timed blocks of at least ``min_time / 5`` s each."""
    step()
    rates = []
    for _ in range(5):
        calls, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < min_time / 5:
            step()
            calls += 1
        rates.append(calls / elapsed)
    return float(np.median(rates))


def _actions(rng: np.random.Generator, b: int, n: int, count: int = 64) -> list[np.ndarray]:
    return [rng.integers(0, 6, size=(b, n)) for _ in range(count)]


def bench_sim(min_time: float) -> None:
    print("\n## ClusterSim.step (all outputs), UAV-steps/s")
    print(f"| n \\ B | {' | '.join(str(b) for b in (1, 64, 1024))} |")
    print("|---|---|---|---|")
    rng = np.random.default_rng(0)
    for n in (8, 12, 32):
        row = []
        for b in (1, 64, 1024):
            sim = ClusterSim(ClusterConfig(n_uavs=n), b)
            sim.reset(seed=0)
            actions = _actions(rng, b, n)
            k = [0]

            def step(sim: ClusterSim = sim, actions: list[np.ndarray] = actions, k: list[int] = k) -> None:
                result = sim.step(actions[k[0] % len(actions)])
                k[0] += 1
                done = result.terminated | result.truncated
                if done.any():
                    sim.reset(indices=np.flatnonzero(done))

            row.append(_rate(step, min_time) * b * n)
        print(f"| {n} | " + " | ".join(f"{r / 1e6:.2f} M" for r in row) + " |")


def bench_gym_step(min_time: float) -> None:
    env = UAVClusterEnv()
    env.reset(seed=0)
    actions = _actions(np.random.default_rng(0), 1, 8)
    k = [0]

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(actions[k[0] % len(actions)][0])
        k[0] += 1
        if terminated or truncated:
            env.reset()

    print(f"\n## UAVClusterEnv.step (n = 8, info included): {1e6 / _rate(step, min_time):.1f} us")


def bench_vec_envs(min_time: float) -> None:
    print("\n## B clusters of n = 8: vectorised env steps per second")
    print("| B | DummyVecEnv | ClusterVecEnv | speed-up | bare ClusterSim | ClusterVecEnv overhead |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for b in (16, 64, 1024):
        actions = _actions(rng, b, 8)
        dummy = make_vec_env(UAVClusterEnv, n_envs=b, seed=0)
        batched = make_cluster_vec_env(b, seed=0)
        sim = ClusterSim(ClusterConfig(), b)
        for env in (dummy, batched):
            env.reset()
        sim.reset(seed=0)
        k = [0]

        def vec_step(env: VecEnv, actions: list[np.ndarray] = actions, k: list[int] = k) -> Callable[[], None]:
            def step() -> None:
                env.step(actions[k[0] % len(actions)])
                k[0] += 1

            return step

        def sim_step(sim: ClusterSim = sim, actions: list[np.ndarray] = actions, k: list[int] = k) -> None:
            result = sim.step(actions[k[0] % len(actions)])
            k[0] += 1
            done = result.terminated | result.truncated
            if done.any():
                sim.reset(indices=np.flatnonzero(done))

        dummy_rate = _rate(vec_step(dummy), min_time) if b <= 64 else float("nan")
        batched_rate = _rate(vec_step(batched), min_time)
        sim_rate = _rate(sim_step, min_time)
        overhead = 1e6 / batched_rate - 1e6 / sim_rate
        speedup = f"{batched_rate / dummy_rate:.1f}x" if b <= 64 else "(not run)"
        dummy_text = f"{dummy_rate:.0f}" if b <= 64 else "(not run)"
        print(
            f"| {b} | {dummy_text} | {batched_rate:.0f} | {speedup} | {sim_rate:.0f} | "
            f"{overhead:.0f} us/step ({overhead / b:.1f} us per cluster) |"
        )


def bench_controllers(episodes: int) -> None:
    print(f"\n## Scripted controllers on the test env (boundary='fail'), {episodes} episodes, seed 0")
    print("| controller | n | success rate | mean steps to connect | exceed rate | mean team return | time |")
    print("|---|---|---|---|---|---|---|")
    for n in (8, 10, 12):
        space = UAVClusterEnv(n_uavs=n).action_space
        for name, controller in (("FlyToNavigator", FlyToNavigator(space)), ("random", RandomController(space, seed=0))):
            start = time.perf_counter()
            result = evaluate_cluster(controller, n_episodes=episodes, seed=0, n_uavs=n)
            elapsed = time.perf_counter() - start
            print(
                f"| {name} | {n} | {result.success_rate:.3f} | {result.mean_steps_to_connect:.1f} | "
                f"{result.exceed_rate:.3f} | {result.mean_team_return:.1f} | {elapsed:.2f} s |"
            )


def _swarm(config: ClusterConfig, b: int, seconds: float) -> tuple[float, float, float]:
    """UAV-steps/s of ``ClusterSim.step`` alone, ms per cluster reset, and the resets per cluster-step."""
    sim = ClusterSim(config, b)
    sim.reset(seed=0)
    n = config.n_uavs
    actions = _actions(np.random.default_rng(0), b, n, count=16)
    step_time = reset_time = 0.0
    steps = resets = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        t = time.perf_counter()
        result = sim.step(actions[steps % len(actions)])
        step_time += time.perf_counter() - t
        steps += 1
        done = np.flatnonzero(result.terminated | result.truncated)
        if done.size:
            t = time.perf_counter()
            sim.reset(indices=done)
            reset_time += time.perf_counter() - t
            resets += done.size
    return steps * b * n / step_time, 1e3 * reset_time / max(resets, 1), resets / (steps * b)


def bench_swarms(min_time: float) -> None:
    print("\n## Swarms: ClusterSim.step with random moves, connected target, end-of-episode metrics included")
    print("| n | B | cube | UAV-steps/s (steps alone) | reset, ms per cluster | resets per cluster-step |")
    print("|---|---|---|---|---|---|")
    for n, b in ((8, 1024), (32, 1024), (128, 64)):
        for cube in sorted({100.0 * (n / 8) ** (1 / 3), 100.0}, reverse=True):
            rate, reset_ms, resets = _swarm(ClusterConfig(n_uavs=n, cube_size=cube), b, 2 * min_time)
            print(f"| {n} | {b} | {cube:.0f} m | {rate / 1e6:.2f} M | {reset_ms:.3f} | {resets:.4f} |")
    print("\n## The costly metrics per graph (16 random graphs), ms: computed on an episode's last step or on request")
    print("| n | cube | biconnected | algebraic connectivity | components |")
    print("|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for n, cube in ((32, 100.0 * 4 ** (1 / 3)), (128, 100.0 * 16 ** (1 / 3)), (128, 100.0)):
        adj = graph.adjacency_bl(rng.uniform(-cube / 2, cube / 2, (3, n, 16)), 30.0)
        costs = [
            1e3 / _rate(lambda f=f, adj=adj: f(adj), min_time) / 16  # per graph
            for f in (graph.biconnected_bl, graph.algebraic_connectivity_bl, graph.n_components_bl)
        ]
        print(f"| {n} | {cube:.0f} m | " + " | ".join(f"{c:.3f}" for c in costs) + " |")
    print("\n## The tasks at n = 8, B = 1024 (their own observations, jammer and losses), random moves")
    print("| task | UAV-steps/s (steps alone) | reset, ms per cluster | resets per cluster-step |")
    print("|---|---|---|---|")
    for env_id in TASKS:
        rate, reset_ms, resets = _swarm(task_config(env_id), 1024, 2 * min_time)
        print(f"| {env_id} | {rate / 1e6:.2f} M | {reset_ms:.3f} | {resets:.4f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short timings and 100 episodes (a smoke run)")
    parser.add_argument("--swarms", action="store_true", help="only the swarms and tasks section")
    args = parser.parse_args()
    min_time = 0.25 if args.quick else 2.0
    machine = platform.processor() or platform.machine()
    print(f"# bench_env: {machine}, numpy {np.__version__}, python {platform.python_version()}")
    if not args.swarms:
        bench_sim(min_time)
        bench_gym_step(min_time)
        bench_vec_envs(min_time)
        bench_controllers(100 if args.quick else 1000)
    bench_swarms(min_time)


if __name__ == "__main__":
    main()

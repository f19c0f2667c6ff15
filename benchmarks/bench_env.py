"""Speed of the simulator and its faces, and the scripted controllers' metrics.

Prints, in one run:
1. ClusterSim throughput (UAV-steps per second, every StepResult field computed) for
   B in {1, 64, 1024} clusters and n in {8, 12, 32} UAVs;
2. microseconds per UAVClusterEnv.step (info dict included);
3. B clusters as SB3's DummyVecEnv of UAVClusterEnvs against one ClusterVecEnv, and the
   ClusterVecEnv's overhead over the bare ClusterSim;
4. evaluate_cluster of FlyToNavigator and RandomController on the test env, n = 8, 10, 12.

Usage: ``python benchmarks/bench_env.py [--quick]``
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
from uav_cluster import ClusterConfig, ClusterSim, FlyToNavigator, RandomController, UAVClusterEnv, evaluate_cluster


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short timings and 100 episodes (a smoke run)")
    args = parser.parse_args()
    min_time = 0.25 if args.quick else 2.0
    machine = platform.processor() or platform.machine()
    print(f"# bench_env: {machine}, numpy {np.__version__}, python {platform.python_version()}")
    bench_sim(min_time)
    bench_gym_step(min_time)
    bench_vec_envs(min_time)
    bench_controllers(100 if args.quick else 1000)


if __name__ == "__main__":
    main()

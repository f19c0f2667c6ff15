"""How fast the planner solves its formation SOCPs and plans whole evaluations, as tables.

1. One SOCP per start (the minimum spanning tree of each test episode at n = 8), solved four ways: a fresh cvxpy
   problem per episode, one parameterised (DPP) cvxpy problem re-solved with new parameters, and the planner's own
   sparse build for Clarabel, one problem per call and in blocks of 32. All four use Clarabel; the times are per
   SOCP and the ratios are against the fresh cvxpy problem measured in the same run. The cvxpy rows need
   ``pip install -e ".[bench]"`` (constrained by the lock).
2. ``evaluate_cluster(CentralPlanner(), 1000)`` at n = 8 in each action mode: all candidate trees, local search,
   the flights that verify the plans and the evaluation itself, against ``FlyToNavigator`` evaluated in the same run.

    python benchmarks/bench_planner.py --episodes 1000 --socps 200
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from uav_cluster import CentralPlanner, ClusterSim, FlyToNavigator, UAVClusterEnv, evaluate_cluster, make_config
from uav_cluster.planner import minimum_spanning_tree_edges, solve_tree_formations

TEST_SEED = 1_000_000


def _cvxpy_rows(starts: np.ndarray, trees: np.ndarray, v: float, d: float, h: float) -> list[tuple[str, float, np.ndarray]]:
    try:
        import cvxpy as cp
    except ImportError:
        print('cvxpy is not installed (pip install -e ".[bench]"): its rows are left out')
        return []
    n = starts.shape[1]

    def incidence(tree: np.ndarray) -> np.ndarray:
        matrix = np.zeros((n - 1, n))
        matrix[np.arange(n - 1), tree[:, 0]] = 1.0
        matrix[np.arange(n - 1), tree[:, 1]] = -1.0
        return matrix

    def problem(p, a):
        q, t = cp.Variable((n, 3)), cp.Variable()
        constraints = [cp.norm(q - p, 2, axis=1) <= v * t, cp.norm(a @ q, 2, axis=1) <= d, q <= h, q >= -h]
        return cp.Problem(cp.Minimize(t), constraints), t

    rows = []
    begin = time.perf_counter()
    fresh = []
    for p, tree in zip(starts, trees):
        prob, t = problem(p, incidence(tree))
        prob.solve(solver=cp.CLARABEL)
        fresh.append(t.value)
    rows.append(("cvxpy, a fresh problem per SOCP", (time.perf_counter() - begin) / len(starts), np.array(fresh)))

    p_param, a_param = cp.Parameter((n, 3)), cp.Parameter((n - 1, n))
    prob, t = problem(p_param, a_param)
    p_param.value, a_param.value = starts[0], incidence(trees[0])
    prob.solve(solver=cp.CLARABEL)  # compiled once, outside the timing
    begin = time.perf_counter()
    dpp = []
    for p, tree in zip(starts, trees):
        p_param.value, a_param.value = p, incidence(tree)
        prob.solve(solver=cp.CLARABEL)
        dpp.append(t.value)
    rows.append(("cvxpy, one parameterised (DPP) problem", (time.perf_counter() - begin) / len(starts), np.array(dpp)))
    return rows


def socp_table(n_socps: int) -> str:
    cfg = make_config()
    sim = ClusterSim(cfg, n_socps)
    sim.reset(seed=TEST_SEED)
    starts = sim.positions
    trees = minimum_spanning_tree_edges(starts)
    v, d, h = cfg.v_max, cfg.link_range, cfg.half_extent
    rows = _cvxpy_rows(starts, trees, v, d, h)
    for label, chunk in (("sparse build for Clarabel, one SOCP per call", 1), ("sparse build for Clarabel, blocks of 32", 32)):
        begin = time.perf_counter()
        solved = solve_tree_formations(starts, trees, v, d, h, chunk=chunk)
        rows.append((label, (time.perf_counter() - begin) / n_socps, solved.solver_times))
    reference = rows[0]
    lines = [
        f"{n_socps} SOCPs (n = 8, the minimum spanning tree of each test episode), Clarabel in every row:",
        "",
        f"| how | ms per SOCP | speed-up over {reference[0]} | largest difference in T from it (s) |",
        "|---|---|---|---|",
    ]
    for label, seconds, times in rows:
        lines.append(
            f"| {label} | {seconds * 1e3:.2f} | {reference[1] / seconds:.1f}x | {np.abs(times - reference[2]).max():.1e} |"
        )
    return "\n".join(lines)


def evaluation_table(n_episodes: int) -> str:
    lines = [
        f"`evaluate_cluster` on {n_episodes} test episodes at n = 8 (test env, seeds from {TEST_SEED:,}):",
        "",
        "| action mode | FlyToNavigator (s) | CentralPlanner: planned and flown (s) | ratio | planner steps | "
        "FlyToNavigator steps |",
        "|---|---|---|---|---|---|",
    ]
    for mode in ("discrete", "cartesian", "polar"):
        space = UAVClusterEnv(action_mode=mode).action_space
        begin = time.perf_counter()
        scripted = evaluate_cluster(
            FlyToNavigator(space, None if mode == "discrete" else mode), n_episodes, TEST_SEED, action_mode=mode
        )
        scripted_s = time.perf_counter() - begin
        begin = time.perf_counter()
        planned = evaluate_cluster(CentralPlanner(), n_episodes, TEST_SEED, action_mode=mode)
        planned_s = time.perf_counter() - begin
        lines.append(
            f"| {mode} | {scripted_s:.2f} | {planned_s:.1f} | {planned_s / scripted_s:.0f}x | "
            f"{planned.mean_steps_to_connect:.2f} | {scripted.mean_steps_to_connect:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=1000, help="test episodes of the evaluation table")
    parser.add_argument("--socps", type=int, default=200, help="SOCPs of the solver table")
    args = parser.parse_args()
    print(socp_table(args.socps))
    print()
    print(evaluation_table(args.episodes))


if __name__ == "__main__":
    main()

"""
The joint view of the MPE2 scenarios: its cost per step against MPE2's own step, and padding against groups.

Table 1, side by side in one process: ``parallel_env.step`` of the scenario with per-agent random actions, and
``PettingZooJointEnv.step`` of the same scenario with the same actions as one joint array (its teams from the shipped
table). Blocks of steps alternate between the two, and the overhead is the median over blocks of
``joint / raw - 1``. Resets are outside the timers.

Table 2, the two layouts for agents of different sizes, on each scenario's spaces: the actors' forward and backward
pass on a minibatch, padded (one stacked network over all agents, at the widest sizes, the padding masked) against
grouped (one stacked network per group of agents with the same sizes, each at its own sizes), as the median of
alternating blocks; and the width of a centralised critic's input, padded against unpadded.

    python benchmarks/bench_joint_view.py            # every scenario
    python benchmarks/bench_joint_view.py --quick    # fewer blocks
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import time
from collections import Counter
from typing import Any

import numpy as np
import torch as th

from sb3_demaddpg import PettingZooJointEnv
from sb3_demaddpg.common.layers import BatchedMLP
from sb3_demaddpg.common.spaces import padding_masks
from sb3_demaddpg.pettingzoo.ids import mpe2_team_table
from sb3_demaddpg.pettingzoo.teams import resolve_teams

# (scenario, parallel_env keywords); simple_spread N=3 is the homogeneous reference
SCENARIOS: list[tuple[str, dict[str, Any]]] = [
    ("simple_spread_v4", {"N": 3}),
    ("simple_speaker_listener_v4", {}),
    ("simple_adversary_v3", {}),
    ("simple_tag_v4", {}),
    ("simple_push_v3", {}),
    ("simple_crypto_v3", {}),
    ("simple_world_comm_v3", {}),
    ("collect_treasure_v1", {}),
]


def _make(scenario: str, kwargs: dict[str, Any]) -> Any:
    module = importlib.import_module(f"mpe2.{scenario}")
    return module.parallel_env(max_cycles=25, **kwargs)


def _joint(scenario: str, kwargs: dict[str, Any]) -> PettingZooJointEnv:
    parallel_env = _make(scenario, kwargs)
    table = mpe2_team_table(f"mpe2.{scenario}")
    assert table is not None
    return PettingZooJointEnv(parallel_env, teams=resolve_teams(parallel_env.possible_agents, table))


def _time_steps(step: Any, reset: Any, actions: list[Any]) -> float:
    """Seconds spent in ``step`` over ``actions``; an episode that ends is reset outside the timer."""
    total = 0.0
    for action in actions:
        start = time.perf_counter()
        done = step(action)
        total += time.perf_counter() - start
        if done:
            reset()
    return total


def step_overhead(scenario: str, kwargs: dict[str, Any], blocks: int, steps: int) -> dict[str, float]:
    raw, joint = _make(scenario, kwargs), _joint(scenario, kwargs)
    rng = np.random.default_rng(0)
    moves = [rng.integers(0, joint.action_space.nvec) for _ in range(steps)]  # type: ignore[attr-defined]
    raw_actions = [{agent: int(m[i]) for i, agent in enumerate(joint.possible_agents)} for m in moves]

    def raw_step(action: dict[str, int]) -> bool:
        _, _, terminations, truncations, _ = raw.step(action)
        return all(terminations.values()) or all(truncations.values())

    def joint_step(action: np.ndarray) -> bool:
        _, _, terminated, truncated, _ = joint.step(action)
        return terminated or truncated

    raw.reset(seed=0)
    joint.reset(seed=0)
    ratios, raw_us, joint_us = [], [], []
    for _ in range(blocks):
        t_raw = _time_steps(raw_step, lambda: raw.reset(seed=0), raw_actions)
        t_joint = _time_steps(joint_step, lambda: joint.reset(seed=0), moves)
        ratios.append(t_joint / t_raw - 1.0)
        raw_us.append(t_raw / steps * 1e6)
        joint_us.append(t_joint / steps * 1e6)
    return {
        "raw_us": statistics.median(raw_us),
        "joint_us": statistics.median(joint_us),
        "overhead": statistics.median(ratios),
    }


def _pass(nets: list[tuple[BatchedMLP, th.Tensor]]) -> None:
    """Forward and backward of the given stacked actors on their inputs."""
    loss = sum(mlp(x).square().mean() for mlp, x in nets)
    assert isinstance(loss, th.Tensor)
    loss.backward()


def layouts(scenario: str, kwargs: dict[str, Any], blocks: int, batch: int = 256, repeats: int = 50) -> dict[str, Any]:
    joint = _joint(scenario, kwargs)
    obs_dims, act_dims = joint.observation_dims, joint.action_dims
    n, width, act_width = len(obs_dims), max(obs_dims), max(act_dims)
    obs_mask, act_mask = padding_masks(obs_dims, act_dims, width, act_width)
    padded_mlp = BatchedMLP(n, width, act_width, [64, 64], input_mask=obs_mask, output_mask=act_mask)
    padded = [(padded_mlp, th.randn(n, batch, width))]
    groups = Counter(zip(obs_dims, act_dims))
    grouped = [(BatchedMLP(k, o, a, [64, 64]), th.randn(k, batch, o)) for (o, a), k in groups.items()]
    ratios, padded_us, grouped_us = [], [], []
    for _ in range(blocks):
        times = []
        for nets in (padded, grouped):
            start = time.perf_counter()
            for _ in range(repeats):
                _pass(nets)
            times.append((time.perf_counter() - start) / repeats)
        padded_us.append(times[0] * 1e6)
        grouped_us.append(times[1] * 1e6)
        ratios.append(times[0] / times[1])
    return {
        "groups": len(groups),
        "padded_us": statistics.median(padded_us),
        "grouped_us": statistics.median(grouped_us),
        "ratio": statistics.median(ratios),
        "critic_padded": n * (width + act_width),
        "critic_unpadded": sum(obs_dims) + sum(act_dims),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="3 blocks instead of 15")
    args = parser.parse_args()
    th.set_num_threads(1)
    blocks = 3 if args.quick else 15
    print(f"torch {th.__version__}, 1 thread; {blocks} alternating blocks each\n")
    print("Table 1: the joint view's cost per step against the MPE2 step (500 steps per block)\n")
    print("| scenario | agents | obs sizes | moves | MPE2 step (us) | joint view step (us) | overhead |")
    print("|---|---|---|---|---|---|---|")
    for scenario, kwargs in SCENARIOS:
        joint = _joint(scenario, kwargs)
        row = step_overhead(scenario, kwargs, blocks, steps=500)
        print(
            f"| {scenario}{' N=3' if kwargs else ''} | {joint.n_agents} | {sorted(set(joint.observation_dims))} | "
            f"{sorted(set(joint.action_dims))} | {row['raw_us']:.0f} | {row['joint_us']:.0f} | {100 * row['overhead']:.1f}% |"
        )
    print("\nTable 2: padded against grouped actors (forward + backward, batch 256, hidden [64, 64])\n")
    print("| scenario | groups | padded (us) | grouped (us) | padded / grouped | critic input, padded | unpadded |")
    print("|---|---|---|---|---|---|---|")
    for scenario, kwargs in SCENARIOS[1:]:
        row = layouts(scenario, kwargs, blocks)
        print(
            f"| {scenario} | {row['groups']} | {row['padded_us']:.0f} | {row['grouped_us']:.0f} | {row['ratio']:.2f} | "
            f"{row['critic_padded']} | {row['critic_unpadded']} |"
        )


if __name__ == "__main__":
    main()

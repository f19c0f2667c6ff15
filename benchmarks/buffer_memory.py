"""Bytes per transition of the replay buffer, and the memory of a full buffer, for the UAV tasks at several n.

Each row builds the real ``MultiAgentReplayBuffer`` of the algorithms (its ``buffer_size`` transitions of one env)
and adds up the ``nbytes`` of its arrays: observations and next observations, one-hot actions, the team, local and
global rewards, dones, timeouts, and the alive masks at s and s' where agents leave. numpy allocates the arrays
lazily, so a buffer takes this memory as it fills.

Usage: ``python benchmarks/buffer_memory.py``
"""

from __future__ import annotations

import argparse

import numpy as np

from sb3_demaddpg import make_cluster_vec_env
from sb3_demaddpg.common.buffers import MultiAgentReplayBuffer

#: (label, ClusterConfig fields, agents_leave)
CASES = [
    ("UAVCluster-v0, n = 8", {"n_uavs": 8}, False),
    ("neighbours K = 4, n = 8 (the jamming task)", {"n_uavs": 8, "observation": "neighbours", "neighbour_slots": 4}, False),
    ("neighbours K = 4, n = 8, losses (hold task)", {"n_uavs": 8, "observation": "neighbours", "neighbour_slots": 4}, True),
    ("neighbours K = 8, n = 16", {"n_uavs": 16, "observation": "neighbours", "neighbour_slots": 8}, True),
    ("neighbours K = 8, n = 32", {"n_uavs": 32, "observation": "neighbours", "neighbour_slots": 8}, True),
    ("neighbours K = 8, n = 64", {"n_uavs": 64, "observation": "neighbours", "neighbour_slots": 8}, True),
]


def transition_bytes(fields: dict[str, object], agents_leave: bool, rows: int = 1_000) -> float:
    """Bytes per stored transition of the algorithms' buffer on a ``make_cluster_vec_env(1, **fields)``."""
    env = make_cluster_vec_env(1, cube_size=400.0, **fields)
    buffer = MultiAgentReplayBuffer(rows, env.observation_space, env.action_space, device="cpu", agents_leave=agents_leave)
    arrays = [value for value in vars(buffer).values() if isinstance(value, np.ndarray) and value.shape[:1] == (rows,)]
    return sum(array.nbytes for array in arrays) / rows


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None).parse_args()
    print("## Replay buffer memory (float32 arrays, one-hot actions of 6 moves)\n")
    print("| case | obs_dim | bytes per transition | 1,000,000 transitions (GB) | 200,000 transitions (GB) |")
    print("|---|---|---|---|---|")
    for label, fields, leave in CASES:
        obs_dim = make_cluster_vec_env(1, cube_size=400.0, **fields).observation_space.shape[1]
        size = transition_bytes(fields, leave)
        print(f"| {label} | {obs_dim} | {size:,.0f} | {size * 1e6 / 1e9:.2f} | {size * 2e5 / 1e9:.2f} |")


if __name__ == "__main__":
    main()

"""The algorithms of two revisions side by side: the first updates on a fixed seed are equal bit for bit.

Each revision trains in its own process with its own ``sb3_demaddpg`` and ``uav_cluster`` (``<tree>`` and
``<tree>/envs`` first on ``PYTHONPATH``), on the same machine, in one job. Every setting trains on 4 envs from seed 0
until 50 updates are done (one per vectorised step after ``learning_starts``), then every parameter of every network
and optimiser state is compared byte for byte, with the replay buffer's rows. The envs: clusters of 4 UAVs; the hold
task with 2 UAVs lost per episode (the alive masks of agents that leave); both with neighbour sensing (slots that
the set encoders and set critics read); and MPE2's simple_tag in its two teams (one global critic per team, agents
of different observation sizes padded to one width).

Usage, with the revision before a change checked out beside the working tree::

    git worktree add /tmp/old_rev <commit>
    python benchmarks/compare_updates.py --old /tmp/old_rev [--new .] [--updates 50]

It prints a row per setting and exits non-zero if any differs. Settings that an old revision does not know are left
out (the polar action chart).
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

#: The hold task with UAVs lost mid-episode
LEAVING = "leaving"
#: MPE2's simple_tag in its two teams, through the joint view
TAG = "simple_tag"
#: Clusters of 4 UAVs that sense their neighbours (K = 4 slots), and the hold task's lost UAVs with them
NEIGHBOURS = "neighbours"
NEIGHBOURS_LEAVING = "neighbours_leaving"
#: One network for every UAV reading the slots as a set, with order-free critics (the tasks grid's ``sets``)
SETS = {"share_parameters": True, "policy_kwargs": {"set_encoder": "deepsets", "critic_encoder": "set"}}

SETTINGS = [
    ("MADDPG", "discrete", {}),
    ("MADDPG", "discrete", {"discrete_gradient": "gumbel"}),
    ("MADDPG", "discrete", {"reward": "individual", "share_parameters": True}),
    ("MADDPG", "cartesian", {}),
    ("DEMADDPG", "discrete", {}),
    ("DEMADDPG", "discrete", {"discrete_gradient": "gumbel", "joint_actions": "policy"}),
    ("DEMADDPG", "discrete", {"local_critic": "ddpg", "share_parameters": True}),
    ("DEMADDPG", "cartesian", {}),
    ("DEMADDPG", "cartesian", {"joint_actions": "policy"}),
    ("MADDPG", LEAVING, {}),
    ("DEMADDPG", LEAVING, {}),
    ("DEMADDPG", LEAVING, {"discrete_gradient": "gumbel"}),
    ("MADDPG", TAG, {"reward": "individual"}),
    ("DEMADDPG", TAG, {}),
    ("DEMADDPG", TAG, {"discrete_gradient": "gumbel", "joint_actions": "policy"}),
    ("MADDPG", NEIGHBOURS, SETS),
    ("DEMADDPG", NEIGHBOURS, SETS),
    ("DEMADDPG", NEIGHBOURS, {**SETS, "discrete_gradient": "gumbel", "local_critics": "single"}),
    ("DEMADDPG", NEIGHBOURS, {"share_parameters": True, "policy_kwargs": {"set_encoder": "attention"}}),
    ("DEMADDPG", NEIGHBOURS_LEAVING, SETS),
]

_WORKER = r"""
import pickle, sys
import numpy as np, torch as th
import sb3_demaddpg
from sb3_demaddpg import DEMADDPG, MADDPG, make_cluster_vec_env
th.set_num_threads(1)
settings, updates, out = pickle.loads(bytes.fromhex(sys.argv[1])), int(sys.argv[2]), sys.argv[3]

def make_env(mode):
    losses = {"cube_size": 60.0, "max_steps": 30, "task": "hold", "losses": 2, "loss_window": (2, 12)}
    if mode == "leaving":
        return make_cluster_vec_env(4, n_uavs=4, seed=0, **losses)
    if mode == "neighbours":
        return make_cluster_vec_env(4, n_uavs=4, seed=0, observation="neighbours")
    if mode == "neighbours_leaving":
        return make_cluster_vec_env(4, n_uavs=4, seed=0, observation="neighbours", **losses)
    if mode == "simple_tag":
        from mpe2 import simple_tag_v4
        from stable_baselines3.common.env_util import make_vec_env
        from sb3_demaddpg import PettingZooJointEnv
        from sb3_demaddpg.teams import scenario_teams
        def joint():
            raw = simple_tag_v4.parallel_env(max_cycles=25)
            return PettingZooJointEnv(raw, teams=scenario_teams("simple_tag_v4", raw.possible_agents))
        return make_vec_env(joint, n_envs=4, seed=0)
    return make_cluster_vec_env(4, n_uavs=4, action_mode=mode, seed=0)

results = []
for algo, mode, kwargs in settings:
    env = make_env(mode)
    cls = {"MADDPG": MADDPG, "DEMADDPG": DEMADDPG}[algo]
    model = cls("MlpPolicy", env, learning_starts=64, batch_size=32, train_freq=1, gradient_steps=1, seed=0, **kwargs)
    model.learn(64 + 4 * updates)
    state = {k: v.detach().cpu().numpy().tobytes() for k, v in model.policy.state_dict().items()}
    optim = {}
    for name, module in model.policy.named_modules():
        if hasattr(module, "optimizer") and isinstance(module.optimizer, th.optim.Optimizer):
            for i, group in enumerate(module.optimizer.state_dict()["state"].values()):
                optim.update({f"{name}.{i}.{k}": v.cpu().numpy().tobytes() for k, v in group.items() if th.is_tensor(v)})
    size = model.replay_buffer.size()
    rows = (model.replay_buffer.observations[:size].tobytes(), model.replay_buffer.actions[:size].tobytes())
    results.append({"updates": model._n_updates, "state": state, "optim": optim, "buffer": rows})
with open(out, "wb") as f:
    pickle.dump({"file": sb3_demaddpg.__file__, "results": results}, f)
"""


def _run(tree: Path, updates: int, out: Path) -> dict:
    path = os.pathsep.join([str(tree), str(tree / "envs"), os.environ.get("PYTHONPATH", "")])
    args = [sys.executable, "-c", _WORKER, pickle.dumps(SETTINGS).hex(), str(updates), str(out)]
    subprocess.run(args, check=True, env=dict(os.environ, PYTHONPATH=path), cwd=tempfile.gettempdir())
    with open(out, "rb") as f:
        result = pickle.load(f)
    if not result["file"].startswith(str(tree.resolve())):
        raise RuntimeError(f"{tree} imported sb3_demaddpg from {result['file']}")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old", type=Path, required=True, help="work tree of the old revision")
    parser.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1], help="work tree of the new one")
    parser.add_argument("--updates", type=int, default=50, help="updates to compare")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = _run(args.old, args.updates, Path(tmp) / "old.pkl")
        new = _run(args.new, args.updates, Path(tmp) / "new.pkl")
    print(f"old: {old['file']}\nnew: {new['file']}\n")
    print("| algorithm | env or action mode | settings | updates | parameters | optimiser states | replay buffer |")
    print("|---|---|---|---|---|---|---|")
    failures = 0
    for (algo, mode, kwargs), a, b in zip(SETTINGS, old["results"], new["results"]):
        same = [a["state"] == b["state"], a["optim"] == b["optim"], a["buffer"] == b["buffer"]]
        failures += a["updates"] != b["updates"] or not all(same)
        cells = ["equal" if ok else "DIFFER" for ok in same]
        print(f"| {algo} | {mode} | {kwargs or 'defaults'} | {b['updates']} | " + " | ".join(cells) + " |")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()

"""simple_spread_v4 (MPE2 >= 1.2) against simple_spread_v3 (MPE2 1.1), step for step, at the defaults.

MPE2 1.2 renamed ``simple_spread_v3`` to ``simple_spread_v4`` and added options (curriculum,
``terminate_on_success``, partial observability) that its docs say are off by default. This script checks that
claim: both versions run the same seeded episodes under the same seeded random actions, each in its own process
(the two releases share the package name), and every observation, reward, termination, truncation, info and
agent list is compared exactly.

The old release is not a dependency; unpack its wheel anywhere and pass the folder::

    pip download --no-deps mpe2==1.1.1 -d /tmp/mpe2_old && unzip -q /tmp/mpe2_old/*.whl -d /tmp/mpe2_old/site
    python benchmarks/compare_mpe2_spread.py --old-site /tmp/mpe2_old/site

It prints one row per setting and exits non-zero if any step differs.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

# (N, continuous_actions, max_cycles); the default arguments otherwise
SETTINGS = [(3, False, 25), (3, True, 25), (5, False, 25), (3, False, 100), (2, True, 40)]

_ROLLOUT = r"""
import importlib, json, pickle, sys
import numpy as np
import mpe2
module_name, settings, episodes, out = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
module = importlib.import_module(f"mpe2.{module_name}")
records = {}
for n, continuous, max_cycles in settings:
    env = module.parallel_env(N=n, continuous_actions=continuous, max_cycles=max_cycles)
    steps = []
    for episode in range(episodes):
        obs, infos = env.reset(seed=episode)
        rng = np.random.default_rng(10_000 + episode)
        steps.append(("reset", obs, infos, list(env.agents)))
        while env.agents:
            actions = {}
            for agent in env.agents:  # one draw per agent in agent order, the same in both versions
                space = env.action_space(agent)
                if continuous:
                    actions[agent] = rng.uniform(space.low, space.high).astype(space.dtype)
                else:
                    actions[agent] = int(rng.integers(space.n))
            steps.append(("step", *env.step(actions), list(env.agents)))
    records[(n, continuous, max_cycles)] = steps
with open(out, "wb") as f:
    pickle.dump({"version": mpe2.__version__, "records": records}, f)
"""


def _rollout(module_name: str, episodes: int, out: Path, pythonpath: str | None) -> dict:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    args = [sys.executable, "-c", _ROLLOUT, module_name, json.dumps(SETTINGS), str(episodes), str(out)]
    subprocess.run(args, check=True, env=env)
    with open(out, "rb") as f:
        return pickle.load(f)


def _equal(a: object, b: object) -> bool:
    """Exact equality of nested dicts, tuples, lists and arrays (no tolerance)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b))
    return type(a) is type(b) and a == b


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old-site", required=True, help="folder holding an unpacked MPE2 1.1 wheel (its mpe2/ package)")
    parser.add_argument("--episodes", type=int, default=200, help="seeded episodes per setting")
    args = parser.parse_args()
    if not (Path(args.old_site) / "mpe2" / "simple_spread_v3.py").exists():
        raise ValueError(f"--old-site {args.old_site!r} holds no mpe2/simple_spread_v3.py (an MPE2 1.1 wheel, unpacked)")
    with tempfile.TemporaryDirectory() as tmp:
        old = _rollout("simple_spread_v3", args.episodes, Path(tmp) / "old.pkl", args.old_site)
        new = _rollout("simple_spread_v4", args.episodes, Path(tmp) / "new.pkl", None)
    print(
        f"simple_spread_v3 (mpe2 {old['version']}) against simple_spread_v4 (mpe2 {new['version']}), {args.episodes} episodes"
    )
    print("| N | continuous | max_cycles | steps | differing steps |\n|---|---|---|---|---|")
    failures = 0
    for key in SETTINGS:
        a, b = old["records"][key], new["records"][key]
        differing = sum(not _equal(x, y) for x, y in zip(a, b)) + abs(len(a) - len(b))
        failures += differing
        print(f"| {key[0]} | {key[1]} | {key[2]} | {len(b) - args.episodes} | {differing} |")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()

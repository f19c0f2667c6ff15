"""Training speed of the README's snippets at torch's default number of threads and at one thread.

Each snippet trains for ``--steps`` env steps in a process of its own, as a user's script would: the quickstart
(DEMADDPG on 16 clusters of 8 UAVs) and the MPE2 snippet (MADDPG on ``PettingZoo/mpe2-simple_world_comm_v3-v0``, 8
envs, each agent's own reward). Each runs with torch's default threads (``torch.get_num_threads()`` of a fresh
process, which follows the machine's cores) and with ``torch.set_num_threads(1)``, first alone and then beside one
other single-thread training run (the quickstart with one thread, started before and stopped after), alternately.
The table gives env steps per second (wall time of ``learn``, the model's construction apart) and the ratio of one
thread to the default.

Usage: ``python benchmarks/bench_threads.py [--steps 20000] [--only quickstart mpe2] [--conditions idle beside]``
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

SNIPPETS = {
    "quickstart": (
        "from sb3_demaddpg import DEMADDPG, make_cluster_vec_env\n"
        "env = make_cluster_vec_env(16, n_uavs=8)\n"
        "model = DEMADDPG('MlpPolicy', env)\n"
    ),
    "mpe2": (
        "from stable_baselines3.common.env_util import make_vec_env\n"
        "from sb3_demaddpg import MADDPG\n"
        "env = make_vec_env('PettingZoo/mpe2-simple_world_comm_v3-v0', n_envs=8, seed=0, env_kwargs={'max_cycles': 25})\n"
        "model = MADDPG('MlpPolicy', env, reward='individual', seed=0)\n"
    ),
}
TIMED = (
    "import time\n"
    "start = time.perf_counter()\n"
    "model.learn({steps})\n"
    "print(model.num_timesteps / (time.perf_counter() - start), torch.get_num_threads())\n"
)


def measure(snippet: str, steps: int, one_thread: bool) -> tuple[float, int]:
    """Env steps per second of ``snippet``'s ``learn`` in a fresh process, and its torch threads."""
    head = "import torch\n" + ("torch.set_num_threads(1)\n" if one_thread else "")
    code = head + SNIPPETS[snippet] + TIMED.format(steps=steps)
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    speed, threads = out.stdout.split()[-2:]
    return float(speed), int(threads)


def background_run() -> subprocess.Popen[bytes]:
    """One other single-thread training run: the quickstart with one thread, long enough to outlast a measurement."""
    code = "import torch\ntorch.set_num_threads(1)\n" + SNIPPETS["quickstart"] + "model.learn(10_000_000)\n"
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--only", choices=tuple(SNIPPETS), nargs="+", default=list(SNIPPETS))
    parser.add_argument("--conditions", choices=("idle", "beside"), nargs="+", default=["idle", "beside"])
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; {args.steps:,} env steps per run")
    print(f"load average at the start: {os.getloadavg()[0]:.2f}\n")
    print("| snippet | machine | default threads | env steps/s, default | env steps/s, one thread | one / default |")
    print("|---|---|---|---|---|---|")
    for condition in args.conditions:
        other = background_run() if condition == "beside" else None
        if other is not None:
            time.sleep(20)  # past its start
        try:
            for snippet in args.only:
                default, threads = measure(snippet, args.steps, one_thread=False)
                one, _ = measure(snippet, args.steps, one_thread=True)
                where = "idle" if other is None else "beside one run"
                print(f"| {snippet} | {where} | {threads} | {default:.0f} | {one:.0f} | {one / default:.2f} |", flush=True)
        finally:
            if other is not None:
                other.kill()
                other.wait()
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

"""Where a rerun of a published run departs from it: two revisions' runs of one spec on this machine, and the file.

A committed run (its ``spec.json`` and ``evaluations.csv``) was made on some machine by some revision. This script
trains the same spec for ``--budget`` env steps with the revision that made it (``--old``, a work tree) and with this
one (``--new``), each in its own process on this machine, and prints every evaluation of the three side by side. The
two revisions agree with each other where the code gives the same numbers; where both depart from the committed file
at the same evaluation, the run's numbers depend on the machine (its CPU's float kernels), not on the code.

Usage::

    git worktree add /tmp/old_rev <the commit that made the run>
    python benchmarks/rerun_drift.py --old /tmp/old_rev --run results/tasks_learning/runs/maddpg/hold/n8/seed500 \
        --budget 20000 --column mean_team_return
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

_WORKER = r"""
import dataclasses, json, sys
from sb3_demaddpg.experiments import RunSpec, run
import sb3_demaddpg
spec = RunSpec.from_dict(json.load(open(sys.argv[1])))
run(dataclasses.replace(spec, budget=int(sys.argv[3])), sys.argv[2], keep_buffer=False)
print(sb3_demaddpg.__file__)
"""


def _train(tree: Path, spec_file: Path, budget: int, out: Path) -> list[dict[str, str]]:
    """The evaluations of ``tree``'s run of the spec, trained in a process of its own with ``tree`` on the path."""
    path = os.pathsep.join([str(tree), str(tree / "envs")])
    env = dict(os.environ, PYTHONPATH=path, OMP_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, "-c", _WORKER, str(spec_file.resolve()), str(out), str(budget)],
        check=True, capture_output=True, text=True, env=env, cwd=tempfile.gettempdir(),
    )  # fmt: skip
    if not done.stdout.strip().splitlines()[-1].startswith(str(tree.resolve())):
        raise RuntimeError(f"{tree} imported sb3_demaddpg from {done.stdout.strip()}")
    (evaluations,) = out.glob("**/evaluations.csv")
    with open(evaluations) as f:
        return list(csv.DictReader(f))


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else the platform's."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old", type=Path, required=True, help="work tree of the revision that made the run")
    parser.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1], help="work tree of this one")
    parser.add_argument("--run", type=Path, required=True, help="the committed run's folder (spec.json, evaluations.csv)")
    parser.add_argument("--budget", type=int, default=20_000, help="env steps to train")
    parser.add_argument("--column", default="mean_team_return", help="the evaluations' column to print")
    args = parser.parse_args()
    with open(args.run / "evaluations.csv") as f:
        committed = list(csv.DictReader(f))
    with tempfile.TemporaryDirectory() as tmp:
        old = _train(args.old, args.run / "spec.json", args.budget, Path(tmp) / "old")
        new = _train(args.new, args.run / "spec.json", args.budget, Path(tmp) / "new")
    print(f"{args.run}, {args.budget} env steps, {cpu_name()}\n")
    print(f"| steps | {args.column}: old revision here | this revision here | committed file | the three equal |")
    print("|---|---|---|---|---|")
    for a, b, c in zip(old, new, committed):
        same = a[args.column] == b[args.column] == c[args.column]
        print(f"| {a['steps']} | {a[args.column]} | {b[args.column]} | {c[args.column]} | {'yes' if same else 'no'} |")


if __name__ == "__main__":
    main()

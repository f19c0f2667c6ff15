"""The module paths from before the experiments' wings: importable as the same modules, and runnable with -m."""

import importlib
import re
import subprocess
import sys

import pytest

from sb3_demaddpg.experiments._moved import MOVED, PACKAGE


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_path_imports_the_module_now_in_its_wing(old: str) -> None:
    module = importlib.import_module(f"{PACKAGE}.{old}")
    assert module is importlib.import_module(f"{PACKAGE}.{MOVED[old]}")
    assert module.__name__ == f"{PACKAGE}.{MOVED[old]}"


def test_an_old_command_runs_its_module() -> None:
    done = subprocess.run(
        [sys.executable, "-m", f"{PACKAGE}.tasks_grid", "grid", "--tasks", "v0", "--dry-run"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    lines = done.stdout.splitlines()
    assert lines[0].startswith("results/tasks_learning/runs/demaddpg/v0/n8/seed500 200000")  # the tasks suite's grid
    assert re.fullmatch(r"15 runs in this stage, 0 to make; \d+ training runs in the experiment", lines[-1])
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(f"{PACKAGE}.no_such_module")

"""
The module paths of the experiments before they moved into wings, kept importable: ``import
sb3_demaddpg.experiments.tasks_grid`` gives the module now at ``sb3_demaddpg.experiments.suites.tasks.suite`` (the same
module object), and ``python -m sb3_demaddpg.experiments.tasks_grid ...`` runs it as before.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from collections.abc import Sequence
from types import CodeType, ModuleType

PACKAGE = "sb3_demaddpg.experiments"

MOVED: dict[str, str] = {
    "algorithms": "run.algorithms",
    "configs": "run.configs",
    "files": "run.files",
    "readers": "run.readers",
    "runner": "run.runner",
    "spec": "run.spec",
    "targets": "run.targets",
    "team_runs": "run.targets",
    "grid": "dispatch.pool",
    "ray_grid": "dispatch.ray_tasks",
    "studies": "tuning.studies",
    "sweeps": "tuning.candidates",
    "tune": "suites.sweep.suite",
    "stats": "reporting.stats",
    "figures": "reporting.figures",
    "optimality": "reporting.optimality",
    "paper": "suites.paper.cli",
    "paper_grid": "suites.paper.suite",
    "paper_report": "suites.paper.report",
    "paper_results": "suites.paper.page",
    "paper_fig7": "suites.paper.fig7",
    "tasks_grid": "suites.tasks.suite",
    "tasks_report": "suites.tasks.report",
    "tasks_table": "suites.tasks.table",
    "mpe2_grid": "suites.mpe2.suite",
    "mpe2_report": "suites.mpe2.report",
    "mpe2_head_to_head": "suites.mpe2.head_to_head",
    "mpe2_messages": "suites.mpe2.messages",
    "mpe2_treasure": "suites.mpe2.treasure",
    "learn": "suites.learn.suite",
    "diagnose": "diagnostics.diagnose",
    "diagnose_polar": "diagnostics.polar",
    "critics_view": "diagnostics.critics_view",
    "formation_view": "diagnostics.formation_view",
    "action_modes": "diagnostics.action_modes",
    "soak": "diagnostics.soak",
}
"""Each old module name (under ``sb3_demaddpg.experiments``) and its module now, relative to the same package."""


class _MovedLoader(importlib.abc.Loader):
    """Loads an old name as the module now at ``target``; its code, for ``python -m``, is that module's."""

    def __init__(self, target: str, target_spec: importlib.machinery.ModuleSpec) -> None:
        self.target, self.target_spec = target, target_spec

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        return importlib.import_module(self.target)

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module was imported under its own name."""

    def get_code(self, fullname: str) -> CodeType | None:
        loader = self.target_spec.loader
        assert isinstance(loader, importlib.abc.InspectLoader)
        return loader.get_code(self.target)


class MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Finds the old module names of :data:`MOVED`."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        package, _, name = fullname.rpartition(".")
        if package != PACKAGE or name not in MOVED:
            return None
        new = f"{PACKAGE}.{MOVED[name]}"
        new_spec = importlib.util.find_spec(new)
        assert new_spec is not None, f"{new} is missing"
        return importlib.util.spec_from_loader(fullname, _MovedLoader(new, new_spec), origin=new_spec.origin)


def install() -> None:
    """Put the finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(finder, MovedModuleFinder) for finder in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())

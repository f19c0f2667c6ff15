"""
One definition of a suite (:class:`Suite`) and the one command line of every suite (:meth:`Suite.main`).

A suite is learners trained on tasks over seeds, each learner first tuned on the suite's tuning tasks with its
tuning seed, the tuning seed never among the grid's:

1. ``tune``: every candidate of every learner (hyperparameters over the learner's base settings, the same number for
   each) on each tuning task with the tuning seed, each finished run recorded as one trial of an Optuna study (a
   journal file under ``<out>/tune``, :mod:`~sb3_demaddpg.experiments.tuning.candidates`), scored by the suite's
   score of a finished run;
2. ``grid``: every task, seed and learner (and the suite's scripted references), a task tuned on a tuning task with
   that task's best candidate, any other with the learner's base settings;
3. ``probe``: runs of a learner's grid settings with hyperparameters changed (``--set``), on the tuning seed to test
   a reading of a result or on fresh seeds to confirm one, under ``<out>/probes`` (label
   ``probe-<task>-<label>``); probes choose nothing the grid runs;
4. ``finished``: the files of every finished run (settings, state, evaluations), the ones to commit;
5. ``report``: the suite's tables, figure and results page.

Each stage is a resumable call of the experiment runner: rerun the same command after an interruption. The runs live
under ``<out>/runs``; every training run the suite would make (tuning, grid, probes and the suite's own extra runs)
counts against its cap, checked before anything runs. ``--dry-run`` prints the runs of a stage, each with its state
(``finished``, ``unfinished``, ``new``; :func:`~sb3_demaddpg.experiments.run.runner.run_state`), and how many are to
make.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna

from sb3_demaddpg.experiments.dispatch.pool import add_dispatch_arguments, dispatch_of, run_grid
from sb3_demaddpg.experiments.run.configs import parse_overrides
from sb3_demaddpg.experiments.run.runner import run_state
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.tuning.candidates import journal_storage, record_candidates, recorded_best, recorded_values

STAGES = ("tune", "grid", "probe", "finished", "report")

Best = dict[str, dict[str, str]]
"""The best candidate of each tuning task and learner: ``best[task][algo]``."""


@dataclass(frozen=True)
class SuiteTask:
    """
    One task of a suite.

    :param env_id: the runs' env id (None: the UAV cluster, :mod:`~sb3_demaddpg.experiments.run.targets`)
    :param env_kwargs: the runs' env keywords
    :param title: its heading in tables and figures
    :param learners: the learners it trains (None: every learner of the suite)
    :param tuned_on: the tuning task whose best candidate it trains with (None: the learners' base settings)
    :param budget: env steps per trained run (None: the suite's)
    :param keep_buffer: its finished runs keep their replay buffers, so that ``--<task>-budget`` can extend them
    """

    env_id: str | None = None
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    title: str = ""
    learners: tuple[str, ...] | None = None
    tuned_on: str | None = None
    budget: int | None = None
    keep_buffer: bool = False


def _no_base(algo: str, task: str) -> tuple[dict[str, Any], int | None]:
    return {}, None


def _no_extra_runs(out: Path) -> int:
    return 0


@dataclass(frozen=True)
class Suite:
    """
    A suite (module docstring).

    :param name: its name (``python -m sb3_demaddpg.experiments.suites <name> ...``)
    :param out: its default output folder
    :param learners: the algorithms it trains and tunes
    :param tasks: its tasks by short name, in the grid's order
    :param seeds: the grid's training seeds
    :param tuning_seed: the tuning runs' seed, never one of ``seeds``; None: a suite without tuning and probes
    :param tuning_tasks: the tasks tuning runs on
    :param candidates: each learner's candidates by name: hyperparameters over its base settings
    :param budget: env steps per trained run
    :param eval_interval: env steps between evaluations
    :param eval_episodes: test episodes per evaluation
    :param max_training_runs: the cap on the suite's training runs
    :param score: a finished tuning run's value (larger is better) and the attributes to keep with its trial
    :param study: the journal file name (under ``<out>/tune``) and the study name of a learner's tuning on a task
    :param base: a learner's base settings on a task (hyperparameters, ``n_envs`` or None for the algorithm's)
    :param references: scripted algorithms the grid evaluates on its seeds beside the learners
    :param grid_label: the grid runs' label (None: the task's short name)
    :param extra_training_runs: training runs of the suite made outside its stages (counted against the cap)
    :param report: the report stage: ``report(out, figure, page)`` writes the tables, figure and page; the tables
    :param grid: the grid's runs of some tasks with the best candidates, ``grid(suite, tasks, best)``, for a suite whose
        grid is not every (task, seed, learner) with the tuned candidates (the paper's variants, the coordination
        suite's rows with demonstrations)
    :param keep_all_buffers: every finished grid run keeps its replay buffer (not only those of ``keep_buffer`` tasks)
    :param task_in_tuning_label: the tuning runs' labels name their task (``tune-<task>-<candidate>``), for tuning
        tasks that share an env and a number of agents, whose run folders would otherwise be one
    :param shared_choice: one candidate of each learner for every task, chosen from its values on every tuning task
        (``shared_choice(values)``, ``values[candidate][task]``); None: each tuning task's best candidate
    """

    name: str
    out: Path
    learners: tuple[str, ...]
    tasks: Mapping[str, SuiteTask]
    seeds: tuple[int, ...]
    tuning_seed: int | None
    tuning_tasks: tuple[str, ...]
    candidates: Mapping[str, Mapping[str, Mapping[str, Any]]]
    budget: int
    eval_interval: int
    eval_episodes: int
    max_training_runs: int
    score: Callable[[Path], tuple[float, dict[str, Any]]]
    study: Callable[[str, str], tuple[str, str]]
    base: Callable[[str, str], tuple[dict[str, Any], int | None]] = _no_base
    references: tuple[str, ...] = ()
    grid_label: str | None = None
    extra_training_runs: Callable[[Path], int] = _no_extra_runs
    report: Callable[[Path, Path | None, Path | None], str] | None = None
    grid: Callable[[Suite, Sequence[str], Mapping[str, Mapping[str, str]]], list[RunSpec]] | None = None
    keep_all_buffers: bool = False
    task_in_tuning_label: bool = False
    shared_choice: Callable[[Mapping[str, Mapping[str, float]]], str] | None = None

    def __post_init__(self) -> None:
        if self.tuning_seed in self.seeds:
            raise ValueError(f"the grid's seeds must not include the tuning seed {self.tuning_seed}")
        if self.tuning_seed is None and self.tuning_tasks:
            raise ValueError(f"the {self.name} suite tunes on {self.tuning_tasks}: it needs a tuning seed")
        unknown = [task for task in self.tuning_tasks if task not in self.tasks]
        unknown += [t.tuned_on for t in self.tasks.values() if t.tuned_on is not None and t.tuned_on not in self.tuning_tasks]
        if unknown:
            raise ValueError(f"tuning tasks {unknown} are not tuning tasks of the suite {self.name!r}")
        if sorted(self.candidates) != sorted(self.learners):
            raise ValueError(f"candidates must be given for every learner {self.learners}, got {sorted(self.candidates)}")
        sizes = {algo: len(names) for algo, names in self.candidates.items()}
        if len(set(sizes.values())) > 1 or any("defaults" not in names for names in self.candidates.values()):
            raise ValueError(f"every learner needs the same number of candidates, 'defaults' among them; got {sizes}")

    # -- the runs

    def learners_of(self, task: str) -> tuple[str, ...]:
        """
        The learners the grid trains on ``task``.

        :param task: a task's short name
        """
        chosen = self.tasks[task].learners
        return self.learners if chosen is None else tuple(a for a in chosen if a in self.learners)

    def spec(
        self, algo: str, task: str, seed: int, label: str, overrides: Mapping[str, Any], budget: int | None = None
    ) -> RunSpec:
        """
        One run of the suite: ``algo`` on ``task`` with its base settings and ``overrides``.

        :param algo: a learner or reference
        :param task: a task's short name
        :param seed: the training seed
        :param label: the run's label
        :param overrides: hyperparameters over the base settings
        :param budget: env steps (None: the task's or the suite's); references train none
        """
        the = self.tasks[task]
        if algo in self.references:
            return RunSpec(algo, seed=seed, budget=0, eval_interval=self.eval_interval, label=label,
                           env_kwargs=dict(the.env_kwargs), eval_episodes=self.eval_episodes, env_id=the.env_id)  # fmt: skip
        hyperparams, n_envs = self.base(algo, task)
        return RunSpec(
            algo,
            seed=seed,
            budget=budget or the.budget or self.budget,
            eval_interval=self.eval_interval,
            label=label,
            hyperparams={**hyperparams, **overrides},
            env_kwargs=dict(the.env_kwargs),
            n_envs=n_envs,
            eval_episodes=self.eval_episodes,
            env_id=the.env_id,
        )

    @staticmethod
    def tuning_label(candidate: str) -> str:
        """
        The run label of a tuning candidate (``tune-<candidate, "+" for ",">``).

        :param candidate: its name
        """
        return "tune-" + candidate.replace(",", "+")

    def tuning_label_of(self, task: str, candidate: str) -> str:
        """
        The run label of a tuning candidate on ``task``: :meth:`tuning_label`, with the task's name after ``tune-``
        where the suite's ``task_in_tuning_label`` says so.

        :param task: a tuning task
        :param candidate: its name
        """
        label = self.tuning_label(candidate)
        return label.replace("tune-", f"tune-{task}-", 1) if self.task_in_tuning_label else label

    def tuning_specs(self, budget: int | None = None) -> list[RunSpec]:
        """
        The tuning runs: every candidate of every learner on each tuning task, with the tuning seed.

        :param budget: env steps per run (None: the suite's)
        """
        if self.tuning_seed is None:
            return []
        return [
            self.spec(algo, task, self.tuning_seed, self.tuning_label_of(task, name), overrides, budget or self.budget)
            for task in self.tuning_tasks
            for algo in self.learners
            for name, overrides in self.candidates[algo].items()
        ]

    def candidate_of(self, task: str, algo: str, best: Mapping[str, Mapping[str, str]]) -> str:
        """
        The candidate the grid trains ``algo`` with on ``task``: the best of the tuning task it is tuned on, else the
        defaults.

        :param task: a task's short name
        :param algo: a learner
        :param best: the best candidates (:meth:`best_candidates`)
        """
        tuned_on = self.tasks[task].tuned_on
        return "defaults" if tuned_on is None else best[tuned_on][algo]

    def grid_specs(
        self, best: Mapping[str, Mapping[str, str]], tasks: Sequence[str] | None = None, seeds: Sequence[int] | None = None,
        budgets: Mapping[str, int] | None = None,
    ) -> list[RunSpec]:  # fmt: skip
        """
        The grid's runs, task by task, seed by seed: every learner, then the references.

        :param best: the best candidates (:meth:`best_candidates`; only the tuning tasks the tasks are tuned on)
        :param tasks: the tasks, in this order (None: all)
        :param seeds: the training seeds (None: the suite's)
        :param budgets: env steps per trained run of some tasks
        """
        if self.grid is not None:
            return self.grid(self, tuple(self.tasks) if tasks is None else tasks, best)
        seeds = self.seeds if seeds is None else tuple(seeds)
        if self.tuning_seed in seeds:
            raise ValueError(f"the grid's seeds must not include the tuning seed {self.tuning_seed}")
        specs = []
        for task in self.tasks if tasks is None else tasks:
            label = self.grid_label or task
            for seed in seeds:
                for algo in self.learners_of(task):
                    overrides = self.candidates[algo][self.candidate_of(task, algo, best)]
                    specs.append(self.spec(algo, task, seed, label, overrides, (budgets or {}).get(task)))
                specs += [self.spec(algo, task, seed, label, {}) for algo in self.references]
        return specs

    def tuned_hyperparams(self, algo: str, task: str, best: Mapping[str, Mapping[str, str]]) -> dict[str, Any]:
        """
        The hyperparameters the grid trains ``algo`` with on ``task``.

        :param algo: a learner
        :param task: a task's short name
        :param best: the best candidates (:meth:`best_candidates`)
        """
        if algo not in self.learners:
            raise ValueError(f"algo must be one of {sorted(self.learners)}, got {algo!r}")
        if task not in self.tasks:
            raise ValueError(f"task must be one of {sorted(self.tasks)}, got {task!r}")
        return dict(self.candidates[algo][self.candidate_of(task, algo, best)])

    def probe_spec(
        self, algo: str, task: str, label: str, overrides: Mapping[str, Any], best: Mapping[str, Mapping[str, str]],
        seed: int | None = None, budget: int | None = None,
    ) -> RunSpec:  # fmt: skip
        """
        A probe: ``algo``'s grid settings on ``task`` with ``overrides``.

        :param algo: a learner
        :param task: a task's short name
        :param label: names the probe (its folder's label is ``probe-<task>-<label>``)
        :param overrides: hyperparameters over the grid's
        :param best: the best candidates (:meth:`best_candidates`)
        :param seed: the training seed (None: the tuning seed), never one of the grid's
        :param budget: env steps (None: the task's or the suite's)
        """
        if not overrides:
            raise ValueError("a probe needs at least one hyperparameter changed (--set key=value): else it is a grid run")
        if self.tuning_seed is None:
            raise ValueError(f"the {self.name} suite has no tuning and no probes")
        seed = self.tuning_seed if seed is None else seed
        if seed in self.seeds:
            raise ValueError(f"a probe's seed must not be one of the grid's seeds {self.seeds}, got {seed}")
        hyperparams = {**self.tuned_hyperparams(algo, task, best), **overrides}
        return self.spec(algo, task, seed, f"probe-{task}-{label}", hyperparams, budget)

    def training_runs(self, out: Path) -> int:
        """
        The training runs of the whole suite: the tuning's and the grid's, every probe under ``<out>/probes``, and its
        extra runs.

        :param out: the suite's folder
        """
        untuned = {task: dict.fromkeys(self.learners, "defaults") for task in self.tuning_tasks}
        planned = len(self.tuning_specs()) + sum(spec.adapter.trains for spec in self.grid_specs(untuned))
        probes = len(list(out.glob("probes/*/*/*/*/spec.json")))
        return planned + probes + self.extra_training_runs(out)

    def _keeps_buffer(self, spec: RunSpec) -> bool:
        """Whether a finished grid run keeps its replay buffer."""
        return self.keep_all_buffers or self.tasks[self._task_of(spec)].keep_buffer

    def _task_of(self, spec: RunSpec) -> str:
        """The task of one of the suite's runs (its env)."""
        for task, the in self.tasks.items():
            if the.env_id == spec.env_id and dict(the.env_kwargs) == spec.env_kwargs:
                return task
        raise ValueError(f"{spec.name} is on no task of the {self.name} suite")

    # -- tuning

    def storage(self, out: Path, algo: str, task: str) -> optuna.storages.BaseStorage:
        """
        The journal storage of ``algo``'s tuning on ``task`` under ``out``.

        :param out: the suite's folder
        :param algo: a learner
        :param task: a tuning task
        """
        return journal_storage(out / "tune" / self.study(algo, task)[0])

    def tune(self, out: Path, workers: int, budget: int | None = None, verbose: int = 1, **dispatch: Any) -> Best:
        """
        Run the tuning stage (resumable) and record each candidate as a trial of its learner's study on each tuning
        task.

        :param out: the suite's folder (runs under ``<out>/runs``, studies under ``<out>/tune``)
        :param workers: worker processes
        :param budget: env steps per trial (None: the suite's)
        :param dispatch: more :func:`~sb3_demaddpg.experiments.dispatch.pool.run_grid` keywords (``ray``,
            ``gpus_per_run``)
        :return: the best candidates
        """
        specs = self.tuning_specs(budget)
        run_grid(specs, out / "runs", workers=workers, keep_buffer=False, verbose=verbose, **dispatch)
        folders = {(s.algo, s.label, self._task_of(s)): s.run_dir(out / "runs") for s in specs}
        best: Best = {}
        for task in self.tuning_tasks:
            best[task] = {}
            for algo in self.learners:

                def score(name: str, algo: str = algo, task: str = task) -> tuple[float, dict[str, Any]]:
                    return self.score(folders[(algo, self.tuning_label_of(task, name), task)])

                storage, study_name = self.storage(out, algo, task), self.study(algo, task)[1]
                best[task][algo] = record_candidates(storage, study_name, list(self.candidates[algo]), score)
        return best if self.shared_choice is None else self.best_candidates(out)

    def best_candidates(self, out: Path, tasks: Sequence[str] | None = None) -> Best:
        """
        The best candidate of each tuning task and learner, from the studies of a finished tuning stage.

        :param out: the suite's folder
        :param tasks: the tuning tasks to read (None: all)
        """
        tasks = self.tuning_tasks if tasks is None else tasks
        if self.shared_choice is not None:
            choice = {algo: self.shared_choice(self.recorded_values(out, algo)) for algo in self.learners}
            return {task: dict(choice) for task in tasks}
        return {
            task: {
                algo: recorded_best(
                    self.storage(out, algo, task), self.study(algo, task)[1], len(self.candidates[algo]), f"{algo} on {task}"
                )
                for algo in self.learners
            }
            for task in tasks
        }

    def recorded_values(self, out: Path, algo: str) -> dict[str, dict[str, float]]:
        """
        The value of each of ``algo``'s candidates on each tuning task, ``values[candidate][task]``, from the studies
        of a finished tuning stage.

        :param out: the suite's folder
        :param algo: a learner
        """
        values: dict[str, dict[str, float]] = {}
        for task in self.tuning_tasks:
            study = self.storage(out, algo, task), self.study(algo, task)[1]
            for name, value in recorded_values(*study, len(self.candidates[algo]), f"{algo} on {task}").items():
                values.setdefault(name, {})[task] = value
        return values

    def needed_best(self, out: Path, tasks: Sequence[str]) -> Best:
        """
        The best candidates that the grid of ``tasks`` needs (the studies of the tuning tasks they are tuned on).

        :param out: the suite's folder
        :param tasks: the grid's tasks
        """
        needed = [t for t in self.tuning_tasks if any(self.tasks[task].tuned_on == t for task in tasks)]
        return self.best_candidates(out, needed)

    # -- files

    @staticmethod
    def finished_files(out: Path) -> list[Path]:
        """
        The settings, state and evaluations of every finished run under ``<out>/runs`` and ``<out>/probes``.

        :param out: the suite's folder
        """
        files = []
        for state in sorted([*out.glob("runs/*/*/*/seed*/state.json"), *out.glob("probes/*/*/*/seed*/state.json")]):
            if json.loads(state.read_text()).get("finished"):
                files += [state.parent / "spec.json", state, state.parent / "evaluations.csv"]
        return files

    # -- the command line

    def parser(self) -> argparse.ArgumentParser:
        """The suite's command line (module docstring)."""
        parser = argparse.ArgumentParser(
            prog=f"python -m sb3_demaddpg.experiments.suites {self.name}",
            description=f"The {self.name} suite: tune | grid | probe | finished | report.",
        )
        parser.add_argument("stage", choices=STAGES)
        parser.add_argument("--out", type=Path, default=self.out, help="the suite's folder")
        add_dispatch_arguments(parser)
        parser.add_argument("--dry-run", action="store_true", help="print the runs and stop")
        parser.add_argument(
            "--tasks", "--scenarios", nargs="+", choices=tuple(self.tasks), default=tuple(self.tasks),
            help="grid: the tasks, in this order",
        )  # fmt: skip
        for task, the in self.tasks.items():
            if the.keep_buffer:
                parser.add_argument(
                    f"--{task}-budget", type=int, default=the.budget or self.budget, dest=f"budget_{task}",
                    help=f"grid: env steps per run on {task} (its runs keep their buffers, so that it can grow)",
                )  # fmt: skip
        parser.add_argument("--algo", choices=self.learners, help="probe: the learner")
        parser.add_argument("--task", choices=tuple(self.tasks), help="probe: the task")
        parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="probe: a hyperparameter")
        parser.add_argument("--label", help="probe: its name")
        parser.add_argument(
            "--seeds", nargs="+", type=int, default=None, help="probe: training seeds (default: the tuning seed)"
        )
        parser.add_argument("--figure", type=Path, default=None, help="report: the curves' PNG (default: <out>/curves.png)")
        parser.add_argument("--page", type=Path, default=None, help="report: the results page to fill in between its markers")
        return parser

    def stage_specs(self, args: argparse.Namespace) -> list[RunSpec]:
        """
        The runs of the stage ``args`` names (``tune``, ``grid`` or ``probe``).

        :param args: the parsed command line
        """
        if args.stage == "tune":
            return self.tuning_specs()
        if args.stage == "grid":
            budgets = {task: getattr(args, f"budget_{task}") for task, the in self.tasks.items() if the.keep_buffer}
            return self.grid_specs(self.needed_best(args.out, args.tasks), args.tasks, budgets=budgets)
        overrides = parse_overrides(args.set)
        best = self.needed_best(args.out, [args.task])
        seeds = [self.tuning_seed] if args.seeds is None else args.seeds
        return [self.probe_spec(args.algo, args.task, args.label, overrides, best, seed) for seed in seeds]

    def main(self, argv: Sequence[str] | None = None) -> str:
        """
        Run one stage.

        :param argv: the arguments (default: ``sys.argv[1:]``)
        :return: what it printed
        """
        parser = self.parser()
        args = parser.parse_args(argv)
        missing = [f"--{name}" for name in ("algo", "task", "label") if getattr(args, name) is None]
        if args.stage == "probe" and missing:
            parser.error(f"probe needs {', '.join(missing)}")
        if args.stage == "finished":
            return _say("\n".join(map(str, self.finished_files(args.out))))
        if args.stage in ("tune", "probe") and self.tuning_seed is None:
            parser.error(f"the {self.name} suite has no tuning and no probes: its settings are its zoo entries")
        if args.stage == "report":
            if self.report is None:
                raise SystemExit(f"the {self.name} suite has no report stage")
            return _say(self.report(args.out, args.figure, args.page))
        specs = self.stage_specs(args)
        folder = args.out / ("probes" if args.stage == "probe" else "runs")
        trained = self.training_runs(args.out)
        new_probes = [s for s in specs if args.stage == "probe" and not (s.run_dir(folder) / "spec.json").is_file()]
        if trained + len(new_probes) > self.max_training_runs:
            made = trained + len(new_probes)
            raise SystemExit(f"the {self.name} suite would make {made} training runs, more than {self.max_training_runs}")
        if args.dry_run:
            states = [run_state(spec, folder) for spec in specs]
            lines = [f"{s.run_dir(folder)} {s.budget} {json.dumps(s.hyperparams)} {state}" for s, state in zip(specs, states)]
            to_make = sum(state != "finished" for state in states)
            made = trained + len(new_probes)
            lines.append(f"{len(specs)} runs in this stage, {to_make} to make; {made} training runs in the experiment")
            return _say("\n".join(lines))
        if args.stage == "tune":
            best = self.tune(args.out, **dispatch_of(args))
            return _say(
                "\n".join(
                    f"{task} {algo}: best candidate {name!r} ({self.candidates[algo][name]})"
                    for task, learners in best.items()
                    for algo, name in learners.items()
                )
            )
        keep = {spec.run_dir(folder): args.stage == "grid" and self._keeps_buffer(spec) for spec in specs}
        run_grid(specs, folder, keep_buffer=lambda spec: keep[spec.run_dir(folder)], verbose=1, **dispatch_of(args))
        return ""


def _say(text: str) -> str:
    print(text)
    return text

"""What the collectors do on collect_treasure: the grid's final models, counted event by event.

Nearly all of collect_treasure's reward is shared: every agent receives +5 for each treasure a collector picks up and
+5 for each one a collector delivers to the deposit of its type. On top of that each collector receives -5 for every
other collector it overlaps and -0.1 times its distance to its next goal (the nearest treasure, or the deposit of the
treasure it holds), each deposit -0.1 times its distance to the nearest collector carrying its type (or to the
collectors' centroid). A return says how much a team earned, not how: this check plays each finished run's final
model (random moves for a run without one) on the grid's 100 test episodes and counts, per episode,

- ``pickups``: treasures picked up;
- ``deliveries``: treasures delivered to their deposit;
- ``overlaps``: pairs of collectors touching, step by step (each costs both collectors 5).

Results go to ``<out>/treasure.csv``, with the team's return on the same episodes (the run's last evaluation); the
report (``mpe2_report``) tabulates them.

Usage::

    python -m sb3_demaddpg.experiments.suites.mpe2.treasure --out results/mpe2
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_demaddpg.cluster.callbacks import EVAL_SEED
from sb3_demaddpg.experiments.run.files import read_rows, write_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.run.targets import make_team_test_env
from sb3_demaddpg.experiments.suites.mpe2 import suite as grid
from sb3_demaddpg.experiments.suites.mpe2.head_to_head import trained_policy
from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams
from sb3_demaddpg.pettingzoo.joint_env import PettingZooJointEnv

SCENARIO = "collect_treasure_v1"

EVENTS = ("pickups", "deliveries", "overlaps")

COLUMNS = ("env_id", "algo", "seed", *EVENTS, "mean_return")
"""Columns of ``treasure.csv``: each event's count per episode and the team's return summed over its members, means
over the test episodes."""


def treasure_world(env: PettingZooJointEnv) -> Any:
    """
    The MPE2 world of a joint view of collect_treasure, whose every picked-up treasure comes back the next step.

    :param env: the joint view
    """
    world = getattr(env.parallel_env.unwrapped, "world", None)
    if world is None or not hasattr(world, "num_collectors"):
        unwrapped = type(env.parallel_env.unwrapped).__name__
        raise ValueError(f"env must be the joint view of {SCENARIO}, got a view of {unwrapped}")
    if any(treasure.respawn_prob != 1.0 for treasure in world.landmarks):
        raise ValueError("the treasures' respawn_prob must be 1.0 (MPE2's default) for pickups to be counted")
    return world


def step_events(world: Any, holding_before: Sequence[int | None]) -> np.ndarray:
    """
    What happened in the step that left ``world`` as it is: treasures picked up, treasures delivered and pairs of
    collectors touching.

    A treasure picked up is out of play until the next step, so the treasures out of play are the step's pickups. A
    collector that held a treasure and holds none delivered it; a collector that held none and picked one up, but
    holds none, delivered it in the same step.

    :param world: the world of :func:`treasure_world`
    :param holding_before: each collector's held treasure type before the step (None: empty-handed)
    :return: (3,) the counts, in :data:`EVENTS` order
    """
    collectors = [agent for agent in world.agents if agent.collector]
    if len(holding_before) != len(collectors):
        raise ValueError(f"holding_before must give one entry per collector ({len(collectors)}), got {len(holding_before)}")
    holding_after = [collector.holding for collector in collectors]
    pickups = sum(not treasure.alive for treasure in world.landmarks)
    picked_and_kept = sum(b is None and a is not None for b, a in zip(holding_before, holding_after))
    delivered = sum(b is not None and a is None for b, a in zip(holding_before, holding_after))
    positions = np.array([collector.state.p_pos for collector in collectors])
    sizes = np.array([collector.size for collector in collectors])
    distance = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    touching = np.triu(distance < sizes[:, None] + sizes[None], k=1)
    return np.array([pickups, delivered + pickups - picked_and_kept, int(touching.sum())], dtype=float)


class EventCounter:
    """
    :func:`evaluate_teams`'s ``on_step`` hook that adds up :func:`step_events` episode by episode.

    :param env: the joint view of collect_treasure being evaluated
    :param n_episodes: the evaluation's episodes
    """

    def __init__(self, env: PettingZooJointEnv, n_episodes: int) -> None:
        self.env = env
        self.counts = np.zeros((n_episodes, len(EVENTS)))
        self._episode = -1
        self._holding: list[int | None] = []

    def __call__(self, episode: int, info: dict[str, Any]) -> None:
        world = treasure_world(self.env)
        collectors = [agent for agent in world.agents if agent.collector]
        if episode != self._episode:  # a reset leaves every collector empty-handed
            self._episode, self._holding = episode, [None] * len(collectors)
        self.counts[episode] += step_events(world, self._holding)
        self._holding = [collector.holding for collector in collectors]


def count(out: Path, specs: Sequence[RunSpec], verbose: int = 1) -> Path:
    """
    Play every finished run of ``specs`` on collect_treasure on the runs' test episodes, counting its events; append
    the rows that are not in ``<out>/treasure.csv`` yet. Runs that are not finished, or whose model is missing, are
    skipped.

    :param out: the experiment's folder (the runs under ``<out>/runs``)
    :param specs: the runs (those on other envs are left out)
    :param verbose: print each run's counts
    :return: the CSV's path
    """
    path = out / "treasure.csv"
    done = {(r["env_id"], r["algo"], r["seed"]) for r in read_rows(path)}
    env_id = grid.env_id_of(SCENARIO)
    envs: dict[str, PettingZooJointEnv] = {}
    for spec in specs:
        if spec.env_id != env_id or (spec.env_id, spec.algo, str(spec.seed)) in done:
            continue
        try:
            policy = trained_policy(spec, out / "runs")
        except FileNotFoundError as error:
            if verbose:
                print(f"[{spec.name}] skipped: {error}", flush=True)
            continue
        key = repr(sorted(spec.env_kwargs.items()))
        if key not in envs:
            envs[key] = make_team_test_env(env_id, spec.env_kwargs)
        env = envs[key]
        counter = EventCounter(env, spec.eval_episodes)
        returns = evaluate_teams(policy, env, spec.eval_episodes, EVAL_SEED, action_seed=spec.seed, on_step=counter)
        (team,) = returns.values()
        means = counter.counts.mean(axis=0)
        row = dict(zip(COLUMNS, (spec.env_id, spec.algo, spec.seed, *np.round(means, 4), round(team.mean, 4))))
        write_rows(path, COLUMNS, [row], append=True)
        if verbose:
            print(f"[{spec.name}] " + " ".join(f"{e}: {m:.2f}" for e, m in zip(EVENTS, means)), flush=True)
    for env in envs.values():
        env.close()
    return path


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/mpe2"))
    args = parser.parse_args(argv)
    count(args.out, grid.grid_specs({}, [SCENARIO]))


if __name__ == "__main__":
    main()

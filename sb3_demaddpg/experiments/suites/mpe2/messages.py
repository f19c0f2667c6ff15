"""Do the agents use their messages? The grid's final models on MPE2's talking scenarios with the messages taken away.

On simple_reference each agent knows its partner's target landmark and not its own, so a pair that reaches both
targets must tell each other the way with its 10-symbol messages; on simple_speaker_listener the listener hears the
speaker's 3 symbols. Each finished grid run's final model plays the grid's 100 test episodes three times:

- ``as trained``: as in its last evaluation;
- ``silenced``: every message an agent hears is replaced by zeros (what it hears from a silent agent);
- ``random symbols``: every message an agent hears is replaced by a uniformly random symbol, step by step.

The agents' own moves and messages are untouched. A team that ignores what it hears scores the same three times;
the drop from ``as trained`` to ``silenced`` is what its messages are worth. Results go to
``<out>/messages.csv``; the report (``mpe2_report``) tabulates them.

Usage::

    python -m sb3_demaddpg.experiments.suites.mpe2.messages --out results/mpe2
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from sb3_demaddpg.cluster.callbacks import EVAL_SEED
from sb3_demaddpg.experiments.run.files import read_rows, write_rows
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.experiments.run.targets import make_team_test_env
from sb3_demaddpg.experiments.suites.mpe2 import suite as grid
from sb3_demaddpg.experiments.suites.mpe2.head_to_head import trained_policy
from sb3_demaddpg.pettingzoo.evaluation import evaluate_teams
from sb3_demaddpg.pettingzoo.joint_env import PettingZooJointEnv

TALKING_SCENARIOS = ("simple_reference_v3", "simple_speaker_listener_v4")
"""The scenarios whose agents' observations end with the messages they hear from the other agents."""

Hearing = Literal["as trained", "silenced", "random symbols"]
HEARINGS: tuple[Hearing, ...] = ("as trained", "silenced", "random symbols")

COLUMNS = ("env_id", "algo", "seed", "hearing", "team", "mean_return")
"""Columns of ``messages.csv``: a team's return summed over its members, mean over the test episodes."""


def heard_widths(env: PettingZooJointEnv) -> np.ndarray:
    """
    How many of each agent's observation entries, the last ones, are the messages it hears: the other agents' messages
    (``state.c``, ``dim_c`` entries each) of those that are not silent, in the scenarios of :data:`TALKING_SCENARIOS`.

    :param env: the joint view of a talking scenario
    :return: one width per agent, in the view's agent order
    """
    world = getattr(env.parallel_env.unwrapped, "world", None)
    if world is None:
        raise ValueError(
            f"env must be the joint view of an MPE2 scenario, got a view of {type(env.parallel_env.unwrapped).__name__}"
        )
    agents = {agent.name: agent for agent in world.agents}
    return np.array(
        [
            sum(world.dim_c for other in world.agents if other is not agents[name] and not other.silent)
            for name in env.possible_agents
        ]
    )


class Hearer:
    """
    A joint-view policy whose agents hear ``hearing`` instead of the messages in their observations.

    :param policy: the trained policy (SB3's ``predict`` on the joint observation)
    :param widths: each agent's number of heard entries at the end of its observation (:func:`heard_widths`)
    :param dims: each agent's observation length (``env.observation_dims``)
    :param hearing: what the agents hear, one of :data:`HEARINGS`
    :param seed: the seed of the random symbols
    """

    def __init__(
        self, policy: Any, widths: Sequence[int] | np.ndarray, dims: Sequence[int], hearing: Hearing, seed: int = 0
    ) -> None:
        if hearing not in HEARINGS:
            raise ValueError(f"hearing must be one of {HEARINGS}, got {hearing!r}")
        if len(widths) != len(dims) or any(not 0 <= w <= d for w, d in zip(widths, dims)):
            raise ValueError(
                f"widths must be one per agent, each between 0 and its observation length {tuple(dims)}, got {tuple(widths)}"
            )
        self.policy, self.hearing = policy, hearing
        self.slices = [slice(d - w, d) for w, d in zip(widths, dims)]
        self.rng = np.random.default_rng(seed)

    def heard(self, obs: np.ndarray) -> np.ndarray:
        """The joint observation (agents x entries, or a batch of them) with the heard entries replaced."""
        obs = np.array(obs, copy=True)
        if self.hearing == "as trained":
            return obs
        for i, entries in enumerate(self.slices):
            width = entries.stop - entries.start
            if width == 0:
                continue
            heard = np.zeros((*obs.shape[:-2], width), dtype=obs.dtype)
            if self.hearing == "random symbols":
                np.put_along_axis(heard, self.rng.integers(0, width, size=(*heard.shape[:-1], 1)), 1, axis=-1)
            obs[..., i, entries] = heard
        return obs

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The trained policy's ``predict`` on what the agents hear."""
        action, state = self.policy.predict(self.heard(observation), deterministic=deterministic)
        return np.asarray(action), state


def listen(out: Path, specs: Sequence[RunSpec], verbose: int = 1) -> Path:
    """
    Play every finished learning run of ``specs`` (a talking scenario's) with each hearing, on the runs' test
    episodes; append the rows that are not in ``<out>/messages.csv`` yet. Runs without a final model are skipped.

    :param out: the experiment's folder (the runs under ``<out>/runs``)
    :param specs: the runs
    :param verbose: print each run's returns
    :return: the CSV's path
    """
    path = out / "messages.csv"
    done = {(r["env_id"], r["algo"], r["seed"], r["hearing"]) for r in read_rows(path)}
    envs: dict[str, PettingZooJointEnv] = {}
    for spec in specs:
        if spec.budget == 0 or spec.env_id is None:
            continue
        todo = [h for h in HEARINGS if (spec.env_id, spec.algo, str(spec.seed), h) not in done]
        if not todo:
            continue
        try:
            policy = trained_policy(spec, out / "runs")
        except FileNotFoundError as error:
            if verbose:
                print(f"[{spec.name}] skipped: {error}", flush=True)
            continue
        if spec.env_id not in envs:
            envs[spec.env_id] = make_team_test_env(spec.env_id, spec.env_kwargs)
        env = envs[spec.env_id]
        widths = heard_widths(env)
        rows = []
        for hearing in todo:
            hearer = Hearer(policy, widths, env.observation_dims, hearing, seed=spec.seed)
            returns = evaluate_teams(hearer, env, spec.eval_episodes, EVAL_SEED, action_seed=spec.seed)
            rows += [
                dict(zip(COLUMNS, (spec.env_id, spec.algo, spec.seed, hearing, team, round(r.mean, 4))))
                for team, r in returns.items()
            ]
        write_rows(path, COLUMNS, rows, append=True)
        if verbose:
            print(f"[{spec.name}] " + " ".join(f"{r['hearing']}: {r['mean_return']:.1f}" for r in rows), flush=True)
    for env in envs.values():
        env.close()
    return path


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/mpe2"))
    parser.add_argument("--scenarios", nargs="+", choices=TALKING_SCENARIOS, default=list(TALKING_SCENARIOS))
    args = parser.parse_args(argv)
    best = grid.best_candidates(args.out) if set(args.scenarios) & set(grid.TUNED_SCENARIOS) else {}
    listen(args.out, grid.grid_specs(best, args.scenarios))


if __name__ == "__main__":
    main()

"""
Over-estimation measured directly: a final model's critic value of the start states against the return collected.

For each finished run of the MATD3 suite that still has its model (``model.zip``, not committed), the greedy policy
plays :data:`EPISODES` episodes of the training env from seed :data:`SEED` on, one episode per env copy. At each
start state s_0 the critic the actors ascend values the greedy joint action, and the discounted return of the reward
that critic learns is summed along the episode:

- MADDPG and MATD3: critic i (MATD3: its first twin) against the return of critic i's reward (the team's, or agent
  i's own with ``reward="individual"``, :meth:`~sb3_demaddpg.MADDPG._critic_rewards`), cut where agent i leaves;
- DE-MADDPG: the global critic of each team (with twins, the first) against the team's global return.

Where an episode is truncated (the horizon), the return is completed by the same critic's value of the last
observation, ``gamma ** T * Q(s_T, pi(s_T))``, so that the figure measures the critic's error over the steps played
and not the horizon: what the critic bootstraps at a truncation, it bootstraps here too. A terminated episode adds
nothing. The figures (means over episodes and agents) go to ``<run>/overestimation.json``; a rerun skips runs that
have one.

Usage: ``python -m sb3_demaddpg.experiments.suites.matd3.overestimation [--out results/matd3]``
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_demaddpg.common.buffers import MultiAgentReplayBufferSamples
from sb3_demaddpg.common.off_policy import MultiAgentOffPolicyAlgorithm
from sb3_demaddpg.demaddpg import DEMADDPG
from sb3_demaddpg.experiments.run.spec import RunSpec
from sb3_demaddpg.maddpg import MADDPG

EPISODES = 100
SEED = 3_000_000
"""The first env seed of the measured episodes (neither a training nor a test seed)."""
FILE = "overestimation.json"


def _measured_rewards(model: MultiAgentOffPolicyAlgorithm, data: MultiAgentReplayBufferSamples) -> th.Tensor:
    """The rewards of one step the measured critic learns: (n_envs, n) for MADDPG / MATD3, (n_envs, n_teams) for DE-MADDPG."""
    if isinstance(model, MADDPG):
        return model._critic_rewards(data)[0]
    return data.global_rewards


def _values(model: MultiAgentOffPolicyAlgorithm, obs: th.Tensor, alive: th.Tensor | None) -> th.Tensor:
    """The measured critic's value of the greedy joint action at ``obs``: (n_envs, n) or (n_envs, n_teams)."""
    with th.no_grad():
        actions = model.actor(obs)
        if isinstance(model, MADDPG):
            return model._values(model.critic, obs, actions, alive)
        assert isinstance(model, DEMADDPG)
        critic_obs, critic_actions = model._critic_view(obs, actions, alive)
        return model.global_critic(critic_obs[None], critic_actions[None]).T


def _step_data(
    model: MultiAgentOffPolicyAlgorithm, rewards: np.ndarray, infos: list[dict[str, Any]]
) -> MultiAgentReplayBufferSamples:
    """One vectorised step as a minibatch of its rewards (observations unused)."""
    n, empty = model.n_agents, th.zeros(len(infos), 1)
    local = th.as_tensor(np.stack([info["local_rewards"] for info in infos]), dtype=th.float32)
    if "team_rewards" in infos[0]:
        global_rewards = th.as_tensor(np.stack([info["team_rewards"] for info in infos]), dtype=th.float32)
    else:
        global_rewards = th.as_tensor([[info["global_reward"]] for info in infos], dtype=th.float32)
    return MultiAgentReplayBufferSamples(
        empty,
        empty,
        empty,
        empty,
        th.as_tensor(rewards, dtype=th.float32).reshape(-1, 1),
        local.reshape(-1, n),
        global_rewards,
    )


def measure(
    model: MultiAgentOffPolicyAlgorithm, spec: RunSpec, episodes: int = EPISODES, seed: int = SEED
) -> dict[str, float]:
    """
    The critic's mean value of the start states and the mean return collected from them (module docstring).

    :param model: a finished run's model
    :param spec: its run
    :param episodes: episodes, one per env copy
    :param seed: the first env's seed
    """
    env = spec.target.make_env("joint", episodes, seed)
    obs = env.reset()
    alive = th.ones(episodes, model.n_agents) if model.agents_leave else None
    start = _values(model, th.as_tensor(obs, dtype=th.float32), alive).numpy()
    total, discount = np.zeros_like(start), 1.0
    live = np.ones_like(start, dtype=bool)  # per env and value: the episode (and, for an agent's critic, the agent) is on
    ended = np.zeros(episodes, dtype=bool)
    while not ended.all():
        actions, _ = model.predict(obs, deterministic=True)  # type: ignore[arg-type]
        obs, rewards, dones, infos = env.step(actions)
        step = _measured_rewards(model, _step_data(model, rewards, infos)).numpy()
        total += discount * step * live
        discount *= model.gamma
        for i in np.flatnonzero(dones & ~ended):
            if infos[i].get("TimeLimit.truncated", False):  # the critic's own tail, as it bootstraps a truncation
                last = th.as_tensor(infos[i]["terminal_observation"], dtype=th.float32)[None]
                last_alive = None if alive is None else th.as_tensor(infos[i]["alive"], dtype=th.float32)[None]
                total[i] += discount * _values(model, last, last_alive).numpy()[0] * live[i]
        if alive is not None and isinstance(model, MADDPG):  # critic i's return ends where agent i leaves
            live &= np.stack([np.asarray(info["alive"], dtype=bool) for info in infos])
        ended |= dones
        live[dones] = False
    env.close()
    return {
        "episodes": episodes,
        "value": float(start.mean()),
        "return": float(total.mean()),
        "gap": float((start - total).mean()),
    }


def measure_runs(out: Path, verbose: int = 1) -> list[Path]:
    """
    Measure every finished run under ``<out>/runs`` that has its model and no ``overestimation.json`` yet.

    :param out: the suite's folder
    :param verbose: print each run's figures
    :return: the files written
    """
    written = []
    for spec_file in sorted(out.glob("runs/*/*/*/seed*/spec.json")):
        run_dir = spec_file.parent
        state = run_dir / "state.json"
        if (run_dir / FILE).is_file() or not (run_dir / "model.zip").is_file():
            continue
        if not (state.is_file() and json.loads(state.read_text()).get("finished")):
            continue
        spec = RunSpec.from_dict(json.loads(spec_file.read_text()))
        model = spec.adapter.load_model(run_dir / "model.zip", None, {**spec.hyperparams, "device": "cpu"})
        assert isinstance(model, MultiAgentOffPolicyAlgorithm)
        figures = measure(model, spec)
        (run_dir / FILE).write_text(json.dumps(figures, indent=1) + "\n")
        written.append(run_dir / FILE)
        if verbose:
            print(f"[{spec.name}] value {figures['value']:.2f}, return {figures['return']:.2f}", flush=True)
    return written


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/matd3"))
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    measure_runs(args.out)


if __name__ == "__main__":
    main()

"""What each UAV's critic tells its actor: DE-MADDPG's decomposed critics against MADDPG's centralised ones.

For every saved model given (``<run folder>/model.zip`` of the tasks' learning grid, or any DEMADDPG / MADDPG model of
a UAV task), it flies the model's greedy policy on ``--episodes`` test episodes of the run's task and, at every step,
for every UAV i in the cluster, reads the value its actor's expected gradient follows over its own 6 moves, the
others at their greedy moves:

- DE-MADDPG: ``Q_g(s, a_1..e_k..a_n) + local_weight * Q_i(o_i, e_k)``, the global critic on the team's reward and
  UAV i's local critic on its own;
- MADDPG: ``Q_i(s, a_1..e_k..a_n)``, critic i on the reward it learns (``reward="team"``: the team's).

It prints one row per algorithm and task (the run's label), each figure a mean over the models given (seeds) with
its 95% t interval; per model they are:

- **own-move spread**: the median over UAV-states of max - min of that value over UAV i's 6 moves (the signal that
  ranks i's moves);
- **a teammate's spread**: the median of max - min of the same value at UAV i's greedy move over the 6 moves of one
  other UAV j (drawn per state), the others kept (how much the value moves with a teammate's choice, the noise in
  i's replayed targets when the teammates explore);
- **signal to noise**: the median over states of their ratio;
- **agreement**: how often the value's best own move is the actor's move;
- **reward share**: ``Var(r_i) / Var(target reward)`` over the flown steps, where r_i is UAV i's local reward and the
  target reward is what i's critic learns (MADDPG: the team reward, global + sum of locals, or with
  ``reward="individual"`` global + r_i; DE-MADDPG's local critic: r_i itself, 1).

and for DE-MADDPG, which of its two terms ranks UAV i's moves:

- **global part, local part**: the medians of the own-move spread of ``Q_g`` alone and of ``local_weight * Q_i``
  alone;
- **the global critic's best**: how often the best own move of the sum is the best move of ``Q_g`` alone (1 where
  the global critic decides, about 1/6 where its ranking does not count).

Usage::

    python -m sb3_demaddpg.experiments.diagnostics.critics_view \
        results/tasks_learning/runs/{demaddpg,maddpg}/jam/n8/seed500/model.zip

Run it where the models are: they are not committed (the grid's command trains them again).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3
from sb3_demaddpg.experiments.reporting.stats import t_interval
from sb3_demaddpg.experiments.run.runner import EVAL_SEED
from uav_cluster import ClusterSim
from uav_cluster.config import make_config

FIGURES = (
    ("own", 3),
    ("others", 3),
    ("snr", 2),
    ("agreement", 2),
    ("share", 3),
    ("own_global", 3),
    ("own_local", 3),
    ("global_best", 2),
)
"""The figures of :func:`view` in the table's order, with their digits (the last three: DE-MADDPG only)."""


def load(path: Path) -> tuple[DEMADDPG | MADDPG, dict[str, Any]]:
    """The model and its run's ``spec.json`` (for the task's fields)."""
    spec = json.loads((path.parent / "spec.json").read_text())
    algorithms: dict[str, type[DEMADDPG] | type[MADDPG]] = {"demaddpg": DEMADDPG, "maddpg": MADDPG, "matd3": MATD3}
    model = algorithms[spec["algo"]].load(path, device="cpu")
    return model, spec


def rollouts(model: DEMADDPG | MADDPG, env_kwargs: dict[str, Any], episodes: int) -> dict[str, np.ndarray]:
    """Greedy test episodes: every step's observations, moves, alive masks and rewards, for the UAVs in the cluster."""
    sim = ClusterSim(make_config(**{**env_kwargs, "boundary": "fail"}), episodes)
    obs = sim.reset(seed=EVAL_SEED)
    running = np.ones(episodes, dtype=bool)
    out: dict[str, list[np.ndarray]] = {"obs": [], "moves": [], "alive": [], "local": [], "global": []}
    while running.any():
        alive = sim.alive
        moves, _ = model.predict(obs, deterministic=True)
        step = sim.step(moves)
        out["obs"].append(obs[running])
        out["moves"].append(moves[running])
        out["alive"].append(alive[running])
        out["local"].append(step.local_rewards[running])
        out["global"].append(step.global_reward[running])
        ended = step.terminated | step.truncated
        running &= ~ended
        # a finished cluster flies a fresh episode that is not recorded, so that every cluster steps together
        obs = sim.reset(indices=np.flatnonzero(ended)) if ended.any() else step.observations
    return {key: np.concatenate(values) for key, values in out.items()}


@th.no_grad()
def own_parts(model: DEMADDPG, obs: th.Tensor, greedy: th.Tensor, alive: th.Tensor | None) -> tuple[th.Tensor, th.Tensor]:
    """(batch, n, k) each: DE-MADDPG's two terms of :func:`own_values`, ``Q_g`` and ``local_weight * Q_i``."""
    view = model._critic_view(obs, greedy, alive)
    local = model.local_weight * model.local_critic.forward_categories(obs, model.n_actions)
    return model.global_critic.forward_own_categories(*view), local


@th.no_grad()
def own_values(model: DEMADDPG | MADDPG, obs: th.Tensor, greedy: th.Tensor, alive: th.Tensor | None) -> th.Tensor:
    """(batch, n, k): the value UAV i's actor follows for each of its moves, the others' greedy moves kept."""
    if isinstance(model, DEMADDPG):
        global_part, local_part = own_parts(model, obs, greedy, alive)
        return global_part + local_part
    return model.critic.forward_own_categories(*model._critic_view(obs, greedy, alive))


@th.no_grad()
def others_values(
    model: DEMADDPG | MADDPG, obs: th.Tensor, greedy: th.Tensor, alive: th.Tensor | None, others: th.Tensor
) -> th.Tensor:
    """
    (batch, n, k): UAV i's value at its greedy move with UAV ``others[b, i]``'s move set to each of its k moves.

    DE-MADDPG's local critic does not see the others: only its global critic's term changes.
    """
    batch, n, k = greedy.shape
    rows = th.arange(n)
    values = []
    for c in range(k):
        joint = greedy[None].repeat(n, 1, 1, 1)  # (n evaluations, batch, n, k): evaluation i for UAV i
        joint[rows[:, None], th.arange(batch)[None, :], others.T] = th.nn.functional.one_hot(th.tensor(c), k).float()
        critic_obs, critic_actions = zip(*(model._critic_view(obs, joint[i], alive) for i in range(n)), strict=True)
        obs_k, actions_k = th.stack(critic_obs), th.stack(critic_actions)
        if isinstance(model, DEMADDPG):
            q = th.stack([model.global_critic(obs_k[i][None], actions_k[i][None])[0] for i in range(n)])  # (n, batch)
        else:
            q = model.critic(obs_k, actions_k)  # (n, batch): evaluation i by critic i
        values.append(q.T)  # (batch, n)
    out = th.stack(values, dim=-1)
    if isinstance(model, DEMADDPG):
        out = out + model.local_weight * model.local_critic(obs, greedy)[0].unsqueeze(-1)
    return out


def view(path: Path, episodes: int, seed: int = 0) -> dict[str, float]:
    """The figures of the module docstring for one model."""
    model, spec = load(path)
    data = rollouts(model, spec["env_kwargs"], episodes)
    obs = th.as_tensor(data["obs"], dtype=th.float32)
    greedy = th.nn.functional.one_hot(th.as_tensor(data["moves"]), model.n_actions).float()
    alive_np = data["alive"]
    alive = th.as_tensor(alive_np, dtype=th.float32) if model.agents_leave else None
    batch, n = alive_np.shape
    rng = np.random.default_rng(seed)
    others = np.empty((batch, n), dtype=np.int64)  # another UAV of the cluster for each (state, UAV)
    for b in range(batch):
        members = np.flatnonzero(alive_np[b])
        for i in range(n):
            choices = members[members != i]
            others[b, i] = rng.choice(choices) if len(choices) else i
    own = own_values(model, obs, greedy, alive).numpy()
    swing = others_values(model, obs, greedy, alive, th.as_tensor(others)).numpy()
    mask = alive_np & (others != np.arange(n))
    own_spread = (own.max(-1) - own.min(-1))[mask]
    others_spread = (swing.max(-1) - swing.min(-1))[mask]
    agreement = (own.argmax(-1) == data["moves"])[mask].mean()
    local = data["local"][alive_np]
    team = (data["global"][:, None] + data["local"].sum(axis=1, keepdims=True)).repeat(n, axis=1)[alive_np]
    individual = (data["global"][:, None] + data["local"])[alive_np]
    share = 1.0  # DE-MADDPG's local critic learns r_i
    split = dict.fromkeys(("own_global", "own_local", "global_best"), math.nan)
    if isinstance(model, MADDPG):
        target = {"team": team, "individual": individual}[model.reward]
        share = float(local.var() / target.var())
    else:
        global_part, local_part = (part.numpy() for part in own_parts(model, obs, greedy, alive))
        split = {
            "own_global": float(np.median((global_part.max(-1) - global_part.min(-1))[mask])),
            "own_local": float(np.median((local_part.max(-1) - local_part.min(-1))[mask])),
            "global_best": float((own.argmax(-1) == global_part.argmax(-1))[mask].mean()),
        }
    return {
        "states": float(mask.sum()),
        "own": float(np.median(own_spread)),
        "others": float(np.median(others_spread)),
        "snr": float(np.median(own_spread / np.maximum(others_spread, 1e-9))),
        "agreement": float(agreement),
        "share": share,
        **split,
    }


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    rows = []
    for path in args.models:
        spec = json.loads((path.parent / "spec.json").read_text())
        rows.append({"algo": spec["algo"], "label": spec["label"], "seed": spec["seed"], **view(path, args.episodes)})
    lines = [
        "| algorithm | task | seeds | UAV-states | own-move spread | a teammate's spread | signal to noise | "
        "agreement with the actor | reward share of r_i in i's target | global part | local part | "
        "the global critic's best |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["algo"], row["label"]), []).append(row)
    for (algo, label), group in groups.items():
        cells = []
        for key, digits in FIGURES:
            interval = t_interval(r[key] for r in group)
            if np.isnan(interval.mean):
                cells.append("-")
                continue
            cells.append(
                f"{interval.mean:.{digits}f}"
                + ("" if np.isnan(interval.low) else f" [{interval.low:.{digits}f}, {interval.high:.{digits}f}]")
            )
        states = sum(r["states"] for r in group)
        lines.append(f"| {algo} | {label} | {len(group)} | {states:.0f} | " + " | ".join(cells) + " |")
    text = "\n".join(lines)
    print(text)
    return text


if __name__ == "__main__":
    main()

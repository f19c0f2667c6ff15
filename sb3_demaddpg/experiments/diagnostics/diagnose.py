"""Diagnostics of a trained DEMADDPG / MADDPG model on the UAV task: what its actors and critics believe.

For each model (a ``.zip`` saved by SB3's ``save``, e.g. ``<run folder>/model.zip`` of
``sb3_demaddpg.experiments.suites.learn.suite``) it
prints one markdown row:

- success rate on the test env (``evaluate_cluster``, 200 episodes);
- the mean progress towards the navigator of the actors' moves for UAVs outside l_max, against the best move's
  (random positions; a policy that farms the paper's eq. 18 creeps in slowly);
- how often the actors' move outside l_max approaches the navigator, and how often the critics' best move does
  (DEMADDPG: the local critic's; MADDPG: agent i's critic with the other agents' greedy moves);
- the critics' value of the start states against the discounted return actually collected from them (Monte Carlo,
  training env), which shows over-estimation.

Usage: ``python -m sb3_demaddpg.experiments.diagnostics.diagnose MODEL.zip [MODEL.zip ...] [--shaping paper]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch as th

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3
from uav_cluster import ClusterConfig, ClusterSim, evaluate_cluster
from uav_cluster.sim import DISCRETE_DIRECTIONS


def load_model(path: Path) -> DEMADDPG | MADDPG:
    """The DEMADDPG, MADDPG or MATD3 model saved at ``path``, on the CPU (a MATD3 model is valued by its first critics)."""
    for algo in (DEMADDPG, MADDPG, MATD3):
        try:
            return algo.load(path, device="cpu")
        except (TypeError, KeyError, ValueError, AttributeError):
            continue
    raise ValueError(f"{path} is not a DEMADDPG, MADDPG or MATD3 model")


def _category_values(model: DEMADDPG | MADDPG, obs: th.Tensor, greedy: th.Tensor) -> th.Tensor:
    """(batch, n, k): the critics' value of each agent's move, the others' greedy moves kept."""
    if isinstance(model, DEMADDPG):
        return model.local_critic.forward_categories(obs, model.n_actions)
    return model.critic.forward_own_categories(obs, greedy)


def _start_values(model: DEMADDPG | MADDPG, obs: th.Tensor, greedy: th.Tensor) -> float:
    if isinstance(model, DEMADDPG):
        return float(model.global_critic(obs[None], greedy[None]).mean() + model.local_critic(obs, greedy)[0].sum(-1).mean())
    return float(
        model.critic(obs[None].expand(model.n_agents, -1, -1, -1), greedy[None].expand(model.n_agents, -1, -1, -1)).mean()
    )


def monte_carlo_return(model: DEMADDPG | MADDPG, config: ClusterConfig, episodes: int, seed: int) -> tuple[np.ndarray, float]:
    """Start observations of ``episodes`` training-env episodes and the mean discounted team return from them."""
    sim = ClusterSim(config, episodes)
    obs = start = sim.reset(seed=seed)
    total, discount, live = np.zeros(episodes), np.ones(episodes), np.ones(episodes, dtype=bool)
    while live.any():
        actions, _ = model.predict(obs, deterministic=True)
        result = sim.step(actions)
        total += live * discount * (result.global_reward + result.local_rewards.sum(axis=1))
        discount *= model.gamma
        ended = result.terminated | result.truncated
        live &= ~ended
        obs = sim.reset(indices=np.flatnonzero(ended)) if ended.any() else result.observations
    return start, float(total.mean())


def diagnose(path: Path, shaping: str = "progress", positions: int = 4000, episodes: int = 200) -> str:
    """One markdown row of diagnostics of the model at ``path`` (see the module docstring)."""
    model = load_model(path)
    config = ClusterConfig(n_uavs=model.n_agents, shaping=shaping)  # type: ignore[arg-type]
    success = evaluate_cluster(model, episodes, seed=2_000_000, config=config.replace(boundary="fail")).success_rate
    rng = np.random.default_rng(0)
    grid = rng.uniform(-1.0, 1.0, size=(positions, model.n_agents, 3)).astype(np.float32)
    metres = grid * config.half_extent
    distance = np.linalg.norm(metres, axis=-1)
    after = np.linalg.norm(metres[..., None, :] + DISCRETE_DIRECTIONS * config.v_max * config.dt, axis=-1)  # (B, n, 6)
    actions, _ = model.predict(grid, deterministic=True)
    outside = distance > config.l_max + config.v_max * config.dt
    chosen = np.take_along_axis(after, actions[..., None], axis=-1)[..., 0]
    obs = th.as_tensor(grid)
    greedy = th.nn.functional.one_hot(th.as_tensor(actions), model.n_actions).float()
    with th.no_grad():
        critic_best = _category_values(model, obs, greedy).argmax(dim=-1).numpy()
        start, mc = monte_carlo_return(model, config, episodes, seed=3_000_000)
        start_actions, _ = model.predict(start, deterministic=True)
        start_greedy = th.nn.functional.one_hot(th.as_tensor(start_actions), model.n_actions).float()
        q_start = _start_values(model, th.as_tensor(start), start_greedy)
    critic_after = np.take_along_axis(after, critic_best[..., None], axis=-1)[..., 0]
    progress, best = (distance - chosen)[outside].mean(), (distance - after.min(-1))[outside].mean()
    approach, critic_approach = (chosen < distance)[outside].mean(), (critic_after < distance)[outside].mean()
    cells = [f"{success:.2f}", f"{progress:.2f}", f"{best:.2f}", f"{approach:.3f}", f"{critic_approach:.3f}", f"{q_start:.1f}"]
    return f"| {path} | " + " | ".join(cells) + f" | {mc:.1f} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--shaping", choices=["progress", "paper"], default="progress", help="the env the models trained on")
    args = parser.parse_args()
    th.set_num_threads(1)
    print(
        "| model | test success | progress of the actors' moves (m) | best possible (m) | actors' moves approach "
        "| critics' best moves approach | critics' value of start states | discounted return from them |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for path in args.models:
        print(diagnose(path, args.shaping))


if __name__ == "__main__":
    main()

"""Milliseconds per full gradient update, agent-batched against a per-agent loop over the same parameters.

One update is exactly what ``train(gradient_steps=1, batch_size=B)`` does: sample a minibatch, the targets, every
critic's loss and optimiser step, every actor's loss and step, the Polyak update of every target network, the logs.
The per-agent-loop variant computes the same losses on the same stacked parameters (``BatchedMLP.forward_net``,
``BatchedLinear.forward_net``), agent by agent, with the same optimisers, gradient clipping and Polyak update; it
also uses the same first-layer decomposition of the own-action-replaced critic input
(``CentralCritics.forward_own_action_replaced``), so the two differ only in batching over agents. Before timing,
one update of each on a fixed minibatch and a fixed RNG state must give the same parameters (n = 4).

The timed update is the paper's: the actors differentiated through the straight-through Gumbel-softmax
(``discrete_gradient="gumbel"``) and one local critic per agent (``local_critics="single"``), which the loop variant
writes out; ``--defaults`` times the batched update at the algorithms' defaults instead (``discrete_gradient=
"expected"``, DEMADDPG's twin local critics), without the loop.

The env is the UAV joint view, ``make_cluster_vec_env(1, n_uavs=n)``: observation (n, 3), ``MultiDiscrete([6] * n)``;
the replay buffer is pre-filled with random transitions (one-hot actions). Each cell is the median over
``--repeats`` interleaved repeats (batched, loop, batched, loop, ...) of the mean of ``--updates`` updates.

``--masks`` times the update at the defaults with ``agents_leave=True`` (alive masks at s and s' in the buffer, a
quarter of the agents departed in a random half of the transitions) beside the same model without masks, interleaved.

``--set-critics`` times the update at the defaults with shared parameters, the MLP critics (``critic_encoder="mlp"``,
the joint input of 9n values) beside the order-free set critics (``critic_encoder="set"``), interleaved.

``--matd3`` times MATD3's update beside MADDPG's at the defaults, interleaved, on discrete moves and on Box actions
(``action_mode="cartesian"``); MATD3's mean over consecutive updates includes its delayed actor steps (one in
``policy_delay``).

``--profile`` splits the batched update (``train``) into its phases instead: sampling the minibatch, the backward
passes, gradient clipping, the optimiser steps, the Polyak update, and the rest (the forward passes of every
network, the targets and losses, the logs), by timing the calls that make them (on a CPU every call is
synchronous).

Usage: ``python benchmarks/bench_update.py [--quick] [--threads 1] [--batched-only] [--profile] [--masks] [--set-critics]
[--matd3]``
"""

from __future__ import annotations

import argparse
import copy
import itertools
import platform
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.logger import configure

from sb3_demaddpg import DEMADDPG, MADDPG, MATD3, make_cluster_vec_env
from sb3_demaddpg.common import off_policy
from sb3_demaddpg.common.buffers import MultiAgentReplayBufferSamples
from sb3_demaddpg.common.layers import BatchedLinear, BatchedMLP
from sb3_demaddpg.common.networks import CentralCritics
from sb3_demaddpg.common.off_policy import MultiAgentOffPolicyAlgorithm

Algo = MultiAgentOffPolicyAlgorithm


#: The configuration the per-agent loop writes out (the paper's update)
PAPER_UPDATE: dict[str, dict[str, Any]] = {
    "MADDPG": {"discrete_gradient": "gumbel"},
    "MATD3": {"discrete_gradient": "gumbel"},
    "DEMADDPG": {"discrete_gradient": "gumbel", "local_critics": "single"},
}


def make_model(
    algo: type[Algo], n: int, buffer_transitions: int = 50_000, seed: int = 0, action_mode: str = "discrete", **kwargs: Any
) -> Algo:
    """A model on the n-UAV joint view with a replay buffer full of random transitions, and a silent logger."""
    env = make_cluster_vec_env(1, n_uavs=n, seed=seed, action_mode=action_mode)
    model = algo("MlpPolicy", env, buffer_size=buffer_transitions, seed=seed, **kwargs)  # type: ignore[arg-type]
    model.set_logger(configure(None, [""]))
    buffer = model.replay_buffer
    rng = np.random.default_rng(seed)
    size = buffer.buffer_size
    buffer.observations[:] = rng.uniform(-1, 1, buffer.observations.shape)
    buffer.next_observations[:] = rng.uniform(-1, 1, buffer.next_observations.shape)
    k = buffer.agent_action_dim
    buffer.actions[:] = np.eye(k, dtype=np.float32)[rng.integers(0, k, (size, 1, n))]
    buffer.rewards[:] = rng.normal(size=buffer.rewards.shape)
    buffer.local_rewards[:] = rng.normal(size=buffer.local_rewards.shape)
    buffer.global_rewards[:] = rng.normal(size=buffer.global_rewards.shape)
    buffer.dones[:] = rng.random(buffer.dones.shape) < 0.01
    if buffer.agents_leave:  # a quarter of the agents departed in half of the transitions, rows zeroed as stored
        departed = (rng.random((size, 1, 1)) < 0.5) & (rng.random((size, 1, n)) < 0.25)
        buffer.alive[:] = ~departed
        buffer.next_alive[:] = buffer.alive
        for name in ("observations", "next_observations", "actions"):
            getattr(buffer, name)[departed] = 0.0
    buffer.full, buffer.pos = True, 0
    return model


# ---------------------------------------------------------------- the per-agent loop


def _rest(mlp: BatchedMLP, h: th.Tensor, i: int) -> th.Tensor:
    """Net i of ``mlp`` from its first layer's output on, (batch, hidden) -> (batch, out)."""
    for module in itertools.islice(mlp.net, 1, None):
        h = module.forward_net(h, i) if isinstance(module, BatchedLinear) else module(h)
    return h


def _own_action_q(critic: CentralCritics, net: int, obs: th.Tensor, actions: th.Tensor, pi_i: th.Tensor, i: int) -> th.Tensor:
    """Critic ``net`` at (a_1..pi_i(o_i)..a_n), one agent: the same decomposition as the batched code. (batch,)"""
    batch, n, act_dim = actions.shape
    first: BatchedLinear = critic.q_net.net[0]  # type: ignore[assignment]
    joint_dim = n * (obs.shape[-1] + act_dim)
    start = n * obs.shape[-1] + i * act_dim
    with th.no_grad():
        x = th.cat([obs.reshape(batch, -1), actions.reshape(batch, -1)], dim=-1)
        base = th.addmm(first.bias[net], x, first.weight[net, :joint_dim])
    h = base + (pi_i - actions[:, i]) @ first.weight[net, start : start + act_dim]
    return _rest(critic.q_net, h, net).squeeze(-1)


def _loop_actions(model: Algo, obs: th.Tensor, target: bool) -> th.Tensor:
    actor = model.actor_target if target else model.actor
    # raw (batch, n, k), laid out as the batched actor's (n, batch, k).transpose(0, 1): the Gumbel noise of
    # empty_like(raw).exponential_() then lands on the same elements
    return th.stack([actor.mu.forward_net(obs[:, i], i) for i in range(model.n_agents)]).transpose(0, 1)


def loop_update(model: Algo, batch_size: int) -> None:
    """One update of ``model`` (MADDPG or DE-MADDPG, defaults) with a Python loop over agents on every network."""
    assert not model.share_parameters
    model.policy.set_training_mode(True)
    model._update_learning_rates()
    model._n_updates += 1
    n = model.n_agents
    data = model.replay_buffer.sample(batch_size)
    obs, actions, next_obs = data.observations, data.actions, data.next_observations
    batch = obs.shape[0]
    not_done = 1.0 - data.dones
    flat = th.cat([obs.reshape(batch, -1), actions.reshape(batch, -1)], dim=-1)
    with th.no_grad():
        next_actions = model.actor_target.to_action(_loop_actions(model, next_obs, target=True))
        next_flat = th.cat([next_obs.reshape(batch, -1), next_actions.reshape(batch, -1)], dim=-1)
    if isinstance(model, MADDPG):
        rewards = data.rewards.expand(-1, n) if model.reward == "team" else data.local_rewards + data.global_rewards
        with th.no_grad():
            target_q = [
                rewards[:, i] + not_done[:, 0] * model.gamma * model.critic_target.q_net.forward_net(next_flat, i)[:, 0]
                for i in range(n)
            ]
        critic_loss = sum(((model.critic.q_net.forward_net(flat, i)[:, 0] - target_q[i]) ** 2).mean() for i in range(n))
        model._optimize(critic_loss, model.critic, n)  # type: ignore[arg-type]
        raw = _loop_actions(model, obs, target=False)
        policy_actions = model.actor.relaxed(raw, model.gumbel_temperature, model.straight_through)
        actor_loss = sum(
            -_own_action_q(model.critic, i, obs, actions, policy_actions[:, i], i).mean()
            + model.logit_reg * raw[:, i].pow(2).mean()
            for i in range(n)
        )
        model._optimize(actor_loss, model.actor, n)  # type: ignore[arg-type]
        model._polyak([(model.critic, model.critic_target), (model.actor, model.actor_target)])
        losses = [critic_loss, actor_loss]
    else:
        assert isinstance(model, DEMADDPG) and model.local_critics == "single" and model.joint_actions == "replay"
        local_q, local_q_target = model.local_critic.q_net, model.local_critic_target.q_net
        with th.no_grad():
            target_global = data.global_rewards + not_done * model.gamma * model.global_critic_target.q_net.forward_net(
                next_flat, 0
            )
            target_local = [
                data.local_rewards[:, i]
                + not_done[:, 0]
                * model.gamma
                * local_q_target.forward_net(th.cat([next_obs[:, i], next_actions[:, i]], dim=-1), i)[:, 0]
                for i in range(n)
            ]
        global_loss = ((model.global_critic.q_net.forward_net(flat, 0) - target_global) ** 2).mean()
        model._optimize(global_loss, model.global_critic, 1)
        local_loss = sum(
            ((local_q.forward_net(th.cat([obs[:, i], actions[:, i]], dim=-1), i)[:, 0] - target_local[i]) ** 2).mean()
            for i in range(n)
        )
        model._optimize(local_loss, model.local_critic, n)  # type: ignore[arg-type]
        raw = _loop_actions(model, obs, target=False)
        policy_actions = model.actor.relaxed(raw, model.gumbel_temperature, model.straight_through)
        actor_loss = sum(
            -model.local_weight * local_q.forward_net(th.cat([obs[:, i], policy_actions[:, i]], dim=-1), i).mean()
            + model.logit_reg * raw[:, i].pow(2).mean()
            - _own_action_q(model.global_critic, 0, obs, actions, policy_actions[:, i], i).mean()
            for i in range(n)
        )
        model._optimize(actor_loss, model.actor, n)  # type: ignore[arg-type]
        model._polyak(
            [
                (model.global_critic, model.global_critic_target),
                (model.local_critic, model.local_critic_target),
                (model.actor, model.actor_target),
            ]
        )
        losses = [global_loss, local_loss, actor_loss]
    for name, loss in zip(("a", "b", "c"), losses):
        model.logger.record(f"train/loss_{name}", loss.detach().item())  # type: ignore[union-attr]


def batched_update(model: Algo, batch_size: int) -> None:
    model.train(gradient_steps=1, batch_size=batch_size)


# ---------------------------------------------------------------- equality check, timing


def check_same_update(algo: type[Algo], n: int = 4, batch_size: int = 64) -> None:
    """
    One batched and one loop update from the same state, minibatch and RNG state give the same parameters.

    With SGD: Adam's first step is lr * sign(gradient), which turns float rounding of near-zero gradients into +-lr.
    """
    sgd = {"optimizer_class": th.optim.SGD}
    lrs = {"learning_rate": 0.01, "critic_learning_rate": 0.01}
    models = [make_model(algo, n, buffer_transitions=1_000, policy_kwargs=sgd, **lrs, **PAPER_UPDATE[algo.__name__]), None]
    models[1] = copy.deepcopy(models[0])
    batch: MultiAgentReplayBufferSamples = models[0].replay_buffer.sample(batch_size)
    for model, update in zip(models, (batched_update, loop_update)):
        assert model is not None
        model.replay_buffer.sample = lambda *args, **kwargs: batch  # type: ignore[method-assign]
        th.manual_seed(1)
        update(model, batch_size)
    a, b = (m.policy.state_dict() for m in models if m is not None)
    assert a.keys() == b.keys()
    for key in a:
        th.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6, msg=lambda m, key=key: f"{algo.__name__} {key}: {m}")
    print(f"{algo.__name__}: batched and per-agent-loop updates give the same parameters (n={n}, batch={batch_size})")


def time_updates(update: Callable[[Algo, int], None], model: Algo, batch_size: int, n_updates: int) -> float:
    """Mean milliseconds of one update over ``n_updates`` consecutive ones."""
    start = time.perf_counter()
    for _ in range(n_updates):
        update(model, batch_size)
    return (time.perf_counter() - start) / n_updates * 1e3


#: The phases of ``--profile``, in the order of its table
PHASES = ("sample", "backward", "clip", "optimiser", "polyak")


@contextmanager
def phase_timers(model: Algo) -> Iterator[dict[str, float]]:
    """
    Seconds spent in each of :data:`PHASES` while the context is open, by wrapping the calls that make them:
    ``replay_buffer.sample``, ``Tensor.backward``, ``clip_grad_norm_per_net``, every optimiser's ``step`` and
    ``_polyak``. Everything is restored on exit.
    """
    spent = dict.fromkeys(PHASES, 0.0)

    def timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - start

        return wrapper

    optimizers = [m.optimizer for m in model.policy.modules() if isinstance(getattr(m, "optimizer", None), th.optim.Optimizer)]
    backward, clip = th.Tensor.backward, off_policy.clip_grad_norm_per_net
    model.replay_buffer.sample = timed("sample", model.replay_buffer.sample)  # type: ignore[method-assign]
    model._polyak = timed("polyak", model._polyak)  # type: ignore[method-assign]
    for optimizer in optimizers:
        optimizer.step = timed("optimiser", optimizer.step)  # type: ignore[method-assign]
    th.Tensor.backward = timed("backward", backward)  # type: ignore[method-assign]
    off_policy.clip_grad_norm_per_net = timed("clip", clip)  # type: ignore[assignment]
    try:
        yield spent
    finally:
        th.Tensor.backward = backward  # type: ignore[method-assign]
        off_policy.clip_grad_norm_per_net = clip
        for obj in (model.replay_buffer, model, *optimizers):
            for attr in ("sample", "_polyak", "step"):
                obj.__dict__.pop(attr, None)


def profile_updates(args: argparse.Namespace) -> None:
    """The ``--profile`` table: ms per phase of the batched update, mean over ``repeats * updates`` updates."""
    print(f"\n## ms per phase of one update (train(1, B)), mean of {args.repeats * args.updates} updates\n")
    print("| algorithm | n | batch | " + " | ".join(PHASES) + " | forward and rest | total |")
    print("|---|---|---|" + "---|" * (len(PHASES) + 2))
    for algo in (MADDPG, MATD3, DEMADDPG):
        for n in args.n_agents:
            model = make_model(algo, n, **({} if args.defaults else PAPER_UPDATE[algo.__name__]))
            for batch_size in args.batch_sizes:
                time_updates(batched_update, model, batch_size, 2)  # warm-up
                n_updates = args.repeats * args.updates
                with phase_timers(model) as spent:
                    total = time_updates(batched_update, model, batch_size, n_updates)
                ms = {name: seconds / n_updates * 1e3 for name, seconds in spent.items()}
                rest = total - sum(ms.values())
                cells = " | ".join(f"{ms[name]:.2f}" for name in PHASES)
                print(f"| {algo.__name__} | {n} | {batch_size} | {cells} | {rest:.2f} | {total:.2f} |", flush=True)


def interleaved_medians(
    runs: dict[str, tuple[Callable[[Algo, int], None], Algo]], batch_size: int, args: argparse.Namespace
) -> dict[str, float]:
    """
    Median ms per update of each (update, model) run: a warm-up, then ``args.repeats`` rounds of ``args.updates``
    updates of every run in turn.
    """
    for update, model in runs.values():  # warm-up
        time_updates(update, model, batch_size, 2)
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, (update, model) in runs.items():
            times[name].append(time_updates(update, model, batch_size, args.updates))
    return {name: float(np.median(t)) for name, t in times.items()}


def side_by_side(args: argparse.Namespace, title: str, variants: dict[str, dict[str, Any]]) -> None:
    """
    The update at the defaults of two variants of each model (their keywords), interleaved, as a table.

    :param args: The command line
    :param title: What the table compares
    :param variants: Two names and the model keywords of each; the ratio is the second over the first
    """
    (first, second) = variants
    print(f"\n## ms per update at the defaults, {title}, median of {args.repeats} interleaved repeats\n")
    print(f"| algorithm | n | batch | {first} (ms) | {second} (ms) | {second} / {first} |")
    print("|---|---|---|---|---|---|")
    for algo in (MADDPG, MATD3, DEMADDPG):
        for n in args.n_agents:
            runs = {name: (batched_update, make_model(algo, n, **kwargs)) for name, kwargs in variants.items()}
            for batch_size in args.batch_sizes:
                a, b = interleaved_medians(runs, batch_size, args).values()
                print(f"| {algo.__name__} | {n} | {batch_size} | {a:.2f} | {b:.2f} | {b / a:.2f}x |", flush=True)


def matd3_beside_maddpg(args: argparse.Namespace) -> None:
    """The ``--matd3`` table: MADDPG's and MATD3's updates at the defaults, interleaved, discrete and Box actions."""
    print(f"\n## ms per update at the defaults, MADDPG and MATD3, median of {args.repeats} interleaved repeats\n")
    print("| actions | n | batch | MADDPG (ms) | MATD3 (ms) | MATD3 / MADDPG |")
    print("|---|---|---|---|---|---|")
    for action_mode in ("discrete", "cartesian"):
        for n in args.n_agents:
            runs = {algo.__name__: (batched_update, make_model(algo, n, action_mode=action_mode)) for algo in (MADDPG, MATD3)}
            for batch_size in args.batch_sizes:
                a, b = interleaved_medians(runs, batch_size, args).values()
                print(f"| {action_mode} | {n} | {batch_size} | {a:.2f} | {b:.2f} | {b / a:.2f}x |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n-agents", type=int, nargs="+", default=[4, 8, 16, 32])
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[256, 1024])
    parser.add_argument("--repeats", type=int, default=7, help="interleaved repeats (>= 5); the median is reported")
    parser.add_argument("--updates", type=int, default=10, help="updates per repeat")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--batched-only", action="store_true", help="time train() alone (e.g. another version's)")
    parser.add_argument("--quick", action="store_true", help="n in {4, 8}, batch 256, 5 repeats of 3 updates")
    parser.add_argument("--defaults", action="store_true", help="time the batched update at the defaults (no loop)")
    parser.add_argument("--profile", action="store_true", help="split the batched update into its phases (no loop)")
    parser.add_argument("--masks", action="store_true", help="the update with agents_leave=True beside the one without")
    parser.add_argument("--set-critics", action="store_true", help="shared MLP critics beside shared set critics")
    parser.add_argument("--matd3", action="store_true", help="MATD3's update beside MADDPG's, discrete and Box actions")
    args = parser.parse_args()
    if args.quick:
        args.n_agents, args.batch_sizes, args.repeats, args.updates = [4, 8], [256], 5, 3
    args.batched_only = args.batched_only or args.defaults
    th.set_num_threads(args.threads)
    cpu = platform.processor() or platform.machine()
    print(f"torch {th.__version__}, {args.threads} thread(s), {cpu}, python {platform.python_version()}")
    at_defaults = args.defaults or args.masks or args.set_critics or args.matd3
    print("update: the defaults" if at_defaults else f"update: {PAPER_UPDATE}")
    if args.profile:
        profile_updates(args)
        return
    if args.matd3:
        matd3_beside_maddpg(args)
        return
    if args.masks:
        side_by_side(args, "with and without agents_leave", {"without masks": {}, "agents_leave=True": {"agents_leave": True}})
        return
    if args.set_critics:
        shared = {"share_parameters": True}
        critics = {"MLP critics": shared, "set critics": {**shared, "policy_kwargs": {"critic_encoder": "set"}}}
        side_by_side(args, "shared parameters, MLP and set critics", critics)
        return
    if not args.batched_only:
        for algo in (MADDPG, DEMADDPG):
            check_same_update(algo)
    timing_table(args)


def timing_table(args: argparse.Namespace) -> None:
    """The table of ms per update: the batched update, and the loop over agents beside it unless ``--batched-only``."""
    variants: dict[str, Callable[[Algo, int], None]] = {"batched": batched_update}
    if not args.batched_only:
        variants["loop"] = loop_update
    print(f"\n## ms per update (train(1, B)), median of {args.repeats} interleaved repeats of {args.updates} updates\n")
    ratio_header = " | loop / batched |" if len(variants) > 1 else " |"
    print("| algorithm | n | batch | " + " | ".join(f"{v} (ms)" for v in variants) + ratio_header)
    print("|---|---|---|" + "---|" * (len(variants) + (len(variants) > 1)))
    # the loop variant writes out MADDPG's and DE-MADDPG's updates; MATD3 is timed batched only
    for algo in (MADDPG, DEMADDPG) if len(variants) > 1 else (MADDPG, MATD3, DEMADDPG):
        for n in args.n_agents:
            model = make_model(algo, n, **({} if args.defaults else PAPER_UPDATE[algo.__name__]))
            for batch_size in args.batch_sizes:
                med = interleaved_medians({name: (update, model) for name, update in variants.items()}, batch_size, args)
                cells = " | ".join(f"{med[v]:.2f}" for v in variants)
                ratio = f" | {med['loop'] / med['batched']:.2f}x |" if "loop" in med else " |"
                print(f"| {algo.__name__} | {n} | {batch_size} | {cells}{ratio}", flush=True)


if __name__ == "__main__":
    main()

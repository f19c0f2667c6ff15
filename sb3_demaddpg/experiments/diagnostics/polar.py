"""Why the paper's polar actions (v, beta, zeta) learn so much worse than cartesian ones: the candidate causes, measured.

Part 1 needs no model. At uniformly random positions outside l_max, where the best move is straight at the navigator
at full speed, it prints where that move lies on the polar action box and what Gaussian exploration noise of std 0.1
does to a move in each action mode:

- the angle wrap: the share of best moves whose azimuth coordinate a2 lies within 0.1 (0.02) of +-1, the seam of the
  heading, which a tanh actor reaches only by saturating (|pre-tanh| > 1.47 (2.3));
- the singular directions: the share within 0.1 of elevation a1 = +-1;
- the noise: the mean angle (degrees) between the moved and the intended direction, and the speed noise gives a UAV
  that means to stop (polar: v = 0 is a0 = -1, an edge of the box; cartesian: the centre).

Part 2, for each model (``model.zip`` of a polar or cartesian run of ``sb3_demaddpg.experiments.suites.learn.suite``):

- test success (200 episodes of the test env);
- the actors' direction error against the straight-in move outside l_max, for best moves near the seam
  (|a2| > 0.9) and elsewhere, and for near-vertical best moves (|a1| > 0.9);
- the actors' mean speed / v_max inside half of l_max (where stopping is right);
- the share of the actors' polar coordinates within 0.01 of an edge of the box (saturated tanh, no gradient);
- the local critic's (DEMADDPG) best full-speed direction of 400 against the straight-in one (is the critic wrong, or
  does the actor fail to climb it?);
- the critics across the seam (DEMADDPG's local critic, polar models learnt in the env's coordinates): the gap between
  the values of a2 = -0.995 and +0.995 (the same heading within 1.8 degrees), as a share of the spread of the values
  over all headings; 0 for a critic that knows the heading is a circle.

Part 3, with ``--ablate-circle SEED``: DEMADDPG trained with only the heading learnt on the circle (an env wrapper of
this script: the learner's (c, s) are sent as the heading atan2(s, c)), speed and elevation in the env's coordinates.

Usage: ``python -m sb3_demaddpg.experiments.diagnostics.polar [MODEL.zip ...] [--ablate-circle SEED --steps 120000]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from sb3_demaddpg import DEMADDPG, make_cluster_vec_env
from sb3_demaddpg.experiments.diagnostics.diagnose import load_model
from uav_cluster import ClusterConfig, evaluate_cluster
from uav_cluster.sim import relative_velocities


def straight_in(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    The move straight at the navigator at full speed from cluster-frame positions (..., 3).

    :return: its unit direction (..., 3) and its polar action (..., 3) in [-1, 1]
    """
    direction = -positions / np.linalg.norm(positions, axis=-1, keepdims=True)
    beta = np.arcsin(np.clip(-direction[..., 2], -1.0, 1.0))  # direction = (cb cz, cb sz, -sb)
    zeta = np.mod(np.arctan2(direction[..., 1], direction[..., 0]), 2.0 * np.pi)
    polar = np.stack([np.ones_like(beta), beta / (np.pi / 2.0), zeta / np.pi - 1.0], axis=-1)
    return direction, polar


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between the rows of a and b (..., 3)."""
    cos = np.einsum("...c,...c->...", a, b) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def geometry(samples: int = 200_000, sigma: float = 0.1, seed: int = 0) -> str:
    """Part 1 as markdown."""
    config = ClusterConfig()
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-config.half_extent, config.half_extent, size=(samples, 3))
    positions = positions[np.linalg.norm(positions, axis=-1) > config.l_max]
    direction, polar = straight_in(positions)
    noise = rng.normal(0.0, sigma, size=polar.shape)
    moved = {
        "polar": relative_velocities(np.clip(polar + noise, -1.0, 1.0), config.replace(action_mode="polar")),
        "cartesian": relative_velocities(np.clip(direction + noise, -1.0, 1.0), config.replace(action_mode="cartesian")),
    }
    stop = {
        "polar": relative_velocities(
            np.clip(np.array([-1.0, 0.0, 0.0]) + noise, -1.0, 1.0), config.replace(action_mode="polar")
        ),
        "cartesian": relative_velocities(np.clip(noise, -1.0, 1.0), config.replace(action_mode="cartesian")),
    }
    a1, a2 = np.abs(polar[:, 1]), np.abs(polar[:, 2])
    lines = [
        f"Best moves outside l_max ({len(positions):,} random positions): {np.mean(a2 > 0.9):.3f} have |a2| > 0.9 and "
        f"{np.mean(a2 > 0.98):.3f} have |a2| > 0.98 (the heading's seam); {np.mean(a1 > 0.9):.3f} have |a1| > 0.9 "
        "(near vertical).",
        "",
        f"| exploration noise std {sigma} | polar | cartesian |",
        "|---|---|---|",
        f"| mean angle of a full-speed move off its direction (deg) | {_angle(moved['polar'], direction).mean():.1f} | "
        f"{_angle(moved['cartesian'], direction).mean():.1f} |",
        f"| mean speed of a stop / v_max | {np.linalg.norm(stop['polar'], axis=-1).mean() / config.v_max:.3f} | "
        f"{np.linalg.norm(stop['cartesian'], axis=-1).mean() / config.v_max:.3f} |",
    ]
    return "\n".join(lines)


def _seam_gap(model: DEMADDPG, obs: th.Tensor, polar: np.ndarray, near: np.ndarray) -> float:
    """Mean |Q(a2 = -0.995) - Q(a2 = +0.995)| over the spread of Q over 41 headings, at the seam's best moves."""
    rows = np.flatnonzero(near.any(axis=1))[:256]
    o = obs[rows]
    values = []
    for a2 in np.linspace(-0.995, 0.995, 41):
        action = np.broadcast_to(np.array([1.0, 0.0, a2], dtype=np.float32), (len(rows), obs.shape[1], 3)).copy()
        action[..., 1] = polar[rows, :, 1]
        with th.no_grad():
            values.append(model.local_critic(o, th.as_tensor(action))[0].numpy())  # (rows, n)
    q = np.stack(values)  # (41, rows, n)
    gap, spread = np.abs(q[0] - q[-1]), q.max(axis=0) - q.min(axis=0)
    mask = near[rows]
    return float((gap[mask] / np.maximum(spread[mask], 1e-9)).mean())


def _fibonacci_sphere(count: int) -> np.ndarray:
    """``count`` unit vectors spread evenly over the sphere, (count, 3)."""
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = np.pi * (1.0 + 5.0**0.5) * k
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def _critic_heading_error(
    model: DEMADDPG, obs: th.Tensor, direction: np.ndarray, outside: np.ndarray, polar_coordinates: bool
) -> float:
    """Median angle (deg) between the local critic's best full-speed direction (of 400) and the straight-in one."""
    candidates = _fibonacci_sphere(400)  # (k, 3)
    if polar_coordinates:
        coded = straight_in(-candidates)[1]  # the polar action of each direction (straight_in flips the sign)
    else:
        coded = candidates  # the critic's own coordinates: cartesian (the cartesian mode or the spherical chart)
    rows = np.flatnonzero(outside.any(axis=1))[:256]
    o = obs[rows]
    values = []
    for action in coded.astype(np.float32):
        batch = th.as_tensor(np.broadcast_to(action, (len(rows), obs.shape[1], 3)).copy())
        with th.no_grad():
            values.append(model.local_critic(o, batch)[0].numpy())  # (rows, n)
    best = candidates[np.argmax(np.stack(values), axis=0)]  # (rows, n, 3)
    return float(np.median(_angle(best, direction[rows])[outside[rows]]))


def diagnose(path: Path, positions: int = 4000) -> str:
    """Part 2: one markdown row for the model at ``path``."""
    model = load_model(path)
    mode = "polar" if model.policy.action_chart == "spherical" or _is_polar_run(path) else "cartesian"
    config = ClusterConfig(n_uavs=model.n_agents, action_mode=mode)  # type: ignore[arg-type]
    success = evaluate_cluster(model, 200, seed=2_000_000, config=config.replace(boundary="fail")).success_rate
    rng = np.random.default_rng(1)
    obs = rng.uniform(-1.0, 1.0, size=(positions, model.n_agents, 3)).astype(np.float32)
    metres = obs.astype(np.float64) * config.half_extent
    distance = np.linalg.norm(metres, axis=-1)
    direction, polar = straight_in(metres)
    actions, _ = model.predict(obs, deterministic=True)
    velocity = relative_velocities(np.clip(actions.astype(np.float64), -1.0, 1.0), config)
    error = _angle(velocity, direction)
    outside = distance > config.l_max + config.v_max * config.dt
    seam = outside & (np.abs(polar[..., 2]) > 0.9)
    vertical = outside & (np.abs(polar[..., 1]) > 0.9)
    rest = outside & ~seam & ~vertical
    inside = distance < config.l_max / 2.0
    speed = np.linalg.norm(velocity, axis=-1)[inside].mean() / config.v_max
    gap, critic_error = "n/a", "n/a"
    in_env_coordinates = mode == "polar" and model.policy.action_chart is None
    if isinstance(model, DEMADDPG):
        critic_error = f"{_critic_heading_error(model, th.as_tensor(obs), direction, outside, in_env_coordinates):.1f}"
        if in_env_coordinates:
            gap = f"{_seam_gap(model, th.as_tensor(obs), polar, seam):.2f}"
    saturated = f"{np.mean(np.abs(actions[outside]) > 0.99):.2f}" if in_env_coordinates else "n/a"
    chart = model.policy.action_chart or "none"
    cells = [mode, chart, f"{success:.2f}", f"{np.median(error[seam]):.1f}", f"{np.median(error[rest]):.1f}"]
    cells += [f"{np.median(error[vertical]):.1f}", f"{speed:.2f}", saturated, critic_error, gap]
    return f"| {path} | " + " | ".join(cells) + " |"


class CircleHeading(VecEnvWrapper):
    """
    A polar env whose heading is learnt on the circle: the learner's action per UAV is (a0, a1, c, s) in [-1, 1]^4,
    sent as (a0, a1, a2) with a2 = atan2(s, c) / pi taken in [0, 2) - 1. Speed and elevation stay the env's own, so
    a run with it isolates the heading's seam (an ablation of this script, not an option of the algorithms).
    """

    def __init__(self, venv: VecEnv) -> None:
        n = venv.action_space.shape[0]  # type: ignore[index]
        super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, shape=(n, 4), dtype=np.float32))

    @staticmethod
    def to_polar(actions: np.ndarray) -> np.ndarray:
        heading = np.mod(np.arctan2(actions[..., 3], actions[..., 2]), 2.0 * np.pi) / np.pi - 1.0
        return np.concatenate([actions[..., :2], np.clip(heading, -1.0, 1.0)[..., None]], axis=-1).astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self.to_polar(np.asarray(actions)))

    def step_wait(self):  # type: ignore[no-untyped-def]
        return self.venv.step_wait()

    def reset(self):  # type: ignore[no-untyped-def]
        return self.venv.reset()


class _CirclePolicy:
    """``predict`` of a model trained through :class:`CircleHeading`, in the env's polar actions."""

    def __init__(self, model: DEMADDPG) -> None:
        self.model = model

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # type: ignore[no-untyped-def]
        actions, state = self.model.predict(obs, state, episode_start, deterministic)
        return CircleHeading.to_polar(actions), state


def ablate_circle(seed: int, steps: int) -> str:
    """Train DEMADDPG (defaults, 16 clusters) through :class:`CircleHeading`; its test success, as a markdown line."""
    env = CircleHeading(make_cluster_vec_env(16, action_mode="polar", seed=seed))
    model = DEMADDPG("MlpPolicy", env, seed=seed, policy_kwargs={"action_chart": None}).learn(steps)
    config = ClusterConfig(action_mode="polar", boundary="fail")
    result = evaluate_cluster(_CirclePolicy(model), 200, seed=2_000_000, config=config)
    return (
        f"Heading learnt on the circle (speed and elevation in the env's coordinates), DEMADDPG, seed {seed}, "
        f"{steps:,} env steps: test success {result.success_rate:.2f}, {result.mean_steps_to_connect:.1f} steps to connect."
    )


def _is_polar_run(path: Path) -> bool:
    spec = path.parent / "spec.json"
    return spec.exists() and '"polar"' in spec.read_text()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="*", type=Path)
    parser.add_argument("--ablate-circle", type=int, metavar="SEED", help="also train the heading-on-the-circle ablation")
    parser.add_argument("--steps", type=int, default=120_000, help="env steps of the ablation")
    args = parser.parse_args()
    th.set_num_threads(1)
    print(geometry())
    if args.ablate_circle is not None:
        print("\n" + ablate_circle(args.ablate_circle, args.steps))
    if args.models:
        print(
            "\n| model | action mode | chart | test success | direction error near the seam (deg) | elsewhere | "
            "near vertical | speed inside l_max / 2 (/ v_max) | actor's coordinates at an edge | "
            "local critic's best direction, error (deg) | critic's gap across the seam |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for path in args.models:
            print(diagnose(path))


if __name__ == "__main__":
    main()

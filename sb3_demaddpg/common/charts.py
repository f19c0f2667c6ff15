"""Action charts: a Box action learnt in smooth coordinates and mapped to the env's own before it is sent.

An env whose three action coordinates per agent are spherical, (radius, elevation, azimuth) each scaled to [-1, 1],
puts the actions a deterministic tanh actor must learn on a chart with seams: the azimuth's two ends are one heading,
so an actor whose best heading is near them must saturate its tanh and cannot cross from one end to the other; every
direction of elevation +-pi/2 has a whole edge of the box; and "stop" is radius -1, the other edge. With
``action_chart="spherical"`` the actor, its exploration noise, the replay buffer and every critic work with a
cartesian vector u in [-1, 1]^3 instead, and the env receives u's spherical coordinates:

- radius ``r = min(|u|, 1)``, sent as ``2 r - 1``;
- elevation ``e = asin(-u_3 / |u|)`` in [-pi/2, pi/2], sent as ``e / (pi / 2)``;
- azimuth ``a = atan2(u_2, u_1)`` taken in [0, 2 pi), sent as ``a / pi - 1``,

so that the direction ``(cos e cos a, cos e sin a, -sin e)`` of an env with a z axis pointing down (NED, the UAV
env's cluster frame) is ``u / |u|`` and its speed ``r`` times the largest: the action of the cartesian chart, sent in
the env's own coordinates. The map is smooth wherever u is neither 0 (speed 0, any direction) nor vertical.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_demaddpg.common.utils import env_declaration

ActionChart = Literal["spherical"]
ACTION_CHARTS: tuple[str, ...] = ("spherical",)


class IdentityChart(nn.Module):
    """The env's own coordinates: no map."""

    def forward(self, latent: th.Tensor) -> th.Tensor:
        return latent


class SphericalChart(nn.Module):
    """Cartesian latent actions (..., 3) in [-1, 1] to spherical env actions (..., 3) in [-1, 1] (module docstring)."""

    def forward(self, latent: th.Tensor) -> th.Tensor:
        norm = th.linalg.vector_norm(latent, dim=-1)  # (...)
        safe = th.clamp(norm, min=1e-12)
        radius = th.clamp(norm, max=1.0) * 2.0 - 1.0
        elevation = th.asin(th.clamp(-latent[..., 2] / safe, -1.0, 1.0)) * (2.0 / math.pi)
        azimuth = th.remainder(th.atan2(latent[..., 1], latent[..., 0]), 2.0 * math.pi) / math.pi - 1.0
        return th.stack([radius, elevation, th.clamp(azimuth, -1.0, 1.0)], dim=-1)


def make_chart(action_chart: ActionChart | None, action_space: spaces.Space) -> nn.Module:
    """
    The chart module of a policy, checked against its action space.

    :param action_chart: None (the env's coordinates) or ``"spherical"``
    :param action_space: the joint action space
    :raises ValueError: an unknown chart, or a spherical chart of actions that are not Box (n_agents, 3)
    """
    if action_chart is None:
        return IdentityChart()
    if action_chart not in ACTION_CHARTS:
        raise ValueError(f"action_chart must be None or one of {ACTION_CHARTS}, got {action_chart!r}")
    if not isinstance(action_space, spaces.Box) or action_space.shape[-1:] != (3,):
        raise ValueError(
            f"action_chart='spherical' needs Box actions of 3 coordinates per agent, got {action_space} "
            "(an env wrapper that changes the actions of an env that declares a chart: pass policy_kwargs="
            "dict(action_chart=None))"
        )
    return SphericalChart()


def declared_action_chart(env: VecEnv | None) -> ActionChart | None:
    """
    The chart an env declares for its actions through an ``action_chart`` attribute (None where it declares none),
    as ``uav_cluster.UAVClusterEnv`` does for ``action_mode="polar"``.

    :param env: the algorithm's vectorised env
    """
    chart = env_declaration(env, "action_chart")
    if chart is not None and chart not in ACTION_CHARTS:
        raise ValueError(f"the env declares action_chart={chart!r}; known charts: None, {', '.join(ACTION_CHARTS)}")
    return chart


def chart_actions(chart: nn.Module, latent: np.ndarray) -> np.ndarray:
    """The env coordinates (in [-1, 1]) of latent actions, numpy in and out."""
    if isinstance(chart, IdentityChart):
        return latent
    with th.no_grad():
        return chart(th.as_tensor(latent)).numpy()

"""Scripted reference policies with SB3's ``predict`` signature.

Both work on one joint observation ``(n, obs_dim)`` or a batch ``(B, n, obs_dim)``, so SB3's
``evaluate_policy`` and :func:`uav_cluster.evaluation.evaluate_cluster` run them unchanged. They read
the first three features of a row, the UAV's position relative to the navigator, with which every
observation of the cluster starts.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from uav_cluster.config import N_DISCRETE_ACTIONS, ActionMode


def _action_mode(action_space: spaces.Space, action_mode: ActionMode | None) -> ActionMode:
    if isinstance(action_space, spaces.MultiDiscrete):
        if not np.all(action_space.nvec == N_DISCRETE_ACTIONS) or action_space.nvec.ndim != 1:
            raise ValueError(f"action_space must be MultiDiscrete([6] * n), got {action_space}")
        if action_mode not in (None, "discrete"):
            raise ValueError(f"action_mode {action_mode!r} does not match a MultiDiscrete action space")
        return "discrete"
    if isinstance(action_space, spaces.Box):
        if len(action_space.shape) != 2 or action_space.shape[1] != 3:
            raise ValueError(f"action_space must be Box(-1, 1, (n, 3)), got {action_space}")
        if action_mode not in ("polar", "cartesian"):
            raise ValueError(f"a Box action space needs action_mode='polar' or 'cartesian', got {action_mode!r}")
        return action_mode
    raise ValueError(f"action_space must be MultiDiscrete([6] * n) or Box(-1, 1, (n, 3)), got {action_space}")


class _Controller:
    def __init__(self, action_space: spaces.Space, action_mode: ActionMode | None = None) -> None:
        self.action_space = action_space
        self.action_mode = _action_mode(action_space, action_mode)
        self.n_uavs = int(action_space.shape[0])  # type: ignore[index]  # checked by _action_mode

    def _batch(self, observation: np.ndarray) -> tuple[np.ndarray, bool]:
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 2
        if single:
            obs = obs[None]
        if obs.ndim != 3 or obs.shape[1] != self.n_uavs or obs.shape[2] < 3:
            raise ValueError(
                f"observation must have shape ({self.n_uavs}, obs_dim) or (batch, {self.n_uavs}, obs_dim) with obs_dim >= 3, "
                f"got {obs.shape}"
            )
        return obs[:, :, :3], single

    def _actions(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        raise NotImplementedError

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        Actions for one joint observation (n, 3) or a batch (B, n, 3), as SB3's ``predict``.

        :return: the actions and the (unused) recurrent state
        """
        obs, single = self._batch(observation)
        actions = self._actions(obs, deterministic)
        return (actions[0] if single else actions), state


class FlyToNavigator(_Controller):
    """
    Every UAV flies straight at the virtual navigator at full speed.

    Discrete actions take the axis of the cluster frame along which the UAV is farthest out.
    It never leaves the cube, and all UAVs end near the navigator, where they are linked.

    :param action_space: the joint action space of the env
    :param action_mode: ``"polar"`` or ``"cartesian"`` for a Box action space (they share it)
    """

    def _actions(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        if self.action_mode == "discrete":
            axis = np.abs(obs).argmax(axis=-1)  # (B, n)
            coordinate = np.take_along_axis(obs, axis[..., None], axis=-1)[..., 0]
            # Moves are +x, -x, +y, -y, +z, -z: fly against the sign of the coordinate.
            return (2 * axis + (coordinate > 0)).astype(np.int64)
        norm = np.linalg.norm(obs, axis=-1, keepdims=True)
        direction = -obs / np.maximum(norm, 1e-12)
        if self.action_mode == "cartesian":
            return direction.astype(np.float32)
        beta = np.arcsin(np.clip(-direction[..., 2], -1.0, 1.0))
        zeta = np.mod(np.arctan2(direction[..., 1], direction[..., 0]), 2 * np.pi)
        speed = np.ones_like(beta)
        return np.stack([speed, beta / (np.pi / 2), zeta / np.pi - 1.0], axis=-1).astype(np.float32)


class RandomController(_Controller):
    """
    Uniformly random actions from its own seeded generator.

    :param action_space: the joint action space of the env
    :param seed: seed of the generator
    :param action_mode: ``"polar"`` or ``"cartesian"`` for a Box action space (only checked)
    """

    def __init__(self, action_space: spaces.Space, seed: int | None = None, action_mode: ActionMode | None = None) -> None:
        if isinstance(action_space, spaces.Box) and action_mode is None:
            action_mode = "cartesian"  # uniform in the box either way
        super().__init__(action_space, action_mode)
        self.rng = np.random.default_rng(seed)

    def _actions(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        batch = obs.shape[0]
        if self.action_mode == "discrete":
            return self.rng.integers(0, N_DISCRETE_ACTIONS, size=(batch, self.n_uavs))
        return self.rng.uniform(-1.0, 1.0, size=(batch, self.n_uavs, 3)).astype(np.float32)

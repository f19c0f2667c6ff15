"""Gymnasium face of the simulator: the joint view of one cluster (DESIGN.md).

- observation: ``Box(n, 3)`` float32, row i is UAV i's position relative to the virtual
  navigator in the cluster frame, divided by half the cube (or in metres, see
  ``observation_units``);
- action: ``MultiDiscrete([6] * n)`` (``action_mode="discrete"``) or ``Box(-1, 1, (n, 3))``;
- reward: the team total, global reward (eq. 19) + sum of the local rewards (eq. 20);
- info: ``local_rewards`` (n,), ``global_reward``, ``is_success``, ``connected``,
  ``target_met``, ``n_components``, ``exceeded`` (n,), ``boundary_failure``, ``collided`` (n,),
  ``collision_failure``, ``alive`` (n,), ``world_positions`` (n, 3), ``world_velocity_commands``
  (n, 3), ``distance_flown`` (n,, metres in the world frame in this step), ``interference_db``
  (n,) and, on the last step of an episode, ``algebraic_connectivity`` and ``biconnected``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from uav_cluster.config import N_DISCRETE_ACTIONS, ClusterConfig, make_config
from uav_cluster.render import Viewer
from uav_cluster.scenario import ObservationLayout, build_scenario
from uav_cluster.sim import ClusterSim, ClusterStep, StepResult, disturbance_stream


def observation_space(config: ClusterConfig) -> spaces.Box:
    """The joint observation space of a cluster, from its observation hook: Box(n, obs_dim) float32 (obs_dim 3 today)."""
    low, high = build_scenario(config, 1).observation.bounds()
    n = config.n_uavs
    return spaces.Box(np.tile(low, (n, 1)), np.tile(high, (n, 1)), dtype=np.float32)


#: The info keys that flag an episode, and the name of their rate in a learner's logs (``rollout/exceed_rate``).
EPISODE_FLAGS = {"exceeded": "exceed_rate"}


def episode_flags(config: ClusterConfig) -> dict[str, str]:
    """The episode flags of a task: :data:`EPISODE_FLAGS`, and ``collided`` where it has a minimum separation."""
    return {**EPISODE_FLAGS, "collided": "collision_rate"} if config.separation > 0.0 else dict(EPISODE_FLAGS)


def declared_chart(config: ClusterConfig) -> str | None:
    """The coordinates of a cluster's Box actions for a learner: ``"spherical"`` in polar mode, else None."""
    return "spherical" if config.action_mode == "polar" else None


def action_space(config: ClusterConfig) -> spaces.MultiDiscrete | spaces.Box:
    """The joint action space of a cluster: MultiDiscrete([6] * n) or Box(-1, 1, (n, 3))."""
    if config.action_mode == "discrete":
        return spaces.MultiDiscrete([N_DISCRETE_ACTIONS] * config.n_uavs)
    return spaces.Box(-1.0, 1.0, shape=(config.n_uavs, 3), dtype=np.float32)


class StepExtras(NamedTuple):
    """What a face reads of the simulator after a step for one cluster's info."""

    world_positions: np.ndarray  # (n, 3)
    world_velocities: np.ndarray  # (n, 3)
    distance_flown: np.ndarray  # (n,)
    interference_db: np.ndarray  # (n,)


def step_extras(sim: ClusterSim) -> list[StepExtras]:
    """Every cluster's :class:`StepExtras` after a step."""
    world_velocities = sim.world_velocity_commands()
    positions, flown, interference = sim.world_positions(), sim.distance_flown(world_velocities), sim.interference_db
    # by index: iterating over an array ends in an IndexError, which numpy formats
    return [StepExtras(positions[i], world_velocities[i], flown[i], interference[i]) for i in range(sim.num_clusters)]


def cluster_step_info(step: ClusterStep, extras: StepExtras) -> dict[str, Any]:
    """The info dict of one cluster's step."""
    info: dict[str, Any] = {
        "local_rewards": step.local_rewards,
        "global_reward": float(step.global_reward),
        "is_success": bool(step.success),
        "connected": bool(step.connected),
        "target_met": bool(step.target_met),
        "n_components": int(step.n_components),
        "exceeded": step.exceeded,
        "boundary_failure": bool(step.boundary_failure),
        "collided": step.collided,
        "collision_failure": bool(step.collision_failure),
        "alive": step.alive,
        "world_positions": extras.world_positions,
        "world_velocity_commands": extras.world_velocities,
        "distance_flown": extras.distance_flown,
        "interference_db": extras.interference_db,
    }
    if step.metrics_computed:
        info["algebraic_connectivity"] = float(step.algebraic_connectivity)
        info["biconnected"] = bool(step.biconnected)
    return info


def step_info(result: StepResult, index: int, extras: StepExtras) -> dict[str, Any]:
    """The info dict of cluster ``index`` of a batched step."""
    return cluster_step_info(ClusterStep._make(field[index] for field in result), extras)


class UAVClusterEnv(gym.Env):
    """
    One UAV cluster rebuilding its communication network, as a Gymnasium environment.

    Every :class:`~uav_cluster.config.ClusterConfig` field is a keyword argument, e.g.
    ``UAVClusterEnv(n_uavs=10, boundary="fail")``; ``config=`` gives a whole config instead.

    :param render_mode: None, ``"rgb_array"`` or ``"human"``
    :param config: a base config; keywords override its fields
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, config: ClusterConfig | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config = make_config(config, **kwargs)
        self.render_mode = render_mode
        self.sim = ClusterSim(self.config, num_clusters=1)
        self.observation_space = observation_space(self.config)
        self.action_space = action_space(self.config)
        self._track: list[np.ndarray] = []
        self._viewer = Viewer(render_mode)

    @property
    def n_uavs(self) -> int:
        return self.config.n_uavs

    @property
    def episode_flags(self) -> dict[str, str]:
        """For a learner's logs: ``info["exceeded"]`` flags an episode in which some UAV tried to leave the cube, and
        ``info["collided"]`` (with a minimum separation) one in which two UAVs collided."""
        return episode_flags(self.config)

    @property
    def action_chart(self) -> str | None:
        """``"spherical"`` for ``action_mode="polar"``: the actions are (v, beta, zeta), spherical coordinates of the
        velocity, which a learner may learn in a cartesian chart (``sb3_demaddpg.common.charts``); None otherwise."""
        return declared_chart(self.config)

    @property
    def observation_layout(self) -> ObservationLayout:
        """How each row of the observation is laid out (own part, neighbour slots, masks)."""
        return self.sim.observation_layout

    @property
    def agents_can_leave(self) -> bool:
        """
        For a learner: whether some UAVs can be out of an episode, lost mid-episode (``losses > 0``) or absent from its
        start (``min_uavs``); ``info["alive"]`` of the reset and of each step says which are in.
        """
        return self.config.losses > 0 or self.config.min_uavs > 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # The episode's randomness is the env's own np_random, so gymnasium seeding applies as usual.
        self.sim.generators[0] = self.np_random
        if seed is not None:
            self.sim.disturbance_generators[0] = disturbance_stream(seed)
        obs = self.sim.reset()
        self._track = [self.sim.positions[0]]
        info = {"world_positions": self.sim.world_positions()[0], "alive": self.sim.alive[0]}
        if self.render_mode == "human":
            self.render()
        return obs[0], info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape} ({self.config.action_mode} mode), got {action.shape}"
            )
        sim = self.sim
        result = sim.step_single(action)
        info = cluster_step_info(result, step_extras(sim)[0])
        reward = float(result.global_reward + np.add.reduce(result.local_rewards))
        self._track.append(sim.positions[0])
        if self.render_mode == "human":
            self.render()
        return result.observations, reward, result.terminated, result.truncated, info

    @property
    def track(self) -> np.ndarray:
        """Positions of this episode so far in the cluster frame, metres, (steps + 1, n, 3)."""
        return np.stack(self._track)

    def render(self) -> np.ndarray | None:
        """The 3D scene: an (H, W, 3) uint8 image for ``"rgb_array"``; drawn in a window for ``"human"``."""
        track = None if self.render_mode is None else self.track
        return self._viewer.render(self.sim.positions[0], self.config, track=track)

    def close(self) -> None:
        """Close the ``"human"`` window, if one is open."""
        self._viewer.close()

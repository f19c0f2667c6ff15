"""
# UAV cluster (PettingZoo)

```python
import uav_cluster

env = uav_cluster.parallel_env(n_uavs=8)             # ParallelEnv, native
aec_env = uav_cluster.env(n_uavs=8)                  # AEC form: parallel_to_aec + wrappers
```

A cluster of ``n`` UAVs has lost its communication network at the failure instant t0; each UAV
is one agent and must fly so that the network of links (two UAVs are linked when at most the
link range apart, eq. 11) is connected again, inside a cube that moves with the *virtual
navigator* (the point that keeps flying the cluster's last common velocity). An agent sees only
its own position relative to the navigator, in the cluster frame (x along the navigator's
velocity, y to the right, z down). This is the same simulator as the Gymnasium environment
``UAVCluster-v0`` (:class:`uav_cluster.UAVClusterEnv`), one agent per UAV instead of the joint view:
with the same seed and the same actions both produce the same transitions.

| | |
|---|---|
| Import | ``from uav_cluster import parallel_env`` (or ``env`` for AEC) |
| Actions | Discrete (``action_mode="discrete"``) / Continuous (``"polar"``, ``"cartesian"``) |
| Parallel API | Yes (native) |
| Manual control | No |
| Agents | ``agents = ["uav_0", ..., "uav_{n-1}"]`` |
| Number of agents | ``n_uavs`` (default 8; 2..128) |
| Action shape | ``()`` discrete, ``(3,)`` continuous |
| Action values | ``Discrete(6)`` / ``Box(-1, 1, (3,), float32)`` |
| Observation shape | ``(3,)``; ``(5 + 4 K,)`` with ``observation="neighbours"`` (``observation_layout``) |
| Observation values | ``Box(-1, 1, (3,), float32)`` (``"metres"``: ``Box(-h, h)``); neighbours: ``NeighbourSensing.bounds`` |
| State shape | ``(obs_dim n,)`` |
| State values | the joint observation (rows of all agents) flattened, same bounds |

## Observation, action, reward

Observation of ``uav_i``: its position relative to the navigator in the cluster frame, divided by
half the cube (so in [-1, 1]), or in metres with ``observation_units="metres"``. ``state()`` is
the concatenation of every agent's observation, ``state_space`` its Box.

Action of ``uav_i``: its velocity relative to the navigator in the cluster frame.
``"discrete"``: 0 = +x, 1 = -x, 2 = +y, 3 = -y, 4 = +z (down), 5 = -z (up), at ``v_max``;
``"polar"``: (v, beta, zeta) from [-1, 1]^3 mapped to speed [0, v_max], flight-path angle
[-pi/2, pi/2], heading [0, 2 pi]; ``"cartesian"``: a velocity vector from [-1, 1]^3 times ``v_max``,
scaled down to norm ``v_max`` where longer. An action outside its space, of the wrong shape or
type, or NaN, raises ``ValueError`` naming the agent or the fault; nothing is clipped. Every
live agent must act in every step.

Reward of ``uav_i``: its local reward (eq. 20: the shaping reward of eq. 18 for approaching the
navigator, plus ``r_c`` if it tried to leave the cube) plus the global reward (eq. 19: ``r2`` on
the step the connectivity target is reached). The parts are in ``infos``; the team total of the
Gymnasium view, global + sum of local, is ``g + sum(infos[a]["local_reward"] for a in infos)`` with
``g = infos["uav_0"]["global_reward"]``, not the sum of the agents' rewards (which counts the
global reward n times).

``infos[uav_i]`` after a step: ``local_reward`` (float), ``global_reward`` (float),
``is_success`` (the target was reached without a failure), ``connected``, ``target_met``,
``n_components``, ``exceeded`` (this UAV tried to leave the cube in this step),
``boundary_failure``, ``collided`` (closer than ``separation`` to another UAV),
``collision_failure``, ``alive``, ``world_position`` and ``world_velocity_command`` (NED, (3,)
each), ``distance_flown`` (metres in the world frame in this step), ``interference_db`` and, on
the last step of an episode, ``algebraic_connectivity`` and ``biconnected``. After ``reset``:
``world_position``.

## Episode end

All agents leave together: when the target is reached (``task="connect"``), or a UAV hits the
wall or collides with ``boundary="fail"`` (``terminations`` all True), or after ``max_steps``
steps (``truncations`` all True). ``agents`` is then empty until the next ``reset``. With
``losses``, a UAV lost in a step gets reward 0 and ``terminated=True`` in that step's dicts (its
observation is zeros with alive flag 0), and then leaves ``agents``; the others go on.

## Arguments

``parallel_env(render_mode=None, config=None, **fields)`` and ``env(...)`` take every field of
:class:`~uav_cluster.config.ClusterConfig` as a keyword (its docstring lists them, with what each
allows; an unknown keyword raises ``TypeError``, a bad value ``ValueError``); ``config=`` gives a
whole config whose fields the keywords override.

The defaults are the training task of ``UAVCluster-v0`` (walls rebound); ``boundary="fail"`` gives
the test task of ``UAVClusterTest-v0``. ``render_mode``: None, ``"rgb_array"`` (``render()``
returns the 3D scene as an (H, W, 3) uint8 image) or ``"human"`` (a matplotlib window updated
on every reset and step).

Seeding: ``reset(seed=s)`` seeds the episode stream as Gymnasium does (``np_random(s)``);
``reset()`` continues it.

## Version history

- v0: initial release (paper Table 1 defaults).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import parallel_to_aec, wrappers

from uav_cluster.config import N_DISCRETE_ACTIONS, ClusterConfig, make_config
from uav_cluster.gym_env import observation_space, step_extras, step_info
from uav_cluster.render import Viewer
from uav_cluster.scenario import ObservationLayout
from uav_cluster.sim import ClusterSim, disturbance_stream

__all__ = ["UAVClusterParallelEnv", "env", "parallel_env"]

AgentAction = int | np.integer | np.ndarray
# Keys of the info dict of a step that are the same for every agent.
_SHARED_INFO_KEYS = (
    "global_reward",
    "is_success",
    "connected",
    "target_met",
    "n_components",
    "boundary_failure",
    "collision_failure",
)
_TERMINAL_INFO_KEYS = ("algebraic_connectivity", "biconnected")


class UAVClusterParallelEnv(ParallelEnv[str, np.ndarray, AgentAction]):
    """
    One UAV cluster rebuilding its communication network, one PettingZoo agent per UAV.

    Every :class:`~uav_cluster.config.ClusterConfig` field is a keyword argument, e.g.
    ``UAVClusterParallelEnv(n_uavs=10, action_mode="cartesian")``; the module docstring
    documents spaces, rewards and infos.

    :param render_mode: None, ``"rgb_array"`` or ``"human"``
    :param config: a base config; keywords override its fields
    """

    metadata: dict[str, Any] = {
        "name": "uav_cluster_v0",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, render_mode: str | None = None, config: ClusterConfig | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.config = make_config(config, **kwargs)
        self.render_mode = render_mode
        self.sim = ClusterSim(self.config, num_clusters=1)
        n = self.config.n_uavs
        self.possible_agents: list[str] = [f"uav_{i}" for i in range(n)]
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        joint = observation_space(self.config)
        low, high = joint.low[0], joint.high[0]
        # One space object per agent, so that seeding one agent's space leaves the others alone.
        self.observation_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self.action_spaces: dict[str, spaces.Space[Any]] = {a: self._make_action_space() for a in self.possible_agents}
        self.state_space = spaces.Box(joint.low.reshape(-1), joint.high.reshape(-1), dtype=np.float32)
        self._np_random: np.random.Generator | None = None
        self._track: list[np.ndarray] = []
        self._viewer = Viewer(render_mode)

    def _make_action_space(self) -> spaces.Space[Any]:
        if self.config.action_mode == "discrete":
            return spaces.Discrete(N_DISCRETE_ACTIONS)
        return spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        """
        The observation space of one agent, ``Box(obs_dim)`` float32 (``observation_layout.size``; 3 for the paper's).

        :param agent: an agent id, ``"uav_<i>"``
        """
        try:
            return self.observation_spaces[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; the agents are uav_0 .. uav_{self.config.n_uavs - 1}") from None

    def action_space(self, agent: str) -> spaces.Space[Any]:
        """
        The action space of one agent: ``Discrete(6)`` or ``Box(-1, 1, (3,))`` float32.

        :param agent: an agent id, ``"uav_<i>"``
        """
        try:
            return self.action_spaces[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; the agents are uav_0 .. uav_{self.config.n_uavs - 1}") from None

    @property
    def np_random(self) -> np.random.Generator:
        """The generator of the episodes (initial positions, link dropout), seeded by ``reset(seed=...)``."""
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    @property
    def n_uavs(self) -> int:
        return self.config.n_uavs

    @property
    def observation_layout(self) -> ObservationLayout:
        """How each agent's observation is laid out (own part, neighbour slots, masks)."""
        return self.sim.observation_layout

    @property
    def agents_can_leave(self) -> bool:
        """Whether agents can be lost mid-episode or absent from its start, as ``UAVClusterEnv.agents_can_leave``."""
        return self.config.losses > 0 or self.config.min_uavs > 0

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """
        Start an episode at the failure instant t0.

        :param seed: seeds the episode stream as ``gymnasium.Env.reset`` does; None continues it
        :param options: unused
        :return: observations and infos (``world_position``) of every agent
        """
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        # Same generators in the same places as UAVClusterEnv: equal seeds give equal episodes.
        self.sim.generators[0] = self.np_random
        if seed is not None:
            self.sim.disturbance_generators[0] = disturbance_stream(seed)
        obs = self.sim.reset()[0]
        present = self.sim.alive[0]  # all of them, unless the episode's number of UAVs is drawn (min_uavs)
        self.agents = [agent for agent, here in zip(self.possible_agents, present) if here]
        self._track = [self.sim.positions[0]]
        world = self.sim.world_positions()[0]
        infos = {agent: {"world_position": world[self._index[agent]]} for agent in self.agents}
        obs = obs[present]
        if self.render_mode == "human":
            self.render()
        return dict(zip(self.agents, obs)), infos

    def _joint_action(self, actions: dict[str, AgentAction]) -> np.ndarray:
        """The joint action of the core, (1, n) int or (1, n, 3) float, from one action per live agent."""
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict from agent id to action, got {type(actions).__name__}")
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self.agents]
        if missing or extra:
            raise ValueError(f"actions must have one entry per live agent; missing {missing}, not live {extra}")
        discrete = self.config.action_mode == "discrete"
        shape: tuple[int, ...] = () if discrete else (3,)
        per_agent = {agent: np.asarray(actions[agent]) for agent in self.agents}
        for agent, a in per_agent.items():
            if a.shape != shape:
                raise ValueError(f"action of {agent} must have shape {shape} ({self.config.action_mode} mode), got {a.shape}")
            if discrete and not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"action of {agent} must be an integer in [0, {N_DISCRETE_ACTIONS}), got {a!r}")
        # An agent that has left moves no more; the core ignores its (valid) placeholder action, 0.
        dtype = np.result_type(*per_agent.values()) if per_agent else np.int64
        joint = np.zeros((self.config.n_uavs, *shape), dtype=dtype)
        for agent, a in per_agent.items():
            joint[self._index[agent]] = a
        # Ranges, dtypes and NaN of the joint action are the core's to check.
        return joint[None]

    def step(
        self, actions: dict[str, AgentAction]
    ) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        """
        Move every UAV once.

        :param actions: one action per live agent
        :return: observations, rewards (local_i + global), terminations, truncations, infos per agent
        """
        if not self.agents:
            raise RuntimeError("the episode is over (or never started): call reset() before step()")
        result = self.sim.step(self._joint_action(actions))
        extras = step_extras(self.sim)[0]
        info = step_info(result, 0, extras)
        shared = {key: info[key] for key in (*_SHARED_INFO_KEYS, *_TERMINAL_INFO_KEYS) if key in info}
        local = info["local_rewards"]
        global_reward = info["global_reward"]
        alive = info["alive"]
        terminated = bool(result.terminated[0])
        truncated = bool(result.truncated[0])
        agents = self.agents
        rows = [self._index[agent] for agent in agents]
        obs = result.observations[0]
        observations = {agent: obs[i] for agent, i in zip(agents, rows)}
        # An agent lost in this step gets reward 0 and terminated=True, then leaves `agents`.
        rewards = {agent: float(local[i] + global_reward) if alive[i] else 0.0 for agent, i in zip(agents, rows)}
        infos = {
            agent: {
                "local_reward": float(local[i]),
                **shared,
                "exceeded": bool(info["exceeded"][i]),
                "collided": bool(info["collided"][i]),
                "alive": bool(alive[i]),
                "world_position": extras.world_positions[i],
                "world_velocity_command": extras.world_velocities[i],
                "distance_flown": float(extras.distance_flown[i]),
                "interference_db": float(extras.interference_db[i]),
            }
            for agent, i in zip(agents, rows)
        }
        terminations = {agent: terminated or not alive[i] for agent, i in zip(agents, rows)}
        truncations = {agent: truncated and bool(alive[i]) for agent, i in zip(agents, rows)}
        self._track.append(self.sim.positions[0])
        if terminated or truncated:
            self.agents = []
        else:
            self.agents = [agent for agent, i in zip(agents, rows) if alive[i]]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The joint observation of all agents flattened, (obs_dim n,) float32 (``state_space``)."""
        return self.sim.observations()[0].reshape(-1)

    @property
    def track(self) -> np.ndarray:
        """Positions of this episode so far in the cluster frame, metres, (steps + 1, n, 3)."""
        if not self._track:
            raise RuntimeError("no episode yet: call reset() first")
        return np.stack(self._track)

    def render(self) -> np.ndarray | None:
        """The 3D scene: an (H, W, 3) uint8 image for ``"rgb_array"``; drawn in a window for ``"human"``."""
        track = None if self.render_mode is None else self.track
        return self._viewer.render(self.sim.positions[0], self.config, track=track)

    def close(self) -> None:
        """Close the ``"human"`` window, if one is open."""
        self._viewer.close()


def parallel_env(render_mode: str | None = None, config: ClusterConfig | None = None, **kwargs: Any) -> UAVClusterParallelEnv:
    """
    The cluster as a PettingZoo ParallelEnv (see the module docstring).

    :param render_mode: None, ``"rgb_array"`` or ``"human"``
    :param config: a base config; keywords (every ClusterConfig field) override its fields
    """
    return UAVClusterParallelEnv(render_mode=render_mode, config=config, **kwargs)


def env(render_mode: str | None = None, config: ClusterConfig | None = None, **kwargs: Any) -> AECEnv[str, np.ndarray, Any]:
    """
    The cluster as a PettingZoo AEC env: :func:`parallel_env` through ``parallel_to_aec``, with
    ``AssertOutOfBoundsWrapper`` (discrete actions) and ``OrderEnforcingWrapper``. Continuous
    actions are not clipped: out of range, they raise as in the parallel form.

    :param render_mode: None, ``"rgb_array"`` or ``"human"``
    :param config: a base config; keywords (every ClusterConfig field) override its fields
    """
    par = parallel_env(render_mode=render_mode, config=config, **kwargs)
    aec: AECEnv[str, np.ndarray, Any] = parallel_to_aec(par)
    if par.config.action_mode == "discrete":
        aec = wrappers.AssertOutOfBoundsWrapper(aec)
    return wrappers.OrderEnforcingWrapper(aec)

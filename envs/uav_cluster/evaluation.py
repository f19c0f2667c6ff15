"""The one definition of the task's metrics, computed on many episodes at once."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any, NamedTuple, Protocol

import numpy as np

from uav_cluster.config import ClusterConfig, make_config
from uav_cluster.sim import ClusterSim


class Predictor(Protocol):
    """Anything with SB3's ``predict``: models, policies, scripted controllers."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]: ...


class PrivilegedController(ABC):
    """
    A controller that reads the simulator's full state: every position, alive flag and disturbance.

    :func:`evaluate_cluster` drives it through this hook instead of ``predict``: it calls
    :meth:`begin` with the simulator when the episodes it records start, then :meth:`act` once
    per step. A learned policy never sees the simulator: it has only ``predict(obs)``, and a
    privileged controller refuses ``predict``, so SB3's ``evaluate_policy``, callbacks and
    training cannot use one by mistake. A controller must not change the simulator it is shown.
    :class:`uav_cluster.planner.CentralPlanner` is one.
    """

    @abstractmethod
    def begin(self, sim: ClusterSim, indices: np.ndarray) -> None:
        """
        Recorded episodes have started.

        :param sim: the simulator, to read
        :param indices: the clusters whose recorded episodes start now; other clusters restart
            with throw-away episodes that are not scored, whose actions need only be valid
        """

    @abstractmethod
    def act(self, sim: ClusterSim) -> np.ndarray:
        """The actions of every cluster of ``sim`` for this step, in its action mode (:attr:`ClusterSim.action_shape`)."""

    def predict(self, *args: object, **kwargs: object) -> tuple[np.ndarray, Any]:
        """Refused: a privileged controller acts on the simulator's state, not on observations."""
        raise TypeError(
            f"{type(self).__name__} reads the simulator's full state and has no predict(obs); "
            "evaluate it with uav_cluster.evaluate_cluster"
        )


class ClusterEvaluation(NamedTuple):
    """Metrics of a set of test episodes (per-episode arrays have one entry per episode)."""

    n_episodes: int
    success_rate: float  # fraction of successful episodes (the task's success: target reached, or held at the horizon)
    mean_steps_to_connect: float  # mean first step at which the target was met, over successful episodes (Fig. 8)
    exceed_rate: float  # fraction of episodes in which some UAV tried to leave the state space
    mean_team_return: float  # mean undiscounted team return (global + sum of local rewards)
    std_team_return: float
    success: np.ndarray  # (episodes,) bool
    steps: np.ndarray  # (episodes,) int: episode lengths
    exceeded: np.ndarray  # (episodes,) bool
    team_return: np.ndarray  # (episodes,) float
    collision_rate: float = 0.0  # fraction of episodes in which two UAVs came closer than the separation
    mean_held_fraction: float = 0.0  # mean of held_fraction
    mean_distance_flown: float = 0.0  # mean of distance_flown, metres
    connect_steps: np.ndarray = np.zeros(0, dtype=np.int64)  # (episodes,) first step the target was met, -1 never
    held_fraction: np.ndarray = np.zeros(0)  # (episodes,) steps at the target from the first one on, over those steps
    distance_flown: np.ndarray = np.zeros(0)  # (episodes,) world-frame distance per UAV, metres
    collided: np.ndarray = np.zeros(0, dtype=bool)  # (episodes,)

    def __repr__(self) -> str:
        """The scalar metrics (:meth:`summary`); the per-episode arrays are named, not printed."""
        scalars = ", ".join(f"{key}={value:.4g}" for key, value in self.summary().items())
        arrays = ", ".join(name for name in self._fields if isinstance(getattr(self, name), np.ndarray))
        return f"ClusterEvaluation({scalars}; per episode: {arrays})"

    def summary(self) -> dict[str, float]:
        """The scalar metrics as a dict."""
        return {
            "n_episodes": self.n_episodes,
            "success_rate": self.success_rate,
            "mean_steps_to_connect": self.mean_steps_to_connect,
            "exceed_rate": self.exceed_rate,
            "mean_team_return": self.mean_team_return,
            "std_team_return": self.std_team_return,
            "collision_rate": self.collision_rate,
            "mean_held_fraction": self.mean_held_fraction,
            "mean_distance_flown": self.mean_distance_flown,
        }


def evaluate_cluster(
    policy: Predictor | PrivilegedController,
    n_episodes: int = 100,
    seed: int = 0,
    deterministic: bool = True,
    config: ClusterConfig | None = None,
    batch_size: int | None = None,
    **config_kwargs: Any,
) -> ClusterEvaluation:
    """
    Run ``n_episodes`` test episodes of a policy, all at once, and compute the task's metrics.

    The episodes are the paper's test environment (``boundary="fail"``) unless ``boundary`` is
    given. Episode k starts from seed ``seed + k``, so two policies evaluated with the same seed
    face the same initial placements (and the same jammers and losses). The policy is called as
    ``policy.predict(obs, state=..., episode_start=..., deterministic=...)`` with ``obs`` of
    shape (batch, n, obs_dim) and must return actions of shape (batch, n) or (batch, n, 3). A
    :class:`PrivilegedController` is shown the simulator instead (its ``begin`` and ``act``).

    Besides success and steps to connect: the fraction of steps held at the target from the first
    step it was met (0 where it never was), the world-frame distance each UAV flew (mean per UAV;
    informative for continuous actions only, as discrete moves always fly at v_max), and the
    collision rate.

    :param policy: a model, policy or controller with SB3's ``predict``, or a privileged controller
    :param n_episodes: number of episodes
    :param seed: seed of the first episode
    :param deterministic: passed to ``predict``
    :param config: a base config; ``config_kwargs`` override its fields
    :param batch_size: episodes stepped together (default: all)
    :param config_kwargs: ClusterConfig fields
    """
    if not (isinstance(n_episodes, int) and n_episodes >= 1):
        raise ValueError(f"n_episodes must be an int >= 1, got {n_episodes!r}")
    if batch_size is not None and not (isinstance(batch_size, int) and batch_size >= 1):
        raise ValueError(f"batch_size must be None or an int >= 1, got {batch_size!r}")
    if config is None and "boundary" not in config_kwargs:
        config_kwargs = {"boundary": "fail", **config_kwargs}
    cfg = make_config(config, **config_kwargs)
    batch = min(batch_size or n_episodes, n_episodes)

    success = np.zeros(n_episodes, dtype=bool)
    steps = np.zeros(n_episodes, dtype=np.int64)
    exceeded = np.zeros(n_episodes, dtype=bool)
    team_return = np.zeros(n_episodes)
    connect_steps = np.full(n_episodes, -1, dtype=np.int64)
    held_steps = np.zeros(n_episodes, dtype=np.int64)
    distance = np.zeros(n_episodes)
    collided = np.zeros(n_episodes, dtype=bool)
    for start in range(0, n_episodes, batch):
        count = min(batch, n_episodes - start)
        episodes = slice(start, start + count)
        sim = ClusterSim(cfg, count)
        obs = sim.reset(seed=seed + start)
        if isinstance(policy, PrivilegedController):
            policy.begin(sim, np.arange(count))
        running = np.ones(count, dtype=bool)  # episodes still being recorded
        episode_start = np.ones(count, dtype=bool)
        state = None
        ret = np.zeros(count)
        hit = np.zeros(count, dtype=bool)
        first = np.full(count, -1, dtype=np.int64)
        held = np.zeros(count, dtype=np.int64)
        flown = np.zeros(count)
        crash = np.zeros(count, dtype=bool)
        while running.any():
            if isinstance(policy, PrivilegedController):
                actions = policy.act(sim)
            else:
                actions, state = policy.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
            result = sim.step(np.asarray(actions).reshape(sim.action_shape))
            ret += np.where(running, result.global_reward + result.local_rewards.sum(axis=1), 0.0)
            hit |= running & result.exceeded.any(axis=1)
            crash |= running & result.collided.any(axis=1)
            flown += np.where(running, sim.distance_flown().sum(axis=1), 0.0)
            met = running & result.target_met & ~result.boundary_failure & ~result.collision_failure
            first = np.where(met & (first < 0), result.steps, first)
            held += met
            done = result.terminated | result.truncated
            finished = running & done
            success[episodes][finished] = result.success[finished]
            steps[episodes][finished] = result.steps[finished]
            running &= ~done
            obs = result.observations
            episode_start = done
            if done.any():
                # Finished clusters go on with throw-away episodes until the batch is complete.
                obs = sim.reset(indices=np.flatnonzero(done))
        team_return[episodes] = ret
        exceeded[episodes] = hit
        connect_steps[episodes] = first
        held_steps[episodes] = held
        distance[episodes] = flown / cfg.n_uavs
        collided[episodes] = crash

    n_success = int(success.sum())
    connected_for = steps - connect_steps + 1  # steps from the first at the target to the end, inclusive
    held_fraction = np.where(connect_steps > 0, held_steps / np.maximum(connected_for, 1), 0.0)
    return ClusterEvaluation(
        n_episodes=n_episodes,
        success_rate=float(success.mean()),
        mean_steps_to_connect=float(connect_steps[success].mean()) if n_success else math.nan,
        exceed_rate=float(exceeded.mean()),
        mean_team_return=float(team_return.mean()),
        std_team_return=float(team_return.std()),
        success=success,
        steps=steps,
        exceeded=exceeded,
        team_return=team_return,
        collision_rate=float(collided.mean()),
        mean_held_fraction=float(held_fraction.mean()),
        mean_distance_flown=float(distance.mean()),
        connect_steps=connect_steps,
        held_fraction=held_fraction,
        distance_flown=distance,
        collided=collided,
    )


def rollout_track(policy: Predictor, seed: int, **config_kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
    """
    One test-env episode (``boundary="fail"``) of a joint-view policy, for pictures like the paper's Fig. 7.

    :param policy: anything with SB3's ``predict``, acting deterministically
    :param seed: the episode's seed (``evaluate_cluster``'s episode k is seed + k)
    :param config_kwargs: ClusterConfig fields (``boundary`` is always ``"fail"``)
    :return: the track in the cluster frame, metres, (steps + 1, n, 3), and the last step's info
    """
    scene = rollout_scene(policy, seed, **config_kwargs)
    return scene.track, scene.info


class EpisodeScene(NamedTuple):
    """One test episode as :func:`rollout_scene` records it, for :func:`uav_cluster.render.plot_tracks`."""

    track: np.ndarray  # (T, n, 3) positions in the cluster frame, metres (T = steps + 1)
    alive: np.ndarray  # (T, n) bool: which UAVs are in the cluster
    jammer: np.ndarray | None  # (T, 3) the jammer in the cluster frame, metres; None without one
    links: np.ndarray | None  # (n, n) bool: the links up at the end (ClusterSim.links; None where it has none)
    info: dict[str, Any]  # the last step's info


def rollout_scene(policy: Predictor, seed: int, **config_kwargs: Any) -> EpisodeScene:
    """
    One test-env episode (``boundary="fail"``) of a joint-view policy, with what a picture of it needs: the track,
    which UAVs are in the cluster at each step, where the jammer is, and the links up at the end.

    :param policy: anything with SB3's ``predict``, acting deterministically
    :param seed: the episode's seed
    :param config_kwargs: ClusterConfig fields (``boundary`` is always ``"fail"``)
    """
    from uav_cluster.gym_env import UAVClusterEnv
    from uav_cluster.scenario import Jammer

    env = UAVClusterEnv(**{**config_kwargs, "boundary": "fail"})
    obs, info = env.reset(seed=seed)
    alive = [np.asarray(info["alive"], dtype=bool)]
    done = False
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        alive.append(np.asarray(info["alive"], dtype=bool))
        done = terminated or truncated
    jammers = [d for d in env.sim.scenario.disturbances if isinstance(d, Jammer)]
    track = env.track
    jammer = None
    if jammers:
        jammer = np.stack([jammers[0].positions(np.array([t]))[0] for t in range(len(track))])
    links = env.sim.links
    return EpisodeScene(track, np.stack(alive), jammer, None if links is None else links[0], info)

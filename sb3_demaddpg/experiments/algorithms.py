"""The algorithms the experiment runner knows by name, and how it trains, saves, loads and evaluates each.

- ``"demaddpg"``: :class:`~sb3_demaddpg.DEMADDPG` on :func:`~sb3_demaddpg.make_cluster_vec_env`, evaluated as is;
- ``"maddpg"``: :class:`~sb3_demaddpg.MADDPG`, the same way;
- ``"ppo"``: independent PPO with parameter sharing: SB3 PPO, one network for every UAV, on SuperSuit's
  ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` over ``uav_cluster.parallel_env``, evaluated through
  :class:`SharedPolicyAdapter`;
- ``"fly_to_navigator"``, ``"random"``: the scripted :class:`~uav_cluster.FlyToNavigator` and
  :class:`~uav_cluster.RandomController`, no training, evaluated once.

A budget is in env steps (one step moves every UAV of one cluster once): the SB3 ``num_timesteps`` of the joint
algorithms, ``num_timesteps / n_uavs`` of PPO, whose SB3 env has one entry per UAV. :func:`register_algorithm` adds
another adapter.

On a PettingZoo env (a run with an ``env_id``, :mod:`~sb3_demaddpg.experiments.team_runs`) the joint algorithms
train on ``make_vec_env(env_id)``, shared PPO on :func:`~sb3_demaddpg.experiments.team_runs.shared_team_vec_env`
(one entry per agent), and ``"random"`` moves uniformly; ``"fly_to_navigator"`` knows only the UAV cluster.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

from sb3_demaddpg.cluster.shared import SharedPolicyAdapter, make_shared_ppo_env
from sb3_demaddpg.cluster.vec_env import make_cluster_vec_env
from sb3_demaddpg.common.off_policy import MultiAgentKwargs
from sb3_demaddpg.demaddpg import DEMADDPG
from sb3_demaddpg.experiments.configs import build_hyperparams
from sb3_demaddpg.maddpg import MADDPG
from sb3_demaddpg.pettingzoo.shared import SharedTeamPolicy, TeamEnvFacts, shared_team_vec_env
from uav_cluster import FlyToNavigator, RandomController
from uav_cluster.config import make_config
from uav_cluster.evaluation import Predictor
from uav_cluster.gym_env import action_space

# Keywords a run sets itself, never a hyperparameter
_RESERVED = frozenset({"policy", "env", "seed", "_init_setup_model"})


class EpisodeRecord(NamedTuple):
    """One finished training episode."""

    env: int  # index of the cluster in the training VecEnv
    length: int  # steps
    team_return: float  # global + sum of local rewards (the paper's "total reward")
    success: bool  # target reached without a boundary failure


class EpisodeTracker(ABC):
    """Turns the ``infos`` / ``dones`` of each training step into finished-episode records."""

    @abstractmethod
    def update(self, infos: list[dict[str, Any]], dones: np.ndarray, rewards: np.ndarray) -> list[EpisodeRecord]:
        """
        The episodes that ended in this step.

        :param infos: the step's infos, one per SB3 env
        :param dones: the step's dones, one per SB3 env
        :param rewards: the step's rewards, one per SB3 env
        """


class MonitorEpisodeTracker(EpisodeTracker):
    """Episodes from Monitor-style ``info["episode"]`` (one SB3 env per cluster, team reward as the reward)."""

    def update(self, infos: list[dict[str, Any]], dones: np.ndarray, rewards: np.ndarray) -> list[EpisodeRecord]:
        records = []
        for i in np.flatnonzero(dones):
            episode = infos[i].get("episode")
            if episode is None:
                raise RuntimeError("the training env must give Monitor's info['episode'] at the end of an episode")
            records.append(EpisodeRecord(int(i), int(episode["l"]), float(episode["r"]), bool(infos[i].get("is_success"))))
        return records


class PerAgentEpisodeTracker(EpisodeTracker):
    """
    Episodes of a per-agent SB3 env (SuperSuit's: ``n_uavs`` consecutive entries per cluster), with the team return
    summed from the agents' ``local_reward`` and the shared ``global_reward``.

    :param n_envs: clusters
    :param n_uavs: agents per cluster
    """

    def __init__(self, n_envs: int, n_uavs: int) -> None:
        self.n_envs, self.n_uavs = n_envs, n_uavs
        self._returns = np.zeros(n_envs)
        self._lengths = np.zeros(n_envs, dtype=np.int64)

    def update(self, infos: list[dict[str, Any]], dones: np.ndarray, rewards: np.ndarray) -> list[EpisodeRecord]:
        n = self.n_uavs
        # A lost UAV (SuperSuit's black_death_v3) has an empty info: its local reward is 0, and the cluster's global
        # reward and success are read from a UAV still in the episode
        local = np.array([info.get("local_reward", 0.0) for info in infos]).reshape(self.n_envs, n)
        shared = [
            next((info for info in infos[c * n : (c + 1) * n] if "global_reward" in info), {}) for c in range(self.n_envs)
        ]
        global_reward = np.array([info.get("global_reward", 0.0) for info in shared])
        self._returns += global_reward + local.sum(axis=1)
        self._lengths += 1
        records = []
        for c in np.flatnonzero(np.asarray(dones).reshape(self.n_envs, n)[:, 0]):
            success = bool(shared[c].get("is_success"))
            records.append(EpisodeRecord(int(c), int(self._lengths[c]), float(self._returns[c]), success))
            self._returns[c], self._lengths[c] = 0.0, 0
        return records


class TeamEpisodeTracker(EpisodeTracker):
    """
    Episodes of a PettingZoo env, with the return summed over every learning agent's rewards: from
    ``info["agent_rewards"]`` of the joint view (one SB3 env per copy), or from the rewards of a per-agent SB3 env
    (SuperSuit's: ``n_agents`` consecutive entries per copy).

    :param n_envs: copies of the env
    :param n_agents: agents per copy
    :param per_agent: whether the SB3 env has one entry per agent
    """

    def __init__(self, n_envs: int, n_agents: int, per_agent: bool) -> None:
        self.n_envs, self.n_agents, self.per_agent = n_envs, n_agents, per_agent
        self._returns = np.zeros(n_envs)
        self._lengths = np.zeros(n_envs, dtype=np.int64)

    def update(self, infos: list[dict[str, Any]], dones: np.ndarray, rewards: np.ndarray) -> list[EpisodeRecord]:
        if self.per_agent:
            self._returns += np.asarray(rewards, dtype=np.float64).reshape(self.n_envs, self.n_agents).sum(axis=1)
            ended = np.asarray(dones).reshape(self.n_envs, self.n_agents)[:, 0]
        else:
            self._returns += [float(np.sum(info["agent_rewards"])) for info in infos]
            ended = np.asarray(dones)
        self._lengths += 1
        records = []
        for c in np.flatnonzero(ended):
            records.append(EpisodeRecord(int(c), int(self._lengths[c]), float(self._returns[c]), False))
            self._returns[c], self._lengths[c] = 0.0, 0
        return records


class AlgorithmAdapter(ABC):
    """How the runner builds, trains, saves, loads and evaluates one algorithm (see the module docstring)."""

    name: ClassVar[str]
    display_name: ClassVar[str]  # in figures and tables
    trains: ClassVar[bool] = True
    has_replay_buffer: ClassVar[bool] = False
    plays_pettingzoo: ClassVar[bool] = False  # whether it runs on a PettingZoo env (a run with an env_id)
    default_n_envs: ClassVar[int] = 16
    default_hyperparams: ClassVar[Mapping[str, Any]] = {}

    @abstractmethod
    def check_hyperparams(self, hyperparams: Mapping[str, Any]) -> None:
        """
        A ``ValueError`` naming the first keyword the algorithm does not take.

        :param hyperparams: constructor keywords
        """

    def make_env(self, n_envs: int, seed: int, env_kwargs: Mapping[str, Any]) -> VecEnv:
        """
        The training env.

        :param n_envs: clusters
        :param seed: cluster i starts from seed ``seed + i``
        :param env_kwargs: ClusterConfig fields
        """
        raise NotImplementedError(f"{self.name} does not train")

    def make_team_env(self, env_id: str, n_envs: int, seed: int, env_kwargs: Mapping[str, Any]) -> VecEnv:
        """
        The training env on a PettingZoo id.

        :param env_id: the id
        :param n_envs: copies of the env
        :param seed: copy i starts from seed ``seed + i``
        :param env_kwargs: the id's keywords
        """
        raise NotImplementedError(f"{self.name} does not train on PettingZoo envs")

    def team_predictor(self, model: BaseAlgorithm, facts: TeamEnvFacts) -> Any:
        """
        The model as a policy of the joint view of a PettingZoo id, for ``evaluate_teams``.

        :param model: the model
        :param facts: the joint view's agents
        """
        return model

    def team_episode_tracker(self, n_envs: int, n_agents: int) -> EpisodeTracker:
        """
        The training-episode tracker of this algorithm's env on a PettingZoo id.

        :param n_envs: copies of the env
        :param n_agents: agents per copy
        """
        return TeamEpisodeTracker(n_envs, n_agents, per_agent=False)

    def make_model(self, env: VecEnv, hyperparams: Mapping[str, Any], seed: int) -> BaseAlgorithm:
        """
        A new model.

        :param env: the training env
        :param hyperparams: the run's JSON hyperparameters (converted by :func:`build_hyperparams`)
        :param seed: the model's seed
        """
        raise NotImplementedError(f"{self.name} does not train")

    def load_model(self, path: Path, env: VecEnv | None, hyperparams: Mapping[str, Any]) -> BaseAlgorithm:
        """
        A saved model, attached to ``env``.

        :param path: the ``.zip``
        :param env: the training env (None: for prediction only)
        :param hyperparams: the run's JSON hyperparameters (for the device)
        """
        raise NotImplementedError(f"{self.name} does not train")

    def sb3_timesteps(self, env_steps: int, n_uavs: int) -> int:
        """
        SB3 ``total_timesteps`` for ``env_steps`` env steps.

        :param env_steps: env steps
        :param n_uavs: UAVs per cluster
        """
        return env_steps

    def env_steps(self, model: BaseAlgorithm, n_uavs: int) -> int:
        """
        Env steps trained so far.

        :param model: the model
        :param n_uavs: UAVs per cluster
        """
        return int(model.num_timesteps)

    def predictor(self, model: BaseAlgorithm, n_uavs: int) -> Predictor:
        """
        The model as a joint-view policy for ``evaluate_cluster``.

        :param model: the model
        :param n_uavs: UAVs per cluster
        """
        return model  # type: ignore[return-value]

    def episode_tracker(self, n_envs: int, n_uavs: int) -> EpisodeTracker:
        """
        The training-episode tracker of this algorithm's env.

        :param n_envs: clusters
        :param n_uavs: UAVs per cluster
        """
        return MonitorEpisodeTracker()

    def scripted_policy(self, env_kwargs: Mapping[str, Any], seed: int) -> Predictor:
        """
        The policy of an algorithm that does not train.

        :param env_kwargs: ClusterConfig fields
        :param seed: the run's seed
        """
        raise NotImplementedError(f"{self.name} trains; it has no scripted policy")


class SB3Adapter(AlgorithmAdapter):
    """An SB3 algorithm class with ``"MlpPolicy"``; hyperparameters are its constructor keywords."""

    algorithm_class: ClassVar[type[BaseAlgorithm]]
    extra_keywords: ClassVar[frozenset[str]] = frozenset()

    def keywords(self) -> frozenset[str]:
        """The hyperparameters the algorithm takes."""
        parameters = inspect.signature(self.algorithm_class.__init__).parameters
        named = {p.name for p in parameters.values() if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)}
        return frozenset((named | self.extra_keywords) - _RESERVED - {"self"})

    def check_hyperparams(self, hyperparams: Mapping[str, Any]) -> None:
        allowed = self.keywords()
        for key in hyperparams:
            if key in _RESERVED:
                raise ValueError(f"hyperparameter {key!r} is set by the runner (the run's own {key}), not by a config")
            if key not in allowed:
                raise ValueError(f"{self.algorithm_class.__name__} has no hyperparameter {key!r}; it takes {sorted(allowed)}")

    def make_model(self, env: VecEnv, hyperparams: Mapping[str, Any], seed: int) -> BaseAlgorithm:
        kwargs = build_hyperparams({**self.default_hyperparams, **hyperparams})
        return self.algorithm_class("MlpPolicy", env, seed=seed, **kwargs)

    def load_model(self, path: Path, env: VecEnv | None, hyperparams: Mapping[str, Any]) -> BaseAlgorithm:
        device = hyperparams.get("device", "auto")
        return self.algorithm_class.load(path, env=env, device=device)


class JointAdapter(SB3Adapter):
    """A multi-agent off-policy algorithm of this package on the joint view (:class:`~sb3_demaddpg.ClusterVecEnv`)."""

    has_replay_buffer = True
    plays_pettingzoo = True
    extra_keywords = MultiAgentKwargs.__required_keys__ | MultiAgentKwargs.__optional_keys__

    def make_env(self, n_envs: int, seed: int, env_kwargs: Mapping[str, Any]) -> VecEnv:
        return make_cluster_vec_env(n_envs, seed=seed, **env_kwargs)

    def make_team_env(self, env_id: str, n_envs: int, seed: int, env_kwargs: Mapping[str, Any]) -> VecEnv:
        return make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=dict(env_kwargs))


class DEMADDPGAdapter(JointAdapter):
    """:class:`~sb3_demaddpg.DEMADDPG` with its defaults."""

    name = "demaddpg"
    display_name = "DE-MADDPG"
    algorithm_class = DEMADDPG


class MADDPGAdapter(JointAdapter):
    """:class:`~sb3_demaddpg.MADDPG` with its defaults."""

    name = "maddpg"
    display_name = "MADDPG"
    algorithm_class = MADDPG


class SharedPPOAdapter(SB3Adapter):
    """
    Independent PPO with parameter sharing: SB3 PPO on every UAV's own observation and reward (its local reward plus
    the global reward), one network for all UAVs. Its defaults (over SB3's) collect 256 steps of every UAV of 8
    clusters per update (2,048 env steps) and keep a small entropy bonus.
    """

    name = "ppo"
    display_name = "shared PPO"
    algorithm_class = PPO
    default_n_envs = 8
    default_hyperparams: ClassVar[Mapping[str, Any]] = {"n_steps": 256, "batch_size": 1024, "ent_coef": 0.01}

    plays_pettingzoo = True

    def make_env(self, n_envs: int, seed: int, env_kwargs: Mapping[str, Any]) -> VecEnv:
        return make_shared_ppo_env(n_envs, seed, **env_kwargs)

    def make_team_env(self, env_id: str, n_envs: int, seed: int, env_kwargs: Mapping[str, Any]) -> VecEnv:
        return shared_team_vec_env(env_id, n_envs, seed, env_kwargs)

    def team_predictor(self, model: BaseAlgorithm, facts: TeamEnvFacts) -> Any:
        return SharedTeamPolicy(model, facts)

    def team_episode_tracker(self, n_envs: int, n_agents: int) -> EpisodeTracker:
        return TeamEpisodeTracker(n_envs, n_agents, per_agent=True)

    def sb3_timesteps(self, env_steps: int, n_uavs: int) -> int:
        return env_steps * n_uavs

    def env_steps(self, model: BaseAlgorithm, n_uavs: int) -> int:
        return int(model.num_timesteps) // n_uavs

    def predictor(self, model: BaseAlgorithm, n_uavs: int) -> Predictor:
        return SharedPolicyAdapter(model, n_uavs)

    def episode_tracker(self, n_envs: int, n_uavs: int) -> EpisodeTracker:
        return PerAgentEpisodeTracker(n_envs, n_uavs)


class ScriptedAdapter(AlgorithmAdapter):
    """A scripted controller: evaluated once (at 0 steps), no training, no hyperparameters."""

    trains = False
    default_n_envs = 1
    controller: ClassVar[Callable[[spaces.Space, int], Predictor]]

    def check_hyperparams(self, hyperparams: Mapping[str, Any]) -> None:
        if hyperparams:
            raise ValueError(f"{self.name} is scripted and takes no hyperparameters, got {sorted(hyperparams)}")

    def scripted_policy(self, env_kwargs: Mapping[str, Any], seed: int) -> Predictor:
        return type(self).controller(action_space(make_config(**env_kwargs)), seed)


def _fly_to_navigator(space: spaces.Space, seed: int) -> Predictor:
    return FlyToNavigator(space)


def _random(space: spaces.Space, seed: int) -> Predictor:
    return RandomController(space, seed=seed)


class FlyToNavigatorAdapter(ScriptedAdapter):
    """:class:`~uav_cluster.FlyToNavigator`: every UAV flies straight at the navigator."""

    name = "fly_to_navigator"
    display_name = "FlyToNavigator"
    controller = _fly_to_navigator


class RandomAdapter(ScriptedAdapter):
    """:class:`~uav_cluster.RandomController` seeded with the run's seed; on a PettingZoo env, uniform joint moves."""

    plays_pettingzoo = True

    name = "random"
    display_name = "random"
    controller = _random


ALGORITHMS: dict[str, AlgorithmAdapter] = {}
"""The algorithms by name."""


def register_algorithm(adapter: AlgorithmAdapter, overwrite: bool = False) -> None:
    """
    Make an algorithm known to the runner under ``adapter.name``.

    :param adapter: the adapter
    :param overwrite: replace an adapter of the same name instead of raising
    """
    if not isinstance(adapter, AlgorithmAdapter):
        raise TypeError(f"adapter must be an AlgorithmAdapter, got {type(adapter).__name__}")
    if not (isinstance(adapter.name, str) and adapter.name.replace("_", "").isalnum() and adapter.name.islower()):
        raise ValueError(f"an algorithm name must be lower-case letters, digits and '_', got {adapter.name!r}")
    if adapter.name in ALGORITHMS and not overwrite:
        raise ValueError(f"algorithm {adapter.name!r} is already registered (pass overwrite=True to replace it)")
    ALGORITHMS[adapter.name] = adapter


def joint_algorithms() -> dict[str, type[BaseAlgorithm]]:
    """The registered algorithms of this package on the joint view, name -> class: what the zoo adds to rl-zoo3."""
    return {name: adapter.algorithm_class for name, adapter in ALGORITHMS.items() if isinstance(adapter, JointAdapter)}


def get_algorithm(name: str) -> AlgorithmAdapter:
    """
    The adapter registered as ``name``.

    :param name: e.g. ``"demaddpg"``
    """
    try:
        return ALGORITHMS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown algorithm {name!r}; known: {sorted(ALGORITHMS)}") from None


for _adapter in (DEMADDPGAdapter(), MADDPGAdapter(), SharedPPOAdapter(), FlyToNavigatorAdapter(), RandomAdapter()):
    register_algorithm(_adapter)

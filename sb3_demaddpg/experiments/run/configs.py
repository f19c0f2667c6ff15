"""Hyperparameter sources of the experiments: the zoo YAML files, the paper's Table 2, and ``key=value`` overrides.

A run's settings are plain JSON values (so that they can be written to the run folder and compared on restart);
strings that stand for Python objects (``policy_kwargs: "dict(net_arch=[64, 64])"``, ``learning_rate: "lin_1e-3"``)
are kept as strings and turned into objects only when the model is built (:func:`build_hyperparams`), as rl-zoo does.
"""

from __future__ import annotations

import ast
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.utils import LinearSchedule
from torch import nn

from uav_cluster.config import ClusterConfig

ZOO_ENV_ID = "UAVCluster-v0"
"""The entry of ``zoo_configs/<algo>.yml`` whose hyperparameters the experiments use."""

PAPER_TABLE2: dict[str, Any] = {
    "gamma": 0.99,
    "tau": 0.1,
    "batch_size": 1024,
    "buffer_size": 200_000,
    "learning_rate": 1e-3,
    "critic_learning_rate": 1e-3,
}
"""The paper's Table 2 (gamma, tau, batch size, experience pool, actor and critic learning rates), over the defaults."""

ENV_FIELDS = frozenset(ClusterConfig.__dataclass_fields__)
"""Keys of a flat config that are environment keywords (every :class:`~uav_cluster.config.ClusterConfig` field)."""

# zoo keys that configure rl-zoo's own machinery, not the algorithm; the runner does not implement them
_ZOO_UNSUPPORTED = ("env_wrapper", "vec_env_wrapper", "frame_stack", "callback", "noise_type", "noise_std", "monitor_kwargs")
_SCHEDULE_KEYS = ("learning_rate", "critic_learning_rate", "clip_range", "clip_range_vf")
_EVAL_KEYS = ("policy_kwargs", "replay_buffer_kwargs", "action_noise")
_EVAL_NAMESPACE: dict[str, Any] = {
    "__builtins__": {},
    "dict": dict,
    "nn": nn,
    "th": th,
    "np": np,
    "NormalActionNoise": NormalActionNoise,
    "OrnsteinUhlenbeckActionNoise": OrnsteinUhlenbeckActionNoise,
}
# the one training env class the runner builds for the joint-view algorithms (rl-zoo key vec_env_class)
_VEC_ENV_CLASSES = (
    "sb3_demaddpg.ClusterVecEnv",
    "sb3_demaddpg.cluster.ClusterVecEnv",
    "sb3_demaddpg.cluster.vec_env.ClusterVecEnv",
)


@dataclass(frozen=True)
class Settings:
    """
    The settings of one variant of an algorithm, as a run needs them.

    :param hyperparams: keyword arguments of the algorithm's constructor (JSON values)
    :param env_kwargs: ClusterConfig fields of the training env (the test env adds ``boundary="fail"``)
    :param n_envs: clusters trained in parallel; None: the algorithm's default
    :param source: where they came from, in words (e.g. ``"zoo_configs/demaddpg.yml [UAVCluster-v0]"``)
    """

    hyperparams: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int | None = None
    source: str = "defaults"

    def updated(self, overrides: Mapping[str, Any], source: str | None = None) -> Settings:
        """
        A copy with a flat ``{key: value}`` mapping applied (see :func:`split_config`).

        :param overrides: hyperparameters, ClusterConfig fields and ``n_envs``
        :param source: the new ``source`` (default: unchanged)
        """
        hyperparams, env_kwargs, n_envs = split_config(overrides)
        return Settings(
            hyperparams={**self.hyperparams, **hyperparams},
            env_kwargs={**self.env_kwargs, **env_kwargs},
            n_envs=self.n_envs if n_envs is None else n_envs,
            source=self.source if source is None else source,
        )


def split_config(config: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any], int | None]:
    """
    Split a flat config into (hyperparameters, env keywords, n_envs).

    Keys that are ClusterConfig fields go to the env, ``n_envs`` is the number of clusters, every other key is a
    hyperparameter; ``env_kwargs`` may also hold a dict of env keywords.

    :param config: a flat mapping such as ``{"gamma": 0.95, "n_uavs": 10, "n_envs": 16}``
    :return: hyperparameters, env keywords, n_envs (None if absent)
    """
    if not isinstance(config, Mapping):
        raise TypeError(f"config must be a mapping, got {type(config).__name__}")
    hyperparams: dict[str, Any] = {}
    env_kwargs: dict[str, Any] = {}
    n_envs: int | None = None
    for key, value in config.items():
        if not isinstance(key, str):
            raise TypeError(f"config keys must be strings, got {key!r}")
        if key == "n_envs":
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"n_envs must be an int >= 1, got {value!r}")
            n_envs = value
        elif key == "env_kwargs":
            if not isinstance(value, Mapping):
                raise TypeError(f"env_kwargs must be a mapping of ClusterConfig fields, got {value!r}")
            unknown = set(value) - ENV_FIELDS
            if unknown:
                raise ValueError(f"env_kwargs has unknown ClusterConfig field(s) {sorted(unknown)}")
            env_kwargs.update(value)
        elif key in ENV_FIELDS:
            env_kwargs[key] = value
        else:
            hyperparams[key] = value
    return hyperparams, env_kwargs, n_envs


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """
    ``["gamma=0.95", "policy_kwargs=dict(net_arch=[64, 64])", "n_uavs=10"]`` as a dict.

    A value is read as a Python literal (``1e-3``, ``True``, ``[1, "step"]``, ``None``; also ``true``/``false``/
    ``null``) where it is one, else kept as a string.

    :param items: ``key=value`` strings
    """
    words = {"true": True, "false": False, "null": None, "none": None}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise ValueError(f"an override must read key=value with a Python name as key, got {item!r}")
        raw = raw.strip()
        value: Any
        if raw.lower() in words:
            value = words[raw.lower()]
        else:
            try:
                value = ast.literal_eval(raw)
            except (ValueError, SyntaxError):
                value = raw
        if isinstance(value, tuple):
            value = list(value)
        out[key] = value
    return out


def read_zoo_settings(algo: str, zoo_dir: str | Path = "zoo_configs", env_id: str = ZOO_ENV_ID) -> Settings | None:
    """
    The ``env_id`` entry of ``<zoo_dir>/<algo>.yml`` (rl-zoo's format) as run settings, or None if there is none.

    ``n_envs`` and ``env_kwargs`` are taken, ``n_timesteps`` is ignored (a run has its own budget), ``policy`` must be
    ``MlpPolicy``, ``normalize`` must be off, ``vec_env_class`` may only name ``sb3_demaddpg.ClusterVecEnv`` (the
    runner's training env); rl-zoo-only keys (wrappers, callbacks, ``noise_type``) raise a ``ValueError``, since
    the runner does not implement them.

    :param algo: the algorithm's name (the file's stem), e.g. ``"demaddpg"``
    :param zoo_dir: the folder of the YAML files
    :param env_id: the entry to read
    """
    path = Path(zoo_dir) / f"{algo}.yml"
    if not path.is_file():
        return None
    try:
        import yaml
    except ImportError as error:  # pragma: no cover - PyYAML comes with the zoo extra
        raise ImportError(f"reading {path} needs PyYAML: pip install 'sb3-demaddpg[zoo]'") from error
    with path.open() as file:
        content = yaml.safe_load(file) or {}
    if not isinstance(content, dict):
        raise ValueError(f"{path} must hold a mapping from env id to hyperparameters, got {type(content).__name__}")
    if env_id not in content:
        return None
    entry = dict(content[env_id] or {})
    entry.pop("n_timesteps", None)
    policy = entry.pop("policy", "MlpPolicy")
    if policy != "MlpPolicy":
        raise ValueError(f"{path} [{env_id}]: policy must be 'MlpPolicy', got {policy!r}")
    vec_env_class = entry.pop("vec_env_class", _VEC_ENV_CLASSES[0])
    if vec_env_class not in _VEC_ENV_CLASSES:
        raise ValueError(f"{path} [{env_id}]: vec_env_class must be sb3_demaddpg.ClusterVecEnv, got {vec_env_class!r}")
    if entry.pop("normalize", False):
        raise ValueError(f"{path} [{env_id}]: normalize is not supported by the experiment runner")
    unsupported = sorted(set(entry) & set(_ZOO_UNSUPPORTED))
    if unsupported:
        raise ValueError(f"{path} [{env_id}]: rl-zoo keys {unsupported} are not supported by the experiment runner")
    return Settings(source=f"{path} [{env_id}]").updated(entry)


def paper_settings(base: Settings | None = None) -> Settings:
    """
    The paper's Table 2 (:data:`PAPER_TABLE2`) over ``base`` (default: the algorithm's defaults).

    :param base: the settings that Table 2 overrides
    """
    base = base or Settings()
    return base.updated(PAPER_TABLE2, source=f"paper Table 2 over {base.source}")


def check_json(name: str, value: Any) -> Any:
    """
    ``value`` as plain JSON values (tuples become lists); a ``ValueError`` naming ``name`` if it is not JSON.

    :param name: what the value is, for the message
    :param value: the value
    """
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{name} must hold JSON values (numbers, strings, lists, dicts; write Python objects as rl-zoo strings, "
            f"e.g. policy_kwargs='dict(net_arch=[64, 64])'), got {value!r}: {error}"
        ) from None


def parse_schedule(key: str, value: float | str) -> Any:
    """
    A learning rate or clip range as rl-zoo writes it: a number as is, ``"lin_<x>"`` a linear schedule from x to 0.
    The one parser of schedules, for the runner and the zoo (``critic_learning_rate``).

    :param key: the hyperparameter, for the message
    :param value: a number or ``"lin_<x>"`` with x > 0
    """
    if not isinstance(value, str):
        return value
    kind, _, initial = value.partition("_")
    try:
        start = float(initial)
    except ValueError:
        start = float("nan")
    if kind != "lin" or not start > 0:
        raise ValueError(f"{key} must be a number or 'lin_<initial value>', got {value!r}")
    return LinearSchedule(start, 0.0, 1.0)


def eval_config_string(key: str, value: Any) -> Any:
    """
    A ``policy_kwargs`` / ``replay_buffer_kwargs`` / ``action_noise`` string of a config, evaluated (names: ``dict``,
    ``nn``, ``th``, ``np``, ``NormalActionNoise``, ``OrnsteinUhlenbeckActionNoise``; no builtins); anything else as is.
    The one evaluator of config strings, for the runner and the zoo.

    :param key: the hyperparameter, for the message
    :param value: its value
    """
    if not isinstance(value, str):
        return value
    try:
        return eval(value, dict(_EVAL_NAMESPACE))
    except Exception as error:
        raise ValueError(f"{key} {value!r} could not be evaluated: {error}") from None


def build_hyperparams(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """
    The constructor keywords of a run's JSON hyperparameters, converted as rl-zoo converts them
    (:func:`parse_schedule`, :func:`eval_config_string`); a list ``train_freq`` becomes a tuple.

    :param hyperparams: the hyperparameters as stored in the run folder
    """
    out = dict(hyperparams)
    for key in _SCHEDULE_KEYS:
        if key in out:
            out[key] = parse_schedule(key, out[key])
    for key in _EVAL_KEYS:
        if key in out:
            out[key] = eval_config_string(key, out[key])
    if isinstance(out.get("train_freq"), list):
        out["train_freq"] = tuple(out["train_freq"])
    return out

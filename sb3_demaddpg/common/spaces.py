"""The joint view's spaces: the contract checks, each agent's real sizes, padding masks and action widths."""

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces


def action_dim_per_agent(action_space: spaces.Space) -> int:
    """
    Width of one agent's action row in the buffer: the largest k (one-hot, padded with zeros for agents with fewer
    moves) for ``MultiDiscrete(nvec)``, act_dim for a Box.
    """
    if isinstance(action_space, spaces.MultiDiscrete):
        return int(np.max(action_space.nvec))
    if isinstance(action_space, spaces.Box):
        return int(action_space.shape[-1])
    raise ValueError(f"Unsupported action space {action_space}")


def check_joint_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """
    Check the joint-view contract; ``ValueError`` saying what is expected otherwise.

    :param observation_space: must be ``Box(shape=(n_agents, obs_dim))``
    :param action_space: must be ``MultiDiscrete(nvec)`` with ``n_agents`` entries (agent i has ``nvec[i] >= 2``
        moves) or ``Box(shape=(n_agents, act_dim))``, bounded
    """
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 2:
        raise ValueError(
            f"observation_space must be the joint view Box(shape=(n_agents, obs_dim)) (row i = agent i's observation), "
            f"got {observation_space}"
        )
    n_agents = observation_space.shape[0]
    expected = f"MultiDiscrete(nvec) with {n_agents} entries or Box(shape=({n_agents}, act_dim))"
    if isinstance(action_space, spaces.MultiDiscrete):
        nvec = np.asarray(action_space.nvec)
        if nvec.shape != (n_agents,) or np.any(nvec < 2):
            raise ValueError(f"action_space must be {expected}, every agent with k >= 2 moves, got {action_space}")
        if np.any(np.asarray(action_space.start) != 0):
            raise ValueError(f"action_space MultiDiscrete must start at 0, got {action_space}")
    elif isinstance(action_space, spaces.Box):
        if len(action_space.shape) != 2 or action_space.shape[0] != n_agents:
            raise ValueError(f"action_space must be {expected}, got {action_space}")
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError(f"action_space Box must be bounded, got {action_space}")
    else:
        raise ValueError(f"action_space must be {expected}, got {action_space}")


def agent_dims(
    observation_space: spaces.Box,
    action_space: spaces.Space,
    observation_dims: list[int] | None,
    action_dims: list[int] | None,
) -> tuple[tuple[int, ...] | None, tuple[int, ...] | None]:
    """
    Each agent's real observation and action sizes in a padded joint view, checked; ``ValueError`` naming the argument.

    :param observation_space: The joint ``Box(n_agents, obs_dim)``
    :param action_space: The joint ``MultiDiscrete(nvec)`` or ``Box(n_agents, act_dim)``
    :param observation_dims: One int in [1, obs_dim] per agent, or None
    :param action_dims: Box: one int in [1, act_dim] per agent, or None. MultiDiscrete: None or ``nvec``
    :return: ``(observation_dims, action_dims)`` as tuples, None where every agent uses the whole row (discrete:
        the action sizes are ``nvec`` whenever they differ)
    """
    n_agents, obs_dim = int(observation_space.shape[0]), int(observation_space.shape[1])
    width = action_dim_per_agent(action_space)

    def check(name: str, dims: Any, largest: int) -> tuple[int, ...] | None:
        if dims is None:
            return None
        values = list(dims)
        if len(values) != n_agents or not all(
            isinstance(d, int | np.integer) and not isinstance(d, bool) and 1 <= d <= largest for d in values
        ):
            raise ValueError(f"{name} must be {n_agents} ints in [1, {largest}] (one per agent), got {dims!r}")
        return None if all(d == largest for d in values) else tuple(int(d) for d in values)

    obs_dims = check("observation_dims", observation_dims, obs_dim)
    if isinstance(action_space, spaces.MultiDiscrete):
        nvec = tuple(int(k) for k in np.asarray(action_space.nvec))
        if action_dims is not None and tuple(action_dims) != nvec:
            raise ValueError(f"action_dims of a MultiDiscrete action space must be its nvec {list(nvec)}, got {action_dims!r}")
        return obs_dims, None if len(set(nvec)) == 1 else nvec
    return obs_dims, check("action_dims", action_dims, width)


def padding_masks(
    observation_dims: tuple[int, ...] | None, action_dims: tuple[int, ...] | None, obs_dim: int, action_dim: int
) -> tuple[th.Tensor | None, th.Tensor | None]:
    """
    The padding masks of agents of different sizes: ``(n_agents, obs_dim)`` and ``(n_agents, action_dim)`` bool,
    True on agent i's first ``observation_dims[i]`` / ``action_dims[i]`` entries; both None when no agent is padded.
    """
    if observation_dims is None and action_dims is None:
        return None, None
    n = len(observation_dims if observation_dims is not None else action_dims)  # type: ignore[arg-type]
    obs_dims = th.as_tensor(observation_dims if observation_dims is not None else [obs_dim] * n)
    act_dims = th.as_tensor(action_dims if action_dims is not None else [action_dim] * n)
    return th.arange(obs_dim) < obs_dims[:, None], th.arange(action_dim) < act_dims[:, None]


def other_n_agents(saved: spaces.Space, given: spaces.Space) -> int | None:
    """The env's number of agents where two joint observation spaces differ in that number only."""
    if not (isinstance(saved, spaces.Box) and isinstance(given, spaces.Box)):
        return None
    if len(saved.shape) != 2 or len(given.shape) != 2 or saved.shape[1] != given.shape[1] or saved.shape == given.shape:
        return None
    return int(given.shape[0])

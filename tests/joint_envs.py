"""A tiny joint-view env for the algorithm tests: agents on a plane gather at the origin."""

import json
import os
import subprocess
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from pettingzoo import ParallelEnv

MOVES = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], dtype=np.float32)


class GatherEnv(gym.Env):
    """
    ``n_agents`` points in [-1, 1]^2 move toward the origin; success when all are within ``radius`` of it.

    Observation ``Box(n_agents, 2)`` (own position). Actions: ``MultiDiscrete([5] * n)`` (stay, +-x, +-y) or
    ``Box(-1, 1, (n, 2))`` (velocity). Local reward: the decrease of the agent's distance to the origin (and -0.1 for
    trying to leave the box); global reward: +5 on success. Team reward = global + sum of local.

    :param n_agents: Number of agents
    :param discrete: MultiDiscrete or Box actions
    :param max_steps: Truncation
    :param decomposed: Put ``local_rewards`` / ``global_reward`` in the infos
    :param leave_at: Agent 0 leaves in this step (``info["alive"]``, declared nowhere); None: nobody leaves
    """

    episode_flags = {"exceeded": "exceed_rate"}  # logged by the algorithms as rollout/exceed_rate

    def __init__(
        self,
        n_agents: int = 3,
        discrete: bool = True,
        max_steps: int = 25,
        decomposed: bool = True,
        leave_at: int | None = None,
    ):
        self.n_agents = n_agents
        self.leave_at = leave_at
        self.discrete = discrete
        self.max_steps = max_steps
        self.decomposed = decomposed
        self.step_size = 0.2
        self.radius = 0.3
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(n_agents, 2), dtype=np.float32)
        if discrete:
            self.action_space: spaces.Space = spaces.MultiDiscrete([5] * n_agents)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(n_agents, 2), dtype=np.float32)
        self.pos = np.zeros((n_agents, 2), dtype=np.float32)
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-1.0, 1.0, size=(self.n_agents, 2)).astype(np.float32)
        self.t = 0
        return self.pos.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action)
        velocity = MOVES[action] if self.discrete else np.clip(action, -1.0, 1.0).reshape(self.n_agents, 2)
        before = np.linalg.norm(self.pos, axis=1)
        new = self.pos + self.step_size * velocity
        exceeded = np.any(np.abs(new) > 1.0, axis=1)
        self.pos = np.clip(new, -1.0, 1.0).astype(np.float32)
        after = np.linalg.norm(self.pos, axis=1)
        local = (before - after - 0.1 * exceeded).astype(np.float32)
        success = bool(np.all(after < self.radius))
        glob = 5.0 if success else 0.0
        self.t += 1
        info: dict[str, Any] = {"is_success": success, "exceeded": exceeded}
        if self.leave_at is not None:
            info["alive"] = np.arange(self.n_agents) != 0 if self.t >= self.leave_at else np.ones(self.n_agents, dtype=bool)
        if self.decomposed:
            info["local_rewards"] = local
            info["global_reward"] = glob
        return self.pos.copy(), float(glob + local.sum()), success, self.t >= self.max_steps and not success, info


def make_gather_vec_env(n_envs: int = 1, seed: int = 0, **env_kwargs: Any):
    """A Monitor-wrapped DummyVecEnv of ``GatherEnv``s."""
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env(GatherEnv, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)


# Small, fast settings for smoke tests
FAST = {"learning_starts": 40, "batch_size": 32, "buffer_size": 2_000, "seed": 0}


def own_action_replaced(actions: th.Tensor, policy_actions: th.Tensor) -> th.Tensor:
    """
    A reference of the joint actions of each agent's policy gradient: agent i's row from its policy, the others'
    replayed; (n_agents, batch, n_agents, action_dim), entry i is (a_1, .., pi_i(o_i), .., a_n).
    """
    n = actions.shape[1]
    own = th.eye(n, dtype=actions.dtype, device=actions.device)[:, None, :, None]  # (n, 1, n, 1)
    return own * policy_actions.unsqueeze(0) + (1.0 - own) * actions.unsqueeze(0)


class LeavingParallelEnv(ParallelEnv):
    """Three agents: ``b`` terminates in step 2 with reward 5, the others are truncated in step 4; with ``join``, an
    agent ``d`` appears in step 2."""

    metadata: dict[str, Any] = {"name": "leaving"}
    render_mode = None

    def __init__(self, join: bool = False):
        self.possible_agents = ["a", "b", "c"]
        self.agents: list[str] = []
        self.join = join
        self.t = 0

    def observation_space(self, agent):
        return spaces.Box(-10, 10, (2,), np.float32)

    def action_space(self, agent):
        return spaces.Discrete(3)

    def reset(self, seed=None, options=None):
        self.agents, self.t = list(self.possible_agents), 0
        return {agent: np.full(2, 1.0, np.float32) for agent in self.agents}, {agent: {} for agent in self.agents}

    def step(self, actions):
        assert sorted(actions) == sorted(self.agents), actions  # an agent that left is sent no action
        self.t += 1
        stepped = list(self.agents) + (["d"] if self.join and self.t == 2 else [])
        obs = {agent: np.full(2, float(self.t), np.float32) for agent in stepped}
        rewards = {agent: 5.0 if agent == "b" and self.t == 2 else 1.0 for agent in stepped}
        terminations = {agent: agent == "b" and self.t == 2 for agent in stepped}
        truncations = dict.fromkeys(stepped, self.t == 4)
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, {agent: {} for agent in stepped}


def fresh_process_json(script: str, *args: str) -> Any:
    """Run ``script`` in a fresh Python process (this one's import path) and read the JSON its last line prints."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


MIXED_OBS_DIMS = (2, 4, 3)
MIXED_MOVES = (3, 5, 2)
MIXED_BOX_DIMS = (2, 1, 3)


class Mixed(ParallelEnv):
    """Three agents of different observation sizes and action spaces; random observations, rewards from the actions."""

    metadata: dict[str, Any] = {"name": "mixed"}

    def __init__(self, continuous: bool = False, max_steps: int = 8, names: tuple[str, ...] = ("a", "b", "c")):
        self.possible_agents = list(names)
        self.agents: list[str] = []
        self.continuous = continuous
        self.max_steps = max_steps
        self.rng = np.random.default_rng(0)
        self.t = 0

    def observation_space(self, agent):
        return spaces.Box(-1.0, 1.0, (MIXED_OBS_DIMS[self.possible_agents.index(agent)],), np.float32)

    def action_space(self, agent):
        i = self.possible_agents.index(agent)
        return spaces.Box(-1.0, 1.0, (MIXED_BOX_DIMS[i],), np.float32) if self.continuous else spaces.Discrete(MIXED_MOVES[i])

    def _obs(self):
        return {
            agent: self.rng.uniform(-1, 1, self.observation_space(agent).shape).astype(np.float32) for agent in self.agents
        }

    def reset(self, seed=None, options=None):
        self.rng = np.random.default_rng(seed)
        self.agents, self.t = list(self.possible_agents), 0
        return self._obs(), {agent: {} for agent in self.agents}

    def step(self, actions):
        for agent, action in actions.items():
            assert self.action_space(agent).contains(np.asarray(action, dtype=np.float32) if self.continuous else action)
        self.t += 1
        rewards = {agent: float(np.sum(actions[agent])) for agent in self.agents}
        done = dict.fromkeys(self.agents, self.t >= self.max_steps)
        return self._obs(), rewards, dict.fromkeys(self.agents, False), done, {agent: {} for agent in self.agents}

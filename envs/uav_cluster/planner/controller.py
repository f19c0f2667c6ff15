"""The centralised planner as a privileged controller, and a method's gap to it."""

from __future__ import annotations

import math

import numpy as np

from uav_cluster.evaluation import PrivilegedController
from uav_cluster.planner.flight import PlannedEpisodes, goal_actions, plan_episodes, waypoints
from uav_cluster.sim import ClusterSim


class CentralPlanner(PrivilegedController):
    """
    The near-optimal centralised planner as a privileged controller: when recorded episodes
    start it plans them (:func:`plan_episodes`) from every UAV's position, then flies each plan,
    or replays FlyToNavigator's flight where that connects first. Clusters without a plan (the
    throw-away episodes of a batch) fly straight at the navigator.

    :param improve_from: see :func:`plan_episodes`
    :param max_rounds: see :func:`plan_episodes`
    """

    def __init__(self, improve_from: int = 3, max_rounds: int = 10) -> None:
        self.improve_from = improve_from
        self.max_rounds = max_rounds
        self.history: list[PlannedEpisodes] = []  # every batch planned, in order
        self._goals: np.ndarray | None = None  # (B, n, 3)
        self._starts: np.ndarray | None = None  # (B, n, 3)
        self._synchronised: np.ndarray | None = None  # (B,)
        self._replay: np.ndarray | None = None  # (B,) bool: replay FlyToNavigator
        self._replay_actions: np.ndarray | None = None  # (T, B, ...) its actions

    def begin(self, sim: ClusterSim, indices: np.ndarray) -> None:
        """Plan the episodes that start in ``indices``."""
        idx = np.asarray(indices, dtype=np.int64)
        b = sim.num_clusters
        if self._goals is None or self._goals.shape[0] != b:
            self._goals = np.zeros((b, sim.n_uavs, 3))
            self._starts = np.zeros((b, sim.n_uavs, 3))
            self._synchronised = np.zeros(b, dtype=np.int64)
            self._replay = np.zeros(b, dtype=bool)
            self._replay_actions = None
        assert self._replay is not None
        if idx.size == 0:
            return
        planned = plan_episodes(sim.positions[idx], sim.config, self.improve_from, self.max_rounds, episodes=(sim, idx))
        self.history.append(planned)
        assert self._starts is not None and self._synchronised is not None
        self._goals[idx] = planned.goals
        self._starts[idx] = sim.positions[idx]
        self._synchronised[idx] = planned.synchronised_steps
        self._replay[idx] = planned.kind == "fly_to"
        log = planned.fly_to_actions
        if self._replay_actions is None or self._replay_actions.shape[0] < log.shape[0]:
            grown = np.zeros((log.shape[0], b, *log.shape[2:]), dtype=log.dtype)
            if self._replay_actions is not None:
                grown[: self._replay_actions.shape[0]] = self._replay_actions
            self._replay_actions = grown
        self._replay_actions[:, idx] = 0
        self._replay_actions[: log.shape[0], idx] = log

    def act(self, sim: ClusterSim) -> np.ndarray:
        """The planned actions of every cluster of ``sim``."""
        if self._goals is None or self._replay is None or self._goals.shape[0] != sim.num_clusters:
            raise RuntimeError("CentralPlanner.act before begin: evaluate it with uav_cluster.evaluate_cluster")
        assert self._starts is not None and self._synchronised is not None
        targets = waypoints(self._starts, self._goals, self._synchronised, sim.steps)
        actions = goal_actions(sim.positions, targets, sim.config)
        if self._replay.any():
            assert self._replay_actions is not None
            replay = np.flatnonzero(self._replay)
            step = np.minimum(sim.steps[replay], self._replay_actions.shape[0] - 1)
            actions[replay] = self._replay_actions[step, replay]
        return actions


def steps_ratio(method_steps: np.ndarray, method_success: np.ndarray, planner_steps: np.ndarray) -> float:
    """
    The optimality gap: a method's mean steps to connect over the episodes where both it and the
    planner connect, divided by the planner's mean over the same episodes (NaN where there are none).

    :param method_steps: (E,) steps of the method on the test episodes
    :param method_success: (E,) bool
    :param planner_steps: (E,) the planner's steps on the same episodes, -1 where it does not connect
    """
    both = np.asarray(method_success, dtype=bool) & (np.asarray(planner_steps) > 0)
    if not both.any():
        return math.nan
    return float(np.asarray(method_steps)[both].mean() / np.asarray(planner_steps)[both].mean())

"""The tasks: the rewards, termination and success of a step (connect once, the paper's; hold the network to the horizon)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uav_cluster import rewards

if TYPE_CHECKING:
    from uav_cluster.config import ClusterConfig

from uav_cluster.scenario.hooks import Task, TaskInputs, TaskOutcome


def _failure(step: TaskInputs) -> np.ndarray:
    """A wall or a collision in the test env, (B,) bool; without a separation (``collided`` None) no collision."""
    return step.boundary_failure if step.collided is None else step.boundary_failure | step.collision_failure


class ConnectOnce(Task):
    """
    The paper's task: reach the connectivity target once. Eq. (18) shaping plus r_c (eq. 20) locally, R2 globally on
    the step the target is reached without a boundary failure (eq. 19); the episode ends there or at a failure.

    :param config: the reward coefficients and shaping mode
    """

    def __init__(self, config: ClusterConfig) -> None:
        self.l_max, self.sigma1, self.sigma2 = config.l_max, config.sigma1, config.sigma2
        self.max_step = config.v_max * config.dt if config.shaping == "progress" else None
        self.r_c, self.r2, self.r_sep = config.r_c, config.r2, config.r_sep
        # The formulas with their coefficients, made once for every step.
        self._shaping = rewards.ShapingReward(self.l_max, self.sigma1, self.sigma2, self.max_step)
        self._local = rewards.LocalReward(self.r_c)
        self._global = rewards.GlobalReward(self.r2)

    def local_rewards(self, step: TaskInputs) -> np.ndarray:
        """Eq. (18) shaping, r_c for trying to leave S (eq. 20), r_sep for a collision; 0 for a dead UAV."""
        local = self._local(self._shaping(step.distance, step.delta), step.exceeded)
        if step.collided is not None:
            local = np.where(step.collided, local + self.r_sep, local)
        if step.alive is not None:
            local = np.where(step.alive, local, 0.0)
        return local

    def outcome(self, step: TaskInputs) -> TaskOutcome:
        failure = _failure(step)
        success = step.target_met > failure  # met and not failed (bools)
        return TaskOutcome(self.local_rewards(step), self._global(success), success | failure, success)


class HoldNetwork(ConnectOnce):
    """
    Keep the alive UAVs' network at the target until the horizon. The local rewards are :class:`ConnectOnce`'s;
    the global reward is ``r_hold`` in every step the target is met without a failure. A failure (a wall or a
    collision in the test env) terminates; otherwise the simulator truncates at ``max_steps``, and the episode is a
    success where the target is met on that last step.

    :param config: the reward coefficients, shaping mode and horizon
    """

    def __init__(self, config: ClusterConfig) -> None:
        super().__init__(config)
        self.r_hold, self.horizon = config.r_hold, config.max_steps

    def outcome(self, step: TaskInputs) -> TaskOutcome:
        failure = _failure(step)
        held = step.target_met & ~failure
        success = held & (step.steps >= self.horizon)
        return TaskOutcome(self.local_rewards(step), np.where(held, self.r_hold, 0.0), failure, success)

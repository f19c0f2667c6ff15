"""MATD3 networks: MADDPG's actors and centralised critics, each critic with a twin (+ targets)."""

import torch as th
from stable_baselines3.common.type_aliases import Schedule

from sb3_demaddpg.common.networks import CentralCritics
from sb3_demaddpg.common.sets import SetCritics
from sb3_demaddpg.maddpg.policies import MADDPGPolicy


class MATD3Policy(MADDPGPolicy):
    """
    Policy of MATD3: MADDPG's actors (+ target), and two centralised critics per agent (+ targets): ``critic``, the
    one the actors ascend, and its twin ``critic2``, of the same kind (per agent, shared, or order-free).

    It takes ``MADDPGPolicy``'s parameters.
    """

    critic2: CentralCritics | SetCritics
    critic2_target: CentralCritics | SetCritics

    def _build_critics(self, lr_schedule: Schedule) -> None:
        super()._build_critics(lr_schedule)
        self.critic2, self.critic2_target = self.trained_pair(self.make_critic, lr_schedule(1))

    def critic_optimizers(self) -> list[th.optim.Optimizer]:
        return [self.critic.optimizer, self.critic2.optimizer]


MlpPolicy = MATD3Policy

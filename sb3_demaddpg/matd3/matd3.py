"""MATD3 (Ackermann et al. 2019): MADDPG with TD3's twin critics, clipped double-Q targets, smoothing and delay."""

import sys
from typing import ClassVar, TypeVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from torch import nn

from sb3_demaddpg.common.buffers import MultiAgentReplayBufferSamples
from sb3_demaddpg.common.distributions import smoothed_target_actions
from sb3_demaddpg.common.networks import CentralCritics
from sb3_demaddpg.common.off_policy import MultiAgentKwargs
from sb3_demaddpg.common.sets import SetCritics
from sb3_demaddpg.common.utils import check_range
from sb3_demaddpg.maddpg.maddpg import MADDPG, RewardMode
from sb3_demaddpg.matd3.policies import MATD3Policy, MlpPolicy

if sys.version_info >= (3, 11):
    from typing import Unpack
else:  # pragma: no cover
    from typing_extensions import Unpack

SelfMATD3 = TypeVar("SelfMATD3", bound="MATD3")


class MATD3(MADDPG):
    """
    Multi-Agent TD3: MADDPG's centralised critics Q_i(s, a_1..a_n), each with a twin, and what TD3 adds to DDPG.

    - Twin critics: every critic MADDPG has (one per agent, or one shared with ``share_parameters=True``) has a twin,
      ``critic2``; both learn the same target, and the actors ascend the first.
    - Clipped double-Q: y_i = r_i + gamma * min(Q'_i,1, Q'_i,2)(s', a'_1..a'_n).
    - Target policy smoothing: a'_j is the target actor's action with clipped Gaussian noise (``target_policy_noise``,
      ``target_noise_clip``) for Box actions, or a one-hot sample of the target actor's softmax for discrete actions,
      as DE-MADDPG's twin local critics smooth theirs.
    - Delayed policy updates: the actors and every target network (critics' included) are updated on every
      ``policy_delay``-th gradient step, counted over the whole run as SB3's TD3 counts them (``_n_updates``),
      whatever ``train_freq`` and ``gradient_steps`` are.

    Paper: https://arxiv.org/abs/1910.01465 . Every other hyperparameter is MADDPG's (``reward``) or shared and
    documented once in ``MultiAgentOffPolicyAlgorithm``.

    :param policy: The policy model to use (``"MlpPolicy"``)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param reward: What critic i learns, as MADDPG's ``reward``: ``"team"`` or ``"individual"``
    :param policy_delay: Gradient steps of the critics per update of the actors and targets (SB3 TD3's name, default 2)
    :param target_policy_noise: Standard deviation of the target smoothing noise, Box actions (SB3 TD3's, 0.2)
    :param target_noise_clip: Bound of the target smoothing noise, Box actions (SB3 TD3's, 0.5)
    :param kwargs: The shared hyperparameters of ``MultiAgentOffPolicyAlgorithm``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: MATD3Policy
    critic2: CentralCritics | SetCritics
    critic2_target: CentralCritics | SetCritics

    def __init__(
        self,
        policy: str | type[MATD3Policy],
        env: GymEnv | str | None,
        reward: RewardMode = "team",
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        _init_setup_model: bool = True,
        **kwargs: Unpack[MultiAgentKwargs],
    ):
        if not isinstance(policy_delay, int) or isinstance(policy_delay, bool) or policy_delay < 1:
            raise ValueError(
                f"policy_delay must be an int >= 1 (1: update the actors every gradient step), got {policy_delay!r}"
            )
        check_range("target_policy_noise", target_policy_noise, 0.0, float("inf"))
        check_range("target_noise_clip", target_noise_clip, 0.0, float("inf"))
        super().__init__(policy, env, reward=reward, _init_setup_model=False, **kwargs)  # type: ignore[misc]
        self.policy_delay = policy_delay
        self.target_policy_noise = target_policy_noise
        self.target_noise_clip = target_noise_clip
        if _init_setup_model:
            self._setup_model()

    @property
    def _actor_delay(self) -> int:
        return self.policy_delay

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.critic2 = self.policy.critic2
        self.critic2_target = self.policy.critic2_target

    def _update_critics(self, data: MultiAgentReplayBufferSamples) -> th.Tensor:
        """One gradient step of both twins on the clipped double-Q target; their losses' sum, detached."""
        target_q = self._critic_target(data)
        losses = []
        for critic in (self.critic, self.critic2):
            loss = self._td_loss(critic, data, target_q)
            self._optimize(loss, critic, critic.n_nets)
            losses.append(loss.detach())
        return losses[0] + losses[1]

    @th.no_grad()
    def _next_values(self, data: MultiAgentReplayBufferSamples) -> th.Tensor:
        """min(Q'_i,1, Q'_i,2)(s', a'_1..a'_n) at the target actors' smoothed actions: (batch, n)."""
        next_obs = data.next_observations
        next_raw = self.actor_target.raw(next_obs)
        next_actions = smoothed_target_actions(
            next_raw, self.actor_target.to_action(next_raw), self.discrete, self.target_policy_noise, self.target_noise_clip
        )
        q1 = self._values(self.critic_target, next_obs, next_actions, data.next_alive)
        q2 = self._values(self.critic2_target, next_obs, next_actions, data.next_alive)
        return th.minimum(q1, q2)

    def _target_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        return [*super()._target_pairs(), (self.critic2, self.critic2_target)]

    def learn(
        self: SelfMATD3,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MATD3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMATD3:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "critic2", "critic2_target"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "actor.optimizer", "critic.optimizer", "critic2.optimizer"], []

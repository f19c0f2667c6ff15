"""MADDPG (Lowe et al. 2017): one centralised critic per agent, the paper's eq. (13)-(14)."""

import sys
from typing import Any, ClassVar, Literal, TypeVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from torch import nn

from sb3_demaddpg.common.buffers import MultiAgentReplayBufferSamples
from sb3_demaddpg.common.losses import agent_td_errors, masked_mean, td_target
from sb3_demaddpg.common.networks import CentralCritics
from sb3_demaddpg.common.off_policy import MultiAgentKwargs, MultiAgentOffPolicyAlgorithm
from sb3_demaddpg.common.sets import SetCritics
from sb3_demaddpg.maddpg.policies import MADDPGPolicy, MlpPolicy

if sys.version_info >= (3, 11):
    from typing import Unpack
else:  # pragma: no cover
    from typing_extensions import Unpack

SelfMADDPG = TypeVar("SelfMADDPG", bound="MADDPG")

RewardMode = Literal["team", "individual"]


class MADDPG(MultiAgentOffPolicyAlgorithm):
    """
    Multi-Agent DDPG with centralised critics Q_i(s, a_1..a_n), one per agent, agent-batched.

    Paper: https://arxiv.org/abs/1706.02275 ; the UAV paper's eq. (13)-(14). Every other hyperparameter is shared
    with DE-MADDPG and documented once in ``MultiAgentOffPolicyAlgorithm``.

    :param policy: The policy model to use (``"MlpPolicy"``)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param reward: What critic i learns: ``"team"`` (the total reward of agent i's team, the paper's common reward:
        with one team the env's reward) or ``"individual"`` (agent i's own reward, its local reward plus its team's
        global reward, ``info["local_rewards"][i] + info["team_rewards"][team_i]``: openai/maddpg's, for games where
        agents or teams play against each other). On a ``PettingZooJointEnv`` that is the agent's reward in the
        PettingZoo env, with nothing added
    :param kwargs: The shared hyperparameters of ``MultiAgentOffPolicyAlgorithm``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: MADDPGPolicy
    critic: CentralCritics | SetCritics
    critic_target: CentralCritics | SetCritics

    def __init__(
        self,
        policy: str | type[MADDPGPolicy],
        env: GymEnv | str | None,
        reward: RewardMode = "team",
        _init_setup_model: bool = True,
        **kwargs: Unpack[MultiAgentKwargs],
    ):
        if reward not in ("team", "individual"):
            raise ValueError(f"reward must be 'team' or 'individual', got {reward!r}")
        super().__init__(policy, env, **kwargs)
        self.reward = reward
        if _init_setup_model:
            self._setup_model()

    @property
    def requires_decomposed_rewards(self) -> bool:
        # Several teams' totals are summed from the decomposition, as the individual rewards are
        return self.reward != "team" or self.n_teams > 1

    def _policy_specific_kwargs(self) -> dict[str, Any]:
        # A shared critic on per-agent rewards must know whose reward it predicts
        return {**super()._policy_specific_kwargs(), "critic_agent_id": self.reward != "team"}

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target

    @property
    def _actor_delay(self) -> int:
        """Gradient steps per update of the actors and the targets (MATD3's ``policy_delay``); 1: every step."""
        return 1

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rates()
        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            # One minibatch (s, a, r, s') serves every critic and actor
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)

            # eq. (14): L(theta_i) = E[(Q_i(s, a_1..a_n) - y_i)^2], all agents' critics at once
            critic_losses.append(self._update_critics(data))

            if self._n_updates % self._actor_delay == 0:  # counted in gradient steps, as SB3's TD3
                # eq. (13): -Q_i(s, a_1..pi_i(o_i)..a_n), the others' actions replayed
                actor_loss = self._actor_loss(data.observations, data.actions, data.alive)
                self._optimize(actor_loss, self.actor, self.actor.n_nets)
                # Soft update of all targets
                self._polyak(self._target_pairs())
                actor_losses.append(actor_loss.detach())

        # One host sync per call, not one per loss and step
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", th.stack(actor_losses).mean().item())
        self._record_cloning()
        self.logger.record("train/critic_loss", th.stack(critic_losses).mean().item())

    def _update_critics(self, data: MultiAgentReplayBufferSamples) -> th.Tensor:
        """One gradient step of every critic on ``data``; the loss, detached."""
        critic_loss = self._critic_loss(data)
        self._optimize(critic_loss, self.critic, self.critic.n_nets)
        return critic_loss.detach()

    def _target_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        """Every (online, target) pair, for the soft update."""
        return [(self.critic, self.critic_target), (self.actor, self.actor_target)]

    def _critic_rewards(self, data: MultiAgentReplayBufferSamples) -> tuple[th.Tensor, th.Tensor]:
        """
        What critic i learns, (batch, n): its reward and its bootstrap mask. Where agents leave, critic i bootstraps
        only where agent i is still in the episode at s'.
        """
        n = self.n_agents
        not_done = 1.0 - data.dones  # (batch, 1)
        if data.next_alive is not None:
            not_done = not_done * data.next_alive  # (batch, n): done_i = 1 in the transition agent i leaves in
        if self.reward == "team" and self.n_teams == 1:
            rewards = data.rewards.expand(-1, n)  # (batch, n): every critic learns the team reward
        elif self.reward == "team":  # critic i learns the total of agent i's team
            rewards = self._for_each_agent(self._team_totals(data.local_rewards, data.global_rewards))
        else:  # (batch, n): r_i = local_i + the global reward of agent i's team
            rewards = data.local_rewards + self._for_each_agent(data.global_rewards)
        return rewards, not_done

    @th.no_grad()
    def _next_values(self, data: MultiAgentReplayBufferSamples) -> th.Tensor:
        """Q'_i(s', a'_1..a'_n) of every critic's target, a'_j = pi'_j(o'_j): (batch, n)."""
        # a'_i = pi'_i(o'_i); one-hot argmax of the target logits for discrete actions
        next_actions = self.actor_target(data.next_observations)  # (batch, n, act_dim)
        return self._values(self.critic_target, data.next_observations, next_actions, data.next_alive)

    def _values(
        self, critic: CentralCritics | SetCritics, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None
    ) -> th.Tensor:
        """Critic i's value of the joint action, for every agent i: (batch, n)."""
        obs, actions = self._critic_view(obs, actions, alive)
        return critic(obs[None], self._for_every_critic(actions)).T

    def _critic_loss(self, data: MultiAgentReplayBufferSamples) -> th.Tensor:
        """
        Eq. (14) for every agent's critic, summed (or averaged) over agents. Where agents leave, critic i learns from
        the samples in which agent i is in the episode at s, and bootstraps only where it still is at s'.
        """
        return self._td_loss(self.critic, data, self._critic_target(data))

    def _critic_target(self, data: MultiAgentReplayBufferSamples) -> th.Tensor:
        """Eq. (14)'s target of every critic, y_i = r_i + gamma * Q'_i(s', a'_1..a'_n): (batch, n), no gradient."""
        rewards, not_done = self._critic_rewards(data)
        return td_target(rewards, not_done, self._discounts(data), self._next_values(data))

    def _td_loss(
        self, critic: CentralCritics | SetCritics, data: MultiAgentReplayBufferSamples, target_q: th.Tensor
    ) -> th.Tensor:
        """Eq. (14)'s squared TD errors of ``critic`` against ``target_q`` (batch, n), summed (or averaged) over agents."""
        current_q = self._values(critic, data.observations, data.actions, data.alive)  # (batch, n)
        return self._agent_reduce(agent_td_errors(current_q, target_q, data.alive))

    def _for_every_critic(self, actions: th.Tensor) -> th.Tensor:
        """
        One joint action for all agents' critics: (1, batch, n, act_dim) for per-agent critics, which evaluate it
        with one broadcast first layer, and for set critics, which value it for each agent; or (n, batch, n, act_dim)
        for a shared MLP critic, one evaluation per agent.
        """
        if self.critic.n_nets > 1 or isinstance(self.critic, SetCritics):  # a set critic gives each agent's value of one
            return actions[None]
        return actions[None].expand(self.n_agents, -1, -1, -1)

    def _relaxed_actor_loss(self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        """Eq. (13) through relaxed policy actions (Gumbel-softmax or tanh), summed (or averaged) over agents."""
        raw, policy_actions = self._relaxed_policy_actions(obs)  # (batch, n, act_dim)
        critic_obs, actions = self._critic_view(obs, actions, alive)
        if alive is not None:
            policy_actions = policy_actions * alive.unsqueeze(-1)
        q_pi = self.critic.forward_own_action_replaced(critic_obs, actions, policy_actions)  # (n, batch): row i by critic i
        return self._agent_reduce(-masked_mean(q_pi, alive, dim=1) + self._logit_regulariser(raw, alive))

    def _expected_actor_loss(self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        """Eq. (13) in expectation over agent i's categories (``discrete_gradient="expected"``): sum_k p_ik Q_i(..e_k..)."""
        raw = self.actor.raw(obs)  # (batch, n, k)
        values = self._category_values(obs, actions, alive)
        return self._agent_reduce(self._logit_regulariser(raw, alive) - self._expected_objective(raw, values, alive))

    @th.no_grad()
    def _category_values(
        self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None, update_spreads: bool = True
    ) -> th.Tensor:
        """Q_i(s, a_1..e_k..a_n) of each of agent i's own categories, the others replayed: (batch, n, k)."""
        return self.critic.forward_own_categories(*self._critic_view(obs, actions, alive))

    def learn(
        self: SelfMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMADDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "critic", "critic_target"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "actor.optimizer", "critic.optimizer"], []

"""MADDPG networks: decentralised actors and per-agent centralised critics Q_i(s, a_1..a_n), agent-batched."""

import sys
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule

from sb3_demaddpg.common.networks import CentralCritics
from sb3_demaddpg.common.policies import MultiAgentPolicy, MultiAgentPolicyKwargs
from sb3_demaddpg.common.sets import SetCritics

if sys.version_info >= (3, 11):
    from typing import Unpack
else:  # pragma: no cover
    from typing_extensions import Unpack


class MADDPGPolicy(MultiAgentPolicy):
    """
    Policy of MADDPG: actors (+ target) and one centralised critic per agent (+ target).

    :param observation_space: Joint observation space ``Box(n_agents, obs_dim)``
    :param action_space: ``MultiDiscrete(nvec)`` (agent i has ``nvec[i]`` moves) or ``Box(n_agents, act_dim)``
    :param lr_schedule: Actor learning rate schedule
    :param net_arch: See ``MultiAgentPolicy`` (``"pi"`` and ``"qf"`` are used)
    :param activation_fn: Activation function
    :param optimizer_class: Optimizer of every network
    :param optimizer_kwargs: Extra optimizer arguments
    :param share_parameters: One actor and one critic for all agents
    :param critic_agent_id: Give a shared MLP critic the agent's one-hot id (needed when the agents' rewards differ);
        a set critic (``critic_encoder="set"``) tells the agents apart by their own embedding instead
    :param action_chart: See ``MultiAgentPolicy`` (None or ``"spherical"``)
    :param alive_input: See ``MultiAgentPolicy``
    :param set_encoder: See ``MultiAgentPolicy`` (the actors' slot encoder)
    :param observation_layout: See ``MultiAgentPolicy``
    :param critic_encoder: See ``MultiAgentPolicy`` (``"set"``: order-free centralised critics)
    :param set_dim: See ``MultiAgentPolicy``
    :param observation_dims: See ``MultiAgentPolicy`` (agents of different sizes, padded)
    :param action_dims: See ``MultiAgentPolicy``
    """

    critic: CentralCritics | SetCritics
    critic_target: CentralCritics | SetCritics

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        critic_agent_id: bool = False,
        **kwargs: Unpack[MultiAgentPolicyKwargs],
    ):
        self.critic_agent_id = critic_agent_id
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def make_critic(self) -> CentralCritics | SetCritics:
        if self.critic_encoder == "set":  # agent j's own embedding tells a shared critic whose value it gives
            return self.make_set_critic(1 if self.share_parameters else self.n_agents, self_input=True)
        return CentralCritics(
            1 if self.share_parameters else self.n_agents,
            self.n_agents,
            self.critic_obs_dim,
            self.agent_action_dim,
            self.arch["qf"],
            self.activation_fn,
            agent_id=self.share_parameters and self.critic_agent_id,
            **self.critic_masks(),
        ).to(self.device)

    def _build_critics(self, lr_schedule: Schedule) -> None:
        self.critic, self.critic_target = self.trained_pair(self.make_critic, lr_schedule(1))

    def critic_optimizers(self) -> list[th.optim.Optimizer]:
        return [self.critic.optimizer]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(critic_agent_id=self.critic_agent_id)
        return data


MlpPolicy = MADDPGPolicy

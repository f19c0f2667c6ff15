"""DE-MADDPG networks: decentralised actors, a global critic Q_psi_T(s, a) per team, local critics Q_phi_i(o_i, a_i)."""

import sys
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule

from sb3_demaddpg.common.networks import CentralCritics, LocalCritics
from sb3_demaddpg.common.policies import MultiAgentPolicy, MultiAgentPolicyKwargs
from sb3_demaddpg.common.sets import SetCritics

if sys.version_info >= (3, 11):
    from typing import Unpack
else:  # pragma: no cover
    from typing_extensions import Unpack


class DEMADDPGPolicy(MultiAgentPolicy):
    """
    Policy of DE-MADDPG: actors, the global critics (one per team) and the local critics, each with its target.

    :param observation_space: Joint observation space ``Box(n_agents, obs_dim)``
    :param action_space: ``MultiDiscrete(nvec)`` (agent i has ``nvec[i]`` moves) or ``Box(n_agents, act_dim)``
    :param lr_schedule: Actor learning rate schedule
    :param net_arch: See ``MultiAgentPolicy`` (``"pi"``, ``"qf"`` for the global critic, ``"local_qf"``)
    :param activation_fn: Activation function
    :param optimizer_class: Optimizer of every network
    :param optimizer_kwargs: Extra optimizer arguments
    :param share_parameters: One actor and one local critic for all agents (the global critic is one network anyway)
    :param n_local_critics: Local critics per agent (2 for TD3's clipped double-Q)
    :param n_global_critics: Global critics per team (2: twins, ``global_critic2`` and its target beside
        ``global_critic``)
    :param n_teams: Global critics, one per team of agents, stacked (the algorithm sets it from the env's teams)
    :param critic_spreads: Keep the running own-move spreads of the global and the local critics, a (2, n_agents)
        buffer ``critic_spreads`` saved with the networks (the algorithm sets it for ``decomposition="scaled"``)
    :param action_chart: See ``MultiAgentPolicy`` (None or ``"spherical"``)
    :param alive_input: See ``MultiAgentPolicy``
    :param set_encoder: See ``MultiAgentPolicy`` (the actors' slot encoder)
    :param observation_layout: See ``MultiAgentPolicy``
    :param critic_encoder: See ``MultiAgentPolicy`` (``"set"``: order-free centralised critics)
    :param set_dim: See ``MultiAgentPolicy``
    :param observation_dims: See ``MultiAgentPolicy`` (agents of different sizes, padded)
    :param action_dims: See ``MultiAgentPolicy``
    """

    global_critic: CentralCritics | SetCritics
    global_critic_target: CentralCritics | SetCritics
    global_critic2: CentralCritics | SetCritics
    global_critic2_target: CentralCritics | SetCritics
    local_critic: LocalCritics
    local_critic_target: LocalCritics
    critic_spreads: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        n_local_critics: int = 1,
        n_teams: int = 1,
        n_global_critics: int = 1,
        critic_spreads: bool = False,
        **kwargs: Unpack[MultiAgentPolicyKwargs],
    ):
        self.n_local_critics = n_local_critics
        if n_global_critics not in (1, 2):
            raise ValueError(f"n_global_critics must be 1 or 2 (twins), got {n_global_critics!r}")
        self.n_global_critics = n_global_critics
        if not isinstance(n_teams, int) or n_teams < 1:
            raise ValueError(f"n_teams must be an int >= 1, got {n_teams!r}")
        if n_teams > 1 and kwargs.get("critic_encoder", "mlp") == "set":
            raise ValueError(f"critic_encoder='set' takes one team of agents; these agents are in {n_teams} teams")
        self.n_teams = n_teams
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)
        self.keeps_spreads = critic_spreads
        if critic_spreads:  # 0: no estimate yet
            self.register_buffer("critic_spreads", th.zeros(2, self.n_agents))

    def make_global_critic(self) -> CentralCritics | SetCritics:
        if self.critic_encoder == "set":
            return self.make_set_critic(1, self_input=False)
        return CentralCritics(
            self.n_teams,
            self.n_agents,
            self.critic_obs_dim,
            self.agent_action_dim,
            self.arch["qf"],
            self.activation_fn,
            **self.critic_masks(),
        ).to(self.device)

    def make_local_critic(self) -> LocalCritics:
        return LocalCritics(
            self.n_agents,
            self.obs_dim,
            self.agent_action_dim,
            self.arch["local_qf"],
            self.activation_fn,
            n_critics=self.n_local_critics,
            share_parameters=self.share_parameters,
            obs_mask=self._obs_mask,
            action_mask=self._action_mask,
        ).to(self.device)

    def _build_critics(self, lr_schedule: Schedule) -> None:
        lr = lr_schedule(1)
        self.global_critic, self.global_critic_target = self.trained_pair(self.make_global_critic, lr)
        self.local_critic, self.local_critic_target = self.trained_pair(self.make_local_critic, lr)
        if self.n_global_critics == 2:  # built after the others, so a model without twins starts as before
            self.global_critic2, self.global_critic2_target = self.trained_pair(self.make_global_critic, lr)

    def critic_optimizers(self) -> list[th.optim.Optimizer]:
        twin = [self.global_critic2.optimizer] if self.n_global_critics == 2 else []
        return [self.global_critic.optimizer, *twin, self.local_critic.optimizer]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(n_local_critics=self.n_local_critics, n_teams=self.n_teams)
        if self.n_global_critics == 2:
            data["n_global_critics"] = 2
        if self.keeps_spreads:
            data["critic_spreads"] = True
        return data


MlpPolicy = DEMADDPGPolicy

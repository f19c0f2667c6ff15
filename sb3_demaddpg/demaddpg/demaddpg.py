"""DE-MADDPG (Sheikh & Boloni 2020), as the UAV paper's eq. (15)-(17) and Algorithm 1 define it."""

import sys
import warnings
from typing import Any, ClassVar, Literal, TypeVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_demaddpg.common.buffers import MultiAgentReplayBufferSamples
from sb3_demaddpg.common.distributions import smoothed_target_actions
from sb3_demaddpg.common.losses import (
    agent_td_errors,
    masked_mean,
    own_move_spread,
    running_spread,
    scaled_decomposition,
    td_target,
    team_td_loss,
)
from sb3_demaddpg.common.networks import CentralCritics, LocalCritics
from sb3_demaddpg.common.off_policy import MultiAgentKwargs, MultiAgentOffPolicyAlgorithm
from sb3_demaddpg.common.sets import SetCritics
from sb3_demaddpg.common.utils import check_range
from sb3_demaddpg.demaddpg.policies import DEMADDPGPolicy, MlpPolicy

if sys.version_info >= (3, 11):
    from typing import Unpack
else:  # pragma: no cover
    from typing_extensions import Unpack

SelfDEMADDPG = TypeVar("SelfDEMADDPG", bound="DEMADDPG")

LocalCritics_ = Literal["single", "twin"]
GlobalCritics = Literal["single", "twin"]
LEGACY_LOCAL_CRITIC: dict[str, LocalCritics_] = {"ddpg": "single", "td3": "twin"}
"""The former ``local_critic`` spellings and the ``local_critics`` each means."""
JointActionMode = Literal["replay", "policy"]
Decomposition = Literal["sum", "scaled"]
DECOMPOSITIONS: tuple[Decomposition, ...] = ("sum", "scaled")
SPREAD_MOMENTUM = 0.01
"""Weight of each minibatch in the running own-move spreads of ``decomposition="scaled"``."""
SPREAD_FLOOR = 1e-6
"""The smallest own-move spread ``decomposition="scaled"`` divides by."""


class DEMADDPG(MultiAgentOffPolicyAlgorithm):
    """
    Decomposed MADDPG: one global critic Q_psi(s, a_1..a_n) on the global reward and one local critic
    Q_phi_i(o_i, a_i) per agent on its local reward; agent i's actor ascends both (eq. 15).

    Agents in several teams (an env that declares ``agent_teams``, as ``PettingZooJointEnv(teams=...)``): one global
    critic per team, on that team's global reward (``info["team_rewards"]``), and agent i's actor ascends its own
    team's critic; the local critics learn the local rewards (each agent's reward minus its team's).

    Papers: DE-MADDPG, https://arxiv.org/abs/2003.10598 ; the UAV paper's section 4.3 and Algorithm 1. Every
    other hyperparameter is shared with MADDPG and documented once in ``MultiAgentOffPolicyAlgorithm``.

    :param policy: The policy model to use (``"MlpPolicy"``)
    :param env: The environment to learn from (if registered in Gym, can be str); its step infos must carry
        ``info["local_rewards"]`` (n_agents,) and ``info["global_reward"]``
    :param local_weight: Weight of the local critic's term in the actor loss (eq. 15 has 1)
    :param local_critics: ``"single"`` (eq. 17: one local critic per agent) or ``"twin"`` (twin local critics, a
        clipped double-Q target and target policy smoothing, a Gumbel-max sample for discrete actions; no policy delay)
    :param global_critics: ``"single"`` (eq. 16: one global critic per team) or ``"twin"`` (twin global critics per
        team with a clipped double-Q target of target-smoothed actions, as the twin local critics; the actors ascend
        the first)
    :param local_critic: the former spelling of ``local_critics``, deprecated: ``"ddpg"`` is ``"single"`` and
        ``"td3"`` is ``"twin"``; zips, run specs and zoo files that use it keep working
    :param joint_actions: The other agents' actions in agent i's global term of the actor loss: ``"replay"`` (eq. 15)
        or ``"policy"`` (every agent's current policy action, one cheaper pass)
    :param target_policy_noise: target smoothing noise std (continuous actions, the twin critics' targets)
    :param target_noise_clip: target smoothing noise clip (continuous actions, the twin critics' targets)
    :param decomposition: How agent i's actor adds its two critics: ``"sum"`` (eq. 15, the paper's:
        ``Q_g + local_weight * Q_i``) or ``"scaled"`` (each critic in units of its own-move spread, a running mean of
        max - min of its values over agent i's own moves: ``Q_g / s_g,i + local_weight * Q_i / s_l,i``, so that which
        critic ranks the moves does not depend on which reward is larger). ``"scaled"`` needs discrete actions with
        ``discrete_gradient="expected"`` and ``local_weight > 0``; the spreads are logged as
        ``train/global_spread`` and ``train/local_spread``
    :param kwargs: The shared hyperparameters of ``MultiAgentOffPolicyAlgorithm``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: DEMADDPGPolicy
    global_critic: CentralCritics | SetCritics
    global_critic_target: CentralCritics | SetCritics
    global_critic2: CentralCritics | SetCritics
    global_critic2_target: CentralCritics | SetCritics
    local_critic: LocalCritics
    local_critic_target: LocalCritics

    def __init__(
        self,
        policy: str | type[DEMADDPGPolicy],
        env: GymEnv | str | None,
        local_weight: float = 1.0,
        local_critics: LocalCritics_ = "twin",
        joint_actions: JointActionMode = "replay",
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        decomposition: Decomposition = "sum",
        global_critics: GlobalCritics = "single",
        local_critic: str | None = None,
        _init_setup_model: bool = True,
        **kwargs: Unpack[MultiAgentKwargs],
    ):
        if local_critic is not None:
            local_critics = _from_legacy(local_critic, local_critics)
        if local_critics not in ("single", "twin"):
            raise ValueError(f"local_critics must be 'single' or 'twin', got {local_critics!r}")
        if global_critics not in ("single", "twin"):
            raise ValueError(f"global_critics must be 'single' or 'twin', got {global_critics!r}")
        if joint_actions not in ("replay", "policy"):
            raise ValueError(f"joint_actions must be 'replay' or 'policy', got {joint_actions!r}")
        check_range("local_weight", local_weight, 0.0, float("inf"))
        _check_decomposition(decomposition, local_weight)
        check_range("target_policy_noise", target_policy_noise, 0.0, float("inf"))
        check_range("target_noise_clip", target_noise_clip, 0.0, float("inf"))
        super().__init__(policy, env, **kwargs)
        self.local_weight = local_weight
        self.local_critics = local_critics
        self.joint_actions = joint_actions
        self.target_policy_noise = target_policy_noise
        self.target_noise_clip = target_noise_clip
        self.decomposition = decomposition
        self.global_critics = global_critics
        if _init_setup_model:
            self._setup_model()

    def _policy_specific_kwargs(self) -> dict[str, Any]:
        kwargs = {**super()._policy_specific_kwargs(), "n_local_critics": 2 if self.local_critics == "twin" else 1}
        if self.global_critics == "twin":
            kwargs["n_global_critics"] = 2
        if self.n_teams > 1:  # one global critic per team
            kwargs["n_teams"] = self.n_teams
        if self.decomposition == "scaled":  # the running own-move spreads live with the networks
            kwargs["critic_spreads"] = True
        return kwargs

    @property
    def _team_nets(self) -> th.Tensor | None:
        """Which global critic values each agent's action, (n_agents,) int64: its team's; None with one team."""
        return None if self.n_teams == 1 else self._agent_teams_t

    def _setup_model(self) -> None:
        legacy = self.__dict__.pop("local_critic_mode", None)  # a model saved before local_critics had its name
        if legacy is not None:
            self.local_critics = LEGACY_LOCAL_CRITIC[legacy]
        super()._setup_model()
        if self.decomposition == "scaled" and not self._expected_gradient:
            raise ValueError(
                "decomposition='scaled' measures each critic's spread over an agent's own moves, so it needs discrete "
                f"actions with discrete_gradient='expected'; this model has {type(self.action_space).__name__} actions "
                f"and discrete_gradient={self.discrete_gradient!r}"
            )

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.global_critic = self.policy.global_critic
        self.global_critic_target = self.policy.global_critic_target
        if self.global_critics == "twin":
            self.global_critic2 = self.policy.global_critic2
            self.global_critic2_target = self.policy.global_critic2_target
        self.local_critic = self.policy.local_critic
        self.local_critic_target = self.policy.local_critic_target

    def _smoothed_target_actions(self, next_raw: th.Tensor, next_actions: th.Tensor) -> th.Tensor:
        """
        TD3's target policy smoothing for the twin critics; (batch, n, act_dim).

        :param next_raw: The target actor's logits (or pre-tanh outputs) at s'
        :param next_actions: Its actions at s' (``to_action(next_raw)``)
        """
        return smoothed_target_actions(next_raw, next_actions, self.discrete, self.target_policy_noise, self.target_noise_clip)

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rates()
        actor_losses, global_losses, local_losses = [], [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            # Alg. 1 l. 9 and 15: one minibatch (s, a, r_l, r_g, s') serves the global critic, local critics and actors
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            global_loss, global2_loss, local_loss = self._critic_losses(data)

            # eq. (16), Alg. 1 l. 11: global critic (one per team), and its twin
            self._optimize(global_loss, self.global_critic, self.global_critic.n_nets)
            if global2_loss is not None:
                self._optimize(global2_loss, self.global_critic2, self.global_critic2.n_nets)
                global_loss = global_loss + global2_loss  # logged summed over twins, as the local critics' loss
            # eq. (17), Alg. 1 l. 17: all agents' local critics (and twins) at once
            self._optimize(local_loss, self.local_critic, self.local_critic.n_nets)

            # eq. (15), Alg. 1 l. 18: -(Q_psi(s, a_1..pi_i(o_i)..a_n) + local_weight * Q_phi_i(o_i, pi_i(o_i)))
            actor_loss = self._actor_loss(data.observations, data.actions, data.alive)
            self._optimize(actor_loss, self.actor, self.actor.n_nets)

            # Alg. 1 l. 12 and 20: soft update of all targets
            self._polyak(self._target_pairs())
            global_losses.append(global_loss.detach())
            local_losses.append(local_loss.detach())
            actor_losses.append(actor_loss.detach())

        # One host sync per call, not one per loss and step
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/actor_loss", th.stack(actor_losses).mean().item())
        self._record_cloning()
        self.logger.record("train/global_critic_loss", th.stack(global_losses).mean().item())
        self.logger.record("train/local_critic_loss", th.stack(local_losses).mean().item())
        if self.decomposition == "scaled":
            global_spread, local_spread = self.policy.critic_spreads.mean(dim=1).tolist()
            self.logger.record("train/global_spread", global_spread)
            self.logger.record("train/local_spread", local_spread)

    def _target_pairs(self) -> list[tuple[th.nn.Module, th.nn.Module]]:
        """Every (online, target) pair, for the soft update."""
        pairs = [(self.global_critic, self.global_critic_target)]
        if self.global_critics == "twin":
            pairs.append((self.global_critic2, self.global_critic2_target))
        return [*pairs, (self.local_critic, self.local_critic_target), (self.actor, self.actor_target)]

    def _critic_losses(self, data: MultiAgentReplayBufferSamples) -> tuple[th.Tensor, th.Tensor | None, th.Tensor]:
        """
        The global critic's loss (eq. 16), its twin's (None without one) and the local critics' loss (eq. 17, summed
        or averaged over agents and summed over twins). Where agents leave, the global critic sees every sample (the
        team's reward goes on), and agent i's local critics learn from the samples in which it is in the episode at
        s, bootstrapping only where it still is at s'.
        """
        obs, actions, next_obs = data.observations, data.actions, data.next_observations  # (batch, n, .)
        not_done = 1.0 - data.dones  # (batch, 1)
        local_not_done = not_done if data.next_alive is None else not_done * data.next_alive  # (batch, 1 or n)

        with th.no_grad():
            # a'_i = pi'_i(o'_i); one-hot argmax of the target logits for discrete actions
            # the target actor runs once: its logits serve both the actions and the twins' smoothed actions
            next_raw = self.actor_target.raw(next_obs)
            next_actions = self.actor_target.to_action(next_raw)  # (batch, n, act_dim)
            smoothed = next_actions  # one smoothed sample serves every twin's target
            if self.local_critics == "twin" or self.global_critics == "twin":
                smoothed = self._smoothed_target_actions(next_raw, next_actions)
            # eq. (16), Alg. 1 l. 10: y_g = r_g + gamma * Q_psi'(s', a'_1..a'_n) (min over twins)
            global_next_actions = smoothed if self.global_critics == "twin" else next_actions
            critic_next_obs, critic_next_actions = self._critic_view(next_obs, global_next_actions, data.next_alive)
            # (batch, n_teams): team T's critic on team T's global reward
            next_q_global = self.global_critic_target(critic_next_obs[None], critic_next_actions[None]).T
            if self.global_critics == "twin":
                twin_next = self.global_critic2_target(critic_next_obs[None], critic_next_actions[None]).T
                next_q_global = th.minimum(next_q_global, twin_next)
            target_global = td_target(data.global_rewards, not_done, self._discounts(data), next_q_global)
            # eq. (17), Alg. 1 l. 16: y_l = r_l^i + gamma * Q_phi'_i(o'_i, pi'_i(o'_i)) (min over twins)
            local_next_actions = smoothed if self.local_critics == "twin" else next_actions
            next_q_local = self.local_critic_target(next_obs, local_next_actions).min(dim=0).values  # (batch, n)
            target_local = td_target(data.local_rewards, local_not_done, self._discounts(data), next_q_local)

        critic_obs, critic_actions = self._critic_view(obs, actions, data.alive)
        q_global = self.global_critic(critic_obs[None], critic_actions[None]).T  # (batch, n_teams)
        global_loss = team_td_loss(q_global, target_global)  # summed over teams
        global2_loss = None
        if self.global_critics == "twin":
            global2_loss = team_td_loss(self.global_critic2(critic_obs[None], critic_actions[None]).T, target_global)
        q_local = self.local_critic(obs, actions)  # (n_critics, batch, n)
        local_loss = self._agent_reduce(agent_td_errors(q_local, target_local, data.alive))
        return global_loss, global2_loss, local_loss

    def _relaxed_actor_loss(self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        """Eq. (15) through relaxed policy actions (Gumbel-softmax or tanh), summed (or averaged) over agents."""
        n = self.n_agents
        raw, policy_actions = self._relaxed_policy_actions(obs)  # (batch, n, act_dim)
        q_local_pi = self.local_critic(obs, policy_actions)[0]  # (batch, n), first critic as TD3
        per_agent = -self.local_weight * masked_mean(q_local_pi, alive) + self._logit_regulariser(raw, alive)  # (n,)
        critic_obs, actions = self._critic_view(obs, actions, alive)
        if alive is not None:
            policy_actions = policy_actions * alive.unsqueeze(-1)  # a departed agent's action is zeros, as replayed
        if self.joint_actions == "replay":
            # (n, batch): row i at (a_1..pi_i(o_i)..a_n), by the global critic of agent i's team
            q_global_pi = self.global_critic.forward_own_action_replaced(critic_obs, actions, policy_actions, self._team_nets)
            return self._agent_reduce(per_agent - masked_mean(q_global_pi, alive, dim=1))
        scale = 1.0 if not self.share_parameters else 1.0 / n  # same per-agent weight as "replay"
        if self.n_teams == 1:
            q_global_pi = self.global_critic(critic_obs[None], policy_actions[None])  # (1, batch)
            return self._agent_reduce(per_agent) - scale * q_global_pi.mean()
        # Team T's critic on the joint policy action, through team T's actions only (the others' held fixed)
        in_team = (self._agent_teams_t[:, None] == th.arange(self.n_teams, device=self.device)).T  # (n_teams, n)
        joint = th.where(in_team[:, None, :, None], policy_actions[None], policy_actions.detach()[None])
        q_global_pi = self.global_critic(critic_obs[None], joint)  # (n_teams, batch)
        return self._agent_reduce(per_agent) - scale * q_global_pi.mean(dim=1).sum()

    def _expected_actor_loss(self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None = None) -> th.Tensor:
        """
        Eq. (15) in expectation over agent i's own categories (``discrete_gradient="expected"``):
        -sum_k p_ik (Q_psi(s, a_1..e_k..a_n) + local_weight * Q_phi_i(o_i, e_k)), p_i = softmax(logits_i / T).
        """
        raw = self.actor.raw(obs)  # (batch, n, k)
        values = self._category_values(obs, actions, alive)
        return self._agent_reduce(self._logit_regulariser(raw, alive) - self._expected_objective(raw, values, alive))

    @th.no_grad()
    def _category_values(
        self, obs: th.Tensor, actions: th.Tensor, alive: th.Tensor | None, update_spreads: bool = True
    ) -> th.Tensor:
        """
        The value of each of agent i's own categories that its actor follows, (batch, n, k): eq. (15)'s sum, or with
        ``decomposition="scaled"`` each critic over its running own-move spread (updated with this minibatch's unless
        ``update_spreads`` is False). The other agents' actions are the replayed ones or their greedy policy actions.
        """
        others = actions if self.joint_actions == "replay" else self.actor(obs)  # replayed or greedy one-hot
        critic_view = self._critic_view(obs, others, alive)
        q_global = self.global_critic.forward_own_categories(*critic_view, self._team_nets)  # (batch, n, k)
        q_local = self.local_critic.forward_categories(obs, self.n_actions)  # (batch, n, k), first critic as TD3
        if self.decomposition == "sum":
            return q_global + self.local_weight * q_local
        spreads = self.policy.critic_spreads
        if update_spreads:
            mask = self.actor.action_mask
            batch = th.stack([own_move_spread(q_global, mask, alive), own_move_spread(q_local, mask, alive)])  # (2, n)
            spreads.copy_(running_spread(spreads, batch, SPREAD_MOMENTUM))
        return scaled_decomposition(q_global, q_local, self.local_weight, spreads, SPREAD_FLOOR)

    def learn(
        self: SelfDEMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DEMADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDEMADDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "global_critic",
            "global_critic_target",
            "global_critic2",
            "global_critic2_target",
            "local_critic",
            "local_critic_target",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        twin = ["global_critic2.optimizer"] if self.global_critics == "twin" else []
        return ["policy", "actor.optimizer", "global_critic.optimizer", *twin, "local_critic.optimizer"], []


def _check_decomposition(decomposition: str, local_weight: float) -> None:
    if decomposition not in DECOMPOSITIONS:
        raise ValueError(f"decomposition must be one of {DECOMPOSITIONS}, got {decomposition!r}")
    if decomposition == "scaled" and local_weight == 0:
        raise ValueError(
            "decomposition='scaled' weighs the local critic's scaled term by local_weight, and local_weight=0 leaves the "
            "global critic alone: give local_weight > 0, or decomposition='sum'"
        )


def _from_legacy(local_critic: str, local_critics: str) -> LocalCritics_:
    """``local_critics`` of the deprecated ``local_critic`` (a ``ValueError`` for an unknown one, or for both given)."""
    if local_critic not in LEGACY_LOCAL_CRITIC:
        raise ValueError(f"local_critic (deprecated: local_critics) must be 'ddpg' or 'td3', got {local_critic!r}")
    if local_critics != "twin" and LEGACY_LOCAL_CRITIC[local_critic] != local_critics:
        raise ValueError(f"local_critic={local_critic!r} and local_critics={local_critics!r} disagree; give local_critics")
    warnings.warn(
        f"local_critic={local_critic!r} is deprecated: use local_critics={LEGACY_LOCAL_CRITIC[local_critic]!r}",
        DeprecationWarning,
        stacklevel=3,
    )
    return LEGACY_LOCAL_CRITIC[local_critic]

"""Discrete actions as one-hot vectors and their straight-through Gumbel-softmax relaxation."""

import torch as th
from torch.nn import functional as F


def onehot_from_logits(logits: th.Tensor) -> th.Tensor:
    """
    The greedy action as a one-hot vector.

    :param logits: (..., k)
    :return: (..., k) float one-hot of the argmax
    """
    return F.one_hot(logits.argmax(dim=-1), logits.shape[-1]).to(logits.dtype)


def gumbel_max_onehot(logits: th.Tensor) -> th.Tensor:
    """
    A one-hot sample of the categorical distribution softmax(logits), by the Gumbel-max trick (no gradient).

    It is the forward value of ``gumbel_softmax(logits, T, hard=True)`` at any temperature T, without the softmax.

    :param logits: Unnormalised log-probabilities, (..., k)
    :return: (..., k) float one-hot of argmax(logits + Gumbel(0, 1) noise)
    """
    # Gumbel(0, 1) noise: -log(-log(U)), U ~ U[0, 1)
    return onehot_from_logits(logits - th.rand_like(logits).log_().neg_().log_())


def gumbel_softmax(logits: th.Tensor, temperature: float = 1.0, hard: bool = True) -> th.Tensor:
    """
    Gumbel-softmax sample (Jang et al. 2017; Maddison et al. 2017), as openai/maddpg relaxes discrete actions.

    ``hard=True`` is the straight-through estimator: the forward value is the one-hot of the sampled category
    (what the critic was trained on), the backward pass is the soft sample's gradient.

    :param logits: Unnormalised log-probabilities, (..., k)
    :param temperature: Softmax temperature (> 0); lower is closer to one-hot, with higher-variance gradients
    :param hard: Straight-through (one-hot forward) or soft
    :return: (..., k) relaxed one-hot sample, differentiable w.r.t. ``logits``
    """
    # Gumbel(0, 1) noise: -log(-log(U)), U ~ U[0, 1)
    gumbels = th.rand_like(logits).log_().neg_().log_().neg_()
    z = (logits + gumbels) / temperature
    # softmax written out (cheaper than F.softmax over k = 6 categories on a CPU)
    weights = (z - z.detach().amax(dim=-1, keepdim=True)).exp()
    soft = weights / weights.sum(dim=-1, keepdim=True)
    if not hard:
        return soft
    hard_sample = onehot_from_logits(z.detach())
    return hard_sample - soft.detach() + soft


def smoothed_target_actions(
    next_raw: th.Tensor, next_actions: th.Tensor, discrete: bool, noise_std: float, noise_clip: float
) -> th.Tensor:
    """
    TD3's target policy smoothing of the target actor's actions at s' (no gradient).

    Continuous actions get clipped Gaussian noise, ``clip(a' + clip(N(0, noise_std), -noise_clip, noise_clip), -1, 1)``.
    A discrete action is smoothed by sampling it: a one-hot sample of softmax(logits) (:func:`gumbel_max_onehot`),
    whatever ``noise_std``.

    :param next_raw: The target actor's logits (or pre-tanh outputs), (batch, n_agents, act_dim)
    :param next_actions: Its actions, ``to_action(next_raw)``, (batch, n_agents, act_dim)
    :param discrete: One-hot discrete actions, else continuous in [-1, 1]
    :param noise_std: Standard deviation of the Gaussian noise (continuous actions)
    :param noise_clip: Bound of the noise's absolute value (continuous actions)
    :return: (batch, n_agents, act_dim)
    """
    if discrete:
        return gumbel_max_onehot(next_raw)
    noise = th.randn_like(next_actions).mul_(noise_std).clamp_(-noise_clip, noise_clip)
    return (next_actions + noise).clamp(-1.0, 1.0)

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

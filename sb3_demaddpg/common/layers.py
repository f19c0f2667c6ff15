"""Agent-batched layers: the weights of all agents' networks of one kind stacked, one ``baddbmm`` per layer."""

import itertools
import math
from collections.abc import Iterable

import torch as th
from torch import nn


class BatchedLinear(nn.Module):
    """
    ``n_nets`` independent linear layers evaluated as one batched matmul.

    Input ``(n_nets, batch, in_features)``, output ``(n_nets, batch, out_features)``.
    Each net is initialised as ``nn.Linear`` would be (uniform in +-1/sqrt(in_features)).

    With ``input_mask`` (agents padded to a common width), net j is initialised as an ``nn.Linear`` of its own inputs
    (bound 1/sqrt(number of its real inputs)) and its weights on padded inputs are zero; ``output_mask`` zeroes the
    weights and biases of padded outputs. Padded inputs are zero, so their weights get no gradient and stay zero.

    :param n_nets: Number of stacked networks (one per agent, or 1 when parameters are shared)
    :param in_features: Input size
    :param out_features: Output size
    :param input_mask: (n_nets, in_features) or (in_features,) bool, False on padded inputs; None: all real
    :param output_mask: (n_nets, out_features) or (out_features,) bool, False on padded outputs; None: all real
    """

    def __init__(
        self,
        n_nets: int,
        in_features: int,
        out_features: int,
        input_mask: th.Tensor | None = None,
        output_mask: th.Tensor | None = None,
    ):
        super().__init__()
        self.n_nets = n_nets
        self.in_features = in_features
        self.out_features = out_features
        bound = 1.0 / math.sqrt(in_features)
        weight = th.empty(n_nets, in_features, out_features).uniform_(-bound, bound)
        bias = th.empty(n_nets, 1, out_features).uniform_(-bound, bound)
        if input_mask is not None:
            input_mask = input_mask.expand(n_nets, in_features)
            # each net's own fan-in: the bound 1/sqrt(its real inputs), the padded inputs' weights zero
            scale = (in_features / input_mask.sum(dim=1).clamp(min=1)).sqrt().view(n_nets, 1, 1)
            weight, bias = weight * scale * input_mask.unsqueeze(-1), bias * scale
        if output_mask is not None:
            output_mask = output_mask.expand(n_nets, out_features).unsqueeze(1)
            weight, bias = weight * output_mask, bias * output_mask
        self.weight = nn.Parameter(weight)
        self.bias = nn.Parameter(bias)

    def forward(self, x: th.Tensor) -> th.Tensor:
        # (n_nets, batch, in) @ (n_nets, in, out) + (n_nets, 1, out)
        return th.baddbmm(self.bias, x, self.weight)

    def forward_net(self, x: th.Tensor, index: int) -> th.Tensor:
        """One net alone, indexing the same stacked parameters: ``(batch, in) -> (batch, out)``."""
        return th.addmm(self.bias[index], x, self.weight[index])

    def extra_repr(self) -> str:
        return f"n_nets={self.n_nets}, in_features={self.in_features}, out_features={self.out_features}"


class BatchedMLP(nn.Module):
    """
    ``n_nets`` MLPs of one architecture, stacked: ``(n_nets, batch, in) -> (n_nets, batch, out)``.

    When ``n_nets == 1`` and the input has a leading dimension ``k > 1`` (shared parameters over ``k`` agents),
    the agents are folded into the batch, so one network serves all of them.

    :param n_nets: Number of stacked networks
    :param input_dim: Input size
    :param output_dim: Output size
    :param net_arch: Hidden layer sizes
    :param activation_fn: Activation after each hidden layer (none after the output layer)
    :param input_mask: False on padded inputs, (n_nets, input_dim) or (input_dim,) (``BatchedLinear``); None: none
    :param output_mask: False on padded outputs, (n_nets, output_dim) or (output_dim,); None: none
    """

    def __init__(
        self,
        n_nets: int,
        input_dim: int,
        output_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        input_mask: th.Tensor | None = None,
        output_mask: th.Tensor | None = None,
    ):
        super().__init__()
        self.n_nets = n_nets
        self.input_dim = input_dim
        self.output_dim = output_dim
        sizes = [input_dim, *net_arch, output_dim]
        modules: list[nn.Module] = []
        last = len(sizes) - 2
        for i in range(len(sizes) - 1):
            masks = (input_mask if i == 0 else None, output_mask if i == last else None)
            modules.append(BatchedLinear(n_nets, sizes[i], sizes[i + 1], *masks))
            if i < len(sizes) - 2:
                modules.append(activation_fn())
        self.net = nn.Sequential(*modules)

    @property
    def first_layer(self) -> BatchedLinear:
        """The first stacked linear layer, for callers that compute it themselves (see :meth:`forward_hidden`)."""
        first = self.net[0]
        assert isinstance(first, BatchedLinear)
        return first

    def forward(self, x: th.Tensor) -> th.Tensor:
        k, batch = x.shape[0], x.shape[1]
        if k == self.n_nets:
            return self.net(x)
        if self.n_nets != 1:
            raise ValueError(f"BatchedMLP with n_nets={self.n_nets} got an input with leading dimension {k}")
        # shared parameters: (k, batch, in) -> (1, k * batch, in) -> (k, batch, out)
        return self.net(x.reshape(1, k * batch, -1)).reshape(k, batch, -1)

    def forward_hidden(self, h: th.Tensor, n_first: int | None = None, nets: th.Tensor | None = None) -> th.Tensor:
        """
        The networks from the first layer's output (pre-activation) on, for callers that compute the first layer
        themselves (``CentralCritics.forward_own_action_replaced``, the critics' per-category values).

        :param h: First-layer outputs, (n_used, batch, hidden), or (k, batch, hidden) when ``n_used == 1``
        :param n_first: Evaluate only the first ``n_first`` stacked nets (default: all ``n_nets``)
        :param nets: Or evaluate net ``nets[j]`` on row j of ``h`` (int64, (k,)): e.g. each agent's team critic
        :return: (n_used or k, batch, output_dim)
        """
        if nets is not None:
            for module in itertools.islice(self.net, 1, None):
                if isinstance(module, BatchedLinear):
                    h = th.baddbmm(module.bias[nets], h, module.weight[nets])
                else:
                    h = module(h)
            return h
        n_used = self.n_nets if n_first is None else n_first
        if not 1 <= n_used <= self.n_nets:
            raise ValueError(f"n_first must be in [1, {self.n_nets}], got {n_first}")
        k, batch = h.shape[0], h.shape[1]
        if k != n_used:
            if n_used != 1:
                raise ValueError(f"BatchedMLP evaluating {n_used} nets got an input with leading dimension {k}")
            h = h.reshape(1, k * batch, -1)
        for module in itertools.islice(self.net, 1, None):
            if isinstance(module, BatchedLinear):
                h = th.baddbmm(module.bias[:n_used], h, module.weight[:n_used])
            else:
                h = module(h)
        return h.reshape(k, batch, -1)

    def forward_net(self, x: th.Tensor, index: int) -> th.Tensor:
        """
        Net ``index`` alone on ``(batch, in)``, a per-agent loop's building block (benchmarks, export).

        :param x: Input of one agent, shape (batch, input_dim)
        :param index: Which stacked net (0 when shared)
        """
        for module in self.net:
            x = module.forward_net(x, index) if isinstance(module, BatchedLinear) else module(x)
        return x

    def extract_net(self, index: int, input_dim: int | None = None, output_dim: int | None = None) -> nn.Sequential:
        """
        A plain ``nn.Sequential`` of ``nn.Linear`` copies of net ``index`` (self-contained, for export).

        :param index: Which stacked net
        :param input_dim: Keep the first ``input_dim`` inputs only (an agent padded to the common width); None: all
        :param output_dim: Keep the first ``output_dim`` outputs only; None: all
        """
        layers = [module for module in self.net if isinstance(module, BatchedLinear)]
        modules: list[nn.Module] = []
        for module in self.net:
            if isinstance(module, BatchedLinear):
                weight, bias = module.weight[index], module.bias[index, 0]  # (in, out), (out,)
                if module is layers[0] and input_dim is not None:
                    weight = weight[:input_dim]
                if module is layers[-1] and output_dim is not None:
                    weight, bias = weight[:, :output_dim], bias[:output_dim]
                linear = nn.Linear(weight.shape[0], weight.shape[1])
                with th.no_grad():
                    linear.weight.copy_(weight.T)
                    linear.bias.copy_(bias)
                modules.append(linear)
            else:
                modules.append(type(module)())
        return nn.Sequential(*modules)


@th.no_grad()
def clip_grad_norm_per_net(parameters: Iterable[nn.Parameter], max_norm: float, n_nets: int) -> th.Tensor:
    """
    Clip the gradient of each stacked net to ``max_norm``, its own norm, computed batched.

    Every parameter must have the net index as leading dimension (as ``BatchedLinear``'s do); net ``j``'s norm is over
    slice ``j`` of all of them, so this is ``torch.nn.utils.clip_grad_norm_`` applied per agent (openai/maddpg clips
    each agent's networks separately) without a loop over agents.

    :param parameters: Parameters of stacked networks
    :param max_norm: Largest allowed norm per net
    :param n_nets: Number of stacked nets (size of the leading dimension)
    :return: The norms before clipping, shape (n_nets,)
    """
    grads = [p.grad for p in parameters if p.grad is not None]
    if len(grads) == 0:
        return th.zeros(n_nets)
    # (n_nets,) squared norm of each net, summed over its parameters
    sq_norms = th.stack([g.reshape(n_nets, -1).pow(2).sum(dim=1) for g in grads]).sum(dim=0)
    norms = sq_norms.sqrt()
    coef = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(coef.view(n_nets, *([1] * (g.dim() - 1))))
    return norms

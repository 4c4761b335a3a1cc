"""Stacked MLPs: several networks of the same sizes evaluated together.

At these sizes (64-256 units, minibatches of 64-256) a CPU spends most of an update on
per-operator overhead, not arithmetic. Storing `members` networks as stacked weights makes each
layer one `baddbmm` for all of them, forward and backward, and gives the optimizer one tensor
per layer instead of one per network per layer.
"""

import math
from collections.abc import Callable

import torch
from torch import nn


class StackedMLP(nn.Module):
    """`members` independent MLPs with layer sizes `sizes` ([in, *hidden, out]).

    Weights are [members, fan_in, fan_out], biases [members, 1, fan_out]; each member is
    initialized like `nn.Linear` (uniform in +-1/sqrt(fan_in))."""

    def __init__(
        self, sizes: list[int], members: int, activation: Callable[[torch.Tensor], torch.Tensor]
    ):
        super().__init__()
        self.members = members
        self.activation = activation
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1 / math.sqrt(fan_in)
            self.weights.append(
                nn.Parameter(torch.empty(members, fan_in, fan_out).uniform_(-bound, bound))
            )
            self.biases.append(
                nn.Parameter(torch.empty(members, 1, fan_out).uniform_(-bound, bound))
            )
        self._refresh()

    def _refresh(self) -> None:
        # Plain lists of the layers: iterating a `ParameterList` measured ~30 us a forward. The
        # member-0 views share storage with the parameters, so in-place optimizer steps and
        # `load_state_dict` show through; moves, copies and assigning loads may swap storage,
        # so each of them refreshes the lists.
        self._layers = list(zip(self.weights, self.biases, strict=True))
        self._first_member = [(w.detach()[0], b.detach()[0]) for w, b in self._layers]

    def _apply(self, fn, recurse=True):
        module = super()._apply(fn, recurse)
        self._refresh()
        return module

    def __setstate__(self, state) -> None:  # copy.deepcopy and pickle
        super().__setstate__(state)
        self._refresh()

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._refresh()

    def forward(self, x: torch.Tensor, members: int | None = None) -> torch.Tensor:
        """All members (or the first `members`) on the same input [batch, in]:
        output [members, batch, out]."""
        members = members or self.members
        x = x.expand(members, *x.shape)
        last = len(self._layers) - 1
        for i, (weight, bias) in enumerate(self._layers):
            if members < self.members:  # a slice would cost a backward op per layer
                weight, bias = weight[:members], bias[:members]
            x = torch.baddbmm(bias, x, weight)
            if i < last:
                x = self.activation(x)
        return x

    def first_member(self, x: torch.Tensor) -> torch.Tensor:
        """Member 0 on [batch, in] without autograd, from plain-tensor views: the per-env-step
        path, where ops on `Parameter`s made a forward 3x slower (measured)."""
        last = len(self._first_member) - 1
        for i, (weight, bias) in enumerate(self._first_member):
            x = torch.addmm(bias, x, weight)
            if i < last:
                x = self.activation(x)
        return x

    @torch.no_grad()
    def orthogonal_(self, hidden_gain: float, last_gains: list[float]) -> "StackedMLP":
        """Orthogonal weights (`hidden_gain`, and `last_gains[m]` for member m's output layer),
        zero biases: the PPO initialization."""
        last = len(self._layers) - 1
        for i, (weight, bias) in enumerate(self._layers):
            for member in range(self.members):
                gain = last_gains[member] if i == last else hidden_gain
                nn.init.orthogonal_(weight[member], gain)
            bias.zero_()
        return self

"""Stacked MLPs: several networks of the same sizes evaluated together.

At these sizes (64-256 units, minibatches of 64-256) a CPU spends most of an update on
per-operator overhead, not arithmetic. Storing `members` networks as stacked weights makes each
layer one `baddbmm` for all of them, forward and backward, and gives the optimizer one tensor
per layer instead of one per network per layer.

Acting runs one observation per member at a time, where torch's per-operator overhead (~7 us
here) is most of the cost: `numpy_members` evaluates members in numpy instead, 26 vs 104 us
for a PPO policy step (measured).

`precision="bf16"` runs the hidden layers' matmuls of the updates in bfloat16 (AMX units on
CPU, tensor cores on CUDA) by explicit casts inside `StackedMLP.forward`, never by a global
autocast, which would also reach third-party code (TorchRL's GAE runs a conv1d). The output
layer runs in fp32: a bf16 output would resolve a Q-value of 300 only to about 2, and the
outputs feed losses, targets, rewards and statistics, all in fp32. Parameters and their
gradients and optimizer state stay fp32.
"""

import contextlib
import contextvars
import math
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from ail import compat

# name -> (torch function, in place on a layer's fresh output; numpy function)
ACTIVATIONS = {
    "tanh": (torch.tanh_, np.tanh),
    "relu": (torch.relu_, lambda x: np.maximum(x, 0)),
}


# name -> the hidden layers' matmul dtype; None: the parameters' own
PRECISIONS = {"fp32": None, "bf16": torch.bfloat16}
_HIDDEN_DTYPE = contextvars.ContextVar("hidden_dtype", default=None)


def native_bf16() -> bool:
    """Whether this CPU computes bf16 matmuls in hardware (AVX512-BF16 or AMX). Without it
    torch runs them through a fallback far slower than fp32 (measured on an AVX2 core: 1.3
    against 80 GFLOP/s), so `precision=bf16` pays only on such CPUs and on CUDA."""
    return any(compat.cpu_supports(feature) for feature in ("avx512_bf16", "amx_tile"))


@contextlib.contextmanager
def matmul_precision(precision: str):
    """Within it, stacked MLPs run their hidden layers' matmuls in `precision` (the updates);
    outside it, in their parameters' dtype (acting, evaluation)."""
    token = _HIDDEN_DTYPE.set(PRECISIONS[precision])
    try:
        yield
    finally:
        _HIDDEN_DTYPE.reset(token)


def host_array(tensor: torch.Tensor) -> np.ndarray:
    """A numpy view of a CPU tensor (in-place updates of the tensor show through), or a host
    copy of a GPU one."""
    return tensor.detach().cpu().numpy()


def _refresh_after_load(module: "StackedMLP", incompatible_keys) -> None:
    module._refresh()


class StackedMLP(nn.Module):
    """`members` independent MLPs with layer sizes `sizes` ([in, *hidden, out]).

    Weights are [members, fan_in, fan_out], biases [members, 1, fan_out]; each member is
    initialized like `nn.Linear` (uniform in +-1/sqrt(fan_in)), from `generators[m]` when
    given (one per member), else from torch's global generator."""

    def __init__(
        self,
        sizes: list[int],
        members: int,
        activation: str,
        generators: list[torch.Generator | None] | None = None,
    ):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.members = members
        self.activation, self.numpy_activation = ACTIVATIONS[activation]
        gens = generators or [None] * members
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1 / math.sqrt(fan_in)
            weight, bias = torch.empty(members, fan_in, fan_out), torch.empty(members, 1, fan_out)
            for m, g in enumerate(gens):
                weight[m].uniform_(-bound, bound, generator=g)
                bias[m].uniform_(-bound, bound, generator=g)
            self.weights.append(nn.Parameter(weight))
            self.biases.append(nn.Parameter(bias))
        # After the whole load: an assigning load replaces the parameters in the child lists.
        self.register_load_state_dict_post_hook(_refresh_after_load)
        self._refresh()

    def _refresh(self) -> None:
        # A plain list of the layers: iterating a `ParameterList` measured ~30 us a forward.
        # Moves, copies and assigning loads may replace the parameters, so each refreshes it.
        self._layers = list(zip(self.weights, self.biases, strict=True))

    def _apply(self, fn, recurse=True):
        module = super()._apply(fn, recurse)
        self._refresh()
        return module

    def __setstate__(self, state) -> None:  # copy.deepcopy and pickle
        super().__setstate__(state)
        self._refresh()

    def forward(self, x: torch.Tensor, rows: slice | None = None) -> torch.Tensor:
        """All members (or those `rows` selects) on the same input [batch, in], or each member
        on its own input [members, batch, in]: output [members, batch, out]."""
        # Only where asked: a slice costs a backward op per layer.
        layers = self._layers if rows is None else [(w[rows], b[rows]) for w, b in self._layers]
        if x.dim() == 2:
            x = x.expand(layers[0][0].shape[0], *x.shape)
        hidden_dtype = _HIDDEN_DTYPE.get()
        *hidden, (last_weight, last_bias) = layers
        for weight, bias in hidden:
            if hidden_dtype is not None:  # differentiable casts: the gradients reach fp32
                x, weight, bias = x.to(hidden_dtype), weight.to(hidden_dtype), bias.to(hidden_dtype)
            # in place: baddbmm's backward does not read its output, the activation's reads
            # only its own result, so no second [members, batch, hidden] tensor is made
            x = self.activation(torch.baddbmm(bias, x, weight))
        return torch.baddbmm(last_bias, x.to(last_bias.dtype), last_weight)

    def numpy_members(self, members: slice) -> Callable[[np.ndarray], np.ndarray]:
        """The members `members` selects, each on its own input, as a numpy function
        [k, in] -> [k, out] over the current weights (`host_array`: on a CPU, in-place
        updates show through)."""
        layers = [(host_array(w)[members], host_array(b)[members]) for w, b in self._layers]
        activation = self.numpy_activation
        *hidden, (last_weight, last_bias) = layers

        def forward(x: np.ndarray) -> np.ndarray:
            x = x[:, None, :]
            for weight, bias in hidden:
                x = activation(x @ weight + bias)
            return (x @ last_weight + last_bias)[:, 0, :]

        return forward

    @torch.no_grad()
    def orthogonal_(
        self,
        hidden_gain: float,
        last_gains: list[float],
        generators: list[torch.Generator | None] | None = None,
    ) -> "StackedMLP":
        """Orthogonal weights (`hidden_gain`, and `last_gains[m]` for member m's output layer),
        zero biases: the PPO initialization; member m's from `generators[m]` when given."""
        gens = generators or [None] * self.members
        last = len(self._layers) - 1
        for i, (weight, bias) in enumerate(self._layers):
            for member in range(self.members):
                gain = last_gains[member] if i == last else hidden_gain
                nn.init.orthogonal_(weight[member], gain, generator=gens[member])
            bias.zero_()
        return self

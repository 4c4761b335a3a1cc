"""Running mean/variance statistics, shared by the observation normalizer and the reward scaler."""

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from ail.networks import host_array


class RunningMeanStd(nn.Module):
    """Mean and variance of everything seen so far (parallel-variance merge of batches).

    Kept in float64 buffers so long runs do not lose precision; buffers travel with
    `state_dict`, so checkpoints hold them.
    """

    def __init__(self, shape: tuple[int, ...] | int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(0.0, dtype=torch.float64))

    @torch.no_grad()
    def update(self, batch: torch.Tensor) -> None:
        batch = batch.to(self.mean.device, torch.float64).reshape(-1, *self.mean.shape)
        n = batch.shape[0]
        if n == 0:
            return
        batch_mean = batch.mean(0)
        batch_var = batch.var(0, unbiased=False)
        total = self.count + n
        delta = batch_mean - self.mean
        m2 = self.var * self.count + batch_var * n + delta.square() * self.count * n / total
        self.mean.add_(delta * n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)


class ObservationNormalizer(RunningMeanStd):
    """(obs - mean) / std, clipped to +-clip: the one normalizer the policy, the critic(s) and
    the discriminator all see, so expert and policy observations are scaled alike."""

    def __init__(
        self, obs_dim: int, clip: float = 10.0, eps: float = 1e-8, max_count: int | None = None
    ):
        """`max_count`: the statistics learn from that many observations, then freeze."""
        super().__init__(obs_dim)
        self.clip = clip
        self.eps = eps
        self.max_count = max_count
        # float32 copies of the statistics, refreshed when they change: the policy applies
        # the normalizer at every env step, where float64 conversions would cost more than it.
        self.register_buffer("offset", torch.zeros(obs_dim), persistent=False)
        self.register_buffer("inv_scale", torch.ones(obs_dim), persistent=False)
        self._refresh()

    @torch.no_grad()
    def _refresh(self) -> None:
        self.offset.copy_(self.mean)
        self.inv_scale.copy_(torch.rsqrt(self.var + self.eps))

    def update(self, batch: torch.Tensor) -> None:
        if self.max_count is not None:
            batch = batch.reshape(-1, batch.shape[-1])[: max(self.max_count - int(self.count), 0)]
        super().update(batch)
        self._refresh()

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._refresh()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return ((obs - self.offset) * self.inv_scale).clamp(-self.clip, self.clip)

    def numpy_forward(self) -> Callable[[np.ndarray], np.ndarray]:
        """`forward` in numpy, for acting on one observation at a time (see `ail.networks`),
        over the current statistics (on a CPU, their updates show through)."""
        offset, inv_scale, clip = host_array(self.offset), host_array(self.inv_scale), self.clip
        return lambda obs: np.minimum(np.maximum((obs - offset) * inv_scale, -clip), clip)

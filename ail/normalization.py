"""Running mean/variance statistics, shared by the observation normalizer and the reward scaler."""

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from ail.networks import host_array


class RunningMeanStd(nn.Module):
    """Each member's mean and variance of everything it has seen (parallel-variance merge of
    batches): statistics [members, *shape].

    Kept in float64 buffers so long runs do not lose precision; buffers travel with
    `state_dict`, so checkpoints hold them.
    """

    def __init__(self, shape: tuple[int, ...] | int, members: int = 1):
        super().__init__()
        shape = (members, *((shape,) if isinstance(shape, int) else shape))
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.zeros(members, dtype=torch.float64))

    @torch.no_grad()
    def update(self, batch: torch.Tensor) -> None:
        """`batch`: [members, ..., *shape], each member's own samples."""
        members, *shape = self.mean.shape
        batch = batch.to(self.mean.device, torch.float64).reshape(members, -1, *shape)
        n = batch.shape[1]
        if n == 0:
            return
        batch_mean = batch.mean(1)
        batch_var = batch.var(1, unbiased=False)
        count = self.count.view(members, *[1] * len(shape))
        total = count + n
        delta = batch_mean - self.mean
        m2 = self.var * count + batch_var * n + delta.square() * count * n / total
        self.mean.add_(delta * n / total)
        self.var.copy_(m2 / total)
        self.count.add_(n)


class ObservationNormalizer(RunningMeanStd):
    """(obs - mean) / std, clipped to +-clip: the one normalizer the policy, the critic(s) and
    the discriminator all see, so expert and policy observations are scaled alike.

    With `absorbing` (see `ail.absorbing`) observations carry the absorbing indicator after
    their `obs_dim` features: it is passed through and never enters the statistics, and the
    absorbing state maps to itself (zeros, indicator 1) whatever the statistics."""

    def __init__(
        self,
        obs_dim: int,
        clip: float = 10.0,
        eps: float = 1e-8,
        max_count: int | None = None,
        members: int = 1,
        absorbing: bool = False,
    ):
        """`max_count`: the statistics learn from that many observations, then freeze."""
        super().__init__(obs_dim, members)
        self.clip = clip
        self.eps = eps
        self.max_count = max_count
        self.absorbing = absorbing
        # float32 copies of the statistics, refreshed when they change: the policy applies
        # the normalizer at every env step, where float64 conversions would cost more than it.
        self.register_buffer("offset", torch.zeros(members, obs_dim), persistent=False)
        self.register_buffer("inv_scale", torch.ones(members, obs_dim), persistent=False)
        self._refresh()

    @torch.no_grad()
    def _refresh(self) -> None:
        self.offset.copy_(self.mean)
        self.inv_scale.copy_(torch.rsqrt(self.var + self.eps))

    def update(self, batch: torch.Tensor) -> None:
        """`batch`: [members, ..., obs_dim (+ the indicator)]; members count in lockstep."""
        batch = batch[..., : self.mean.shape[-1]]
        if self.max_count is not None:
            batch = batch.reshape(len(self.count), -1, batch.shape[-1])
            batch = batch[:, : max(self.max_count - int(self.count[0]), 0)]
        super().update(batch)
        self._refresh()

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._refresh()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Each member's observations [members, ..., obs_dim] by its own statistics."""
        features = self.mean.shape[-1]
        view = (obs.shape[0], *[1] * (obs.dim() - 2), features)
        offset, inv_scale = self.offset.view(view), self.inv_scale.view(view)
        if not self.absorbing:
            return ((obs - offset) * inv_scale).clamp(-self.clip, self.clip)
        real, indicator = obs[..., :features], obs[..., features:]
        scaled = ((real - offset) * inv_scale).clamp(-self.clip, self.clip) * (1 - indicator)
        return torch.cat([scaled, indicator], dim=-1)

    def numpy_forward(self) -> Callable[[np.ndarray], np.ndarray]:
        """`forward` in numpy for one observation per member [members, obs_dim], for acting
        (see `ail.networks`), over the current statistics (on a CPU, updates show through).
        Acting sees real states only: an indicator is passed through."""
        offset, inv_scale, clip = host_array(self.offset), host_array(self.inv_scale), self.clip
        features = offset.shape[-1]

        def forward(obs: np.ndarray) -> np.ndarray:
            scaled = np.minimum(np.maximum((obs[..., :features] - offset) * inv_scale, -clip), clip)
            return (
                scaled if not self.absorbing else np.concatenate([scaled, obs[..., features:]], -1)
            )

        return forward

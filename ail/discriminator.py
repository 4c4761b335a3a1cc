"""The discriminator: one MLP on (observation, action), trained as a GAN classifier (`gan`) or
as a Wasserstein critic (`wgan`), both with a gradient penalty on interpolates.

Its raw output x is what the reward shapes read: for `gan`, sigmoid(x) = P(expert). The WGAN
critic's loss may read tanh(x) (`critic_squash`, as in the paper's code): the loss then gains
nothing from pushing x far from 0, so the sigmoid-based shapes do not saturate.

A population's discriminators are one `StackedMLP`, each member trained on its own policy and
expert samples: the loss is the sum of the members' losses, so each member's gradient is its
own loss's, and Adam's moments are elementwise.
"""

from collections.abc import Iterable

import torch
import torch.nn.functional as F
from torch import nn

from ail import members as members_
from ail.networks import StackedMLP
from ail.normalization import ObservationNormalizer

LOSSES = ("gan", "wgan")
CRITIC_SQUASHES = {"none": lambda x: x, "tanh": torch.tanh}


class Discriminator(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        obs_normalizer: ObservationNormalizer | None,
        loss: str,
        hidden_sizes: Iterable[int] = (100, 100),
        lr: float = 3e-4,
        gradient_penalty: float = 10.0,
        critic_squash: str = "none",
        generators: list[torch.Generator] | None = None,
    ):
        """`obs_normalizer`: the policy's, applied to both halves; None reads raw observations.
        `generators`: one per member (a population of one without them)."""
        super().__init__()
        if loss not in LOSSES:
            raise ValueError(f"discriminator loss must be one of {LOSSES}, got {loss!r}")
        if critic_squash not in CRITIC_SQUASHES:
            raise ValueError(
                f"critic_squash must be one of {sorted(CRITIC_SQUASHES)}, got {critic_squash!r}"
            )
        self.loss = loss
        self.gradient_penalty = gradient_penalty
        self.critic_squash = CRITIC_SQUASHES[critic_squash]
        # Shared with the policy, not owned: kept out of this module's parameters/state_dict.
        self._obs_normalizer = [obs_normalizer or nn.Identity()]
        self.generators = generators or members_.generators([0])
        self.net = StackedMLP(
            [obs_dim + action_dim, *hidden_sizes, 1], len(self.generators), "tanh", self.generators
        )
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=lr, fused=True)

    def inputs(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.cat([self._obs_normalizer[0](obs), action], dim=-1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The logit x for each member's (obs, action) pairs [members, n, ...]: [members, n, 1]."""
        return self.net(self.inputs(obs, action))

    def _penalty(self, expert_in: torch.Tensor, policy_in: torch.Tensor) -> torch.Tensor:
        """Each member's lambda * (||grad_z f(z)|| - 1)^2 at z between an expert and a policy
        pair, [members]."""
        alpha = members_.rand(self.generators, expert_in.shape[1], 1).to(expert_in.device)
        mixed = (alpha * expert_in + (1 - alpha) * policy_in).requires_grad_(True)
        (grad,) = torch.autograd.grad(self.net(mixed).sum(), mixed, create_graph=True)
        return self.gradient_penalty * (grad.norm(2, dim=-1) - 1).square().mean(-1)

    def update(
        self,
        policy_batches: Iterable[tuple[torch.Tensor, torch.Tensor]],
        expert_batches: Iterable[tuple[torch.Tensor, torch.Tensor]],
    ) -> list[dict[str, float]]:
        """One gradient step per (policy batch, expert batch) pair, each [members, n, ...];
        returns each member's mean metrics."""
        # Summed as one tensor and read once at the end: no host sync per gradient step.
        names = ("loss", "gradient_penalty", "d_expert", "d_policy")
        totals = torch.zeros(len(names), len(self.generators))
        steps = 0
        for (policy_obs, policy_act), (expert_obs, expert_act) in zip(
            policy_batches, expert_batches, strict=True
        ):
            expert_in = self.inputs(expert_obs, expert_act)
            policy_in = self.inputs(policy_obs, policy_act)
            # one forward pass for both halves
            expert_x, policy_x = self.net(torch.cat([expert_in, policy_in], dim=1)).split(
                [expert_in.shape[1], policy_in.shape[1]], dim=1
            )
            if self.loss == "gan":  # per member: mean over its samples
                loss = F.softplus(-expert_x).mean((1, 2)) + F.softplus(policy_x).mean((1, 2))
            else:  # Wasserstein critic: maximize E_expert[f] - E_policy[f]
                squash = self.critic_squash
                loss = squash(policy_x).mean((1, 2)) - squash(expert_x).mean((1, 2))
            penalty = self._penalty(expert_in, policy_in)
            self.optimizer.zero_grad(set_to_none=True)
            (loss + penalty).sum().backward()
            self.optimizer.step()
            with torch.no_grad():
                d_expert = torch.sigmoid(expert_x).mean((1, 2))
                d_policy = torch.sigmoid(policy_x).mean((1, 2))
                step = torch.stack([loss, penalty, d_expert, d_policy])
                totals = totals.to(step.device) + step
            steps += 1
        means = (totals / max(steps, 1)).T.tolist()
        return [
            {f"discriminator/{k}": v for k, v in zip(names, member, strict=True)}
            for member in means
        ]

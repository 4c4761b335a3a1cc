"""PPO generator: clipped PPO on relabelled rollouts, with TorchRL's `GAE`.

Bootstrapping follows TorchRL's GAE: a transition with ("next", "terminated") gets no value of
the next state; one that is only truncated (the time limit) bootstraps from V(next obs), and
"done" cuts the advantage trace either way.

The policy is a tanh-squashed Gaussian written on plain tensors: the collector calls it once per
env step, where TorchRL's `ProbabilisticActor` + `TanhNormal` measured about 1 ms a call. The
pre-squash sample is kept with each transition, so the update's log-probabilities need no atanh.
"""

import math

import gymnasium as gym
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives.value import GAE

from ail.config import PPOConfig
from ail.envs import ActionBounds
from ail.normalization import ObservationNormalizer

MIN_SCALE = 1e-4
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def orthogonal_init(mlp: nn.Module, last_gain: float) -> nn.Module:
    """Orthogonal weights (gain sqrt 2, `last_gain` for the output layer), zero biases."""
    linears = [m for m in mlp.modules() if isinstance(m, nn.Linear)]
    for layer in linears:
        gain = last_gain if layer is linears[-1] else math.sqrt(2)
        nn.init.orthogonal_(layer.weight, gain)
        nn.init.zeros_(layer.bias)
    return mlp


class PPO:
    """Clipped PPO with a tanh-squashed Gaussian policy (state-independent std) and a value MLP."""

    def __init__(
        self,
        cfg: PPOConfig,
        obs_dim: int,
        action_space: gym.spaces.Box,
        obs_normalizer: ObservationNormalizer,
        total_steps: int,
        device: torch.device,
    ):
        self.cfg = cfg
        self.total_steps = total_steps
        self.frames_per_batch = cfg.rollout_steps
        self.device = device
        action_dim = action_space.shape[0]
        hidden = list(cfg.hidden_sizes)
        policy_mlp = MLP(obs_dim, action_dim, num_cells=hidden, activation_class=nn.Tanh)
        value_mlp = MLP(obs_dim, 1, num_cells=hidden, activation_class=nn.Tanh)
        self.obs_normalizer = obs_normalizer
        # The MLPs read normalized observations; `actor_net`/`value_net` read raw ones.
        self.policy_mlp = orthogonal_init(policy_mlp, 0.01).to(device)
        self.value_mlp = orthogonal_init(value_mlp, 1.0).to(device)
        self.actor_net = nn.Sequential(obs_normalizer, self.policy_mlp)
        self.value_net = nn.Sequential(obs_normalizer, self.value_mlp)
        self.log_std = nn.Parameter(torch.zeros(action_dim, device=device))
        self.bounds = ActionBounds(action_space, device)
        self.advantage = GAE(
            gamma=cfg.gamma,
            lmbda=cfg.gae_lambda,
            value_network=ValueOperator(self.value_net, in_keys=["observation"]),
            average_gae=False,
        )
        self.optimizer = torch.optim.Adam(self.parameters(), lr=cfg.lr, eps=1e-5, fused=True)
        self.rollout: TensorDict | None = None

    def parameters(self) -> list[nn.Parameter]:
        """The trained parameters: actor, log-std, critic."""
        return [*self.actor_net.parameters(), self.log_std, *self.value_net.parameters()]

    def scale(self) -> torch.Tensor:
        return self.log_std.exp().clamp_min(MIN_SCALE)

    def log_prob(self, loc: torch.Tensor, preactivation: torch.Tensor) -> torch.Tensor:
        """Log-density of the squashed action: Normal(loc, std) at the pre-squash sample, minus
        the log-Jacobian of the tanh and of the affine map onto the bounds."""
        log_scale = self.log_std.clamp_min(math.log(MIN_SCALE))  # = log(self.scale())
        z = (preactivation - loc) / log_scale.exp()
        gaussian = -0.5 * z.square() - log_scale - HALF_LOG_2PI
        # log(1 - tanh(u)^2), written to stay finite for large |u|
        log_dtanh = 2 * (math.log(2) - preactivation - nn.functional.softplus(-2 * preactivation))
        log_jacobian = log_dtanh + torch.log(self.bounds.half_range)
        return (gaussian - log_jacobian).sum(-1)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action: the squashed mean."""
        return self.bounds.squash(self.actor_net(obs.to(self.device)))

    @torch.no_grad()
    def explore(self, obs: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """A sampled action, with its pre-squash sample (its log-probability is computed for
        the whole rollout in `add`: the policy does not change during collection)."""
        loc = self.actor_net(obs)
        preactivation = torch.addcmul(loc, self.scale(), torch.randn_like(loc))
        return self.bounds.squash(preactivation), {"preactivation": preactivation}

    @property
    def gamma(self) -> float:
        return self.cfg.gamma

    @torch.no_grad()
    def add(self, batch: TensorDict) -> None:
        """Keep the rollout just collected (PPO learns from it alone), with the behaviour
        policy's log-probabilities."""
        loc = self.actor_net(batch["observation"])
        batch["sample_log_prob"] = self.log_prob(loc, batch["preactivation"])
        self.rollout = batch

    def policy_batches(self, batch_size: int, count: int):
        """`count` (obs, action) minibatches from shuffled passes over the rollout."""
        obs = self.rollout["observation"].reshape(-1, self.rollout["observation"].shape[-1])
        act = self.rollout["action"].reshape(-1, self.rollout["action"].shape[-1])
        given = 0
        while given < count:
            for idx in torch.randperm(obs.shape[0], device=obs.device).split(batch_size):
                if given == count or len(idx) < batch_size:
                    break
                given += 1
                yield obs[idx], act[idx]

    def losses(self, normalized_obs, preactivation, old_log_prob, advantage, value_target):
        """Clipped surrogate, value and (sample-estimated) entropy losses of one minibatch."""
        cfg = self.cfg
        loc = self.policy_mlp(normalized_obs)
        log_prob = self.log_prob(loc, preactivation)
        ratio = (log_prob - old_log_prob).exp()
        clipped = ratio.clamp(1 - cfg.clip_epsilon, 1 + cfg.clip_epsilon)
        actor_loss = -torch.min(ratio * advantage, clipped * advantage).mean()
        value = self.value_mlp(normalized_obs).squeeze(-1)
        critic_loss = cfg.value_coef * (value - value_target).square()
        total = actor_loss + critic_loss.mean()
        if cfg.entropy_coef > 0:  # a tanh-Gaussian has no closed-form entropy
            sample = torch.addcmul(loc, self.scale(), torch.randn_like(loc))
            total = total + cfg.entropy_coef * self.log_prob(loc, sample).mean()
        approx_kl = (old_log_prob - log_prob).mean()
        return total, actor_loss, critic_loss.mean(), approx_kl

    def update(self, reward_fn, steps_done: int) -> dict[str, float]:
        """Relabel the rollout's rewards, compute GAE, then epochs x minibatches of clipped PPO."""
        cfg, batch = self.cfg, self.rollout
        if cfg.anneal_lr:
            for group in self.optimizer.param_groups:
                # Kostrikov: the first update uses the full rate, the last ~lr / updates.
                done_before = steps_done - batch.numel()
                group["lr"] = cfg.lr * max(1.0 - done_before / self.total_steps, 0.0)
        batch["next", "reward"] = reward_fn(batch)
        with torch.no_grad():
            self.advantage(batch)
        flat = batch.reshape(-1)
        advantage = flat["advantage"].squeeze(-1)
        columns = (
            self.obs_normalizer(flat["observation"]),  # fixed during the update: apply it once
            flat["preactivation"],
            flat["sample_log_prob"],
            (advantage - advantage.mean()) / (advantage.std() + 1e-8),
            flat["value_target"].squeeze(-1),
        )
        sums = torch.zeros(3, device=self.device)
        updates = 0
        for _ in range(cfg.epochs):
            for idx in torch.randperm(flat.shape[0], device=self.device).chunk(cfg.minibatches):
                total, *parts = self.losses(*(column[idx] for column in columns))
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                nn.utils.clip_grad_norm_(self.parameters(), cfg.max_grad_norm, foreach=True)
                self.optimizer.step()
                sums += torch.stack(parts).detach()
                updates += 1
        actor, critic, kl = (sums / updates).tolist()
        return {"rl/actor_loss": actor, "rl/critic_loss": critic, "rl/approx_kl": kl}

    def state_dict(self, with_data: bool = True) -> dict:
        """Networks and optimizer; PPO keeps no data between iterations."""
        return {
            "actor": self.actor_net.state_dict(),
            "log_std": self.log_std.detach().clone(),
            "critic": self.value_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor_net.load_state_dict(state["actor"])
        with torch.no_grad():
            self.log_std.copy_(state["log_std"])
        self.value_net.load_state_dict(state["critic"])
        self.optimizer.load_state_dict(state["optimizer"])

"""PPO generator from TorchRL pieces: `ClipPPOLoss` and `GAE` on relabelled rollouts.

Bootstrapping follows TorchRL's GAE: a transition with ("next", "terminated") gets no value of
the next state; one that is only truncated (the time limit) bootstraps from V(next obs), and
"done" cuts the advantage trace either way.
"""

import math

import torch
from tensordict import TensorDict
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from ail.config import PPOConfig
from ail.normalization import ObservationNormalizer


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
        action_spec,
        obs_normalizer: ObservationNormalizer,
        total_steps: int,
        device: torch.device,
    ):
        self.cfg = cfg
        self.total_steps = total_steps
        self.frames_per_batch = cfg.rollout_steps
        action_dim = action_spec.shape[-1]
        policy_mlp = MLP(
            obs_dim, action_dim, num_cells=list(cfg.hidden_sizes), activation_class=nn.Tanh
        )
        value_mlp = MLP(obs_dim, 1, num_cells=list(cfg.hidden_sizes), activation_class=nn.Tanh)
        policy_net = nn.Sequential(
            obs_normalizer,
            orthogonal_init(policy_mlp, 0.01),
            AddStateIndependentNormalScale(action_dim),
        ).to(device)
        self._policy_net = policy_net  # for `act`, which skips the TensorDict machinery
        self._low, self._high = action_spec.space.low.to(device), action_spec.space.high.to(device)
        self.policy = ProbabilisticActor(
            TensorDictModule(policy_net, in_keys=["observation"], out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"],
            spec=action_spec,
            distribution_class=TanhNormal,
            distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
            return_log_prob=True,
        )
        self.critic = ValueOperator(
            nn.Sequential(obs_normalizer, orthogonal_init(value_mlp, 1.0)).to(device),
            in_keys=["observation"],
        )
        self.advantage = GAE(
            gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=self.critic, average_gae=False
        )
        self.loss = ClipPPOLoss(
            self.policy,
            self.critic,
            clip_epsilon=cfg.clip_epsilon,
            entropy_bonus=cfg.entropy_coef > 0,
            entropy_coeff=cfg.entropy_coef,
            critic_coeff=cfg.value_coef,
            loss_critic_type="l2",
            normalize_advantage=False,  # normalized over the whole rollout in `update`
        )
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=cfg.lr, eps=1e-5)
        self.rollout: TensorDict | None = None

    def parameters(self):
        """The trained parameters (actor and critic)."""
        return self.loss.parameters()

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action, as TanhNormal's: tanh(loc) mapped onto the bounds."""
        loc, _ = self._policy_net(obs.to(self._low.device))
        return self._low + (self._high - self._low) * (torch.tanh(loc) + 1) / 2

    @property
    def gamma(self) -> float:
        return self.cfg.gamma

    def add(self, batch: TensorDict) -> None:
        """Keep the rollout just collected: PPO learns from it alone."""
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
        advantage = batch["advantage"]
        batch["advantage"] = (advantage - advantage.mean()) / (advantage.std() + 1e-8)

        flat = batch.reshape(-1)
        sums = {"rl/actor_loss": 0.0, "rl/critic_loss": 0.0, "rl/approx_kl": 0.0}
        updates = 0
        for _ in range(cfg.epochs):
            for idx in torch.randperm(flat.shape[0], device=flat.device).chunk(cfg.minibatches):
                losses = self.loss(flat[idx])
                total = losses["loss_objective"] + losses["loss_critic"]
                if "loss_entropy" in losses.keys():
                    total = total + losses["loss_entropy"]
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                nn.utils.clip_grad_norm_(self.loss.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                sums["rl/actor_loss"] += losses["loss_objective"].detach()
                sums["rl/critic_loss"] += losses["loss_critic"].detach()
                sums["rl/approx_kl"] += losses["kl_approx"].detach()
                updates += 1
        return {k: float(v) / updates for k, v in sums.items()}

    def state_dict(self, with_data: bool = True) -> dict:
        """Networks and optimizer; PPO keeps no data between iterations."""
        return {"loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])

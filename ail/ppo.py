"""PPO generator: clipped PPO on relabelled rollouts, with TorchRL's functional GAE.

Bootstrapping follows TorchRL's GAE: a transition with ("next", "terminated") gets no value of
the next state; one that is only truncated (the time limit) bootstraps from V(next obs), and
"done" cuts the advantage trace either way. With absorbing states (`ail.absorbing`) a
terminated transition bootstraps too, from the absorbing state's value (see `advantages`).

Written on plain tensors for speed on a CPU, where per-operator overhead dominates at these
sizes: the policy runs once per env step (TorchRL's `ProbabilisticActor` + `TanhNormal` measured
about 1 ms a call; acting here is numpy, see `acting_policy`), and an update is 320 minibatch
steps per rollout. The policy and value MLPs of every member are one `StackedMLP` (one batched
matmul per layer for all), and the tanh-Gaussian keeps its pre-squash sample with each
transition (no atanh), at which the tanh's Jacobian does not depend on the policy and cancels
in PPO's ratio.

A population's members (see `ail.members`) each have their own rows of every tensor, their own
minibatch order and exploration noise, advantage normalization and gradient-norm clipping; the
loss is the sum of the members' losses, so each member's gradient is its own.
"""

import math

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.objectives.value.functional import vec_generalized_advantage_estimate

from ail import members as members_
from ail.absorbing import absorbing_sample
from ail.config import ConfigError, PPOConfig
from ail.envs import ActionBounds, Policy
from ail.networks import StackedMLP, host_array
from ail.normalization import ObservationNormalizer

MIN_SCALE = 1e-4
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
# Each member has two networks in the stack, at rows 2m (its policy) and 2m + 1 (its value,
# the first output).
POLICY, VALUE = 0, 1


def clip_ppo_loss_kwargs(cfg: PPOConfig) -> dict:
    """TorchRL `ClipPPOLoss` settings with this config's maths (the oracle in the tests, the
    comparison in `make bench`)."""
    return {
        "clip_epsilon": cfg.clip_epsilon,
        "entropy_bonus": False,
        "critic_coeff": 0.5 * cfg.value_coef,  # TorchRL's "l2" has no 1/2
        "loss_critic_type": "l2",
        "clip_value": cfg.clip_value_loss,  # True: clipped to clip_epsilon, as here
    }


def scale_of(log_std: torch.Tensor) -> torch.Tensor:
    """The Gaussian's std, floored at MIN_SCALE."""
    return log_std.exp().clamp_min(MIN_SCALE)


class PPO:
    """Clipped PPO with a tanh-squashed Gaussian policy (state-independent std) and a value MLP,
    both reading normalized observations."""

    def __init__(
        self,
        cfg: PPOConfig,
        obs_dim: int,
        action_space: gym.spaces.Box,
        obs_normalizer: ObservationNormalizer,
        total_steps: int,
        device: torch.device,
        generators: list[torch.Generator] | None = None,
        absorbing: bool = False,
    ):
        """`generators`: one per member (a population of one without them). `absorbing`:
        observations end in the absorbing indicator (see `ail.absorbing`)."""
        self.cfg = cfg
        self.obs_dim, self.absorbing = obs_dim, absorbing
        self.generators = generators or members_.generators([0])
        self.members = members = len(self.generators)
        # the learning rate's decay horizon: the run's budget unless `lr_horizon` says otherwise
        self.lr_horizon = cfg.lr_horizon or total_steps
        self.frames_per_batch = cfg.rollout_steps
        self.device = device
        action_dim = action_space.shape[0]
        self.obs_normalizer = obs_normalizer
        # Orthogonal init as in Kostrikov's PPO: gain sqrt 2, output layers 1 for the policy's
        # mean and sqrt 2 for the value.
        per_network = [g for g in self.generators for _ in (POLICY, VALUE)]
        sizes = [obs_dim, *cfg.hidden_sizes, action_dim]
        self.networks = StackedMLP(sizes, 2 * members, "tanh", per_network)
        self.networks.orthogonal_(
            math.sqrt(2), last_gains=[1.0, math.sqrt(2)] * members, generators=per_network
        ).to(device)
        self.log_std = nn.Parameter(torch.zeros(members, 1, action_dim, device=device))
        self.bounds = ActionBounds(action_space, device)
        self.optimizer = torch.optim.Adam(self.parameters(), lr=cfg.lr, eps=1e-5, fused=True)
        self.rollout: TensorDict | None = None

    def parameters(self) -> list[nn.Parameter]:
        """The trained parameters: policy and value layers, log-std."""
        return [*self.networks.parameters(), self.log_std]

    def forward(self, normalized_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each member's pre-squash mean [members, batch, action_dim] and value
        [members, batch] for its normalized observations [members, batch, obs_dim]."""
        out = self.networks(normalized_obs.repeat_interleave(2, dim=0))
        out = out.view(self.members, 2, *out.shape[1:])
        return out[:, POLICY], out[:, VALUE, :, 0]

    def loc(self, obs: torch.Tensor) -> torch.Tensor:
        """The policy's pre-squash mean for raw observations [members, batch, obs_dim]."""
        return self.forward(self.obs_normalizer(obs))[0]

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """V(s) for raw observations [members, batch, obs_dim], [members, batch]."""
        return self.forward(self.obs_normalizer(obs))[1]

    def gaussian_log_prob(self, loc: torch.Tensor, preactivation: torch.Tensor) -> torch.Tensor:
        """log Normal(preactivation; loc, std), summed over action dims."""
        log_scale = self.log_std.clamp_min(math.log(MIN_SCALE))  # = log(scale_of(log_std))
        z = (preactivation - loc) / log_scale.exp()
        return (-0.5 * z.square() - log_scale - HALF_LOG_2PI).sum(-1)

    def log_jacobian(self, preactivation: torch.Tensor) -> torch.Tensor:
        """log |d action / d preactivation| of the tanh and the affine map onto the bounds."""
        # log(1 - tanh(u)^2), written to stay finite for large |u|
        log_dtanh = 2 * (math.log(2) - preactivation - nn.functional.softplus(-2 * preactivation))
        return (log_dtanh + torch.log(self.bounds.half_range)).sum(-1)

    def log_prob(self, loc: torch.Tensor, preactivation: torch.Tensor) -> torch.Tensor:
        """Log-density of the squashed action, whose pre-squash sample is `preactivation`."""
        return self.gaussian_log_prob(loc, preactivation) - self.log_jacobian(preactivation)

    def acting_policy(self, explore: bool) -> Policy:
        """Every member's policy on its one observation, in numpy over the current weights
        (see `ail.networks`; the weights do not change while it acts). Exploring samples the
        tanh-Gaussian (noise from each member's generator) and keeps the pre-squash sample with
        the transition, whose log-probability `add` computes for the whole rollout; otherwise
        the action is the squashed mean."""
        normalize = self.obs_normalizer.numpy_forward()
        policy = self.networks.numpy_members(slice(POLICY, None, 2))
        squash = self.bounds.numpy_squash()
        scale = host_array(scale_of(self.log_std))[:, 0]
        action_dim = scale.shape[-1]

        def explore_step(obs: np.ndarray):
            noise = members_.randn(self.generators, action_dim).numpy()
            preactivation = policy(normalize(obs)) + scale * noise
            return squash(preactivation), {"preactivation": preactivation}

        def act_step(obs: np.ndarray):
            return squash(policy(normalize(obs))), {}

        return explore_step if explore else act_step

    @property
    def gamma(self) -> float:
        return self.cfg.gamma

    @property
    def learning(self) -> bool:
        return True  # every rollout trains

    @torch.no_grad()
    def add(self, batch: TensorDict) -> None:
        """Keep the rollout just collected (PPO learns from it alone), with the behaviour
        policy's Gaussian log-probabilities of the pre-squash samples: the tanh's Jacobian at
        a sample is the same under every policy, so the probability ratio needs only them."""
        batch["gaussian_log_prob"] = self.gaussian_log_prob(
            self.loc(batch["observation"]), batch["preactivation"]
        )
        self.rollout = batch

    def policy_batches(self, batch_size: int, count: int):
        """`count` (obs, action) minibatches [members, batch_size, ...] from shuffled passes
        over each member's rollout; with absorbing states, the rollout and one absorbing
        sample (s_a, zero action) per terminated step."""
        obs, act = self.rollout["observation"], self.rollout["action"]
        steps = obs.shape[1]
        extra = [0] * self.members
        if self.absorbing:
            extra = self.rollout["next", "terminated"].reshape(self.members, -1).sum(1).tolist()
            s_a = self.absorbing_sample()  # row `steps` stands for every absorbing row
            obs = torch.cat([obs, s_a["observation"]], dim=1)
            act = torch.cat([act, s_a["action"]], dim=1)
        if steps + min(extra) < batch_size:  # a setting's error, one line (ail.train.main)
            raise ConfigError(
                f"a discriminator batch is {batch_size} samples of the policy's rollout of "
                f"rl.rollout_steps={steps}: raise rl.rollout_steps or lower "
                "discriminator.batch_size"
            )
        sizes = [steps + rows for rows in extra]  # an absorbing row's index is steps or more
        for idx in members_.shuffled_batches(self.generators, sizes, batch_size, count):
            idx = idx.clamp_max(steps)
            yield members_.gather_rows(obs, idx), members_.gather_rows(act, idx)

    def absorbing_sample(self) -> TensorDict:
        """Each member's (s_a, zero action), [members, 1]."""
        action_dim = self.log_std.shape[-1]
        return absorbing_sample(self.obs_dim, action_dim, self.members, self.device)

    @torch.no_grad()
    def advantages(
        self, batch: TensorDict, absorbing_reward: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """GAE advantages and value targets of each member's time-ordered rollout, each
        [members, time, 1].

        With `absorbing_reward` r(s_a) [members, 1, 1] (the learner's reward, normalized as
        every reward), a terminated step is not terminal: it bootstraps from the absorbing
        state's value V(s_a) = r(s_a) / (1 - gamma), the geometric sum of its reward (s_a
        only leads to itself), in place of V(next obs); so its TD error is
        r + gamma * V(s_a) - V(s) and its value target r + gamma * V(s_a) + the trace after it.
        "done" still cuts the trace, as the rollout's next step starts a new episode. The value
        network never learns V(s_a): it is known in closed form."""
        obs, next_obs = batch["observation"], batch["next", "observation"]
        time_steps = obs.shape[1]
        values = self.value(torch.cat([obs, next_obs], dim=1)).unsqueeze(-1)  # one forward
        next_values, terminated = values[:, time_steps:], batch["next", "terminated"]
        if absorbing_reward is not None:
            absorbing_value = absorbing_reward / (1 - self.cfg.gamma)
            next_values = torch.where(terminated, absorbing_value, next_values)
            terminated = torch.zeros_like(terminated)
        return vec_generalized_advantage_estimate(
            self.cfg.gamma,
            self.cfg.gae_lambda,
            state_value=values[:, :time_steps],
            next_state_value=next_values,
            reward=batch["next", "reward"],
            done=batch["next", "done"],
            terminated=terminated,
        )

    def losses(self, normalized_obs, preactivation, old_log_prob, advantage, target, old_value):
        """Each member's loss to minimize (the clipped surrogate plus the value loss, and with
        `entropy_coef` the sample-estimated entropy bonus), its surrogate loss, its value loss
        and the approximate KL of one minibatch [members, batch, ...], as [members] tensors;
        the log-probabilities are the Gaussian parts (see `add`). The value loss is half the
        squared error, with
        `clip_value_loss` the larger of it and that of the value clipped to within
        clip_epsilon of the rollout's (Kostrikov's and baselines' PPO)."""
        cfg = self.cfg
        loc, value = self.forward(normalized_obs)
        log_prob = self.gaussian_log_prob(loc, preactivation)
        ratio = (log_prob - old_log_prob).exp()
        clipped = ratio.clamp(1 - cfg.clip_epsilon, 1 + cfg.clip_epsilon)
        actor_loss = -torch.min(ratio * advantage, clipped * advantage).mean(-1)
        value_error = (value - target).square()
        if cfg.clip_value_loss:
            clipped_value = old_value + (value - old_value).clamp(
                -cfg.clip_epsilon, cfg.clip_epsilon
            )
            value_error = torch.max(value_error, (clipped_value - target).square())
        critic_loss = cfg.value_coef * 0.5 * value_error.mean(-1)
        total = actor_loss + critic_loss
        if cfg.entropy_coef > 0:  # a tanh-Gaussian has no closed-form entropy
            noise = members_.randn(self.generators, *loc.shape[1:]).to(loc.device)
            sample = torch.addcmul(loc, scale_of(self.log_std), noise)
            total = total + cfg.entropy_coef * self.log_prob(loc, sample).mean(-1)
        approx_kl = (old_log_prob - log_prob.detach()).mean(-1)
        return total, actor_loss, critic_loss, approx_kl

    def update(self, reward_fn, steps_done: int) -> list[dict[str, float]]:
        """Relabel the rollout's rewards, compute GAE, then epochs x minibatches of clipped PPO;
        each member's mean losses."""
        cfg, batch = self.cfg, self.rollout
        if cfg.anneal_lr:
            for group in self.optimizer.param_groups:
                # Kostrikov: the first update uses the full rate, the last ~lr / updates.
                done_before = steps_done - batch.shape[1]
                group["lr"] = cfg.lr * max(1.0 - done_before / self.lr_horizon, 0.0)
        batch["next", "reward"] = reward_fn(batch)
        absorbing_reward = reward_fn(self.absorbing_sample()) if self.absorbing else None
        advantage, value_target = self.advantages(batch, absorbing_reward)
        old_value = value_target - advantage  # GAE's target is advantage + V(s)
        mean, std = advantage.mean(1, keepdim=True), advantage.std(1, keepdim=True)
        advantage = (advantage - mean) / (std + 1e-8)
        with torch.no_grad():
            columns = [  # all fixed during the update: one table, one gather per minibatch
                self.obs_normalizer(batch["observation"]),
                batch["preactivation"],
                batch["gaussian_log_prob"].unsqueeze(-1),
                advantage,
                value_target,
                old_value,
            ]
        widths = [column.shape[-1] for column in columns]
        table = torch.cat(columns, dim=-1)
        sums = torch.zeros(3, self.members, device=self.device)
        updates = 0
        for _ in range(cfg.epochs):
            order = members_.randperm(self.generators, table.shape[1])
            for idx in order.chunk(cfg.minibatches, dim=1):
                minibatch = members_.gather_rows(table, idx)
                obs, pre, *scalars = minibatch.split(widths, dim=-1)
                total, *parts = self.losses(obs, pre, *(x.squeeze(-1) for x in scalars))
                self.optimizer.zero_grad(set_to_none=True)
                total.sum().backward()
                members_.clip_grad_norm_per_member_(
                    self.parameters(), cfg.max_grad_norm, self.members
                )
                self.optimizer.step()
                sums += torch.stack(parts).detach()
                updates += 1
        actor, critic, kl = (sums / updates).tolist()
        return [
            {"rl/actor_loss": a, "rl/critic_loss": c, "rl/approx_kl": k}
            for a, c, k in zip(actor, critic, kl, strict=True)
        ]

    def policy_state_dict(self) -> dict:
        """What acting needs: the policy (stacked with the value) and its log-std."""
        return {"networks": self.networks.state_dict(), "log_std": self.log_std.detach().clone()}

    def load_policy_state_dict(self, state: dict) -> None:
        self.networks.load_state_dict(state["networks"])
        with torch.no_grad():
            self.log_std.copy_(state["log_std"])

    def state_dict(self, with_data: bool = True) -> dict:
        """Networks and optimizer; PPO keeps no data between iterations."""
        return {
            "networks": self.networks.state_dict(),
            "log_std": self.log_std.detach().clone(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.load_policy_state_dict(state)
        self.optimizer.load_state_dict(state["optimizer"])

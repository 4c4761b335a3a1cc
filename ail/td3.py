"""TD3 generator: the update on plain tensors around TorchRL's TensorDict replay buffer.

As in Fujimoto et al.'s TD3, the networks read raw observations (the shared observation
normalizer still feeds the discriminator). The replay buffer keeps the environment's reward;
the learner's reward is computed for each sampled minibatch by `reward_fn` at update time, so it
always reflects the current discriminator. Targets bootstrap unless ("next", "terminated").

The update avoids TensorDict plumbing on purpose: it runs once per env step, and `make bench`
measured TorchRL's `TD3Loss` at about half the rate of the same maths on plain tensors. The
twin critics are one `StackedMLP` (each layer a single batched matmul for both), the
optimizers are fused, and the soft target update is one foreach call.

TD3 trains one member at a time (a population of one, drawing from torch's global generator):
at the loop's boundary its transitions carry the member dimension of size 1.
"""

import copy

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import MLP

from ail.config import TD3Config
from ail.envs import ActionBounds, Policy
from ail.networks import StackedMLP
from ail.normalization import ObservationNormalizer

STORED_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


def q_values(critic: StackedMLP, obs, action, members: int | None = None) -> torch.Tensor:
    """Q(obs, action) of each critic, [members, batch]; `members=1` evaluates only the first."""
    return critic(torch.cat([obs, action], dim=-1), members).squeeze(-1)


class TD3:
    def __init__(
        self,
        cfg: TD3Config,
        obs_dim: int,
        action_space: gym.spaces.Box,
        obs_normalizer: ObservationNormalizer,  # unused by the networks, see module docstring
        total_steps: int,
        device: torch.device,
        generators: list[torch.Generator] | None = None,
    ):
        if generators is not None and len(generators) != 1:
            raise ValueError(f"TD3 trains one member at a time, not {len(generators)}")
        self.cfg = cfg
        self.frames_per_batch = cfg.steps_per_batch
        self.device = device
        action_dim = action_space.shape[0]
        self.actor_net = MLP(
            obs_dim, action_dim, num_cells=list(cfg.hidden_sizes), activation_class=nn.ReLU
        ).to(device)
        self.bounds = ActionBounds(action_space, device)
        half_range = float(self.bounds.half_range.max())
        self.exploration_noise = cfg.exploration_noise * half_range
        self.policy_noise = cfg.policy_noise * half_range
        self.noise_clip = cfg.noise_clip * half_range
        hidden = list(cfg.hidden_sizes)
        self.critic = StackedMLP([obs_dim + action_dim, *hidden, 1], 2, "relu").to(device)
        self.target_actor_net = copy.deepcopy(self.actor_net).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.online_params = [*self.actor_net.parameters(), *self.critic.parameters()]
        self.target_params = [*self.target_actor_net.parameters(), *self.target_critic.parameters()]
        self.actor_optimizer = torch.optim.Adam(self.actor_net.parameters(), lr=cfg.lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr, fused=True)
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(cfg.buffer_size, device=device)
        )
        self.env_steps = 0
        self.updates_owed = 0.0
        self.updates_done = 0

    def parameters(self) -> list[nn.Parameter]:
        """The trained (online) parameters, actor first."""
        return self.online_params

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action (no exploration noise)."""
        return self.bounds.squash(self.actor_net(obs.to(self.device)))

    def acting_policy(self, explore: bool) -> Policy:
        """The policy on one observation [1, obs_dim] (numpy in and out). Exploring: uniform
        actions for the first `start_steps`, then the actor's action plus Gaussian noise,
        clamped to the bounds; otherwise the actor's action."""

        def explore_step(obs: np.ndarray):
            if self.env_steps < self.cfg.start_steps:
                return self.bounds.uniform(1).cpu().numpy(), {}
            noise = self.exploration_noise * torch.randn_like(self.bounds.low)
            action = (self.act(torch.from_numpy(obs)) + noise).clamp(
                self.bounds.low, self.bounds.high
            )
            return action.cpu().numpy(), {}

        def act_step(obs: np.ndarray):
            return self.act(torch.from_numpy(obs)).cpu().numpy(), {}

        return explore_step if explore else act_step

    @property
    def gamma(self) -> float:
        return self.cfg.gamma

    def add(self, batch: TensorDict) -> None:
        """Store a batch [1, frames] of transitions."""
        self.buffer.extend(batch.reshape(-1).select(*STORED_KEYS))
        self.env_steps += batch.numel()
        # Learning waits for `start_steps` stored transitions: from a fresh start these are
        # the uniform ones; after a resume without the buffer, the current policy's.
        if len(self.buffer) >= self.cfg.start_steps:
            self.updates_owed += batch.numel() * self.cfg.updates_per_step

    def policy_batches(self, batch_size: int, count: int):
        """`count` (obs, action) batches [1, batch_size, ...] sampled uniformly from the replay
        buffer."""
        for _ in range(count):
            sample = self.buffer.sample(batch_size)
            yield sample["observation"][None], sample["action"][None]

    @torch.no_grad()
    def td_target(self, sample: TensorDict, reward: torch.Tensor) -> torch.Tensor:
        """r + gamma * (1 - terminated) * min(target Q1, Q2)(s', smoothed target action)."""
        next_obs = sample["next", "observation"]
        noise = (torch.randn_like(sample["action"]) * self.policy_noise).clamp(
            -self.noise_clip, self.noise_clip
        )
        next_action = (self.bounds.squash(self.target_actor_net(next_obs)) + noise).clamp(
            self.bounds.low, self.bounds.high
        )
        next_q = q_values(self.target_critic, next_obs, next_action).min(0).values
        keep = (~sample["next", "terminated"]).reshape(-1).to(next_q.dtype)
        return reward.reshape(-1) + self.cfg.gamma * keep * next_q

    def critic_loss(self, sample: TensorDict, reward: torch.Tensor) -> torch.Tensor:
        """Sum over the twin critics of the mean squared error to the shared TD target."""
        target = self.td_target(sample, reward)
        return (
            (q_values(self.critic, sample["observation"], sample["action"]) - target)
            .square()
            .mean(-1)
            .sum()
        )

    def actor_loss(self, obs: torch.Tensor) -> torch.Tensor:
        """-Q1(s, pi(s)): the first critic scores the actor, as in Fujimoto et al."""
        action = self.bounds.squash(self.actor_net(obs))
        return -q_values(self.critic, obs, action, members=1).mean()

    def update(self, reward_fn, steps_done: int) -> list[dict[str, float]]:
        """One TD3 step per env step owed: relabel each minibatch, critic step, and every
        `actor_delay` steps an actor step and a soft target update."""
        sums = {"rl/critic_loss": 0.0, "rl/actor_loss": 0.0}
        critic_steps = actor_steps = 0
        while self.updates_owed >= 1:
            self.updates_owed -= 1
            sample = self.buffer.sample(self.cfg.batch_size)
            critic_loss = self.critic_loss(sample, reward_fn(sample.unsqueeze(0))[0])
            self.critic_optimizer.zero_grad(set_to_none=True)
            critic_loss.backward()
            self.critic_optimizer.step()
            sums["rl/critic_loss"] += critic_loss.detach()
            critic_steps += 1
            self.updates_done += 1
            if self.updates_done % self.cfg.actor_delay == 0:
                # The critic's gradients from the actor loss are discarded at its next step.
                actor_loss = self.actor_loss(sample["observation"])
                self.actor_optimizer.zero_grad(set_to_none=True)
                actor_loss.backward()
                self.actor_optimizer.step()
                with torch.no_grad():
                    torch._foreach_lerp_(self.target_params, self.online_params, self.cfg.tau)
                sums["rl/actor_loss"] += actor_loss.detach()
                actor_steps += 1
        metrics = {}
        if critic_steps:
            metrics["rl/critic_loss"] = float(sums["rl/critic_loss"]) / critic_steps
        if actor_steps:
            metrics["rl/actor_loss"] = float(sums["rl/actor_loss"]) / actor_steps
        return [metrics]

    def policy_state_dict(self) -> dict:
        """What acting needs: the actor."""
        return {"actor": self.actor_net.state_dict()}

    def load_policy_state_dict(self, state: dict) -> None:
        self.actor_net.load_state_dict(state["actor"])

    def buffer_state_dict(self) -> dict:
        """The filled rows of the replay buffer in storage order, and the write cursor: the
        storage is preallocated at full capacity, most of it empty for most of a run."""
        filled = len(self.buffer)
        rows = self.buffer.storage[:filled].clone()  # a view would save the whole storage
        return {"rows": rows, "writer": self.buffer.writer.state_dict()}

    def load_buffer_state_dict(self, state: dict) -> None:
        self.buffer.empty()
        self.buffer.extend(state["rows"])  # rows 0..n-1, as they were stored
        self.buffer.writer.load_state_dict(state["writer"])

    def state_dict(self, with_data: bool = True) -> dict:
        """Networks (with targets), optimizers, counters, and the replay buffer if `with_data`."""
        return {
            "actor": self.actor_net.state_dict(),
            "critic": self.critic.state_dict(),
            "target_actor": self.target_actor_net.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "counters": (self.env_steps, self.updates_owed, self.updates_done),
            "buffer": self.buffer_state_dict() if with_data else None,
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor_net.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_actor_net.load_state_dict(state["target_actor"])
        self.target_critic.load_state_dict(state["target_critic"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.env_steps, self.updates_owed, self.updates_done = state["counters"]
        if state.get("buffer") is not None:
            self.load_buffer_state_dict(state["buffer"])

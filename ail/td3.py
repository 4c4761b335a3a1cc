"""TD3 generator: the update on plain tensors around TorchRL's TensorDict replay buffer.

As in Fujimoto et al.'s TD3, the networks read raw observations (the shared observation
normalizer still feeds the discriminator). The replay buffer keeps the environment's reward;
the learner's reward is computed for each sampled minibatch by `reward_fn` at update time, so it
always reflects the current discriminator. Targets bootstrap unless ("next", "terminated").

The update avoids TensorDict plumbing on purpose: it runs once per env step, and `make bench`
measured TorchRL's `TD3Loss` at about half the rate of the same maths on plain tensors. The
twin critics are one `StackedMLP` (each layer a single batched matmul for both), the
optimizers are fused, and the soft target update is one foreach call.

A population's members (see `ail.members`) each have their own rows of every network, their
own replay buffer column (the storage holds [time, members] transitions) and minibatch indices,
and their own exploration and target-smoothing noise; the losses are sums of the members'
losses, so each member's gradient is its own (TD3 clips no gradients). TD3's actor runs in fp32
under `precision=bf16` too: only the critics' hidden matmuls are cast.

With absorbing states (`ail.absorbing`, as in DAC) the buffer stores what the envs returned,
and `sample` presents it as DAC's buffer holds it: a terminal transition leads to s_a and is
not terminal, and each member's buffer holds one more transition s_a -> s_a (zero action, not
terminal) per terminal transition it stores, so Q(s_a) is learned from r(s_a). As in DAC's
TD3 update (google-research dac/ddpg_td3.py), a target at s_a takes the zero action, the only
one taken there, and the actor's loss leaves out the rows whose state is s_a.
"""

import copy

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from ail import compat
from ail import members as members_
from ail.absorbing import absorbing_state
from ail.config import TD3Config
from ail.envs import ActionBounds, Policy
from ail.networks import StackedMLP, host_array, matmul_precision

STORED_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


def q_values(critic: StackedMLP, obs, action, rows: slice | None = None) -> torch.Tensor:
    """Q(obs, action) of each critic on each member's input [members, batch, ...],
    [critics, batch]: the twins of member m are rows 2m and 2m + 1. `rows` selects one critic
    per member (its input is then not repeated), e.g. every member's first: slice(0, None, 2)."""
    x = torch.cat([obs, action], dim=-1)
    if rows is None:
        x = x.repeat_interleave(2, dim=0)
    return critic(x, rows).squeeze(-1)


class TD3:
    def __init__(
        self,
        cfg: TD3Config,
        obs_dim: int,
        action_space: gym.spaces.Box,
        device: torch.device,
        generators: list[torch.Generator] | None = None,
        absorbing: bool = False,
    ):
        """`generators`: one per member (a population of one without them). `absorbing`:
        observations end in the absorbing indicator (see `ail.absorbing`)."""
        self.cfg = cfg
        self.absorbing = absorbing
        self.absorbing_state = absorbing_state(obs_dim, device) if absorbing else None
        self.generators = generators or members_.generators([0])
        self.members = members = len(self.generators)
        self.terminal_counts = [0] * members  # each member's s_a -> s_a rows
        self.frames_per_batch = cfg.steps_per_batch
        self.device = device
        action_dim = action_space.shape[0]
        self.bounds = ActionBounds(action_space, device)
        half_range = float(self.bounds.half_range.max())
        self.exploration_noise = cfg.exploration_noise * half_range
        self.policy_noise = cfg.policy_noise * half_range
        self.noise_clip = cfg.noise_clip * half_range
        hidden = list(cfg.hidden_sizes)
        twins = [g for g in self.generators for _ in range(2)]
        self.actor = StackedMLP(
            [obs_dim, *hidden, action_dim], members, "relu", self.generators
        ).to(device)
        self.critic = StackedMLP([obs_dim + action_dim, *hidden, 1], 2 * members, "relu", twins).to(
            device
        )
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.online_params = [*self.actor.parameters(), *self.critic.parameters()]
        self.target_params = [*self.target_actor.parameters(), *self.target_critic.parameters()]
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr, fused=True)
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(cfg.buffer_size, device=device)
        )
        self.member_columns = torch.arange(members, device=device)[:, None]  # storage columns
        self.env_steps = 0
        self.updates_owed = 0.0
        self.updates_done = 0

    def parameters(self) -> list[nn.Parameter]:
        """The trained (online) parameters, actor first."""
        return self.online_params

    def squashed_action(self, actor: StackedMLP, obs: torch.Tensor) -> torch.Tensor:
        """The actor's action for each member's observations [members, batch, obs_dim], its
        matmuls in fp32 whatever the updates' precision."""
        with matmul_precision("fp32"):
            return self.bounds.squash(actor(obs))

    def acting_policy(self, explore: bool) -> Policy:
        """Every member's policy on its one observation [members, obs_dim], in numpy over the
        current weights (see `ail.networks`). Exploring: uniform actions for the first
        `start_steps`, then the actor's action plus Gaussian noise, clamped to the bounds
        (noise from each member's generator); otherwise the actor's action."""
        actor = self.actor.numpy_members(slice(None))
        squash = self.bounds.numpy_squash()
        low, high = host_array(self.bounds.low), host_array(self.bounds.high)
        action_dim = low.shape[-1]

        def act_step(obs: np.ndarray):
            return squash(actor(obs)), {}

        def explore_step(obs: np.ndarray):
            if self.env_steps < self.cfg.start_steps:
                uniform = members_.rand(self.generators, action_dim).numpy()
                return low + (high - low) * uniform, {}
            noise = self.exploration_noise * members_.randn(self.generators, action_dim).numpy()
            return np.clip(act_step(obs)[0] + noise, low, high), {}

        return explore_step if explore else act_step

    @property
    def gamma(self) -> float:
        return self.cfg.gamma

    @property
    def learning(self) -> bool:
        return len(self.buffer) >= self.cfg.start_steps  # as `add` owes updates

    def add(self, batch: TensorDict) -> None:
        """Store a batch [members, frames] of transitions, one row per time step."""
        frames = batch.shape[1]
        wraps = len(self.buffer) + frames > self.cfg.buffer_size  # overwrites stored rows
        self.buffer.extend(batch.select(*STORED_KEYS).transpose(0, 1).contiguous())
        self.env_steps += frames
        # Learning waits for `start_steps` stored transitions: from a fresh start these are
        # the uniform ones; after a resume without the buffer, the current policy's.
        if len(self.buffer) >= self.cfg.start_steps:
            self.updates_owed += frames * self.cfg.updates_per_step
        if self.absorbing and not wraps:  # the new rows' terminals; a full recount once it wraps
            added = batch["next", "terminated"].reshape(self.members, -1).sum(1).tolist()
            self.terminal_counts = [a + b for a, b in zip(self.terminal_counts, added, strict=True)]
        elif self.absorbing:
            self.count_terminals()

    def count_terminals(self) -> None:
        """Each member's stored terminal transitions: as many s_a -> s_a rows as it has."""
        if self.absorbing:
            stored = self.buffer.storage[: len(self.buffer)]["next", "terminated"]
            self.terminal_counts = stored.reshape(len(stored), self.members).sum(0).tolist()

    def sample(self, batch_size: int) -> TensorDict:
        """A minibatch [members, batch_size] of each member's own transitions, drawn uniformly
        with replacement from its generator; with absorbing states, from its stored
        transitions and its s_a -> s_a rows (see the module docstring)."""
        filled = len(self.buffer)
        rows = torch.stack(
            [
                torch.randint(filled + extra, (batch_size,), generator=g)
                for g, extra in zip(self.generators, self.terminal_counts, strict=True)
            ]
        ).to(self.device)
        columns = self.member_columns.expand(-1, batch_size)
        if not self.absorbing:
            return self.buffer.storage.get((rows, columns))
        looping = rows >= filled
        sample = self.buffer.storage.get((rows.clamp_max(filled - 1), columns))
        into_absorbing = looping | sample["next", "terminated"].squeeze(-1)
        s_a = self.absorbing_state
        sample["observation"] = torch.where(looping[..., None], s_a, sample["observation"])
        sample["action"] = sample["action"].masked_fill(looping[..., None], 0.0)
        sample["next", "observation"] = torch.where(
            into_absorbing[..., None], s_a, sample["next", "observation"]
        )
        sample["next", "terminated"] = torch.zeros_like(sample["next", "terminated"])
        return sample

    def policy_batches(self, batch_size: int, count: int):
        """`count` (obs, action) batches [members, batch_size, ...] sampled uniformly from
        each member's replay buffer."""
        for _ in range(count):
            sample = self.sample(batch_size)
            yield sample["observation"], sample["action"]

    @torch.no_grad()
    def td_target(self, sample: TensorDict, reward: torch.Tensor) -> torch.Tensor:
        """r + gamma * (1 - terminated) * min(target Q1, Q2)(s', smoothed target action),
        [members, batch]; with absorbing states the target action at s' = s_a is zero (DAC)."""
        next_obs = sample["next", "observation"]
        noise = members_.randn(self.generators, *sample["action"].shape[1:]).to(self.device)
        noise = (noise * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
        next_action = (self.squashed_action(self.target_actor, next_obs) + noise).clamp(
            self.bounds.low, self.bounds.high
        )
        if self.absorbing:
            next_action = next_action.masked_fill(next_obs[..., -1:] == 1, 0.0)
        next_q = q_values(self.target_critic, next_obs, next_action)
        next_q = next_q.view(self.members, 2, -1).min(1).values
        keep = (~sample["next", "terminated"]).reshape(next_q.shape).to(next_q.dtype)
        return reward.reshape(next_q.shape) + self.cfg.gamma * keep * next_q

    def critic_loss(self, sample: TensorDict, reward: torch.Tensor) -> torch.Tensor:
        """Each member's twin critics' summed mean squared errors to its TD target, [members]."""
        target = self.td_target(sample, reward).repeat_interleave(2, dim=0)
        q = q_values(self.critic, sample["observation"], sample["action"])
        return (q - target).square().mean(-1).view(self.members, 2).sum(1)

    def actor_loss(self, obs: torch.Tensor) -> torch.Tensor:
        """-Q1(s, pi(s)) of each member, [members]: its first critic scores its actor, as in
        Fujimoto et al. Its backward reaches the actor only: the critic's weight gradients
        would be discarded, and skipping them saves 4% of the update's FLOPs (`make bench`).
        With absorbing states, the mean over the rows whose s is not s_a (DAC: no action is
        chosen there); a member whose rows are all s_a gets a loss of 0 (DAC skips the step,
        which one optimizer over all members cannot do for one of them)."""
        action = self.squashed_action(self.actor, obs)
        self.critic.requires_grad_(False)
        try:
            q = q_values(self.critic, obs, action, rows=slice(0, None, 2))
        finally:
            self.critic.requires_grad_(True)
        if not self.absorbing:
            return -q.mean(-1)
        real = (obs[..., -1] != 1).to(q.dtype)
        return -(q * real).sum(-1) / real.sum(-1).clamp_min(1)

    def update(self, reward_fn, steps_done: int) -> list[dict[str, float]]:
        """One TD3 step per env step owed: relabel each minibatch, critic step, and every
        `actor_delay` steps an actor step and a soft target update."""
        sums = {"rl/critic_loss": 0.0, "rl/actor_loss": 0.0}
        critic_steps = actor_steps = 0
        while self.updates_owed >= 1:
            self.updates_owed -= 1
            sample = self.sample(self.cfg.batch_size)
            critic_loss = self.critic_loss(sample, reward_fn(sample))
            self.critic_optimizer.zero_grad(set_to_none=True)
            critic_loss.sum().backward()  # each member's gradient from its own loss
            self.critic_optimizer.step()
            sums["rl/critic_loss"] += critic_loss.detach()
            critic_steps += 1
            self.updates_done += 1
            if self.updates_done % self.cfg.actor_delay == 0:
                actor_loss = self.actor_loss(sample["observation"])
                self.actor_optimizer.zero_grad(set_to_none=True)
                actor_loss.sum().backward()
                self.actor_optimizer.step()
                with torch.no_grad():
                    compat.lerp_(self.target_params, self.online_params, self.cfg.tau)
                sums["rl/actor_loss"] += actor_loss.detach()
                actor_steps += 1
        metrics: list[dict[str, float]] = [{} for _ in range(self.members)]
        for name, steps in (("rl/critic_loss", critic_steps), ("rl/actor_loss", actor_steps)):
            if steps:
                for member, value in zip(metrics, (sums[name] / steps).tolist(), strict=True):
                    member[name] = value
        return metrics

    def policy_state_dict(self) -> dict:
        """What acting needs: the actor."""
        return {"actor": self.actor.state_dict()}

    def load_policy_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])

    def buffer_state_dict(self) -> dict:
        """The filled rows of the replay buffer in storage order, member by member
        ([members * filled], as `ail.members` slices states), and the write cursor: the
        storage is preallocated at full capacity, most of it empty for most of a run."""
        rows = self.buffer.storage[: len(self.buffer)]  # [filled, members], a view
        return {
            # a copy: a view would save the whole storage
            "rows": torch.cat([rows[:, member] for member in range(self.members)]),
            "writer": self.buffer.writer.state_dict(),
        }

    def load_buffer_state_dict(self, state: dict) -> None:
        rows = state["rows"]
        self.buffer.empty()
        # rows 0..n-1 of each member, as they were stored
        self.buffer.extend(rows.reshape(self.members, -1).transpose(0, 1).contiguous())
        self.buffer.writer.load_state_dict(state["writer"])
        self.count_terminals()

    def state_dict(self, with_data: bool = True) -> dict:
        """Networks (with targets), optimizers, counters, and the replay buffer if `with_data`."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target_actor": self.target_actor.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "counters": (self.env_steps, self.updates_owed, self.updates_done),
            "buffer": self.buffer_state_dict() if with_data else None,
        }

    def load_state_dict(self, state: dict) -> None:
        """The population's stacked state (its members' states, stacked)."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_actor.load_state_dict(state["target_actor"])
        self.target_critic.load_state_dict(state["target_critic"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.env_steps, self.updates_owed, self.updates_done = state["counters"]
        if state.get("buffer") is not None:
            self.load_buffer_state_dict(state["buffer"])

"""TD3 generator from TorchRL pieces: `TD3Loss`, `SoftUpdate` and a TensorDict replay buffer.

As in Fujimoto et al.'s TD3, the networks read raw observations (the shared observation
normalizer still feeds the discriminator). The replay buffer keeps the environment's reward;
the learner's reward is computed for each sampled minibatch by `reward_fn` at update time, so it
always reflects the current discriminator. Targets bootstrap unless ("next", "terminated").
"""

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import MLP, AdditiveGaussianModule, TanhModule, ValueOperator
from torchrl.objectives import SoftUpdate, TD3Loss

from ail.config import TD3Config
from ail.normalization import ObservationNormalizer

STORED_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


class QNetwork(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, hidden_sizes: list[int]):
        super().__init__()
        self.mlp = MLP(obs_dim + action_dim, 1, num_cells=hidden_sizes, activation_class=nn.ReLU)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([obs, action], dim=-1))


class TD3:
    def __init__(
        self,
        cfg: TD3Config,
        obs_dim: int,
        action_spec,
        obs_normalizer: ObservationNormalizer,  # unused by the networks, see module docstring
        total_steps: int,
        device: torch.device,
    ):
        self.cfg = cfg
        self.frames_per_batch = cfg.steps_per_batch
        self.device = device
        action_dim = action_spec.shape[-1]
        hidden = list(cfg.hidden_sizes)
        self.actor = TensorDictSequential(
            TensorDictModule(
                MLP(obs_dim, action_dim, num_cells=hidden, activation_class=nn.ReLU).to(device),
                in_keys=["observation"],
                out_keys=["action_preactivation"],
            ),
            TanhModule(["action_preactivation"], ["action"], spec=action_spec),
        )
        half_range = float((action_spec.space.high - action_spec.space.low).max()) / 2
        exploration = AdditiveGaussianModule(
            action_spec,
            sigma_init=cfg.exploration_noise * half_range,
            sigma_end=cfg.exploration_noise * half_range,
            safe=True,  # clamp noisy actions to the bounds
            device=device,
        )
        # Noise is added only under ExplorationType.RANDOM: evaluation sees the bare actor.
        self.policy = TensorDictSequential(self.actor, exploration)
        qvalue = ValueOperator(
            QNetwork(obs_dim, action_dim, hidden).to(device), in_keys=["observation", "action"]
        )
        self.loss = TD3Loss(
            self.actor,
            qvalue,
            action_spec=action_spec,
            num_qvalue_nets=2,
            policy_noise=cfg.policy_noise * half_range,
            noise_clip=cfg.noise_clip * half_range,
            loss_function="l2",
        )
        self.loss.make_value_estimator(gamma=cfg.gamma)
        self.target_update = SoftUpdate(self.loss, tau=cfg.tau)
        self.actor_optimizer = torch.optim.Adam(
            self.loss.actor_network_params.values(True, True), lr=cfg.lr
        )
        self.critic_optimizer = torch.optim.Adam(
            self.loss.qvalue_network_params.values(True, True), lr=cfg.lr
        )
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(cfg.buffer_size, device=device), batch_size=cfg.batch_size
        )
        self.env_steps = 0
        self.updates_owed = 0.0
        self.updates_done = 0

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action (no exploration noise)."""
        return self.actor(TensorDict({"observation": obs.to(self.device)}, obs.shape[:1]))["action"]

    @property
    def gamma(self) -> float:
        return self.cfg.gamma

    def add(self, batch: TensorDict) -> None:
        self.buffer.extend(batch.reshape(-1).select(*STORED_KEYS))
        self.env_steps += batch.numel()
        if self.env_steps >= self.cfg.start_steps:
            self.updates_owed += batch.numel() * self.cfg.updates_per_step

    def policy_batches(self, batch_size: int, count: int):
        """`count` (obs, action) batches sampled uniformly from the replay buffer."""
        for _ in range(count):
            sample = self.buffer.sample(batch_size)
            yield sample["observation"], sample["action"]

    def update(self, reward_fn, steps_done: int) -> dict[str, float]:
        """One TD3 step per env step owed: relabel each minibatch, critic step, and every
        `actor_delay` steps an actor step and a soft target update."""
        sums = {"rl/critic_loss": 0.0, "rl/actor_loss": 0.0}
        critic_steps = actor_steps = 0
        while self.updates_owed >= 1:
            self.updates_owed -= 1
            sample = self.buffer.sample()
            sample["next", "reward"] = reward_fn(sample)
            critic_loss, _ = self.loss.value_loss(sample)
            self.critic_optimizer.zero_grad(set_to_none=True)
            critic_loss.backward()
            self.critic_optimizer.step()
            sums["rl/critic_loss"] += critic_loss.detach()
            critic_steps += 1
            self.updates_done += 1
            if self.updates_done % self.cfg.actor_delay == 0:
                actor_loss, _ = self.loss.actor_loss(sample)
                self.actor_optimizer.zero_grad(set_to_none=True)
                actor_loss.backward()
                self.actor_optimizer.step()
                self.target_update.step()
                sums["rl/actor_loss"] += actor_loss.detach()
                actor_steps += 1
        metrics = {}
        if critic_steps:
            metrics["rl/critic_loss"] = float(sums["rl/critic_loss"]) / critic_steps
        if actor_steps:
            metrics["rl/actor_loss"] = float(sums["rl/actor_loss"]) / actor_steps
        return metrics

    def state_dict(self, with_data: bool = True) -> dict:
        """Networks (with targets), optimizers, counters, and the replay buffer if `with_data`."""
        return {
            "loss": self.loss.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "counters": (self.env_steps, self.updates_owed, self.updates_done),
            "buffer": self.buffer.state_dict() if with_data else None,
        }

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.env_steps, self.updates_owed, self.updates_done = state["counters"]
        if state.get("buffer") is not None:
            self.buffer.load_state_dict(state["buffer"])

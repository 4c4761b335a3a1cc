"""The generator the training loop drives: the interface it relies on (`Learner`), which PPO
(`ail.ppo`) and TD3 (`ail.td3`) each implement, and the factory that makes the one a config
names."""

from collections.abc import Callable, Iterator
from typing import Protocol

import gymnasium as gym
import torch
from omegaconf import DictConfig
from tensordict import TensorDict
from torch import nn

from ail.envs import Policy
from ail.normalization import ObservationNormalizer
from ail.ppo import PPO
from ail.td3 import TD3


class Learner(Protocol):
    """What `ail.train`'s loop, `ail.checkpoints` and `ail.evaluate` use of a generator. Every
    tensor is [members, ...]: a learner trains a population (`ail.members`)."""

    frames_per_batch: int  # env steps collected between calls of `update`

    @property
    def gamma(self) -> float: ...

    @property
    def learning(self) -> bool:
        """Whether `update` trains on what is added now (TD3 waits for `rl.start_steps` stored
        transitions first; PPO trains on every rollout)."""

    def acting_policy(self, explore: bool) -> Policy: ...

    def add(self, batch: TensorDict) -> None:
        """Take a collected batch [members, frames] (PPO's rollout, TD3's replay buffer)."""

    def policy_batches(
        self, batch_size: int, count: int
    ) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """`count` (observation, action) batches of the policy's data, for the discriminator."""

    def update(
        self, reward_fn: Callable[[TensorDict], torch.Tensor], steps_done: int
    ) -> list[dict[str, float]]:
        """Learn from the data added, its rewards from `reward_fn` (relabelled now); each
        member's metrics. `steps_done`: env steps so far (PPO anneals its rate by them)."""

    def parameters(self) -> list[nn.Parameter]: ...

    def policy_state_dict(self) -> dict: ...

    def load_policy_state_dict(self, state: dict) -> None: ...

    def state_dict(self, with_data: bool = True) -> dict:
        """Everything a resume needs; with `with_data`, also the data it learns from that
        outlives a batch (TD3's replay buffer; PPO has none)."""

    def load_state_dict(self, state: dict) -> None: ...


def make_learner(
    cfg: DictConfig,
    obs_dim: int,
    action_space: gym.spaces.Box,
    obs_normalizer: ObservationNormalizer,
    device: torch.device,
    generators: list[torch.Generator] | None = None,
) -> Learner:
    """The learner of `cfg.rl` for a run of `cfg` (its budget, absorbing states): PPO's
    networks read the shared observation normalizer and anneal over the budget; TD3's read raw
    observations and never read the budget."""
    if cfg.rl.name == "ppo":
        return PPO(cfg.rl, obs_dim, action_space, obs_normalizer, cfg.total_steps, device,
                   generators, cfg.absorbing)  # fmt: skip
    return TD3(cfg.rl, obs_dim, action_space, device, generators, cfg.absorbing)

"""Environment factory: a TorchRL `GymEnv` with the transforms every run uses."""

import gymnasium as gym
import torch
from torchrl.envs import Compose, DoubleToFloat, GymEnv, RewardSum, StepCounter, TransformedEnv

from ail.config import EnvConfig

# What to install when a simulator is missing, by the module gymnasium fails to import.
SIMULATOR_EXTRAS = {"Box2D": "box2d pygame", "mujoco": "'gymnasium[mujoco]' mujoco"}


def check_env_id(env_id: str) -> None:
    """Fail in one line if gymnasium does not know `env_id` or its simulator is not installed."""
    try:
        gym.spec(env_id)
    except gym.error.Error as err:
        raise ValueError(f"unknown gymnasium environment {env_id!r}: {err}") from None
    try:
        gym.make(env_id).close()
    except (gym.error.DependencyNotInstalled, ImportError) as err:
        extra = next((p for m, p in SIMULATOR_EXTRAS.items() if m.lower() in str(err).lower()), "")
        hint = f": pip install {extra}" if extra else ""
        raise ValueError(
            f"{env_id} needs a simulator that is not installed{hint} ({err})"
        ) from None


def make_env(cfg: EnvConfig, seed: int, device: torch.device | str = "cpu") -> TransformedEnv:
    """`cfg.id` with float32 observations, a step counter and the episode's true return
    (`episode_reward`), kept even after the learner's reward has been relabelled."""
    env = GymEnv(cfg.id, device=device, max_episode_steps=cfg.max_episode_steps)
    env = TransformedEnv(env, Compose(DoubleToFloat(), StepCounter(), RewardSum()))
    env.set_seed(seed)
    return env

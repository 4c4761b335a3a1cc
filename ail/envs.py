"""Environments: the gymnasium factory and the collection loop that steps an env with a policy.

Collection steps a plain gymnasium env and builds one TensorDict per batch. TorchRL's `GymEnv`
with its `Collector` spends about 0.7 ms of TensorDict work on each step (measured), five times
a Hopper step itself; everything after collection (buffers, GAE, losses) stays in TensorDicts.
"""

import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

from ail.config import EnvConfig

# What to install when a simulator is missing, by the module gymnasium fails to import.
SIMULATOR_EXTRAS = {"Box2D": "box2d pygame", "mujoco": "'gymnasium[mujoco]' mujoco"}

# One observation [obs_dim] -> (action [action_dim], extra per-step arrays to keep), in numpy:
# the env speaks numpy, and at one observation a step numpy is cheaper than torch.
Policy = Callable[[np.ndarray], tuple[np.ndarray, dict[str, np.ndarray]]]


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


def make_env(cfg: EnvConfig) -> gym.Env:
    """`cfg.id` with its time limit (reached = truncated, not terminated)."""
    return gym.make(cfg.id, max_episode_steps=cfg.max_episode_steps)


class ActionBounds:
    """The action box, and the tanh map from unbounded preactivations onto it."""

    def __init__(self, space: gym.spaces.Box, device: torch.device):
        self.low = torch.as_tensor(space.low, dtype=torch.float32, device=device)
        self.high = torch.as_tensor(space.high, dtype=torch.float32, device=device)
        self.center = (self.high + self.low) / 2
        self.half_range = (self.high - self.low) / 2

    def squash(self, preactivation: torch.Tensor) -> torch.Tensor:
        return torch.addcmul(self.center, self.half_range, preactivation.tanh())

    def uniform(self, count: int) -> torch.Tensor:
        """`count` uniform actions from torch's generator (so `seed_everything` fixes them)."""
        noise = torch.rand(count, *self.low.shape, device=self.low.device)
        return torch.addcmul(self.low, self.high - self.low, noise)


def random_policy(action_space: gym.spaces.Box) -> Policy:
    bounds = ActionBounds(action_space, torch.device("cpu"))
    return lambda obs: (bounds.uniform(1)[0].numpy(), {})


def zero_policy(action_space: gym.spaces.Box) -> Policy:
    """Always the zero action: what doing nothing scores."""
    zeros = np.zeros(action_space.shape, dtype=np.float32)
    return lambda obs: (zeros, {})


def run_episodes(
    env: gym.Env, policy: Policy, episodes: int, seed: int | None = None, frames: list | None = None
) -> tuple[list[float], list[int]]:
    """Returns and lengths of `episodes` full episodes of `policy`: a plain gymnasium loop (no
    TensorDicts). Episode i starts from env seed `seed + i`, or where the env's generator is
    when `seed` is None. With `frames`, the first episode's rendered frames are appended."""
    returns, lengths = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=None if seed is None else seed + i)
        total, length, done = 0.0, 0, False
        while not done:
            if frames is not None and i == 0:
                frames.append(env.render())
            action, _ = policy(np.asarray(obs, dtype=np.float32))
            obs, reward, terminated, truncated, _ = env.step(action)
            total, length, done = total + float(reward), length + 1, terminated or truncated
        returns.append(total)
        lengths.append(length)
    return returns, lengths


class Collector:
    """Transitions of one env in time order, carried across calls (episodes span batches).

    A batch holds "observation", "action", the policy's extras, and under "next":
    "observation", "reward", "terminated", "truncated", "done", "episode_reward" (the true
    return so far) and "step_count"; per-step scalars have a trailing dim of 1.
    """

    def __init__(self, env: gym.Env, device: torch.device):
        self.env = env
        self.device = device
        self.policy_seconds = 0.0  # time inside the policy, for the benchmark's breakdown
        self.obs: np.ndarray | None = None

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (seeding the env's generator when `seed` is given)."""
        obs, _ = self.env.reset(seed=seed)
        self.obs = np.asarray(obs, dtype=np.float32)
        self.episode_return = 0.0
        self.episode_length = 0

    def collect(self, frames: int, policy: Policy, until_done: bool = False) -> TensorDict:
        """The next `frames` transitions (fewer if `until_done` and the episode ends)."""
        if self.obs is None:
            self.reset()
        obs_dim, action_dim = self.obs.shape[0], self.env.action_space.shape[0]
        obs = np.empty((frames, obs_dim), np.float32)
        next_obs = np.empty((frames, obs_dim), np.float32)
        actions = np.empty((frames, action_dim), np.float32)
        rewards = np.empty(frames, np.float32)
        returns = np.empty(frames, np.float32)
        lengths = np.empty(frames, np.int64)
        terminated = np.zeros(frames, bool)
        truncated = np.zeros(frames, bool)
        extras: dict[str, list[np.ndarray]] = {}
        for t in range(frames):
            start = time.perf_counter()
            actions[t], extra = policy(self.obs)
            self.policy_seconds += time.perf_counter() - start
            for key, value in extra.items():
                extras.setdefault(key, []).append(value)
            obs[t] = self.obs
            step_obs, reward, terminated[t], truncated[t], _ = self.env.step(actions[t])
            next_obs[t] = step_obs
            self.episode_return += float(reward)
            self.episode_length += 1
            rewards[t], returns[t], lengths[t] = reward, self.episode_return, self.episode_length
            if terminated[t] or truncated[t]:
                self.reset()
                if until_done:
                    frames = t + 1
                    break
            else:
                self.obs = next_obs[t]

        def column(array):  # [frames, 1] scalars, as TorchRL writes them
            return torch.from_numpy(array[:frames]).unsqueeze(-1)

        return TensorDict(
            {
                "observation": torch.from_numpy(obs[:frames]),
                "action": torch.from_numpy(actions[:frames]),
                "next": {
                    "observation": torch.from_numpy(next_obs[:frames]),
                    "reward": column(rewards),
                    "terminated": column(terminated),
                    "truncated": column(truncated),
                    "done": column(terminated | truncated),
                    "episode_reward": column(returns),
                    "step_count": column(lengths),
                },
                **{key: torch.from_numpy(np.stack(values)) for key, values in extras.items()},
            },
            batch_size=[frames],
        ).to(self.device)

    def close(self) -> None:
        self.env.close()

"""The eight reward shapes of the paper (IV.C), as functions of the discriminator's logit.

x is the discriminator's raw output and D = sigmoid(x) = P(expert). Each shape is written in a
numerically stable form, so it is finite for every finite float32 logit: the logarithms use
softplus / logsigmoid, and R6 clamps its logit (the only clamp here, see `inverse`).

A new shape is a function `logit -> reward` plus a YAML file in conf/reward/ whose
`shape._target_` names it.
"""

import math

import numpy as np
import torch
import torch.nn.functional as F
from torchrl import timeit

from ail.normalization import RunningMeanStd

INVERSE_MIN_LOGIT = -30.0


def logit(x: torch.Tensor) -> torch.Tensor:
    """R1, the combination (neutral) reward log D - log(1 - D) = x."""
    return x


def prob(x: torch.Tensor) -> torch.Tensor:
    """R2 = D."""
    return torch.sigmoid(x)


def positive_log(x: torch.Tensor) -> torch.Tensor:
    """R3 = -log(1 - D) = softplus(x)."""
    return F.softplus(x)


def negative_log(x: torch.Tensor) -> torch.Tensor:
    """R4 = log D = logsigmoid(x)."""
    return F.logsigmoid(x)


def exp(x: torch.Tensor) -> torch.Tensor:
    """R5 = e^D."""
    return torch.exp(torch.sigmoid(x))


def inverse(x: torch.Tensor) -> torch.Tensor:
    """R6 = -1/D = -(1 + e^-x).

    x is clamped at -30 so |R6| <= 1 + e^30 ~ 1e13: its square (in the return statistics) stays
    inside float32. Without the clamp, x < -88 gives -inf.
    """
    return -1.0 - torch.exp(-x.clamp(min=INVERSE_MIN_LOGIT))


def square(x: torch.Tensor) -> torch.Tensor:
    """R7 = D^2."""
    return torch.sigmoid(x).square()


def sqrt(x: torch.Tensor) -> torch.Tensor:
    """R8 = sqrt(D) = exp(logsigmoid(x) / 2), exact where sigmoid underflows."""
    return torch.exp(0.5 * F.logsigmoid(x))


SHAPES = {
    "logit": logit,
    "prob": prob,
    "positive_log": positive_log,
    "negative_log": negative_log,
    "exp": exp,
    "inverse": inverse,
    "square": square,
    "sqrt": sqrt,
}
PAPER_IDS = {name: f"R{i}" for i, name in enumerate(SHAPES, start=1)}


class ReturnScaler:
    """Divides rewards by the running std of their discounted return, as in Kostrikov's GAIL.

    The mean is not subtracted: the sign of the reward is what the study is about. The running
    return is kept per environment and reset at episode ends, so `update` must see transitions
    in time order (shape [T] or [T, num_envs]).
    """

    def __init__(self, gamma: float, eps: float = 1e-8):
        self.gamma = gamma
        self.eps = eps
        self.stats = RunningMeanStd(shape=())
        self.running_return: torch.Tensor | None = None

    def update(self, rewards: torch.Tensor, done: torch.Tensor) -> None:
        # A plain Python loop over numpy rows: far cheaper than per-step torch ops.
        rewards_np = rewards.detach().cpu().to(torch.float64).numpy()
        keep = (~done.detach().cpu().bool()).numpy().astype(np.float64)
        if self.running_return is None:
            self.running_return = np.zeros_like(rewards_np[0])
        returns = np.empty_like(rewards_np)
        running = self.running_return
        for t in range(rewards_np.shape[0]):
            running = running * self.gamma + rewards_np[t]
            returns[t] = running
            running = running * keep[t]
        self.running_return = running
        self.stats.update(torch.from_numpy(returns).reshape(-1))

    @property
    def std(self) -> float:
        return math.sqrt(float(self.stats.var) + self.eps)

    def __call__(self, rewards: torch.Tensor) -> torch.Tensor:
        return rewards / self.std

    def state_dict(self) -> dict:
        return {"stats": self.stats.state_dict(), "running_return": self.running_return}

    def load_state_dict(self, state: dict) -> None:
        self.stats.load_state_dict(state["stats"])
        self.running_return = state["running_return"]


class DiscriminatorReward:
    """The learner's reward: shape(discriminator logit of (obs, action)), optionally divided by
    the running std of its discounted return. Computed with the current discriminator whenever
    it is called, so relabelled rewards are never stale."""

    def __init__(self, shape, discriminator, scaler: ReturnScaler | None):
        self.shape = shape
        self.discriminator = discriminator
        self.scaler = scaler

    @torch.no_grad()
    def shaped(self, td) -> torch.Tensor:
        return self.shape(self.discriminator(td["observation"], td["action"]))

    def observe(self, batch) -> dict[str, float]:
        """Update the return statistics from a time-ordered batch; returns reward metrics."""
        rewards = self.shaped(batch)
        metrics = {"reward/shaped_mean": rewards.mean().item()}
        if self.scaler is not None:
            self.scaler.update(rewards, batch["next", "done"])
            metrics["reward/return_std"] = self.scaler.std
            metrics["reward/normalized_mean"] = metrics["reward/shaped_mean"] / self.scaler.std
        return metrics

    def __call__(self, td) -> torch.Tensor:
        with timeit("relabel_in_update"):
            rewards = self.shaped(td)
            return self.scaler(rewards) if self.scaler is not None else rewards


class EnvironmentReward:
    """The environment's own reward, for plain RL (training experts)."""

    def observe(self, batch) -> dict[str, float]:
        return {}

    def __call__(self, td) -> torch.Tensor:
        return td["next", "reward"]

"""The eight reward shapes of the paper (IV.C), as functions of the discriminator's logit.

x is the discriminator's raw output and D = sigmoid(x) = P(expert). Each shape is written in a
numerically stable form, so it is finite for every finite float32 logit: the logarithms use
softplus / logsigmoid, and R6 clamps its logit (the only clamp here, see `inverse`).

A new shape is a function `logit -> reward` plus a YAML file in conf/reward/ whose
`shape._target_` names it.
"""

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
    """Divides each member's rewards by the running std of their discounted return, as in
    Kostrikov's GAIL.

    The mean is not subtracted: the sign of the reward is what the study is about. The running
    return is kept per member and reset at episode ends, so `update` must see transitions in
    time order ([members, T, 1]).
    """

    def __init__(self, gamma: float, members: int = 1, eps: float = 1e-8):
        self.gamma = gamma
        self.eps = eps
        self.stats = RunningMeanStd(shape=(), members=members)
        self.running_return = np.zeros(members)

    def update(self, rewards: torch.Tensor, done: torch.Tensor) -> None:
        # A plain Python loop over numpy columns: far cheaper than per-step torch ops.
        members = len(self.running_return)
        rewards_np = rewards.detach().cpu().to(torch.float64).reshape(members, -1).numpy()
        keep = (~done.detach().cpu().bool()).reshape(members, -1).numpy().astype(np.float64)
        returns = np.empty_like(rewards_np)
        running = self.running_return
        for t in range(rewards_np.shape[1]):
            running = running * self.gamma + rewards_np[:, t]
            returns[:, t] = running
            running = running * keep[:, t]
        self.running_return = running
        self.stats.update(torch.from_numpy(returns))

    @property
    def std(self) -> torch.Tensor:
        """Each member's std, [members]."""
        return (self.stats.var + self.eps).sqrt().float()

    def __call__(self, rewards: torch.Tensor) -> torch.Tensor:
        """Member m's rewards [members, ...] divided by its std."""
        std = self.std.to(rewards.device)
        return rewards / std.view(-1, *[1] * (rewards.dim() - 1))

    def state_dict(self) -> dict:
        return {
            "stats": self.stats.state_dict(),
            "running_return": torch.from_numpy(self.running_return.copy()),
        }

    def load_state_dict(self, state: dict) -> None:
        self.stats.load_state_dict(state["stats"])
        self.running_return = state["running_return"].numpy().astype(np.float64)


def member_metrics(values: dict[str, torch.Tensor]) -> list[dict[str, float]]:
    """{name: [members]} -> one {name: value} per member."""
    columns = {name: value.reshape(-1).tolist() for name, value in values.items()}
    members = len(next(iter(columns.values())))
    return [{name: column[m] for name, column in columns.items()} for m in range(members)]


class DiscriminatorReward:
    """The learner's reward: shape(discriminator logit of (obs, action)), optionally divided by
    the running std of its discounted return. Computed with the current discriminator whenever
    it is called, so relabelled rewards are never stale. Transitions are [members, ...]; member
    m's rewards come from shapes[m] (one shape may serve all)."""

    def __init__(self, shapes: list, discriminator, scaler: ReturnScaler | None, absorbing=None):
        """`absorbing`: the absorbing state's (observation, zero action) TensorDict
        [members, 1], whose shaped reward is then logged (see `ail.absorbing`)."""
        self.shapes = shapes
        self.discriminator = discriminator
        self.scaler = scaler
        self.absorbing = absorbing

    @torch.no_grad()
    def shaped(self, td) -> torch.Tensor:
        logits = self.discriminator(td["observation"], td["action"])
        if len(set(self.shapes)) == 1:
            return self.shapes[0](logits)
        return torch.stack([shape(x) for shape, x in zip(self.shapes, logits, strict=True)])

    def observe(self, batch) -> list[dict[str, float]]:
        """Update the return statistics from a time-ordered batch; each member's metrics."""
        rewards = self.shaped(batch)
        members = rewards.shape[0]
        metrics = {"reward/shaped_mean": rewards.reshape(members, -1).mean(1)}
        if self.absorbing is not None:  # what the discriminator pays for ending in s_a
            metrics["reward/absorbing_shaped"] = self.shaped(self.absorbing).reshape(members)
        if self.scaler is not None:
            self.scaler.update(rewards, batch["next", "done"])
            std = self.scaler.std.to(rewards.device)
            metrics["reward/return_std"] = std
            metrics["reward/normalized_mean"] = metrics["reward/shaped_mean"] / std
        return member_metrics(metrics)

    def __call__(self, td) -> torch.Tensor:
        with timeit("relabel_in_update"):
            rewards = self.shaped(td)
            return self.scaler(rewards) if self.scaler is not None else rewards


class EnvironmentReward:
    """The environment's own reward, for plain RL (the experts, the reference row), divided by
    the running std of its discounted return when `scaler` is given: Kostrikov's PPO trains on
    the true reward so (baselines' VecNormalize, which also clips at +-10: never reached at
    these scales). Without it PPO's value targets on MuJoCo's returns run into the hundreds,
    and its value loss shares one 0.5 gradient-norm clip with the policy's."""

    def __init__(self, scaler: ReturnScaler | None = None):
        self.scaler = scaler

    def observe(self, batch) -> list[dict[str, float]]:
        if self.scaler is None:
            return [{} for _ in range(batch.shape[0])]
        self.scaler.update(batch["next", "reward"], batch["next", "done"])
        return member_metrics({"reward/return_std": self.scaler.std})

    def __call__(self, td) -> torch.Tensor:
        rewards = td["next", "reward"]
        return self.scaler(rewards) if self.scaler is not None else rewards

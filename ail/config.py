"""Structured-config schemas: every YAML option under conf/ is validated against these.

A misspelled key or a wrongly typed value fails when Hydra composes the config, not an hour
into a run. The top-level groups are typed fields of `Config`; `rl` options have one schema per
backend (PPO and TD3 share no hyperparameters), stored under `schema/rl` and extended by
`conf/rl/<name>.yaml`.
"""

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class EnvConfig:
    name: str = MISSING  # short name used in folders and tables, e.g. "hopper"
    id: str = MISSING  # gymnasium id, e.g. "Hopper-v5"
    max_episode_steps: int = MISSING  # time limit: reaching it truncates (bootstraps)
    budget: int = 1_000_000  # env steps per run in the experiment presets (conf/experiment/)


@dataclass
class RewardConfig:
    name: str = MISSING  # e.g. "positive_log"; "env" is the environment's own reward
    paper_id: str = ""  # R1..R8 in the paper; empty for the environment's reward
    formula: str = ""  # human-readable, in terms of D = sigmoid(x)
    # `{_target_: module.function, _partial_: true}` of a function logit -> reward;
    # null means "use the environment's reward" (no discriminator is trained).
    shape: Any = None
    normalize: bool = True  # divide by the running std of the discounted return


@dataclass
class DiscriminatorConfig:
    name: str = MISSING  # "gan" (binary cross-entropy) or "wgan" (Wasserstein critic)
    hidden_sizes: list[int] = field(default_factory=lambda: [100, 100])
    lr: float = 3e-4
    gradient_penalty: float = 10.0  # lambda of the penalty on interpolates
    batch_size: int = 128
    update_every: int = 2048  # env steps between discriminator updates
    epochs: int = 5  # passes over `update_every` policy samples per update
    warmup_updates: int = 10  # the first updates use `warmup_epochs` instead
    warmup_epochs: int = 100


@dataclass
class PPOConfig:
    name: str = "ppo"
    hidden_sizes: list[int] = field(default_factory=lambda: [64, 64])
    rollout_steps: int = 2048
    epochs: int = 10
    minibatches: int = 32
    lr: float = 3e-4
    anneal_lr: bool = True  # linear decay to 0 over total_steps
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5


@dataclass
class TD3Config:
    name: str = "td3"
    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    lr: float = 3e-4
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    actor_delay: int = 2
    exploration_noise: float = 0.1
    start_steps: int = 10_000  # uniform-random actions before learning starts
    buffer_size: int = 1_000_000
    steps_per_batch: int = 64  # env steps collected between bursts of updates
    updates_per_step: float = 1.0  # gradient updates per env step


@dataclass
class DemonstrationsConfig:
    subsample: int = 1  # keep every k-th transition of each trajectory
    root: str | None = (
        None  # folder holding <env>/demonstrations.npz; null = the project's experts/
    )


@dataclass
class EvalConfig:
    interval: int = 2000  # env steps between evaluations
    episodes: int = 5  # deterministic-policy episodes per evaluation


@dataclass
class CheckpointConfig:
    interval: int = 50_000  # env steps between checkpoints (checkpoint.pt in the run folder)
    replay_buffer: bool = True  # save TD3's replay buffer too: needed for an exact resume


@dataclass
class LoggerConfig:
    name: str = "csv"  # "csv" (metrics.csv only) or "wandb" (also a wandb run)
    project: str = "ail"
    group: str | None = None  # wandb group; null = <env>/<algo>/<reward>
    mode: str = "offline"  # wandb mode: offline | online | disabled
    log_every: int = 10_000  # env steps between progress lines when not on a terminal


@dataclass
class Config:
    env: EnvConfig = MISSING
    reward: RewardConfig = MISSING
    discriminator: DiscriminatorConfig = MISSING
    rl: Any = MISSING  # PPOConfig or TD3Config, validated by its option's schema
    # How many recorded expert trajectories to use: the first N. A value, not a config group,
    # because Hydra cannot select a group option with a numeric name from the command line.
    experts: int = 5
    demonstrations: DemonstrationsConfig = field(default_factory=DemonstrationsConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = MISSING
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    seed: int = 0
    total_steps: int = 1_000_000
    device: str = "cpu"
    threads: int = 1  # torch intra-op threads; 1 lets parallel jobs use one core each
    output_dir: str = "${hydra:runtime.output_dir}"


def register_configs() -> None:
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)
    cs.store(group="schema/rl", name="ppo", node=PPOConfig, package="rl")
    cs.store(group="schema/rl", name="td3", node=TD3Config, package="rl")

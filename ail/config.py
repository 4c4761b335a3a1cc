"""Structured-config schemas: every YAML option under conf/ is validated against these.

A misspelled key or a wrongly typed value fails when Hydra composes the config, not an hour
into a run. The top-level groups are typed fields of `Config`; `rl` options have one schema per
backend (a key both have, as `lr`, is each one's own), stored under `schema/rl` and extended by
`conf/rl/<name>.yaml`.
"""

import hashlib
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.errors import MissingConfigException
from omegaconf import MISSING, DictConfig, OmegaConf


class ConfigError(ValueError):
    """A config that cannot run; raised before any training starts."""


class FolderConflict(ConfigError):
    """The output folder holds a run of another config; nothing in it was changed."""


class FolderBusy(FolderConflict):
    """Another process is training into the output folder; nothing in it was changed."""


@dataclass
class EnvConfig:
    name: str = MISSING  # short name used in folders and tables, e.g. "hopper"
    id: str = MISSING  # gymnasium id, e.g. "Hopper-v5"
    max_episode_steps: int = MISSING  # time limit: reaching it truncates (bootstraps)
    budget: int = 1_000_000  # env steps per run in the experiment presets (conf/experiment/)
    # Keyword arguments of gym.make, e.g. {include_cfrc_ext_in_observation: false} for Ant-v5
    kwargs: dict[str, Any] = field(default_factory=dict)


def env_kwargs(env) -> dict:
    """An env config's `kwargs` for gym.make as plain values (configs saved before the key
    have none)."""
    kwargs = env.get("kwargs") if isinstance(env, DictConfig) else getattr(env, "kwargs", None)
    return OmegaConf.to_container(kwargs) if isinstance(kwargs, DictConfig) else dict(kwargs or {})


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
    lr: float = 3e-4  # paper V.A (Kostrikov's and DOIL's code leave Adam's 1e-3)
    gradient_penalty: float = 10.0  # lambda of the penalty on interpolates
    batch_size: int = 128  # capped at the number of expert samples (DOIL)
    update_every: int = 2048  # env steps between discriminator updates
    start_steps: int = 0  # no update before this many env steps (DOIL: TD3's start_steps)
    # What one epoch passes over: "min" pairs expert and policy batches until either runs out
    # (Kostrikov's zip of the two loaders), "expert" passes over the expert data once with a
    # fresh policy batch each (DOIL), "policy" over the `update_every` policy samples.
    epoch_over: str = "min"
    epochs: int = 5  # epochs per update
    warmup_updates: int = 10  # the first updates use `warmup_epochs` instead
    warmup_epochs: int = 100
    # The WGAN critic's output inside its loss: "tanh" bounds what the critic can gain from
    # moving its output (DOIL), "none" is the plain critic. The reward reads the raw output.
    critic_squash: str = "none"
    normalize_observations: bool = True  # through the policy's observation normalizer


@dataclass
class PPOConfig:
    name: str = "ppo"
    hidden_sizes: list[int] = field(default_factory=lambda: [64, 64])
    rollout_steps: int = 2048
    epochs: int = 10
    minibatches: int = 32
    lr: float = 3e-4
    anneal_lr: bool = True  # linear decay to 0 over `lr_horizon` steps
    # null: the run's total_steps. Kostrikov's GAIL command decays over 10M steps, so at 1M
    # its rate is still 0.9 of its start; the presets' 1M runs decay to 0 over their budget.
    lr_horizon: int | None = None
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    value_coef: float = 0.5  # times the half squared error, as in Kostrikov's PPO
    clip_value_loss: bool = True  # the value loss also clipped to clip_epsilon of the old value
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
    start_steps: int = 25_000  # uniform-random actions before learning (official TD3 code)
    buffer_size: int = 1_000_000
    steps_per_batch: int = 64  # env steps collected between bursts of updates
    updates_per_step: float = 1.0  # gradient updates per env step


@dataclass
class DemonstrationsConfig:
    # Which `experts` of the recorded trajectories: "random" draws them from the run's seed
    # (Kostrikov), "first" takes the first N (DOIL).
    selection: str = "random"
    # Keep every k-th transition of each trajectory from an offset drawn in [0, k) from the
    # run's seed (Kostrikov: 20; DOIL: 1).
    subsample: int = 20
    root: str | None = (
        None  # folder holding <env>/demonstrations.npz; null = the project's experts/
    )


@dataclass
class EvalConfig:
    interval: int = 2000  # env steps between evaluations
    episodes: int = 5  # deterministic-policy episodes per evaluation
    # Also save each evaluated policy (as best.pt holds the best) to policies/<step>.pt: the
    # candidates an expert is chosen from (ail.experts turns it on).
    keep_policies: bool = False


@dataclass
class CheckpointConfig:
    interval: int = 50_000  # env steps between checkpoints (checkpoint.pt in the run folder)
    replay_buffer: bool = True  # save TD3's replay buffer too: needed for an exact resume
    # A folder that also receives checkpoint.pt without the replay buffer, best.pt and
    # metrics.csv, small enough to commit; a run whose own folder has no checkpoint.pt resumes
    # from it (approximately for TD3: the buffer refills from the current policy).
    portable_dir: str | None = None
    # Also a checkpoint of the current step (envs mid-episode) once this many minutes have
    # passed since the last one: what a hard kill loses, whatever the segment's length;
    # null: segment ends only. It changes no result (segments and their seeds stay).
    every_minutes: float | None = 15.0


@dataclass
class LoggerConfig:
    name: str = "csv"  # "csv" (metrics.csv only) or "wandb" (also a wandb run)
    project: str = "ail"
    group: str | None = None  # wandb group; null = <sweep folder>/<what ran, but the seed>
    mode: str | None = (
        None  # wandb mode: offline | online | disabled; null = $WANDB_MODE or offline
    )
    log_every: int = 10_000  # env steps between progress lines (console and the run's log)


@dataclass
class Config:
    env: EnvConfig = MISSING
    reward: RewardConfig = MISSING
    discriminator: DiscriminatorConfig = MISSING
    rl: Any = MISSING  # PPOConfig or TD3Config, validated by its option's schema
    # How many recorded expert trajectories to use: N of them, drawn from the seed or the
    # first N (`demonstrations.selection`). A value, not a config group,
    # because Hydra cannot select a group option with a numeric name from the command line.
    experts: int = 5
    demonstrations: DemonstrationsConfig = field(default_factory=DemonstrationsConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = MISSING
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    seed: int = 0
    total_steps: int = 1_000_000
    device: str = "cpu"
    # The stacked networks' hidden-layer matmuls in the updates: "fp32", or "bf16" (CPU AMX,
    # CUDA tensor cores); outputs, parameters, optimizer state, losses and statistics stay
    # fp32, and so do acting, evaluation and TD3's actor (see ail.networks).
    precision: str = "fp32"
    threads: int = 1  # torch intra-op threads; 1 lets parallel jobs use one core each
    # Observations the normalizer's statistics learn from before they freeze (Kostrikov's
    # GAIL: 11 rollouts of 2048 = 22528); null = every observation of the run.
    obs_norm_steps: int | None = None
    # Terminated episodes go on in an absorbing state whose reward the discriminator learns
    # (DAC; see ail.absorbing). false: a terminal transition has no future, as in the paper.
    absorbing: bool = False
    output_dir: str = "${hydra:runtime.output_dir}"


# Keys of a resolved config that do not change a run's results: where it writes and reads its
# committed state, which extra files it keeps, and how it logs. Every other key is part of
# what a result belongs to.
NEUTRAL_KEYS = {"output_dir", "checkpoint.portable_dir", "checkpoint.every_minutes",
                "eval.keep_policies", "logger.name", "logger.mode", "logger.project",
                "logger.group", "logger.log_every"}  # fmt: skip
# Keys in which the seeds of one result may differ: the neutral keys, the seed, and where the
# run computed and read its data (report cells, wandb groups).
SEED_NEUTRAL_KEYS = NEUTRAL_KEYS | {"seed", "device", "threads", "demonstrations.root"}


def unused_prefixes(cfg) -> tuple[str, ...]:
    """The keys a run of `cfg` (a config or its plain dict) never reads: on the environment's
    reward the discriminator's, the demonstrations' and the expert count; there TD3, which acts
    on raw observations, leaves the observation normalizer (`obs_norm_steps`) unread too,
    while PPO's policy reads it."""
    if cfg["reward"]["shape"] is not None:
        return ()
    imitation = ("discriminator.", "demonstrations.", "experts")
    return (*imitation, "obs_norm_steps") if cfg["rl"]["name"] == "td3" else imitation


def flatten(tree: dict, prefix: str = "") -> dict:
    """{"a": {"b": 1}} -> {"a.b": 1}."""
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


# Keys added after runs were saved, with the value those runs had: a saved config without one
# ran with that value.
ADDED_KEYS = {"precision": Config.precision, "rl.lr_horizon": None, "absorbing": False}


def load_saved(path) -> DictConfig:
    """A run's saved config.yaml as the code reads a config now: each of ADDED_KEYS that it
    lacks, at the value it ran with."""
    cfg = OmegaConf.load(path)
    for key, value in ADDED_KEYS.items():
        if OmegaConf.select(cfg, key, default=MISSING) is MISSING:
            OmegaConf.update(cfg, key, value, force_add=True)
    return cfg


def differing_keys(saved: dict, current: dict) -> list[str]:
    """The keys that change results and differ between two resolved configs (plain dicts)."""
    unused = unused_prefixes(current)
    saved, current = {**ADDED_KEYS, **flatten(saved)}, {**ADDED_KEYS, **flatten(current)}
    return sorted(
        key
        for key in saved.keys() | current.keys()
        if key not in NEUTRAL_KEYS
        and not key.startswith(unused)
        and saved.get(key) != current.get(key)
    )


# Learners whose updates never read `total_steps` (PPO's learning rate anneals over it).
BUDGET_FREE_LEARNERS = {"td3"}


def lengthens(saved: dict, current: dict) -> bool:
    """`current` is `saved` run on to a larger budget, and its first `saved` steps are what
    `saved` ran: they differ only in `total_steps`, and the learner never reads the budget."""
    return (
        differing_keys(saved, current) == ["total_steps"]
        and current["total_steps"] > saved["total_steps"]
        and current["rl"]["name"] in BUDGET_FREE_LEARNERS
    )


# Overrides that do not say what a job is: the preset and the launcher, the logger, and every
# other key the seeds of one result may differ in (where it reads or writes, how it logs).
NAMELESS_KEYS = ("experiment", "hydra", "logger", *sorted(SEED_NEUTRAL_KEYS - {"seed"}))
MAX_FOLDER_NAME = 200  # bytes; filesystems allow 255


def job_folder_name(overrides: list[str]) -> str:
    """A sweep job's folder: its own overrides, sorted, e.g. `env=hopper,reward=sqrt,seed=0`.
    A preset that gains a value leaves every other job's folder where it was. Overrides that
    do not change what runs are left out; a name too long ends in a hash of the whole."""
    kept = []
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+~").replace("/", ".")
        if not any(key == k or key.startswith(f"{k}.") for k in NAMELESS_KEYS):
            kept.append(override.lstrip("+~").replace("/", "_"))
    name = ",".join(sorted(kept)) or "defaults"
    if len(name.encode()) > MAX_FOLDER_NAME:
        digest = hashlib.sha1(name.encode()).hexdigest()[:12]
        name = name.encode()[: MAX_FOLDER_NAME - 13].decode(errors="ignore") + "-" + digest
    return name


def register_configs() -> None:
    if not OmegaConf.has_resolver("ail.job"):
        OmegaConf.register_new_resolver("ail.job", lambda overrides: job_folder_name(overrides))
    if not OmegaConf.has_resolver("ail.by"):  # ${ail.by:${rl.name},{ppo: 1, td3: 2}}
        OmegaConf.register_new_resolver("ail.by", lambda key, options: options[key])
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)
    cs.store(group="schema/rl", name="ppo", node=PPOConfig, package="rl")
    cs.store(group="schema/rl", name="td3", node=TD3Config, package="rl")


def one_line(err: Exception) -> str:
    """A composition error in one line: its first line (with the next where the first only
    announces it, as Hydra's "... raised while composing config:"), its cause, the valid
    options."""
    lines = str(err).splitlines()
    message = lines[0]
    if message.endswith(":") and len(lines) > 1:
        message += f" {lines[1].strip()}"
    if err.__cause__ is not None:
        message += f": {str(err.__cause__).splitlines()[0]}"
    if isinstance(err, MissingConfigException) and err.options:
        message += f" (valid: {', '.join(err.options)})"
    return message

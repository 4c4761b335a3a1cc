"""What makes a config runnable, and a run folder its own: checks that run before training.

`validate` fails in one line on a config that cannot run. `check_folder_config` fails where a
folder already holds a run (finished, or a checkpoint) of another config: a result is only ever
reused for, or resumed into, the config that made it, or one that runs a TD3 run on to a larger
budget (`ail.config.lengthens`). `finished` says whether a folder's run is done for a config
(`ail.run_folder`: what the folder's files say).
"""

import importlib
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ail import demonstrations, run_folder
from ail.config import (
    ConfigError,
    FolderConflict,
    PPOConfig,
    TD3Config,
    differing_keys,
    lengthens,
)
from ail.discriminator import CRITIC_SQUASHES, LOSSES
from ail.envs import check_env, recorded_features
from ail.networks import PRECISIONS

RL_SCHEMAS = {"ppo": PPOConfig, "td3": TD3Config}
EPOCHS_OVER = ("min", "expert", "policy")  # see DiscriminatorConfig.epoch_over


# Counts and sizes that a run divides by or loops over; the learner's own by its schema.
POSITIVE_INTEGERS = ("total_steps", "eval.interval", "eval.episodes", "threads",
                     "checkpoint.interval", "logger.log_every", "demonstrations.subsample",
                     "discriminator.batch_size", "discriminator.update_every",
                     "discriminator.epochs", "discriminator.warmup_epochs")  # fmt: skip
POSITIVE_NUMBERS = ("rl.lr", "discriminator.lr")  # 0 learns nothing; Adam refuses a negative one
RL_POSITIVE_INTEGERS = {
    "ppo": ("rollout_steps", "epochs", "minibatches"),
    "td3": ("batch_size", "actor_delay", "steps_per_batch", "buffer_size"),
}
NON_NEGATIVE_INTEGERS = ("discriminator.start_steps", "discriminator.warmup_updates")
SEEDS = 2**32  # 32-bit seeds, as the official TD3 code's np.random.seed(seed) takes them


def check_integer(
    cfg: DictConfig, key: str, low: int, words: str, high: int | None = None, null: bool = False
) -> None:
    """`key` is an integer in [low, high) (`words` says so in the error); with `null`, or None."""
    value = OmegaConf.select(cfg, key)
    if value is None and null:
        return
    if (
        not isinstance(value, int) or isinstance(value, bool) or value < low
        or (high is not None and value >= high)
    ):  # fmt: skip
        raise ConfigError(f"{key} must be {words}, got {value!r}")


def check_launcher(cfg: DictConfig) -> None:
    """The population launcher's `size` (members at most) and `processes` (null: every core)."""
    if "size" not in cfg.hydra.launcher:
        return  # another launcher: its own settings
    check_integer(cfg, "hydra.launcher.size", 1, "a positive integer")
    check_integer(cfg, "hydra.launcher.processes", 1, "a positive integer", null=True)


def validate(cfg: DictConfig) -> None:
    if cfg.rl.name not in RL_SCHEMAS:
        raise ConfigError(f"rl={cfg.rl.name!r} is not one of {sorted(RL_SCHEMAS)}")
    rl_keys = [f"rl.{key}" for key in RL_POSITIVE_INTEGERS[cfg.rl.name]]
    for key in (*POSITIVE_INTEGERS, *rl_keys):
        check_integer(cfg, key, 1, "a positive integer")
    check_integer(cfg, "rl.lr_horizon", 1, "a positive integer", null=True)  # null: total_steps
    rl_start = ("rl.start_steps",) if "start_steps" in cfg.rl else ()
    for key in (*rl_start, *NON_NEGATIVE_INTEGERS):  # the discriminator's may follow the rl's
        check_integer(cfg, key, 0, "a non-negative integer")
    check_integer(cfg, "seed", 0, f"an integer in [0, {SEEDS})", SEEDS)
    minutes = OmegaConf.select(cfg, "checkpoint.every_minutes")
    if minutes is not None and not minutes > 0:
        raise ConfigError(f"checkpoint.every_minutes must be positive or null, got {minutes!r}")
    choices = {
        "discriminator.epoch_over": EPOCHS_OVER,
        "discriminator.critic_squash": tuple(CRITIC_SQUASHES),
        "demonstrations.selection": demonstrations.SELECTIONS,
        "precision": tuple(PRECISIONS),
        "discriminator.name": LOSSES,
    }
    for key, allowed in choices.items():
        value = OmegaConf.select(cfg, key)
        if value not in allowed:
            raise ConfigError(f"{key} must be one of {', '.join(allowed)}, got {value!r}")
    try:  # `rl` options are typed by their own schema; `+rl.key=...` must not slip past it
        OmegaConf.merge(
            OmegaConf.structured(RL_SCHEMAS[cfg.rl.name]), OmegaConf.to_container(cfg.rl)
        )
    except OmegaConfBaseException as err:
        raise ConfigError(f"rl={cfg.rl.name}: {str(err).splitlines()[0]}") from None
    for key in (*POSITIVE_NUMBERS, *(("rl.updates_per_step",) if cfg.rl.name == "td3" else ())):
        value = OmegaConf.select(cfg, key)
        if not value > 0:
            raise ConfigError(f"{key} must be positive, got {value!r}")
    if cfg.rl.name == "td3" and cfg.rl.buffer_size < cfg.rl.start_steps:
        raise ConfigError(
            f"rl.buffer_size={cfg.rl.buffer_size} is less than rl.start_steps="
            f"{cfg.rl.start_steps}: TD3 learns once its buffer holds that many, so it never would"
        )
    if cfg.reward.shape is not None:
        target = str(cfg.reward.shape.get("_target_"))
        module, _, name = target.rpartition(".")
        try:
            callable(getattr(importlib.import_module(module), name))
        except (ImportError, AttributeError, ValueError) as err:
            raise ConfigError(
                f"reward.shape._target_={target!r} does not resolve ({err})"
            ) from None
    if cfg.absorbing and cfg.reward.shape is None:
        raise ConfigError(
            "absorbing=true learns the absorbing state's reward with the discriminator, and "
            "reward=env trains none: choose a reward shape or absorbing=false"
        )
    if cfg.reward.shape is not None:
        folder = demonstrations.folder_for(cfg.env.name, cfg.demonstrations.root)
        recorded = demonstrations.recorded_trajectories(folder)
        experts = cfg.experts
        if recorded is not None and not 1 <= experts <= recorded:
            raise ConfigError(
                f"experts must be between 1 and {recorded} (the trajectories recorded in "
                f"{folder / demonstrations.DATA_FILE}), got {experts}"
            )
    try:
        check_env(cfg.env)
        if cfg.reward.shape is not None:  # demonstrations of the task's own observation fit?
            recorded_features(cfg.env)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    device = resolve_device(cfg.device)
    if cfg.precision == "bf16" and device.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise ConfigError("precision=bf16, but this GPU has no bf16 matmuls: use precision=fp32")


def resolve_device(name: str) -> torch.device:
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda, but no CUDA GPU is visible: use device=cpu")
    return device


def check_checkpoint(
    state: dict, cfg: DictConfig, checkpoint: Path, metadata: dict | None = None
) -> None:
    """A checkpoint (`state`, read from `checkpoint`) resumes only as a run of `cfg`: made by
    its config (`check_folder_config`), and with the expert data the task's folder holds now
    (`metadata`, as the run read it; else read now): one of a re-recorded expert would go on
    imitating other data. Checkpoints saved before they recorded their data pass; a run on the
    environment's reward records none (`demonstrations.imitated_sha256`)."""
    check_folder_config(state["config"], OmegaConf.to_container(cfg, resolve=True), checkpoint)
    if "demonstrations_sha256" not in state:
        return
    saved = state["demonstrations_sha256"]
    current = demonstrations.imitated_sha256(cfg, metadata)
    if saved != current:
        raise ConfigError(
            f"{checkpoint} was made with expert data of {_sha(saved)}, but the task's expert "
            f"folder now holds {_sha(current)}: resume with the data it was made with, or "
            "start the run again in another folder"
        )


def _sha(sha256: str | None) -> str:
    return "none" if sha256 is None else f"sha256 {sha256[:12]}…"


def check_folder_config(saved: dict, requested: dict, what: Path) -> None:
    """Raise FolderConflict naming the keys where `saved` (the config that made `what`)
    differs from the `requested` config in anything that changes results, unless `requested`
    only runs `saved` on to a larger budget (`lengthens`)."""
    differing = differing_keys(saved, requested)
    if differing and not lengthens(saved, requested):
        raise FolderConflict(
            f"{what} was made with another config (differs in {', '.join(differing)}): "
            "use a new output folder or the same config"
        )


def finished_config(folder: Path) -> dict:
    """The config that made a folder's summary.json."""
    saved = run_folder.saved_config(folder)
    if saved is None:
        raise FolderConflict(
            f"{folder} holds {run_folder.SUMMARY} but no {run_folder.CONFIG}: what ran is unknown"
        )
    return saved


def check_finished_run(folder: Path, requested: dict) -> bool:
    """A folder's summary.json answers only for the config in its config.yaml. True: it
    answers for `requested`; False: `requested` runs it on to a larger budget (`lengthens`)."""
    saved = finished_config(folder)
    check_folder_config(saved, requested, Path(folder) / run_folder.SUMMARY)
    return not lengthens(saved, requested)


def finished(cfg: DictConfig, out_dir: Path) -> bool:
    """Whether `out_dir` holds the finished run of `cfg`. False where it holds none, or one
    that `cfg` runs on to a larger budget from its checkpoint; a FolderConflict where it holds
    another config's, or one to run on with no checkpoint left."""
    if not run_folder.is_finished(out_dir):
        return False
    if check_finished_run(out_dir, OmegaConf.to_container(cfg, resolve=True)):
        return True
    if run_folder.find_checkpoint(out_dir, cfg.checkpoint.portable_dir) is None:
        raise FolderConflict(
            f"{out_dir} finished a shorter budget and holds no {run_folder.CHECKPOINT} to run "
            "on from: use a new output folder"
        )
    return False

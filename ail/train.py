"""The training loop: one for every algorithm, reward shape and task.

    python -m ail.train reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4

Each iteration: collect -> update the discriminator -> relabel rewards with the chosen shape ->
RL update -> every `eval.interval` steps evaluate the deterministic policy -> log.
"""

import math
import sys
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ail import demonstrations
from ail.config import PPOConfig, TD3Config, register_configs
from ail.discriminator import Discriminator
from ail.envs import check_env_id, make_env
from ail.files import atomic_torch_save
from ail.metrics import IntervalMeans, Progress, RunRecorder, algo_name
from ail.normalization import ObservationNormalizer
from ail.ppo import PPO
from ail.rewards import DiscriminatorReward, EnvironmentReward, ReturnScaler
from ail.td3 import TD3

LEARNERS = {"ppo": PPO, "td3": TD3}
RL_SCHEMAS = {"ppo": PPOConfig, "td3": TD3Config}
EVAL_SEED_OFFSET = 10_000  # evaluation episodes never share seeds with training episodes


class ConfigError(ValueError):
    """A config that cannot run; raised before any training starts."""


def validate(cfg: DictConfig) -> None:
    for key in ("total_steps", "eval.interval", "eval.episodes", "threads", "checkpoint.interval"):
        value = OmegaConf.select(cfg, key)
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ConfigError(f"{key} must be a positive integer, got {value!r}")
    if cfg.rl.name not in LEARNERS:
        raise ConfigError(f"rl={cfg.rl.name!r} is not one of {sorted(LEARNERS)}")
    try:  # `rl` options are typed by their own schema; `+rl.key=...` must not slip past it
        OmegaConf.merge(
            OmegaConf.structured(RL_SCHEMAS[cfg.rl.name]), OmegaConf.to_container(cfg.rl)
        )
    except OmegaConfBaseException as err:
        raise ConfigError(f"rl={cfg.rl.name}: {str(err).splitlines()[0]}") from None
    check_env_id(cfg.env.id)


def resolve_device(name: str) -> torch.device:
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda, but no CUDA GPU is visible: use device=cpu")
    return device


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)


@torch.no_grad()
def evaluate(env: EnvBase, policy, episodes: int, max_steps: int) -> dict[str, float]:
    """Mean/std return and mean length of `episodes` deterministic-policy episodes."""
    returns, lengths = [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(episodes):
            episode = env.rollout(max_steps, policy, break_when_any_done=True)
            returns.append(episode["next", "reward"].sum().item())
            lengths.append(episode.shape[-1])
    return {
        "eval_return": float(np.mean(returns)),
        "eval_return_std": float(np.std(returns)),
        "eval_length": float(np.mean(lengths)),
    }


def episode_stats(batch) -> dict[str, float]:
    """True return and length of the episodes that ended in this batch."""
    done = batch["next", "done"]
    if not done.any():
        return {}
    return {
        "train_return": batch["next", "episode_reward"][done].mean().item(),
        "train_length": batch["next", "step_count"][done].float().mean().item(),
    }


def train(cfg: DictConfig, overrides: list[str] | None = None) -> dict:
    """Run one experiment into `cfg.output_dir`; returns its summary (also in summary.json)."""
    validate(cfg)
    device = resolve_device(cfg.device)
    torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)

    env = make_env(cfg.env, seed=cfg.seed)
    eval_env = make_env(cfg.env, seed=cfg.seed + EVAL_SEED_OFFSET)
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_dim = env.action_spec.shape[-1]
    obs_normalizer = ObservationNormalizer(obs_dim).to(device)
    learner = LEARNERS[cfg.rl.name](
        cfg.rl, obs_dim, env.action_spec, obs_normalizer, cfg.total_steps, device
    )

    adversarial = cfg.reward.shape is not None
    experts = None
    if adversarial:
        experts = demonstrations.load(
            cfg.env.name,
            cfg.env.id,
            obs_dim,
            action_dim,
            cfg.experts,
            cfg.demonstrations.subsample,
            cfg.demonstrations.root,
        ).to(device)
        d_cfg = cfg.discriminator
        discriminator = Discriminator(
            obs_dim,
            action_dim,
            obs_normalizer,
            d_cfg.name,
            d_cfg.hidden_sizes,
            d_cfg.lr,
            d_cfg.gradient_penalty,
        ).to(device)
        scaler = ReturnScaler(learner.gamma) if cfg.reward.normalize else None
        reward_fn = DiscriminatorReward(instantiate(cfg.reward.shape), discriminator, scaler)
    else:
        reward_fn = EnvironmentReward()
    anchors = experts.metadata if experts is not None else _anchors_if_recorded(cfg.env.name, cfg)

    collector = Collector(
        env,
        learner.policy,
        frames_per_batch=learner.frames_per_batch,
        total_frames=cfg.total_steps,
        init_random_frames=getattr(cfg.rl, "start_steps", None),
        policy_device=device,
        env_device="cpu",
        storing_device=device,
        auto_register_policy_transforms=False,  # the policies need no extra env transforms
    )
    out_dir = Path(cfg.output_dir)
    recorder = RunRecorder(out_dir, cfg, anchors)
    progress = Progress(cfg.total_steps, cfg.logger.log_every, _label(cfg))
    interval = IntervalMeans()
    steps, discriminator_updates, next_eval = 0, 0, cfg.eval.interval
    next_checkpoint, best_return = cfg.checkpoint.interval, -math.inf

    def state(step: int) -> dict:
        return {
            "step": step,
            "learner": learner.state_dict(),
            "obs_normalizer": obs_normalizer.state_dict(),
            "discriminator": discriminator.state_dict() if adversarial else None,
        }

    for batch in collector:  # 1. collect
        steps += batch.numel()
        learner.add(batch)
        interval.add(episode_stats(batch))

        # 2. update the discriminator on policy samples against expert samples
        if adversarial and steps // cfg.discriminator.update_every > discriminator_updates:
            d_cfg = cfg.discriminator
            epochs = (
                d_cfg.warmup_epochs
                if discriminator_updates < d_cfg.warmup_updates
                else d_cfg.epochs
            )
            count = max(epochs * d_cfg.update_every // d_cfg.batch_size, 1)
            interval.add(
                discriminator.update(
                    learner.policy_batches(d_cfg.batch_size, count),
                    experts.batches(d_cfg.batch_size, count),
                )
            )
            discriminator_updates = steps // d_cfg.update_every

        # 3. relabel: the shaped reward's statistics follow the current discriminator
        interval.add(reward_fn.observe(batch))
        # 4. RL update on relabelled rewards (PPO: the rollout; TD3: each sampled minibatch)
        interval.add(learner.update(reward_fn, steps))
        # Statistics change between iterations only, so collection and update agree.
        obs_normalizer.update(batch["observation"])

        # 5. evaluate, 6. log
        eval_return = None
        if steps >= next_eval or steps >= cfg.total_steps:
            stats = evaluate(eval_env, learner.policy, cfg.eval.episodes, cfg.env.max_episode_steps)
            recorder.log(steps, stats, interval.pop())
            eval_return = stats["eval_return"]
            next_eval = (steps // cfg.eval.interval + 1) * cfg.eval.interval
            if eval_return > best_return:  # the policy an expert is recorded from
                best_return = eval_return
                atomic_torch_save(state(steps) | stats, out_dir / "best.pt")
        if steps >= next_checkpoint:
            atomic_torch_save(state(steps), out_dir / "checkpoint.pt")
            next_checkpoint = (steps // cfg.checkpoint.interval + 1) * cfg.checkpoint.interval
        progress.update(steps, batch.numel(), eval_return)

    atomic_torch_save(state(steps), out_dir / "checkpoint.pt")
    progress.close()
    collector.shutdown()
    env.close()
    eval_env.close()
    return recorder.finish(steps, overrides or [])


def _label(cfg: DictConfig) -> str:
    return f"{cfg.env.name}/{algo_name(cfg)}/{cfg.reward.name}/s{cfg.seed}"


def _anchors_if_recorded(env_name: str, cfg: DictConfig) -> dict | None:
    """Normalization anchors for a run without a discriminator, when expert data exists."""
    try:
        return demonstrations.read_metadata(
            demonstrations.folder_for(env_name, cfg.demonstrations.root)
        )
    except demonstrations.DemonstrationError:
        return None


register_configs()


@hydra.main(config_path="../conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float:
    overrides = list(HydraConfig.get().overrides.task)
    try:
        summary = train(cfg, overrides)
    except (ConfigError, demonstrations.DemonstrationError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    value = summary["final_normalized_return"]
    return value if not math.isnan(value) else summary["final_return"]


def multirun_flag_first(argv: list[str]) -> list[str]:
    """Hydra's parser wants `-m` before the overrides; accept it anywhere, as in
    `python -m ail.train reward=sqrt -m seed=0,1`."""
    flags = [a for a in argv if a in ("-m", "--multirun")]
    return flags + [a for a in argv if a not in ("-m", "--multirun")]


if __name__ == "__main__":
    sys.argv[1:] = multirun_flag_first(sys.argv[1:])
    main()

"""The training loop: one for every algorithm, reward shape and task.

    python -m ail.train reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4

Each iteration: collect -> update the discriminator -> relabel rewards with the chosen shape ->
RL update -> every `eval.interval` steps evaluate the deterministic policy -> log.
"""

import json
import logging
import math
import shlex
import sys
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchrl import timeit

from ail import CONF_DIR, demonstrations
from ail.config import register_configs
from ail.discriminator import Discriminator
from ail.envs import Collector, Policy, make_env, run_episodes
from ail.files import atomic_copy, atomic_torch_save
from ail.metrics import IntervalMeans, Progress, RunRecorder, algo_name, console_logging
from ail.normalization import ObservationNormalizer
from ail.ppo import PPO
from ail.rewards import DiscriminatorReward, EnvironmentReward, ReturnScaler
from ail.td3 import TD3
from ail.validation import (
    ConfigError,
    FolderConflict,
    check_finished_run,
    check_folder_config,
    resolve_device,
    validate,
)

LEARNERS = {"ppo": PPO, "td3": TD3}
log = logging.getLogger("ail.train")


class NumericalError(FloatingPointError):
    """A NaN or inf in the losses, rewards or parameters: the run stops before saving it."""


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)


def segment_seed(seed: int, segment: int, stream: int) -> int:
    """A well-mixed 32-bit seed for the training (stream 0) or evaluation (1) env of a segment."""
    return int(np.random.SeedSequence([seed, segment, stream]).generate_state(1)[0])


def evaluate(env: gym.Env, policy: Policy, episodes: int) -> dict[str, float]:
    """Mean/std return and mean length of `episodes` episodes of the deterministic `policy`.
    A plain gymnasium loop: evaluation steps as many transitions as training late in a run,
    and needs no TensorDicts."""
    returns, lengths = run_episodes(env, policy, episodes)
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


@dataclass
class Parts:
    """Everything a run builds from its config; what a checkpoint saves and restores."""

    collector: Collector
    eval_env: gym.Env
    obs_normalizer: ObservationNormalizer
    learner: PPO | TD3
    discriminator: Discriminator | None
    experts: demonstrations.Demonstrations | None
    reward_fn: DiscriminatorReward | EnvironmentReward
    anchors: dict | None


@dataclass
class Counters:
    steps: int = 0
    segment: int = 0  # checkpoint segments completed
    discriminator_updates: int = 0
    discriminator_interval: int = 0  # steps // update_every at the last discriminator update
    next_eval: int = 0
    best_return: float = -math.inf


def build(cfg: DictConfig, device: torch.device) -> Parts:
    env, eval_env = make_env(cfg.env), make_env(cfg.env)
    obs_dim, action_dim = env.observation_space.shape[0], env.action_space.shape[0]
    obs_normalizer = ObservationNormalizer(obs_dim, max_count=cfg.obs_norm_steps).to(device)
    learner = LEARNERS[cfg.rl.name](
        cfg.rl, obs_dim, env.action_space, obs_normalizer, cfg.total_steps, device
    )
    collector = Collector(env, device)
    if cfg.reward.shape is None:  # the environment's reward: no discriminator, no experts
        folder = demonstrations.folder_for(cfg.env.name, cfg.demonstrations.root)
        try:
            anchors = demonstrations.read_metadata(folder)
        except demonstrations.DemonstrationError:
            anchors = None
        return Parts(
            collector, eval_env, obs_normalizer, learner, None, None, EnvironmentReward(), anchors
        )

    experts = demonstrations.load(
        cfg.env.name,
        cfg.env.id,
        obs_dim,
        action_dim,
        cfg.experts,
        cfg.demonstrations.subsample,
        cfg.demonstrations.root,
        cfg.demonstrations.selection,
        cfg.seed,
    ).to(device)
    d_cfg = cfg.discriminator
    discriminator = Discriminator(
        obs_dim, action_dim, obs_normalizer if d_cfg.normalize_observations else None,
        d_cfg.name, d_cfg.hidden_sizes, d_cfg.lr, d_cfg.gradient_penalty, d_cfg.critic_squash,
    ).to(device)  # fmt: skip
    scaler = ReturnScaler(learner.gamma) if cfg.reward.normalize else None
    reward_fn = DiscriminatorReward(instantiate(cfg.reward.shape), discriminator, scaler)
    return Parts(
        collector,
        eval_env,
        obs_normalizer,
        learner,
        discriminator,
        experts,
        reward_fn,
        experts.metadata,
    )


def collect(cfg: DictConfig, parts: Parts, counters: Counters):
    """Training batches from `counters.steps` to `total_steps`, as (batch, ends_segment).

    The run is cut into checkpoint segments. Each segment starts a new episode in the training
    env reseeded from (seed, segment), and reseeds the evaluation env too, so a run resumed from
    a segment's checkpoint sees exactly the episodes an uninterrupted run sees. The cut episode
    is not a termination: its last transition keeps its next state and bootstraps.
    """
    per_batch = parts.learner.frames_per_batch
    batches_per_segment = math.ceil(cfg.checkpoint.interval / per_batch)
    while counters.steps < cfg.total_steps:
        parts.collector.reset(seed=segment_seed(cfg.seed, counters.segment, 0))
        parts.eval_env.reset(seed=segment_seed(cfg.seed, counters.segment, 1))
        batches = min(
            batches_per_segment, math.ceil((cfg.total_steps - counters.steps) / per_batch)
        )
        for index in range(batches):
            with timeit("collect"):
                policy = parts.learner.acting_policy(explore=True)  # the current weights
                batch = parts.collector.collect(per_batch, policy)
            yield batch, index == batches - 1


def check_finite(metrics: dict[str, float], parts: Parts, step: int, out_dir: Path) -> None:
    """Stop within one update of a NaN/inf, pointing at the last checkpoint (which predates it)."""
    bad = [name for name, value in metrics.items() if not math.isfinite(value)]
    modules = {"learner": parts.learner, "discriminator": parts.discriminator}
    for owner, module in modules.items():
        if module is not None and not all(p.isfinite().all() for p in module.parameters()):
            bad.append(f"{owner} parameters")
    if bad:
        checkpoint = out_dir / "checkpoint.pt"
        last = (
            f"{checkpoint} (step {torch.load(checkpoint, weights_only=False)['counters']['steps']})"
            if checkpoint.exists()
            else "none yet"
        )
        raise NumericalError(
            f"non-finite {', '.join(bad)} at step {step}; last good checkpoint: {last}"
        )


def discriminator_due(d_cfg, counters: Counters) -> bool:
    """Once at each multiple of `update_every` from `start_steps` on (DOIL: 20480 for 20000)."""
    index = counters.steps // d_cfg.update_every
    first = (d_cfg.start_steps - 1) // d_cfg.update_every + 1
    return index >= first and index > counters.discriminator_interval


def discriminator_schedule(d_cfg, updates_done: int, expert_samples: int) -> tuple[int, int]:
    """(batch size, gradient steps) of the next discriminator update: `epochs` epochs
    (`warmup_epochs` for the first `warmup_updates` updates), each of as many batches as
    `epoch_over` says, with batches no larger than the expert data."""
    batch = min(d_cfg.batch_size, expert_samples)
    per_epoch = {
        "min": min(d_cfg.update_every // batch, expert_samples // batch),
        "expert": expert_samples // batch,
        "policy": d_cfg.update_every // batch,
    }[d_cfg.epoch_over]
    epochs = d_cfg.warmup_epochs if updates_done < d_cfg.warmup_updates else d_cfg.epochs
    return batch, max(per_epoch, 1) * epochs


def best_state(cfg: DictConfig, parts: Parts, counters: Counters, stats: dict) -> dict:
    """The best-evaluated policy so far, for recording an expert or watching the run: what
    acting needs, not what training needs."""
    return {
        "config": OmegaConf.to_container(cfg, resolve=True),
        "counters": asdict(counters),
        "policy": parts.learner.policy_state_dict(),
        "obs_normalizer": parts.obs_normalizer.state_dict(),
        **stats,
    }


def save_checkpoint(cfg: DictConfig, parts: Parts, counters: Counters, interval, out_dir: Path):
    """checkpoint.pt in the run folder and, with `checkpoint.portable_dir`, a copy without the
    replay buffer beside the run's best.pt and metrics.csv."""
    atomic_torch_save(checkpoint_state(cfg, parts, counters, interval), out_dir / "checkpoint.pt")
    if cfg.checkpoint.portable_dir:
        portable = Path(cfg.checkpoint.portable_dir)
        state = checkpoint_state(cfg, parts, counters, interval, with_data=False)
        atomic_torch_save(state, portable / "checkpoint.pt")
        for name in ("best.pt", "metrics.csv"):
            if (out_dir / name).exists():
                atomic_copy(out_dir / name, portable / name)


def checkpoint_state(
    cfg: DictConfig, parts: Parts, counters: Counters, interval, with_data: bool = True
) -> dict:
    """Everything a resume needs; `with_data=False` leaves out TD3's replay buffer."""
    disc = parts.discriminator
    scaler = getattr(parts.reward_fn, "scaler", None)
    return {
        "config": OmegaConf.to_container(cfg, resolve=True),
        "counters": asdict(counters),
        "learner": parts.learner.state_dict(with_data=with_data and cfg.checkpoint.replay_buffer),
        "obs_normalizer": parts.obs_normalizer.state_dict(),
        "discriminator": None
        if disc is None
        else {"net": disc.state_dict(), "optimizer": disc.optimizer.state_dict()},
        "reward_scaler": None if scaler is None else scaler.state_dict(),
        "interval": interval.state_dict(),
        "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()},
    }


def restore(checkpoint: Path, cfg: DictConfig, parts: Parts, interval) -> Counters:
    """Load a checkpoint into freshly built parts; refuses one made with another config."""
    state = torch.load(checkpoint, weights_only=False)
    check_folder_config(state["config"], OmegaConf.to_container(cfg, resolve=True), checkpoint)
    parts.learner.load_state_dict(state["learner"])
    parts.obs_normalizer.load_state_dict(state["obs_normalizer"])
    if parts.discriminator is not None:
        parts.discriminator.load_state_dict(state["discriminator"]["net"])
        parts.discriminator.optimizer.load_state_dict(state["discriminator"]["optimizer"])
    if state["reward_scaler"] is not None:
        parts.reward_fn.scaler.load_state_dict(state["reward_scaler"])
    interval.load_state_dict(state["interval"])
    torch.set_rng_state(state["rng"]["torch"])
    np.random.set_state(state["rng"]["numpy"])
    return Counters(**state["counters"])


def resume_checkpoint(cfg: DictConfig, out_dir: Path) -> Path | None:
    """The run folder's checkpoint.pt (an exact resume); else the portable copy, whose
    metrics.csv then seeds the run folder's (TD3's replay buffer refills from the policy)."""
    if (out_dir / "checkpoint.pt").exists():
        return out_dir / "checkpoint.pt"
    portable = Path(cfg.checkpoint.portable_dir or out_dir)
    if not (portable / "checkpoint.pt").exists():
        return None
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in ("best.pt", "metrics.csv"):
        if (portable / name).exists() and not (out_dir / name).exists():
            atomic_copy(portable / name, out_dir / name)
    return portable / "checkpoint.pt"


def train(cfg: DictConfig, overrides: list[str] | None = None) -> dict:
    """Run one experiment into `cfg.output_dir`; returns its summary (also in summary.json).

    Re-running into a folder with a finished run of the same config returns its summary; with
    a checkpoint of the same config, the run resumes from it. A folder holding a run of another
    config raises FolderConflict and is left as it was."""
    validate(cfg)
    device = resolve_device(cfg.device)
    out_dir = Path(cfg.output_dir)
    if (out_dir / "summary.json").exists():
        check_finished_run(out_dir, OmegaConf.to_container(cfg, resolve=True))
        return json.loads((out_dir / "summary.json").read_text())
    console_logging()
    log.info("[%s] %s into %s", _label(cfg), what_runs(cfg), out_dir)
    torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)
    parts = build(cfg, device)
    learner, discriminator, experts = parts.learner, parts.discriminator, parts.experts
    interval = IntervalMeans()
    counters = Counters(next_eval=cfg.eval.interval)
    resumed_from = None
    checkpoint = resume_checkpoint(cfg, out_dir)
    if checkpoint is not None:
        counters = restore(checkpoint, cfg, parts, interval)
        resumed_from = counters.steps
        log.info("[%s] resuming from step %d (%s)", _label(cfg), resumed_from, checkpoint)
    recorder = RunRecorder(out_dir, cfg, parts.anchors, resume_step=counters.steps or None)
    progress = Progress(
        cfg.total_steps, cfg.logger.log_every, _label(cfg), parts.anchors, counters.steps
    )
    d_cfg = cfg.discriminator

    for batch, ends_segment in collect(cfg, parts, counters):  # 1. collect
        counters.steps += batch.numel()
        learner.add(batch)
        metrics = episode_stats(batch)

        # 2. update the discriminator on policy samples against expert samples
        if discriminator is not None and discriminator_due(d_cfg, counters):
            size, count = discriminator_schedule(
                d_cfg, counters.discriminator_updates, len(experts)
            )
            with timeit("discriminator"):
                metrics |= discriminator.update(
                    learner.policy_batches(size, count), experts.batches(size, count)
                )
            counters.discriminator_interval = counters.steps // d_cfg.update_every
            counters.discriminator_updates += 1

        # 3. relabel: the shaped reward's statistics follow the current discriminator
        with timeit("relabel"):
            metrics |= parts.reward_fn.observe(batch)
        # 4. RL update on relabelled rewards (PPO: the rollout; TD3: each sampled minibatch)
        with timeit("rl_update"):
            metrics |= learner.update(parts.reward_fn, counters.steps)
        # Statistics change between iterations only, so collection and update agree.
        parts.obs_normalizer.update(batch["observation"])  # frozen after `obs_norm_steps`
        check_finite(metrics, parts, counters.steps, out_dir)
        interval.add(metrics)

        # 5. evaluate, 6. log
        eval_return = None
        if counters.steps >= counters.next_eval or counters.steps >= cfg.total_steps:
            with timeit("evaluation"):
                policy = learner.acting_policy(explore=False)
                stats = evaluate(parts.eval_env, policy, cfg.eval.episodes)
            eval_return = stats["eval_return"]
            counters.next_eval = (counters.steps // cfg.eval.interval + 1) * cfg.eval.interval
            with timeit("logging"):
                recorder.log(counters.steps, stats, interval.pop())
                if eval_return > counters.best_return:  # the policy an expert is recorded from
                    counters.best_return = eval_return
                    best = best_state(cfg, parts, counters, stats)
                    atomic_torch_save(best, out_dir / "best.pt")
        if ends_segment:
            counters.segment += 1
            with timeit("logging"):
                save_checkpoint(cfg, parts, counters, interval, out_dir)
        progress.update(counters.steps, eval_return)

    parts.collector.close()
    parts.eval_env.close()
    return recorder.finish(counters.steps, overrides or [], resumed_from)


def run(*overrides: str, output_dir: str | Path | None = None) -> dict:
    """Compose the config from command-line style overrides and train it; the summary.

        from ail.train import run
        summary = run("reward=sqrt", "env=walker2d", "seed=1", output_dir="runs/mine")

    Without `output_dir` the run goes where the command line would put it,
    runs/<env>/<reward>/<time>/ under the current folder."""
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=list(overrides), return_hydra_config=True)
    folder = output_dir if output_dir is not None else cfg.hydra.run.dir
    del cfg.hydra
    cfg.output_dir = str(folder)
    return train(cfg, list(overrides))


def interrupted_line(out_dir: Path, overrides: list[str]) -> str:
    """Where an interrupted run stands, and the command that resumes it there."""
    command = shlex.join(["python", "-m", "ail.train", *overrides, f"hydra.run.dir={out_dir}"])
    checkpoint = out_dir / "checkpoint.pt"
    if not checkpoint.exists():
        return f"interrupted before the first checkpoint in {out_dir}; start again: {command}"
    step = torch.load(checkpoint, weights_only=False, mmap=True)["counters"]["steps"]
    return f"interrupted; {out_dir} keeps its checkpoint of step {step}. Resume: {command}"


def what_runs(cfg: DictConfig) -> str:
    """One line on what a run trains, e.g. `1000000 steps of gail_ppo (gan + ppo) with
    R3 positive_log on Hopper-v5 from 5 expert trajectories, seed 0`."""
    if cfg.reward.shape is None:
        return f"{cfg.total_steps} steps of {cfg.rl.name} on {cfg.env.id}'s reward, seed {cfg.seed}"
    reward = f"{cfg.reward.paper_id} {cfg.reward.name}".strip()
    return (
        f"{cfg.total_steps} steps of {algo_name(cfg)} ({cfg.discriminator.name} + {cfg.rl.name}) "
        f"with {reward} on {cfg.env.id} from {cfg.experts} expert trajectories, seed {cfg.seed}"
    )


def _label(cfg: DictConfig) -> str:
    return f"{cfg.env.name}/{algo_name(cfg)}/{cfg.reward.name}/s{cfg.seed}"


register_configs()


@hydra.main(config_path="../conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    try:
        summary = train(cfg, list(hydra_cfg.overrides.task))
    except KeyboardInterrupt:
        if hydra_cfg.mode == RunMode.MULTIRUN:
            raise  # ends the sweep; its summary counts the jobs
        overrides = list(hydra_cfg.overrides.task)
        sys.exit(f"error: {interrupted_line(Path(cfg.output_dir), overrides)}")
    except FolderConflict as err:  # the folder is someone else's: write nothing into it
        if hydra_cfg.mode == RunMode.MULTIRUN:
            raise
        sys.exit(f"error: {err}")
    except Exception as err:
        # Kept beside the run so a sweep's summary can point at it.
        Path(cfg.output_dir, "error.txt").write_text(traceback.format_exc())
        if hydra_cfg.mode == RunMode.MULTIRUN:
            raise  # the launcher records the failure and runs the other jobs
        if not isinstance(err, (ConfigError, NumericalError, demonstrations.DemonstrationError)):
            raise
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    value = summary["final_normalized_return"]
    return value if not math.isnan(value) else summary["final_return"]


if __name__ == "__main__":
    from ail.preflight import multirun_flag_first, preflight

    sys.argv[1:] = multirun_flag_first(sys.argv[1:])
    preflight(sys.argv[1:])
    main()

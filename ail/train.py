"""The training loop: one for every algorithm, reward shape and task.

    python -m ail.train reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4

Each iteration: collect -> update the discriminator -> relabel rewards with the chosen shape ->
RL update -> every `eval.interval` steps evaluate the deterministic policy -> log.

The loop trains a population: members that differ only in their seed and reward shape, stacked
in every network and statistic (`ail.members`) and stepped in lockstep, each writing its own run
folder. A single run is a population of one; the default sweep launcher makes a sweep's jobs
populations.
"""

import functools
import logging
import math
import shlex
import sys
import time
from pathlib import Path

import gymnasium as gym
import hydra
import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf
from torchrl import timeit

from ail import CONF_DIR, demonstrations, formats, mkl, run_folder
from ail.checkpoints import (
    Counters,
    Member,
    Parts,
    Terminated,
    install_stop_handlers,
    mid_segment_states,
    restore,
    resume_checkpoint,
    save_checkpoints,
    save_evaluated_policy,
    stop_requested,
    stopped_after_checkpoint,
    without_replay_buffer,
)
from ail.config import (
    NEUTRAL_KEYS,
    ConfigError,
    FolderConflict,
    flatten,
    register_configs,
    unused_prefixes,
)
from ail.envs import Policy, make_resumable_env, run_episodes
from ail.factory import build
from ail.metrics import Progress, RunRecorder, algo_name, console_logging
from ail.networks import matmul_precision, native_bf16
from ail.provenance import cpuinfo_fields, torch_uses_mkl
from ail.schedule import discriminator_due, discriminator_schedule
from ail.validation import (
    finished,
    resolve_device,
    validate,
)

# What the members of one population may differ in: the seed, and the reward shape (which
# only maps each member's logits to its rewards).
MEMBER_KEYS = NEUTRAL_KEYS | {"seed"}
MEMBER_PREFIXES = ("reward.",)
SHARED_KEYS = {"reward.normalize"}


def member_key(key: str) -> bool:
    """Whether the members of one population may differ in `key` of their flattened configs."""
    return key in MEMBER_KEYS or (key.startswith(MEMBER_PREFIXES) and key not in SHARED_KEYS)


log = logging.getLogger("ail.train")


class NumericalError(FloatingPointError):
    """A NaN or inf in the losses, rewards or parameters: the run stops before saving it.
    `member` is the population member it happened in."""

    def __init__(self, message: str, member: int = 0):
        super().__init__(message)
        self.member = member


def segment_batches(cfg: DictConfig, per_batch: int) -> int:
    """The batches of a checkpoint segment: `checkpoint.interval` steps in whole batches."""
    return math.ceil(cfg.checkpoint.interval / per_batch)


def segment_seed(seed: int, segment: int, stream: int) -> int:
    """A well-mixed 32-bit seed for the training (stream 0) or evaluation (1) env of a segment."""
    return int(np.random.SeedSequence([seed, segment, stream]).generate_state(1)[0])


def evaluate(envs: list[gym.Env], policy: Policy, episodes: int) -> list[dict[str, float]]:
    """Each member's mean/std return and mean length of `episodes` episodes of its
    deterministic policy, all members stepped together. A plain gymnasium loop: evaluation
    steps as many transitions as training late in a run, and needs no TensorDicts."""
    returns, lengths = run_episodes(envs, policy, episodes)
    return [
        {
            "eval_return": float(np.mean(r)),
            "eval_return_std": float(np.std(r)),
            "eval_length": float(np.mean(n)),
        }
        for r, n in zip(returns, lengths, strict=True)
    ]


def episode_stats(batch) -> list[dict[str, float]]:
    """Each member's true return and length of the episodes that ended in this batch."""
    stats = []
    for member in batch.unbind(0):
        done = member["next", "done"]
        stats.append(
            {
                "train_return": member["next", "episode_reward"][done].mean().item(),
                "train_length": member["next", "step_count"][done].float().mean().item(),
            }
            if done.any()
            else {}
        )
    return stats


def merge(metrics: list[dict], more: list[dict]) -> list[dict]:
    """Each member's metrics with its `more`."""
    return [a | b for a, b in zip(metrics, more, strict=True)]


def collect(cfgs: list[DictConfig], parts: Parts, counters: Counters):
    """Training batches [members, frames] from `counters.steps` to `total_steps`, as
    (batch, ends_segment).

    The run is cut into checkpoint segments. Each segment starts a new episode in every
    member's training env, fresh and seeded from (its seed, segment), and in a fresh evaluation
    env seeded likewise, so a run resumed from a segment's checkpoint sees exactly the episodes
    an uninterrupted run sees. The cut episode is not a termination: its last transition keeps its
    next state and bootstraps.
    """
    cfg = cfgs[0]
    per_batch = parts.learner.frames_per_batch
    batches_per_segment = segment_batches(cfg, per_batch)
    fresh = True  # build()'s envs have run nothing yet
    while counters.steps < cfg.total_steps:
        # A checkpoint saved inside a segment (on SIGTERM) restored its envs: go on there.
        if counters.batch_in_segment == 0:
            if not fresh:
                renew_envs(parts, cfg)
            parts.collector.reset([segment_seed(c.seed, counters.segment, 0) for c in cfgs])
            for c, env in zip(cfgs, parts.eval_envs, strict=True):
                env.reset(seed=segment_seed(c.seed, counters.segment, 1))
        fresh = False
        start = counters.steps - counters.batch_in_segment * per_batch
        batches = min(batches_per_segment, math.ceil((cfg.total_steps - start) / per_batch))
        for index in range(counters.batch_in_segment, batches):
            with timeit("collect"):
                policy = parts.learner.acting_policy(explore=True)  # the current weights
                batch = parts.collector.collect(per_batch, policy)
            yield batch, index == batches - 1


def renew_envs(parts: Parts, cfg: DictConfig) -> None:
    """Fresh training and evaluation envs for a segment: Box2D (BipedalWalker) keeps state
    across an env's resets, so a resumed segment would otherwise start from other envs than an
    uninterrupted run's (and a Box2D env's `ActionLog` starts empty again)."""
    parts.collector.close()
    parts.collector.envs = [
        make_resumable_env(cfg.env, cfg.absorbing) for _ in parts.collector.envs
    ]
    for index, env in enumerate(parts.eval_envs):
        env.close()
        parts.eval_envs[index] = make_resumable_env(cfg.env, cfg.absorbing)


def check_finite(metrics: list[dict], parts: Parts, step: int, members: list[Member]) -> None:
    """Stop within one update of a NaN/inf, pointing at the last checkpoint (which predates it)."""
    count = len(members)
    modules = {"learner": parts.learner, "discriminator": parts.discriminator}
    finite = {
        owner: torch.stack(
            [p.detach().reshape(count, -1).isfinite().all(1) for p in module.parameters()]
        ).all(0)
        for owner, module in modules.items()
        if module is not None
    }
    for index, member in enumerate(members):
        bad = [name for name, value in metrics[index].items() if not math.isfinite(value)]
        bad += [f"{owner} parameters" for owner, ok in finite.items() if not ok[index]]
        if bad:
            checkpoint = member.out_dir / run_folder.CHECKPOINT
            last = (
                f"{checkpoint} (step {run_folder.checkpoint_step(checkpoint)})"
                if checkpoint.exists()
                else "none yet"
            )
            raise NumericalError(
                f"non-finite {', '.join(bad)} at step {step}; last good checkpoint: {last}", index
            )


ENVIRONMENT_REWARD = "reward.shape (the environment's reward or a discriminator's)"


def shared_config(cfg: DictConfig) -> dict:
    """What the members of one population share: the flattened config but for the keys they
    may differ in (`member_key`) and the keys nothing reads (`unused_prefixes`); and whether
    the reward is the environment's."""
    unused = unused_prefixes(cfg)
    flat = flatten(OmegaConf.to_container(cfg, resolve=True))
    shared = {k: v for k, v in flat.items() if not member_key(k) and not k.startswith(unused)}
    return shared | {ENVIRONMENT_REWARD: cfg.reward.shape is None}


def check_members(cfgs: list[DictConfig]) -> None:
    """A population's members may differ only in seed and reward shape (`member_key`), and
    not share a folder."""
    first = shared_config(cfgs[0])
    for cfg in cfgs[1:]:
        current = shared_config(cfg)
        other = sorted(k for k in first.keys() | current.keys() if first.get(k) != current.get(k))
        if first[ENVIRONMENT_REWARD] != current[ENVIRONMENT_REWARD]:
            other = [ENVIRONMENT_REWARD]  # the imitation keys differ with it
        if other:
            raise ConfigError(
                f"population members differ in {', '.join(other)}, not only in seed and "
                "reward shape"
            )
    for key in ("output_dir", "checkpoint.portable_dir"):
        folders = [OmegaConf.select(c, key) for c in cfgs]
        folders = [str(Path(f).resolve()) for f in folders if f]
        if len(set(folders)) < len(folders):
            raise ConfigError(f"population members share a folder ({key})")


def train(cfg: DictConfig, overrides: list[str] | None = None) -> dict:
    """Run one experiment into `cfg.output_dir`; returns its summary (also in summary.json).
    See `train_population`."""
    return train_population([cfg], [overrides or []])[0]


def train_population(cfgs: list[DictConfig], overrides: list[list[str]]) -> list[dict]:
    """Train the members `cfgs` (differing only in seed, reward shape and folder) as one
    population, each into its `output_dir`; returns their summaries (also in summary.json).

    A member whose folder holds a finished run of the same config returns that summary and is
    not trained; members with checkpoints of the same config, or of a TD3 run this one
    lengthens, resume from them. A folder holding a run of another config raises FolderConflict,
    one another process is training into FolderBusy, and either is left as it was."""
    for cfg in cfgs:
        validate(cfg)
    check_members(cfgs)
    with run_folder.training_lock([Path(cfg.output_dir) for cfg in cfgs]):
        return _train_population(cfgs, overrides)


def _train_population(cfgs: list[DictConfig], overrides: list[list[str]]) -> list[dict]:
    summaries: list[dict | None] = [None] * len(cfgs)
    members = []
    for index, (cfg, job_overrides) in enumerate(zip(cfgs, overrides, strict=True)):
        out_dir = Path(cfg.output_dir)
        if finished(cfg, out_dir):
            summaries[index] = run_folder.read_summary(out_dir)
        else:
            members.append((index, Member(cfg, job_overrides, out_dir)))
    if members:
        try:
            trained = run_population([member for _, member in members])
        except NumericalError as err:  # name the member among the configs given
            err.member = members[err.member][0]
            raise
        for (index, _), summary in zip(members, trained, strict=True):
            summaries[index] = summary
    return summaries


def run_population(members: list[Member]) -> list[dict]:
    """The loop, for members that have not finished."""
    cfgs = [member.cfg for member in members]
    cfg = cfgs[0]
    device = resolve_device(cfg.device)
    console_logging()
    for member in members:
        log.info("[%s] %s into %s", _label(member.cfg), what_runs(member.cfg), member.out_dir)
    if cfg.precision == "bf16" and device.type == "cpu" and not native_bf16():
        log.warning(
            "precision=bf16 on a CPU without bf16 arithmetic (no AVX512-BF16 or AMX): its "
            "matmuls run emulated, tens of times slower than precision=fp32"
        )
    # torch_uses_mkl, not torch.backends here: `python -m ail.train` makes this module
    # __main__, whose functions joblib's and submitit's launchers pickle by value, submodules
    # they name included, and torch.backends does not pickle
    if device.type == "cpu" and (advice := mkl.advice(cpuinfo_fields(), torch_uses_mkl())):
        log.warning(advice)
    torch.set_num_threads(cfg.threads)
    parts = build(cfgs, device)
    learner, discriminator, experts = parts.learner, parts.discriminator, parts.experts
    if experts is not None:  # None on the environment's reward
        for member, data in zip(members, experts, strict=True):
            log.info("[%s] imitates %s", _label(member.cfg), data.describe())
    if cfg.absorbing:
        for member, data in zip(members, experts, strict=True):
            absorbing = int((data.observations[:, -1] == 1).sum())
            log.info("[%s] absorbing states: %d of the %d expert samples are the absorbing "
                     "state", _label(member.cfg), absorbing, len(data))  # fmt: skip
    counters = Counters(next_eval=cfg.eval.interval)
    resumed_from, saved_segments = None, [None] * len(members)
    refilled_buffer = False  # resumed without TD3's replay buffer
    checkpoints = [resume_checkpoint(m.cfg, m.out_dir) for m in members]
    if any(c is not None for c in checkpoints):
        if any(c is None for c in checkpoints):
            raise ConfigError(
                "some members have checkpoints and some do not: resume them as separate populations"
            )
        states = [formats.load(c) for c in checkpoints]
        counters = restore(states, checkpoints, members, parts)
        resumed_from = counters.steps
        saved_segments = [state.get("segments") for state in states]  # None: saved before them
        refilled_buffer = without_replay_buffer(states[0])  # all members' (restore refuses a mix)
        for member, checkpoint, state in zip(members, checkpoints, states, strict=True):
            label = _label(member.cfg)
            log.info("[%s] resuming from step %d (%s)", label, resumed_from, checkpoint)
            if refilled_buffer:  # its summary's segment says so too
                log.warning("[%s] %s holds no replay buffer: TD3 refills it from the current "
                            "policy, so the run goes on unlike an uninterrupted one", label,
                            checkpoint)  # fmt: skip
            old_budget = state["config"]["total_steps"]
            warn_if_lengthened_apart(member.cfg, old_budget, resumed_from, learner)
    for member, segments in zip(members, saved_segments, strict=True):
        # A lengthened run is unfinished until its new budget: its old summary would answer
        # for the new config if it stopped on the way.
        (member.out_dir / run_folder.SUMMARY).unlink(missing_ok=True)
        member.recorder = RunRecorder(
            member.out_dir, member.cfg, parts.anchors, counters.steps or None, segments,
            refilled_buffer,
        )  # fmt: skip
        member.progress = Progress(
            cfg.total_steps, member.cfg.logger.log_every, _label(member.cfg), parts.anchors,
            counters.steps, learner.learning,
        )  # fmt: skip
    d_cfg = cfg.discriminator
    updates_precision = functools.partial(matmul_precision, cfg.precision)
    minutes, last_checkpoint = cfg.checkpoint.every_minutes, time.monotonic()

    for batch, ends_segment in collect(cfgs, parts, counters):  # 1. collect
        counters.steps += batch.shape[1]
        learner.add(batch)
        metrics = episode_stats(batch)

        # 2. update the discriminator on policy samples against expert samples
        if discriminator is not None and discriminator_due(d_cfg, counters):
            size, count = discriminator_schedule(
                d_cfg, counters.discriminator_updates, len(experts[0])
            )
            expert_batches = demonstrations.member_batches(experts, size, count, parts.generators)
            with updates_precision(), timeit("discriminator"):
                update = discriminator.update(learner.policy_batches(size, count), expert_batches)
            metrics = merge(metrics, update)
            counters.discriminator_interval = counters.steps // d_cfg.update_every
            counters.discriminator_updates += 1

        # 3. relabel: the shaped reward's statistics follow the current discriminator
        with updates_precision(), timeit("relabel"):
            metrics = merge(metrics, parts.reward_fn.observe(batch))
        # 4. RL update on relabelled rewards (PPO: the rollout; TD3: each sampled minibatch)
        with updates_precision(), timeit("rl_update"):
            metrics = merge(metrics, learner.update(parts.reward_fn, counters.steps))
        # Statistics change between iterations only, so collection and update agree.
        parts.obs_normalizer.update(batch["observation"])  # frozen after `obs_norm_steps`
        check_finite(metrics, parts, counters.steps, members)
        for member, member_metrics in zip(members, metrics, strict=True):
            member.interval.add(member_metrics)

        # 5. evaluate, 6. log
        eval_stats = None
        if counters.steps >= counters.next_eval or counters.steps >= cfg.total_steps:
            with timeit("evaluation"):
                policy = learner.acting_policy(explore=False)
                eval_stats = evaluate(parts.eval_envs, policy, cfg.eval.episodes)
            counters.next_eval = (counters.steps // cfg.eval.interval + 1) * cfg.eval.interval
            with timeit("logging"):
                for index, (member, stats) in enumerate(zip(members, eval_stats, strict=True)):
                    member.recorder.log(counters.steps, stats, member.interval.pop())
                    save_evaluated_policy(member, index, parts, counters, stats)
        counters.batch_in_segment = 0 if ends_segment else counters.batch_in_segment + 1
        if ends_segment:
            counters.segment += 1
            with timeit("logging"):
                save_checkpoints(members, parts, counters)
            last_checkpoint = time.monotonic()
        elif minutes is not None and time.monotonic() - last_checkpoint >= 60 * minutes:
            with timeit("logging"):
                save_current_step(members, parts, counters)
            last_checkpoint = time.monotonic()
        for index, member in enumerate(members):
            eval_return = None if eval_stats is None else eval_stats[index]["eval_return"]
            member.progress.update(counters.steps, eval_return, learner.learning)
        if stop_requested():  # SIGTERM, or SLURM's signal before preemption
            stop_here(members, parts, counters, ends_segment)

    parts.collector.close()
    for env in parts.eval_envs:
        env.close()
    return [
        member.recorder.finish(counters.steps, member.overrides, resumed_from) for member in members
    ]


def warn_if_lengthened_apart(cfg: DictConfig, old_budget: int, resumed_step: int, learner) -> None:
    """A run lengthened from `old_budget` equals a run of its new budget from the start where
    it stopped before reaching the old budget (nothing it computed read the budget), or where
    the old budget ended a checkpoint segment and fell on an evaluation; otherwise say how it
    differs."""
    if old_budget >= cfg.total_steps or resumed_step < old_budget:
        return
    per_batch = learner.frames_per_batch
    segment = segment_batches(cfg, per_batch) * per_batch
    apart = []
    if old_budget % segment:
        apart.append(f"its checkpoint segment ({segment} steps): it starts a new episode there")
    if old_budget % cfg.eval.interval:
        apart.append(f"eval.interval ({cfg.eval.interval}): it keeps that step's final evaluation")
    if apart:
        log.warning(
            "[%s] runs on from its old budget of %d steps, which is not a multiple of %s; so "
            "its metrics are not those of a %d-step run from the start",
            _label(cfg), old_budget, "; nor of ".join(apart), cfg.total_steps,
        )  # fmt: skip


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
    checkpoint = out_dir / run_folder.CHECKPOINT
    if not checkpoint.exists():
        return f"interrupted before the first checkpoint in {out_dir}; start again: {command}"
    step = run_folder.checkpoint_step(checkpoint)
    return f"interrupted; {out_dir} keeps its checkpoint of step {step}. Resume: {command}"


def what_runs(cfg: DictConfig) -> str:
    """One line on what a run trains, e.g. `1000000 steps of gail_ppo (gan + ppo) with
    R3 positive_log on Hopper-v5 from 5 expert trajectories, seed 0`."""
    if cfg.reward.shape is None:
        return f"{cfg.total_steps} steps of {cfg.rl.name} on {cfg.env.id}'s reward, seed {cfg.seed}"
    reward = f"{cfg.reward.paper_id} {cfg.reward.name}".strip()
    absorbing = " with absorbing states" if cfg.absorbing else ""
    return (
        f"{cfg.total_steps} steps of {algo_name(cfg)} ({cfg.discriminator.name} + {cfg.rl.name}) "
        f"with {reward} on {cfg.env.id}{absorbing} from {cfg.experts} expert trajectories, "
        f"seed {cfg.seed}"
    )


def save_current_step(members: list[Member], parts: Parts, counters: Counters) -> None:
    """A checkpoint of this step inside a segment, its envs mid-episode, where they can be
    saved (`mid_segment_states`); the segment's own checkpoint stays where they cannot."""
    envs = mid_segment_states(parts)
    if envs is not None:
        save_checkpoints(members, parts, counters, envs)


def stop_here(members: list[Member], parts: Parts, counters: Counters, ends_segment: bool):
    """The end of a stopped run: a checkpoint of this step (the segment's own at its end), the
    handlers waiting for it, then Terminated."""
    if not ends_segment:
        save_current_step(members, parts, counters)
    stopped_after_checkpoint()
    raise Terminated("SIGTERM")


def log_to_files(message: str) -> None:
    """`message` into the run's log files (Hydra's train.log) and not the console, which
    gets it on stderr as the command's error line."""
    record = logging.LogRecord("ail.train", logging.ERROR, __file__, 0, message, None, None)
    for handler in logging.getLogger().handlers:
        if isinstance(handler, logging.FileHandler):
            handler.emit(record)


def _label(cfg: DictConfig) -> str:
    return f"{cfg.env.name}/{algo_name(cfg)}/{cfg.reward.name}/s{cfg.seed}"


register_configs()


@hydra.main(config_path="../conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    install_stop_handlers()
    try:
        summary = train(cfg, list(hydra_cfg.overrides.task))
    except KeyboardInterrupt as err:
        if hydra_cfg.mode == RunMode.MULTIRUN:
            raise  # ends the sweep; its summary counts the jobs
        overrides = list(hydra_cfg.overrides.task)
        line = interrupted_line(Path(cfg.output_dir), overrides)
        if isinstance(err, Terminated):
            line = line.replace("interrupted", "terminated (SIGTERM)", 1)
        log_to_files(line)
        sys.exit(f"error: {line}")
    except FolderConflict as err:  # the folder is someone else's: write nothing into it
        if hydra_cfg.mode == RunMode.MULTIRUN:
            raise
        sys.exit(f"error: {err}")
    except Exception as err:
        # Kept beside the run so a sweep's summary can point at it.
        run_folder.record_error(Path(cfg.output_dir))
        if hydra_cfg.mode == RunMode.MULTIRUN:
            raise  # the launcher records the failure and runs the other jobs
        if not isinstance(err, (ConfigError, NumericalError, demonstrations.DemonstrationError)):
            raise
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    value = summary["final_normalized_return"]
    return value if not math.isnan(value) else summary["final_return"]


if __name__ == "__main__":
    from ail.preflight import preflight
    from ail.sweep import multirun_flag_first, named_sweep_dir

    sys.argv[1:] = named_sweep_dir(multirun_flag_first(sys.argv[1:]))
    preflight(sys.argv[1:])
    try:
        main()
    except KeyboardInterrupt as err:  # only a sweep's stop gets here: a run's says its own line
        how = "terminated (SIGTERM)" if isinstance(err, Terminated) else "interrupted"
        command = shlex.join(["python", "-m", "ail.train", *sys.argv[1:]])
        sys.exit(f"error: sweep {how}; its running jobs kept their checkpoints. Resume: {command}")

"""Checkpoints: what a population's loop holds (`Parts`, `Member`, `Counters`), saved into each
member's folder and restored from there; and the evaluated policies (best.pt, policies/).

A checkpoint is everything `ail.factory.build` made, in the layout of a one-member population:
each member's rows of every stacked state, so a member resumes alone or in any population.
TD3's replay buffers are copied once per checkpoint for all members. `checkpoint.portable_dir`
also receives a copy without the replay buffer, small enough to commit (the experts' training
states), with best.pt and metrics.csv.
"""

import math
import signal
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import torch
from omegaconf import DictConfig, OmegaConf

from ail import compat, demonstrations, formats, run_folder
from ail import members as members_
from ail.config import ConfigError
from ail.discriminator import Discriminator
from ail.envs import ActionLog, Collector, ReplayMismatch, env_state, load_env_state
from ail.files import atomic_copy, atomic_torch_save
from ail.learners import Learner
from ail.metrics import IntervalMeans, Progress, RunRecorder
from ail.normalization import ObservationNormalizer
from ail.rewards import DiscriminatorReward, EnvironmentReward
from ail.validation import check_checkpoint

# Stopping on a signal: SIGTERM sets the flag (`request_stop`), and the loop ends its
# iteration with a checkpoint of that step. Handlers a stop signal found installed (submitit's
# requeue on SLURM) wait in the list until that checkpoint is saved: (handler, signum, frame).
# Module state here, not in ail.train: `python -m ail.train` makes that module __main__, whose
# globals a process-based launcher (joblib) pickles, and an Event does not pickle.
_STOP = threading.Event()
_AFTER_CHECKPOINT: list = []


def request_stop(signum=None, frame=None) -> None:
    _STOP.set()


class Terminated(KeyboardInterrupt):
    """SIGTERM, what schedulers (SLURM among them) send before they stop or preempt a job:
    the loop ends its iteration, checkpoints that step and stops as Ctrl-C does, with its
    resume line instead of vanishing. Defined here, not in `ail.train`, so that the class a
    population worker raises is the one `python -m ail.train` (its `__main__`) catches."""


def stop_requested() -> bool:
    return _STOP.is_set()


def install_stop_handlers() -> None:
    """SIGTERM stops the run at the end of its iteration with a checkpoint of that step. Where
    a handler of SLURM's preemption/timeout signal is installed already (submitit's, on
    USR2: it requeues the job), it runs too, after that checkpoint, so the requeued job
    resumes from the step the signal came at."""
    signal.signal(signal.SIGTERM, request_stop)
    previous = signal.getsignal(signal.SIGUSR2)
    if callable(previous):

        def stop_then_previous(signum, frame):
            _AFTER_CHECKPOINT.append((previous, signum, frame))
            _STOP.set()

        signal.signal(signal.SIGUSR2, stop_then_previous)


def stopped_after_checkpoint() -> None:
    """The stop is done: clear the flag and run the handlers that waited for the checkpoint."""
    _STOP.clear()
    while _AFTER_CHECKPOINT:
        handler, signum, frame = _AFTER_CHECKPOINT.pop(0)
        handler(signum, frame)


@dataclass
class Member:
    """One run of a population: its config, folder, and what only it reads or writes."""

    cfg: DictConfig
    overrides: list[str]
    out_dir: Path
    interval: IntervalMeans = field(default_factory=IntervalMeans)
    best_return: float = -math.inf
    recorder: RunRecorder | None = None
    progress: Progress | None = None


@dataclass
class Parts:
    """Everything a population builds from its members' configs, stacked over the members;
    what a checkpoint saves and restores (one member's rows in each member's folder)."""

    collector: Collector
    eval_envs: list[gym.Env]
    obs_normalizer: ObservationNormalizer
    learner: Learner
    discriminator: Discriminator | None
    experts: list[demonstrations.Demonstrations] | None
    reward_fn: DiscriminatorReward | EnvironmentReward
    anchors: dict | None
    generators: list[torch.Generator]


@dataclass
class Counters:
    """Where the population stands (its members step in lockstep)."""

    steps: int = 0
    segment: int = 0  # checkpoint segments completed
    discriminator_updates: int = 0
    discriminator_interval: int = 0  # steps // update_every at the last discriminator update
    next_eval: int = 0
    # Batches of the current segment done: 0 at a segment's end, where checkpoints are saved,
    # more in one saved mid-segment (`mid_segment_states`), with its envs where they were.
    batch_in_segment: int = 0


def policy_snapshot(
    member: Member, index: int, parts: Parts, counters: Counters, stats: dict
) -> dict:
    """A member's policy as evaluated now (best.pt holds the best so far), for recording an
    expert or watching the run: what acting needs, not what training needs."""
    count = len(parts.generators)
    return formats.stamped(
        {
            "config": OmegaConf.to_container(member.cfg, resolve=True),
            "counters": asdict(counters) | {"best_return": member.best_return},
            "policy": members_.member_state(parts.learner.policy_state_dict(), index, count),
            "obs_normalizer": members_.member_state(
                parts.obs_normalizer.state_dict(), index, count
            ),
            **stats,
        }
    )


def save_evaluated_policy(
    member: Member, index: int, parts: Parts, counters: Counters, stats: dict
) -> None:
    """best.pt where this evaluation beats the member's best so far (what an expert records);
    with `eval.keep_policies` also policies/<step>.pt, whatever it scored."""
    best = stats["eval_return"] > member.best_return
    keep = member.cfg.eval.keep_policies
    if not (best or keep):
        return
    if best:
        member.best_return = stats["eval_return"]
    snapshot = policy_snapshot(member, index, parts, counters, stats)
    if best:
        atomic_torch_save(snapshot, member.out_dir / run_folder.BEST)
    if keep:
        policies = member.out_dir / run_folder.POLICIES
        policies.mkdir(exist_ok=True)
        atomic_torch_save(snapshot, policies / f"{counters.steps:09d}.pt")


def mid_segment_states(parts: Parts) -> list[dict] | None:
    """Each member's envs where they are, for a checkpoint inside a segment (on SIGTERM): the
    training env mid-episode (`Collector.state_dict`) and the evaluation env (each evaluation
    starts with a reset: MuJoCo's needs only its generator, Box2D's its whole log, as its world
    carries state across resets). None where an env cannot be saved: the run then keeps its
    last segment's checkpoint."""
    states = []
    for index, eval_env in enumerate(parts.eval_envs):
        collector = parts.collector.state_dict(index)
        if collector is None:
            return None
        if isinstance(eval_env, ActionLog):
            evaluation = {"eval_env": env_state(eval_env)}
        else:
            evaluation = {"eval_rng": eval_env.np_random.bit_generator.state}
        states.append({"collector": collector, **evaluation})
    return states


def save_checkpoints(
    members: list[Member], parts: Parts, counters: Counters, envs: list[dict] | None = None
) -> None:
    """Every member's checkpoints (`save_checkpoint`) from one stacked learner state: TD3's
    replay buffers are copied once per checkpoint, not once per member. `envs`: the members'
    `mid_segment_states`, for a checkpoint inside a segment."""
    learner_state = parts.learner.state_dict(with_data=members[0].cfg.checkpoint.replay_buffer)
    for index, member in enumerate(members):
        member_envs = None if envs is None else envs[index]
        save_checkpoint(member, index, parts, counters, learner_state, member_envs)


def save_checkpoint(
    member: Member,
    index: int,
    parts: Parts,
    counters: Counters,
    learner_state: dict,
    envs: dict | None = None,
) -> None:
    """checkpoint.pt in the member's run folder and, with `checkpoint.portable_dir`, a copy
    without the replay buffer beside the run's best.pt and metrics.csv."""
    out_dir = member.out_dir
    state = checkpoint_state(member, index, parts, counters, learner_state) | {"envs": envs}
    atomic_torch_save(state, out_dir / run_folder.CHECKPOINT)
    if member.cfg.checkpoint.portable_dir:
        portable = Path(member.cfg.checkpoint.portable_dir)
        without_data = (
            learner_state | {"buffer": None} if "buffer" in learner_state else learner_state
        )
        state = checkpoint_state(member, index, parts, counters, without_data) | {"envs": envs}
        # checkpoint.pt last: a copy killed midway then has every metrics row up to its step
        # (a resume drops the rows past it)
        for name in run_folder.PORTABLE_COPIES:
            if (out_dir / name).exists():
                atomic_copy(out_dir / name, portable / name)
        atomic_torch_save(state, portable / run_folder.CHECKPOINT)


def checkpoint_state(
    member: Member, index: int, parts: Parts, counters: Counters, learner_state: dict
) -> dict:
    """Everything a resume of the member needs, the layout of a one-member population's;
    `learner_state` is the whole population's (`state_dict` of its learner)."""
    count = len(parts.generators)

    def own(state):
        return members_.member_state(state, index, count)

    cfg, disc = member.cfg, parts.discriminator
    scaler = getattr(parts.reward_fn, "scaler", None)
    return formats.stamped(
        {
            "config": OmegaConf.to_container(cfg, resolve=True),
            "counters": asdict(counters) | {"best_return": member.best_return},
            "learner": own(learner_state),
            "obs_normalizer": own(parts.obs_normalizer.state_dict()),
            "discriminator": None
            if disc is None
            else {"net": own(disc.state_dict()), "optimizer": own(disc.optimizer.state_dict())},
            "reward_scaler": None if scaler is None else own(scaler.state_dict()),
            "interval": member.interval.state_dict(),
            "rng": {"member": parts.generators[index].get_state()},
            "segments": member.recorder.segments,
            "demonstrations_sha256": demonstrations.imitated_sha256(cfg, parts.anchors),
        }
    )


def without_replay_buffer(state: dict) -> bool:
    """Whether a TD3 checkpoint was saved without its replay buffer (a portable copy, or
    `checkpoint.replay_buffer=false`): its resume refills the buffer from the current policy,
    so the run goes on unlike an uninterrupted one. False for PPO, which keeps no data."""
    learner = state["learner"]
    return "buffer" in learner and learner["buffer"] is None


def loop_position(state: dict) -> tuple:
    """Where a checkpoint's run stands in the loop: its counters (`Counters`: step, segment,
    schedules) and whether its envs were saved mid-episode. A population's members step in
    lockstep, so they resume together only from one position."""
    counters = sorted((k, v) for k, v in state["counters"].items() if k != "best_return")
    return tuple(counters), state.get("envs") is not None


def restore(
    states: list[dict], checkpoints: list[Path], members: list[Member], parts: Parts
) -> Counters:
    """Load the members' checkpoints (`states`, read from `checkpoints`) into freshly built
    parts; refuses one made with another config or expert data, or a population whose members
    stopped at different places in the loop or not all with their replay buffers."""
    for state, checkpoint, member in zip(states, checkpoints, members, strict=True):
        check_checkpoint(state, member.cfg, checkpoint, parts.anchors)
    steps = sorted({state["counters"]["steps"] for state in states})
    if len(steps) > 1:
        raise ConfigError(
            f"the members' checkpoints are at different steps {steps}: resume them as "
            "separate populations"
        )
    if len({loop_position(state) for state in states}) > 1:  # e.g. one of them lengthened
        raise ConfigError(
            f"the members' checkpoints of step {steps[0]} stand at different places in their "
            "loops (checkpoint segments, schedules, or envs saved mid-episode): resume them as "
            "separate populations"
        )
    if len({without_replay_buffer(state) for state in states}) > 1:
        raise ConfigError(
            "some members' checkpoints hold their replay buffers and some do not (portable "
            "copies): resume them as separate populations"
        )

    def stacked(*keys):
        parts_of = []
        for state in states:
            for key in keys:
                state = state[key]
            parts_of.append(state)
        return members_.stack_member_states(parts_of)

    parts.learner.load_state_dict(stacked("learner"))
    parts.obs_normalizer.load_state_dict(stacked("obs_normalizer"))
    if parts.discriminator is not None:
        parts.discriminator.load_state_dict(stacked("discriminator", "net"))
        parts.discriminator.optimizer.load_state_dict(stacked("discriminator", "optimizer"))
    if states[0]["reward_scaler"] is not None:
        parts.reward_fn.scaler.load_state_dict(stacked("reward_scaler"))
    for state, member, generator in zip(states, members, parts.generators, strict=True):
        member.interval.load_state_dict(state["interval"])
        member.best_return = state["counters"].pop("best_return")
        generator.set_state(state["rng"]["member"])
    if states[0].get("envs") is not None:  # saved inside a segment: its envs go on from there
        try:
            parts.collector.load_state_dict([state["envs"]["collector"] for state in states])
            for env, state in zip(parts.eval_envs, states, strict=True):
                if "eval_env" in state["envs"]:
                    load_env_state(env, state["envs"]["eval_env"])
                else:
                    env.np_random.bit_generator.state = state["envs"]["eval_rng"]
        except (ReplayMismatch, compat.MissingPrivateAPI) as err:
            folders = ", ".join(str(member.out_dir) for member in members)
            raise ConfigError(f"cannot resume {folders} mid-episode: {err}") from None
    return Counters(**states[0]["counters"])


def resume_checkpoint(cfg: DictConfig, out_dir: Path) -> Path | None:
    """`run_folder.find_checkpoint`; a portable copy's best.pt and metrics.csv then seed the
    run folder."""
    checkpoint = run_folder.find_checkpoint(out_dir, cfg.checkpoint.portable_dir)
    if checkpoint is None or checkpoint.parent == out_dir:
        return checkpoint
    portable = checkpoint.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in run_folder.PORTABLE_COPIES:
        if (portable / name).exists() and not (out_dir / name).exists():
            atomic_copy(portable / name, out_dir / name)
    return checkpoint

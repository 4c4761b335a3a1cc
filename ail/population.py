"""Populations: a sweep's jobs that differ only in seed and reward shape, trained as one process.
The launcher of every sweep unless `hydra/launcher=` names another (conf/config.yaml).

    python -m ail.train reward=sqrt -m seed=0,1,2,3,4       # populations of 3 and 2 on 2 cores
    python -m ail.train -m +experiment=table1 hydra.launcher.processes=1 hydra.launcher.size=40

The launcher composes every job's config as Hydra's own launcher would (jobs that differ only
in plain values such as seeds share one composition, `job_configs_of`), leaves finished jobs
as they are, and groups the others into populations of at most `size` members: jobs whose
configs are equal but for seed, reward shape and folder, and whose checkpoints (if any) stopped
at the same step, split so that each of `processes` cores gets members. Each population is one
call of `ail.train.train_population`, `processes` of them at a time. Every member writes its
own job folder, as a separate job would; a population of one computes what a separate job does.
"""

import json
import logging
import math
import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus, configure_log, filter_overrides
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from ail import formats, run_folder
from ail.checkpoints import (
    Terminated,
    install_stop_handlers,
    loop_position,
    request_stop,
    stop_requested,
    without_replay_buffer,
)
from ail.config import FolderConflict, job_folder_name
from ail.demonstrations import expert_samples
from ail.schedule import discriminator_schedules
from ail.sweep import job_configs
from ail.train import NumericalError, _label, shared_config, train_population
from ail.validation import (
    check_checkpoint,
    check_launcher,
    finished,
    validate,
)

log = logging.getLogger("ail.population")
LOG_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"  # Hydra's job log


def identity(cfg: DictConfig) -> str:
    """What the members of one population share (`ail.train.shared_config`), as one string."""
    return json.dumps(shared_config(cfg), sort_keys=True, default=str)


def job_key(cfg: DictConfig) -> tuple | None:
    """The population a job can join, after the checks a separate job makes first (None: it
    finished before, for this config). Members share their config but for seed, reward shape
    and folder, where in the loop their checkpoints stopped (`loop_position`: the step and
    the counters beside it), whether those hold TD3's replay buffer (a portable copy does not),
    and their discriminator schedules (which depend on the seed's expert sample count)."""
    validate(cfg)
    out_dir = Path(cfg.output_dir)
    run_folder.check_not_busy(out_dir)  # a busy job stops alone, not its population
    if finished(cfg, out_dir):
        return None
    checkpoint = run_folder.find_checkpoint(out_dir, cfg.checkpoint.portable_dir)
    position, without_buffer = None, False
    if checkpoint is not None:
        state = formats.load(checkpoint, mmap=True)
        check_checkpoint(state, cfg, checkpoint)
        position, without_buffer = loop_position(state), without_replay_buffer(state)
    samples = expert_samples(cfg)
    schedules = None if samples is None else discriminator_schedules(cfg.discriminator, samples)
    return identity(cfg), position, without_buffer, schedules


def available_cores() -> int:
    """The cores this process may run on (a SLURM allocation's, a taskset's)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def group(
    keys: dict[int, tuple | None], cfgs: list[DictConfig], size: int, processes: int = 1
) -> list[list[int]]:
    """Job indices in populations of at most `size`, in the jobs' order, from their
    `job_key`s; finished jobs (None) are in none. With n such jobs in all, populations hold
    at most ceil(n / processes) members, so that `processes` cores all get members (5 seeds on
    2: populations of 3 and 2; Table I's 240 jobs on 16: populations of 5)."""
    groups: dict[tuple, list[int]] = {}
    for index, key in keys.items():
        if key is not None:
            groups.setdefault(key, []).append(index)
    # Members per population: at most `size`, fewer only where `size` would leave cores idle.
    cap = min(size, max(1, math.ceil(sum(map(len, groups.values())) / processes)))
    populations = []
    for indices in groups.values():
        filling: list[list[int]] = []
        for index in indices:  # first fit; members of one population never share a label
            label = _label(cfgs[index])
            room = (p for p in filling if len(p) < cap and label not in labels(p, cfgs))
            population = next(room, None)
            if population is None:
                filling.append(population := [])
            population.append(index)
        populations += filling
    return populations


def labels(population: list[int], cfgs: list[DictConfig]) -> set[str]:
    """The log labels of a population's members: a member's train.log takes the lines that
    start with its own, so two members with one label would mix their logs."""
    return {_label(cfgs[index]) for index in population}


def describe(member_overrides: list[list[str]], member_seeds: list[int]) -> str:
    """A population in one line: the overrides its members share, then the seeds of each
    other set of overrides, e.g. `env=walker2d | reward=logit seeds 0, 1, 2 | reward=prob
    seeds 0, 1, 2`."""
    common = [
        o for o in member_overrides[0]
        if not o.startswith("seed=") and all(o in other for other in member_overrides)
    ]  # fmt: skip
    seeds: dict[str, list[str]] = {}
    for overrides, seed in zip(member_overrides, member_seeds, strict=True):
        rest = [o for o in overrides if o not in common and not o.startswith("seed=")]
        seeds.setdefault(" ".join(rest), []).append(str(seed))
    parts = [f"{rest} seeds {', '.join(s)}".strip() for rest, s in seeds.items()]
    return " | ".join([" ".join(common), *parts] if common else parts)


class MemberLog(logging.Filter):
    """A member's own lines, for its train.log: they start with its label."""

    def __init__(self, label: str):
        super().__init__()
        self.prefix = f"[{label}]"

    def filter(self, record: logging.LogRecord) -> bool:
        return record.getMessage().startswith(self.prefix)


def train_members(cfgs: list[DictConfig], overrides: list[list[str]]) -> list:
    """Train one population; each member's summary, or the error that stopped it. A member that
    hits a NaN leaves its error.txt and the others go on from their last checkpoints."""
    handlers = []
    for cfg in cfgs:
        Path(cfg.output_dir).mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(Path(cfg.output_dir) / run_folder.LOG)
        handler.setFormatter(logging.Formatter(LOG_FORMAT))
        handler.addFilter(MemberLog(_label(cfg)))
        logging.getLogger("ail").addHandler(handler)
        handlers.append(handler)
    try:
        return _train_members(cfgs, overrides)
    finally:
        for handler in handlers:
            logging.getLogger("ail").removeHandler(handler)
            handler.close()


def _train_members(cfgs: list[DictConfig], overrides: list[list[str]]) -> list:
    try:
        return train_population(cfgs, overrides)
    except NumericalError as err:
        failed = err.member
        run_folder.record_error(Path(cfgs[failed].output_dir))
        log.error("[%s] %s", _label(cfgs[failed]), err)
        rest = [i for i in range(len(cfgs)) if i != failed]
        results = _train_members([cfgs[i] for i in rest], [overrides[i] for i in rest])
        out: list = list(results)
        out.insert(failed, err)
        return out
    except FolderConflict as err:  # someone else's folder: nothing is written into it
        return [err] * len(cfgs)
    except Exception as err:
        for cfg in cfgs:
            run_folder.record_error(Path(cfg.output_dir))
        return [err] * len(cfgs)


def job_config(hydra_context, config: DictConfig, overrides: list[str], index: int) -> DictConfig:
    """A job's config as Hydra's launcher composes it, with its folder resolved."""
    sweep_config = hydra_context.config_loader.load_sweep_config(config, list(overrides))
    with open_dict(sweep_config):
        sweep_config.hydra.job.id = index
        sweep_config.hydra.job.num = index
    folder = Path(str(sweep_config.hydra.sweep.dir)) / str(sweep_config.hydra.sweep.subdir)
    with read_write(sweep_config.hydra.runtime):
        sweep_config.hydra.runtime.output_dir = str(folder.absolute())
    HydraConfig.instance().set_config(sweep_config)  # for `${hydra:...}` in the job's config
    task = OmegaConf.create(OmegaConf.to_container(sweep_config, resolve=False))
    with open_dict(task):
        del task["hydra"]
    OmegaConf.resolve(task)  # output_dir: ${hydra:runtime.output_dir}, as in a separate job
    return task


JOB_SUBDIR = "${ail.job:${hydra.overrides.task}}"  # conf/config.yaml's hydra.sweep.subdir


def job_configs_of(
    hydra_context, config: DictConfig, overrides: list[list[str]], first_index: int
) -> list[DictConfig]:
    """Every job's config as `job_config` gives it. Where the job folders are named as
    conf/config.yaml names them, jobs that differ only in plain values (seeds) share one
    composition (`ail.sweep.job_configs`; 0.3 s each: fig2's 720 jobs compose 144 times); a
    job whose config would read Hydra's per-job node (`${hydra:...}`) is composed by Hydra."""
    if OmegaConf.to_container(config.hydra.sweep, resolve=False)["subdir"] != JOB_SUBDIR:
        return [
            job_config(hydra_context, config, job, first_index + i)
            for i, job in enumerate(overrides)
        ]
    sweep_dir = Path(str(config.hydra.sweep.dir))
    cfgs = []
    composed = job_configs(overrides, config.hydra.job.config_name)
    for index, (job, cfg) in enumerate(zip(overrides, composed, strict=True)):
        task = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
        task.output_dir = str((sweep_dir / job_folder_name(job)).absolute())
        if "${hydra:" in OmegaConf.to_yaml(task):
            task = job_config(hydra_context, config, job, first_index + index)
        OmegaConf.resolve(task)
        cfgs.append(task)
    return cfgs


def checked_keys(cfgs: list[DictConfig]) -> tuple[dict, dict]:
    """Each job's `job_key`, or the error that stops it alone (FolderConflict: someone else's
    folder or one another process trains into, left as it was; any other: written to the
    job's error.txt)."""
    keys, failures = {}, {}
    for index, cfg in enumerate(cfgs):
        try:
            keys[index] = job_key(cfg)
        except FolderConflict as err:
            failures[index] = err
        except Exception as err:
            run_folder.record_error(Path(cfg.output_dir))
            failures[index] = err
    return keys, failures


def launch(launcher, job_overrides, initial_job_idx: int) -> list[JobReturn]:
    """The launcher's work (see `PopulationLauncher` in hydra_plugins)."""
    config = launcher.config
    check_launcher(config)  # preflight's check, here too for HYDRA_FULL_ERROR=1, which skips it
    configure_log(config.hydra.hydra_logging, config.hydra.verbose)
    Path(str(config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
    overrides = [list(o) for o in job_overrides]
    cfgs = job_configs_of(launcher.hydra_context, config, overrides, initial_job_idx)
    keys, results = checked_keys(cfgs)
    processes = available_cores() if launcher.processes is None else launcher.processes
    populations = group(keys, cfgs, launcher.size, processes)
    done = sum(key is None for key in keys.values())
    log.info(
        "Launching %d jobs as %d populations on %d processes (%d finished before: skipped, "
        "%d failed their checks)",
        len(cfgs), len(populations), min(processes, max(len(populations), 1)), done,
        len(results),
    )  # fmt: skip
    for number, members in enumerate(populations):
        lists = [filter_overrides(overrides[i]) for i in members]
        seeds = [cfgs[i].seed for i in members]
        log.info("\tpopulation #%d, %d members: %s", number, len(members), describe(lists, seeds))
    work = [([cfgs[i] for i in m], [overrides[i] for i in m]) for m in populations]
    signal.signal(signal.SIGTERM, _stop_workers)
    if min(processes, len(work)) > 1:
        done = run_in_workers(work, min(processes, len(work)))
    else:
        done = [train_members(*item) for item in work]
    for members, outcomes in zip(populations, done, strict=True):
        results.update(zip(members, outcomes, strict=True))
    return [job_return(cfgs[i], overrides[i], results.get(i)) for i in range(len(cfgs))]


def run_in_workers(work: list, processes: int) -> list:
    """Each population's outcomes, trained `processes` at a time in worker processes. A
    population starts only when a worker is free and no stop was requested: after SIGTERM the
    running ones checkpoint and stop, the others never start, and the stop ends the sweep."""
    context = multiprocessing.get_context("spawn")
    outcomes: list = [None] * len(work)
    waiting = iter(range(len(work)))
    running: dict = {}
    stopped = None
    with ProcessPoolExecutor(processes, context, _start_worker) as pool:

        def start_next() -> None:
            index = None if stop_requested() else next(waiting, None)
            if index is not None:
                running[pool.submit(_train_in_worker, work[index])] = index

        for _ in range(processes):
            start_next()
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                index = running.pop(future)
                try:
                    outcomes[index] = _outcomes(future, len(work[index][0]))
                except KeyboardInterrupt as err:  # a worker stopped on SIGTERM
                    stopped = err
                start_next()
    if stopped is not None:
        raise stopped
    if next(waiting, None) is not None:  # stopped between two populations
        raise Terminated("SIGTERM")
    return outcomes


def _outcomes(future, members: int) -> list:
    """A worker's outcomes, or its crash as every member's (the others' still count)."""
    try:
        return future.result()
    except Exception as err:
        return [err] * members


def _start_worker() -> None:
    """A worker process's set-up: configs, console, stop handlers and the orphan watch."""
    from ail.config import register_configs
    from ail.metrics import console_logging

    register_configs()
    console_logging()
    install_stop_handlers()
    threading.Thread(target=_stop_when_orphaned, args=(os.getppid(),), daemon=True).start()


_TRAINING = threading.Event()  # a worker trains a population now
_ORPHANED = threading.Event()  # its sweep process is gone


def _train_in_worker(item) -> list:
    _TRAINING.set()
    try:
        return train_members(*item)
    finally:
        _TRAINING.clear()
        if _ORPHANED.is_set():  # nobody reads the outcome, nor sends more work
            os._exit(1)


def _stop_when_orphaned(parent: int, every_s: float = 1.0) -> None:
    """A worker whose sweep process died without passing on a stop (SIGKILL, a crash)
    checkpoints its current step and exits, as on SIGTERM, instead of training on unseen."""
    while os.getppid() == parent:
        time.sleep(every_s)
    _ORPHANED.set()
    request_stop()
    if not _TRAINING.is_set():
        os._exit(1)


def _stop_workers(signum, frame) -> None:
    """SIGTERM to the sweep: every population checkpoints its current step and stops (a
    scheduler signals every process of the job; a `kill` of this one reaches the workers
    through here)."""
    request_stop()
    for worker in multiprocessing.active_children():
        os.kill(worker.pid, signal.SIGTERM)


def job_return(cfg: DictConfig, overrides: list[str], outcome) -> JobReturn:
    """What Hydra's sweeper reads of a job: finished before (None), a summary or an error."""
    ret = JobReturn(overrides=overrides, cfg=cfg, working_dir=cfg.output_dir, task_name="train")
    if isinstance(outcome, BaseException):
        ret.status, ret.return_value = JobStatus.FAILED, outcome
        return ret
    if outcome is None:
        outcome = run_folder.read_summary(Path(cfg.output_dir))
    value = outcome["final_normalized_return"]  # as `ail.train.main` returns it
    ret.status = JobStatus.COMPLETED
    ret.return_value = value if not math.isnan(value) else outcome["final_return"]
    return ret

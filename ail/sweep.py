"""Sweeps: the folder an ad-hoc sweep writes to, a preset's jobs listed without running
them, and how a sweep ended.

python -m ail.sweep +experiment=table1            # prints the 240 jobs' overrides
python -m ail.sweep +experiment=fig3 seed=0       # command-line values replace the preset's
python -m ail.sweep reward=sqrt -m seed=0,1,2     # a training command's `-m` may stay in
"""

import atexit
import copy
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override, OverrideType
from hydra.errors import HydraException
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ail import CONF_DIR, compat, run_folder
from ail.cli import exit_with
from ail.config import job_folder_name, one_line, register_configs

MULTIRUN_FLAGS = ("-m", "--multirun")


def without_multirun_flags(argv: list[str]) -> list[str]:
    """`argv` without `-m`/`--multirun`, wherever they stand."""
    return [a for a in argv if a not in MULTIRUN_FLAGS]


DATED_SWEEP_DIR = "multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}"  # conf/config.yaml's
SWEEPS_DIR = "multirun/sweeps"  # ad-hoc sweeps; multirun/<preset>/ is the presets' (committed)


def named_sweep_dir(argv: list[str]) -> list[str]:
    """`argv` of a sweep with `hydra.sweep.dir=multirun/sweeps/<name>` added, where <name> is
    what the sweep is: its fixed (not swept) overrides, as `ail.config.job_folder_name` names a
    job (`multirun/sweeps/algo=wgail_td3,reward=sqrt/` for `reward=sqrt algo=wgail_td3 -m
    seed=0,1`). So re-running an ad-hoc sweep resumes it, as a preset's does. Left as it is
    where the command line or a preset names the folder, or without -m."""
    given = without_multirun_flags(argv)
    if len(given) == len(argv) or any(a.startswith("--") for a in given):
        return argv  # no sweep, or Hydra's own flags (--cfg, --help)
    try:
        parsed = OverridesParser.create().parse_overrides(given)
        fixed = [o.input_line for o in parsed if not o.is_sweep_override()]
        register_configs()  # the schemas: `ail.status` imports no module that registers them
        with initialize_config_dir(str(CONF_DIR), version_base=None):
            cfg = compose("config", overrides=fixed, return_hydra_config=True)
    except Exception:  # bad input: `preflight` names it
        return argv
    if OmegaConf.to_container(cfg.hydra.sweep, resolve=False)["dir"] != DATED_SWEEP_DIR:
        return argv  # the command line or a preset chose it
    name = job_folder_name(fixed).replace("'", "\\'")
    return [*argv, f"hydra.sweep.dir='{SWEEPS_DIR}/{name}'"]  # quoted: the name holds = and ,


def multirun_flag_first(argv: list[str]) -> list[str]:
    """Hydra's parser wants `-m` before the overrides; accept it anywhere, as in
    `python -m ail.train reward=sqrt -m seed=0,1`."""
    flags = [a for a in argv if a in MULTIRUN_FLAGS]
    return flags + without_multirun_flags(argv)


def sweep_config(overrides: list[str]) -> DictConfig:
    """The config of a sweep's fixed (not swept) overrides, Hydra's included: its
    `hydra.sweep.dir` and the preset's `hydra.sweeper.params`."""
    given = OverridesParser.create().parse_overrides(overrides)
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        fixed = [o.input_line for o in given if not o.is_sweep_override()]
        return compose("config", overrides=fixed, return_hydra_config=True)


def list_jobs(overrides: list[str]) -> list[list[str]]:
    """The overrides of every job `python -m ail.train -m <overrides>` would launch."""
    return jobs_of(sweep_config(overrides).hydra.sweeper.params, overrides)


def sweep_overrides(preset_params, overrides: list[str]) -> list[str]:
    """A sweep's overrides as its sweeper takes them: the preset's sweep
    (`hydra.sweeper.params`) and the command line, whose values win over the preset's."""
    params = {k: str(v) for k, v in (preset_params or {}).items()}
    for item in overrides:
        key, _, value = item.partition("=")
        params[key] = value
    return [f"{k}={v}" for k, v in params.items()]


def jobs_of(preset_params, overrides: list[str]) -> list[list[str]]:
    """Each job's overrides: the preset's sweep (`hydra.sweeper.params`) and the command line."""
    parsed = OverridesParser.create().parse_overrides(sweep_overrides(preset_params, overrides))
    return compat.sweep_jobs(parsed)


def is_plain_value(override: Override) -> bool:
    """A `key=value` that sets a value of the composed config (`seed=3`, `rl.lr=1e-3`), not a
    group's choice (`env=walker2d`), an addition, a deletion or Hydra's own."""
    key = override.key_or_group
    return (
        override.type == OverrideType.CHANGE
        and override.package is None
        and not key.startswith("hydra")
        and "/" not in key
        and not (CONF_DIR / key).is_dir()
    )


def job_configs(jobs: list[list[str]], config_name: str = "config") -> Iterator[DictConfig]:
    """Each job's config as `compose(config_name, overrides=job)` gives it, where Hydra is
    initialized (a config dir, or the running app). Hydra composes the defaults from the group
    choices and then applies the plain values in order; so jobs that differ only in plain
    values (a preset's seeds) share one composition of the rest (about 0.3 s each), and each
    gets a copy with its own values applied as Hydra applies them."""
    parser = OverridesParser.create()
    composed: dict[tuple[str, ...], DictConfig] = {}
    for job in jobs:
        values, others = [], []
        for override in parser.parse_overrides(job):
            (values if is_plain_value(override) else others).append(override)
        rest = tuple(o.input_line for o in others)
        if rest not in composed:
            composed[rest] = compose(config_name, overrides=list(rest))
        cfg = copy.deepcopy(composed[rest])
        for override in values:
            OmegaConf.update(cfg, override.key_or_group, override.value(), merge=True)
        yield cfg


class SweepReport(Callback):
    """When a multirun ends (also when a job failed, or on Ctrl-C): one line of counts per
    state over every job of the sweep, and where each failed job's traceback is."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        overrides = list(config.hydra.overrides.task)
        jobs = [
            sweep_dir / job_folder_name(job)
            for job in jobs_of(config.hydra.sweeper.params, overrides)
        ]
        skipped = sum(map(run_folder.is_finished, jobs))  # finished before
        atexit.register(report, sweep_dir, jobs, skipped)


def counted_jobs(count: int) -> str:
    return f"{count} job" if count == 1 else f"{count} jobs"


def report(sweep_dir: Path, jobs: list[Path], skipped: int = 0) -> None:
    """The sweep's line: its jobs by state, and how many of the finished ones this command
    skipped because they had finished before it."""
    states = {job: run_folder.job_status(job) for job in jobs}
    count = Counter(states.values())
    counts = ", ".join(
        [f"{count['finished'] + count['resumed']} finished ({count['resumed']} after a resume)"]
        + [f"{count[state]} {state}" for state in ("failed", "unfinished")]
        + ([f"{count['not started']} not started"] if count["not started"] else [])
    )
    print(
        f"sweep {sweep_dir}: {counted_jobs(len(jobs))}, {counts}; "
        f"{skipped} skipped (finished before)",
        flush=True,
    )
    for job, state in states.items():
        if state == "failed":
            print(f"  failed: {job} (see {job / run_folder.ERROR})", flush=True)


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__.strip())
        return 0
    try:
        jobs = list_jobs(without_multirun_flags(argv))
    except (HydraException, OmegaConfBaseException, ValueError) as err:
        print(f"error: {one_line(err)}", file=sys.stderr)
        return 1
    for job in jobs:
        print(" ".join(job))
    print(counted_jobs(len(jobs)))
    return 0


if __name__ == "__main__":
    exit_with(lambda: main(sys.argv[1:]))

"""The command line's checks before Hydra starts: bad input, or a folder that already holds a
run of another config, ends in one `error:` line and exit code 1, not a traceback, and nothing
is written. HYDRA_FULL_ERROR=1 skips them and lets Hydra print everything."""

import itertools
import json
import os
import sys
import tempfile
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import OverrideParseException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ail import CONF_DIR, demonstrations, formats, run_folder
from ail.config import ConfigError, job_folder_name, one_line
from ail.sweep import (
    MULTIRUN_FLAGS,
    job_configs,
    jobs_of,
    sweep_overrides,
    without_multirun_flags,
)
from ail.validation import (
    check_checkpoint,
    check_launcher,
    finished,
    validate,
)


def preflight(argv: list[str]) -> None:
    """Compose each distinct choice on the command line, check the output folder can be made,
    and check every run the command would reuse or resume was made by the config it asks for."""
    hydras_own = [a for a in argv if a.startswith("--") and a not in MULTIRUN_FLAGS]
    if os.environ.get("HYDRA_FULL_ERROR") == "1" or hydras_own:  # --help, --cfg, --info ...
        return
    multirun = any(a in MULTIRUN_FLAGS for a in argv)
    given = without_multirun_flags(argv)
    cfg = check_choices(given, multirun)
    try:
        folder = Path(OmegaConf.select(cfg, "hydra.sweep.dir" if multirun else "hydra.run.dir"))
    except OmegaConfBaseException:
        return  # depends on values only known once Hydra runs
    existing = next(p for p in [folder, *folder.parents] if p.exists())
    try:  # by making a folder there, as root's os.access passes where mkdir fails (/proc)
        tempfile.TemporaryDirectory(dir=existing).cleanup()
    except OSError:
        sys.exit(
            f"error: cannot create the output folder {folder}: {existing} is not a writable folder"
        )
    jobs = jobs_of(cfg.hydra.sweeper.params, given) if multirun else [given]  # composed above
    try:
        check_job_folders(folder, jobs, multirun)
    except ConfigError as err:
        sys.exit(f"error: {err}")


def check_choices(given: list[str], multirun: bool) -> DictConfig:
    """Compose and validate the first job and each variant that changes one of its swept
    values (the command line's and, in a sweep, its preset's, with the launcher's settings),
    and load the expert data of each, and of every combination of the swept values that change
    which data a job loads (`data_combinations`): a task without data, a corrupt file or
    another task's data fails here, before any run folder is made. The last composed config."""
    parser = OverridesParser.create()
    try:
        parsed = parser.parse_overrides(given)
    except OverrideParseException as err:
        sys.exit(f"error: {one_line(err)}")
    loaded: set[str] = set()

    def checked(overrides: list[str], full: bool = True) -> DictConfig:
        try:
            cfg = compose("config", overrides=overrides, return_hydra_config=True)
            if full:
                validate(cfg)
                identity = data_identity(cfg)
                if cfg.reward.shape is not None and identity not in loaded:
                    demonstrations.expert_samples(cfg)
                    loaded.add(identity)
        except (ConfigError, demonstrations.DemonstrationError) as err:
            sys.exit(f"error: {err}")
        except Exception as err:  # any composition failure is the user's input
            sys.exit(f"error: {one_line(err)}")
        return cfg

    with initialize_config_dir(str(CONF_DIR), version_base=None):
        if multirun:  # the preset's own sweep is swept too
            fixed = [o.input_line for o in parsed if not o.is_sweep_override()]
            preset_sweep = checked(fixed, full=False).hydra.sweeper.params
            parsed = parser.parse_overrides(sweep_overrides(preset_sweep, given))
        choices = [
            [o.get_key_element() + "=" + v for v in o.sweep_string_iterator()]
            if o.is_sweep_override()
            else [o.input_line]
            for o in parsed
        ]
        base = tuple(values[0] for values in choices)
        variants = [base] + [
            base[:i] + (value,) + base[i + 1 :]
            for i, values in enumerate(choices)
            for value in values[1:]
        ]
        configs = {overrides: checked(list(overrides)) for overrides in variants}
        for overrides in data_combinations(choices, configs):
            configs[overrides] = checked(list(overrides))
    cfg = list(configs.values())[-1]
    if multirun:
        try:
            check_launcher(cfg)
        except ConfigError as err:
            sys.exit(f"error: {err}")
    return cfg


DATA_FIELDS = ("env", "demonstrations", "experts", "absorbing")


def data_identity(cfg: DictConfig) -> str:
    """What decides the expert data a job loads (`ail.demonstrations.expert_samples`) but its seed,
    which picks the trajectories and cannot make them fail to load."""
    fields = {
        k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k]) else cfg[k]
        for k in DATA_FIELDS
    }
    return json.dumps(fields, sort_keys=True, default=str)


def data_combinations(
    choices: list[list[str]], configs: dict[tuple[str, ...], DictConfig]
) -> list[tuple[str, ...]]:
    """The jobs not composed yet among every combination of the swept values that change
    which expert data a job loads (`env=hopper,walker2d experts=5,20`: all four), each with the
    other values of a composed job that loads data (a shaped reward); none if no such job.
    `configs`: the first job's config, then each of its one-value variants'."""
    base, first = next(iter(configs.items()))
    first_identity = data_identity(first)
    data_keys = [
        i
        for i, values in enumerate(choices)
        if any(
            data_identity(configs[base[:i] + (value,) + base[i + 1 :]]) != first_identity
            for value in values[1:]
        )
    ]
    template = next((o for o, cfg in configs.items() if cfg.reward.shape is not None), None)
    if template is None:
        return []
    combinations = []
    for values in itertools.product(*(choices[i] for i in data_keys)):
        job = list(template)
        for i, value in zip(data_keys, values, strict=True):
            job[i] = value
        if tuple(job) not in configs:
            combinations.append(tuple(job))
    return combinations


def check_job_folders(folder: Path, jobs: list[list[str]], multirun: bool) -> None:
    """Each job folder that holds a run must hold it for the job's config: a finished run
    (`finished`: the same config, or one the job runs on to a larger budget), or a
    checkpoint.pt to resume, whose config and expert data are checked as
    `ail.checkpoints.restore` checks them.
    So a command refused there writes nothing into the folder, not even Hydra's log."""
    dirs = [folder / job_folder_name(o) if multirun else folder for o in jobs]
    held = [
        (o, d)
        for o, d in zip(jobs, dirs, strict=True)
        if run_folder.is_finished(d) or (d / run_folder.CHECKPOINT).exists()
    ]
    if not held:
        return
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        for cfg, (_, job_dir) in zip(job_configs([o for o, _ in held]), held, strict=True):
            cfg.output_dir = str(job_dir)  # a path full of `=` and `,`: not an override
            checkpoint = job_dir / run_folder.CHECKPOINT
            if not finished(cfg, job_dir) and checkpoint.exists():
                state = formats.load(checkpoint, mmap=True)  # the buffer stays on disk
                check_checkpoint(state, cfg, checkpoint)

"""Sweeps: list a preset's jobs without running them, and report how a sweep ended.

python -m ail.sweep +experiment=table1            # prints the 240 jobs' overrides
python -m ail.sweep +experiment=fig3 seed=0       # command-line values replace the preset's
"""

import atexit
import json
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from ail import CONF_DIR
from ail.config import register_configs


def list_jobs(overrides: list[str]) -> list[list[str]]:
    """The overrides of every job `python -m ail.train -m <overrides>` would launch."""
    parser = OverridesParser.create()
    given = parser.parse_overrides(overrides)
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        fixed = [o.input_line for o in given if not o.is_sweep_override()]
        cfg = compose("config", overrides=fixed, return_hydra_config=True)
    params = {k: str(v) for k, v in (cfg.hydra.sweeper.params or {}).items()}
    for item in overrides:  # command-line values win over the preset's, as in the sweeper
        key, _, value = item.partition("=")
        params[key] = value
    parsed = parser.parse_overrides([f"{k}={v}" for k, v in params.items()])
    return BasicSweeper.split_arguments(parsed, max_batch_size=None)[0]


def job_status(job_dir: Path) -> str:
    if (job_dir / "summary.json").exists():
        summary = json.loads((job_dir / "summary.json").read_text())
        return "resumed" if summary.get("resumed_from_step") else "finished"
    return "failed" if (job_dir / "error.txt").exists() else "unfinished"


class SweepReport(Callback):
    """When a multirun ends (also when a job failed and Hydra exits with an error): one line of
    counts per state, and where each failed job's traceback is."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        atexit.register(report, Path(config.hydra.sweep.dir))


def report(sweep_dir: Path) -> None:
    jobs = sorted(p.parent.parent for p in sweep_dir.glob("*/.hydra/config.yaml"))
    states = {job: job_status(job) for job in jobs}
    counts = ", ".join(
        f"{sum(v == state for v in states.values())} {state}"
        for state in ("finished", "resumed", "failed", "unfinished")
    )
    print(f"sweep {sweep_dir}: {len(jobs)} jobs, {counts}", flush=True)
    for job, state in states.items():
        if state == "failed":
            print(f"  failed: {job} (see {job / 'error.txt'})", flush=True)


def main(argv: list[str]) -> None:
    jobs = list_jobs(argv)
    for job in jobs:
        print(" ".join(job))
    print(f"{len(jobs)} jobs")


if __name__ == "__main__":
    main(sys.argv[1:])

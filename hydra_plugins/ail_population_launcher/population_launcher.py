"""Hydra's entry to `ail.population`: `hydra/launcher=population` (Hydra finds launchers in
the hydra_plugins namespace only)."""

from dataclasses import dataclass
from typing import Optional

from hydra.core.config_store import ConfigStore
from hydra.plugins.launcher import Launcher


@dataclass
class PopulationLauncherConf:
    _target_: str = "hydra_plugins.ail_population_launcher.population_launcher.PopulationLauncher"
    size: int = 5  # members per population at most (the paper's 5 seeds)
    # Populations trained at once, one process (and core) each; null: the cores this process
    # may run on. A group of jobs is split so that every process gets members: 5 seeds on 2
    # cores run as populations of 3 and 2.
    processes: Optional[int] = None  # noqa: UP045 (Hydra's structured configs read Optional)


ConfigStore.instance().store(
    group="hydra/launcher", name="population", node=PopulationLauncherConf, provider="ail"
)


class PopulationLauncher(Launcher):
    def __init__(self, size: int = 5, processes: int | None = None) -> None:
        self.size, self.processes = size, processes
        self.config = self.hydra_context = self.task_function = None

    def setup(self, *, hydra_context, task_function, config) -> None:
        self.config, self.hydra_context, self.task_function = config, hydra_context, task_function

    def launch(self, job_overrides, initial_job_idx):
        from ail.population import launch

        return launch(self, job_overrides, initial_job_idx)

"""Hydra's entry to `ail.population`: `hydra/launcher=population` (Hydra finds launchers in
the hydra_plugins namespace only)."""

from dataclasses import dataclass

from hydra.core.config_store import ConfigStore
from hydra.plugins.launcher import Launcher


@dataclass
class PopulationLauncherConf:
    _target_: str = "hydra_plugins.ail_population_launcher.population_launcher.PopulationLauncher"
    size: int = 5  # members per population (the paper's 5 seeds)
    processes: int = 1  # populations trained at once, one process (and core) each


ConfigStore.instance().store(
    group="hydra/launcher", name="population", node=PopulationLauncherConf, provider="ail"
)


class PopulationLauncher(Launcher):
    def __init__(self, size: int = 5, processes: int = 1) -> None:
        self.size, self.processes = size, processes
        self.config = self.hydra_context = self.task_function = None

    def setup(self, *, hydra_context, task_function, config) -> None:
        self.config, self.hydra_context, self.task_function = config, hydra_context, task_function

    def launch(self, job_overrides, initial_job_idx):
        from ail.population import launch

        return launch(self, job_overrides, initial_job_idx)

"""The README's links and pictures point at committed files, and its training commands compose."""

import re
import shlex
import subprocess

import pytest
from hydra import compose, initialize_config_dir

from ail import CONF_DIR, PROJECT_ROOT
from ail.preflight import multirun_flag_first, named_sweep_dir
from ail.sweep import list_jobs

README = (PROJECT_ROOT / "README.md").read_text()
TARGETS = sorted(
    {
        target.split("#")[0]
        for target in re.findall(r"\]\(([^)\s]+)\)", README)
        if not target.startswith(("http://", "https://", "#"))
    }
)


def committed(path: str) -> bool:
    listed = subprocess.run(
        ["git", "ls-files", "--error-unmatch", path], cwd=PROJECT_ROOT, capture_output=True
    )
    return listed.returncode == 0


@pytest.mark.parametrize("target", TARGETS)
def test_every_readme_link_resolves_to_a_committed_file(target):
    assert (PROJECT_ROOT / target).exists(), target
    assert committed(target), f"{target} exists but is not committed"


def test_the_readme_has_links_to_check():
    assert "docs/provenance.md" in TARGETS


def readme_commands(prefix: str) -> list[str]:
    """The README's command lines starting with `prefix`, from its code blocks, without their
    trailing comments."""
    blocks = re.findall(r"```[a-z]*\n(.*?)```", README, re.S)
    lines = [line.split("  #")[0].strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line.startswith(prefix)]


TRAIN_COMMANDS = readme_commands("python -m ail.train")


@pytest.mark.parametrize("line", TRAIN_COMMANDS)
def test_every_readme_training_command_composes_as_written(line):
    """Each command's argv as `python -m ail.train` rewrites it (`-m` anywhere, an ad-hoc
    sweep's folder named), its first job composed: a command of the README that would fail
    fails here."""
    argv = named_sweep_dir(multirun_flag_first(shlex.split(line)[3:]))
    overrides = [a for a in argv if a not in ("-m", "--multirun")]
    jobs = list_jobs(overrides) if len(overrides) < len(argv) else [overrides]
    assert jobs, line
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=jobs[0], return_hydra_config=True)
    assert cfg.total_steps > 0 and cfg.reward.name and cfg.env.id


def test_the_headline_sweep_is_five_seeds_in_a_folder_named_after_it():
    (line,) = [c for c in TRAIN_COMMANDS if "algo=wgail_td3 -m" in c]
    argv = named_sweep_dir(multirun_flag_first(shlex.split(line)[3:]))
    assert argv[0] == "-m"  # quoted: the folder's name holds a comma
    assert "hydra.sweep.dir='multirun/sweeps/algo=wgail_td3,reward=sqrt'" in argv
    jobs = list_jobs(argv[1:])
    assert sorted(next(a for a in job if a.startswith("seed=")) for job in jobs) == [
        f"seed={seed}" for seed in range(5)
    ]

import importlib.util
import json
import os
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from ail import CONF_DIR, PROJECT_ROOT
from ail.config import SEED_NEUTRAL_KEYS, job_folder_name
from ail.sweep import is_plain_value, job_configs, list_jobs, main, report
from tests.conftest import make_cfg

GRIDS = [
    ("table1", 240),
    ("reference", 18),
    ("budget", 4),
    ("fig2", 720),
    ("fig3", 120),
    ("absorbing", 24),
    ("smoke", 8),
    ("headline", 5),
    ("contact_forces", 3),
    ("bf16_check", 6),
    ("reference algo=gail_td3 env=hopper", 3),  # the TD3 backend's reference row
]  # fmt: skip


@pytest.mark.parametrize("preset, jobs", GRIDS)
def test_each_preset_has_the_expected_grid(preset, jobs):
    name, *overrides = preset.split()
    assert len(list_jobs([f"+experiment={name}", *overrides])) == jobs


def test_every_preset_has_its_grid_checked():
    presets = {path.stem for path in (CONF_DIR / "experiment").glob("*.yaml")}
    assert {preset.split()[0] for preset, _ in GRIDS} == presets


@pytest.mark.parametrize("algo, steps", [("wgail_ppo", 2_000_000), ("gail_td3", 1_000_000),
                                         ("wgail_td3", 1_000_000)])  # fmt: skip
def test_fig3_runs_the_ppo_algorithms_to_the_tasks_budget_and_td3_to_1m_steps(algo, steps):
    assert make_cfg(["+experiment=fig3", f"algo={algo}"]).total_steps == steps


def test_command_line_values_replace_the_presets():
    jobs = list_jobs(["+experiment=fig3", "seed=0", "algo=gail_td3"])
    assert len(jobs) == 8
    assert all("seed=0" in job and "algo=gail_td3" in job for job in jobs)


def sweep(tmp_path, expert_root, *overrides, env=None):
    return subprocess.run(
        [
            sys.executable, "-m", "ail.train", "-m", *overrides,
            f"demonstrations.root={expert_root}", f"hydra.sweep.dir={tmp_path / 'sweep'}",
            "eval.episodes=1", "discriminator.warmup_updates=0", "discriminator.epochs=1",
        ],
        cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip


def test_smoke_preset_runs_with_joblib(tmp_path, expert_root):
    result = sweep(
        tmp_path, expert_root, "+experiment=smoke", "hydra/launcher=joblib",
        "algo=gail_ppo", "total_steps=2048", "rl.minibatches=4",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    summaries = sorted((tmp_path / "sweep").glob("*/summary.json"))
    assert [json.loads(p.read_text())["reward"] for p in summaries] == ["logit", "positive_log"]
    assert "2 jobs, 2 finished" in result.stdout


def test_a_rerun_ad_hoc_sweep_resumes_its_own_folder_and_says_what_it_skipped(
    tmp_path, expert_root
):
    """No hydra.sweep.dir: the sweep's folder is named by its fixed overrides, so the same
    command again finds its jobs finished and trains nothing."""
    command = [
        sys.executable, "-m", "ail.train", "-m", "seed=0,1", f"demonstrations.root={expert_root}",
        "total_steps=512", "rl.rollout_steps=256", "rl.minibatches=2", "eval.episodes=1",
        "discriminator.warmup_updates=0", "discriminator.epochs=1",
    ]  # fmt: skip
    first = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    (folder,) = (tmp_path / "multirun" / "sweeps").iterdir()
    assert folder.name == (
        "discriminator.epochs=1,discriminator.warmup_updates=0,eval.episodes=1,"
        "rl.minibatches=2,rl.rollout_steps=256,total_steps=512"
    )  # demonstrations.root names no result: left out, as from job folders
    assert "2 jobs, 2 finished" in first.stdout and "0 skipped (finished before)" in first.stdout
    again = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "2 jobs, 2 finished" in again.stdout and "2 skipped (finished before)" in again.stdout
    assert "step 512/512" not in again.stdout  # nothing trained
    assert [p.name for p in (tmp_path / "multirun" / "sweeps").iterdir()] == [folder.name]
    assert (
        subprocess.run(  # an ad-hoc sweep is no part of the committed record
            ["git", "check-ignore", "-q", f"multirun/sweeps/{folder.name}/job/config.yaml"],
            cwd=PROJECT_ROOT,
        ).returncode
        == 0
    )


def test_the_dated_sweep_folder_is_the_one_the_command_line_renames():
    from ail.sweep import DATED_SWEEP_DIR

    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", return_hydra_config=True)
    assert OmegaConf.to_container(cfg.hydra.sweep, resolve=False)["dir"] == DATED_SWEEP_DIR


def test_a_failing_job_does_not_stop_the_others(tmp_path, expert_root):
    """walker2d has no expert data under `expert_root`. The command line's check refuses the
    sweep for it before any job runs; where the data go missing after that check (here: the
    check skipped, with HYDRA_FULL_ERROR=1), that job fails when it loads them and the other
    finishes."""
    grid = ["env=walker2d,hopper", "total_steps=1024", "rl.rollout_steps=512", "rl.minibatches=4"]
    refused = sweep(tmp_path, expert_root, *grid)
    assert refused.returncode == 1 and not (tmp_path / "sweep").exists()
    assert refused.stderr.splitlines() == [
        f"error: no expert data at {expert_root / 'walker2d' / 'metadata.json'}: record it with "
        "`python -m ail.experts record env=walker2d`"
    ]
    result = sweep(tmp_path, expert_root, *grid, env=os.environ | {"HYDRA_FULL_ERROR": "1"})
    assert result.returncode != 0  # the sweep reports that a job failed
    (failed,) = (tmp_path / "sweep").glob("*env=walker2d*")
    (finished,) = (tmp_path / "sweep").glob("*env=hopper*")
    assert (failed / "error.txt").exists() and (finished / "summary.json").exists()
    assert "1 finished" in result.stdout and "1 failed" in result.stdout
    assert str(failed / "error.txt") in result.stdout


def folder_bytes(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_sweep_that_gains_a_value_runs_only_the_new_job(tmp_path, expert_root):
    budget = ["total_steps=512", "rl.rollout_steps=256", "rl.minibatches=2"]
    first = sweep(tmp_path, expert_root, "reward=prob,sqrt", *budget)
    assert first.returncode == 0, first.stderr[-2000:]
    jobs = sorted((tmp_path / "sweep").glob("*/summary.json"))
    assert [p.parent.name for p in jobs] == [
        f"discriminator.epochs=1,discriminator.warmup_updates=0,eval.episodes=1,reward={r},"
        "rl.minibatches=2,rl.rollout_steps=256,total_steps=512"
        for r in ("prob", "sqrt")
    ]
    before = {job.parent: folder_bytes(job.parent) for job in jobs}
    second = sweep(tmp_path, expert_root, "reward=logit,prob,sqrt", *budget)
    assert second.returncode == 0, second.stderr[-2000:]
    assert "3 jobs, 3 finished" in second.stdout
    assert {folder: folder_bytes(folder) for folder in before} == before
    assert len(list((tmp_path / "sweep").glob("*/summary.json"))) == 3
    assert second.stdout.count("step 512/512") == 1  # only the new job trained


def test_a_sweep_into_folders_of_another_config_stops_before_running(tmp_path, expert_root):
    budget = ["total_steps=512", "rl.rollout_steps=256", "rl.minibatches=2"]
    assert sweep(tmp_path, expert_root, "reward=prob,sqrt", *budget).returncode == 0
    (job,) = (tmp_path / "sweep").glob("*reward=prob*")
    # the same folder name, but a config behind it that differs (as after a change of defaults)
    config = job / "config.yaml"
    config.write_text(config.read_text().replace("lr: 0.0003", "lr: 0.001", 1))
    before = folder_bytes(job)
    changed = sweep(tmp_path, expert_root, "reward=prob,sqrt", *budget)
    assert changed.returncode == 1
    errors = [line for line in changed.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "was made with another config (differs in" in errors[0]
    assert str(job) in errors[0] and "Traceback" not in changed.stderr
    assert folder_bytes(job) == before


def test_sweep_values_on_the_command_line_multiply_the_grid():
    assert len(list_jobs(["seed=0,1,2", "reward=prob,sqrt"])) == 6
    assert len(list_jobs(["+experiment=fig3", "seed=0,1"])) == 48


JOB_LISTS = [
    ["+experiment=smoke"],  # 4 algorithms' presets: group choices only
    ["+experiment=fig2", "env=hopper,reacher", "reward=sqrt", "seed=0,1"],  # experts= values
    ["+experiment=table1", "env=walker2d", "reward=logit,inverse", "seed=3,4"],
    ["algo=wgail_td3", "reward=sqrt", "rl.lr=1e-3,3e-4", "discriminator.lr=1e-3", "seed=0,1"],
    ["+experiment=reference", "algo=gail_td3", "env=hopper", "checkpoint.every_minutes=5"],
    ["eval.interval=4000", "+rl.extra=1", "seed=2", "demonstrations.root=/tmp/x,'/tmp/a b'"],
]


@pytest.mark.parametrize("overrides", JOB_LISTS, ids=lambda o: " ".join(o))
def test_jobs_composed_together_are_composed_as_one_by_one(overrides):
    """`job_configs` composes the group choices once for jobs that differ in plain values only;
    each job's config is still exactly `compose`'s for its overrides."""
    jobs = list_jobs(overrides)
    assert len(jobs) > 1
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        together = list(job_configs(jobs))
        alone = [compose("config", overrides=job) for job in jobs]
    for job, cfg, expected in zip(jobs, together, alone, strict=True):
        assert OmegaConf.to_yaml(cfg) == OmegaConf.to_yaml(expected), job
        assert OmegaConf.is_struct(cfg) == OmegaConf.is_struct(expected)
    assert len({OmegaConf.to_yaml(cfg) for cfg in together}) == len(jobs)  # no copy shared


def test_a_plain_value_is_told_from_a_group_choice():
    parsed = OverridesParser.create().parse_overrides(
        ["seed=1", "env.id=Hopper-v5", "env=hopper", "+experiment=smoke", "~eval",
         "hydra.launcher.processes=1", "hydra/launcher=basic", "rl@x=td3",
         "seed@x=1", "schema/rl=ppo"]
    )  # fmt: skip
    # the last two: a package on a key that is no group, a group path that is no folder here
    assert [is_plain_value(o) for o in parsed] == [True, True] + [False] * 8


@pytest.mark.parametrize("neutral", sorted(SEED_NEUTRAL_KEYS - {"seed"}))
def test_a_job_folder_is_named_only_by_what_changes_its_result(neutral):
    """A key the seeds of one result may differ in (checkpoint.every_minutes, where data are
    read) leaves the folder's name alone, so a re-run that sets it resumes the same job."""
    assert job_folder_name(["reward=sqrt", f"{neutral}=7", "seed=1"]) == "reward=sqrt,seed=1"
    assert job_folder_name(["checkpoint.interval=7", "seed=1"]) == "checkpoint.interval=7,seed=1"


def test_a_training_commands_multirun_flag_lists_the_same_jobs(capsys):
    """`python -m ail.sweep` takes a copied `python -m ail.train ... -m ...` line as it is."""
    assert main(["reward=sqrt", "-m", "seed=0,1,2"]) == 0
    with_flag = capsys.readouterr().out
    assert main(["reward=sqrt", "seed=0,1,2"]) == 0
    assert with_flag == capsys.readouterr().out and with_flag.endswith("3 jobs\n")


def test_one_job_is_counted_as_one_job(tmp_path, capsys):
    assert main(["+experiment=headline", "seed=3"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "1 job"
    report(tmp_path, [tmp_path / "seed=3"])
    assert capsys.readouterr().out.startswith(f"sweep {tmp_path}: 1 job, 0 finished")
    report(tmp_path, [tmp_path / "seed=3", tmp_path / "seed=4"])
    assert capsys.readouterr().out.startswith(f"sweep {tmp_path}: 2 jobs, 0 finished")


@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None,
    reason="needs the slurm extra: pip install -e '.[slurm]'",
)
def test_slurm_launcher_resources_are_config(tmp_path, expert_root):
    jobs = list_jobs(["hydra/launcher=slurm", "hydra.launcher.partition=cpu", "seed=0,1"])
    assert len(jobs) == 2
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        launcher = compose(
            "config",
            ["hydra/launcher=slurm", "hydra.launcher.partition=cpu", "hydra.launcher.mem_gb=8"],
            return_hydra_config=True,
        ).hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert (launcher.partition, launcher.mem_gb, launcher.cpus_per_task) == ("cpu", 8, 1)
    assert (launcher.timeout_min, launcher.signal_delay_s, launcher.max_num_timeout) == (
        1440, 120, 3
    )  # fmt: skip
    # The same submitit code path, executed locally instead of through a SLURM queue.
    result = sweep(
        tmp_path, expert_root, "hydra/launcher=submitit_local", "reward=prob,sqrt",
        "total_steps=512", "rl.rollout_steps=256", "rl.minibatches=2",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert "2 jobs, 2 finished" in result.stdout

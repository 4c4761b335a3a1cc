import importlib.util
import json
import subprocess
import sys

import pytest

from ail import PROJECT_ROOT
from ail.sweep import list_jobs


@pytest.mark.parametrize(
    "preset, jobs", [("table1", 240), ("fig2", 720), ("fig3", 160), ("smoke", 8)]
)
def test_each_preset_has_the_expected_grid(preset, jobs):
    assert len(list_jobs([f"+experiment={preset}"])) == jobs


def test_command_line_values_replace_the_presets():
    jobs = list_jobs(["+experiment=fig3", "seed=0", "algo=gail_td3"])
    assert len(jobs) == 8
    assert all("seed=0" in job and "algo=gail_td3" in job for job in jobs)


def sweep(tmp_path, expert_root, *overrides):
    return subprocess.run(
        [
            sys.executable, "-m", "ail.train", "-m", *overrides,
            f"demonstrations.root={expert_root}", f"hydra.sweep.dir={tmp_path / 'sweep'}",
            "eval.episodes=1", "discriminator.warmup_updates=0", "discriminator.epochs=1",
        ],
        cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_smoke_preset_runs_with_joblib(tmp_path, expert_root):
    result = sweep(
        tmp_path, expert_root, "+experiment=smoke", "hydra/launcher=joblib",
        "algo=gail_ppo", "total_steps=2048", "rl.minibatches=4",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    summaries = sorted((tmp_path / "sweep").glob("*/summary.json"))
    assert [json.loads(p.read_text())["reward"] for p in summaries] == ["positive_log", "logit"]
    assert "2 jobs, 2 finished" in result.stdout


def test_a_failing_job_does_not_stop_the_others(tmp_path, expert_root):
    result = sweep(
        tmp_path, expert_root, "experts=50,5", "total_steps=1024", "rl.rollout_steps=512",
        "rl.minibatches=4",
    )  # fmt: skip
    assert result.returncode != 0  # the sweep reports that a job failed
    assert (tmp_path / "sweep" / "0" / "error.txt").exists()
    assert (tmp_path / "sweep" / "1" / "summary.json").exists()
    assert "1 finished" in result.stdout and "1 failed" in result.stdout
    assert str(tmp_path / "sweep" / "0" / "error.txt") in result.stdout


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is None,
    reason="needs the ray extra: pip install -e '.[ray]'",
)
def test_four_jobs_through_a_local_ray_instance(tmp_path, expert_root):
    result = sweep(
        tmp_path, expert_root, "hydra/launcher=ray", "reward=prob,sqrt", "seed=0,1",
        "total_steps=512", "rl.rollout_steps=256", "rl.minibatches=2",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert len(list((tmp_path / "sweep").glob("*/summary.json"))) == 4
    assert "4 jobs, 4 finished" in result.stdout


def test_sweep_values_on_the_command_line_multiply_the_grid():
    assert len(list_jobs(["seed=0,1,2", "reward=prob,sqrt"])) == 6
    assert len(list_jobs(["+experiment=fig3", "seed=0,1"])) == 64


@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None,
    reason="needs the slurm extra: pip install -e '.[slurm]'",
)
def test_slurm_launcher_resources_are_config(tmp_path, expert_root):
    jobs = list_jobs(["hydra/launcher=slurm", "hydra.launcher.partition=cpu", "seed=0,1"])
    assert len(jobs) == 2
    # The same submitit code path, executed locally instead of through a SLURM queue.
    result = sweep(
        tmp_path, expert_root, "hydra/launcher=submitit_local", "reward=prob,sqrt",
        "total_steps=512", "rl.rollout_steps=256", "rl.minibatches=2",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert "2 jobs, 2 finished" in result.stdout

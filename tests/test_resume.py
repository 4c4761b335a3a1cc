"""Checkpoints: a run killed with SIGKILL and re-run ends with the metrics of an uninterrupted
run; a finished run is not re-run; a checkpoint of another config is refused."""

import csv
import os
import signal
import subprocess
import sys
import time

import pytest

from ail import PROJECT_ROOT
from ail.metrics import WALL_CLOCK_COLUMNS
from ail.train import ConfigError, train
from tests.conftest import make_cfg


def metrics_without_wall_clock(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return [
            {k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in csv.DictReader(f)
        ]


def overrides(expert_root, *extra):
    return [
        f"demonstrations.root={expert_root}",
        "eval.interval=512",
        "eval.episodes=1",
        "checkpoint.interval=1024",
        "discriminator.warmup_updates=1",
        "discriminator.update_every=512",
        "discriminator.epochs=1",
        *extra,
    ]


def kill_after_first_checkpoint(args, run_dir, timeout=300):
    proc = subprocess.Popen(
        [sys.executable, "-m", "ail.train", *args, f"hydra.run.dir={run_dir}"],
        cwd=PROJECT_ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + timeout
    while not (run_dir / "checkpoint.pt").exists():
        assert proc.poll() is None, "the run ended before its first checkpoint"
        assert time.time() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


@pytest.mark.parametrize(
    "algo_args",
    [
        ["algo=gail_ppo", "rl.rollout_steps=256", "rl.minibatches=4", "total_steps=3072"],
        pytest.param(
            ["algo=gail_td3", "rl.start_steps=256", "rl.buffer_size=10000", "total_steps=2048"],
            marks=pytest.mark.slow,
        ),
    ],
    ids=["gail_ppo", "gail_td3"],
)
def test_killed_run_resumes_to_identical_metrics(tmp_path, expert_root, algo_args):
    args = overrides(expert_root, *algo_args)
    whole = train(make_cfg(args, output_dir=tmp_path / "whole"))
    kill_after_first_checkpoint(args, tmp_path / "killed")
    assert not (tmp_path / "killed" / "summary.json").exists()

    resumed = train(make_cfg(args, output_dir=tmp_path / "killed"))
    assert resumed["steps"] == whole["steps"]
    assert metrics_without_wall_clock(tmp_path / "killed") == metrics_without_wall_clock(
        tmp_path / "whole"
    )


def test_finished_run_is_not_run_again(tmp_path, expert_root):
    args = overrides(expert_root, "rl.rollout_steps=256", "total_steps=512")
    first = train(make_cfg(args, output_dir=tmp_path))
    mtime = (tmp_path / "metrics.csv").stat().st_mtime
    assert train(make_cfg(args, output_dir=tmp_path)) == first
    assert (tmp_path / "metrics.csv").stat().st_mtime == mtime


def test_checkpoint_of_another_config_is_refused(tmp_path, expert_root):
    args = overrides(expert_root, "rl.rollout_steps=256", "total_steps=1024")
    train(make_cfg(args, output_dir=tmp_path))
    (tmp_path / "summary.json").unlink()  # as if it had been killed after its last checkpoint
    with pytest.raises(
        ConfigError, match=r"differs in reward.formula, reward.name, .*: use a new output folder"
    ):
        train(make_cfg([*args, "reward=sqrt"], output_dir=tmp_path))

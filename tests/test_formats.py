"""Saved files have a format: every committed one is of the current format and loads, a file of
the format before numbers (one saved by the code of then, tests/data/format1_td3/) upgrades
and resumes exactly, and a file that cannot be read as meant fails in one line."""

import csv
import json
import shutil
import subprocess

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from ail import PROJECT_ROOT, formats
from ail.checkpoints import restore
from ail.config import ConfigError
from ail.experts import expert_config
from ail.factory import build
from ail.train import Member, train
from tests.conftest import make_cfg

FORMAT_1_RUN = PROJECT_ROOT / "tests" / "data" / "format1_td3"
# The overrides that made it (TD3 on hopper's scaled true reward, 1024 steps), with the code
# of commit f1aa689, before formats were numbered.
FORMAT_1_OVERRIDES = [
    "reward=env", "reward.normalize=true", "algo=gail_td3", "rl.start_steps=256",
    "rl.batch_size=32", "rl.hidden_sizes=[16,16]", "checkpoint.interval=512",
    "eval.interval=512", "eval.episodes=1",
]  # fmt: skip


def committed_files() -> list:
    listed = subprocess.run(
        ["git", "ls-files", "*.pt"], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    return [PROJECT_ROOT / path for path in listed if not path.startswith("tests/data/")]


def metrics(folder) -> list[dict]:
    with open(folder / "metrics.csv") as f:
        return [{k: v for k, v in row.items() if "time" not in k and "per_s" not in k}
                for row in csv.DictReader(f)]  # fmt: skip


@pytest.mark.parametrize("path", committed_files(), ids=lambda p: str(p.relative_to(PROJECT_ROOT)))
def test_every_committed_file_is_of_the_current_format(path):
    raw = torch.load(path, weights_only=False, mmap=True)
    assert raw["format"] == formats.FORMAT
    assert formats.load(path, mmap=True)["format"] == formats.FORMAT


@pytest.mark.parametrize(
    "path",
    [p for p in committed_files() if p.name == "checkpoint.pt"],
    ids=lambda p: p.parts[-3],
)
def test_every_committed_training_state_restores_into_freshly_built_parts(path):
    """The experts' training states resume (their member's generator state included: the
    migration gave the two saved before populations the one their resumes had used)."""
    state = formats.load(path)
    # the training's config: the expert's, as `ail.experts train` composes it, and its own
    cfg = OmegaConf.merge(expert_config([f"env={path.parts[-3]}"]), state["config"])
    parts = build([cfg], torch.device("cpu"))
    counters = restore([state], [path], [Member(cfg, [], path.parent)], parts)
    assert counters.steps == state["counters"]["steps"] > 0
    assert torch.equal(parts.generators[0].get_state(), state["rng"]["member"])


def lengthened(folder):
    """The run in `folder` (resumed where it holds a checkpoint) trained to 2048 steps: its rows."""
    done = train(make_cfg([*FORMAT_1_OVERRIDES, "total_steps=2048"], output_dir=folder))
    assert done["steps"] == 2048
    return metrics(folder)


def test_a_format_1_td3_run_resumes_as_the_same_state_in_the_current_format(tmp_path):
    """A TD3 run's folder saved before formats were numbered (MLP actor layout aside, the
    layout of the running record jobs' checkpoints), lengthened from 1024 to 2048 steps, runs
    on exactly as the same state saved in the current format does, on any CPU."""
    assert torch.load(FORMAT_1_RUN / "checkpoint.pt", weights_only=False).get("format") is None
    old, current = tmp_path / "format1", tmp_path / "current"
    for folder in (old, current):
        shutil.copytree(FORMAT_1_RUN, folder)
    torch.save(formats.load(current / "checkpoint.pt"), current / "checkpoint.pt")
    rows = lengthened(old)
    assert [row for row in rows if int(row["step"]) <= 1024] == metrics(FORMAT_1_RUN)
    segments = json.loads((old / "summary.json").read_text())["segments"]
    unrecorded = [(s["from_step"], s["provenance"] is None) for s in segments]
    assert unrecorded == [(0, True), (1024, False)]  # saved before segments were kept
    assert rows == lengthened(current) and int(rows[-1]["step"]) >= 2048
    assert formats.load(old / "checkpoint.pt")["format"] == formats.FORMAT


def test_a_format_1_td3_run_runs_on_as_a_run_of_this_code_from_the_start(tmp_path):
    """The same run, lengthened, gives every row of a 2048-step run made now, where this CPU's
    kernels round as the saving machine's did (a run made now repeats its first 1024 steps'
    rows); elsewhere the runs part by ~1e-9 at step 512, and chaos grows that to percents."""
    whole = lengthened(tmp_path / "whole")
    if whole[: len(metrics(FORMAT_1_RUN))] != metrics(FORMAT_1_RUN):
        pytest.skip("this CPU's kernels round otherwise than those that saved the format-1 run")
    shutil.copytree(FORMAT_1_RUN, tmp_path / "format1")
    assert lengthened(tmp_path / "format1") == whole


def test_format_1_pieces_upgrade_to_the_stacked_layout():
    """Statistics without a member dimension, a scaler's numpy running return and missing
    counters, as checkpoints saved before populations hold them."""
    one = {"mean": torch.ones(3, dtype=torch.float64), "var": torch.full((3,), 4.0).double(),
           "count": torch.tensor(10.0, dtype=torch.float64)}  # fmt: skip

    state = {
        "config": {},
        "rng": {"member": torch.zeros(2), "torch": None, "numpy": None},
        "learner": {},
        "obs_normalizer": dict(one),
        "discriminator": None,
        "reward_scaler": {
            "stats": {"norm." + k: v for k, v in one.items()},
            "running_return": np.float64(1.5),
        },  # fmt: skip
        "counters": {"steps": 5, "segment": 0},
    }
    upgraded = formats.upgraded(state, "old.pt")
    assert upgraded["format"] == formats.FORMAT
    stacked = {"mean": torch.ones(1, 3).double(), "var": torch.full((1, 3), 4.0).double(),
               "count": torch.tensor([10.0], dtype=torch.float64)}  # fmt: skip
    for key, value in stacked.items():  # the one member's statistics, values and all
        assert torch.equal(upgraded["obs_normalizer"][key], value), key
        assert torch.equal(upgraded["reward_scaler"]["stats"]["norm." + key], value), key
    assert upgraded["reward_scaler"]["running_return"].tolist() == [1.5]
    assert upgraded["counters"] == {
        "steps": 5, "segment": 0, "discriminator_interval": 0, "batch_in_segment": 0,
    }  # fmt: skip
    assert upgraded["envs"] is None


def test_a_checkpoint_without_its_members_generator_state_is_refused():
    state = torch.load(FORMAT_1_RUN / "checkpoint.pt", weights_only=False)
    del state["rng"]["member"]
    with pytest.raises(formats.FormatError, match=r"old.pt holds no generator state of its member"):
        formats.upgraded(state, "old.pt")


def test_a_file_of_a_newer_format_is_refused_in_one_line(tmp_path):
    state = formats.load(FORMAT_1_RUN / "checkpoint.pt") | {"format": formats.FORMAT + 1}
    torch.save(state, tmp_path / "checkpoint.pt")
    with pytest.raises(formats.FormatError, match=r"newer than this code's \(2\): update ail"):
        formats.load(tmp_path / "checkpoint.pt")
    assert issubclass(formats.FormatError, ConfigError)  # `python -m ail.train`: one line

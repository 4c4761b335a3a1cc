import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import open_dict

from ail import CONF_DIR, PROJECT_ROOT, demonstrations
from ail.config import register_configs

os.environ.setdefault("WANDB_MODE", "disabled")
register_configs()

HOPPER_OBS, HOPPER_ACT = 11, 3


def fake_demonstrations(root, name="hopper", env_id="Hopper-v5", episodes=20, length=40, seed=0):
    """Synthetic expert data in the real on-disk format (contents are random)."""
    rng = np.random.default_rng(seed)
    n = episodes * length
    obs = rng.normal(size=(n, HOPPER_OBS)).astype(np.float32)
    arrays = {
        "observations": obs,
        "actions": rng.uniform(-1, 1, size=(n, HOPPER_ACT)).astype(np.float32),
        "next_observations": np.roll(obs, -1, axis=0),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminated": np.zeros(n, dtype=bool),
        "truncated": np.tile(np.arange(length) == length - 1, episodes),
        "episode_lengths": np.full(episodes, length, dtype=np.int64),
    }
    metadata = {
        "env_id": env_id,
        "env_name": name,
        "obs_dim": HOPPER_OBS,
        "action_dim": HOPPER_ACT,
        "expert_return_mean": 3000.0,
        "random_return_mean": 20.0,
    }
    return arrays, demonstrations.save(root / name, arrays, metadata)


@pytest.fixture(scope="session")
def expert_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("experts")
    fake_demonstrations(root)
    return root


def make_cfg(overrides=(), output_dir=None):
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=list(overrides))
    if output_dir is not None:
        with open_dict(cfg):
            cfg.output_dir = str(output_dir)
    return cfg


@pytest.fixture
def small_run(tmp_path, expert_root):
    """A composed config with a tiny budget, writing into tmp_path."""

    def build(*overrides):
        base = [
            f"demonstrations.root={expert_root}",
            "total_steps=2048",
            "eval.interval=1000",
            "eval.episodes=1",
            "discriminator.warmup_updates=0",
            "discriminator.update_every=1024",
            "discriminator.epochs=1",
        ]
        return make_cfg([*base, *overrides], output_dir=tmp_path / "run")

    return build


def small_td3(algo: str = "gail_td3") -> list[str]:
    """A TD3 algorithm at a test's size: learning from step 256, on batches of 32, with 32-unit
    layers (the tests check what the loop does, which no layer width changes; these run TD3's
    steps about 1.8x as fast as 256-unit ones)."""
    return [f"algo={algo}", "rl.start_steps=256", "rl.batch_size=32", "rl.hidden_sizes=[32,32]"]


def checkpointed_overrides(expert_root, *extra) -> list[str]:
    """Overrides of a short run that evaluates every 512 steps, checkpoints every 1024 and
    updates its discriminator every 512 (one epoch), reading `expert_root`'s demonstrations."""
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


def committed_jobs(*presets: str) -> list[Path]:
    """The committed, finished job folders of `presets` (a summary.json in git), sorted."""
    patterns = [f"multirun/{preset}/*/summary.json" for preset in presets]
    listed = subprocess.run(
        ["git", "ls-files", *patterns],
        cwd=PROJECT_ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    return sorted((PROJECT_ROOT / path).parent for path in listed)

import json
import subprocess
import sys

import numpy as np
import pytest

from ail import EXPERTS_DIR, PROJECT_ROOT, demonstrations
from ail.files import sha256_of


def experts_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "ail.experts", *args],
        cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_train_record_load_evaluate(tmp_path):
    root = f"demonstrations.root={tmp_path}"
    trained = experts_cli(
        "train", "env=hopper", root, "total_steps=768", "rl.start_steps=512",
        "eval.interval=256", "eval.episodes=1", "rl.buffer_size=2000",
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr[-2000:]
    assert (tmp_path / "hopper" / "training" / "best.pt").exists()

    recorded = experts_cli("record", "env=hopper", root)
    assert recorded.returncode == 0, recorded.stderr[-2000:]
    meta = json.loads((tmp_path / "hopper" / "metadata.json").read_text())
    assert meta["env_id"] == "Hopper-v5" and meta["episodes"] == 20
    assert meta["random_episodes"] >= 20 and meta["training_steps"] > 0
    assert set(meta["versions"]) >= {"gymnasium", "mujoco", "box2d"}
    arrays = demonstrations.load_arrays(tmp_path / "hopper")
    assert arrays["episode_lengths"].sum() == len(arrays["observations"])
    assert arrays["observations"].dtype == np.float32
    # Every episode ends terminated or truncated, and only there.
    ends = np.cumsum(arrays["episode_lengths"]) - 1
    done = arrays["terminated"] | arrays["truncated"]
    assert np.array_equal(np.flatnonzero(done), ends)
    assert meta["expert_return_mean"] == pytest.approx(np.mean(meta["episode_returns"]))

    demos = demonstrations.load("hopper", "Hopper-v5", 11, 3, 5, root=tmp_path)
    assert len(demos) == arrays["episode_lengths"][:5].sum()

    evaluated = experts_cli("evaluate", "env=hopper", "episodes=5", root)
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    last = evaluated.stdout.strip().splitlines()[-1]
    assert last.startswith("mean_return=")
    first_five = np.mean(meta["episode_returns"][:5])
    # the same episodes through the same loop: equal up to the printed rounding
    assert float(last.split("=")[1]) == pytest.approx(first_five, abs=0.006)


SHIPPED = sorted(p.parent.name for p in EXPERTS_DIR.glob("*/metadata.json"))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_metadata_parses_and_matches_its_file(name):
    meta = json.loads((EXPERTS_DIR / name / "metadata.json").read_text())
    assert sha256_of(EXPERTS_DIR / name / meta["data_file"]) == meta["sha256"]
    assert meta["expert_return_mean"] > meta["random_return_mean"]
    assert (EXPERTS_DIR / name / "actor.pt").exists()


def test_every_task_ships_an_expert():
    tasks = sorted(p.stem for p in (PROJECT_ROOT / "conf" / "env").glob("*.yaml"))
    assert SHIPPED == tasks


def test_shipped_hopper_expert_reproduces_its_recorded_return():
    meta = json.loads((EXPERTS_DIR / "hopper" / "metadata.json").read_text())
    evaluated = experts_cli("evaluate", "env=hopper", "episodes=5")
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    mean_return = float(evaluated.stdout.strip().splitlines()[-1].split("=")[1])
    assert mean_return == pytest.approx(meta["expert_return_mean"], rel=0.10)

"""Numerical faults stop a run cleanly; corrupt expert data never loads; files are replaced
whole or not at all."""

import csv
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ail import demonstrations, metrics, ppo
from ail.demonstrations import DemonstrationError
from ail.files import atomic_write_bytes
from ail.train import NumericalError, train
from tests.conftest import HOPPER_ACT, HOPPER_OBS, fake_demonstrations


@pytest.fixture(scope="module")
def clean_npz(tmp_path_factory):
    root = tmp_path_factory.mktemp("clean")
    fake_demonstrations(root, episodes=3, length=10)
    return (root / "hopper" / "demonstrations.npz").read_bytes(), root


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_corrupted_expert_bytes_never_load(clean_npz, data, tmp_path_factory):
    raw, root = clean_npz
    corrupted = bytearray(raw)
    if data.draw(st.booleans()):
        del corrupted[data.draw(st.integers(0, len(raw) - 1)) :]  # truncated
    else:
        i = data.draw(st.integers(0, len(raw) - 1))
        corrupted[i] ^= data.draw(st.integers(1, 255))  # flipped bits
    target = tmp_path_factory.mktemp("corrupt")
    folder = target / "hopper"
    folder.mkdir()
    (folder / "metadata.json").write_text((root / "hopper" / "metadata.json").read_text())
    (folder / "demonstrations.npz").write_bytes(bytes(corrupted))
    with pytest.raises(DemonstrationError, match="corrupt"):
        demonstrations.load("hopper", "Hopper-v5", HOPPER_OBS, HOPPER_ACT, 1, root=target)


def test_unparsable_metadata_is_a_clear_error(tmp_path):
    fake_demonstrations(tmp_path)
    (tmp_path / "hopper" / "metadata.json").write_text('{"env_id": ')
    with pytest.raises(DemonstrationError, match="metadata.json is not valid JSON"):
        demonstrations.load("hopper", "Hopper-v5", HOPPER_OBS, HOPPER_ACT, 1, root=tmp_path)


def test_a_failed_write_leaves_the_old_file(tmp_path):
    path = tmp_path / "summary.json"
    path.write_text('{"old": true}')

    def crash(f):
        f.write(b'{"new": ')
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write_bytes(path, crash)
    assert json.loads(path.read_text()) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_nan_stops_the_run_naming_step_and_checkpoint(small_run, tmp_path, monkeypatch):
    update = ppo.PPO.update

    def update_then_nan(self, reward_fn, steps_done):
        (metrics,) = update(self, reward_fn, steps_done)
        return [metrics | ({"rl/critic_loss": math.nan} if steps_done > 1024 else {})]

    monkeypatch.setattr(ppo.PPO, "update", update_then_nan)
    cfg = small_run("rl.rollout_steps=256", "rl.minibatches=2", "checkpoint.interval=512",
                    "eval.interval=256")  # fmt: skip
    with pytest.raises(NumericalError) as err:
        train(cfg)
    message = str(err.value)
    assert "non-finite rl/critic_loss at step 1280" in message
    assert "checkpoint.pt (step 1024)" in message
    with open(tmp_path / "run" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [256, 512, 768, 1024]
    assert all(np.isfinite(float(r["rl/critic_loss"])) for r in rows)


def test_a_resume_rewrites_metrics_in_one_write_that_keeps_the_rows_up_to_its_step(
    small_run, tmp_path, monkeypatch
):
    """A resumed run's metrics.csv, header and the rows up to the resumed step, is replaced
    whole: at no moment does the file hold the header without them (a kill then would leave
    the next resume nothing to keep)."""
    cfg = small_run()
    folder = tmp_path / "run"
    first = metrics.RunRecorder(folder, cfg, anchors=None)
    for step in (1000, 2000, 3000):  # a killed run's rows, the last after its checkpoint
        first.log(step, {"eval_return": step / 10, "eval_return_std": 0.0}, {})
    before = (folder / "metrics.csv").read_bytes()
    states = []
    write = metrics.atomic_write_bytes

    def write_and_look(path, writer):
        write(path, writer)
        if path.name == "metrics.csv":
            states.append(path.read_bytes())

    monkeypatch.setattr(metrics, "atomic_write_bytes", write_and_look)
    monkeypatch.setattr(metrics.RunRecorder, "_append", lambda self, rows: states.append(rows))
    resumed = metrics.RunRecorder(folder, cfg, anchors=None, resume_step=2000)
    assert [r["step"] for r in resumed.rows] == [1000, 2000]
    kept = before[: before.index(b"\n3000,")]
    assert states == [kept + b"\n"] and before.startswith(kept)  # one write, the same bytes

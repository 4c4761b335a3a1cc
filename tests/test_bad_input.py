"""Bad input: exit code 1 and a one-line `error: ...` naming the problem, before training."""

import shutil
import subprocess
import sys

import gymnasium as gym
import pytest
import torch

from ail.envs import check_env_id
from ail.train import train
from tests.conftest import fake_demonstrations, make_cfg


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    """Expert folders: good, empty, corrupted, and another task's data under walker2d."""
    base = tmp_path_factory.mktemp("roots")
    good = base / "good"
    fake_demonstrations(good)
    corrupt = base / "corrupt"
    fake_demonstrations(corrupt)
    data = corrupt / "hopper" / "demonstrations.npz"
    data.write_bytes(data.read_bytes()[:-100])  # truncated
    wrong = base / "wrong"
    shutil.copytree(good / "hopper", wrong / "walker2d")
    (base / "empty").mkdir()
    (base / "a_file").write_text("not a folder")
    # A run interrupted after its checkpoint, to be resumed with another reward.
    interrupted = base / "interrupted"
    cfg = make_cfg(
        [f"demonstrations.root={good}", "total_steps=256", "rl.rollout_steps=256",
         "rl.minibatches=2", "eval.episodes=1", "discriminator.warmup_updates=0"],
        output_dir=interrupted,
    )  # fmt: skip
    train(cfg)
    (interrupted / "summary.json").unlink()
    return base


CASES = [
    # (command-line arguments, fragment of the one-line message)
    (["reward=nosuch"], "Could not find 'reward/nosuch' (valid: env, exp, inverse, logit"),
    (["algo=nosuch"], "(valid: gail_ppo, gail_td3, wgail_ppo, wgail_td3)"),
    (["env=nosuch"], "(valid: ant, bipedalwalker, halfcheetah, hopper, reacher, walker2d)"),
    (["discriminator=lsgan"], "(valid: gan, wgan)"),
    (["rl=sac"], "(valid: ppo, td3)"),
    (["-m", "seed=0,1", "reward=prob,nosuch"], "Could not find 'reward/nosuch'"),
    (["totl_steps=5"], "Key 'totl_steps' not in 'Config'"),
    (["rl.lrr=3"], "Could not override 'rl.lrr'"),
    (["total_steps=0"], "total_steps must be a positive integer, got 0"),
    (["rl.lr_horizon=0"], "rl.lr_horizon must be a positive integer, got 0"),
    (["total_steps=1.5"], "Value '1.5' of type 'float' could not be converted to Integer"),
    (["eval.interval=-2000"], "eval.interval must be a positive integer, got -2000"),
    (["eval.episodes=0"], "eval.episodes must be a positive integer, got 0"),
    (["experts=50", "demonstrations.root={good}"], "experts must be between 1 and 20 (the trajectories recorded in {good}/hopper/demonstrations.npz), got 50"),
    (["experts=0", "demonstrations.root={good}"], "experts must be between 1 and 20"),
    (["-m", "experts=5,21", "demonstrations.root={good}"], "experts must be between 1 and 20"),
    (["demonstrations.root={empty}"], "record it with `python -m ail.experts record env=hopper`"),
    (["demonstrations.root={corrupt}"], "demonstrations.npz is corrupt: sha256"),
    (["env=walker2d", "demonstrations.root={wrong}"], "is for 'Hopper-v5', but the run's task is 'Walker2d-v5'"),
    (["device=cuda"], "device=cuda, but no CUDA GPU is visible"),
    (["precision=fp16"], "precision must be one of fp32, bf16, got 'fp16'"),
    (["hydra.run.dir={a_file}/run"], "cannot create the output folder"),
    (["reward.shape._target_=ail.rewards.nosuch"], "reward.shape._target_='ail.rewards.nosuch' does not resolve"),
    (["env.id=Nope-v0"], "unknown gymnasium environment 'Nope-v0'"),
    (["reward=sqrt", "demonstrations.root={good}", "total_steps=256", "rl.rollout_steps=256",
      "rl.minibatches=2", "eval.episodes=1", "discriminator.warmup_updates=0",
      "hydra.run.dir={interrupted}"],
     "was made with another config (differs in reward.formula, reward.name"),
]  # fmt: skip


@pytest.mark.parametrize("args, fragment", CASES, ids=[" ".join(a)[:40] for a, _ in CASES])
def test_bad_input_fails_with_one_line(roots, args, fragment):
    if "device=cuda" in args and torch.cuda.is_available():
        pytest.skip("a GPU is present")
    folders = {p.name: p for p in roots.iterdir()}
    args = [a.format(**folders) for a in args]
    result = subprocess.run(
        [sys.executable, "-m", "ail.train", *args],
        cwd=roots,
        capture_output=True,
        text=True,
        timeout=300,
    )  # fmt: skip  (run from a temporary folder: a failed run's folder must not land in runs/)
    assert result.returncode == 1, result.stderr[-1500:]
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, result.stderr[-1500:]
    assert fragment.format(**folders) in errors[0]
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("args", [["experts=0"], ["experts=21"], ["-m", "experts=5,21"]])
def test_an_expert_count_out_of_range_stops_before_any_folder(roots, tmp_path, args):
    result = subprocess.run(
        [sys.executable, "-m", "ail.train", *args, f"demonstrations.root={roots / 'good'}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 1
    assert result.stderr.splitlines() == [
        "error: experts must be between 1 and 20 (the trajectories recorded in "
        f"{roots / 'good' / 'hopper' / 'demonstrations.npz'}), got {args[-1][-2:].lstrip('=')}"
    ]
    assert result.stdout == "" and list(tmp_path.iterdir()) == []  # nothing printed or made


def test_missing_simulator_says_what_to_install(monkeypatch):
    def make(env_id, **kwargs):
        raise gym.error.DependencyNotInstalled("Box2D is not installed, run `pip install box2d`")

    monkeypatch.setattr(gym, "make", make)
    with pytest.raises(
        ValueError, match="BipedalWalker-v3 needs a simulator .*: pip install box2d"
    ):
        check_env_id("BipedalWalker-v3")


OTHER_CASES = [
    ("ail.experts", [], "the first argument is one of train, record, anchors, evaluate"),
    ("ail.experts", ["fly", "env=hopper"], "the first argument is one of train, record"),
    ("ail.experts", ["train", "env=nosuch"], "Could not find 'env/nosuch' (valid: ant,"),
    ("ail.experts", ["record", "env=hopper", "demonstrations.root={empty}"], "no trained expert in"),
    ("ail.experts", ["evaluate", "env=hopper", "episodes=x"], "episodes must be a positive integer"),
    ("ail.experts", ["train", "env=hopper", "total_steps=0", "demonstrations.root={empty}"], "total_steps must be a positive integer"),
    ("ail.sweep", ["env=nosuch"], "Could not find 'env/nosuch'"),
    ("ail.sweep", ["seed=[0"], "no viable alternative"),
    ("ail.report", ["{empty}", "--out", "{empty}/report"], "no runs found under"),
]  # fmt: skip


@pytest.mark.parametrize(
    "module, args, fragment",
    OTHER_CASES,
    ids=[f"{m} {' '.join(a)}"[:40] for m, a, _ in OTHER_CASES],
)
def test_other_entry_points_fail_with_one_line(roots, module, args, fragment):
    folders = {p.name: p for p in roots.iterdir()}
    result = subprocess.run(
        [sys.executable, "-m", module, *[a.format(**folders) for a in args]],
        cwd=roots, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 1, result.stderr[-1500:]
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and fragment in errors[0], result.stderr[-1500:]
    assert "Traceback" not in result.stderr


def test_sweep_help_prints_the_usage():
    result = subprocess.run(
        [sys.executable, "-m", "ail.sweep", "--help"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0 and "python -m ail.sweep +experiment=table1" in result.stdout

"""`python -m ail.evaluate`: a run's or an expert's policy, its returns, and a video."""

import os
import shutil
import subprocess
import sys
import time

import gymnasium as gym
import imageio.v2 as imageio
import pytest
import torch
from omegaconf import OmegaConf

from ail import PROJECT_ROOT
from ail.config import ADDED_KEYS
from ail.envs import run_episodes
from ail.evaluate import EVAL_SEED, FrameLog, evaluate, lighten_rendering
from ail.experts import (
    EPISODES,
    RANDOM_EPISODES,
    RECORD_SEED,
    SELECT_EPISODES,
    SELECT_SEED,
    ZERO_EPISODES,
)
from ail.train import train
from tests.conftest import make_cfg


def evaluate_cli(*args, cwd=PROJECT_ROOT):
    return subprocess.run(
        [sys.executable, "-m", "ail.evaluate", *map(str, args)],
        cwd=cwd, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, expert_root):
    # named as a sweep names its job folders: `=` in a folder is not an option
    folder = tmp_path_factory.mktemp("evaluate") / "env=hopper,seed=0"
    train(
        make_cfg(
            [
                f"demonstrations.root={expert_root}",
                "total_steps=1024",
                "rl.rollout_steps=512",
                "rl.minibatches=4",
                "eval.interval=512",
                "eval.episodes=1",
            ],
            output_dir=folder,
        )  # fmt: skip
    )
    return folder


def test_prints_each_episode_the_mean_and_the_normalized_return(run_dir):
    result = evaluate_cli(run_dir, "episodes=3", "policy=last")
    assert result.returncode == 0, result.stderr[-2000:]
    lines = result.stdout.strip().splitlines()
    assert lines[0].startswith("Hopper-v5: the last checkpoint (step 1024)")
    episodes = [line for line in lines if line.startswith("episode ")]
    returns = [float(line.split("return ")[1].split(",")[0]) for line in episodes]
    assert len(returns) == 3
    for line, ret in zip(episodes, returns, strict=True):  # what each return is made of
        terms = dict(term.rsplit(" ", 1) for term in line.split(" | ")[1].split(", "))
        assert set(terms) == {"reward_forward", "reward_ctrl", "reward_survive"}
        assert sum(map(float, terms.values())) == pytest.approx(ret, abs=0.2)
        assert float(terms["reward_ctrl"]) <= 0 < float(terms["reward_survive"])
    assert lines[-2].startswith("reward terms, mean over episodes | reward_forward ")
    mean = float(lines[-1].split("mean_return=")[1].split()[0])
    assert mean == pytest.approx(sum(returns) / 3, abs=0.06)
    # the fake demonstrations' anchors: random 20, expert 3000
    normalized = float(lines[-1].split("normalized=")[1])
    assert normalized == pytest.approx((mean - 20) / (3000 - 20), abs=1e-3)


def test_writes_a_video_of_the_first_episode(run_dir):
    result = evaluate_cli(run_dir, "episodes=1", "video=true")
    assert result.returncode == 0, result.stderr[-2000:]
    video = run_dir / "videos" / "best.mp4"
    assert f"video: {video}" in result.stdout
    length = int(result.stdout.split("length ")[1].split()[0])
    reader = imageio.get_reader(video)
    assert reader.count_frames() == length
    assert reader.get_data(0).shape == (480, 480, 3)


def test_the_lightened_renderer_draws_at_least_3x_the_frames_per_second(monkeypatch):
    """Frames per second of the video path against MuJoCo's default rendering (multisampling,
    shadows, reflections), both measured here at the same frame size: a ratio, not a time."""
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))

    def frames_per_second(lighten: bool) -> float:
        env = gym.make("Hopper-v5", render_mode="rgb_array", camera_name="track")
        if lighten:
            lighten_rendering(env)
        env.reset(seed=0)
        env.render()  # the context is made at the first frame
        start = time.perf_counter()
        for _ in range(40):
            env.step(env.action_space.sample())
            assert env.render().shape == (480, 480, 3)
        rate = 40 / (time.perf_counter() - start)
        env.close()
        return rate

    assert frames_per_second(lighten=True) >= 3 * frames_per_second(lighten=False)


def test_rendering_says_how_far_it_has_got(capsys):
    frames = FrameLog(every=2)
    for frame in range(5):
        frames.append(frame)
    lines = capsys.readouterr().err.splitlines()
    assert len(frames) == 5 and [line.split(" frames")[0] for line in lines] == [
        "rendering: 2",
        "rendering: 4",
    ]


def test_evaluates_a_shipped_expert():
    result = evaluate_cli(PROJECT_ROOT / "experts" / "hopper", "episodes=1")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "the shipped hopper expert" in result.stdout
    assert float(result.stdout.split("normalized=")[1]) > 0.8


def test_a_run_saved_before_keys_were_added_evaluates_as_it_ran(run_dir, tmp_path):
    """config.yaml files from before `ail.config.ADDED_KEYS` existed (Table I's record) lack
    them: the policy is built with the values those runs had."""
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    saved = OmegaConf.load(old / "config.yaml")
    for key in ADDED_KEYS:
        parent, _, leaf = key.rpartition(".")
        del (OmegaConf.select(saved, parent) if parent else saved)[leaf]
    OmegaConf.save(saved, old / "config.yaml")
    assert "lr_horizon" not in (old / "config.yaml").read_text()
    assert evaluate(old, episodes=1)["returns"] == evaluate(run_dir, episodes=1)["returns"]


def test_a_policy_file_of_a_newer_format_is_one_error_line(run_dir, tmp_path):
    newer = tmp_path / "newer"
    shutil.copytree(run_dir, newer)
    state = torch.load(newer / "best.pt", weights_only=False)
    state["format"] = 999
    torch.save(state, newer / "best.pt")
    result = evaluate_cli(newer, "episodes=1")
    assert result.returncode == 1
    assert result.stderr.startswith("error: ") and len(result.stderr.splitlines()) == 1
    assert "is of format 999, newer than this code's" in result.stderr


def test_evaluation_episodes_are_none_that_recorded_or_chose_the_expert():
    recorded = range(RECORD_SEED, RECORD_SEED + EPISODES + RANDOM_EPISODES + ZERO_EPISODES)
    selected = range(SELECT_SEED, SELECT_SEED + SELECT_EPISODES)
    evaluated = range(EVAL_SEED, EVAL_SEED + 1000)  # a look of up to 1000 episodes
    assert not set(evaluated) & (set(recorded) | set(selected))


def test_a_look_plays_its_episodes_from_the_evaluation_seed(run_dir, monkeypatch):
    import ail.evaluate

    seeds = []

    def recording(envs, policy, episodes, seed, *rest):
        seeds.append(seed)
        return run_episodes(envs, policy, episodes, seed, *rest)

    monkeypatch.setattr(ail.evaluate, "run_episodes", recording)
    evaluate(run_dir, episodes=1)
    assert seeds == [EVAL_SEED]

"""Slow checks that the learners learn (`make test-slow`)."""

import csv

import pytest

from ail import EXPERTS_DIR
from ail.train import train, train_population
from tests.conftest import make_cfg

pytestmark = pytest.mark.slow


def eval_returns(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return [float(r["eval_return"]) for r in csv.DictReader(f)]


def test_td3_on_the_true_reward_swings_up_the_pendulum_in_every_member(tmp_path):
    args = [
        "reward=env", "rl=td3", "env.name=pendulum", "env.id=Pendulum-v1",
        "env.max_episode_steps=200", "rl.start_steps=1000", "total_steps=10000",
        "eval.interval=2000", "eval.episodes=3",
    ]  # fmt: skip
    cfgs = [make_cfg([*args, f"seed={s}"], output_dir=tmp_path / f"seed={s}") for s in (0, 1)]
    train_population(cfgs, [[], []])  # a population of two: each member learns on its own
    for seed in (0, 1):
        returns = eval_returns(tmp_path / f"seed={seed}")
        # A random policy scores about -1200; swinging up and holding scores above -300.
        assert returns[-1] > -400 and returns[-1] > returns[0] + 400, (seed, returns)


@pytest.mark.skipif(
    not (EXPERTS_DIR / "hopper" / "metadata.json").exists(), reason="no hopper expert shipped"
)
def test_gail_ppo_positive_log_raises_the_true_return_on_hopper(tmp_path):
    cfg = make_cfg(["total_steps=40960", "eval.episodes=3"], output_dir=tmp_path)
    train(cfg)
    returns = eval_returns(tmp_path)
    assert sum(returns[-3:]) / 3 > returns[0] + 150, returns

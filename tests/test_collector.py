"""The collection loop: what a batch holds, episode boundaries, and seeding."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from ail.config import EnvConfig
from ail.envs import (
    ActionLog,
    Collector,
    ReplayMismatch,
    env_state,
    load_env_state,
    make_resumable_env,
    random_policy,
)


def pendulum_collector(max_steps: int = 30, members: int = 1) -> Collector:
    envs = [gym.make("Pendulum-v1", max_episode_steps=max_steps) for _ in range(members)]
    return Collector(envs, torch.device("cpu"))


def test_a_batch_holds_time_ordered_transitions_across_episode_ends():
    collector = pendulum_collector(max_steps=30)
    collector.reset([0])
    policy = random_policy(collector.envs[0].action_space)

    def with_extras(obs):  # one observation per member in, actions and per-step extras out
        assert obs.shape == (1, 3) and obs.dtype == np.float32
        action, _ = policy(obs)
        return action, {"tag": obs[:, 0].copy(), "pair": np.array([[1.0, 2.0]], np.float32)}

    batch = collector.collect(70, with_extras)[0]  # the one member's transitions
    assert batch.batch_size == (70,)
    assert batch["observation"].shape == (70, 3) and batch["observation"].dtype == torch.float32
    assert batch["action"].shape == (70, 1)
    assert torch.equal(batch["tag"], batch["observation"][:, 0]), "extras keep their step's order"
    assert batch["pair"].shape == (70, 2)
    for key in ("reward", "terminated", "truncated", "done", "episode_reward", "step_count"):
        assert batch["next", key].shape == (70, 1), key
    done = batch["next", "done"].squeeze(-1)
    assert done.nonzero().squeeze(-1).tolist() == [29, 59]  # the time limit truncates
    assert not batch["next", "terminated"].any()
    # within an episode, next observation = the following observation; after a reset, not
    assert torch.equal(batch["next", "observation"][:29], batch["observation"][1:30])
    assert not torch.equal(batch["next", "observation"][29], batch["observation"][30])
    rewards = batch["next", "reward"].squeeze(-1)
    assert torch.allclose(batch["next", "episode_reward"][29, 0], rewards[:30].sum())
    assert batch["next", "step_count"][30, 0] == 1
    # the next call continues the running episode
    more = collector.collect(5, with_extras)[0]
    assert more["next", "step_count"][0, 0] == 11


def test_the_same_seed_collects_the_same_transitions():
    batches = []
    for _ in range(2):
        torch.manual_seed(1)
        collector = pendulum_collector()
        collector.reset([3])
        batches.append(collector.collect(40, random_policy(collector.envs[0].action_space)))
    assert torch.equal(batches[0]["observation"], batches[1]["observation"])
    assert torch.equal(batches[0]["next", "reward"], batches[1]["next", "reward"])


def test_each_member_steps_its_own_env_as_a_collector_of_its_own_would():
    def zero(obs):  # deterministic actions: the envs' own seeds decide everything
        return np.zeros((len(obs), 1), np.float32), {}

    population = pendulum_collector(max_steps=12, members=2)
    population.reset([5, 6])
    together = population.collect(30, zero)
    assert together.batch_size == (2, 30)
    for m, seed in enumerate([5, 6]):
        alone = pendulum_collector(max_steps=12)
        alone.reset([seed])
        assert torch.equal(alone.collect(30, zero)[0]["observation"], together[m]["observation"])
    assert not torch.equal(together[0]["observation"], together[1]["observation"])


def test_the_observation_normalizer_matches_its_float64_statistics():
    from ail.normalization import ObservationNormalizer

    normalizer = ObservationNormalizer(3)
    data = torch.randn(500, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.1]) + 5
    normalizer.update(data[None])
    expected = ((data - data.mean(0)) / data.var(0, unbiased=False).add(1e-8).sqrt()).clamp(-10, 10)
    assert torch.allclose(normalizer(data.float()[None])[0], expected.float(), atol=1e-4)
    restored = ObservationNormalizer(3)
    restored.load_state_dict(normalizer.state_dict())
    assert torch.equal(restored(data.float()[None]), normalizer(data.float()[None]))


def test_until_done_stops_at_the_end_of_the_episode():
    collector = pendulum_collector(max_steps=12)
    collector.reset([0])
    episode = collector.collect(100, random_policy(collector.envs[0].action_space), True)[0]
    assert episode.batch_size == (12,)
    assert episode["next", "done"][-1, 0] and not episode["next", "done"][:-1].any()


def bipedalwalker():
    return make_resumable_env(EnvConfig(name="bipedalwalker", id="BipedalWalker-v3",
                                        max_episode_steps=1600))  # fmt: skip


def test_a_box2d_env_replayed_from_its_log_goes_on_as_the_saved_one_does():
    """Box2D's state cannot be saved, and its world carries state across resets: a fresh env
    given the logged resets and actions (an episode ended, another begun) then steps exactly
    as the env it was logged from."""
    actions = np.random.default_rng(0).uniform(-1, 1, (900, 4)).astype(np.float32)
    saved = bipedalwalker()
    assert isinstance(saved, ActionLog)
    saved.reset(seed=3)
    ends = 0
    for action in actions[:600]:
        _, _, terminated, truncated, _ = saved.step(action)
        if terminated or truncated:
            ends += 1
            saved.reset()
    assert ends > 0  # random actions fall within 600 steps: the log spans a reset
    state = env_state(saved)
    resumed = bipedalwalker()
    load_env_state(resumed, state)
    for action in actions[600:]:
        expected, got = saved.step(action), resumed.step(action)
        assert np.array_equal(expected[0], got[0]) and expected[1:4] == got[1:4]
        if expected[2] or expected[3]:
            assert np.array_equal(saved.reset()[0], resumed.reset()[0])


def test_a_replay_that_does_not_reach_the_saved_observation_fails_in_one_line():
    saved = bipedalwalker()
    saved.reset(seed=1)
    for action in np.zeros((50, 4), np.float32):
        saved.step(action)
    state = env_state(saved)
    state["replay"]["obs"] = state["replay"]["obs"] + 1e-3  # another build's trajectory
    with pytest.raises(ReplayMismatch, match=r"re-playing BipedalWalker-v3's 50 logged steps "
                       r"ends 0.001 away from the saved observation"):  # fmt: skip
        load_env_state(bipedalwalker(), state)


def test_a_mujoco_env_restored_from_its_saved_state_goes_on_as_the_saved_one_does():
    """MuJoCo's physics is saved as it is (no log): a fresh env loaded with it steps exactly
    as the saved one, through the time limit's truncation and the next reset's draw."""

    def hopper():
        return make_resumable_env(EnvConfig(name="hopper", id="Hopper-v5", max_episode_steps=40))

    actions = np.random.default_rng(0).uniform(-1, 1, (80, 3)).astype(np.float32) * 0.1
    saved = hopper()
    assert not isinstance(saved, ActionLog)
    saved.reset(seed=3)
    for action in actions[:20]:
        saved.step(action)
    state = env_state(saved)
    assert "replay" not in state
    resumed = hopper()
    load_env_state(resumed, state)
    truncated_once = False
    for action in actions[20:]:
        expected, got = saved.step(action), resumed.step(action)
        assert np.array_equal(expected[0], got[0]) and expected[1:4] == got[1:4]
        if expected[2] or expected[3]:
            truncated_once |= expected[3]
            assert np.array_equal(saved.reset()[0], resumed.reset()[0])
    assert truncated_once  # small actions: the 40-step limit ends the episode, not a fall

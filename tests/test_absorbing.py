"""Absorbing states (`absorbing=true`, DAC): where they exist, how each learner bootstraps from
them, and that they remove the penalty bias of a negative reward on a toy task."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from ail import demonstrations
from ail import members as members_
from ail.absorbing import IndicatorObservation, absorbing_sample, absorbing_state
from ail.config import ConfigError, PPOConfig, TD3Config
from ail.discriminator import Discriminator
from ail.normalization import ObservationNormalizer
from ail.ppo import PPO
from ail.rewards import DiscriminatorReward, negative_log
from ail.td3 import TD3, q_values
from ail.train import train
from tests.conftest import HOPPER_ACT, HOPPER_OBS, checkpointed_overrides, make_cfg, small_td3
from tests.test_resume import kill_after_first_checkpoint, metrics_without_wall_clock

CPU = torch.device("cpu")
SPACE = gym.spaces.Box(-1.0, 1.0, (HOPPER_ACT,), np.float32)
WIDTH = HOPPER_OBS + 1  # the networks' inputs: features and the indicator
# Two hand-made episodes: 5 steps ending in a termination, then 4 cut by the time limit.
LENGTHS, TERMINATED = (5, 4), (True, False)


def hand_made_episodes():
    """The two episodes' transitions, as the envs return them (the indicator at 0)."""
    rng = np.random.default_rng(0)
    steps = sum(LENGTHS)
    obs = rng.normal(size=(steps, HOPPER_OBS)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(steps, HOPPER_ACT)).astype(np.float32)
    terminated, truncated = np.zeros(steps, bool), np.zeros(steps, bool)
    terminated[LENGTHS[0] - 1], truncated[steps - 1] = True, True
    return obs, actions, terminated, truncated


def save_hand_made(root):
    obs, actions, terminated, truncated = hand_made_episodes()
    arrays = {
        "observations": obs,
        "actions": actions,
        "next_observations": np.roll(obs, -1, 0),
        "rewards": np.zeros(len(obs), np.float32),
        "terminated": terminated,
        "truncated": truncated,
        "episode_lengths": np.array(LENGTHS, np.int64),
    }
    meta = {
        "env_id": "Hopper-v5",
        "env_name": "hopper",
        "obs_dim": HOPPER_OBS,
        "action_dim": HOPPER_ACT,
        "expert_return_mean": 1.0,
        "random_return_mean": 0.0,
    }
    demonstrations.save(root / "hopper", arrays, meta)


def rollout(members=1) -> TensorDict:
    """The hand-made episodes as a collected batch [members, steps] (indicator column 0)."""
    obs, actions, terminated, truncated = hand_made_episodes()
    with_indicator = np.pad(obs, ((0, 0), (0, 1)))
    column = lambda a: torch.from_numpy(a)[None, :, None].expand(members, -1, -1).clone()  # noqa: E731
    tile = lambda a: torch.from_numpy(a)[None].expand(members, -1, -1).clone()  # noqa: E731
    return TensorDict(
        {
            "observation": tile(with_indicator),
            "action": tile(actions),
            "preactivation": tile(actions),
            "next": {
                "observation": tile(np.roll(with_indicator, -1, 0)),
                "reward": column(np.zeros(len(obs), np.float32)),
                "terminated": column(terminated),
                "truncated": column(truncated),
                "done": column(terminated | truncated),
            },
        },
        batch_size=[members, len(obs)],
    )


def absorbing_ppo(cfg: PPOConfig) -> PPO:
    """A PPO learner of one member on observations with the absorbing indicator."""
    normalizer = ObservationNormalizer(HOPPER_OBS, absorbing=True)
    return PPO(cfg, WIDTH, SPACE, normalizer, 1000, CPU, absorbing=True)


def rows_of(obs: torch.Tensor, act: torch.Tensor) -> list[tuple]:
    return sorted(tuple(np.round(row, 5)) for row in torch.cat([obs, act], -1).numpy())


def test_only_a_terminated_episode_gains_an_absorbing_sample_and_only_it_has_the_indicator(
    tmp_path,
):
    save_hand_made(tmp_path)
    args = ("hopper", "Hopper-v5", HOPPER_OBS, HOPPER_ACT, 2, 1, tmp_path, "first")
    plain = demonstrations.load(*args)
    data = demonstrations.load(*args, absorbing=True)
    assert len(plain) == sum(LENGTHS) and len(data) == sum(LENGTHS) + 1
    indicator = data.observations[:, -1]
    # the absorbing sample follows the terminated episode's last step, and only it is s_a
    assert indicator.tolist() == [0.0] * 5 + [1.0] + [0.0] * 4
    assert torch.equal(data.observations[5], absorbing_state(WIDTH))
    assert torch.equal(data.actions[5], torch.zeros(HOPPER_ACT))
    real = torch.cat([data.observations[:5], data.observations[6:]])
    assert torch.equal(real[:, :-1], plain.observations)
    # subsampled like any transition: every 2nd of each episode from an offset below 2, s_a
    # being the terminated episode's step 5 (its rows 0-5 in `data`, the other's 6-9)
    where = {tuple(row): i for i, row in enumerate(data.observations.tolist())}
    absorbing_kept = set()
    for seed in range(8):  # offsets drawn from the seed: both offsets of each episode occur
        subsampled = demonstrations.load(*args[:5], 2, tmp_path, "first", seed, absorbing=True)
        kept = [where[tuple(row)] for row in subsampled.observations.tolist()]
        first = [i for i in kept if i < 6]
        assert first in ([0, 2, 4], [1, 3, 5]) and [i for i in kept if i >= 6] in ([6, 8], [7, 9])
        assert subsampled.observations[:, -1].sum().item() == (5 in first)
        absorbing_kept.add(5 in first)
    assert absorbing_kept == {True, False}


def test_expert_and_policy_data_are_augmented_the_same_way(tmp_path):
    """The same two episodes as expert data and as PPO's and TD3's policy data: one full pass
    over each holds the same samples, the one absorbing sample included."""
    save_hand_made(tmp_path)
    expert = demonstrations.load(
        "hopper", "Hopper-v5", HOPPER_OBS, HOPPER_ACT, 2, 1, tmp_path, "first", absorbing=True
    )
    ppo = absorbing_ppo(PPOConfig())
    ppo.add(rollout())
    ((obs, act),) = ppo.policy_batches(len(expert), 1)  # one pass, every row once
    assert rows_of(obs[0], act[0]) == rows_of(expert.observations, expert.actions)

    td3 = TD3(
        TD3Config(start_steps=1, buffer_size=100),
        WIDTH,
        SPACE,
        CPU,
        absorbing=True,
    )
    td3.add(rollout())
    assert td3.terminal_counts == [1]
    sample = td3.sample(4000)  # uniform over 9 stored rows and 1 s_a -> s_a row
    drawn = set(rows_of(sample["observation"][0], sample["action"][0]))
    assert drawn == set(rows_of(expert.observations, expert.actions))


def test_without_absorbing_states_the_discriminator_samples_are_drawn_as_before():
    """absorbing=false: PPO's discriminator minibatches are the passes over each member's
    rollout that `ail.members.randperm` gives (what the committed record ran with)."""
    ppo = PPO(
        PPOConfig(),
        HOPPER_OBS,
        SPACE,
        ObservationNormalizer(HOPPER_OBS, members=2),
        1000,
        CPU,
        members_.generators([3, 4]),
    )
    batch = rollout(members=2)
    batch["observation"] = batch["observation"][..., :-1] + torch.arange(2.0)[:, None, None]
    ppo.add(batch)
    reference_gens = [torch.Generator().set_state(g.get_state()) for g in ppo.generators]
    expected = []
    while len(expected) < 5:  # passes of 2 batches of 4 over 9 rows
        order = members_.randperm(reference_gens, 9)
        expected += [idx for idx in order.split(4, dim=1) if idx.shape[1] == 4][: 5 - len(expected)]
    for (obs, _), idx in zip(ppo.policy_batches(4, 5), expected, strict=True):
        assert torch.equal(obs, members_.gather_rows(batch["observation"], idx))


def test_td3_bootstraps_into_the_absorbing_state_and_trains_its_actor_as_dac_does():
    """DAC's TD3 (google-research dac/ddpg_td3.py) with its mask: 1 for a transition between
    real states, 0 for a terminal one (into s_a), -1 for s_a -> s_a. Its target is
    r + gamma * min Q'(s', a' * max(0, mask)), so the target action at s_a is zero, and its
    actor loss is -Q1(s, pi(s)) averaged over the rows with 1 - max(0, -mask) = 1, the rows
    whose state is not s_a."""
    cfg = TD3Config(start_steps=1, buffer_size=100, policy_noise=0.0)
    td3 = TD3(cfg, WIDTH, SPACE, CPU, absorbing=True)
    with torch.no_grad():  # a target actor far from the zero action at s_a
        td3.target_actor.biases[-1].fill_(2.0)
    td3.add(rollout())
    sample = td3.sample(512)
    obs, action = sample["observation"][0], sample["action"][0]
    next_obs = sample["next", "observation"][0]
    terminal_step = rollout()["observation"][0, LENGTHS[0] - 1]
    into = (obs == terminal_step).all(-1)
    looping = obs[:, -1] == 1
    assert into.any() and looping.any() and (~(into | looping)).any()
    s_a = absorbing_state(WIDTH)
    for rows in (into, looping):  # both lead to s_a, and neither is terminal
        assert (next_obs[rows] == s_a).all()
        assert not sample["next", "terminated"][0, rows].any()
    assert torch.equal(action[looping], torch.zeros(int(looping.sum()), HOPPER_ACT))

    mask = torch.where(looping, -1.0, torch.where(into, 0.0, 1.0))  # DAC's buffer's masks
    reward = torch.full((1, 512), -0.5)
    with torch.no_grad():
        target_action = td3.bounds.squash(td3.target_actor(next_obs[None]))[0]
        dac_action = target_action * mask.clamp_min(0)[:, None]
        next_q = q_values(td3.target_critic, next_obs[None], dac_action[None]).min(0).values
    dac_target = -0.5 + cfg.gamma * next_q
    torch.testing.assert_close(td3.td_target(sample, reward)[0], dac_target)
    q_zero = q_values(td3.target_critic, s_a.expand(1, 1, -1), torch.zeros(1, 1, HOPPER_ACT))
    q_policy = q_values(td3.target_critic, s_a.expand(1, 1, -1), target_action[None, :1])
    assert (q_zero.min(0).values - q_policy.min(0).values).abs().item() > 1e-4  # it matters

    with torch.no_grad():
        q1 = q_values(td3.critic, obs[None], td3.bounds.squash(td3.actor(obs[None])), slice(0, 1))
        weight = 1 - (-mask).clamp_min(0)
        dac_actor_loss = -(q1[0] * weight).sum() / weight.sum()
    torch.testing.assert_close(td3.actor_loss(obs[None])[0], dac_actor_loss)
    assert not torch.isclose(dac_actor_loss, -q1[0].mean())  # the s_a rows would change it


def test_each_td3_member_counts_the_terminals_its_buffer_holds_as_it_wraps():
    """Each member samples its own stored rows and one s_a -> s_a row per terminal it stores;
    once the buffer wraps, the terminals overwritten no longer count."""
    cfg = TD3Config(start_steps=1000, buffer_size=12)
    td3 = TD3(cfg, WIDTH, SPACE, CPU, members_.generators([0, 1]), absorbing=True)
    first = rollout(members=2)  # 9 steps; member 0 terminates at step 5, member 1 never
    first["next", "terminated"][1] = False
    td3.add(first)
    assert td3.terminal_counts == [1, 0]
    second = rollout(members=2)  # 9 more over the first's steps 1-6, member 0's terminal with them
    second["next", "terminated"][:] = False
    second["next", "terminated"][1, [2, 6]] = True
    td3.add(second)
    stored = td3.buffer.storage[: len(td3.buffer)]["next", "terminated"].squeeze(-1)
    assert len(td3.buffer) == 12 and stored.sum(0).tolist() == [0, 2]
    assert td3.terminal_counts == [0, 2]
    looping = td3.sample(7000)["observation"][..., -1] == 1  # the s_a -> s_a rows drawn
    assert not looping[0].any()
    assert looping[1].float().mean().item() == pytest.approx(2 / 14, abs=0.015)


def zero_value(ppo: PPO) -> PPO:
    """V = 0 everywhere (the value network's output layer zeroed), so value targets are returns."""
    with torch.no_grad():
        ppo.networks.weights[-1][1::2].zero_()
        ppo.networks.biases[-1][1::2].zero_()
    return ppo


def test_ppo_bootstraps_a_terminated_step_from_the_absorbing_value():
    cfg = PPOConfig(gae_lambda=1.0)
    ppo = zero_value(absorbing_ppo(cfg))
    batch = rollout()
    batch["next", "reward"] = torch.full_like(batch["next", "reward"], -1.0)
    r_a = torch.tensor(-3.0).view(1, 1, 1)
    _, target = ppo.advantages(batch, absorbing_reward=r_a)
    _, plain = ppo.advantages(batch)
    terminal = LENGTHS[0] - 1
    assert target[0, terminal, 0].item() == pytest.approx(-1.0 + cfg.gamma * -3.0 / (1 - cfg.gamma))
    assert plain[0, terminal, 0].item() == pytest.approx(-1.0)
    # truncation bootstraps from V(next obs) as without absorbing states; earlier steps discount
    assert target[0, -1, 0].item() == pytest.approx(-1.0)
    assert target[0, 0, 0].item() == pytest.approx(
        sum(-(cfg.gamma**k) for k in range(terminal)) + cfg.gamma**terminal * target[0, terminal, 0]
    )


def test_absorbing_states_remove_the_penalty_bias_of_a_negative_reward_on_a_toy_task():
    """A toy episodic task: at each step the policy may end the episode. The expert never ends
    it (its episodes reach the time limit); the policy's data hold episodes that end at once.
    Under R4 = log D every step pays a negative reward, so without absorbing states ending at
    once has the higher return (the penalty bias). With them, a discriminator trained on both
    sides learns that s_a is the policy's, r(s_a) << 0, and ending stops paying."""
    torch.manual_seed(0)
    horizon, gamma = 20, 0.99
    states = torch.randn(400, 1, HOPPER_OBS)  # the same state distribution on both sides
    real = torch.cat([states, torch.zeros(400, 1, 1)], -1)
    expert_obs, expert_act = real[:200, 0], torch.zeros(200, HOPPER_ACT)
    policy = zero_value(absorbing_ppo(PPOConfig(gae_lambda=1.0, gamma=gamma)))
    # the policy's data: episodes that end after one step, and one that reaches the time limit
    ends = torch.zeros(1, 200, 1, dtype=torch.bool)
    ends[0, :180] = True
    cut = torch.zeros_like(ends)
    cut[0, -1] = True
    obs = real[200:, 0][None]
    policy.add(
        TensorDict(
            {
                "observation": obs,
                "action": torch.zeros(1, 200, HOPPER_ACT),
                "preactivation": torch.zeros(1, 200, HOPPER_ACT),
                "next": {
                    "observation": obs,
                    "reward": torch.zeros(1, 200, 1),
                    "terminated": ends,
                    "truncated": cut,
                    "done": ends | cut,
                },
            },
            batch_size=[1, 200],
        )
    )
    discriminator = Discriminator(WIDTH, HOPPER_ACT, None, "gan", (32, 32), lr=1e-3)
    expert_batches = (
        (expert_obs[None, idx], expert_act[None, idx])
        for _ in range(300)
        for idx in [torch.randint(200, (64,))]
    )
    discriminator.update(policy.policy_batches(64, 300), expert_batches)
    reward_fn = DiscriminatorReward([negative_log], discriminator, None)
    r_a = reward_fn(absorbing_sample(WIDTH, HOPPER_ACT, 1)).reshape(1, 1, 1)
    r_real = reward_fn(
        TensorDict(
            {"observation": real[:50, 0][None], "action": torch.zeros(1, 50, HOPPER_ACT)}, [1, 50]
        )
    ).mean()
    assert r_a < r_real  # the discriminator knows the absorbing state for the policy's

    # Two episodes with the learned rewards: end at the first step, or go on to the time limit.
    episodes = torch.zeros(1, 1 + horizon, 1, dtype=torch.bool)
    ended, limit = episodes.clone(), episodes.clone()
    ended[0, 0], limit[0, -1] = True, True
    toy = TensorDict(
        {
            "observation": real[: 1 + horizon, 0][None],
            "next": {
                "observation": real[: 1 + horizon, 0][None],
                "reward": r_real.expand(1, 1 + horizon, 1),
                "terminated": ended,
                "done": ended | limit,
            },
        },
        batch_size=[1, 1 + horizon],
    )
    _, without = policy.advantages(toy)
    _, with_absorbing = policy.advantages(toy, absorbing_reward=r_a)
    end_now, go_on = 0, 1  # the returns from each episode's first step
    assert without[0, end_now] > without[0, go_on]  # ending early pays: the penalty bias
    assert with_absorbing[0, end_now] < with_absorbing[0, go_on]  # and no longer does


def test_absorbing_states_need_a_discriminator_reward(tmp_path):
    with pytest.raises(ConfigError, match=r"absorbing=true .* reward=env"):
        train(make_cfg(["reward=env", "absorbing=true"], output_dir=tmp_path))
    assert not any(tmp_path.iterdir())


def test_the_indicator_is_zero_on_every_real_observation_and_normalization_skips_it():
    env = IndicatorObservation(gym.make("Hopper-v5"))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (WIDTH,) and obs[-1] == 0.0
    assert env.observation_space.shape == (WIDTH,)
    normalizer = ObservationNormalizer(HOPPER_OBS, absorbing=True)
    normalizer.update(torch.randn(1, 100, WIDTH) * 3 + 1)
    assert normalizer.mean.shape == (1, HOPPER_OBS)
    s_a = absorbing_state(WIDTH).view(1, 1, -1)
    assert torch.equal(normalizer(s_a), s_a)  # the absorbing state maps to itself
    real = torch.cat([torch.randn(1, 4, HOPPER_OBS), torch.zeros(1, 4, 1)], -1)
    std = (normalizer.var + normalizer.eps).sqrt().float()
    expected = ((real[..., :-1] - normalizer.mean.float()) / std).clamp(-10, 10)
    torch.testing.assert_close(normalizer(real), torch.cat([expected, real[..., -1:]], -1))
    numpy_forward = normalizer.numpy_forward()
    np.testing.assert_allclose(
        numpy_forward(real[:, 0].numpy()), normalizer(real)[:, 0].numpy(), rtol=1e-6, atol=1e-6
    )


ALGOS = [
    ["algo=gail_ppo", "rl.rollout_steps=256", "rl.minibatches=4"],
    ["algo=wgail_ppo", "rl.rollout_steps=256", "rl.minibatches=4"],
    [*small_td3(), "checkpoint.interval=2000"],
    pytest.param(  # the TD3 absorbing path is gail_td3's; only the discriminator differs
        [*small_td3("wgail_td3"), "checkpoint.interval=2000"],
        marks=pytest.mark.slow,
    ),
]


@pytest.mark.parametrize("algo_args", ALGOS, ids=["gail_ppo", "wgail_ppo", "gail_td3", "wgail_td3"])
def test_an_absorbing_run_checkpoints_and_resumes_to_identical_metrics(tmp_path, algo_args):
    """Each algorithm with absorbing states, on expert data whose first episode terminates."""
    save_hand_made(tmp_path / "experts")
    args = checkpointed_overrides(
        tmp_path / "experts",
        "experts=2",
        "demonstrations.subsample=1",
        "demonstrations.selection=first",
        "discriminator.batch_size=8",
        "discriminator.start_steps=0",
        "total_steps=3072",
        "absorbing=true",
        *algo_args,
    )
    whole = train(make_cfg(args, output_dir=tmp_path / "whole"))
    assert OmegaConf.load(tmp_path / "whole" / "config.yaml").absorbing is True
    with open(tmp_path / "whole" / "metrics.csv") as f:
        header, *rows = f.read().splitlines()
    column = header.split(",").index("reward/absorbing_shaped")
    logged = [row.split(",")[column] for row in rows]
    assert len(logged) == 3072 // 512  # every evaluation's row
    assert all(value and math.isfinite(float(value)) for value in logged)
    kill_after_first_checkpoint(args, tmp_path / "killed")
    resumed = train(make_cfg(args, output_dir=tmp_path / "killed"))
    assert resumed["steps"] == whole["steps"] == 3072
    assert metrics_without_wall_clock(tmp_path / "killed") == metrics_without_wall_clock(
        tmp_path / "whole"
    )

"""Bootstrapping at episode ends, for both generators: a time-limit truncation bootstraps from
the next state's value, a true termination does not."""

import copy
import math

import numpy as np
import pytest
import torch
from gymnasium.spaces import Box
from omegaconf import OmegaConf
from tensordict import TensorDict

from ail import formats
from ail.config import PPOConfig, TD3Config
from ail.members import generators, stack_member_states
from ail.networks import StackedMLP, matmul_precision
from ail.normalization import ObservationNormalizer
from ail.ppo import PPO
from ail.td3 import TD3, q_values

OBS, ACT = 3, 2
SPACE = Box(-1.0, 1.0, shape=(ACT,))


def transitions(terminated, truncated, reward=0.0):
    n = len(terminated)
    term = torch.tensor(terminated).reshape(n, 1)
    trunc = torch.tensor(truncated).reshape(n, 1)
    return TensorDict(
        {
            "observation": torch.randn(n, OBS),
            "action": torch.rand(n, ACT) * 2 - 1,
            "next": {
                "observation": torch.randn(n, OBS),
                "reward": torch.full((n, 1), reward),
                "terminated": term,
                "truncated": trunc,
                "done": term | trunc,
            },
        },
        [n],
    )


def explore(ppo, obs: torch.Tensor):
    """The behaviour policy's actions and extras for one member's observations [1, n, obs],
    one at a time as the collector steps it."""
    policy = ppo.acting_policy(explore=True)
    actions, extras = zip(*(policy(o[None]) for o in obs[0].numpy()), strict=True)
    preactivation = np.stack([e["preactivation"][0] for e in extras])[None]
    actions = np.stack([a[0] for a in actions])[None]
    return torch.from_numpy(actions), {"preactivation": torch.from_numpy(preactivation)}


@pytest.fixture
def ppo():
    cfg = OmegaConf.structured(PPOConfig(gamma=0.9, gae_lambda=1.0))
    return PPO(cfg, OBS, SPACE, ObservationNormalizer(OBS), 10_000, torch.device("cpu"))


def test_ppo_truncation_bootstraps_and_termination_does_not(ppo):
    from ail.ppo import VALUE

    with torch.no_grad():  # V(s) = 2 everywhere
        for weight, bias in zip(ppo.networks.weights, ppo.networks.biases, strict=True):
            weight[VALUE].zero_()
            bias[VALUE].zero_()
        ppo.networks.biases[-1][VALUE].fill_(2.0)
    batch = transitions(terminated=[False, True, False], truncated=[False, False, True])
    advantage, value_target = ppo.advantages(batch.unsqueeze(0))
    assert advantage.shape == value_target.shape == (1, 3, 1)
    assert torch.allclose(value_target, advantage + 2.0)
    advantage = advantage.reshape(-1)
    # step 0 -> continues: 0 + 0.9 * (advantage chain) ; step 1 terminates: 0 - 2
    assert advantage[1] == pytest.approx(-2.0)
    # step 2 is truncated: r + gamma * V(next) - V(s) = 0 + 0.9 * 2 - 2
    assert advantage[2] == pytest.approx(0.9 * 2 - 2)
    # the trace is cut at done: step 0 sees only step 1's termination
    assert advantage[0] == pytest.approx(0.9 * 2 - 2 + 0.9 * -2.0)


def test_ppo_update_relabels_rewards(ppo):
    batch = transitions([False] * 63 + [True], [False] * 64).unsqueeze(0)
    _, extras = explore(ppo, batch["observation"])  # the behaviour policy's sample
    batch.update(extras)
    ppo.add(batch)
    seen, advantages = [], ppo.advantages  # the rewards GAE reads: the relabelled ones

    def recording(batch, *rest):
        seen.append(batch["next", "reward"].clone())
        return advantages(batch, *rest)

    ppo.advantages = recording
    ppo.update(lambda td: torch.full_like(td["next", "reward"], 7.0), steps_done=64)
    assert len(seen) == 1 and torch.all(seen[0] == 7.0)


@pytest.mark.parametrize(
    "lr_horizon, expected", [(None, 1 - 640 / 1000), (10_000, 1 - 640 / 10_000)]
)
def test_ppo_learning_rate_decays_over_the_budget_or_lr_horizon(lr_horizon, expected):
    """Kostrikov's schedule: the rate of an update is lr * (1 - steps before it / horizon)."""
    cfg = OmegaConf.structured(PPOConfig(rollout_steps=64, minibatches=2, epochs=1,
                                         lr_horizon=lr_horizon))  # fmt: skip
    ppo = PPO(cfg, OBS, SPACE, ObservationNormalizer(OBS), 1000, torch.device("cpu"))
    batch = transitions([False] * 64, [False] * 64).unsqueeze(0)
    batch.update(explore(ppo, batch["observation"])[1])
    ppo.add(batch)
    ppo.update(lambda td: td["next", "reward"], steps_done=704)  # 640 steps before this rollout
    (group,) = ppo.optimizer.param_groups
    assert group["lr"] == pytest.approx(cfg.lr * expected)


@pytest.fixture
def td3():
    cfg = OmegaConf.structured(TD3Config(gamma=0.9, start_steps=0, batch_size=4))
    return TD3(cfg, OBS, SPACE, torch.device("cpu"))


def test_td3_truncation_bootstraps_and_termination_does_not(td3):
    # Pin the target critics to Q' = 5 everywhere: the target is r + gamma * (1 - terminated) * 5.
    for weight, bias in zip(td3.target_critic.weights, td3.target_critic.biases, strict=True):
        torch.nn.init.zeros_(weight)
        torch.nn.init.zeros_(bias)
    torch.nn.init.constant_(td3.target_critic.biases[-1], 5.0)
    batch = transitions(terminated=[True, False, False], truncated=[False, True, False], reward=1.0)
    target = td3.td_target(batch.unsqueeze(0), batch["next", "reward"][None])
    assert target[0].tolist() == pytest.approx([1.0, 1.0 + 0.9 * 5, 1.0 + 0.9 * 5])


def test_stacked_members_are_independent_networks_evaluated_together():
    from ail.networks import StackedMLP

    net = StackedMLP([OBS, 8, 8, 1], 2, "relu")
    x = torch.randn(5, OBS)
    both = net(x)
    assert both.shape == (2, 5, 1)
    assert not torch.allclose(both[0], both[1]), "members start from different weights"
    first = x
    for i, (weight, bias) in enumerate(zip(net.weights, net.biases, strict=True)):
        first = first @ weight[0] + bias[0]
        first = first.relu() if i < len(net.weights) - 1 else first
    assert torch.allclose(net(x, rows=slice(0, 1))[0], first, atol=1e-6)
    assert torch.allclose(both[0], first, atol=1e-6)


def test_stacked_orthogonal_init_gives_each_member_its_output_gain():
    from ail.networks import StackedMLP

    net = StackedMLP([OBS, 16, 16, ACT], 2, "tanh").orthogonal_(2.0, last_gains=[0.01, 1.0])
    hidden = net.weights[1][0]  # square: gain * an orthogonal matrix
    assert torch.allclose(hidden.T @ hidden, 4.0 * torch.eye(16), atol=1e-4)
    for member, gain in enumerate([0.01, 1.0]):
        column_norms = net.weights[-1][member].norm(dim=0)
        assert torch.allclose(column_norms, torch.full((ACT,), gain), atol=1e-5)
    assert all(torch.all(b == 0) for b in net.biases)


def test_td3_relabels_each_minibatch_at_update_time(td3):
    td3.add(transitions([False] * 16, [False] * 16, reward=-1.0).unsqueeze(0))
    seen = []

    def reward_fn(td):
        seen.append(td["next", "reward"].clone())
        return torch.full_like(td["next", "reward"], 3.0)

    targets_from, td_target = [], td3.td_target

    def recorded_td_target(sample, reward):
        targets_from.append(reward.clone())
        return td_target(sample, reward)

    td3.td_target = recorded_td_target
    (metrics,) = td3.update(reward_fn, steps_done=16)
    assert len(seen) == 16  # one update per env step
    assert all(torch.all(r == -1.0) for r in seen), "the buffer keeps the env reward"
    assert len(targets_from) == 16 and all(torch.all(r == 3.0) for r in targets_from)
    assert math.isfinite(metrics["rl/critic_loss"]) and math.isfinite(metrics["rl/actor_loss"])


@pytest.mark.parametrize("reward", [1.0, 5.0, -2.0])
def test_td3_learns_the_value_of_a_constant_reward_and_its_critic_loss_falls(reward):
    """Every transition paid `reward`, none terminal: the twin critics' Q on the data goes to
    reward / (1 - gamma), sign and scale, and the critic's loss falls by orders of
    magnitude (fast settings: a high rate and target rate, gamma 0.5)."""
    torch.manual_seed(0)
    cfg = OmegaConf.structured(TD3Config(gamma=0.5, start_steps=0, batch_size=32, lr=1e-2,
                                         tau=0.1, hidden_sizes=[32, 32]))  # fmt: skip
    td3 = TD3(cfg, OBS, SPACE, torch.device("cpu"))
    data = transitions([False] * 64, [False] * 64, reward=reward).unsqueeze(0)
    td3.add(data)
    losses = []
    for _ in range(10):
        td3.updates_owed = 40
        (metrics,) = td3.update(lambda sample: sample["next", "reward"], steps_done=0)
        losses.append(metrics["rl/critic_loss"])
    with torch.no_grad():
        q = q_values(td3.critic, data["observation"], data["action"])
    assert q.mean().item() == pytest.approx(reward / (1 - cfg.gamma), rel=0.1)
    assert losses[-1] < losses[0] / 20


def test_changing_the_discriminator_changes_the_relabelled_rewards(td3):
    from ail.discriminator import Discriminator
    from ail.rewards import SHAPES, DiscriminatorReward

    normalizer = ObservationNormalizer(OBS)
    discriminator = Discriminator(OBS, ACT, normalizer, "gan")
    reward_fn = DiscriminatorReward([SHAPES["positive_log"]], discriminator, scaler=None)
    td3.add(transitions([False] * 32, [False] * 32).unsqueeze(0))
    sample = td3.sample(4)
    before = reward_fn(sample)
    expert = [(torch.randn(1, 16, OBS) + 2, torch.zeros(1, 16, ACT)) for _ in range(20)]
    discriminator.update(td3.policy_batches(16, 20), expert)
    after = reward_fn(sample)
    assert before.shape == after.shape == (1, 4, 1)
    assert not torch.allclose(before, after)


def test_ppo_log_prob_is_the_tanh_normal_density_of_the_squashed_action():
    from torchrl.modules import TanhNormal

    space = Box(low=-2.0, high=0.5, shape=(ACT,))
    cfg = OmegaConf.structured(PPOConfig())
    ppo = PPO(cfg, OBS, space, ObservationNormalizer(OBS), 10_000, torch.device("cpu"))
    with torch.no_grad():
        ppo.log_std.copy_(torch.tensor([[[-0.5, 0.3]]]))
    obs = torch.randn(1, 64, OBS)
    action, extras = explore(ppo, obs)
    assert action.shape == (1, 64, ACT) and extras["preactivation"].shape == (1, 64, ACT)
    assert torch.all(action >= -2.0) and torch.all(action <= 0.5)
    with torch.no_grad():
        loc = ppo.loc(obs)
        log_prob = ppo.log_prob(loc, extras["preactivation"])
        reference = TanhNormal(loc, ppo.log_std.exp().expand_as(loc), low=-2.0, high=0.5)
        expected = reference.log_prob(action)
    assert log_prob.shape == (1, 64)
    assert torch.allclose(log_prob, expected, atol=1e-3)
    act = ppo.acting_policy(explore=False)
    deterministic = torch.from_numpy(np.stack([act(o[None])[0][0] for o in obs[0].numpy()]))[None]
    assert torch.allclose(deterministic, ppo.bounds.squash(loc), atol=1e-6)


def test_ppo_ratio_of_the_kept_gaussian_log_probabilities_is_the_squashed_density_ratio(ppo):
    batch = transitions([False] * 8, [False] * 8).unsqueeze(0)
    _, extras = explore(ppo, batch["observation"])
    batch.update(extras)
    ppo.add(batch)
    obs, preactivation = batch["observation"], extras["preactivation"]
    with torch.no_grad():
        old = ppo.log_prob(ppo.loc(obs), preactivation)  # of the squashed action
        ppo.networks.weights[0].add_(0.3 * torch.randn_like(ppo.networks.weights[0]))
        ppo.log_std.add_(0.2)
        new_loc = ppo.loc(obs)
        expected = (ppo.log_prob(new_loc, preactivation) - old).exp()
        ratio = (ppo.gaussian_log_prob(new_loc, preactivation) - batch["gaussian_log_prob"]).exp()
    assert not torch.allclose(expected, torch.ones(1, 8)), "the policy changed"
    assert torch.allclose(ratio, expected, rtol=1e-4)


def test_stacked_forward_uses_its_own_parameters_after_copies_moves_and_assigning_loads():
    from copy import deepcopy

    from ail.networks import StackedMLP

    net = StackedMLP([OBS, 8, ACT], 2, "relu")
    x = torch.randn(4, OBS)
    before = net(x).detach()
    target = deepcopy(net)  # as TD3's target critic
    with torch.no_grad():
        target.biases[-1].add_(1.0)
    assert torch.allclose(target(x), before + 1.0, atol=1e-6)
    assert torch.equal(net(x).detach(), before), "the copy has parameters of its own"
    assert net.to(torch.float64)(x.double()).dtype == torch.float64
    other = StackedMLP([OBS, 8, ACT], 2, "relu")
    net.load_state_dict(other.state_dict(), assign=True)  # float32 parameters again
    assert torch.allclose(net(x), other(x), atol=1e-6)


def test_numpy_members_match_the_torch_forward_and_follow_optimizer_steps():
    from ail.networks import StackedMLP

    x = torch.randn(3, 4, OBS)  # each of 3 members on its own inputs
    for activation in ("tanh", "relu"):
        net = StackedMLP([OBS, 8, 8, ACT], 3, activation)
        odd = net.numpy_members(slice(1, None, 2))  # member 1 alone, as PPO picks its policies
        every = net.numpy_members(slice(None))
        optimizer = torch.optim.Adam(net.parameters(), lr=0.1, fused=True)
        before = odd(x[1:2, 0].numpy()).copy()
        net(x).square().sum().backward()
        optimizer.step()  # in place: the numpy views see it
        expected = net(x).detach().numpy()
        for row in range(4):
            assert np.allclose(every(x[:, row].numpy()), expected[:, row], atol=1e-6)
        assert np.allclose(odd(x[1:2, 0].numpy()), expected[1:2, 0], atol=1e-6)
        assert not np.allclose(before, odd(x[1:2, 0].numpy()))
    with pytest.raises(ValueError, match="activation must be one of"):
        StackedMLP([OBS, 1], 1, "gelu")


def test_numpy_normalizer_matches_the_torch_one_and_follows_its_updates():
    normalizer = ObservationNormalizer(OBS, clip=2.0)
    numpy_forward = normalizer.numpy_forward()
    normalizer.update(torch.randn(1, 100, OBS) * 3 + 1)
    obs = torch.randn(1, 8, OBS) * 5
    expected = normalizer(obs).numpy()
    assert np.abs(expected).max() == pytest.approx(2.0), "some values are clipped"
    assert np.allclose(
        np.stack([numpy_forward(o[None])[0] for o in obs[0].numpy()])[None], expected, atol=1e-6
    )


def test_bf16_runs_the_hidden_matmuls_in_bf16_and_keeps_the_outputs_fp32():
    net = StackedMLP([OBS, 64, 1], 2, "relu")
    with torch.no_grad():
        net.biases[-1].fill_(300.0)  # a Q-value's size, where bf16 resolves only about 2
    x = torch.randn(32, OBS)
    exact = net(x)
    with matmul_precision("fp32"):
        assert torch.equal(net(x), exact)
    with matmul_precision("bf16"):
        low = net(x)
        low.sum().backward()
    assert low.dtype == torch.float32
    assert {p.grad.dtype for p in net.parameters()} == {torch.float32}
    error = (low - exact).abs().max()
    assert 0 < error < 0.01  # the hidden layer ran in bf16, the output layer in fp32
    assert exact.max() - exact.min() > 10 * error  # sub-unit differences between rows survive


def test_td3_update_under_bf16_keeps_fp32_state_and_the_fp32_losses():
    losses = {}
    for precision in ("fp32", "bf16"):
        torch.manual_seed(0)
        cfg = OmegaConf.structured(TD3Config(start_steps=0, batch_size=64))
        td3 = TD3(cfg, OBS, SPACE, torch.device("cpu"))
        td3.add(transitions([False] * 256, [False] * 256, reward=1.0).unsqueeze(0))
        with matmul_precision(precision):
            (metrics,) = td3.update(lambda sample: sample["next", "reward"], steps_done=256)
        state = [*td3.parameters(), *td3.target_params]
        for optimizer in (td3.actor_optimizer, td3.critic_optimizer):
            state += [v for s in optimizer.state.values() for v in s.values() if v.dim() > 0]
        assert {t.dtype for t in state} == {torch.float32}
        losses[precision] = metrics["rl/critic_loss"], metrics["rl/actor_loss"]
    assert losses["bf16"] != losses["fp32"]  # the critics' hidden matmuls did run in bf16
    assert losses["bf16"] == pytest.approx(losses["fp32"], rel=0.05)


def test_a_td3_actor_saved_before_populations_loads_and_trains_on_as_it_would():
    """Experts and checkpoints saved with a TorchRL `MLP` actor (`<layer>.weight` [out, in],
    Adam's moments per weight and bias) load into the stacked actor: the same actions, and the
    same weights after one more Adam step."""
    from torchrl.modules import MLP

    cfg = OmegaConf.structured(TD3Config(hidden_sizes=[8, 8]))
    old = MLP(OBS, ACT, num_cells=[8, 8], activation_class=torch.nn.ReLU)
    optimizer = torch.optim.Adam(old.parameters(), lr=cfg.lr, fused=True)
    obs = torch.randn(16, OBS)

    def step():
        optimizer.zero_grad()
        old(obs).square().sum().backward()
        optimizer.step()

    step()  # Adam's moments are not zero when saved
    saved = {
        "actor": {k: v.clone() for k, v in old.state_dict().items()},
        "optimizer": copy.deepcopy(optimizer.state_dict()),
    }
    step()  # the step to reproduce
    td3 = TD3(cfg, OBS, SPACE, torch.device("cpu"))
    state = td3.state_dict(with_data=False)
    state |= {"actor": saved["actor"], "target_actor": saved["actor"]}
    state["actor_optimizer"] = saved["optimizer"]
    old_before = MLP(OBS, ACT, num_cells=[8, 8], activation_class=torch.nn.ReLU)
    old_before.load_state_dict(saved["actor"])
    # alone, and as both members of a population (each member's layout converted, then stacked)
    for members in (1, 2):
        td3 = TD3(cfg, OBS, SPACE, torch.device("cpu"), generators(range(members)))
        converted = formats.stacked_learner_state(copy.deepcopy(state))  # Adam steps in place
        td3.load_state_dict(stack_member_states([converted] * members))
        for member in range(members):
            assert torch.allclose(td3.actor(obs)[member], old_before(obs), atol=1e-6)
        td3.actor_optimizer.zero_grad()
        td3.actor(obs).square().sum().backward()
        td3.actor_optimizer.step()
        for member in range(members):
            assert torch.allclose(td3.actor(obs)[member], old(obs), atol=1e-6), members

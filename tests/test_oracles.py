"""The hand-written PPO and TD3 losses against TorchRL's `ClipPPOLoss` and `TD3Loss` on the same
weights and batch: values and gradients equal to float tolerance.

Conventions converted here, each where it is used:
- TorchRL's "l2" distance is the squared error without the 1/2: our value loss is
  `value_coef * 0.5 * ...`, so TorchRL gets `critic_coeff = 0.5 * value_coef`.
- PPO's "action" for TorchRL is our pre-squash sample and its distribution the Gaussian: our
  ratio uses only that density, since the tanh's Jacobian at a stored sample cancels.
- TD3's noise is in action units: ours scales the config's fractions by the largest half-range,
  so TorchRL gets `td3.policy_noise` and `td3.noise_clip`; both draw it first, from one seed.
No conversion is needed for TD3's critic loss: TorchRL sums the squared errors over the two
critics and averages over the batch, as we do, and its TD(0) target bootstraps unless
("next", "terminated"), as ours.
"""

import numpy as np
import pytest
import torch
from gymnasium.spaces import Box
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, TD3Loss, ValueEstimators

from ail.config import PPOConfig, TD3Config
from ail.envs import ActionBounds
from ail.networks import StackedMLP
from ail.normalization import ObservationNormalizer
from ail.ppo import POLICY, PPO, VALUE, clip_ppo_loss_kwargs, scale_of
from ail.td3 import TD3

OBS, ACT, BATCH, HIDDEN = 5, 3, 64, [16, 16]
# Bounds with different centers and half-ranges, so the squash and the clamps are exercised.
SPACE = Box(np.array([-1.0, 0.0, -3.0], np.float32), np.array([1.0, 2.0, 1.0], np.float32))
HALF_RANGE = 2.0  # SPACE's largest (high - low) / 2
CPU = torch.device("cpu")


def assert_close(ours, theirs):
    torch.testing.assert_close(ours, theirs, rtol=1e-5, atol=1e-6)


def gradients(loss: torch.Tensor, params) -> list[torch.Tensor]:
    return list(torch.autograd.grad(loss, params, retain_graph=True, materialize_grads=True))


# --- PPO -----------------------------------------------------------------------------------


class GaussianHead(nn.Module):
    """The policy member's mean and the state-independent std, as TorchRL's actor reads them."""

    def __init__(self, ppo: PPO):
        super().__init__()
        self.networks, self.log_std = ppo.networks, ppo.log_std

    def forward(self, obs):
        loc = self.networks(obs)[POLICY]
        return loc, scale_of(self.log_std)[0].expand_as(loc)  # member 0 of a population of 1


class ValueHead(nn.Module):
    """The first output of the value member, [batch, 1]."""

    def __init__(self, ppo: PPO):
        super().__init__()
        self.networks = ppo.networks

    def forward(self, obs):
        return self.networks(obs)[VALUE, :, :1]


def clip_ppo_loss(ppo: PPO) -> ClipPPOLoss:
    """TorchRL's loss over the PPO's own parameters (not functional: no copies)."""
    cfg = ppo.cfg
    actor = ProbabilisticActor(
        TensorDictModule(GaussianHead(ppo), ["observation"], ["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )
    critic = TensorDictModule(ValueHead(ppo), ["observation"], ["state_value"])
    settings = {  # Kostrikov's PPO loss in TorchRL's terms, written out here, not taken from ail
        "clip_epsilon": cfg.clip_epsilon,
        "entropy_bonus": False,
        "critic_coeff": 0.5 * cfg.value_coef,  # TorchRL's "l2" has no 1/2
        "loss_critic_type": "l2",
        "clip_value": cfg.clip_value_loss,
    }
    assert clip_ppo_loss_kwargs(cfg) == settings  # what `make bench` compares with
    return ClipPPOLoss(actor, critic, **settings, normalize_advantage=False, functional=False)


@pytest.mark.parametrize("clip_value_loss", [True, False])
def test_ppo_losses_match_torchrl_clip_ppo_loss(clip_value_loss):
    torch.manual_seed(0)
    cfg = OmegaConf.structured(
        PPOConfig(hidden_sizes=HIDDEN, value_coef=0.7, clip_value_loss=clip_value_loss)
    )
    ppo = PPO(cfg, OBS, SPACE, ObservationNormalizer(OBS), 10_000, CPU)
    # One member's minibatch [1, BATCH, ...], already normalized, as `losses` takes them.
    obs = torch.randn(1, BATCH, OBS)
    with torch.no_grad():  # the behaviour policy's samples, then a policy change
        loc, old_value = ppo.forward(obs)
        preactivation = loc + scale_of(ppo.log_std) * torch.randn(1, BATCH, ACT)
        old_log_prob = ppo.gaussian_log_prob(loc, preactivation)
        for param in ppo.parameters():
            param.add_(0.05 * torch.randn_like(param))
        new_loc, new_value = ppo.forward(obs)
        new_log_prob = ppo.gaussian_log_prob(new_loc, preactivation)
        value_change = new_value - old_value
    advantage, target = torch.randn(1, BATCH), old_value + torch.randn(1, BATCH)
    # Some ratios and (with clipping) some values leave the clip range, some stay inside.
    ratio_clipped = ((new_log_prob - old_log_prob).exp() - 1).abs() > cfg.clip_epsilon
    assert 0 < ratio_clipped.float().mean() < 1
    value_clipped = value_change.abs() > cfg.clip_epsilon
    assert 0 < value_clipped.float().mean() < 1

    _, actor_loss, critic_loss, approx_kl = (
        x[0] for x in ppo.losses(obs, preactivation, old_log_prob, advantage, target, old_value)
    )
    loss = clip_ppo_loss(ppo)
    theirs = loss(
        TensorDict(
            {
                "observation": obs[0],
                "action": preactivation[0],
                loss.tensor_keys.sample_log_prob: old_log_prob[0],
                "advantage": advantage[0].unsqueeze(-1),
                "value_target": target[0].unsqueeze(-1),
                "state_value": old_value[0].unsqueeze(-1),  # the rollout's value, for clipping
            },
            [BATCH],
        )
    )
    assert_close(theirs["clip_fraction"], ratio_clipped.float().mean())
    if clip_value_loss:
        assert_close(theirs["value_clip_fraction"], value_clipped.float().mean())
    assert_close(actor_loss, theirs["loss_objective"])
    assert_close(critic_loss, theirs["loss_critic"])
    assert_close(approx_kl, theirs["kl_approx"])
    params = ppo.parameters()  # shared by both losses
    for ours, torchrl_loss in ((actor_loss, "loss_objective"), (critic_loss, "loss_critic")):
        for mine, its in zip(
            gradients(ours, params), gradients(theirs[torchrl_loss], params), strict=True
        ):
            assert_close(mine, its)


# --- TD3 -----------------------------------------------------------------------------------


class Squashed(nn.Module):
    """The actor's raw output mapped onto the bounds, as TorchRL's actor must output actions."""

    def __init__(self, net: nn.Module, bounds: ActionBounds):
        super().__init__()
        self.net, self.bounds = net, bounds

    def forward(self, obs):
        return self.bounds.squash(self.net(obs))


class QNetwork(nn.Module):
    """Q(obs, action) on cat(obs, action), one critic: TorchRL holds the two as stacked params."""

    def __init__(self):
        super().__init__()
        self.net = MLP(OBS + ACT, 1, num_cells=HIDDEN, activation_class=nn.ReLU)

    def forward(self, obs, action):
        return self.net(torch.cat([obs, action], -1))


def as_linears(weights, biases) -> dict:
    """Stacked per-layer weights [2, in, out] and biases [2, 1, out] (parameters or their
    gradients) under TorchRL's keys of the [2, ...] `QNetwork` params: nn.Linear is [out, in],
    and each linear is followed by a ReLU in the MLP's sequence."""
    linears = {}
    for layer, (weight, bias) in enumerate(zip(weights, biases, strict=True)):
        linears["module", "net", str(2 * layer), "weight"] = weight.transpose(1, 2)
        linears["module", "net", str(2 * layer), "bias"] = bias[:, 0]
    return linears


@torch.no_grad()
def copy_critics(stacked: StackedMLP, params) -> None:
    for key, value in as_linears(stacked.weights, stacked.biases).items():
        params.get(key).copy_(value)


@torch.no_grad()
def copy_actor(stacked: StackedMLP, params) -> None:
    """A one-member stacked actor into TorchRL's (unstacked) actor params."""
    for key, value in as_linears(stacked.weights, stacked.biases).items():
        params.get(key).copy_(value[0])


def actor_mlp() -> nn.Module:
    return MLP(OBS, ACT, num_cells=HIDDEN, activation_class=nn.ReLU)


def td3_loss(td3: TD3) -> TD3Loss:
    """TorchRL's loss on copies of the TD3's online and target weights."""
    actor = TensorDictModule(Squashed(actor_mlp(), td3.bounds), ["observation"], ["action"])
    qvalue = TensorDictModule(QNetwork(), ["observation", "action"], ["state_action_value"])
    loss = TD3Loss(
        actor,
        qvalue,
        bounds=(td3.bounds.low, td3.bounds.high),
        num_qvalue_nets=2,
        policy_noise=td3.cfg.policy_noise * HALF_RANGE,  # action units: TD3's fraction of the
        noise_clip=td3.cfg.noise_clip * HALF_RANGE,  # largest half-range, as Fujimoto's max_action
        loss_function="l2",
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=td3.cfg.gamma)
    copy_actor(td3.actor, loss.actor_network_params)
    copy_actor(td3.target_actor, loss.target_actor_network_params)
    copy_critics(td3.critic, loss.qvalue_network_params)
    copy_critics(td3.target_critic, loss.target_qvalue_network_params)
    return loss


@pytest.mark.filterwarnings("ignore:No target network updater")
def test_td3_losses_match_torchrl_td3_loss():
    torch.manual_seed(0)
    cfg = OmegaConf.structured(TD3Config(hidden_sizes=HIDDEN, gamma=0.9))
    td3 = TD3(cfg, OBS, SPACE, CPU)
    assert td3.policy_noise == cfg.policy_noise * HALF_RANGE > 0
    assert td3.noise_clip == cfg.noise_clip * HALF_RANGE
    with torch.no_grad():  # targets that differ from the online networks
        for param in td3.target_params:
            param.add_(0.1 * torch.randn_like(param))
    terminated = torch.arange(BATCH).reshape(-1, 1) % 4 == 0
    truncated = torch.arange(BATCH).reshape(-1, 1) % 4 == 1  # bootstraps, though done
    sample = TensorDict(
        {
            "observation": torch.randn(BATCH, OBS),
            "action": td3.bounds.uniform(BATCH),
            "next": {
                "observation": torch.randn(BATCH, OBS),
                "reward": torch.randn(BATCH, 1),
                "terminated": terminated,
                "done": terminated | truncated,
            },
        },
        [BATCH],
    )
    reward = sample["next", "reward"]
    loss = td3_loss(td3)

    seed = 1  # the same target-smoothing noise: ours from the member's generator, each first
    ours_sample, ours_reward = sample.unsqueeze(0), reward.unsqueeze(0)  # one member
    td3.generators[0].manual_seed(seed)
    target = td3.td_target(ours_sample, ours_reward)[0]
    td3.generators[0].manual_seed(seed)
    critic_loss = td3.critic_loss(ours_sample, ours_reward)[0]
    actor_loss = td3.actor_loss(ours_sample["observation"])[0]
    torch.manual_seed(seed)
    theirs = loss(sample.clone())

    assert_close(target, theirs["target_value"])
    assert_close(critic_loss, theirs["loss_qvalue"])
    assert_close(actor_loss, theirs["loss_actor"])
    # Gradients, ours converted to TorchRL's layout (its actor is one network, not a stack).
    for stacked, params, loss_pair, member in (
        (td3.critic, loss.qvalue_network_params, (critic_loss, theirs["loss_qvalue"]), None),
        (td3.actor, loss.actor_network_params, (actor_loss, theirs["loss_actor"]), 0),
    ):
        layers = len(stacked.weights)
        ours = gradients(loss_pair[0], [*stacked.weights, *stacked.biases])
        ours = as_linears(ours[:layers], ours[layers:])
        its = gradients(loss_pair[1], [params.get(k) for k in ours])
        for mine, theirs_grad in zip(ours.values(), its, strict=True):
            assert_close(mine if member is None else mine[member], theirs_grad)

import pytest
import torch

from ail.discriminator import Discriminator
from ail.normalization import ObservationNormalizer

OBS, ACT, B = 4, 2, 128


def batches(mean: float, count: int, seed: int):
    """One member's batches, [1, B, ...]."""
    g = torch.Generator().manual_seed(seed)
    for _ in range(count):
        yield (
            torch.randn(1, B, OBS, generator=g) + mean,
            (torch.rand(1, B, ACT, generator=g) * 2 - 1) * 0.5,
        )


def make(loss: str, **kwargs) -> Discriminator:
    torch.manual_seed(0)
    normalizer = ObservationNormalizer(OBS)
    normalizer.update(torch.cat([torch.randn(1, 512, OBS) + 1, torch.randn(1, 512, OBS) - 1], 1))
    return Discriminator(OBS, ACT, normalizer, loss, **kwargs)


def test_output_is_one_logit_per_pair():
    disc = make("gan")
    assert disc(torch.randn(1, 7, OBS), torch.randn(1, 7, ACT)).shape == (1, 7, 1)


def test_gan_learns_to_tell_expert_from_policy():
    disc = make("gan")
    (metrics,) = disc.update(batches(-1.0, 200, 1), batches(1.0, 200, 2))
    expert_obs, expert_act = next(batches(1.0, 1, 3))
    policy_obs, policy_act = next(batches(-1.0, 1, 4))
    with torch.no_grad():
        assert torch.sigmoid(disc(expert_obs, expert_act)).mean() > 0.7
        assert torch.sigmoid(disc(policy_obs, policy_act)).mean() < 0.3
    assert metrics["discriminator/d_expert"] > metrics["discriminator/d_policy"]


def test_wgan_critic_scores_expert_higher():
    disc = make("wgan")
    disc.update(batches(-1.0, 200, 1), batches(1.0, 200, 2))
    expert_obs, expert_act = next(batches(1.0, 1, 3))
    policy_obs, policy_act = next(batches(-1.0, 1, 4))
    with torch.no_grad():
        assert disc(expert_obs, expert_act).mean() > disc(policy_obs, policy_act).mean() + 1.0


@pytest.mark.parametrize("loss", ["gan", "wgan"])
def test_gradient_penalty_keeps_the_discriminator_near_1_lipschitz(loss):
    """Both losses take the penalty (GAIL's too, as Kostrikov's): trained on the same data
    without it, the mean input-gradient norm ends well above 2 (GAN 3.6, WGAN 11 here)."""

    def mean_gradient_norm(penalty: float) -> float:
        disc = make(loss, gradient_penalty=penalty)
        disc.update(batches(-1.0, 300, 1), batches(1.0, 300, 2))
        x = torch.randn(256, OBS + ACT, requires_grad=True)
        (grad,) = torch.autograd.grad(disc.net(x).sum(), x)
        return grad.norm(dim=-1).mean().item()

    assert mean_gradient_norm(10.0) < 2.0 < mean_gradient_norm(0.0)


def test_unknown_loss_is_rejected():
    with pytest.raises(ValueError, match=r"loss must be one of \(?'gan', 'wgan'\)?, got 'lsgan'"):
        Discriminator(OBS, ACT, ObservationNormalizer(OBS), "lsgan")


def test_normalizer_is_shared_not_copied():
    normalizer = ObservationNormalizer(OBS)
    disc = Discriminator(OBS, ACT, normalizer, "gan")
    obs, act = torch.full((1, 1, OBS), 3.0), torch.zeros(1, 1, ACT)
    before = disc.inputs(obs, act)
    normalizer.update(torch.full((1, 10, OBS), 3.0))
    assert not torch.equal(before, disc.inputs(obs, act))
    assert "mean" not in " ".join(disc.state_dict())


def test_tanh_squashed_critic_loss_reads_tanh_of_the_output_and_the_reward_the_raw_output():
    torch.manual_seed(0)
    disc = Discriminator(OBS, ACT, None, "wgan", gradient_penalty=0.0, critic_squash="tanh")
    with torch.no_grad():
        disc.net.weights[-1].mul_(20)  # outputs well outside tanh's linear range
    policy, expert = list(batches(-1.0, 1, 1)), list(batches(1.0, 1, 2))
    with torch.no_grad():
        policy_x, expert_x = disc(*policy[0]), disc(*expert[0])
    assert policy_x.abs().max() > 2  # the shapes read x itself, unbounded
    expected = torch.tanh(policy_x).mean() - torch.tanh(expert_x).mean()
    (metrics,) = disc.update(iter(policy), iter(expert))
    assert metrics["discriminator/loss"] == pytest.approx(expected.item(), rel=1e-5)
    assert abs(expected - (policy_x.mean() - expert_x.mean())) > 0.1


def test_plain_critic_loss_is_the_mean_difference():
    torch.manual_seed(0)
    disc = Discriminator(OBS, ACT, None, "wgan", gradient_penalty=0.0)
    policy, expert = list(batches(-1.0, 1, 1)), list(batches(1.0, 1, 2))
    with torch.no_grad():
        expected = disc(*policy[0]).mean() - disc(*expert[0]).mean()
    (metrics,) = disc.update(iter(policy), iter(expert))
    assert metrics["discriminator/loss"] == pytest.approx(expected.item(), rel=1e-5)


def test_without_a_normalizer_the_discriminator_reads_raw_observations():
    disc = Discriminator(OBS, ACT, None, "gan")
    obs, act = torch.full((1, 1, OBS), 3.0), torch.ones(1, 1, ACT)
    assert torch.equal(disc.inputs(obs, act), torch.cat([obs, act], dim=-1))


def test_unknown_critic_squash_is_rejected():
    with pytest.raises(ValueError, match="critic_squash must be one of"):
        Discriminator(OBS, ACT, None, "wgan", critic_squash="sigmoid")


def test_members_learn_each_from_their_own_data_as_they_would_alone():
    from ail import members

    gens = members.generators([3, 4])
    population = Discriminator(OBS, ACT, None, "wgan", generators=gens)
    alone = [
        Discriminator(OBS, ACT, None, "wgan", generators=members.generators([s])) for s in (3, 4)
    ]
    data = {m: (list(batches(-m, 5, 10 + m)), list(batches(1.0 + m, 5, 20 + m))) for m in (0, 1)}

    def stacked(kind):
        return [tuple(torch.cat(t) for t in zip(*pair, strict=True)) for pair in zip(
            data[0][kind], data[1][kind], strict=True)]  # fmt: skip

    together = population.update(iter(stacked(0)), iter(stacked(1)))
    for m, disc in enumerate(alone):
        (metrics,) = disc.update(iter(data[m][0]), iter(data[m][1]))
        assert together[m] == pytest.approx(metrics, rel=1e-4)
        for stacked_weight, own in zip(population.net.weights, disc.net.weights, strict=True):
            assert torch.allclose(stacked_weight[m], own[0], atol=1e-5)
    assert together[0] != pytest.approx(together[1], rel=1e-2)

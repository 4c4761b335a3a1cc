import torch

from ail.normalization import ObservationNormalizer


def test_statistics_freeze_after_max_count_observations():
    frozen = ObservationNormalizer(3, max_count=100)
    reference = ObservationNormalizer(3)
    first = torch.randn(1, 64, 3)
    second = torch.randn(1, 64, 3) + 5
    for normalizer in (frozen, reference):
        normalizer.update(first)
    reference.update(second[:, :36])  # what the frozen one may still learn from
    frozen.update(second)
    frozen.update(torch.randn(1, 64, 3) - 5)  # after the limit: ignored
    assert int(frozen.count) == 100
    assert torch.allclose(frozen.mean, reference.mean) and torch.allclose(frozen.var, reference.var)
    obs = torch.randn(1, 4, 3)
    assert torch.equal(frozen(obs), reference(obs))


def test_without_a_limit_every_observation_counts():
    normalizer = ObservationNormalizer(2)
    for _ in range(3):
        normalizer.update(torch.randn(1, 50, 2))
    assert int(normalizer.count) == 150


def test_each_member_has_its_own_statistics():
    population = ObservationNormalizer(2, members=2)
    alone = [ObservationNormalizer(2), ObservationNormalizer(2)]
    batches = [torch.randn(2, 30, 2) * torch.tensor([[[1.0]], [[5.0]]]) + 3 for _ in range(2)]
    for batch in batches:
        population.update(batch)
        for m, normalizer in enumerate(alone):
            normalizer.update(batch[m : m + 1])
    for m, normalizer in enumerate(alone):
        assert torch.allclose(population.mean[m], normalizer.mean[0])
        assert torch.allclose(population.var[m], normalizer.var[0])
    obs = torch.randn(2, 4, 2)
    expected = torch.cat([alone[m](obs[m : m + 1]) for m in range(2)])
    assert torch.allclose(population(obs), expected)
    assert not torch.allclose(population.var[0], population.var[1])

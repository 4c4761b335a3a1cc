import torch

from ail.normalization import ObservationNormalizer


def test_statistics_freeze_after_max_count_observations():
    frozen = ObservationNormalizer(3, max_count=100)
    reference = ObservationNormalizer(3)
    first = torch.randn(64, 3)
    second = torch.randn(64, 3) + 5
    for normalizer in (frozen, reference):
        normalizer.update(first)
    reference.update(second[:36])  # what the frozen one may still learn from
    frozen.update(second)
    frozen.update(torch.randn(64, 3) - 5)  # after the limit: ignored
    assert int(frozen.count) == 100
    assert torch.allclose(frozen.mean, reference.mean) and torch.allclose(frozen.var, reference.var)
    obs = torch.randn(4, 3)
    assert torch.equal(frozen(obs), reference(obs))


def test_without_a_limit_every_observation_counts():
    normalizer = ObservationNormalizer(2)
    for _ in range(3):
        normalizer.update(torch.randn(50, 2))
    assert int(normalizer.count) == 150

import numpy as np
import pytest

from ail.statistics import (
    mean_ci,
    mean_with_ci,
)


def test_mean_interval_is_deterministic_and_brackets_the_mean():
    values = np.array([0.1, 0.4, 0.5, 0.9, 1.0])
    low, high = mean_ci(values)
    assert low < values.mean() < high and (low, high) == mean_ci(values)
    assert mean_ci(np.array([0.3])) == (0.3, 0.3)


def test_an_interval_says_whether_it_holds_a_value():
    estimate = mean_with_ci(np.array([0.9, 1.0, 1.1]))
    assert estimate.n == 3 and estimate.mean == pytest.approx(1.0)
    assert estimate.contains(1.0) and estimate.contains(estimate.low)
    assert not estimate.contains(estimate.high + 1e-9) and not estimate.contains(0.5)


def test_a_value_printed_to_three_decimals_is_inside_an_interval_it_rounds_into():
    estimate = mean_with_ci(np.array([-0.00406, -0.00406]))
    assert not estimate.contains(-0.004)
    assert estimate.contains(-0.004, rounding=0.0005)
    assert not estimate.contains(-0.005, rounding=0.0005)

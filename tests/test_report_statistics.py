import numpy as np
import pytest

from ail.statistics import (
    iqm,
    mean_ci,
    mean_with_ci,
    pooled_iqm,
    probability_of_improvement,
    stratified_bootstrap_ci,
)


def test_iqm_cuts_the_lowest_and_highest_quarter():
    assert iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm(np.array([0.0, 1.0, 1.0, 100.0])) == pytest.approx(1.0)
    assert pooled_iqm([np.array([1.0, 2.0]), np.array([3.0, 4.0, 5.0, 6.0, 7.0, 8.0])]) == 4.5


def test_probability_of_improvement_counts_ties_as_half():
    # task a: x beats y in 4 of 9 pairs and ties once -> 4.5 / 9; task b: always -> 1
    x = [np.array([1.0, 2.0, 3.0]), np.array([1.0])]
    y = [np.array([0.0, 2.0, 4.0]), np.array([0.0])]
    assert probability_of_improvement(x, y) == pytest.approx(0.75)
    assert probability_of_improvement(y, x) == pytest.approx(0.25)
    low, high = stratified_bootstrap_ci(probability_of_improvement, x, y)
    assert 0.5 <= low <= 0.75 <= high <= 1.0
    assert stratified_bootstrap_ci(probability_of_improvement, x, y) == (low, high)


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

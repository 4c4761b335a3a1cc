import math

import numpy as np
import pytest
from scipy import stats

from ail.statistics import difference_with_ci, mean_ci, mean_with_ci


def test_the_interval_is_students_t_of_the_mean():
    estimate = mean_with_ci(np.array([0.9, 1.0, 1.1]))
    half = stats.t.ppf(0.975, 2) * 0.1 / math.sqrt(3)  # 4.303 * s / sqrt(n)
    assert estimate.n == 3 and estimate.mean == pytest.approx(1.0)
    assert (estimate.low, estimate.high) == pytest.approx((1.0 - half, 1.0 + half))
    assert estimate.values == pytest.approx((0.9, 1.0, 1.1))
    assert str(estimate) == "1.000 [0.752, 1.248] (n=3)"


@pytest.mark.parametrize("n", [3, 5])
def test_the_interval_covers_the_true_mean_95_percent_of_the_time_for_few_normal_seeds(n):
    """What the tables say of it: a percentile bootstrap of 3 runs' mean covers only ~75%."""
    draws = np.random.default_rng(0).normal(0.7, 0.2, size=(n, 40_000))  # a column per cell
    low, high = mean_ci(draws)
    covered = np.mean((low <= 0.7) & (0.7 <= high))
    assert covered == pytest.approx(0.95, abs=0.005)


def test_one_seed_has_no_interval_and_holds_no_value():
    estimate = mean_with_ci(np.array([0.3]))
    assert estimate.mean == 0.3 and math.isnan(estimate.low) and math.isnan(estimate.high)
    assert not estimate.contains(0.3, rounding=0.0005)
    assert str(estimate) == "0.300 (n=1)"


def test_an_interval_says_whether_it_holds_a_value():
    estimate = mean_with_ci(np.array([0.9, 1.0, 1.1]))
    assert estimate.contains(1.0) and estimate.contains(estimate.low)
    assert not estimate.contains(estimate.high + 1e-9) and not estimate.contains(0.5)


def test_a_value_printed_to_three_decimals_is_inside_an_interval_it_rounds_into():
    below = mean_with_ci(np.array([-0.00406, -0.00406]))  # the value lies above it
    assert not below.contains(-0.004)
    assert below.contains(-0.004, rounding=0.0005)
    assert not below.contains(-0.005, rounding=0.0005)
    above = mean_with_ci(np.array([-0.00394, -0.00394]))  # the value lies below it
    assert not above.contains(-0.004)
    assert above.contains(-0.004, rounding=0.0005)
    assert not above.contains(-0.003, rounding=0.0005)


def test_the_difference_of_two_groups_has_welchs_interval():
    before, after = np.array([0.0, 0.1, 0.2]), np.array([0.5, 0.9, 1.3, 0.7])
    difference = difference_with_ci(before, after)
    welch = stats.ttest_ind(after, before, equal_var=False).confidence_interval(0.95)
    assert difference.mean == pytest.approx(after.mean() - before.mean()) and difference.n == 7
    assert (difference.low, difference.high) == pytest.approx((welch.low, welch.high))


def test_a_difference_without_spread_is_exact_and_one_run_a_side_has_no_interval():
    exact = difference_with_ci(np.array([0.2, 0.2]), np.array([0.5, 0.5]))
    assert (exact.low, exact.mean, exact.high) == pytest.approx((0.3, 0.3, 0.3))
    single = difference_with_ci(np.array([0.2]), np.array([0.5, 0.6]))
    assert single.mean == pytest.approx(0.35) and math.isnan(single.low)

"""The report's per-cell statistics: a mean over a few seeds and an interval whose coverage is
what it says for that few (the aggregates across tasks are rliable's, `ail.report.aggregate`).

A percentile bootstrap of a mean over n runs never reaches past the runs' smallest and largest
value, and for n = 3 it covers the true mean about 75% of the time, not 95%. Student's t
interval, mean ± t(0.975, n - 1) · s / √n, covers it 95% of the time when the seeds' values are
normally distributed, whatever n: it is wide where n is small, as it should be. A value inside
it is one that a two-sided t-test at 5% does not tell from our mean.
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
INTERVAL = f"{CONFIDENCE:.0%} t-interval"  # how tables name it


@dataclass(frozen=True)
class MeanCI:
    """A mean over runs and its t-interval (NaN bounds for a single run: no interval)."""

    mean: float
    low: float
    high: float
    n: int
    values: tuple[float, ...] = ()  # the runs' own values, where it is a mean of runs

    def contains(self, value: float, rounding: float = 0.0) -> bool:
        """Whether the interval meets [value - rounding, value + rounding]: a value printed
        to 3 decimals (the paper's) stands for everything within 0.0005 of it. False where
        there is no interval."""
        return self.low - rounding <= value <= self.high + rounding

    def __str__(self) -> str:
        if self.n < 2:
            return f"{self.mean:.3f} (n={self.n})"
        return f"{self.mean:.3f} [{self.low:.3f}, {self.high:.3f}] (n={self.n})"


def _half_width(std: np.ndarray, n: int) -> np.ndarray:
    """t(1 - (1 - CONFIDENCE)/2, n - 1) · std / √n; NaN for n < 2."""
    if n < 2:
        return np.full_like(np.asarray(std, dtype=float), math.nan)
    return stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1) * std / math.sqrt(n)


def mean_ci(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The t-interval of the mean over the first axis (runs), per column."""
    values = np.asarray(values, dtype=float)
    n, mean = len(values), values.mean(axis=0)
    half = _half_width(values.std(axis=0, ddof=1) if n > 1 else np.zeros_like(mean), n)
    return mean - half, mean + half


def mean_with_ci(values: np.ndarray) -> MeanCI:
    low, high = mean_ci(values)
    runs = tuple(float(value) for value in values)
    return MeanCI(float(np.mean(values)), float(low), float(high), len(values), runs)


def difference_with_ci(before: np.ndarray, after: np.ndarray) -> MeanCI:
    """mean(after) - mean(before) of two independent groups of runs, with Welch's t-interval
    (unequal variances, Welch–Satterthwaite degrees of freedom); n counts both groups' runs.
    No interval where a group has a single run."""
    before, after = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    difference = float(after.mean() - before.mean())
    n = len(before) + len(after)
    if min(len(before), len(after)) < 2:
        return MeanCI(difference, math.nan, math.nan, n)
    a, b = before.var(ddof=1) / len(before), after.var(ddof=1) / len(after)
    if a + b == 0:  # every run of both groups the same: the difference is known exactly
        return MeanCI(difference, difference, difference, n)
    dof = (a + b) ** 2 / (a**2 / (len(before) - 1) + b**2 / (len(after) - 1))
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof) * math.sqrt(a + b))
    return MeanCI(difference, difference - half, difference + half, n)

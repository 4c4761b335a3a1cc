"""The report's statistics: percentile-bootstrap intervals of a mean over seeds (the aggregates
across tasks are rliable's, `ail.report.aggregate`). Every interval is drawn from one seed:
the same runs give the same numbers.
"""

from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 10_000
RNG_SEED = 0


@dataclass(frozen=True)
class MeanCI:
    """A mean over runs and its bootstrap interval."""

    mean: float
    low: float
    high: float
    n: int

    def contains(self, value: float, rounding: float = 0.0) -> bool:
        """Whether the interval meets [value - rounding, value + rounding]: a value printed
        to 3 decimals (the paper's) stands for everything within 0.0005 of it."""
        return self.low - rounding <= value <= self.high + rounding

    def __str__(self) -> str:
        return f"{self.mean:.3f} [{self.low:.3f}, {self.high:.3f}] (n={self.n})"


def _interval(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The central CONFIDENCE interval of bootstrap samples (first axis: the resamples)."""
    tail = 50 * (1 - CONFIDENCE)
    low, high = np.percentile(samples, [tail, 100 - tail], axis=0)
    return low, high


def mean_ci(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Percentile-bootstrap interval of the mean over the first axis (runs), per column."""
    values = np.asarray(values, dtype=float)
    n = len(values)
    # How often each run is drawn in each resample: all resampled means in one matrix product.
    counts = np.random.default_rng(RNG_SEED).multinomial(n, np.full(n, 1 / n), size=RESAMPLES)
    return _interval(counts @ values / n)


def mean_with_ci(values: np.ndarray) -> MeanCI:
    low, high = mean_ci(values)
    return MeanCI(float(np.mean(values)), float(low), float(high), len(values))


def difference_with_ci(before: np.ndarray, after: np.ndarray) -> MeanCI:
    """mean(after) - mean(before) of two independent groups of runs, with the percentile-
    bootstrap interval of that difference (each group resampled among its own runs); n counts
    both groups' runs."""
    rng = np.random.default_rng(RNG_SEED)
    means = []
    for values in (np.asarray(before, dtype=float), np.asarray(after, dtype=float)):
        n = len(values)
        counts = rng.multinomial(n, np.full(n, 1 / n), size=RESAMPLES)
        means.append(counts @ values / n)
    low, high = _interval(means[1] - means[0])
    difference = float(np.mean(after) - np.mean(before))
    return MeanCI(difference, float(low), float(high), len(before) + len(after))

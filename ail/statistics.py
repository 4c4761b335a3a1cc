"""The report's statistics: percentile-bootstrap intervals of a mean over seeds, the interquartile
mean (IQM) and the probability of improvement with rliable's stratified bootstrap (Agarwal et
al., 2021). Every interval is drawn from one seed: the same runs give the same numbers.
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


def iqm(values: np.ndarray) -> np.ndarray:
    """Interquartile mean over the last axis: the mean once the lowest and highest quarter are
    cut, as scipy.stats.trim_mean(values, 0.25) (rliable's IQM)."""
    ordered = np.sort(np.asarray(values, dtype=float), axis=-1)
    cut = int(0.25 * ordered.shape[-1])
    return ordered[..., cut : ordered.shape[-1] - cut].mean(axis=-1)


def pooled_iqm(scores_by_task: list[np.ndarray]) -> np.ndarray:
    """IQM of the runs of all tasks together (last axis: runs)."""
    return iqm(np.concatenate(scores_by_task, axis=-1))


def probability_of_improvement(
    x_by_task: list[np.ndarray], y_by_task: list[np.ndarray]
) -> np.ndarray:
    """P(X > Y) as in rliable: on each task the chance that a run of X scores above a run of Y
    (the Mann-Whitney U statistic over n*m, a tie counting 1/2), averaged over the tasks. Both
    lists hold the same tasks in the same order; the last axis is runs."""
    per_task = []
    for x, y in zip(x_by_task, y_by_task, strict=True):
        difference = x[..., :, None] - y[..., None, :]
        per_task.append(((difference > 0) + 0.5 * (difference == 0)).mean(axis=(-2, -1)))
    return np.mean(per_task, axis=0)


def stratified_bootstrap_ci(statistic, *groups: list[np.ndarray]) -> tuple[float, float]:
    """Percentile interval of `statistic(*groups)`, each task's runs resampled among themselves
    (rliable's stratified bootstrap: a task never gains or loses runs). `statistic` takes lists
    of per-task arrays whose last axis is runs and whose first axis is the resamples."""
    rng = np.random.default_rng(RNG_SEED)
    resampled = [
        [scores[rng.integers(0, len(scores), size=(RESAMPLES, len(scores)))] for scores in group]
        for group in groups
    ]
    low, high = _interval(statistic(*resampled))
    return float(low), float(high)

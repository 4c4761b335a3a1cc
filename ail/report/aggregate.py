"""Across tasks, the field's way (Agarwal et al., 2021, with their library `rliable`): per reward
shape the interquartile mean (IQM) of the normalized scores of every task and seed with its 95%
stratified-bootstrap interval, the probability that R3 positive_log scores above each other
shape, and performance profiles (the fraction of runs above each score). Every interval is
rliable's, drawn from a fixed seed so the same runs give the same bytes (in any process).

rliable takes a [runs, tasks] matrix per shape, so a group is read over the seeds that all of
its cells share (named in aggregate.md); a task is in a group only where every shape of it ran.
"""

import math
import warnings
from pathlib import Path

import numpy as np
from rliable import library as rly
from rliable import metrics

from ail.report.runs import FINALS, CellKey, Run, setting_label, shape_label, shapes_in_order
from ail.statistics import CONFIDENCE

BASELINE = "positive_log"  # R3, GAIL's usual reward
RNG_SEED = 0  # the bootstrap's
REPS = 2000  # bootstrap replications (rliable's default for profiles; its IQM examples use 2000)
TAUS = np.linspace(-0.25, 1.25, 61)  # the scores a performance profile reads


def score_matrices(
    cells: dict[CellKey, list[Run]], chosen, statistic: str
) -> tuple[dict[str, np.ndarray], list[str], list[int]]:
    """{shape: [seeds, tasks] scores} of the finished runs of the cells `chosen(key)` keeps,
    over the tasks every shape ran and the seeds every such cell holds; the tasks; the seeds."""
    finals: dict[tuple[str, str], dict[int, float]] = {}
    for key, runs in cells.items():
        if chosen(key):
            finals[key.reward, key.env] = {
                run.seed: run.final(statistic) for run in runs if run.finished
            }
    shapes = shapes_in_order({reward for reward, _ in finals})
    tasks = sorted({env for _, env in finals if all((reward, env) in finals for reward in shapes)})
    if not tasks:
        return {}, [], []
    seeds = sorted(set.intersection(*(set(finals[r, e]) for r in shapes for e in tasks)))
    scores = {
        shape: np.array([[finals[shape, env][seed] for env in tasks] for seed in seeds])
        for shape in shapes
    }
    return scores, tasks, seeds


def _estimates(*args, **kwargs):
    """rliable's `get_interval_estimates`, seeded. Its stratified bootstrap draws its indices
    from numpy's global generator (`np.random.choice`), whatever `random_state` says, so that
    generator is seeded for the call and given back its state after; arch warns that the
    RandomState rliable hands it is deprecated, which is rliable's to change."""
    saved = np.random.get_state()
    np.random.seed(RNG_SEED)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
            return rly.get_interval_estimates(
                *args, reps=REPS, confidence_interval_size=CONFIDENCE,
                random_state=np.random.RandomState(RNG_SEED), **kwargs,
            )  # fmt: skip
    finally:
        np.random.set_state(saved)


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """rliable's `metrics.probability_of_improvement`: P(X_m > Y_m) + P(X_m = Y_m)/2 averaged
    over the tasks m (columns), with each task's Mann-Whitney U counted over all pairs at once
    rather than by scipy's rank test: the same number to the bit (a rank sum of halves and a
    count of halves are both exact), ~38x faster (5 seeds x 6 tasks), where the bootstrap calls
    it REPS times a shape."""
    probabilities = []
    for x, y in zip(scores_x.T, scores_y.T, strict=True):
        if np.array_equal(x, y):
            probabilities.append(0.5)  # rliable's shortcut, kept for the same number
        elif np.isnan(x).any() or np.isnan(y).any():
            probabilities.append(math.nan)  # scipy's test propagates a NaN
        else:
            greater = np.count_nonzero(x[:, None] > y[None, :])
            ties = np.count_nonzero(x[:, None] == y[None, :])
            probabilities.append((greater + 0.5 * ties) / (len(x) * len(y)))
    return np.mean(probabilities)


def interval_estimates(scores: dict[str, np.ndarray]) -> tuple[dict, dict, dict]:
    """rliable's IQM per shape and P(R3 > shape) per other shape, each with its interval:
    ({shape: iqm}, {shape: (low, high)}, {shape: (p, low, high)})."""
    iqm, iqm_ci = _estimates(scores, lambda x: np.array([metrics.aggregate_iqm(x)]))
    improvement = {}
    if BASELINE in scores:
        pairs = {shape: (scores[BASELINE], x) for shape, x in scores.items() if shape != BASELINE}
        if pairs:
            p, p_ci = _estimates(pairs, probability_of_improvement)
            improvement = {
                s: (float(np.ravel(p[s])[0]), *map(float, np.ravel(p_ci[s]))) for s in pairs
            }
    return (
        {shape: float(value[0]) for shape, value in iqm.items()},
        {shape: tuple(map(float, ci[:, 0])) for shape, ci in iqm_ci.items()},
        improvement,
    )


def group_lines(title: str, scores, tasks, seeds, statistic: str) -> list[str]:
    lines = [f"## {title}", ""]
    if len(seeds) < 2:
        return lines + [f"Too few shared seeds ({len(seeds)}) for an interval.", ""]
    iqm, iqm_ci, improvement = interval_estimates(scores)
    lines += [
        f"{len(tasks)} task{'s' if len(tasks) > 1 else ''} ({', '.join(tasks)}) x seeds "
        f"{', '.join(map(str, seeds))} (those every cell holds), each run's "
        f"{FINALS[statistic]}.",
        "",
        "| reward | IQM [95% CI] | P(R3 positive_log > it) [95% CI] |",
        "| --- | --- | --- |",
    ]
    for shape in scores:
        low, high = iqm_ci[shape]
        p = improvement.get(shape)
        better = "(the baseline)" if shape == BASELINE else "—"
        if p is not None:
            better = f"{p[0]:.3f} [{p[1]:.3f}, {p[2]:.3f}]"
        lines.append(
            f"| {shape_label(shape)} | {iqm[shape]:.3f} [{low:.3f}, {high:.3f}] | {better} |"
        )
    return lines + [""]


def profiles(scores: dict[str, np.ndarray]) -> tuple[dict, dict]:
    """Each shape's performance profile over TAUS with rliable's interval (seeded)."""

    def profile(x):
        return np.array([rly.run_score_deviation(x, tau) for tau in TAUS])

    return _estimates(scores, profile)


def table1_scores(cells: dict[CellKey, list[Run]], setting, statistic: str):
    """`score_matrices` of Table I's cells (the setting's plain configs)."""
    return score_matrices(
        cells, lambda k: (k.algo, k.experts) == setting and not k.apart and not k.variant,
        statistic,
    )  # fmt: skip


def write_aggregate(cells: dict[CellKey, list[Run]], setting, statistic: str, out_dir: Path) -> str:
    """aggregate.md: Table I's setting and, where it has runs, the absorbing-state ablation.
    Returns the note of a skipped page ('' when written)."""
    path = out_dir / "aggregate.md"
    if setting is None:
        path.unlink(missing_ok=True)
        return "no finished run of R1-R8"
    lines = [
        "# Across tasks: IQM, probability of improvement and performance profiles",
        "",
        f"Computed with rliable (Agarwal et al., 2021): 95% stratified-bootstrap intervals, "
        f"{REPS} replications (seed {RNG_SEED}). IQM: the mean of the middle half of all "
        "runs' scores, tasks pooled. P(R3 > it): on each task the chance that a run with R3 "
        "scores above a run with the shape (ties count 1/2), averaged over the tasks. "
        "The performance profiles of Table I's runs: aggregate.png.",
        "",
    ]
    lines += group_lines(
        f"Table I: {setting_label(*setting)}", *table1_scores(cells, setting, statistic),
        statistic,
    )  # fmt: skip
    absorbing = score_matrices(
        cells, lambda k: k.absorbing and (k.algo, k.experts) == setting, statistic
    )
    if absorbing[0]:
        lines += group_lines("With absorbing states (the ablation)", *absorbing, statistic)
    path.write_text("\n".join(lines) + "\n")
    return ""

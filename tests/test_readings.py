"""Every reading of the results is a comparison the committed record checks.

The README and docs/*.md tag each claim they make about the runs with `<!-- claim: NAME -->`;
CLAIMS below holds the check of each name, run against the committed jobs (multirun/*/<job>/
as `make results` reads them). A new run that changes a conclusion fails its claim's test
instead of leaving a false sentence, a tag without a check fails, and so does a check no text
makes.
"""

import csv
import itertools
import re
from functools import cache

import numpy as np
import pytest
from omegaconf import OmegaConf

from ail import PROJECT_ROOT
from ail.config import differing_keys, load_saved
from ail.demonstrations import expert_samples, folder_for, read_metadata
from ail.metrics import normalized
from ail.report.aggregate import interval_estimates, table1_scores
from ail.report.references import ZERO_ACTION, read_paper_results
from ail.report.runs import LAST, Run, group_cells, load_runs
from ail.report.tables import level_steps
from ail.statistics import difference_with_ci, mean_with_ci
from tests.conftest import committed_jobs

TEXTS = [PROJECT_ROOT / "README.md", *sorted((PROJECT_ROOT / "docs").glob("*.md"))]
TAG = re.compile(r"<!-- claim: ([a-z0-9-]+) -->")
NEGATIVE = ("logit", "negative_log", "inverse")  # R1, R4, R6: negative wherever D < 1/2
POSITIVE = ("prob", "positive_log", "square", "sqrt")  # R2, R3, R7, R8 (R5 read on its own)
SHAPES = (*POSITIVE, "exp", *NEGATIVE)  # the paper's eight
PAPER_ALGO = "gail_ppo"
# A config group's env as the record's cells name it (ail.report.runs.task_name): Ant-v5
# without its contact forces beside contact_forces's whole observation.
TASKS = {"ant_without_contact_forces": "ant (include_cfrc_ext_in_observation=false)"}
# What `make results` reads (the Makefile's RECORD); not bf16_check, whose fp32 and bf16 runs
# are a question of their own.
PRESETS = ("table1", "reference", "fig3", "absorbing", "budget", "headline", "fig2",
           "contact_forces")  # fmt: skip


def committed(*presets: str) -> list[Run]:
    """The committed, finished jobs of `presets` (a summary.json in git)."""
    runs, unreadable = load_runs(committed_jobs(*presets))
    assert not unreadable, unreadable
    assert all(run.finished for run in runs), [run.folder for run in runs if not run.finished]
    return runs


@cache
def record() -> dict:
    """{cell: runs} of the committed jobs of PRESETS."""
    return group_cells(committed(*PRESETS))


def runs_of(
    env, reward, algo=PAPER_ALGO, *, experts=5, absorbing=False, extended=False
) -> list[Run]:
    """The finished runs of the plain cell of these: its variant names at most its budget."""
    task = TASKS.get(env, env)
    found = [
        runs
        for key, runs in record().items()
        if (key.env, key.reward, key.algo, key.experts) == (task, reward, algo, experts)
        and (key.absorbing, key.extended) == (absorbing, extended)
        and key.budget_only
    ]
    assert len(found) == 1, (env, reward, algo, experts, absorbing, extended, len(found))
    return [run for run in found[0] if run.finished]


def seeds(env, reward, algo=PAPER_ALGO, statistic=LAST, **where) -> np.ndarray:
    return np.array([run.final(statistic) for run in runs_of(env, reward, algo, **where)])


def cell(env, reward, algo=PAPER_ALGO, statistic=LAST, **where) -> float:
    return float(seeds(env, reward, algo, statistic, **where).mean())


def reference(env) -> np.ndarray:
    """PPO on the environment's own reward (the reference row)."""
    return seeds(env, "env", "ppo")


def zero_action(env) -> float:
    return float(read_metadata(folder_for(env, None))[ZERO_ACTION])


def steps_to(level, env, reward, algo=PAPER_ALGO, **where) -> np.ndarray:
    """Each seed's first evaluation step with its mean of the last 5 evaluations at `level` or
    more, as levels.md reads them: infinite for a seed that never gets there."""
    return np.array(level_steps(runs_of(env, reward, algo, **where), level, LAST))


def paper(env, reward) -> float:
    return read_paper_results()[reward, env]


def eval_lengths(run: Run) -> np.ndarray:
    """The mean episode length of each of its evaluations (metrics.csv's eval_length), one per
    `run.steps`."""
    with open(run.folder / "metrics.csv", newline="") as f:
        lengths = np.array([float(row["eval_length"]) for row in csv.DictReader(f)
                            if row["eval_length"]])  # fmt: skip
    assert len(lengths) == len(run.steps), f"{run.folder}: an evaluation without eval_length"
    return lengths


def last_lengths(run: Run, evaluations: int = 5) -> np.ndarray:
    """The mean episode length of each of its last evaluations."""
    lengths = eval_lengths(run)
    assert len(lengths) >= evaluations, f"{run.folder}: fewer than {evaluations} evaluations"
    return lengths[-evaluations:]


@cache
def across_tasks() -> tuple[dict, dict, dict]:
    """rliable's IQM, its interval and P(R3 > shape) of Table I's runs in the record, as
    docs/results/aggregate.md computes them (`ail.report.aggregate`), over all six tasks."""
    scores, tasks, seeds = table1_scores(record(), (PAPER_ALGO, 5), LAST)
    assert len(tasks) == 6 and len(seeds) >= 3 and set(scores) == set(SHAPES), (tasks, seeds)
    return interval_estimates(scores)


# ------------------------------------------------------------------------------ the claims

CLAIMS = {}  # claim name -> its check


def claim(check):
    """Register a check under its claim's name (underscores as dashes)."""
    CLAIMS[check.__name__.replace("_", "-")] = check
    return check


@claim
def across_tasks_positive_above_negative():
    _, interval, _ = across_tasks()
    negative_highs = [interval[shape][1] for shape in NEGATIVE]
    for shape in (*POSITIVE, "exp"):
        assert interval[shape][0] > max(negative_highs), shape


@claim
def across_tasks_r3_beats_negative_not_positive():
    _, _, improvement = across_tasks()  # shape: (P(R3 > it), low, high)
    for shape in NEGATIVE:
        assert improvement[shape][1] > 0.5, shape  # the whole interval above a coin toss
    for shape in ("prob", "exp", "square", "sqrt"):
        assert improvement[shape][1] < 0.5 < improvement[shape][2], shape


@claim
def hopper_negative_shapes_fail():
    for reward in NEGATIVE:
        assert seeds("hopper", reward).max() < zero_action("hopper"), reward


@claim
def hopper_positive_shapes_reach_the_expert():
    for reward in POSITIVE:
        assert seeds("hopper", reward).min() >= 0.95, reward


@claim
def hopper_positive_above_one_and_the_paper():
    for reward in POSITIVE:
        assert cell("hopper", reward) > max(1.0, paper("hopper", reward)), reward


@claim
def hopper_experts_episodes_fall():
    with np.load(PROJECT_ROOT / "experts/hopper/demonstrations.npz") as data:
        assert len(data["episode_lengths"]) == 20 and (data["episode_lengths"] < 1000).any()


@claim
def hopper_r5_fails_less_often_than_the_paper_says():
    values = seeds("hopper", "exp")
    assert len(values) == 3 and (values >= 0.95).sum() == 2
    assert values.mean() > paper("hopper", "exp")


@claim
def hopper_positive_shapes_reach_0_9_before_the_backend():
    backend = steps_to(0.9, "hopper", "env", "ppo")
    assert np.isfinite(backend).all(), backend  # else `< backend.min()` could hold of inf
    for reward in ("prob", "positive_log", "sqrt"):
        assert steps_to(0.9, "hopper", reward).max() < backend.min(), reward
    square = steps_to(0.9, "hopper", "square")  # R7's one slow seed: later, but there
    assert np.isfinite(square).all() and square.max() > backend.min()


@claim
def hopper_positive_at_least_the_backend():
    for reward in POSITIVE:
        assert cell("hopper", reward) >= reference("hopper").mean(), reward


@claim
def hopper_backend_has_one_seed_far_below():
    values = np.sort(reference("hopper"))
    assert len(values) == 3 and values[0] < 0.6 < 1.0 < values[1]


@claim
def reacher_every_cell_just_below_the_paper():
    for reward in SHAPES:
        gap = paper("reacher", reward) - cell("reacher", reward)
        assert 0 < gap < 0.07, reward


@claim
def reacher_r1_r4_at_the_zero_action_score():
    for reward in ("logit", "negative_log"):
        assert abs(cell("reacher", reward) - zero_action("reacher")) < 0.01, reward
    for reward in ("prob", "positive_log", "exp", "inverse", "square", "sqrt"):
        assert cell("reacher", reward) > max(cell("reacher", r) for r in ("logit", "negative_log"))


@claim
def reacher_backend_reaches_the_expert():
    assert reference("reacher").mean() >= 0.99
    assert all(reference("reacher").mean() > cell("reacher", r) for r in SHAPES)


@claim
def bf16_check_three_seeds():
    """docs/performance.md's table of the committed bf16_check jobs, and what it reads."""
    runs = committed("bf16_check")
    assert len(runs) == 6
    table = {"fp32": ([0.10, 0.47, 0.34], 0.31, -0.16, 0.77),
             "bf16": ([0.84, 0.12, 0.82], 0.59, -0.42, 1.61)}  # fmt: skip
    estimates = {}
    for precision, (per_seed, mean, low, high) in table.items():
        finals = [run.final(LAST) for run in sorted(runs, key=lambda run: run.seed)
                  if run.settings.get("precision") == precision]  # fmt: skip
        estimates[precision] = estimate = mean_with_ci(np.array(finals))
        assert np.round(finals, 2).tolist() == per_seed, precision
        rounded = [round(v, 2) for v in (estimate.mean, estimate.low, estimate.high)]
        assert rounded == [mean, low, high], precision
    for one, other in (("fp32", "bf16"), ("bf16", "fp32")):
        assert estimates[one].low < estimates[other].mean < estimates[one].high


@claim
def reacher_five_trajectories_are_11_to_13_expert_samples():
    assert expert_samples_of("reacher", 5) == {11, 12, 13}


@claim
def halfcheetah_paper_values():
    values = [paper("halfcheetah", reward) for reward in SHAPES]
    assert (min(values), max(values)) == (1.085, 1.107)


@claim
def halfcheetah_every_cell_below_the_paper():
    for reward in SHAPES:
        assert cell("halfcheetah", reward) < min(0.75, paper("halfcheetah", reward)), reward
        assert cell("halfcheetah", reward, statistic="best") < 0.8, reward


@claim
def halfcheetah_negative_shapes_learn():
    for reward in NEGATIVE:
        assert cell("halfcheetah", reward) > 0.3, reward
        assert seeds("halfcheetah", reward).min() > 0.17 > 5 * zero_action("halfcheetah"), reward


@claim
def halfcheetah_backend_among_the_imitators():
    means = [cell("halfcheetah", r) for r in (*POSITIVE, *NEGATIVE, "exp")]
    assert min(means) < reference("halfcheetah").mean() < max(means) < 0.75


@claim
def walker2d_backend_reaches_0_9_before_the_positive_shapes():
    backend = steps_to(0.9, "walker2d", "env", "ppo")
    assert np.isfinite(backend).all()
    for reward in POSITIVE:
        assert backend.max() < steps_to(0.9, "walker2d", reward).min(), reward


@claim
def walker2d_negative_shapes_fail():
    for reward in NEGATIVE:
        assert seeds("walker2d", reward).max() < zero_action("walker2d"), reward


@claim
def walker2d_positive_below_one_and_the_paper():
    for reward in POSITIVE:
        assert cell("walker2d", reward) < min(1.0, paper("walker2d", reward)), reward


@claim
def walker2d_best_evaluation_near_the_paper():
    for reward in POSITIVE:
        assert abs(cell("walker2d", reward, statistic="best") - paper("walker2d", reward)) < 0.05


@claim
def walker2d_backend_above_the_expert():
    assert reference("walker2d").min() > 1.1


@claim
def walker2d_r5_learns():
    assert cell("walker2d", "exp") > 0.5 > paper("walker2d", "exp")


@claim
def walker2d_falls_and_slow_walking_both_hold_cells_below_one():
    runs = [run for reward in POSITIVE for run in runs_of("walker2d", reward)]
    below = [run for run in runs if run.final(LAST) < 1.0]
    assert any((last_lengths(run) < 1000).any() for run in below)  # falls
    assert any((last_lengths(run) == 1000).all() for run in below)  # no fall, still below 1


@claim
def ant_negative_shapes_fail_at_the_papers_level():
    for reward in NEGATIVE:
        assert seeds("ant_without_contact_forces", reward).max() < zero_action("ant")
        assert abs(cell("ant_without_contact_forces", reward) - paper("ant", reward)) < 0.01


@claim
def ant_positive_shapes_far_below_the_paper():
    for reward in POSITIVE:
        values = seeds("ant_without_contact_forces", reward)
        assert values.max() < min(0.25, zero_action("ant")) and 1.0 < paper("ant", reward)


@claim
def ant_backend_above_every_imitator():
    best = max(cell("ant_without_contact_forces", r) for r in (*POSITIVE, *NEGATIVE, "exp"))
    assert reference("ant_without_contact_forces").min() > best


@claim
def ant_contact_forces_stop_the_backend():
    with_forces = reference("ant")
    assert with_forces.max() < zero_action("ant")
    assert with_forces.max() < reference("ant_without_contact_forces").min()


@claim
def ant_r8_still_climbing_at_1m():
    runs = runs_of("ant_without_contact_forces", "sqrt")
    assert len(runs) == 3
    for run in runs:
        assert run.final(LAST) > run.final_at(500_000, LAST), run.seed


@claim
def bipedalwalker_split():
    for reward in ("positive_log", "square", "sqrt"):
        assert cell("bipedalwalker", reward) >= 0.95, reward
        assert (seeds("bipedalwalker", reward) < 0.95).sum() == 1, reward
    assert seeds("bipedalwalker", "negative_log").max() < 0.1


@claim
def bipedalwalker_r3_at_the_backend():
    assert abs(cell("bipedalwalker", "positive_log") - reference("bipedalwalker").mean()) < 0.05


@claim
def bipedalwalker_r1_and_r5_above_the_paper():
    assert cell("bipedalwalker", "logit") > 0.9 > paper("bipedalwalker", "logit") + 0.5
    assert cell("bipedalwalker", "exp") > paper("bipedalwalker", "exp") + 0.2


@claim
def bipedalwalker_r6_inconsistent():
    values = seeds("bipedalwalker", "inverse")
    assert values.min() < 0.1 and (values > 0.5).sum() == 2


@claim
def budget_walker2d_closes_on_the_expert_not_the_paper():
    (run,) = runs_of("walker2d", "positive_log", extended=True)
    at_1m, at_10m = run.final_at(1_000_000, LAST), run.final(LAST)
    assert at_1m < at_10m < 1.0 < paper("walker2d", "positive_log")


@claim
def budget_halfcheetah_stays_where_table1_has_it():
    for reward in ("positive_log", "negative_log"):
        values = seeds("halfcheetah", reward, extended=True)
        assert len(values) == 2 and values.max() < 0.75 < paper("halfcheetah", reward)


@claim
def budget_ant_above_table1_below_the_backend():
    (run,) = runs_of("ant_without_contact_forces", "positive_log", extended=True)
    at_10m = run.final(LAST)
    assert seeds("ant_without_contact_forces", "positive_log").max() < at_10m
    assert at_10m < reference("ant_without_contact_forces").min()
    assert at_10m < paper("ant", "positive_log") / 2


@claim
def budget_ant_plateaus_after_2m():
    (run,) = runs_of("ant_without_contact_forces", "positive_log", extended=True)

    def window(start, end):  # the mean of its evaluations in (start, end]
        return run.normalized[(run.steps > start) & (run.steps <= end)].mean()

    assert run.final_at(1_000_000, LAST) < 0.25
    ends = range(2_500_000, 10_000_001, 500_000)
    assert run.steps[-1] >= 10_000_000
    assert all(0.30 <= window(end - 500_000, end) <= 0.51 for end in ends)


@claim
def absorbing_negative_shapes_learn():
    for reward in NEGATIVE:
        after = seeds("hopper", reward, absorbing=True)
        difference = difference_with_ci(seeds("hopper", reward), after)
        assert after.min() >= 0.85 and difference.low > 0, reward


@claim
def absorbing_positive_shapes_unchanged():
    for reward in ("exp", "square", "sqrt"):
        difference = difference_with_ci(seeds("hopper", reward), seeds("hopper", reward,
                                                                       absorbing=True))  # fmt: skip
        assert difference.low < 0 < difference.high, reward


@claim
def absorbing_r2_r3_lower_but_undecided():
    for reward in ("prob", "positive_log"):
        before, after = seeds("hopper", reward), seeds("hopper", reward, absorbing=True)
        assert len(after) == 3, reward
        difference = difference_with_ci(before, after)
        assert difference.mean < 0 and difference.low < 0 < difference.high, reward
    assert (seeds("hopper", "positive_log", absorbing=True) >= 0.95).sum() == 1


@claim
def fig3_wgail_ppo_split():
    assert seeds("bipedalwalker", "positive_log", "wgail_ppo").min() >= 0.95
    assert seeds("bipedalwalker", "negative_log", "wgail_ppo").max() < 0.1


# The README's first sweep (`+experiment=headline`): hopper, WGAIL-TD3, R8, 5 trajectories.
HEADLINE = ("hopper", "sqrt", "wgail_td3")


@claim
def headline_every_seed_above_the_expert():
    sweep = seeds(*HEADLINE)
    assert len(sweep) == 5 and sweep.min() > 1.0, sweep


@claim
def headline_below_gail_ppo_above_the_paper():
    sweep = seeds(*HEADLINE)
    against_ppo = difference_with_ci(seeds("hopper", "sqrt"), sweep)  # the sweep minus the cell
    assert against_ppo.high < 0, against_ppo
    assert mean_with_ci(sweep).low > paper("hopper", "sqrt")


@claim
def headline_reaches_0_9_within_a_quarter_of_the_budget():
    """An evaluation at 0.9 or above (the best so far reaching it)."""
    first = [run.steps_to(0.9, "best") for run in runs_of(*HEADLINE)]
    assert None not in first and max(first) <= 250_000, first


def below_0_9_late(run: Run) -> np.ndarray:
    """Whether each of its evaluations after 500k steps lies below 0.9."""
    return run.normalized[run.steps > 500_000] < 0.9


@claim
def headline_late_evaluations_dip_unlike_gail_ppo():
    sweep = [below_0_9_late(run) for run in runs_of(*HEADLINE)]
    assert all(dips.any() and dips.mean() < 0.1 for dips in sweep), [d.mean() for d in sweep]
    gail_ppo = [int(below_0_9_late(run).sum()) for run in runs_of("hopper", "sqrt")]
    assert sorted(gail_ppo)[:2] == [0, 0], gail_ppo


@claim
def headline_late_dips_are_falls():
    for run in runs_of(*HEADLINE):
        lengths, dips = eval_lengths(run)[run.steps > 500_000], below_0_9_late(run)
        assert lengths[~dips].mean() >= 999 and lengths[dips].mean() < 970, run.seed


# The TD3 reference row (`+experiment=reference algo=gail_td3 env=hopper`): TD3 with gail_td3's
# generator settings on hopper's true reward, scaled as the imitators' reward is.
TD3_REFERENCE = ("hopper", "env", "td3")


@claim
def td3_reference_ends_above_the_expert_but_for_a_fall():
    finals = {run.seed: run.final(LAST) for run in runs_of(*TD3_REFERENCE)}
    assert len(finals) == 3 and sum(final > 1.0 for final in finals.values()) == 2, finals
    (lowest,) = [run for run in runs_of(*TD3_REFERENCE) if finals[run.seed] < 1.0]
    last, lengths = lowest.normalized[-5:], last_lengths(lowest)
    assert (last < 0.9).sum() == 1 and last[last >= 0.9].min() > 1.0, last
    assert lengths[last < 0.9].max() < 500 and lengths[last >= 0.9].min() == 1000, lengths


@claim
def headline_level_with_the_td3_reference():
    gap = difference_with_ci(seeds(*TD3_REFERENCE), seeds(*HEADLINE))  # the sweep minus it
    assert -0.15 > gap.low and gap.high > 0.15, gap


@claim
def headline_climbs_earlier_than_the_td3_reference_undecided():
    """Each run's mean evaluation over the first half of the budget."""
    first_half = [np.array([run.normalized[run.steps <= 500_000].mean() for run in runs_of(*cell)])
                  for cell in (TD3_REFERENCE, HEADLINE)]  # fmt: skip
    gap = difference_with_ci(*first_half)
    assert round(gap.mean, 2) == 0.18 and gap.low < 0 < gap.high, gap


@claim
def headline_reaches_the_levels_earlier_by_median_seeds_overlap():
    """levels.md: the median seed's steps to 0.5 and to 0.9, in thousands."""
    for level, medians in ((0.5, (118, 208)), (0.9, (206, 272))):
        sweep, backend = steps_to(level, *HEADLINE), steps_to(level, *TD3_REFERENCE)
        assert np.isfinite([*sweep, *backend]).all(), level
        assert tuple(round(np.median(s) / 1e3) for s in (sweep, backend)) == medians, level
        assert sweep.max() > backend.min(), level


@claim
def td3_reference_at_300k_apart_from_the_bf16_check_undecided():
    """bf16_check's fp32 runs are the same TD3 and seeds on the raw reward, for 300k steps."""
    check = sorted((run for run in committed("bf16_check") if run.settings["precision"] == "fp32"),
                   key=lambda run: run.seed)  # fmt: skip
    reference = sorted(runs_of(*TD3_REFERENCE), key=lambda run: run.seed)
    assert [run.seed for run in check] == [run.seed for run in reference] == [0, 1, 2]
    for short, long in zip(check, reference, strict=True):
        saved = (OmegaConf.to_container(load_saved(run.folder / "config.yaml"))
                 for run in (short, long))  # fmt: skip
        assert differing_keys(*saved) == ["reward.normalize", "total_steps"], short.seed
        assert np.array_equal(short.steps, long.steps[: len(short.steps)]), short.seed
    there = np.array([run.final_at(int(check[0].steps[-1]), LAST) for run in reference])
    gap = difference_with_ci(np.array([run.final(LAST) for run in check]), there)
    assert gap.mean > 0 and gap.low < 0 < gap.high, gap
    finals = np.array([run.final(LAST) for run in reference])
    assert np.ptp(there) > 0.4 and np.ptp(finals) < np.ptp(there), (there, finals)


@claim
def td3_reference_best_by_the_experts_step_above_the_expert():
    """The shipped hopper expert is the best of its TD3 training's kept policies (the raw
    reward), at its evaluation at `training_steps`."""
    metadata = read_metadata(folder_for("hopper", None))
    kept = normalized(metadata["checkpoint_eval_return"], metadata)
    assert round(kept, 2) == 1.06 and round(metadata["training_steps"], -4) == 510_000
    for run in runs_of(*TD3_REFERENCE):
        assert run.final_at(metadata["training_steps"], "best") > kept, run.seed


@claim
def td3_reference_dips_late_as_the_headline_does():
    shares = []
    for run in runs_of(*TD3_REFERENCE):
        lengths, dips = eval_lengths(run)[run.steps > 500_000], below_0_9_late(run)
        assert lengths[dips].mean() < lengths[~dips].mean(), run.seed
        shares.append(dips.mean())
    assert [round(min(shares), 2), round(max(shares), 2)] == [0.05, 0.18], shares
    sweep = [below_0_9_late(run).mean() for run in runs_of(*HEADLINE)]
    assert min(shares) >= np.median(sweep), (shares, sweep)


@claim
def fig2_reacher_one_trajectory_below_doing_nothing():
    for reward in SHAPES:
        one = cell("reacher", reward, experts=1)
        assert one < zero_action("reacher") and one < cell("reacher", reward), reward


@claim
def fig2_reacher_negative_shapes_lose_most():
    negative = [cell("reacher", reward, experts=1) for reward in NEGATIVE]
    positive = [cell("reacher", reward, experts=1) for reward in (*POSITIVE, "exp")]
    assert max(negative) < 0.6 < min(positive)


def expert_samples_of(env, experts) -> set[int]:
    """How many expert samples each run of the cells had, drawn as its training drew them."""
    return {
        expert_samples(load_saved(run.folder / "config.yaml"))
        for reward in SHAPES
        for run in runs_of(env, reward, experts=experts)
    }


@claim
def fig2_reacher_one_trajectory_is_three_expert_samples():
    assert expert_samples_of("reacher", 1) == {2, 3}


FIG2_COUNTS = (1, 5, 10, 20)  # Fig. 2's expert trajectories, Table I's 5 among them


@claim
def fig2_reacher_positive_shapes_rise_with_trajectories():
    for reward in (*POSITIVE, "exp"):
        means = [cell("reacher", reward, experts=n) for n in FIG2_COUNTS]
        if reward == "square":  # 1 < 5 < 20; at 10 within 0.01 of 5
            assert means[0] < means[1] < means[3] and abs(means[2] - means[1]) < 0.01
            assert means[2] < means[1]
        else:
            assert all(a < b for a, b in itertools.pairwise(means)), reward
    for n in FIG2_COUNTS:
        assert all(len(seeds("reacher", r, experts=n)) == (5 if n == 5 else 3) for r in SHAPES)


@claim
def fig2_reacher_twenty_trajectories_above_five():
    decided = []
    for reward in SHAPES:
        gain = difference_with_ci(seeds("reacher", reward), seeds("reacher", reward, experts=20))
        assert gain.mean > 0, reward
        if gain.low > 0:
            decided.append(reward)
    assert sorted(decided) == sorted(set(SHAPES) - {"exp", "sqrt"})


@claim
def fig2_reacher_shapes_converge_with_trajectories():
    one, twenty = ([cell("reacher", r, experts=n) for r in SHAPES] for n in (1, 20))
    assert max(one) - min(one) > 0.2 and max(twenty) - min(twenty) < 0.03


@claim
def fig2_reacher_r4_loses_one_seed_at_ten():
    r4 = np.sort(seeds("reacher", "negative_log", experts=10))
    assert len(r4) == 3 and r4[0] < 0.4 < 0.8 < r4[1]
    assert min(seeds("reacher", r, experts=10).min() for r in SHAPES if r != "negative_log") > 0.8


@claim
def fig2_reacher_r5_stands_with_the_best():
    for n in (5, 10, 20):
        best = max(cell("reacher", r, experts=n) for r in SHAPES)
        assert best - cell("reacher", "exp", experts=n) < 0.03, n
        assert seeds("reacher", "exp", experts=n).min() > zero_action("reacher"), n


@claim
def fig2_reacher_twenty_trajectories_reach_0_9_sooner():
    """The median seed's steps to 0.9 (levels.md): infinite where most never get there."""
    for reward in SHAPES:
        median = {n: np.median(steps_to(0.9, "reacher", reward, experts=n)) for n in (1, 5, 20)}
        assert median[20] < median[5] < np.inf == median[1], (reward, median)


@claim
def cells_of_three_seeds_have_wide_intervals():
    for env in ("ant_without_contact_forces", "bipedalwalker", "halfcheetah", "hopper",
                "reacher", "walker2d"):  # fmt: skip
        for reward in SHAPES:
            five = env == "reacher" or (env == "hopper" and reward in HOPPER_FIVE_SEEDS)
            assert len(seeds(env, reward)) == (5 if five else 3), (env, reward)
    estimate = mean_with_ci(seeds("walker2d", "square"))
    assert estimate.n == 3 and estimate.high - estimate.low > 0.5


HOPPER_FIVE_SEEDS = ("logit", "prob", "positive_log", "negative_log")  # R1-R4


def tags() -> dict[str, list[str]]:
    """{claim name: the texts that make it}."""
    found = {}
    for path in TEXTS:
        for name in TAG.findall(path.read_text()):
            found.setdefault(name, []).append(path.name)
    return found


@pytest.mark.parametrize("name", sorted(CLAIMS))
def test_the_record_supports_the_claim(name):
    CLAIMS[name]()


def test_every_claim_of_the_texts_has_a_check_and_every_check_a_claim():
    made = tags()
    assert sorted(set(made) - set(CLAIMS)) == [], "claims without a check"
    assert sorted(set(CLAIMS) - set(made)) == [], "checks no text makes"

"""The report's tables: Table I (table1.md, table1.csv), Fig. 3's (fig3.md), the absorbing-state
ablation (absorbing.md), the budget question (budget.md), the README's first sweep
(headline.md), the steps to a level (levels.md) and summary.md.

table1.csv has a row per cell of Table I's setting (`env`: its task, e.g.
`ant (include_cfrc_ext_in_observation=false)`; `env_name`: the task's environment, `ant`), with
the statistic and budget of its runs,
our mean with its 95% t-interval and n, the paper's value where the paper has one and whether it
lies inside our interval (`paper_in_ci`: true, false, or empty without a paper value or where
they do not compare: see `compared_with_paper`); then a
`zero_action` row per task, the normalized return of a policy that always outputs zeros.
"""

import csv
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from ail.report.references import (
    PAPER_ALGO,
    PAPER_EXPERTS,
    ZERO_ACTION,
    at_table_budget,
    paper_value,
    read_paper_results,
    zero_action_scores,
)
from ail.report.runs import (
    DOIL,
    ENV_REWARD,
    FINALS,
    IGNORED_KEYS,
    LAST,
    NOTHING_FINISHED,
    WINDOWS,
    CellKey,
    Run,
    algo_label,
    budget_label,
    describe,
    env_name_of,
    finals_by_cell,
    reward_order,
    setting_label,
    shape_label,
    shapes_in_order,
    shown,
    steps_label,
    variant_label,
    variant_order,
)
from ail.rewards import PAPER_IDS
from ail.statistics import INTERVAL, MeanCI, difference_with_ci, mean_with_ci

BASELINE = "positive_log"  # R3, GAIL's usual reward: what the probability of improvement beats
TABLE1_COLUMNS = (
    "reward paper_id env env_name algo experts variant total_steps statistic "
    "mean ci_low ci_high n_seeds paper paper_in_ci"
).split()
NO_VALUE = "—"
PAPER = (
    "Wang & Li, *Reward function shape exploration in adversarial imitation learning*, Table I "
    "(GAIL-PPO, 5 expert trajectories, five seeds; MuJoCo -v2 tasks and BipedalWalker-v3)"
)
PAPER_ROUNDING = 0.0005  # the paper prints 3 decimals
CELL_INTERVAL = (
    f"[{INTERVAL} of that mean, which covers it 95% of the time where the seeds' values are "
    "normal; none for one seed] (n = seeds)"
)


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    return lines + ["| " + " | ".join(map(str, row)) + " |" for row in rows]


def row_label(reward: str, variant: tuple) -> str:
    return f"{shape_label(reward)} ({variant_label(variant)})" if variant else shape_label(reward)


# ------------------------------------------------------------------------------ Table I


def table1_cells(finals: dict[CellKey, np.ndarray], setting) -> dict[CellKey, MeanCI]:
    """{cell: mean and interval} of the cells of `setting` (algo, experts), in table order."""
    keys = [key for key in finals if (key.algo, key.experts) == setting]
    keys.sort(key=lambda key: (reward_order(key.reward), variant_order(key.variant), key.env))
    return {key: mean_with_ci(finals[key]) for key in keys}


def reference_cells(
    finals: dict[CellKey, np.ndarray], setting, estimates: dict[CellKey, MeanCI]
) -> dict[tuple[str, int], MeanCI]:
    """{(task, budget): mean and interval} of the RL backend of `setting` on the environment's
    own reward (reward=env, e.g. `+experiment=reference`), for each budget Table I shows for
    that task (every budget it ran, for a task Table I has no cell of yet); never from
    imitation runs. Budgets without such runs are left out."""
    if setting is None:
        return {}
    backend = setting[0].split("_")[-1]  # gail_ppo -> ppo
    budgets = defaultdict(set)
    for key in estimates:
        budgets[key.env].add(key.total_steps)
    reference = {}
    for key, values in finals.items():
        if key.reward == ENV_REWARD and key.algo == backend and key.budget_only:
            if key.total_steps in budgets.get(key.env, {key.total_steps}):
                reference[key.env, key.total_steps] = mean_with_ci(values)
    return dict(sorted(reference.items()))


def reference_label(setting) -> str:
    return f"{setting[0].split('_')[-1].upper()} on the true reward"


def compared_with_paper(key: CellKey, estimate: MeanCI) -> tuple[float, bool | None] | None:
    """(the paper's value, whether it lies inside our interval: None where they do not
    compare, for runs short of the task's Table I budget or a single seed without an
    interval); None without a paper value."""
    paper = paper_value(key)
    if paper is None:
        return None
    if not at_table_budget(key) or estimate.n < 2:
        return paper, None
    return paper, estimate.contains(paper, PAPER_ROUNDING)


VERDICTS = {True: ("inside", "✓"), False: ("outside", "✗"), None: ("not compared", "·")}


def _cell_text(key: CellKey, estimate: MeanCI) -> str:
    compared = compared_with_paper(key, estimate)
    if compared is None:
        return str(estimate)
    paper, inside = compared
    return f"{estimate}; paper {paper:.3f} {VERDICTS[inside][0]}"


def _brief_text(key: CellKey, estimate: MeanCI) -> str:
    text = f"{estimate.mean:.3f} ({estimate.n})"
    compared = compared_with_paper(key, estimate)
    if compared is None:
        return text
    paper, inside = compared
    return f"{text} / {paper:.3f} {VERDICTS[inside][1]}"


def _runs_text(estimate: MeanCI) -> str:
    return ", ".join(f"{value:.3f}" for value in sorted(estimate.values))


def _scores_text(scores: list[float]) -> str:
    return " / ".join(f"{score:.3f}" for score in scores) or NO_VALUE


def zero_action_line(zero_action: dict[str, list[float]] | None, task: str) -> list[str]:
    """The lines under a task's table saying what a zero-action policy scores on it (none
    where `zero_action`, {task: scores}, has no score of it)."""
    if scores := (zero_action or {}).get(task):
        return ["", f"A zero-action policy scores {_scores_text(scores)} on {task}."]
    return []


def write_table1(
    estimates: dict[CellKey, MeanCI],
    setting,
    statistic: str,
    runs_of_task: dict[str, list[Run]],
    zero_action: dict[str, list[float]],
    out_dir: Path,
    reference: dict[tuple[str, int], MeanCI] | None = None,
) -> None:
    """table1.csv and table1.md of `estimates` (see table1_cells); the runs of each task
    (`runs_of_task`) tell its gym id, `zero_action` ({task: scores}, `zero_action_scores`)
    what a zero-action policy scores there; `reference` (see reference_cells) is the row of
    the RL backend on the true reward."""
    reference = reference or {}
    imitated = {key.env for key in estimates}  # tasks with a Table I cell
    envs = sorted(imitated | {env for env, _ in reference})
    with open(out_dir / "table1.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(TABLE1_COLUMNS)
        for key, c in estimates.items():
            comparison = compared_with_paper(key, c)
            paper, inside = (
                ("", None) if comparison is None else (f"{comparison[0]:.3f}", comparison[1])
            )
            writer.writerow(
                [key.reward, PAPER_IDS.get(key.reward, ""), key.env, key.env_name]
                + [key.algo, key.experts, key.variant_label, key.total_steps, statistic]
                + [f"{value:.6f}" for value in (c.mean, c.low, c.high)]
                + [c.n, paper, "" if inside is None else str(inside).lower()]
            )
        for env in envs:
            for score in zero_action[env] or [None]:
                value = "" if score is None else f"{score:.6f}"
                row = ["zero_action", "", env, env_name_of(env), "", "", "", ""]
                row += [ZERO_ACTION, value]
                writer.writerow(row + [""] * (len(TABLE1_COLUMNS) - len(row)))  # every column
        for (env, budget), c in reference.items():
            row = [ENV_REWARD, "", env, env_name_of(env), setting[0].split("_")[-1], "", ""]
            row += [budget, statistic] + [f"{value:.6f}" for value in (c.mean, c.low, c.high)]
            row.append(c.n)
            writer.writerow(row + [""] * (len(TABLE1_COLUMNS) - len(row)))

    heading = f"# Table I: {FINALS[statistic]} by reward shape"
    if setting is None:
        lines = [heading, "", f"No table: {NOTHING_FINISHED}."]
        (out_dir / "table1.md").write_text("\n".join(lines) + "\n")
        return
    is_papers = setting == (PAPER_ALGO, PAPER_EXPERTS)
    lines = [
        f"{heading}, {budget_label(estimates)}",
        "",
        f"**{setting_label(*setting)}**"
        + (
            ", the setting of the paper's Table I."
            if is_papers
            else f"; no finished run has the paper's setting, "
            f"{setting_label(PAPER_ALGO, PAPER_EXPERTS)}, so the paper's values are not shown: "
            "not directly comparable."
        ),
        "",
        f"Each cell: the mean over seeds of a run's {FINALS[statistic]}, [{INTERVAL} of that "
        "mean: it covers the mean 95% of the time if the seeds' values are normal, whatever "
        "their number, so it is wide for few seeds; no interval for one] (n = seeds)"
        + (
            "; then the paper's value and whether it lies inside our interval (inside: a "
            "two-sided t-test at 5% does not tell it from our mean; not compared: runs short of "
            "the task's Table I budget, or a single seed). Each seed's value is in the table "
            "after this one."
            if is_papers
            else ". Each seed's value is in the table after this one."
        )
        + f" Budget: each run's total_steps, in the first row. {NO_VALUE}: no finished run.",
        "",
    ]
    variants = defaultdict(list)  # reward -> its variants, in order
    for key in estimates:
        if key.variant not in variants[key.reward]:
            variants[key.reward].append(key.variant)
    by_row = {(key.reward, key.variant, key.env): (key, c) for key, c in estimates.items()}
    budgets = defaultdict(set)
    for key in estimates:
        budgets[key.env].add(key.total_steps)
    for env, budget in reference:  # a task with only its reference row so far
        if env not in imitated:
            budgets[env].add(budget)
    rows = [["budget (total_steps)"] + [", ".join(map(str, sorted(budgets[e]))) for e in envs]]
    brief = [
        ["budget (steps)"] + [", ".join(f"{b // 1000}k" for b in sorted(budgets[e])) for e in envs]
    ]
    seed_cells = []
    # The paper's eight rows always, then a row per user's own shape that ran.
    shapes = shapes_in_order({*PAPER_IDS, *(key.reward for key in estimates)})
    for reward in shapes:
        for variant in variants.get(reward) or [()]:
            cells = [by_row.get((reward, variant, env)) for env in envs]
            seed_cells.append(([row_label(reward, variant)], cells))
            rows.append(
                [row_label(reward, variant)]
                + [_cell_text(*cell) if cell else NO_VALUE for cell in cells]
            )
            brief.append(
                [row_label(reward, variant)]
                + [_brief_text(*cell) if cell else NO_VALUE for cell in cells]
            )
    zero_row = ["zero-action policy"] + [_scores_text(zero_action[env]) for env in envs]
    rows.append(zero_row)

    def reference_text(env: str, brief: bool) -> str:  # a task's budgets in order
        found = [c for (task, _), c in reference.items() if task == env]
        texts = [f"{c.mean:.3f} ({c.n})" if brief else str(c) for c in found]
        return "; ".join(texts) or NO_VALUE

    reference_row = [reference_label(setting)] + [reference_text(e, False) for e in envs]
    reference_brief = [reference_label(setting)] + [reference_text(e, True) for e in envs]
    rows.append(reference_row)
    lines += markdown_table(["reward", *envs], rows)
    seed_rows = [
        [row[0]] + [_runs_text(cell[1]) if cell else NO_VALUE for cell in cells]
        for row, cells in seed_cells
    ]
    lines += ["", "Each seed's value, lowest first:", ""]
    lines += markdown_table(["reward", *envs], seed_rows)
    if is_papers:
        compared, inside = defaultdict(int), defaultdict(int)  # cells per task
        for key, estimate in estimates.items():
            if (comparison := compared_with_paper(key, estimate)) is not None:
                compared[key.env] += comparison[1] is not None
                inside[key.env] += comparison[1] is True
        brief.append(
            [f"paper inside our {INTERVAL}"]
            + [f"{inside[e]} of {compared[e]}" if compared[e] else NO_VALUE for e in envs]
        )
    brief += [zero_row, reference_brief]
    legend = (
        f"Each cell: our mean (seeds) / the paper's value where the paper has one, ✓ where it "
        f"lies inside our {INTERVAL} (a two-sided t-test at 5% does not tell it from our mean), "
        f"✗ where not, · not compared (short of the Table I budget, or one seed); "
        f"{setting_label(*setting)}, each run's {FINALS[statistic]}."
    )
    brief_lines = markdown_table(["reward", *envs], brief) + ["", legend]
    (out_dir / "table1_brief.md").write_text("\n".join(brief_lines) + "\n")

    paper_reacher = [value for (_, env), value in read_paper_results().items() if env == "reacher"]
    # reacher's tasks' scores; without reacher runs, its shipped expert's (experts/reacher)
    reacher = [task for task in zero_action if env_name_of(task) == "reacher"]
    reacher_zero_action = (
        sorted({score for task in reacher for score in zero_action[task]})
        if reacher else zero_action_scores([], "reacher")
    )  # fmt: skip
    ours_reacher = [c.mean for key, c in estimates.items() if key.env_name == "reacher"]
    ours_text = (
        f"our shapes' means there span {min(ours_reacher):.3f} to {max(ours_reacher):.3f}, "
        if ours_reacher else ""
    )  # fmt: skip
    env_ids = {env: runs[0].env_label for env, runs in runs_of_task.items() if runs[0].env_label}
    tasks = ", ".join(f"{env} {env_ids[env]}" for env in envs if env in env_ids)
    lines += [
        "",
        "zero-action policy: the normalized return of a policy that always outputs zeros "
        f"(`{ZERO_ACTION}` in each task's expert metadata.json). On reacher it scores "
        f"{_scores_text(reacher_zero_action)}: a policy that does nothing is "
        f"already close to the expert (1.0); {ours_text}the paper's {min(paper_reacher):.3f} "
        f"to {max(paper_reacher):.3f}.",
        "",
        f"{reference_label(setting)}: the RL backend of {setting_label(*setting)} with its "
        "generator settings, trained on the environment's own reward (divided by the running "
        "std of its discounted return, as the imitators' reward is) for the same budget "
        "(`+experiment=reference`, `multirun/reference/`): what the imitator's learner reaches "
        f"without a discriminator. {NO_VALUE}: no such run for that task.",
        "",
        f"Paper: {PAPER}. Ours: {setting_label(*setting)}"
        + (f"; tasks {tasks}." if tasks else "."),
    ]
    (out_dir / "table1.md").write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ statistics

STATISTICS_ORDER = (LAST, DOIL, "best")  # the default, DOIL's plotted one, the most generous


def write_statistics(finals_by_statistic: dict[str, dict[CellKey, np.ndarray]], setting, out_dir):
    """table1_statistics.md: Table I's cells read under each statistic a run's number can be
    (the paper does not say which its Table I shows), each with its t-interval, beside the
    paper's value; then per task how many cells hold the paper's value under each."""
    path = out_dir / "table1_statistics.md"
    if setting is None:
        path.unlink(missing_ok=True)
        return NOTHING_FINISHED
    estimates = {
        statistic: table1_cells(finals_by_statistic[statistic], setting)
        for statistic in STATISTICS_ORDER
    }
    keys = sorted(estimates[LAST], key=lambda key: (key.env, reward_order(key.reward), key.order))
    header = ["task", "reward", *(f"{statistic}" for statistic in STATISTICS_ORDER), "paper"]
    rows, inside, compared = [], defaultdict(int), defaultdict(int)
    for key in keys:
        row = [key.env, row_label(key.reward, key.variant)]
        paper = None
        for statistic in STATISTICS_ORDER:
            estimate = estimates[statistic].get(key)
            if estimate is None:
                row.append(NO_VALUE)
                continue
            comparison = compared_with_paper(key, estimate)
            verdict = None if comparison is None else comparison[1]
            paper = None if comparison is None else comparison[0]
            if verdict is not None:
                compared[key.env, statistic] += 1
                inside[key.env, statistic] += verdict
            mark = "" if comparison is None else f" {VERDICTS[verdict][1]}"
            row.append(f"{estimate}{mark}")
        rows.append([*row, NO_VALUE if paper is None else f"{paper:.3f}"])
    envs = sorted({key.env for key in keys})
    counts = [
        [env]
        + [
            f"{inside[env, statistic]} of {compared[env, statistic]}"
            if compared[env, statistic]
            else NO_VALUE
            for statistic in STATISTICS_ORDER
        ]
        for env in envs
    ]
    lines = [
        f"# Table I under three statistics, {budget_label(keys)}",
        "",
        f"**{setting_label(*setting)}.** The paper does not say which number of a run its "
        "Table I shows. Each cell: the mean over seeds of a run's number under one statistic, "
        f"{CELL_INTERVAL}, and whether the paper's value lies inside it (✓, ✗, · not "
        "compared):",
        "",
        *(f"- `{statistic}`: {FINALS[statistic]}" for statistic in STATISTICS_ORDER),
        "",
        *markdown_table(header, rows),
        "",
        f"Cells holding the paper's value inside our {INTERVAL}, per task and statistic:",
        "",
        *markdown_table(["task", *STATISTICS_ORDER], counts),
    ]
    path.write_text("\n".join(lines) + "\n")
    return ""


# ------------------------------------------------------------------------------ summary.md

LISTED_FOLDERS = 5  # more folders given than this are summarized by where they lie


def folders_read(paths: list[Path]) -> str:
    """The folders given, or past LISTED_FOLDERS how many and their parent folders (`make
    results` passes every committed job folder)."""
    if len(paths) <= LISTED_FOLDERS:
        return ", ".join(shown(path) for path in paths)
    parents = sorted({shown(Path(path).parent) for path in paths})
    return f"{len(paths)} folders in {', '.join(parents)}"


def write_summary(
    paths: list[Path],
    runs: list[Run],
    unreadable: list[tuple[Path, str]],
    cells: dict[CellKey, list[Run]],
    statistic: str,
    warnings: list[str],
    notes: list[str],
    written: list[str],
    out_dir: Path,
) -> None:
    unfinished = [run for run in runs if not run.finished]
    no_value = [run for run in runs if run.finished and not math.isfinite(run.final(statistic))]
    lines = [
        "# Report",
        "",
        f"Folders read: {folders_read(paths)} (every run folder with the sha256 of its files: "
        "inputs.json).",
        "",
        f"Runs found: {len(runs)} ({len(runs) - len(unfinished)} finished, {len(unfinished)} "
        f"unfinished){f', and {len(unreadable)} unreadable (listed below)' if unreadable else ''}.",
        "",
        f"Statistic: each run's {FINALS[statistic]}. Runs are seeds of one cell only when their "
        f"whole config.yaml is equal but for {', '.join(sorted(IGNORED_KEYS)[:-1])} and "
        f"{sorted(IGNORED_KEYS)[-1]}.",
        "",
    ]
    if unfinished:
        lines += ["## Unfinished runs (no summary.json: not in the tables or figures)", ""]
        lines += [f"- {shown(run.folder)}: {describe(run)}" for run in unfinished] + [""]
    if no_value:
        lines += ["## Finished runs without a normalized return (left out of statistics)", ""]
        lines += [f"- {shown(run.folder)}: {describe(run)}" for run in no_value] + [""]
    if unreadable:
        lines += ["## Unreadable run folders", ""]
        lines += [f"- {shown(folder)}: {why}" for folder, why in unreadable] + [""]

    lines += [
        "## Over all tasks",
        "",
        "aggregate.md: per shape the IQM and P(R3 > it) with rliable's intervals, and "
        "aggregate.png, the performance profiles.",
        "",
    ]
    if warnings:
        lines += ["## Warnings", ""] + [f"- {warning}" for warning in warnings] + [""]
    lines += ["## Outputs", ""] + [f"- {name}" for name in written]
    lines += [f"- {note}" for note in notes] + [""]

    rows, every_final = [], finals_by_cell(cells, statistic)  # the environment's reward too
    for key, group in cells.items():
        done = [run.seed for run in group if run.finished]
        running = [run.seed for run in group if not run.finished]
        final = str(mean_with_ci(every_final[key])) if key in every_final else NO_VALUE
        rows.append(
            [key.env, key.algo, shape_label(key.reward), key.experts]
            + [_variant_text(key), key.total_steps, _seeds(done), _seeds(running)]
            + [final]
        )
    lines += ["## Runs by config", ""]
    lines += [
        f"Final: the mean over finished seeds of each run's {FINALS[statistic]}, {CELL_INTERVAL}; "
        "every cell, Table I's or not (e.g. fp32 against bf16).",
        "",
    ]
    header = ["task", "algorithm", "reward", "experts", "variant", "total_steps"]
    lines += markdown_table(header + ["finished seeds", "unfinished seeds", "final [95% CI]"], rows)
    (out_dir / "summary.md").write_text("\n".join(lines) + "\n")


def _variant_text(key: CellKey) -> str:
    parts = [key.variant_label, "absorbing=true" if key.absorbing else ""]
    parts.append("past Table I's budget" if key.extended else "")
    return ", ".join(part for part in parts if part) or NO_VALUE


def _seeds(seeds: list[int]) -> str:
    return ", ".join(map(str, sorted(seeds))) or NO_VALUE


# ------------------------------------------------------------------------------ Fig. 3

FIG3_ALGOS = ("gail_ppo", "wgail_ppo", "gail_td3", "wgail_td3")  # its columns, as the paper's


def algo_order(algo: str) -> tuple:
    return (FIG3_ALGOS.index(algo) if algo in FIG3_ALGOS else len(FIG3_ALGOS), algo)


def column_order(column: tuple[str, tuple]) -> tuple:
    """Fig. 3's order of (algorithm, variant) columns, panels and groups of bars."""
    algo, variant = column
    return algo_order(algo), variant_order(variant)


def no_fig3_runs(keys, env: str) -> str:
    """Why Fig. 3 has nothing to show of `env`: no finished run of that task with 5 expert
    trajectories; and where such runs of its env.name are tasks named with their env settings,
    which (`--fig3-env` takes such a name)."""
    named = {key.env for key in keys if key.env_name == env_name_of(env)
             and key.experts == PAPER_EXPERTS}  # fmt: skip
    named = sorted(named - {env})
    text = f"no finished {env} run with {PAPER_EXPERTS} expert trajectories"
    return f"{text}; its tasks here: {', '.join(named)}" if named else text


def write_fig3(finals: dict[CellKey, np.ndarray], env: str, statistic: str, out_dir: Path) -> str:
    """fig3.md: on `env` with 5 expert trajectories, a row per shape and a column per
    algorithm (and variant; the paper's four always, a column without finished runs showing
    only dashes), each cell our mean, 95% interval and n; a budget row, since the
    algorithms may run different budgets; and the paper's Table I value where it has one
    (GAIL-PPO). Returns the note of a skipped table ('' when written)."""
    keys = [key for key in finals if key.env == env and key.experts == PAPER_EXPERTS]
    path = out_dir / "fig3.md"
    if not keys:
        path.unlink(missing_ok=True)
        return no_fig3_runs(finals, env)
    found = {(k.algo, k.variant) for k in keys}
    found |= {(algo, ()) for algo in FIG3_ALGOS if all(a != algo for a, _ in found)}
    columns = sorted(found, key=column_order)
    by_cell = {(k.reward, k.algo, k.variant): k for k in keys}
    header = ["reward"] + [
        algo_label(a) + (f" ({variant_label(v)})" if v else "") for a, v in columns
    ]
    budgets = []
    for column in columns:
        column_keys = [k for k in keys if (k.algo, k.variant) == column]
        budgets.append(budget_label(column_keys) if column_keys else NO_VALUE)
    rows = [["budget", *budgets]]
    for reward in shapes_in_order({key.reward for key in keys}):
        cells = []
        for algo, variant in columns:
            key = by_cell.get((reward, algo, variant))
            cells.append(NO_VALUE if key is None else _cell_text(key, mean_with_ci(finals[key])))
        rows.append([shape_label(reward), *cells])
    lines = [
        f"# Fig. 3: {FINALS[statistic]} by algorithm and reward shape, {env}",
        "",
        f"**{PAPER_EXPERTS} expert trajectories**, as in the paper's Fig. 3. Each cell: the mean "
        f"over seeds of a run's {FINALS[statistic]}, {CELL_INTERVAL}; for "
        f"{algo_label(PAPER_ALGO)} also the paper's Table I value and whether it lies inside "
        "our interval (the paper gives Fig. 3 only as a plot). Budget: each column's "
        f"total_steps. {NO_VALUE}: no finished run.",
        "",
        *markdown_table(header, rows),
    ]
    path.write_text("\n".join(lines) + "\n")
    return ""


# ------------------------------------------------------------------------------ absorbing states


def ablation_pairs(finals: dict[CellKey, np.ndarray]) -> dict[tuple, dict[str, tuple]]:
    """{(env, algo, experts, budget): {reward: (cell without, cell with absorbing states)}} for
    every cell run with absorbing states; the cell without is the same config's but for
    `absorbing` (None where it has no finished run)."""
    plain = {(k.env, k.algo, k.reward, k.experts, k.variant, k.total_steps): k
             for k in finals if not k.absorbing}  # fmt: skip
    pairs = defaultdict(dict)
    for key in finals:
        if key.absorbing:
            what = (key.env, key.algo, key.reward, key.experts, key.variant, key.total_steps)
            group = (key.env, key.algo, key.experts, key.total_steps)
            pairs[group][key.reward] = (plain.get(what), key)
    return {
        group: dict(sorted(rows.items(), key=lambda item: reward_order(item[0])))
        for group, rows in sorted(pairs.items())
    }


def _difference_text(difference: MeanCI) -> str:
    if math.isnan(difference.low):
        return f"{difference.mean:+.3f}"
    return f"{difference.mean:+.3f} [{difference.low:+.3f}, {difference.high:+.3f}]"


def write_absorbing(
    pairs: dict[tuple, dict[str, tuple]],
    finals: dict[CellKey, np.ndarray],
    statistic: str,
    out_dir: Path,
) -> None:
    """absorbing.md of `pairs` (see `ablation_pairs`): for each task and algorithm run with
    absorbing states, a row per shape: without (`absorbing=false`) and with them, each our
    mean, 95% interval and n, and the difference with its 95% interval."""
    lines = [
        f"# Absorbing states: {FINALS[statistic]} by reward shape, without and with them",
        "",
        "The ablation of `+experiment=absorbing` (DAC's absorbing state for terminated "
        "episodes, whose reward the discriminator learns): if the biases of termination "
        "explain the shapes' differences (paper, Section IV.A-B), the negative shapes learn "
        "once absorbing states are on and the gap between shapes shrinks. Each cell: the mean "
        f"over seeds of a run's {FINALS[statistic]}, {CELL_INTERVAL}. Difference: with minus "
        "without, with Welch's 95% t-interval of a difference of two means (unequal "
        f"variances; none where a side has one seed). {NO_VALUE}: no finished run.",
    ]
    for (env, algo, experts, budget), rows in pairs.items():
        table = []
        for reward, (without, with_absorbing) in rows.items():
            after = finals[with_absorbing]
            before = finals[without] if without is not None else None
            difference = NO_VALUE if before is None else difference_with_ci(before, after)
            table.append([
                shape_label(reward),
                NO_VALUE if before is None else str(mean_with_ci(before)),
                str(mean_with_ci(after)),
                NO_VALUE if before is None else _difference_text(difference),
            ])  # fmt: skip
        lines += [
            "",
            f"## {env}, {setting_label(algo, experts)}, {budget} steps",
            "",
            *markdown_table(["reward", "absorbing=false", "absorbing=true", "difference"], table),
        ]
    (out_dir / "absorbing.md").write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ the budget question


def budget_milestones(table_budget: int, total_steps: int) -> list[int]:
    """Where budget.md reads a run past its task's Table I budget: at that budget, then 3x,
    10x, 30x ... of it below the run's own budget, and at its own budget."""
    milestones, decade = [], table_budget
    while True:
        for step in (decade, 3 * decade):
            if step >= total_steps:
                return [*milestones, total_steps]
            milestones.append(step)
        decade *= 10


def budget_groups(cells: dict[CellKey, list[Run]]) -> dict[tuple, list[CellKey]]:
    """{(env, algo, experts, Table I budget, total_steps, lr horizon): its extended cells in
    paper order}: a section of budget.md, a row of the budget figure's panels. The horizon is
    what PPO decays its learning rate over (`rl.lr_horizon`, else the run's budget); None for
    a constant rate (TD3, or `rl.anneal_lr=false`)."""
    groups = defaultdict(list)
    for key, runs in cells.items():
        if key.extended and not key.absorbing and any(run.finished for run in runs):
            first, horizon = runs[0], None
            if first.settings.get("rl.anneal_lr") == "true":
                horizon = first.settings.get("rl.lr_horizon", "null")
                horizon = key.total_steps if horizon == "null" else int(horizon)
            groups[key.env, key.algo, key.experts, first.table_budget, key.total_steps,
                   horizon].append(key)  # fmt: skip
    return {
        group: sorted(keys, key=lambda k: (reward_order(k.reward), variant_order(k.variant)))
        for group, keys in sorted(groups.items(), key=lambda item: (*item[0][:5], item[0][5] or 0))
    }


def table1_cell_of(key: CellKey, estimates: dict[CellKey, MeanCI], budget: int) -> CellKey | None:
    """The Table I cell an extended cell runs longer: same task, algorithm, shape and experts,
    at the task's Table I budget, without a variant."""
    for other in estimates:
        same = (other.env, other.algo, other.reward, other.experts) == (
            key.env, key.algo, key.reward, key.experts,
        )  # fmt: skip
        if same and other.total_steps == budget and not other.variant:
            return other
    return None


def write_budget(
    groups: dict[tuple, list[CellKey]],
    cells: dict[CellKey, list[Run]],
    estimates: dict[CellKey, MeanCI],
    reference: dict[tuple[str, int], MeanCI],
    statistic: str,
    out_dir: Path,
) -> None:
    """budget.md of `groups` (see `budget_groups`): for each task run past its Table I budget,
    a row per shape read at the milestones (`budget_milestones`) under `statistic` (the one
    Table I uses), beside its Table I cell, the paper's value and PPO on the true reward at
    Table I's budget."""
    lines = [
        "# The budget question: runs past their task's Table I budget, read at milestones",
        "",
        "The paper states no training budget; Kostrikov's GAIL command trains 10M steps with "
        "the learning rate decaying over those 10M, where Table I's runs train their task's "
        "budget with the rate decaying to 0 over it (`+experiment=budget` runs the longer "
        "ones). At each milestone: the mean over finished seeds of a run's "
        f"{FINALS[statistic]} had it stopped there (its evaluations up to the first at or past "
        "that step, where a run of that budget makes its last; a PPO run's learning rate has "
        "not decayed to 0 there, as a Table I run's has at its end), each seed's value in "
        "brackets (n where fewer seeds have a value). "
        "Beside them: the Table I cell of the same task and shape (mean [95% interval] (n)), "
        "the paper's Table I value, and the RL backend on the true reward at Table I's budget. "
        f"{NO_VALUE}: no value.",
    ]
    for (env, algo, experts, table_budget, total, horizon), keys in groups.items():
        milestones = budget_milestones(table_budget, total)
        header = ["reward", *(f"at {steps_label(step)}" for step in milestones)]
        header += [f"Table I ({steps_label(table_budget)})", "paper"]
        rows = []
        for key in keys:
            runs = sorted((run for run in cells[key] if run.finished), key=lambda run: run.seed)
            row = [row_label(key.reward, key.variant)]
            for step in milestones:
                values = [run.final_at(step, statistic) for run in runs]
                known = [value for value in values if math.isfinite(value)]
                seeds = ", ".join(f"{v:.3f}" if math.isfinite(v) else NO_VALUE for v in values)
                mean = f"{np.mean(known):.3f}" if known else NO_VALUE
                row.append(mean + (f" (n={len(known)})" if len(known) < len(values) else "")
                           + f" ({seeds})")  # fmt: skip
            table1 = table1_cell_of(key, estimates, table_budget)
            row.append(NO_VALUE if table1 is None else str(estimates[table1]))
            paper = paper_value(key)
            row.append(NO_VALUE if paper is None else f"{paper:.3f}")
            rows.append(row)
        backend = reference.get((env, table_budget))
        seeds = sorted({run.seed for key in keys for run in cells[key] if run.finished})
        lines += [
            "",
            f"## {env}, {setting_label(algo, experts)}, {total} steps, "
            + (f"learning rate decayed over {horizon}" if horizon else "constant learning rate"),
            "",
            f"Seeds {', '.join(map(str, seeds))}. {reference_label((algo, experts))} at "
            f"{table_budget} steps: {backend if backend is not None else NO_VALUE}.",
            "",
            *markdown_table(header, rows),
        ]
    (out_dir / "budget.md").write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ the first sweep

# The README's first sweep (`+experiment=headline`): what it trains, and what it is read beside.
HEADLINE_COMMAND = "python -m ail.train reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4"
HEADLINE = {"env": "hopper", "algo": "wgail_td3", "reward": "sqrt", "experts": PAPER_EXPERTS}
HEADLINE_BUDGET = 1_000_000


def plain_cell(
    keys,
    env: str | None,
    algo: str,
    reward: str,
    experts: int | None = None,
    budget: int | None = None,
) -> CellKey | None:
    """The cell of these (experts: any for the environment's reward) whose config is the
    plain one: no variant but, at most, its budget (`budget`: the task's Table I budget)."""
    for key in keys:
        plain = key.budget_only and not key.apart
        if plain and (key.env, key.algo, key.reward) == (env, algo, reward):
            if (experts is None or key.experts == experts) and key.total_steps == budget:
                return key
    return None


def headline_tasks(keys) -> list[str]:
    """Hopper's tasks (`task_name`) that hold a cell of the first sweep's config."""
    hoppers = sorted({key.env for key in keys if key.env_name == HEADLINE["env"]})
    return [
        task
        for task in hoppers
        if plain_cell(
            keys, task, HEADLINE["algo"], HEADLINE["reward"], PAPER_EXPERTS, HEADLINE_BUDGET
        )
    ]


def headline_task(keys) -> str | None:
    """The task of the first sweep: the one of `headline_tasks` where there is one, else plain
    hopper where that is one of them or there are none; None where several tasks hold the
    sweep's config and none is plain hopper (which one the README's command ran cannot be
    told)."""
    tasks = headline_tasks(keys)
    if len(tasks) == 1:
        return tasks[0]
    return HEADLINE["env"] if not tasks or HEADLINE["env"] in tasks else None


def headline_cells(keys) -> dict[str, CellKey | None]:
    """{label: cell} of the first sweep and what it is read beside: Table I's GAIL-PPO cell of
    the same shape and task, and the two backends on the true reward, on `headline_task`
    (every cell None where it is None)."""
    reward, budget = HEADLINE["reward"], HEADLINE_BUDGET
    env = headline_task(keys)
    return {
        f"{algo_label(HEADLINE['algo'])} {shape_label(reward)} (this sweep)": plain_cell(
            keys, env, HEADLINE["algo"], reward, PAPER_EXPERTS, budget
        ),
        f"{algo_label(PAPER_ALGO)} {shape_label(reward)} (Table I's cell)": plain_cell(
            keys, env, PAPER_ALGO, reward, PAPER_EXPERTS, budget
        ),
        "TD3 on the true reward (its reference row)": plain_cell(
            keys, env, "td3", ENV_REWARD, budget=budget
        ),
        "PPO on the true reward (Table I's reference row)": plain_cell(
            keys, env, "ppo", ENV_REWARD, budget=budget
        ),
    }


def seed_values_text(values: np.ndarray) -> str:
    """A cell's mean with its t-interval, and each seed's value."""
    if len(values) == 1:
        return f"{values[0]:.3f} (one seed)"
    ordered = " / ".join(f"{value:.3f}" for value in values)
    return f"{mean_with_ci(values)}; seeds {ordered}"


def write_headline(
    cells: dict[CellKey, list[Run]], finals: dict[CellKey, np.ndarray], statistic: str, out_dir
) -> None:
    """headline.md: the README's first sweep, each seed's number and the mean, beside Table
    I's GAIL-PPO cell of the same shape and task, the TD3 backend and the PPO backend on the
    true reward (each its mean and seeds), and the paper's Table I value; headline_brief.md:
    that comparison alone, for the README."""
    beside = headline_cells(list(cells))
    sweep = next(iter(beside.values()))
    lines = [
        "# The README's first sweep",
        "",
        f"`{HEADLINE_COMMAND}` (the same configs as `+experiment=headline`, in "
        f"`multirun/headline/`): {algo_label(HEADLINE['algo'])} with "
        f"{shape_label(HEADLINE['reward'])} on {HEADLINE['env']} from {PAPER_EXPERTS} expert "
        f"trajectories, {steps_label(HEADLINE_BUDGET)} steps, seeds 0-4. Each run's "
        f"{FINALS[statistic]}.",
        "",
    ]
    runs = [] if sweep is None else cells[sweep]
    finished = sorted((run for run in runs if run.finished), key=lambda run: run.seed)
    if headline_task(list(cells)) is None:
        tasks = ", ".join(headline_tasks(list(cells)))
        lines += [
            f"No row of this sweep: several hopper tasks hold its config ({tasks}), "
            "and which one the README's command ran cannot be told; report each task's runs "
            "on their own.",
            "",
        ]
    elif finished:
        rows = [
            [run.seed, f"{run.final(statistic):.3f}", f"{run.final('best'):.3f}"]
            for run in finished
        ]
        lines += markdown_table(["seed", FINALS[statistic], FINALS["best"]], rows) + [""]
    else:
        lines += ["No run of this sweep has finished yet.", ""]
    ours = finals.get(sweep) if sweep is not None else None
    rows = []
    for label, key in beside.items():
        values = finals.get(key) if key is not None else None
        if values is None or ours is None or key == sweep:
            difference = NO_VALUE
        else:
            difference = _difference_text(difference_with_ci(values, ours))
        rows.append([label, NO_VALUE if values is None else seed_values_text(values), difference])
    reward = HEADLINE["reward"]
    paper = paper_value(
        CellKey(HEADLINE["env"], PAPER_ALGO, reward, PAPER_EXPERTS, (), HEADLINE_BUDGET)
    )
    if paper is not None:
        label = f"the paper's Table I, {algo_label(PAPER_ALGO)} {shape_label(reward)}"
        difference = NO_VALUE if ours is None else _difference_text(mean_with_ci(ours - paper))
        rows.append([label, f"{paper:.3f}", difference])
    header = ["", f"mean [{INTERVAL}] (n); each seed", "this sweep minus it [95% interval]"]
    table = markdown_table(header, rows)
    legend = (
        f"The interval: {CELL_INTERVAL}. This sweep minus a row: the difference of the two "
        "means with Welch's 95% t-interval (unequal variances; none where a side has one "
        "seed), and minus the paper's value (as printed, to 3 decimals), our mean's "
        "t-interval shifted by it (none for one seed of ours): an interval that holds 0 does "
        f"not tell the two apart. {NO_VALUE}: no finished run."
    )
    lines += [*table, "", f"{legend} The curves: headline.png."]
    (out_dir / "headline.md").write_text("\n".join(lines) + "\n")
    brief = [*table, "", f"Each run's {FINALS[statistic]}. {legend}"]
    (out_dir / "headline_brief.md").write_text("\n".join(brief) + "\n")


# ------------------------------------------------------------------------------ Fig. 2


def fig2_panels(keys) -> list[tuple[str, tuple]]:
    """The (task, variant) panels of Fig. 2 among some cells: those holding more than one
    expert count, in order."""
    panels = sorted({(k.env, k.variant) for k in keys}, key=lambda p: (p[0], variant_order(p[1])))
    return [p for p in panels if len({k.experts for k in keys if (k.env, k.variant) == p}) > 1]


def write_fig2(
    finals: dict[CellKey, np.ndarray], algo: str, statistic: str, out_dir: Path, zero_action=None
) -> str:
    """fig2.md: the paper's Fig. 2 as tables, one per task (and variant) whose `algo` runs
    hold more than one expert count: a row per shape, a column per count, each cell the mean
    over seeds and each seed's value, and at 5 trajectories the paper's Table I value; under
    each table what a zero-action policy scores on the task (`zero_action`: {task: scores}).
    Returns the note of a skipped page ('' when written)."""
    path = out_dir / "fig2.md"
    keys = [key for key in finals if key.algo == algo]
    panels = fig2_panels(keys)
    if not panels:
        path.unlink(missing_ok=True)
        counts = ", ".join(map(str, sorted({key.experts for key in keys}))) or "none"
        return f"no task's {algo_label(algo)} runs hold more than one expert count ({counts})"
    lines = [
        f"# Fig. 2: {FINALS[statistic]} by number of expert trajectories, {algo_label(algo)}",
        "",
        "As the paper's Fig. 2 (which it gives only as a plot; fig2.png draws these): per task "
        "a row per shape and a column per number of expert trajectories, each cell the mean "
        f"over seeds, then each seed's value (n = seeds); at {PAPER_EXPERTS} trajectories the "
        f"paper's Table I value. {NO_VALUE}: no finished run.",
    ]
    for env, variant in panels:
        panel = [k for k in keys if (k.env, k.variant) == (env, variant)]
        counts = sorted({k.experts for k in panel})
        by_cell = {(k.reward, k.experts): k for k in panel}
        rows = []
        for reward in shapes_in_order({k.reward for k in panel}):
            cells = []
            for experts in counts:
                key = by_cell.get((reward, experts))
                cells.append(NO_VALUE if key is None else _seeds_text(key, finals[key]))
            rows.append([shape_label(reward), *cells])
        title = f"{env}, {budget_label(panel)}" + (f", {variant_label(variant)}" if variant else "")
        lines += ["", f"## {title}", ""]
        lines += markdown_table(["reward", *(f"{n} trajectories" for n in counts)], rows)
        lines += zero_action_line(zero_action, env)
    path.write_text("\n".join(lines) + "\n")
    return ""


def _seeds_text(key: CellKey, values: np.ndarray) -> str:
    text = f"{values.mean():.3f} ({', '.join(f'{v:.3f}' for v in values)}; n={len(values)})"
    paper = paper_value(key)
    return text if paper is None else f"{text}; paper {paper:.3f}"


# ------------------------------------------------------------------------------ steps to a level

# The same for every cell: halfway to the expert, and near it.
LEVELS = (0.5, 0.9)
NOT_REACHED = "never"


def level_steps(runs: list[Run], level: float, statistic: str) -> list[float]:
    """Each run's steps to `level` (`Run.steps_to`), infinite where it never got there, in
    seed order."""
    steps = [run.steps_to(level, statistic) for run in sorted(runs, key=lambda run: run.seed)]
    return [math.inf if step is None else float(step) for step in steps]


def _steps_text(step: float) -> str:
    return NOT_REACHED if math.isinf(step) else f"{step / 1e3:.0f}k"


def _level_text(steps: list[float]) -> str:
    """The median over seeds (the runs that never got there counted as later than any that
    did, so the median says `never` when half or more never did), how many got there, and each
    seed's steps."""
    reached = sum(math.isfinite(step) for step in steps)
    each = " / ".join(map(_steps_text, steps))
    return f"{_steps_text(float(np.median(steps)))} ({reached} of {len(steps)}): {each}"


def _level_row_order(key: CellKey) -> tuple:
    return algo_order(key.algo), key.experts, reward_order(key.reward), variant_order(key.variant)


def write_levels(
    cells: dict[CellKey, list[Run]], statistic: str, out_dir: Path, zero_action=None
) -> str:
    """levels.md: per task, a row per cell (algorithm, expert count, reward, variant) with
    finished runs and, for each level of LEVELS, the steps at which its runs' number under
    `statistic`, had they ended there, first reached it: the median over seeds, how many got
    there, each seed's; under each table what a zero-action policy scores on the task
    (`zero_action`: {task: scores}), as a level below it is reached by doing nothing. Returns
    the note of a skipped page ('' when written)."""
    path = out_dir / "levels.md"
    # the runs every other table counts: finished, with a number (`finals_by_cell`)
    finished = {
        key: [run for run in runs if run.finished and math.isfinite(run.final(statistic))]
        for key, runs in cells.items()
    }
    finished = {key: runs for key, runs in finished.items() if runs}
    if not finished:
        path.unlink(missing_ok=True)
        return "no finished run"
    levels = " and ".join(f"{level:g}" for level in LEVELS)
    window = WINDOWS.get(statistic)
    early = f"before its {window}th evaluation, the mean of those it has; " if window else ""
    lines = [
        f"# Steps to a level: when each cell's runs first reach {levels}",
        "",
        f"For each cell and each level ({levels} of the expert's normalized return, the same "
        "for every cell), the first evaluation step at which a run's "
        f"{FINALS[statistic]}, had the run ended there, reached it ({early}it may fall "
        "back below later): the median over seeds, where a run that never got there counts "
        f"as later than any that did (`{NOT_REACHED}` where half or more never did), how many "
        "of the seeds got there, then each seed's steps in seed order. Finished runs only, "
        "as in every table; the budget says how long they had. Under each task, what a "
        "policy that always outputs zeros scores: a level below that says nothing of "
        "imitation.",
    ]
    for env in sorted({key.env for key in finished}):
        keys = sorted((key for key in finished if key.env == env), key=_level_row_order)
        header = ["algorithm", "experts", "reward", "budget"]
        header += [f"steps to {level:g}" for level in LEVELS]
        rows = [
            [
                algo_label(key.algo),
                NO_VALUE if key.reward == ENV_REWARD else key.experts,
                row_label(key.reward, key.variant),
                steps_label(key.total_steps),
                *(_level_text(level_steps(finished[key], level, statistic)) for level in LEVELS),
            ]
            for key in keys
        ]
        lines += ["", f"## {env}", "", *markdown_table(header, rows)]
        lines += zero_action_line(zero_action, env)
    path.write_text("\n".join(lines) + "\n")
    return ""

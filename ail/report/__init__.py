"""Results: the paper's tables and figures (Section V) from run folders. The package's layers:
`runs` reads run folders and groups them into cells, `references` holds what is set beside
them (the paper's values, the zero-action scores), `tables` and `figures` write them, and this
module builds the whole report.

    python -m ail.report multirun/2025-01-31 runs/hopper --out report/ \
        [--fig3-env bipedalwalker] [--final last5|best|last30]

Every run folder under the given folders (a `config.yaml` beside a `metrics.csv`) is grouped by
what its config says it ran, never by folder names: runs are seeds of one cell only when their
whole config is equal except for the keys of `ail.config.SEED_NEUTRAL_KEYS` (the seed, where
a run writes, reads and computes, how it logs). Runs of one task, algorithm, reward and expert
count whose configs differ in another key (total_steps, discriminator.lr, ...) are separate
cells, labelled by the keys that differ; runs of one env name whose `env.` keys differ are
separate tasks, named with them (`ant (include_cfrc_ext_in_observation=false)`), each a column
of its own (`ail.report.runs`). Into --out go:

- table1_brief.md: the same in brief (mean, n, the paper's value, ✓/✗, and per task how many
  cells hold the paper's value), which `--readme README.md` writes into the README between its
  `<!-- table1 -->` markers (`make results` does);
- table1.md, table1.csv: Table I, each shape on each task: the mean over seeds of a run's final
  normalized return with its 95% t-interval and n, each seed's value, the paper's value and
  whether it lies inside our interval (compared only for runs of the task's Table I budget),
  the budget of the runs, and a zero-action-policy row (`ail.report.tables`; why t and not a
  bootstrap: `ail.statistics`);
- table1_statistics.md: the same cells under each statistic a run's number can be (last5,
  last30 as DOIL's plots, best), each beside the paper's value, and per task how many cells
  hold it under each;
- fig2.md, fig2.png/.pdf: normalized return against the number of expert trajectories (paper
  Fig. 2), per task with runs of more than one count: each cell's mean and every seed;
- fig3.md, fig3.png/.pdf, fig3_curves.png: one task (--fig3-env), 5 expert trajectories (paper
  Fig. 3): a table of every algorithm and shape with its budget, a group of bars per
  algorithm, and learning curves, a panel per algorithm;
- curves.png: learning curves, mean over seeds with a band of the seeds' range
  (`ail.report.figures`);
- absorbing.md, absorbing.png: the absorbing-state ablation (`+experiment=absorbing`): each
  shape without and with absorbing states, and the difference; runs with absorbing states
  are in no other table or figure;
- budget.md, budget.png: the budget question (`+experiment=budget`): runs past their task's
  Table I budget (`env.budget`) read at that budget, 3x, 10x ... of it and their own (the
  `--final` number of their evaluations up to there), beside the Table I cell they run
  longer and the paper's value; such runs are in no other table or figure;
- headline.md, headline.png: the README's first sweep (`+experiment=headline`, WGAIL-TD3 R8 on
  hopper), each seed and the mean, beside Table I's GAIL-PPO R8 hopper cell and the TD3 and
  PPO backends on hopper's true reward (`+experiment=reference`), as a table and as curves;
  headline_brief.md: that comparison alone, which `--readme` writes between the README's
  `<!-- headline -->` markers;
- aggregate.md, aggregate.png: across tasks, with rliable: per shape the IQM of every task's
  and seed's score and P(R3 > shape), each with its 95% stratified-bootstrap interval, for
  Table I's runs and the absorbing ablation's; performance profiles of Table I's runs;
- levels.md: per task and cell (every algorithm, expert count, shape and the backends on the
  true reward), the steps at which its runs' number first reached 0.5 and 0.9 had they ended
  there: the median over seeds, how many got there, each seed's (`ail.report.tables`);
- inputs.json: every run folder read, with the sha256 of its config.yaml, metrics.csv and
  summary.json (`ail.report.runs.input_listing` recomputes it, to check a committed report);
- summary.md: the runs found, unfinished ones by folder, warnings, and every cell's number.
A shape added as conf/reward/<name>.yaml is a row of every table and a line of every figure
after the paper's eight, labelled by its name and formula.

A run's final normalized return (`--final`) is the mean of its last 5 evaluations' normalized
return in metrics.csv (`last5`, the default: summary.json's `final_normalized_return`), its
best evaluation (`best`), or the mean of its last 30 (`last30`, what DOIL's plots show). A
run without summary.json is unfinished: it is listed, and left out of every table and figure.
Table I, Fig. 2 and the curves show the paper's GAIL-PPO with 5 expert trajectories where such
runs exist (see `choose_setting`). Every warning in summary.md is also printed.
"""

import argparse
import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from ail.report.aggregate import write_aggregate
from ail.report.figures import (
    draw_absorbing,
    draw_budget,
    draw_curves,
    draw_fig2,
    draw_fig3,
    draw_fig3_curves,
    draw_headline,
    draw_profiles,
)
from ail.report.references import PAPER_ALGO, PAPER_EXPERTS, zero_action_scores
from ail.report.runs import (
    ENV_REWARD,
    FINALS,
    LAST,
    NOTHING_FINISHED,
    CellKey,
    ReportError,
    describe,
    finals_by_cell,
    find_run_folders,
    group_cells,
    input_listing,
    load_runs,
    setting_label,
    shown,
    warnings_about,
)
from ail.report.tables import (
    ablation_pairs,
    budget_groups,
    reference_cells,
    table1_cells,
    write_absorbing,
    write_budget,
    write_fig2,
    write_fig3,
    write_headline,
    write_levels,
    write_statistics,
    write_summary,
    write_table1,
)

FIGURES = {
    "fig2": ("png", "pdf"),
    "fig3": ("png", "pdf"),
    "fig3_curves": ("png",),
    "curves": ("png",),
    "absorbing": ("png",),
    "budget": ("png",),
    "headline": ("png",),
    "aggregate": ("png",),
}


def choose_setting(finals: dict[CellKey, np.ndarray]) -> tuple[str, int] | None:
    """The algorithm and expert count of Table I: the paper's (gail_ppo, 5) where such runs
    exist, otherwise the algorithm, then the expert count, with the most finished runs."""
    runs_per_algo = Counter()
    for key, values in finals.items():
        runs_per_algo[key.algo] += len(values)
    if not runs_per_algo:
        return None
    algo = PAPER_ALGO if PAPER_ALGO in runs_per_algo else runs_per_algo.most_common(1)[0][0]
    runs_per_experts = Counter()
    for key, values in finals.items():
        if key.algo == algo:
            runs_per_experts[key.experts] += len(values)
    if PAPER_EXPERTS in runs_per_experts:
        return algo, PAPER_EXPERTS
    return algo, runs_per_experts.most_common(1)[0][0]


def build_report(
    paths: list[Path], out_dir: Path, fig3_env: str = "bipedalwalker", final: str = LAST
) -> dict:
    """Read the runs under `paths` and write the report into `out_dir`, each run counted by
    `final` (a key of FINALS). Returns what it found: runs, unfinished (folders), unreadable
    ((folder, why) pairs), setting ((algo, experts) of Table I, or None), warnings (as in
    summary.md), notes (what was skipped and why) and files (the names written)."""
    if final not in FINALS:
        raise ReportError(f"--final must be one of {', '.join(FINALS)}, got {final!r}")
    paths = [Path(path) for path in paths]
    folders = find_run_folders(paths)
    if not folders:
        raise ReportError(f"no runs found under {' '.join(map(str, paths))}")
    runs, unreadable = load_runs(folders)
    if not runs:  # nothing to report, and an empty table would overwrite a good one
        folder, why = unreadable[0]
        raise ReportError(
            f"none of the {len(unreadable)} run folders could be read, e.g. {folder} ({why})"
        )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    every_cell = group_cells(runs)
    warnings = warnings_about(every_cell)
    # The ablation's cells (absorbing states) are only in absorbing.md, the cells run past
    # their task's Table I budget only in budget.md; every other output shows the paper's
    # setting of termination at Table I's budgets.
    cells = {key: group for key, group in every_cell.items() if not key.apart}
    every_final = finals_by_cell(every_cell, final)
    # Runs of the environment's reward (plain RL) are listed, but have no place in R1-R8.
    shape_cells = {key: group for key, group in cells.items() if key.reward != ENV_REWARD}
    finals = finals_by_cell(shape_cells, final)
    setting = choose_setting(finals)
    estimates = table1_cells(finals, setting)
    reference = reference_cells(finals_by_cell(cells, final), setting, estimates)
    runs_of_task = defaultdict(list)  # the reference's too
    for key, group in cells.items():
        runs_of_task[key.env] += group
    zero_action = {task: zero_action_scores(runs, task) for task, runs in runs_of_task.items()}
    write_table1(estimates, setting, final, runs_of_task, zero_action, out_dir, reference)
    written, notes = ["table1.md", "table1_brief.md", "table1.csv"], []

    def page(name: str, skipped: str) -> None:
        """A page written, or the note of why it was not (its writer removed any old one)."""
        if skipped:
            notes.append(f"{name} skipped: {skipped}")
        else:
            written.append(name)

    if setting is None:
        (out_dir / "fig2.md").unlink(missing_ok=True)
        page("fig2.md", NOTHING_FINISHED)
    else:
        page("fig2.md", write_fig2(finals, setting[0], final, out_dir, zero_action))
    page("fig3.md", write_fig3(finals, fig3_env, final, out_dir))
    write_headline(cells, finals_by_cell(cells, final), final, out_dir)
    written += ["headline.md", "headline_brief.md"]
    page("aggregate.md", write_aggregate(every_cell, setting, final, out_dir))
    page("levels.md", write_levels(cells, final, out_dir, zero_action))
    by_statistic = {statistic: finals_by_cell(shape_cells, statistic) for statistic in FINALS}
    page("table1_statistics.md", write_statistics(by_statistic, setting, out_dir))
    ablation = ablation_pairs(every_final)
    if ablation:
        write_absorbing(ablation, every_final, final, out_dir)
        written.append("absorbing.md")
    else:  # no run with absorbing states: nothing was asked for, nothing to say
        (out_dir / "absorbing.md").unlink(missing_ok=True)
    extended = budget_groups(every_cell)
    if extended:
        write_budget(extended, every_cell, estimates, reference, final, out_dir)
        written.append("budget.md")
    else:
        (out_dir / "budget.md").unlink(missing_ok=True)

    figures = {
        "fig2": draw_fig2(finals, setting[0], final, zero_action) if setting else NOTHING_FINISHED,
        "fig3": draw_fig3(finals, fig3_env, final),
        "fig3_curves": draw_fig3_curves(shape_cells, fig3_env),
        "curves": draw_curves(shape_cells, setting),
        "headline": draw_headline(cells),
        "aggregate": draw_profiles(cells, setting, final),
    }
    if ablation:
        figures["absorbing"] = draw_absorbing(ablation, every_final, final)
    if extended:
        figures["budget"] = draw_budget(extended, every_cell, estimates, final)
    for name, figure in figures.items():
        if isinstance(figure, str):
            notes.append(f"{name} skipped: {figure}")
            continue
        for extension in FIGURES[name]:
            # no creation date: the same runs give the same bytes
            metadata = {"CreationDate": None} if extension == "pdf" else {}
            figure.savefig(out_dir / f"{name}.{extension}", dpi=150, metadata=metadata)
            written.append(f"{name}.{extension}")
    # A figure skipped this time must not leave an earlier report's version behind.
    for name, extensions in FIGURES.items():
        for stale in {f"{name}.{extension}" for extension in extensions} - set(written):
            (out_dir / stale).unlink(missing_ok=True)

    inputs = {"paths": [shown(p) for p in paths], "final": final, "runs": input_listing(paths)}
    (out_dir / "inputs.json").write_text(json.dumps(inputs, indent=2) + "\n")
    written += ["inputs.json", "summary.md"]
    write_summary(
        paths, runs, unreadable, every_cell, final, warnings, notes, written, out_dir
    )  # fmt: skip
    return {
        "runs": runs,
        "unfinished": [run.folder for run in runs if not run.finished],
        "unreadable": unreadable,
        "setting": setting,
        "warnings": warnings,
        "notes": notes,
        "files": written,
    }


# The README's blocks that `--readme` writes: each marker's name and the report file it holds.
README_BLOCKS = {"table1": "table1_brief.md", "headline": "headline_brief.md"}


def readme_markers(name: str) -> tuple[str, str]:
    """The lines that open and close the README's block `name`."""
    return (
        f"<!-- {name}: written by `make results` from docs/results/{README_BLOCKS[name]} -->",
        f"<!-- /{name} -->",
    )


def write_into_readme(readme: Path, out_dir: Path) -> list[str]:
    """Replace what lies between each pair of the README's block markers with the report
    file of that block; the names of the blocks written. A README with none of them, or with
    one marker of a block but not one line of each, is refused."""
    text, written = readme.read_text(), []
    for name, file in README_BLOCKS.items():
        begin, end = readme_markers(name)
        if begin not in text and end not in text:
            continue
        if text.count(begin) != 1 or text.count(end) != 1 or text.index(end) < text.index(begin):
            raise ReportError(f"{readme} needs one line {begin} and, below it, one {end}")
        head, rest = text.split(begin)
        _, tail = rest.split(end)
        text = f"{head}{begin}\n{(out_dir / file).read_text()}{end}{tail}"
        written.append(file)
    if not written:
        raise ReportError(f"{readme} has no block to write: a line {readme_markers('table1')[0]}")
    readme.write_text(text)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ail.report",
        description="Table I, Fig. 2, Fig. 3, learning curves and a summary from run folders.",
    )
    parser.add_argument("paths", nargs="+", type=Path, help="run folders or folders above them")
    parser.add_argument("--out", type=Path, required=True, help="folder to write the report to")
    parser.add_argument("--fig3-env", default="bipedalwalker", help="the task of fig3")
    parser.add_argument(
        "--final",
        choices=list(FINALS),
        default=LAST,
        help=f"a run's number: {'; '.join(f'{k}: {v}' for k, v in FINALS.items())}",
    )
    parser.add_argument(
        "--readme",
        type=Path,
        help="also write table1_brief.md and headline_brief.md between this file's markers",
    )
    args = parser.parse_args(argv)
    try:
        report = build_report(args.paths, args.out, args.fig3_env, args.final)
        if args.readme is not None:
            into_readme = write_into_readme(args.readme, args.out)
    except ReportError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    runs, unfinished = report["runs"], report["unfinished"]
    print(
        f"found {len(runs)} runs: {len(runs) - len(unfinished)} finished, "
        f"{len(unfinished)} unfinished"
    )
    for run in runs:
        if not run.finished:
            print(f"unfinished: {shown(run.folder)} ({describe(run)})")
    for folder, why in report["unreadable"]:
        print(f"unreadable: {shown(folder)} ({why})")
    if report["setting"]:
        print(f"Table I: {setting_label(*report['setting'])}, {FINALS[args.final]}")
    for warning in report["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    for note in report["notes"]:
        print(f"note: {note}")
    print(f"wrote {', '.join(report['files'])} to {shown(args.out)}")
    if args.readme is not None:
        print(f"wrote {' and '.join(into_readme)} into {shown(args.readme)}")
    return 0

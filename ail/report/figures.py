"""The report's figures: Fig. 2 (final normalized return against the number of expert
trajectories), Fig. 3 (one task, by algorithm), the learning curves, the budget question's
runs and the README's first sweep. A panel (or a group of
bars) per variant, so that runs of different configs are never drawn as one. Where the paper's
Table I has a value for a cell (GAIL-PPO, 5 expert trajectories), a short line marks it.

Figures are drawn on matplotlib's Agg canvas without pyplot: the report runs headless and leaves
the caller's backend alone.
"""

import math
import textwrap

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ail.metrics import FINAL_WINDOW
from ail.report import aggregate
from ail.report.references import PAPER_EXPERTS, paper_value
from ail.report.runs import (
    FINALS,
    LAST,
    NOTHING_FINISHED,
    TASK_SETTINGS,
    CellKey,
    Run,
    algo_label,
    budget_label,
    reward_order,
    setting_label,
    shape_id,
    shape_label,
    shapes_in_order,
    steps_label,
    summarized,
    user_shapes,
    variant_label,
    variant_order,
)
from ail.report.tables import (
    FIG3_ALGOS,
    HEADLINE,
    HEADLINE_COMMAND,
    budget_milestones,
    column_order,
    fig2_panels,
    headline_cells,
    no_fig3_runs,
    table1_cell_of,
)

# One colour and marker per shape, shared by every figure: the paper's eight first, then a
# user's own shapes (conf/reward/*.yaml) in the order of `reward_order`, cycling after these.
PAPER_STYLES = [
    {"color": color, "marker": marker}
    for color, marker in zip(matplotlib.colormaps["tab10"].colors, "os^vDPX*", strict=False)
]
OTHER_STYLES = [
    {"color": color, "marker": marker, "linestyle": "--"}
    for color, marker in zip(matplotlib.colormaps["Dark2"].colors, "<>phd8H+", strict=True)
]


def shape_style(reward: str) -> dict:
    """A shape's colour and marker (a user's shapes dashed); the same in every figure for the
    same set of shapes."""
    order = reward_order(reward)
    if order[0] == 0:
        return PAPER_STYLES[order[1]]
    others = user_shapes()
    index = others.index(reward) if reward in others else len(others)
    return OTHER_STYLES[index % len(OTHER_STYLES)]


PAPER_MARK = {"marker": "_", "markersize": 12, "markeredgewidth": 2.5, "linestyle": "none"}
PAPER_LABEL = "paper's Table I"
ZERO_ACTION_LINE = Line2D([], [], color="gray", linestyle=":", label="zero-action policy")
TITLE_CHARS_PER_INCH = 8  # of a suptitle at matplotlib's default size (12 pt)


def _panels(count: int, title: str) -> tuple[Figure, list]:
    """A figure with one panel per task (and variant), at most three to a row, as few to a
    row as the rows' count allows (four panels: two by two, not three and one)."""
    rows = math.ceil(count / 3)
    columns = math.ceil(count / rows)
    # As wide as three panels from three on, so two to a row have room for long titles; at
    # least 6.5 inches, so that a single panel still has room for the figure's title.
    width = max(4.3 * min(count, 3), 6.5)
    fig = Figure(figsize=(width, 3.3 * rows + 1.2), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False).ravel()
    for unused in axes[count:]:
        unused.set_visible(False)
    # Wrapped to the figure's width: the constrained layout does not shrink a suptitle, so a
    # long one on a narrow figure was cut at both edges.
    # Each line wrapped on its own: fill() alone would join them ("3000 steps normalized ...").
    chars = int(width * TITLE_CHARS_PER_INCH)
    fig.suptitle("\n".join(textwrap.fill(line, width=chars) for line in title.splitlines()))
    return fig, list(axes[:count])


def _panel_order(keys) -> list[tuple[str, tuple]]:
    """The (env, variant) panels of some cells, in order."""
    return sorted({(k.env, k.variant) for k in keys}, key=lambda p: (p[0], variant_order(p[1])))


def _split_task(task: str) -> tuple[str, str]:
    """A task's env.name, and the env settings telling it apart as a title's next line ('' for
    none): a panel is too narrow for both on one."""
    name, _, settings = task.partition(TASK_SETTINGS)
    return name, f"\n({settings}" if settings else ""


def _panel_title(env: str, variant: tuple, keys) -> str:
    """The task, its budget unless the variant names it, and the variant."""
    name, told = _split_task(env)
    if any(setting == "total_steps" for setting, _ in variant):
        return f"{name}{told}\n{variant_label(variant)}"
    title = f"{name}, {budget_label(keys)}{told}"
    return f"{title}\n{variant_label(variant)}" if variant else title


def _shape_legend(
    fig: Figure, rewards: list[str], bars: bool = False, paper=None, extra=()
) -> None:
    """A legend of the shapes, of the paper's mark when `paper` holds its style, and of the
    `extra` handles."""
    handles = [
        Patch(color=shape_style(r)["color"], label=shape_label(r))
        if bars
        else Line2D([], [], label=shape_label(r), **shape_style(r))
        for r in rewards
    ]
    if paper:
        handles.append(Line2D([], [], label=PAPER_LABEL, **paper))
    handles += list(extra)
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4))


def draw_fig2(
    finals: dict[CellKey, np.ndarray], algo: str, statistic: str, zero_action: dict | None = None
) -> Figure | str:
    """Normalized return against the number of expert trajectories, as the paper's Fig. 2: a
    panel per task (and variant) with runs of more than one count, a line per shape through
    its means over seeds, each seed a dot beside it (the spread of so few seeds is shown, not
    an interval); the paper's Table I value at 5 trajectories in the shape's colour. Needs
    runs of more than one expert count on some task (else the reason it is skipped).
    `zero_action` ({task: scores}): what a policy that always outputs zeros scores there, a
    dotted line, where doing nothing is already a score to beat (reacher)."""
    finals = {key: values for key, values in finals.items() if key.algo == algo}
    panels = fig2_panels(finals)
    if not panels:
        counts = ", ".join(map(str, sorted({key.experts for key in finals}))) or "none"
        return (
            f"no task's {algo_label(algo)} runs hold more than one expert count ({counts}); "
            "Fig. 2 plots several"
        )
    finals = {key: values for key, values in finals.items() if (key.env, key.variant) in panels}
    expert_counts = sorted({key.experts for key in finals})
    rewards = shapes_in_order(key.reward for key in finals)
    fig, axes = _panels(
        len(panels),
        f"{algo_label(algo)}: {FINALS[statistic]} by number of expert trajectories\n"
        "lines: mean over seeds; dots: each seed",
    )
    # Shapes often score alike: a small sideways offset each keeps their seeds apart.
    offset = 0.012 * ((expert_counts[-1] - expert_counts[0]) or 1)
    marked = zero_marked = False
    for ax, (env, variant) in zip(axes, panels, strict=True):
        keys = [key for key in finals if (key.env, key.variant) == (env, variant)]
        for i, reward in enumerate(rewards):
            points = sorted((k for k in keys if k.reward == reward), key=lambda k: k.experts)
            if not points:
                continue
            x = np.array([key.experts for key in points]) + offset * (i - (len(rewards) - 1) / 2)
            style = shape_style(reward)
            ax.plot(x, [finals[key].mean() for key in points], markersize=4, **style)
            for at, key in zip(x, points, strict=True):
                seeds = finals[key]
                ax.scatter(np.full(len(seeds), at), seeds, s=7, color=style["color"], alpha=0.5,
                           linewidths=0, gid="seed")  # fmt: skip
                paper = paper_value(key)
                if paper is not None:
                    ax.plot(at, paper, color=style["color"], gid="paper", **PAPER_MARK)
                    marked = True
        for score in (zero_action or {}).get(env, []):
            ax.axhline(score, color="gray", linestyle=":", linewidth=1.2, gid="zero_action")
            zero_marked = True
        ax.set(title=_panel_title(env, variant, keys), xlabel="expert trajectories")
        ax.set(ylabel="normalized return")
        ax.set_xticks(expert_counts)
        ax.set_xlim(expert_counts[0] - 1, expert_counts[-1] + 1)
        ax.grid(alpha=0.3)
    extra = [ZERO_ACTION_LINE] if zero_marked else []
    _shape_legend(fig, rewards, paper={**PAPER_MARK, "color": "gray"} if marked else None,
                  extra=extra)  # fmt: skip
    return fig


def draw_fig3(finals: dict[CellKey, np.ndarray], env: str, statistic: str) -> Figure | str:
    """One task, 5 expert trajectories: a group of bars per algorithm and variant (the paper's
    four always, empty where none has finished), a bar per shape, a black line on a bar at the
    paper's Table I value."""
    on_task = {
        key: values
        for key, values in finals.items()
        if key.env == env and key.experts == PAPER_EXPERTS
    }
    if not on_task:
        return no_fig3_runs(finals, env)
    finals = on_task
    drawn = {(k.algo, k.variant) for k in finals}
    found = drawn | {(algo, ()) for algo in FIG3_ALGOS if all(a != algo for a, _ in drawn)}
    groups = sorted(found, key=column_order)
    by_bar = {(key.algo, key.variant, key.reward): key for key in finals}
    rewards = shapes_in_order(key.reward for key in finals)
    fig = Figure(figsize=(max(6.0, 2.4 * len(groups) + 1.5), 4.6), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(rewards)
    marked = False
    for i, reward in enumerate(rewards):
        for j, (algo, variant) in enumerate(groups):
            key = by_bar.get((algo, variant, reward))
            if key is None:
                continue
            x = j + width * (i - (len(rewards) - 1) / 2)
            color = shape_style(reward)["color"]
            mean, yerr = _mean_and_range(finals[key])
            ax.bar(x, mean, width, yerr=yerr, capsize=2, color=color)
            paper = paper_value(key)
            if paper is not None:
                ax.hlines(paper, x - width / 2, x + width / 2, color="black", lw=2, gid="paper")
                marked = True
    # The algorithms' budgets differ (the paper's TD3 runs are 1M steps, its PPO runs the
    # task's): each group names its own where they do, the title the one they share otherwise.
    budgets = {
        group: budget_label([key for key in finals if (key.algo, key.variant) == group])
        for group in drawn
    }
    shared = len(set(budgets.values())) == 1
    labels = []
    for algo, variant in groups:
        label = algo_label(algo) + (f"\n{variant_label(variant)}" if variant else "")
        labels.append(label if shared or (algo, variant) not in budgets
                      else f"{label}\n{budgets[algo, variant]}")  # fmt: skip
    ax.set_xticks(range(len(groups)), labels)
    ax.set_xlim(-0.5, len(groups) - 0.5)  # every group's slot whole, an empty one too
    budget = next(iter(budgets.values())) if shared else "each algorithm's budget below it"
    ax.set(
        ylabel="normalized return",
        title=f"{env}, {PAPER_EXPERTS} expert trajectories, {budget}\n"
        f"{FINALS[statistic]}, mean over seeds, bars: the seeds' range",
    )
    ax.axhline(0, color="black", linewidth=0.8)
    ax.grid(axis="y", alpha=0.3)
    paper_style = {"color": "black", "linewidth": 2}
    _shape_legend(fig, rewards, bars=True, paper=paper_style if marked else None)
    return fig


def _mean_and_range(values: np.ndarray) -> tuple[float, list[list[float]]]:
    """A bar's height (the mean over seeds) and its error bar: the seeds' range, which says
    what the runs did without claiming a coverage that a few seeds cannot give."""
    mean = float(np.mean(values))
    return mean, [[mean - float(np.min(values))], [float(np.max(values)) - mean]]


def draw_absorbing(pairs: dict[tuple, dict[str, tuple]], finals, statistic: str) -> Figure:
    """The absorbing-state ablation (see `ail.report.tables.ablation_pairs`): a panel per task
    and algorithm, a pair of bars per shape, without absorbing states (pale) and with them."""
    fig, axes = _panels(len(pairs), f"Absorbing states: {FINALS[statistic]}, mean over seeds, "
                        "bars: the seeds' range")  # fmt: skip
    for ax, ((env, algo, experts, budget), rows) in zip(axes, pairs.items(), strict=True):
        for i, (reward, cells) in enumerate(rows.items()):
            color = shape_style(reward)["color"]
            for offset, key, alpha in zip((-0.2, 0.2), cells, (0.35, 1.0), strict=True):
                if key is None:
                    continue
                mean, yerr = _mean_and_range(finals[key])
                ax.bar(i + offset, mean, 0.4, yerr=yerr, capsize=2, color=color, alpha=alpha)
        ax.set_xticks(range(len(rows)), [shape_id(reward) for reward in rows])
        name, told = _split_task(env)
        ax.set(title=f"{name}, {setting_label(algo, experts)}{told}\n{budget} steps",
               ylabel="normalized return")  # fmt: skip
        ax.axhline(0, color="black", linewidth=0.8)
        ax.grid(axis="y", alpha=0.3)
    handles = [Patch(color="gray", alpha=0.35, label="absorbing=false"),
               Patch(color="gray", label="absorbing=true")]  # fmt: skip
    fig.legend(handles=handles, loc="outside lower center", ncols=2)
    return fig


def align_curves(runs: list[Run]) -> tuple[np.ndarray, np.ndarray]:
    """The runs' normalized-return curves on one step grid, [runs, steps]: the evaluation steps
    inside the range every run covers, each curve interpolated onto them (exact where runs
    share their evaluation steps, as seeds of one config do). Unknown values are skipped."""
    curves = []
    for run in runs:
        known = np.isfinite(run.normalized)
        if known.any():
            curves.append((run.steps[known], run.normalized[known]))
    if not curves:
        return np.array([]), np.empty((0, 0))
    start, end = max(steps[0] for steps, _ in curves), min(steps[-1] for steps, _ in curves)
    grid = np.unique(np.concatenate([steps for steps, _ in curves]))
    grid = grid[(grid >= start) & (grid <= end)]
    return grid, np.array([np.interp(grid, steps, values) for steps, values in curves])


def _aligned(cells: dict[CellKey, list[Run]], chosen) -> dict:
    """{cell: (steps, curves)} of the cells `chosen(key)` keeps, over their finished runs."""
    aligned = {}
    for key, runs in cells.items():
        if chosen(key):
            grid, curves = align_curves([run for run in runs if run.finished])
            if len(grid):
                aligned[key] = grid, curves
    return aligned


def draw_curves(cells: dict[CellKey, list[Run]], setting) -> Figure | str:
    """Normalized return against steps, a panel per task and variant and a line per shape,
    over the finished runs of `setting`: mean over seeds with a band of the seeds' range."""
    if setting is None:
        return NOTHING_FINISHED
    aligned = _aligned(cells, lambda key: (key.algo, key.experts) == setting)
    if not aligned:
        return f"no {setting_label(*setting)} run has a normalized return"
    panels = _panel_order(aligned)
    titles = {
        panel: _panel_title(*panel, [k for k in aligned if (k.env, k.variant) == panel])
        for panel in panels
    }
    return _curve_panels(
        aligned, lambda key: (key.env, key.variant), titles,
        f"Learning curves, {setting_label(*setting)}, {budget_label(aligned)}",
    )  # fmt: skip


def draw_fig3_curves(cells: dict[CellKey, list[Run]], env: str) -> Figure | str:
    """Fig. 3's runs as learning curves: one task, 5 expert trajectories, a panel per
    algorithm (and variant), a line per shape, each panel titled with its budget."""
    aligned = _aligned(cells, lambda key: key.env == env and key.experts == PAPER_EXPERTS)
    if not aligned:
        return no_fig3_runs(cells, env)
    # the bars' order (fig3.png, fig3.md's columns): the paper's four, then any other
    panels = sorted({(k.algo, k.variant) for k in aligned}, key=column_order)
    titles = {}
    for algo, variant in panels:
        keys = [k for k in aligned if (k.algo, k.variant) == (algo, variant)]
        title = f"{algo_label(algo)}, {budget_label(keys)}"
        titles[algo, variant] = f"{title}\n{variant_label(variant)}" if variant else title
    return _curve_panels(
        aligned, lambda key: (key.algo, key.variant), titles,
        f"Fig. 3: {env}, {PAPER_EXPERTS} expert trajectories, by algorithm",
    )  # fmt: skip


def _curve_panels(aligned: dict, panel_of, titles: dict, title: str) -> Figure:
    """A panel per `titles` key (`panel_of(cell)`), a line per shape: mean over seeds with a
    band of the seeds' range."""
    fig, axes = _panels(
        len(titles),
        f"{title}\nnormalized return at each evaluation, mean over seeds, band: the seeds' range",
    )
    for ax, (panel, panel_title) in zip(axes, titles.items(), strict=True):
        keys = [key for key in aligned if panel_of(key) == panel]
        for key in sorted(keys, key=lambda k: reward_order(k.reward)):
            grid, curves = aligned[key]
            low, high = curves.min(axis=0), curves.max(axis=0)
            style = shape_style(key.reward)
            ax.plot(
                grid,
                curves.mean(axis=0),
                markevery=max(len(grid) // 8, 1),
                markersize=4,
                linewidth=1.2,
                **style,
            )
            ax.fill_between(grid, low, high, color=style["color"], alpha=0.2, linewidth=0)
        ax.set(title=panel_title, xlabel="environment steps")
        ax.set(ylabel="normalized return")
        ax.grid(alpha=0.3)
    _shape_legend(fig, shapes_in_order(key.reward for key in aligned))
    return fig


def draw_budget(
    groups: dict[tuple, list[CellKey]],
    cells: dict[CellKey, list[Run]],
    estimates: dict,
    statistic: str,
) -> Figure:
    """The budget question's runs (see `ail.report.tables.budget_groups`): a panel per cell,
    each seed's number under `statistic` had it stopped at each evaluation, the milestones
    budget.md reads, the mean of the Table I cell it runs longer (`estimates`: Table I's
    cells) and the paper's value."""
    panels = [(group, key) for group, keys in groups.items() for key in keys]
    fig, axes = _panels(len(panels), f"Past Table I's budget: each seed's {FINALS[statistic]} "
                        "had it stopped there")  # fmt: skip
    paper_style = {"color": "black", "linestyle": "--", "linewidth": 1.2}
    table1_style = {"linestyle": ":", "linewidth": 1.6}
    milestone_style = {"color": "gray", "linestyle": "-.", "linewidth": 0.9, "alpha": 0.7}
    for ax, ((env, algo, experts, table_budget, total, horizon), key) in zip(
        axes, panels, strict=True
    ):
        color = shape_style(key.reward)["color"]
        for run in sorted((run for run in cells[key] if run.finished), key=lambda r: r.seed):
            stopped_there = [run.final_at(step, statistic) for step in run.steps]
            ax.plot(run.steps, stopped_there, color=color, linewidth=0.9, alpha=0.8)
        for step in budget_milestones(table_budget, total):
            ax.axvline(step, **milestone_style)
        table1 = table1_cell_of(key, estimates, table_budget)
        if table1 is not None:
            ax.axhline(estimates[table1].mean, color=color, **table1_style)
        paper = paper_value(key)
        if paper is not None:
            ax.axhline(paper, **paper_style)
        ax.axhline(1, color="gray", linewidth=0.8)  # the expert
        name, told = _split_task(env)
        title = f"{name} {shape_label(key.reward)}, {experts} experts{told}\n{algo_label(algo)}, "
        title += f"{steps_label(total)} steps, "
        title += f"rate decayed over {steps_label(horizon)}" if horizon else "constant rate"
        ax.set(title=title, xlabel="environment steps", ylabel="normalized return")
        ax.grid(alpha=0.3)
    handles = [
        Line2D([], [], color="gray", label="each seed (in its shape's colour)"),
        Line2D([], [], color="gray", label="Table I cell at its budget (mean)", **table1_style),
        Line2D([], [], label=PAPER_LABEL, **paper_style),
        Line2D([], [], label="milestones of budget.md", **milestone_style),
        Line2D([], [], color="gray", linewidth=0.8, label="the expert"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=3)
    return fig


def draw_headline(cells: dict[CellKey, list[Run]]) -> Figure | str:
    """The README's first sweep as learning curves: each seed, their mean, and the means of
    what headline.md reads it beside (Table I's GAIL-PPO cell of the shape, the TD3 and PPO
    backends on the true reward)."""
    beside = headline_cells(list(cells))
    aligned = _aligned(cells, lambda key: key in beside.values())
    if not aligned:
        return "no finished run of the README's first sweep or of what it is read beside"
    fig = Figure(figsize=(7.5, 4.8), layout="constrained")
    ax = fig.subplots()
    styles = [  # the sweep, Table I's cell, the TD3 and the PPO backend
        {"color": shape_style(HEADLINE["reward"])["color"], "linewidth": 2.0},
        {"color": "gray", "linewidth": 1.4, "linestyle": ":"},
        {"color": "black", "linewidth": 1.4, "linestyle": "--"},
        {"color": "black", "linewidth": 1.0, "linestyle": "-."},
    ]
    for (label, key), style in zip(beside.items(), styles, strict=True):
        if key not in aligned:
            continue
        grid, curves = aligned[key]
        if style is styles[0]:
            for curve in curves:  # each seed of the sweep
                ax.plot(grid, curve, color=style["color"], linewidth=0.6, alpha=0.45)
        ax.plot(grid, curves.mean(axis=0), label=f"{label}, mean of {len(curves)}", **style)
    ax.axhline(1, color="gray", linewidth=0.8)  # the expert
    ax.set(xlabel="environment steps", ylabel="normalized return")
    ax.set_title(f"{HEADLINE_COMMAND}\nthin lines: each seed of the sweep", fontsize=9)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, fontsize=8)
    return fig


def draw_profiles(cells: dict[CellKey, list[Run]], setting, statistic: str) -> Figure | str:
    """Performance profiles of Table I's runs (`ail.report.aggregate`): per shape the fraction
    of runs scoring above each normalized return, with rliable's 95% bands."""
    if setting is None:
        return NOTHING_FINISHED
    scores, tasks, seeds = aggregate.table1_scores(cells, setting, statistic)
    if len(seeds) < 2:
        return "too few seeds shared by Table I's cells for performance profiles"
    profile, profile_ci = aggregate.profiles(scores)
    fig = Figure(figsize=(7.5, 4.6), layout="constrained")
    ax = fig.subplots()
    for shape in scores:
        color = shape_style(shape)["color"]
        ax.plot(aggregate.TAUS, profile[shape], color=color, label=shape_label(shape))
        ax.fill_between(aggregate.TAUS, *profile_ci[shape], color=color, alpha=0.15, linewidth=0)
    ax.set(xlabel="normalized return τ", ylabel="fraction of runs above τ")
    title = (
        f"Performance profiles, {setting_label(*setting)}: {len(tasks)} tasks x {len(seeds)} "
        f"seeds, each run's {FINALS[statistic]}; 95% stratified-bootstrap bands (rliable)"
    )
    ax.set_title(textwrap.fill(title, width=95), fontsize=9)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=4, fontsize=8)
    return fig


LEGEND_COLUMN = 45  # characters of a label that fit half the progress figure's width at 8 pt
LEGEND_ROW = 0.17  # inches a legend row of 8 pt takes


def job_colours(count: int) -> tuple:
    """A colour per job, apart for up to 20 (`ail.status`'s figures)."""
    return matplotlib.colormaps["tab10" if count <= 10 else "tab20"].colors


def draw_progress(curves: dict[str, tuple[np.ndarray, np.ndarray]], budget: int | None,
                  title: str) -> Figure:  # fmt: skip
    """A sweep's jobs as they stand (`ail.status --plot`): each job's evaluations, faint, and
    their running mean over the final statistic's window (what the job would report had it
    stopped there), one colour a job (up to 20); the x axis spans the budget. Long job names
    take a legend column each, and the figure grows with the legend's rows."""
    labels = [f"{name} ({steps[-1]} steps)" for name, (steps, _) in curves.items()]
    columns = 2 if max(map(len, labels)) <= LEGEND_COLUMN else 1
    rows = -(-len(labels) // columns)
    fig = Figure(figsize=(7.5, 4.4 + LEGEND_ROW * rows), layout="constrained")
    ax = fig.subplots()
    colours = job_colours(len(curves))
    for index, (label, (steps, normalized)) in enumerate(zip(labels, curves.values(), strict=True)):
        colour = colours[index % len(colours)]
        first = min(FINAL_WINDOW, len(normalized)) - 1  # the first full window's end
        stopped_there = [summarized(normalized[: i + 1], LAST) for i in range(first, len(steps))]
        ax.plot(steps, normalized, color=colour, linewidth=0.5, alpha=0.35)
        ax.plot(steps[first:], stopped_there, color=colour, linewidth=1.6, label=label)
    ax.axhline(1, color="gray", linewidth=0.8)  # the expert
    if budget:
        ax.set_xlim(0, budget)
    ax.set(xlabel="environment steps", ylabel="normalized return")
    ax.set_title(f"{title}\nthick: mean of the last {FINAL_WINDOW} evaluations", fontsize=9)
    ax.grid(alpha=0.3)
    fig.legend(loc="outside lower center", ncols=columns, fontsize=8)
    return fig


# What `ail.status --signals` draws: a panel per column group of metrics.csv, its columns (the
# first solid, the second dashed) and whether its scale is logarithmic: for the non-negative
# signals that span decades (a penalty, a squared error). A panel none of the jobs logs (approx
# KL for TD3, the absorbing state's reward without absorbing states) is left out.
SIGNAL_PANELS = (
    ("normalized return (evaluation)", ("normalized_return",), False),
    ("return (evaluation)", ("eval_return",), False),
    ("episode length: evaluation, training (dashed)", ("eval_length", "train_length"), False),
    # WGAN's critic output squashed the same way: a score, not a probability
    (
        "sigmoid(logit): expert, policy (dashed)",
        ("discriminator/d_expert", "discriminator/d_policy"),
        False,
    ),
    ("discriminator loss", ("discriminator/loss",), False),
    ("gradient penalty", ("discriminator/gradient_penalty",), True),
    ("shaped reward, mean", ("reward/shaped_mean",), False),
    ("reward divisor: the return's running std", ("reward/return_std",), False),
    ("absorbing state's shaped reward", ("reward/absorbing_shaped",), False),
    ("critic loss", ("rl/critic_loss",), True),
    ("actor loss", ("rl/actor_loss",), False),
    ("approximate KL (PPO)", ("rl/approx_kl",), False),
)


def _logged(job: dict[str, np.ndarray], name: str) -> bool:
    return name in job and bool(np.isfinite(job[name]).any())


def draw_signals(jobs: dict[str, dict[str, np.ndarray]], budget: int | None, title: str) -> Figure:
    """The signals of some jobs (`ail.status --signals`): a panel per group of SIGNAL_PANELS
    that any job logs, a colour per job (as `draw_progress`), each a row of metrics.csv
    (`ail.report.runs.read_metrics`): an evaluation's result, or a training signal's mean since
    the row before; the x axes span the budget."""
    logged = [
        panel
        for panel in SIGNAL_PANELS
        if any(_logged(job, name) for job in jobs.values() for name in panel[1])
    ]
    fig, axes = _panels(
        len(logged), f"{title}\na colour per job; training signals: their mean between evaluations"
    )
    colours = job_colours(len(jobs))
    colour_of = {label: colours[index % len(colours)] for index, label in enumerate(jobs)}
    for ax, (panel_title, names, log_scale) in zip(axes, logged, strict=True):
        for label, job in jobs.items():
            for name, style in zip(names, ("-", "--"), strict=False):
                if _logged(job, name):  # a dot too, for a lone evaluation
                    ax.plot(job["step"], job[name], style, color=colour_of[label], linewidth=0.8,
                            marker=".", markersize=1.5)  # fmt: skip
        if log_scale:
            ax.set_yscale("log")
        if budget:
            ax.set_xlim(0, budget)
        ax.set_title(panel_title, fontsize=9)
        ax.set(xlabel="environment steps")
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], color=colour, label=label) for label, colour in colour_of.items()]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=8)
    return fig

"""The paper's tables and figures (Section V) from run folders.

    python -m ail.report multirun/2025-01-31 runs/hopper --out report/ [--fig3-env bipedalwalker]

Every run folder under the given folders (a `config.yaml` beside a `metrics.csv`) is grouped by
what its config says it ran: task, algorithm, reward shape and number of expert trajectories,
never by folder names. Into --out go:

- table1.md, table1.csv: Table I, the final normalized return of each shape on each task (mean
  over seeds with a 95% percentile-bootstrap interval), and the paper's numbers beside ours;
- fig2.png/.pdf: normalized return against the number of expert trajectories (paper Fig. 2);
- fig3.png/.pdf: one task, a group of bars per algorithm, 5 expert trajectories (paper Fig. 3);
- curves.png: learning curves, mean over seeds with a 95% bootstrap band;
- summary.md: the runs found, unfinished ones by folder, and over all tasks the interquartile
  mean (IQM) per shape and each shape's probability of improvement over R3 positive_log,
  computed as in rliable (Agarwal et al., 2021).

A run's final normalized return is its summary.json's `final_normalized_return` (the mean of
its last 5 evaluations). A run without summary.json is unfinished: it is listed, and left out
of every table and figure. Table I, Fig. 2 and the curves show the paper's GAIL-PPO with 5
expert trajectories where such runs exist (see `choose_setting`). Figures are drawn on
matplotlib's Agg canvas without pyplot: the report runs headless and leaves the caller's
backend alone.
"""

import argparse
import csv
import json
import math
import sys
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np
import yaml
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ail.metrics import FINAL_WINDOW, algo_name
from ail.rewards import PAPER_IDS

PAPER_RESULTS = Path(__file__).with_name("paper_results.csv")
PAPER_ALGO, PAPER_EXPERTS = "gail_ppo", 5  # the setting of the paper's Table I and Fig. 2
BASELINE = "positive_log"  # R3, GAIL's usual reward: what the probability of improvement beats
CONFIDENCE = 0.95
RESAMPLES = 10_000
RNG_SEED = 0  # every interval is drawn from this seed: the same runs give the same report
TABLE1_COLUMNS = "reward paper_id env algo experts mean ci_low ci_high n_seeds".split()
FIGURES = {"fig2": ("png", "pdf"), "fig3": ("png", "pdf"), "curves": ("png",)}
# One colour and marker per shape, shared by every figure.
SHAPE_STYLES = {
    shape: {"color": color, "marker": marker}
    for shape, color, marker in zip(
        PAPER_IDS, matplotlib.colormaps["tab10"].colors, "os^vDPX*", strict=False
    )
}
NO_VALUE = "—"
NOTHING_FINISHED = "no finished run of R1-R8 has a normalized return"

Config = tuple[str, str, str, int]  # (env, algo, reward, experts): what a group of seeds ran


class ReportError(ValueError):
    """Nothing to report on: no run under the given folders, or a folder that does not exist."""


@dataclass(frozen=True)
class Run:
    folder: Path
    env: str
    env_id: str
    algo: str
    reward: str
    experts: int
    seed: int
    total_steps: int
    steps: np.ndarray  # the evaluation steps
    normalized: np.ndarray  # normalized return at each evaluation, NaN where unknown
    final: float | None  # summary.json's final_normalized_return; None while unfinished

    @property
    def finished(self) -> bool:
        return self.final is not None

    @property
    def config(self) -> Config:
        return self.env, self.algo, self.reward, self.experts


@dataclass(frozen=True)
class Cell:
    """A mean over seeds and its bootstrap interval."""

    mean: float
    low: float
    high: float
    n_seeds: int

    def __str__(self) -> str:
        return f"{self.mean:.3f} [{self.low:.3f}, {self.high:.3f}] (n={self.n_seeds})"


# ------------------------------------------------------------------------------ statistics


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


def cell(values: np.ndarray) -> Cell:
    low, high = mean_ci(values)
    return Cell(float(np.mean(values)), float(low), float(high), len(values))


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


# ------------------------------------------------------------------------------ reading runs


def find_run_folders(paths: list[Path]) -> list[Path]:
    """Every folder in or under `paths` holding config.yaml beside metrics.csv."""
    folders = set()
    for path in map(Path, paths):
        if not path.is_dir():
            raise ReportError(f"no such folder: {path}")
        for config in path.rglob("config.yaml"):
            # Hydra's .hydra/config.yaml is the unresolved config of the job folder above it.
            if ".hydra" not in config.parent.parts and (config.parent / "metrics.csv").is_file():
                folders.add(config.parent.resolve())
    return sorted(folders)


def _as_float(value) -> float:
    """NaN for blanks, nulls and anything unparsable (such as a half-written last row)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def read_evaluations(metrics_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """The evaluation steps and the normalized return at each."""
    steps, normalized = [], []
    with open(metrics_csv, newline="") as f:
        for row in csv.DictReader(f):
            step = _as_float(row.get("step"))
            if math.isfinite(step):
                steps.append(int(step))
                normalized.append(_as_float(row.get("normalized_return")))
    return np.array(steps, dtype=np.int64), np.array(normalized, dtype=float)


def load_run(folder: Path) -> Run:
    cfg = OmegaConf.load(folder / "config.yaml")
    steps, normalized = read_evaluations(folder / "metrics.csv")
    summary = folder / "summary.json"
    final = None
    if summary.is_file():
        final = _as_float(json.loads(summary.read_text())["final_normalized_return"])
    return Run(
        folder=folder,
        env=cfg.env.name,
        env_id=cfg.env.get("id", ""),
        algo=algo_name(cfg),
        reward=cfg.reward.name,
        experts=int(cfg.experts),
        seed=int(cfg.seed),
        total_steps=int(cfg.total_steps),
        steps=steps,
        normalized=normalized,
        final=final,
    )


def load_runs(folders: list[Path]) -> tuple[list[Run], list[tuple[Path, str]]]:
    """The runs, and the folders that could not be read with why: listed rather than fatal, so
    that one broken folder does not hide a whole sweep."""
    runs, unreadable = [], []
    for folder in folders:
        try:
            runs.append(load_run(folder))
        except (OSError, KeyError, ValueError, yaml.YAMLError, OmegaConfBaseException) as err:
            unreadable.append((folder, f"{type(err).__name__}: {err}".splitlines()[0]))
    return runs, unreadable


def finals_by_config(runs: list[Run]) -> dict[Config, np.ndarray]:
    """The finite final normalized returns of the finished runs, by what they ran."""
    finals = defaultdict(list)
    for run in runs:
        if run.finished and math.isfinite(run.final):
            finals[run.config].append(run.final)
    return {config: np.array(values) for config, values in sorted(finals.items())}


def choose_setting(finals: dict[Config, np.ndarray]) -> tuple[str, int] | None:
    """The algorithm and expert count of Table I: the paper's (gail_ppo, 5) where such runs
    exist, otherwise the algorithm, then the expert count, with the most finished runs."""
    runs_per_algo = Counter()
    for (_, algo, _, _), values in finals.items():
        runs_per_algo[algo] += len(values)
    if not runs_per_algo:
        return None
    algo = PAPER_ALGO if PAPER_ALGO in runs_per_algo else runs_per_algo.most_common(1)[0][0]
    runs_per_experts = Counter()
    for (_, other, _, experts), values in finals.items():
        if other == algo:
            runs_per_experts[experts] += len(values)
    if PAPER_EXPERTS in runs_per_experts:
        return algo, PAPER_EXPERTS
    return algo, runs_per_experts.most_common(1)[0][0]


def read_paper_results() -> dict[tuple[str, str], str]:
    """The paper's Table I as printed, {(reward, env): value}."""
    with open(PAPER_RESULTS, newline="") as f:
        rows = csv.DictReader(line for line in f if not line.startswith("#"))
        return {(row["reward"], row["env"]): row["normalized_return"] for row in rows}


# ------------------------------------------------------------------------------ labels


def shape_label(reward: str) -> str:
    return f"{PAPER_IDS[reward]} {reward}" if reward in PAPER_IDS else reward


def algo_label(algo: str) -> str:
    return algo.upper().replace("_", "-")


def setting_label(algo: str, experts: int) -> str:
    return f"{algo_label(algo)}, {experts} expert trajector{'y' if experts == 1 else 'ies'}"


def shown(path: Path) -> str:
    """A path relative to the working directory when it lies below it."""
    path, here = Path(path).resolve(), Path.cwd().resolve()
    return str(path.relative_to(here)) if path.is_relative_to(here) else str(path)


def describe(run: Run) -> str:
    last = f"step {run.steps[-1]}" if len(run.steps) else "no evaluation yet"
    return (
        f"{run.env} {run.algo} {shape_label(run.reward)} experts={run.experts} "
        f"seed={run.seed}: {last} of {run.total_steps}"
    )


def _reward_order(reward: str) -> int:
    """Paper order, R1 to R8, then any other reward (the environment's)."""
    return list(PAPER_IDS).index(reward) if reward in PAPER_IDS else len(PAPER_IDS)


def _config_order(config: Config) -> tuple:
    env, algo, reward, experts = config
    return env, algo, _reward_order(reward), experts


def _in_paper_order(rewards) -> list[str]:
    found = set(rewards)
    return [reward for reward in PAPER_IDS if reward in found]


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    return lines + ["| " + " | ".join(map(str, row)) + " |" for row in rows]


# ------------------------------------------------------------------------------ Table I


def table1_cells(finals: dict[Config, np.ndarray], setting) -> dict[tuple[str, str], Cell]:
    """{(reward, env): Cell} of the runs of `setting` (algo, experts), in paper order."""
    cells = {
        (reward, env): cell(values)
        for (env, algo, reward, experts), values in finals.items()
        if (algo, experts) == setting
    }
    return dict(sorted(cells.items(), key=lambda item: _reward_order(item[0][0])))


def write_table1(
    cells: dict[tuple[str, str], Cell], setting, env_ids: dict[str, str], out_dir: Path
) -> None:
    with open(out_dir / "table1.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(TABLE1_COLUMNS)
        for (reward, env), c in cells.items():
            numbers = [f"{value:.6f}" for value in (c.mean, c.low, c.high)]
            writer.writerow([reward, PAPER_IDS[reward], env, *setting, *numbers, c.n_seeds])

    lines = ["# Table I: final normalized return by reward shape", ""]
    if setting is None:
        lines.append(f"No table: {NOTHING_FINISHED}.")
        (out_dir / "table1.md").write_text("\n".join(lines) + "\n")
        return
    algo, experts = setting
    is_papers = setting == (PAPER_ALGO, PAPER_EXPERTS)
    envs = sorted({env for _, env in cells})
    lines += [
        f"**{setting_label(algo, experts)}**"
        + (
            ", the setting of the paper's Table I."
            if is_papers
            else f"; no finished run has the paper's setting, "
            f"{setting_label(PAPER_ALGO, PAPER_EXPERTS)}."
        ),
        "",
        "Each cell: the mean over seeds of a run's final normalized return (the mean of its last "
        f"{FINAL_WINDOW} evaluations), [95% percentile-bootstrap interval of that mean, "
        f"{RESAMPLES} resamples], (n = seeds). {NO_VALUE}: no finished run.",
        "",
    ]
    rows = [
        [shape_label(reward)] + [cells.get((reward, env), NO_VALUE) for env in envs]
        for reward in PAPER_IDS
    ]
    lines += markdown_table(["reward", *envs], rows)

    paper = read_paper_results()
    rows = []
    for reward in PAPER_IDS:
        row = [shape_label(reward)]
        for env in envs:
            ours = cells.get((reward, env))
            row.append(paper.get((reward, env), NO_VALUE))
            row.append(f"{ours.mean:.3f} (n={ours.n_seeds})" if ours else NO_VALUE)
        rows.append(row)
    our_ids = ", ".join(f"{env} {env_ids[env]}" for env in envs if env_ids.get(env))
    lines += [
        "",
        "## The paper's Table I beside ours",
        "",
        "Paper: Wang & Li, *Reward function shape exploration in adversarial imitation "
        "learning*, Table I (GAIL-PPO, 5 expert trajectories, five seeds; MuJoCo -v2 tasks and "
        f"BipedalWalker-v3). Ours: {setting_label(algo, experts)}"
        + (f"; tasks {our_ids}." if our_ids else ".")
        + ("" if is_papers else " Not the paper's setting, so not directly comparable."),
        "",
    ]
    lines += markdown_table(
        ["reward"] + [f"{env} {who}" for env in envs for who in ("paper", "ours")], rows
    )
    (out_dir / "table1.md").write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ figures


def _panels(count: int, title: str) -> tuple[Figure, list]:
    """A figure with one panel per task, three to a row."""
    columns = min(count, 3)
    rows = math.ceil(count / columns)
    # At least 6.5 inches wide, so that a single panel still has room for the title.
    fig = Figure(figsize=(max(4.3 * columns, 6.5), 3.3 * rows + 1.2), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False).ravel()
    for unused in axes[count:]:
        unused.set_visible(False)
    fig.suptitle(title)
    return fig, list(axes[:count])


def _shape_legend(fig: Figure, rewards: list[str], bars: bool = False) -> None:
    handles = [
        Patch(color=SHAPE_STYLES[r]["color"], label=shape_label(r))
        if bars
        else Line2D([], [], label=shape_label(r), **SHAPE_STYLES[r])
        for r in rewards
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4))


def draw_fig2(finals: dict[Config, np.ndarray], algo: str) -> Figure:
    """Normalized return against the number of expert trajectories, a panel per task."""
    finals = {config: values for config, values in finals.items() if config[1] == algo}
    envs = sorted({env for env, _, _, _ in finals})
    expert_counts = sorted({experts for _, _, _, experts in finals})
    rewards = _in_paper_order(reward for _, _, reward, _ in finals)
    fig, axes = _panels(
        len(envs),
        f"{algo_label(algo)}: final normalized return by number of expert trajectories\n"
        "mean over seeds, 95% bootstrap CI",
    )
    # Shapes often score alike: a small sideways offset each keeps their error bars apart.
    offset = 0.012 * ((expert_counts[-1] - expert_counts[0]) or 1)
    for ax, env in zip(axes, envs, strict=True):
        for i, reward in enumerate(rewards):
            counts = [n for n in expert_counts if (env, algo, reward, n) in finals]
            if not counts:
                continue
            cells = [cell(finals[(env, algo, reward, n)]) for n in counts]
            means = np.array([c.mean for c in cells])
            errors = [means - [c.low for c in cells], [c.high for c in cells] - means]
            x = np.array(counts) + offset * (i - (len(rewards) - 1) / 2)
            ax.errorbar(x, means, yerr=errors, capsize=3, markersize=4, **SHAPE_STYLES[reward])
        ax.set(title=env, xlabel="expert trajectories", ylabel="normalized return")
        ax.set_xticks(expert_counts)
        ax.set_xlim(expert_counts[0] - 1, expert_counts[-1] + 1)  # also with a single count
        ax.grid(alpha=0.3)
    _shape_legend(fig, rewards)
    return fig


def draw_fig3(finals: dict[Config, np.ndarray], env: str) -> Figure | str:
    """One task, 5 expert trajectories: a group of bars per algorithm, a bar per shape."""
    finals = {
        config: values
        for config, values in finals.items()
        if config[0] == env and config[3] == PAPER_EXPERTS
    }
    if not finals:
        return f"no finished {env} run with {PAPER_EXPERTS} expert trajectories"
    algos = sorted({algo for _, algo, _, _ in finals})
    rewards = _in_paper_order(reward for _, _, reward, _ in finals)
    fig = Figure(figsize=(max(6.0, 2.4 * len(algos) + 1.5), 4.6), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(rewards)
    for i, reward in enumerate(rewards):
        for j, algo in enumerate(algos):
            if (env, algo, reward, PAPER_EXPERTS) not in finals:
                continue
            c = cell(finals[(env, algo, reward, PAPER_EXPERTS)])
            ax.bar(
                j + width * (i - (len(rewards) - 1) / 2),
                c.mean,
                width,
                yerr=[[c.mean - c.low], [c.high - c.mean]],
                capsize=2,
                color=SHAPE_STYLES[reward]["color"],
            )
    ax.set_xticks(range(len(algos)), [algo_label(algo) for algo in algos])
    ax.set(
        ylabel="normalized return",
        title=f"{env}, {PAPER_EXPERTS} expert trajectories: final normalized return\n"
        "mean over seeds, 95% bootstrap CI",
    )
    ax.axhline(0, color="black", linewidth=0.8)
    ax.grid(axis="y", alpha=0.3)
    _shape_legend(fig, rewards, bars=True)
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


def draw_curves(runs: list[Run], setting) -> Figure | str:
    """Normalized return against steps, a panel per task and a line per shape, over the
    finished runs of `setting`: mean over seeds with a 95% bootstrap band."""
    if setting is None:
        return NOTHING_FINISHED
    by_curve = defaultdict(list)
    for run in runs:
        if run.finished and (run.algo, run.experts) == setting:
            by_curve[(run.env, run.reward)].append(run)
    aligned = {key: align_curves(group) for key, group in sorted(by_curve.items())}
    aligned = {key: (grid, curves) for key, (grid, curves) in aligned.items() if len(grid)}
    if not aligned:
        return f"no {setting_label(*setting)} run has a normalized return"
    envs = sorted({env for env, _ in aligned})
    fig, axes = _panels(
        len(envs),
        f"Learning curves, {setting_label(*setting)}\nmean over seeds, 95% bootstrap band",
    )
    for ax, env in zip(axes, envs, strict=True):
        for reward in _in_paper_order(r for e, r in aligned if e == env):
            grid, curves = aligned[(env, reward)]
            low, high = mean_ci(curves)
            style = SHAPE_STYLES[reward]
            ax.plot(
                grid,
                curves.mean(axis=0),
                markevery=max(len(grid) // 8, 1),
                markersize=4,
                linewidth=1.2,
                **style,
            )
            ax.fill_between(grid, low, high, color=style["color"], alpha=0.2, linewidth=0)
        ax.set(title=env, xlabel="environment steps", ylabel="normalized return")
        ax.grid(alpha=0.3)
    _shape_legend(fig, _in_paper_order(reward for _, reward in aligned))
    return fig


# ------------------------------------------------------------------------------ summary


def aggregate_rows(finals: dict[Config, np.ndarray], setting) -> list[list[str]]:
    """Per shape over all tasks: runs, tasks, IQM and P(shape > R3 positive_log), with 95%
    stratified-bootstrap intervals."""
    by_reward = defaultdict(dict)  # reward -> {env: final normalized returns}
    for (env, algo, reward, experts), values in finals.items():
        if (algo, experts) == setting:
            by_reward[reward][env] = values
    baseline = by_reward.get(BASELINE, {})
    rows = []
    for reward in _in_paper_order(by_reward):
        scores = by_reward[reward]
        value = float(pooled_iqm(list(scores.values())))
        low, high = stratified_bootstrap_ci(pooled_iqm, list(scores.values()))
        paired = [env for env in scores if env in baseline]
        if reward == BASELINE:
            improvement = "(the reference)"
        elif not paired:
            improvement = f"{NO_VALUE} (no task has runs of both)"
        else:
            x, y = [scores[env] for env in paired], [baseline[env] for env in paired]
            p = float(probability_of_improvement(x, y))
            p_low, p_high = stratified_bootstrap_ci(probability_of_improvement, x, y)
            improvement = f"{p:.3f} [{p_low:.3f}, {p_high:.3f}] over {len(paired)} tasks"
        runs = sum(map(len, scores.values()))
        iqm_text = f"{value:.3f} [{low:.3f}, {high:.3f}]"
        rows.append([shape_label(reward), runs, len(scores), iqm_text, improvement])
    return rows


def warnings_about(runs: list[Run]) -> list[str]:
    """What would make an average misleading: one seed counted twice, runs of unequal length."""
    warnings = []
    folders_by_seed = defaultdict(list)
    lengths = defaultdict(set)
    for run in runs:
        if run.finished:
            folders_by_seed[(run.config, run.seed)].append(shown(run.folder))
            lengths[run.config].add(run.total_steps)
    for (config, seed), folders in folders_by_seed.items():
        if len(folders) > 1:
            warnings.append(
                f"{_config_label(config)}: seed {seed} is in {len(folders)} finished runs, all "
                f"counted: {', '.join(folders)}"
            )
    for config, total_steps in lengths.items():
        if len(total_steps) > 1:
            warnings.append(
                f"{_config_label(config)}: runs of total_steps {sorted(total_steps)} are "
                "averaged together"
            )
    return warnings


def _config_label(config: Config) -> str:
    env, algo, reward, experts = config
    return f"{env} {algo} {shape_label(reward)} experts={experts}"


def write_summary(
    paths: list[Path],
    runs: list[Run],
    unreadable: list[tuple[Path, str]],
    finals: dict[Config, np.ndarray],
    setting,
    notes: list[str],
    written: list[str],
    out_dir: Path,
) -> None:
    unfinished = [run for run in runs if not run.finished]
    no_value = [run for run in runs if run.finished and not math.isfinite(run.final)]
    lines = [
        "# Report",
        "",
        f"Folders read: {', '.join(shown(path) for path in paths)}.",
        "",
        f"Runs found: {len(runs)} ({len(runs) - len(unfinished)} finished, {len(unfinished)} "
        f"unfinished){f', and {len(unreadable)} unreadable (listed below)' if unreadable else ''}.",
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

    lines += ["## Over all tasks: Table I's runs", ""]
    if setting is None:
        lines += [f"Nothing to aggregate: {NOTHING_FINISHED}.", ""]
    else:
        lines += [
            f"{setting_label(*setting)}. IQM: the interquartile mean of all runs' final "
            "normalized returns, every task pooled. P(> R3 positive_log): on each task run with "
            "both, the probability that a run with the shape scores above a run with R3 "
            "(Mann-Whitney U / nm, ties counting 1/2), averaged over those tasks. Intervals: "
            f"95% stratified bootstrap, {RESAMPLES} resamples; as in rliable.",
            "",
        ]
        header = ["reward", "runs", "tasks", "IQM [95% CI]", "P(> R3 positive_log) [95% CI]"]
        lines += markdown_table(header, aggregate_rows(finals, setting)) + [""]

    warnings = warnings_about(runs)
    if warnings:
        lines += ["## Warnings", ""] + [f"- {warning}" for warning in warnings] + [""]
    lines += ["## Outputs", ""] + [f"- {name}" for name in written]
    lines += [f"- {note}" for note in notes] + [""]

    seeds = defaultdict(lambda: ([], []))  # config -> (finished seeds, unfinished seeds)
    for run in runs:
        seeds[run.config][0 if run.finished else 1].append(run.seed)
    rows = [
        [env, algo, shape_label(reward), experts, _seed_list(done), _seed_list(running)]
        for (env, algo, reward, experts), (done, running) in sorted(
            seeds.items(), key=lambda item: _config_order(item[0])
        )
    ]
    lines += ["## Runs by config", ""]
    header = ["task", "algorithm", "reward", "experts", "finished seeds", "unfinished seeds"]
    lines += markdown_table(header, rows)

    (out_dir / "summary.md").write_text("\n".join(lines) + "\n")


def _seed_list(seeds: list[int]) -> str:
    return ", ".join(map(str, sorted(seeds))) or NO_VALUE


# ------------------------------------------------------------------------------ entry points


def build_report(paths: list[Path], out_dir: Path, fig3_env: str = "bipedalwalker") -> dict:
    """Read the runs under `paths` and write the report into `out_dir`. Returns what it found:
    runs, unfinished (folders), unreadable ((folder, why) pairs), setting ((algo, experts) of
    Table I, or None), notes (what was skipped and why) and files (the names written)."""
    paths = [Path(path) for path in paths]
    folders = find_run_folders(paths)
    if not folders:
        raise ReportError(f"no runs found under {' '.join(map(str, paths))}")
    runs, unreadable = load_runs(folders)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    # Runs of the environment's reward (plain RL) are listed, but have no place in R1-R8.
    shape_runs = [run for run in runs if run.reward in PAPER_IDS]
    finals = finals_by_config(shape_runs)
    setting = choose_setting(finals)
    env_ids = {run.env: run.env_id for run in shape_runs}
    write_table1(table1_cells(finals, setting), setting, env_ids, out_dir)
    written, notes = ["table1.md", "table1.csv"], []

    figures = {
        "fig2": draw_fig2(finals, setting[0]) if setting else NOTHING_FINISHED,
        "fig3": draw_fig3(finals, fig3_env),
        "curves": draw_curves(shape_runs, setting),
    }
    for name, figure in figures.items():
        if isinstance(figure, str):
            notes.append(f"{name} skipped: {figure}")
            continue
        for extension in FIGURES[name]:
            figure.savefig(out_dir / f"{name}.{extension}", dpi=150)
            written.append(f"{name}.{extension}")
    # A figure skipped this time must not leave an earlier report's version behind.
    for name, extensions in FIGURES.items():
        for stale in {f"{name}.{extension}" for extension in extensions} - set(written):
            (out_dir / stale).unlink(missing_ok=True)

    written.append("summary.md")
    write_summary(paths, runs, unreadable, finals, setting, notes, written, out_dir)
    return {
        "runs": runs,
        "unfinished": [run.folder for run in runs if not run.finished],
        "unreadable": unreadable,
        "setting": setting,
        "notes": notes,
        "files": written,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ail.report",
        description="Table I, Fig. 2, Fig. 3, learning curves and a summary from run folders.",
    )
    parser.add_argument("paths", nargs="+", type=Path, help="run folders or folders above them")
    parser.add_argument("--out", type=Path, required=True, help="folder to write the report to")
    parser.add_argument("--fig3-env", default="bipedalwalker", help="the task of fig3")
    args = parser.parse_args(argv)
    try:
        report = build_report(args.paths, args.out, args.fig3_env)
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
        print(f"Table I: {setting_label(*report['setting'])}")
    for note in report["notes"]:
        print(f"note: {note}")
    print(f"wrote {', '.join(report['files'])} to {shown(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

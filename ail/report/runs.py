"""Run folders read back, and grouped into cells by what they ran.

A run folder holds `config.yaml` (the resolved config) beside `metrics.csv`; `summary.json`
marks it finished. Runs share a cell, as seeds of one result, only when their whole config is
equal except for the keys that do not change results (`IGNORED_KEYS`).
Where the runs of one task, algorithm, reward and expert count differ in other keys, each config
is a cell of its own, told apart by its variant: the values of the keys that differ (for
example `total_steps=2000` and `total_steps=20000`). Keys of the env config that differ
between the runs of one env name make other tasks rather than variants: such a task is named
with them (`ant (include_cfrc_ext_in_observation=false)` beside plain `ant`), a column of its
own in every table, so that a task's rows stay those of every other task.
"""

import csv
import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ail import CONF_DIR, compat
from ail.config import ADDED_KEYS, SEED_NEUTRAL_KEYS, env_kwargs, flatten
from ail.files import sha256_of
from ail.metrics import COLUMNS, FINAL_WINDOW, algo_name
from ail.rewards import PAPER_IDS
from ail.run_folder import CONFIG, METRICS, SUMMARY, job_folders

IGNORED_KEYS = SEED_NEUTRAL_KEYS  # the seeds of one cell may differ in these
ENV_REWARD = "env"  # the environment's own reward (plain RL): not a shape
REWARD_CONF = CONF_DIR / "reward"  # a shape's YAML, with its formula
LAST = f"last{FINAL_WINDOW}"
# DOIL's own plots (plot_reward.py) draw each run's sliding mean over its last 30 evaluations,
# and keep the window's value at the run's end: the mean of its last 30 evaluations.
DOIL_WINDOW = 30
DOIL = f"last{DOIL_WINDOW}"
WINDOWS = {LAST: FINAL_WINDOW, DOIL: DOIL_WINDOW}
# What a run's single number can be (`--final`), and how tables and figures name it.
FINALS = {
    LAST: f"final normalized return (mean of the last {FINAL_WINDOW} evaluations)",
    "best": "best normalized return (the highest evaluation)",
    DOIL: f"DOIL's plotted return (mean of the last {DOIL_WINDOW} evaluations)",
}
NOTHING_FINISHED = "no finished run of R1-R8 has a normalized return"
INPUT_FILES = (CONFIG, METRICS, SUMMARY)  # what inputs.json checksums
ABSENT = "(absent)"  # the value of a key a config does not have
TASK_KEYS = "env."  # the config keys that say what the task is
TASK_SETTINGS = " ("  # opens the settings of a task's name: `ant (include_cfrc_ext_...=false)`


class ReportError(ValueError):
    """Nothing to report on: no run under the given folders, or a folder that does not exist."""


@dataclass(frozen=True)
class Run:
    """One run folder, read back."""

    folder: Path
    env: str
    env_label: str  # the gymnasium id and its gym.make kwargs (task_label)
    algo: str
    reward: str
    experts: int
    seed: int
    total_steps: int
    table_budget: int | None  # its task's Table I budget (env.budget); None where unset
    settings: dict[str, str]  # every config key that can change results, flattened, as text
    demonstrations_root: str | None  # where its expert data (and metadata) came from
    steps: np.ndarray  # the evaluation steps
    normalized: np.ndarray  # normalized return at each evaluation, NaN where unknown
    recorded_final: float | None  # summary.json's final_normalized_return; None while unfinished
    # the libraries it ran with: each recorded segment's (summary.json's `segments`, or its
    # `provenance` alone where it has none); empty where none was recorded
    versions: tuple[dict, ...] = ()
    # summary.json's sha256 of the expert data it imitated; None where not recorded
    demonstrations_sha256: str | None = None

    @property
    def absorbing(self) -> bool:
        """Whether it ran with absorbing states (the ablation; never in Table I's cells)."""
        return self.settings.get("absorbing") == "true"

    @property
    def extended(self) -> bool:
        """Whether it trained past its task's Table I budget (the budget question,
        `+experiment=budget`; any run whose total_steps exceed env.budget): read at milestones
        in budget.md, never a cell of Table I."""
        return self.table_budget is not None and self.total_steps > self.table_budget

    @property
    def finished(self) -> bool:
        return self.recorded_final is not None

    @property
    def what(self) -> tuple[str, str, str, int]:
        """(env, algo, reward, experts): what its config names, before any other key."""
        return self.env, self.algo, self.reward, self.experts

    def final(self, statistic: str) -> float:
        """The run's number under `statistic` (a key of FINALS), NaN where unknown: the mean of
        its last FINAL_WINDOW evaluations (as summary.json's final_normalized_return), its best
        evaluation, or the mean of its last DOIL_WINDOW."""
        return summarized(self.normalized, statistic)

    def final_at(self, step: int, statistic: str) -> float:
        """Its number under `statistic` had it been a run of `step` total steps: its
        evaluations up to the first at or past `step` (where such a run makes its last, its
        final rollout overshooting the budget); NaN where it has not got there."""
        last = int(np.searchsorted(self.steps, step))  # the first evaluation at or past it
        if last == len(self.steps):
            return math.nan
        return summarized(self.normalized[: last + 1], statistic)

    def steps_to(self, level: float, statistic: str) -> int | None:
        """The first evaluation step at which its number under `statistic`, had it ended
        there (`final_at`), is `level` or more; None where that never happens. Under "best"
        that is its first evaluation at `level` or above."""
        for last, step in enumerate(self.steps):
            if summarized(self.normalized[: last + 1], statistic) >= level:
                return int(step)
        return None


def summarized(normalized: np.ndarray, statistic: str) -> float:
    """A run's evaluations' normalized returns as one number (see `Run.final`)."""
    if statistic in WINDOWS:
        tail = normalized[-WINDOWS[statistic] :]
        return float(tail.mean()) if len(tail) else math.nan
    if statistic == "best":
        known = normalized[np.isfinite(normalized)]
        return float(known.max()) if len(known) else math.nan
    raise ValueError(f"unknown statistic {statistic!r}: expected one of {', '.join(FINALS)}")


@dataclass(frozen=True)
class CellKey:
    """What the runs of one cell ran."""

    env: str  # the task: its config's env.name, and any env settings telling it apart (task_name)
    algo: str
    reward: str
    experts: int
    variant: tuple[tuple[str, str], ...]  # (key, value) of the keys telling it from the others
    total_steps: int  # its budget (a key of the config, so one per cell)
    # With absorbing states: a cell of its own beside the one without, never a variant of it,
    # so that Table I's cells keep their labels when the ablation's runs are read too.
    absorbing: bool = False
    extended: bool = False  # past its task's Table I budget (Run.extended): likewise
    # Its task's Table I budget (env.budget), which decides whether the paper's value compares
    # with it; not part of what a cell is (every run of a task has the same).
    table_budget: int | None = field(default=None, compare=False)

    @property
    def apart(self) -> bool:
        """Whether it is one of the cells kept out of Table I and the figures (the ablation's,
        the budget question's): each has its own table."""
        return self.absorbing or self.extended

    @property
    def budget_only(self) -> bool:
        """Whether its variant names at most its budget: the plain config of its task,
        algorithm, reward and expert count, run for some number of steps."""
        return all(name == "total_steps" for name, _ in self.variant)

    @property
    def env_name(self) -> str:
        """Its config's env.name: the expert data it imitates, the paper's column."""
        return env_name_of(self.env)

    @property
    def variant_label(self) -> str:
        return variant_label(self.variant)

    @property
    def label(self) -> str:
        label = f"{self.env} {self.algo} {shape_label(self.reward)} experts={self.experts}"
        label += " absorbing" if self.absorbing else ""
        label += " extended" if self.extended else ""
        return f"{label} ({self.variant_label})" if self.variant else label

    @property
    def order(self) -> tuple:
        return (
            self.env,
            self.algo,
            self.absorbing,
            self.extended,
            reward_order(self.reward),
            self.experts,
            variant_order(self.variant),
        )


# ------------------------------------------------------------------------------ reading runs


def find_run_folders(paths: list[Path]) -> list[Path]:
    """Every folder in or under `paths` holding config.yaml beside metrics.csv."""
    folders = set()
    for path in map(Path, paths):
        if not path.is_dir():
            raise ReportError(f"no such folder: {path}")
        folders |= {f.resolve() for f in job_folders(path) if (f / METRICS).is_file()}
    return sorted(folders)


def _as_float(value) -> float:
    """NaN for blanks, nulls and anything unparsable (such as a half-written last row)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def read_metrics(metrics_csv: Path, names: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The columns `names` of a metrics.csv and its `step` (every column by default: those of
    `ail.metrics.COLUMNS` always, NaN-filled where the file lacks one, as a damaged or foreign
    file may), a row per evaluation with a step: `step` as integers, every other column as
    floats, NaN where blank or unparsable (a signal the run does not log, a half-written last
    row). Naming the columns spares parsing the others (`ail.status` reads hundreds of files)."""
    with open(metrics_csv, newline="") as f:
        reader = csv.DictReader(f)
        rows = [row for row in reader if math.isfinite(_as_float(row.get("step")))]
        if names is None:
            names = (*COLUMNS, *(reader.fieldnames or []))
    names = dict.fromkeys(("step", *names))
    columns = {name: np.array([_as_float(row.get(name)) for row in rows]) for name in names}
    columns["step"] = columns["step"].astype(np.int64)
    return columns


def read_evaluations(metrics_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """The evaluation steps and the normalized return at each."""
    columns = read_metrics(metrics_csv, ("normalized_return",))
    return columns["step"], columns["normalized_return"]


def _flatten(tree: dict) -> dict[str, str]:
    """{"discriminator.lr": "0.0003", ...}: every leaf of a nested config, its value as text,
    and the keys added since it was saved at the value it ran with (`ADDED_KEYS`)."""
    leaves = {**ADDED_KEYS, **flatten(tree)}
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in leaves.items()}


def _changes_results(key: str) -> bool:
    return key not in IGNORED_KEYS


def _optional_int(value) -> int | None:
    return None if value is None else int(value)


def task_label(env: DictConfig) -> str:
    """The gymnasium id, with the `gym.make` kwargs a run made it with, e.g.
    "Ant-v5 (include_cfrc_ext_in_observation=False)"."""
    given = ", ".join(f"{key}={value}" for key, value in sorted(env_kwargs(env).items()))
    return f"{env.get('id', '')} ({given})" if given else env.get("id", "")


def load_run(folder: Path) -> Run:
    cfg = OmegaConf.create(compat.load_yaml_config(folder / CONFIG))
    settings = _flatten(OmegaConf.to_container(cfg, resolve=True))
    steps, normalized = read_evaluations(folder / METRICS)
    summary = folder / SUMMARY
    recorded, versions, data = None, (), None
    if summary.is_file():
        written = json.loads(summary.read_text())
        recorded = _as_float(written["final_normalized_return"])
        segments = written.get("segments") or [{"provenance": written.get("provenance")}]
        provenances = [segment["provenance"] or {} for segment in segments]  # None: unrecorded
        versions = tuple(p["versions"] for p in provenances if p.get("versions"))
        data = written.get("demonstrations_sha256")
    return Run(
        folder=folder,
        env=cfg.env.name,
        env_label=task_label(cfg.env),
        algo=algo_name(cfg),
        reward=cfg.reward.name,
        experts=int(cfg.experts),
        seed=int(cfg.seed),
        total_steps=int(cfg.total_steps),
        table_budget=_optional_int(OmegaConf.select(cfg, "env.budget")),
        settings={key: value for key, value in settings.items() if _changes_results(key)},
        demonstrations_root=OmegaConf.select(cfg, "demonstrations.root"),
        steps=steps,
        normalized=normalized,
        recorded_final=recorded,
        versions=versions,
        demonstrations_sha256=data,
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


def input_listing(paths: list[Path]) -> list[dict]:
    """Every run folder under `paths` (as `shown`) with the sha256 of each of INPUT_FILES, null
    where absent: what inputs.json records, to check a report against the runs it came from."""
    return [
        {
            "folder": shown(folder),
            **{
                name: sha256_of(folder / name) if (folder / name).is_file() else None
                for name in INPUT_FILES
            },
        }
        for folder in find_run_folders(paths)
    ]


# ------------------------------------------------------------------------------ cells


def keys_that_differ(configs) -> set[str]:
    """The keys whose values differ among `configs` (dicts), a key a config lacks counted as
    ABSENT."""
    configs = list(configs)
    keys = set().union(*configs) if configs else set()
    return {k for k in keys if len({config.get(k, ABSENT) for config in configs}) > 1}


def group_cells(runs: list[Run]) -> dict[CellKey, list[Run]]:
    """The runs by cell, in the order of CellKey.order. A variant names the keys outside
    `env.` that differ between the configs of some task, algorithm, reward and expert count
    (the same keys for every cell, so that rows line up), and leaves out any of them a config
    does not have. The `env.` keys that differ between the runs of one env name, whatever
    they ran, name its tasks instead (`task_name`): the same config is the same task in
    every cell."""
    configs = defaultdict(set)  # run.what -> the distinct configs run with it
    env_settings = defaultdict(set)  # env name -> the distinct env settings of its runs
    for run in runs:
        configs[run.what, run.absorbing, run.extended].add(tuple(sorted(run.settings.items())))
        told = {(k, v) for k, v in run.settings.items() if k.startswith(TASK_KEYS)}
        env_settings[run.env].add(tuple(sorted(told)))
    label_keys = set()
    for group in configs.values():
        label_keys |= keys_that_differ(dict(config) for config in group)
    label_keys = {key for key in label_keys if not key.startswith(TASK_KEYS)}
    task_keys = {env: keys_that_differ(map(dict, group)) for env, group in env_settings.items()}
    cells = defaultdict(list)
    for run in runs:
        told = [(k, run.settings[k]) for k in sorted(task_keys[run.env]) if k in run.settings]
        variant = tuple((k, run.settings[k]) for k in sorted(label_keys) if k in run.settings)
        key = CellKey(
            task_name(run.env, told), *run.what[1:], variant, run.total_steps, run.absorbing,
            run.extended, run.table_budget,
        )  # fmt: skip
        cells[key].append(run)
    return dict(sorted(cells.items(), key=lambda item: item[0].order))


def finals_by_cell(cells: dict[CellKey, list[Run]], statistic: str) -> dict[CellKey, np.ndarray]:
    """The finite numbers under `statistic` of each cell's finished runs; cells without any
    are left out."""
    finals = {}
    for key, runs in cells.items():
        values = [run.final(statistic) for run in runs if run.finished]
        values = [value for value in values if math.isfinite(value)]
        if values:
            finals[key] = np.array(values)
    return finals


def warnings_about(cells: dict[CellKey, list[Run]]) -> list[str]:
    """What a reader of the tables must know: runs of one task, algorithm, reward and expert
    count kept apart because their configs differ; one seed counted twice; runs of other
    libraries or other expert data pooled in one cell; a summary.json whose final normalized
    return is not its metrics.csv's."""
    warnings = []
    split = defaultdict(list)
    for key in cells:
        split[(key.env, key.algo, key.reward, key.experts, key.absorbing, key.extended)].append(key)
    for (env, algo, reward, experts, *_), keys in split.items():
        if len(keys) > 1:
            differing = sorted({k for key in keys for k, _ in key.variant})
            parts = [
                f"{key.variant_label or 'none of them set'} ({_runs(cells[key])})" for key in keys
            ]
            warnings.append(
                f"{env} {algo} {shape_label(reward)} experts={experts}: configs differ in "
                f"{', '.join(differing)}, so the runs are {len(keys)} cells: {'; '.join(parts)}"
            )
    for key, runs in cells.items():
        folders_by_seed = defaultdict(list)
        for run in runs:
            if run.finished:
                folders_by_seed[run.seed].append(shown(run.folder))
        for seed, folders in folders_by_seed.items():
            if len(folders) > 1:
                warnings.append(
                    f"{key.label}: seed {seed} is in {len(folders)} finished runs, all counted: "
                    f"{', '.join(folders)}"
                )
    for key, runs in cells.items():
        # a run resumed on other installs mixes them too: each of its segments counts
        mixed = mixed_versions([v for run in runs if run.finished for v in run.versions])
        if mixed:
            warnings.append(
                f"{key.label}: its runs (or a resumed run's segments) ran with different "
                f"libraries ({mixed}); seeds of different installs agree statistically, not "
                "bitwise"
            )
    for key, runs in cells.items():
        data = sorted({r.demonstrations_sha256 for r in runs if r.finished} - {None})
        if len(data) > 1:
            warnings.append(
                f"{key.label}: its runs imitated different expert data (sha256 "
                f"{' / '.join(sha[:12] + '…' for sha in data)}): its task was re-recorded "
                "between them, so they are not seeds of one result"
            )
    for runs in cells.values():
        for run in runs:
            evaluations = len(run.steps)
            if run.finished and evaluations < FINAL_WINDOW:
                warnings.append(
                    f"{shown(run.folder)}: {evaluations} evaluation(s), fewer than "
                    f"{FINAL_WINDOW}: its final normalized return is the mean of those"
                )
            if run.finished and not _same(run.recorded_final, run.final(LAST)):
                warnings.append(
                    f"{shown(run.folder)}: summary.json's final_normalized_return "
                    f"{run.recorded_final} is not the mean of metrics.csv's last {FINAL_WINDOW} "
                    f"evaluations ({run.final(LAST)}); the tables use metrics.csv"
                )
    return warnings


def mixed_versions(recorded: list[dict]) -> str:
    """The libraries whose versions differ among `recorded` (each a run segment's versions), as
    'mujoco 4.0.1 / 4.1.0'; '' where they agree."""
    names = sorted({name for versions in recorded for name in versions})
    differing = []
    for name in names:
        seen = sorted({str(versions.get(name)) for versions in recorded})
        if len(seen) > 1:
            differing.append(f"{name} {' / '.join(seen)}")
    return ", ".join(differing)


def _runs(runs: list[Run]) -> str:
    return f"{len(runs)} run{'' if len(runs) == 1 else 's'}"


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


# ------------------------------------------------------------------------------ labels


def shape_label(reward: str) -> str:
    """`R8 sqrt` for the paper's shapes; a user's own shape by its name and the formula of its
    conf/reward/<name>.yaml (`tanh: tanh(x)`), where that file is found."""
    if reward in PAPER_IDS:
        return f"{PAPER_IDS[reward]} {reward}"
    formula = None if reward == ENV_REWARD else shape_formula(reward)
    return f"{reward}: {formula}" if formula else reward


def shape_id(reward: str) -> str:
    """The short label of an axis tick: `R8`, or a user's shape by its name."""
    return PAPER_IDS.get(reward, reward)


@cache
def user_shapes() -> list[str]:
    """The reward shapes of conf/reward/ besides the paper's (and the environment's reward)."""
    names = {path.stem for path in REWARD_CONF.glob("*.yaml")}
    return sorted(names - set(PAPER_IDS) - {ENV_REWARD})


@cache
def shape_formula(reward: str) -> str | None:
    path = REWARD_CONF / f"{reward}.yaml"
    if not path.is_file():
        return None
    formula = (yaml.safe_load(path.read_text()) or {}).get("formula")
    return str(formula) if formula else None


def algo_label(algo: str) -> str:
    return algo.upper().replace("_", "-")


def setting_label(algo: str, experts: int) -> str:
    return f"{algo_label(algo)}, {experts} expert trajector{'y' if experts == 1 else 'ies'}"


def steps_label(steps: int) -> str:
    """10000000 -> 10M, 1500000 -> 1.5M, 12000 -> 12k."""
    return f"{steps / 1e6:g}M" if steps >= 1_000_000 else f"{steps / 1e3:g}k"


def budget_label(keys) -> str:
    """The budget of some cells: `12000 steps`, or the range when they differ."""
    budgets = sorted({key.total_steps for key in keys})
    if not budgets:
        return "no budget"
    if len(budgets) == 1:
        return f"{budgets[0]} steps"
    return f"{budgets[0]}-{budgets[-1]} steps"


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


def reward_order(reward: str) -> tuple[int, int | str]:
    """Paper order, R1 to R8; then a user's own shapes by name; then the environment's reward."""
    if reward in PAPER_IDS:
        return 0, list(PAPER_IDS).index(reward)
    return (2, "") if reward == ENV_REWARD else (1, reward)


def task_name(env: str, settings) -> str:
    """A task as the report names it: its env.name, and the env settings (key, value) telling
    it from another task of that name, kwargs named as gym.make takes them: `ant
    (include_cfrc_ext_in_observation=false)`."""
    if not settings:
        return env
    told = ", ".join(
        f"{key.removeprefix(TASK_KEYS).removeprefix('kwargs.')}={value}" for key, value in settings
    )
    return f"{env}{TASK_SETTINGS}{told})"


def env_name_of(task: str) -> str:
    """The env.name of a task's name (`task_name`)."""
    return task.split(TASK_SETTINGS)[0]


def variant_label(variant: tuple[tuple[str, str], ...]) -> str:
    """`total_steps=2000, discriminator.lr=0.001`; empty for no variant."""
    return ", ".join(f"{key}={value}" for key, value in variant)


def variant_order(variant: tuple[tuple[str, str], ...]) -> tuple:
    """Variants by their values, numbers as numbers (total_steps=4000 before 12000)."""
    order = []
    for name, value in variant:
        try:
            order.append((name, 0, float(value), ""))
        except ValueError:
            order.append((name, 1, 0.0, value))
    return tuple(order)


def shapes_in_order(rewards) -> list[str]:
    """The reward shapes among `rewards` (not the environment's reward), in `reward_order`."""
    return sorted(set(rewards) - {ENV_REWARD}, key=reward_order)

"""Where each job of a sweep stands, read from its folder; runs nothing, and writes nothing
but the figures that `--plot` and `--signals` ask for.

python -m ail.status +experiment=headline                     # the preset's 5 jobs
python -m ail.status reward=sqrt algo=wgail_td3 seed=0,1,2    # an ad-hoc sweep (-m optional)
python -m ail.status +experiment=headline --plot now.png      # and each job's curve so far
python -m ail.status +experiment=headline --signals sig.png   # and its training signals
python -m ail.status multirun/fig3                            # every job folder below it
python -m ail.status --unfinished [multirun]                  # every unfinished job below it
python -m ail.status                                          # the same, below multirun/

One line a job: its state, the step of its last evaluation and its budget, that evaluation's
normalized return and the mean of the last 5 (the run's final value had it ended there), its
rate over the last evaluations (steps per second while it ran: the time a run was stopped does
not count, and the median of the intervals' rates leaves out one that a pause stretched; TD3's
uniform warm-up counts only until an interval of learning is there) and the time left at that
rate (`after warm-up` while no interval learned), the step an unfinished job resumes from (its
checkpoint.pt's, or its `checkpoint.portable_dir` copy's; `none`: it starts again from step 0,
as on a machine that does not hold its checkpoint), and how long ago its metrics.csv was last
written (a running job writes it at every evaluation). Then the totals.
A folder, or `--unfinished` with one, reads no sweep's config: it finds every job folder below
the folder (a config.yaml outside Hydra's .hydra/), or with `--unfinished` every one unfinished
or failed, and shows them by sweep folder.
"""

import itertools
import statistics
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from pickle import UnpicklingError

import numpy as np
from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

from ail import run_folder
from ail.cli import exit_with
from ail.config import job_folder_name, one_line
from ail.formats import FormatError
from ail.metrics import FINAL_WINDOW
from ail.report.runs import LAST, read_metrics, summarized
from ail.sweep import counted_jobs, jobs_of, named_sweep_dir, sweep_config, without_multirun_flags

# The rate: the median of the rates between the last 11 evaluations (20k steps by default),
# so one interval a pause or a burst of other work stretched does not set it.
RATE_ROWS = 10
# The totals' summed rate counts only the jobs that look running: their metrics.csv written
# within this many evaluation intervals at their rate, and at least this long ago at most (a
# stopped job's last rate is no share of what the machine does now).
RUNNING_WITHIN_INTERVALS = 5
RUNNING_WITHIN_MIN_S = 300
UNFINISHED = "--unfinished"
OPEN_STATES = ("unfinished", "failed")  # what --unfinished lists
FINISHED_STATES = ("finished", "resumed")  # a summary.json answers for them
UNREADABLE = "unreadable"


@dataclass
class JobStatus:
    folder: Path
    state: str  # run_folder.job_status's
    step: int | None = None  # the last evaluation's
    total_steps: int | None = None
    normalized_return: float | None = None
    last5_normalized: float | None = None  # the mean of the last FINAL_WINDOW evaluations'
    steps_per_s: float | None = None  # the median rate between the last RATE_ROWS + 1 evaluations
    updated_s_ago: float | None = None  # since metrics.csv was last written
    evaluation_interval_s: float | None = None  # its last evaluation interval at that rate
    # An open job's checkpoint.pt's step; None: it has none; UNREADABLE: it cannot be read.
    resumes_from: int | str | None = None
    # No evaluation interval yet began after TD3's uniform warm-up (`rl.start_steps`), whose
    # rate, ~20x the learning's, is then the only one: it gives no time left.
    warming_up: bool = False

    @property
    def open(self) -> bool:
        return self.state in OPEN_STATES

    @property
    def shown_state(self) -> str:
        """The state as the table and the plot's legend say it: a job that finished after a
        resume is finished, not still going."""
        return "finished (resumed)" if self.state == "resumed" else self.state

    @property
    def steps_left(self) -> int:
        if self.state in FINISHED_STATES or self.total_steps is None:
            return 0
        return self.total_steps - (self.step or 0)

    @property
    def looks_running(self) -> bool:
        """Whether an open job's metrics.csv was written as recently as a running job's is
        (RUNNING_WITHIN_INTERVALS)."""
        if not self.open or self.updated_s_ago is None or self.evaluation_interval_s is None:
            return False
        within = RUNNING_WITHIN_INTERVALS * self.evaluation_interval_s
        return self.updated_s_ago <= max(within, RUNNING_WITHIN_MIN_S)

    @property
    def eta_s(self) -> float | None:
        if not self.steps_left or not self.steps_per_s or self.warming_up:
            return None
        return self.steps_left / self.steps_per_s


def job_status(folder: Path, now: float | None = None) -> JobStatus:
    """What `folder`'s files say of its run (see `ail.run_folder`)."""
    status = JobStatus(folder, run_folder.job_status(folder))
    if status.state in FINISHED_STATES:  # its summary says what its config.yaml would
        status.total_steps = run_folder.read_summary(folder).get("steps")
    config = run_folder.saved_config(folder) if status.open else None
    if config is not None:
        status.total_steps = config.get("total_steps")
    portable_dir = ((config or {}).get("checkpoint") or {}).get("portable_dir")
    checkpoint = run_folder.find_checkpoint(folder, portable_dir) if status.open else None
    if checkpoint is not None:
        try:
            status.resumes_from = run_folder.checkpoint_step(checkpoint)
        except (OSError, RuntimeError, EOFError, KeyError, UnpicklingError, FormatError):
            status.resumes_from = UNREADABLE  # its resume will say why, in one line
    metrics = folder / run_folder.METRICS
    if not metrics.exists():
        return status
    columns = read_metrics(metrics, ("normalized_return", "time"))
    status.updated_s_ago = (time.time() if now is None else now) - metrics.stat().st_mtime
    steps, normalized = columns["step"], columns["normalized_return"]
    if not len(steps):
        return status
    status.step, status.normalized_return = int(steps[-1]), float(normalized[-1])
    if len(steps) >= FINAL_WINDOW:  # the report's final statistic, as the report computes it
        status.last5_normalized = summarized(normalized, LAST)
    points = [(0, 0.0)] if len(steps) == 1 else []
    recent = slice(-(RATE_ROWS + 1), None)
    points += list(zip(steps[recent].tolist(), columns["time"][recent].tolist(), strict=True))
    intervals = [
        (before, (step - before) / (seconds - earlier))
        for (before, earlier), (step, seconds) in itertools.pairwise(points)
        if seconds > earlier
    ]
    learning_from = ((config or {}).get("rl") or {}).get("start_steps") or 0
    learning = [rate for before, rate in intervals if before >= learning_from]
    rates = learning or [rate for _, rate in intervals]
    if rates:
        status.steps_per_s = statistics.median(rates)
        status.evaluation_interval_s = (points[-1][0] - points[-2][0]) / status.steps_per_s
        status.warming_up = status.open and not learning
    return status


def duration(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def lines(jobs: list[JobStatus]) -> list[str]:
    """The table of `jobs` and the line of totals."""
    header = ("job", "state", "step", "of", "normalized", "last 5", "steps/s", "time left",
              "resumes from", "updated")  # fmt: skip
    rows = [
        (
            job.folder.name,
            job.shown_state,
            "-" if job.step is None else str(job.step),
            "-" if job.total_steps is None else str(job.total_steps),
            normalized_text(job.normalized_return),
            normalized_text(job.last5_normalized),
            "-" if job.steps_per_s is None else f"{job.steps_per_s:.1f}",
            "after warm-up" if job.warming_up else duration(job.eta_s),
            resumes_from_text(job),
            "-" if job.updated_s_ago is None else duration(job.updated_s_ago) + " ago",
        )
        for job in jobs
    ]
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    table = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
             for row in [header, *rows]]  # fmt: skip
    return [*table, totals(jobs)]


def normalized_text(value: float | None) -> str:
    """`-` where unknown: before an evaluation, or on a task without the expert's anchors."""
    return "-" if value is None or not np.isfinite(value) else f"{value:.3f}"


def resumes_from_text(job: JobStatus) -> str:
    if not job.open:
        return "-"
    return "none" if job.resumes_from is None else str(job.resumes_from)


def totals(jobs: list[JobStatus]) -> str:
    """The line of totals under a table of `jobs`: how many in each state, the steps left,
    when the slowest ends, when all of them would at the summed rates of the jobs that look
    running (`JobStatus.looks_running`: the machine's throughput now, if a finished job's share
    goes to the others), and how many open jobs have no checkpoint to resume from."""
    count = Counter("finished" if j.state == "resumed" else j.state for j in jobs)
    states = ", ".join(
        f"{count[s]} {s}" for s in ("finished", "unfinished", "failed", "not started") if count[s]
    )
    left = sum(job.steps_left for job in jobs)
    of = " of the started jobs" if count["not started"] else ""  # a budget is in config.yaml
    etas = [job.eta_s for job in jobs if job.eta_s is not None]
    last = f"; the slowest ends in {duration(max(etas))} at its rate" if etas else ""
    open_jobs = [job for job in jobs if job.steps_left]  # a job not started has no budget here
    running = [job.steps_per_s for job in open_jobs if job.looks_running]
    if warming := sum(1 for job in open_jobs if job.warming_up):
        last = f"; time left once the {warming} in TD3's uniform warm-up learn"
    elif len(open_jobs) > 1 and running:
        summed = sum(running)
        whose = "their summed rates"
        if len(running) < len(open_jobs):
            whose = f"the summed rates of the {len(running)} still writing evaluations"
        last += (
            f", all of them in {duration(left / summed)} at {whose} ({summed:.0f} steps/s) if "
            "a finished job's share goes to the rest"
        )
    restarting = sum(1 for job in jobs if job.open and job.resumes_from is None)
    again = f"; {restarting} without a checkpoint start again from step 0" if restarting else ""
    return f"{counted_jobs(len(jobs))}: {states}; {left} steps left{of}{last}{again}"


def sweeps_below(
    root: Path, now: float | None = None, states: tuple[str, ...] | None = None
) -> dict[Path, list[JobStatus]]:
    """The job folders below `root` (each a config.yaml outside Hydra's .hydra/) whose run's
    state is one of `states` (every state where None), by the sweep folder above each; a
    ValueError for no such folder."""
    if not root.is_dir():
        raise ValueError(f"no such folder: {root}")
    sweeps = defaultdict(list)
    for folder in run_folder.job_folders(root):
        if states is None or run_folder.job_status(folder) in states:  # the others stay unread
            sweeps[folder.parent].append(job_status(folder, now))
    return dict(sweeps)


def print_below(root: Path, states: tuple[str, ...] | None, plots: dict[str, Path]) -> int:
    """Each sweep folder's jobs below `root` in `states` (`sweeps_below`), then the totals
    over all of them, and the figures `plots` asks for of those jobs."""
    try:
        sweeps = sweeps_below(root, time.time(), states)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    if not sweeps:
        print(f"no {'unfinished or failed job' if states else 'job folder'} below {root}")
        return 0
    for folder, statuses in sweeps.items():
        print(f"sweep {folder}:")
        print("\n".join(lines(statuses)))
    every = [status for statuses in sweeps.values() for status in statuses]
    print(f"{len(sweeps)} sweep folder{'s' * (len(sweeps) > 1)}, {totals(every)}")
    return print_plots(plots, root, every)


def print_unfinished(argv: list[str]) -> int:
    """`--unfinished [FOLDER]` (multirun/ by default): each sweep's unfinished jobs, then the
    totals over all of them."""
    rest = [a for a in argv if a != UNFINISHED]
    if len(rest) > 1 or any(a.startswith("-") for a in rest):
        print(f"error: {UNFINISHED} takes one folder and nothing else, e.g. "
              f"python -m ail.status {UNFINISHED} multirun", file=sys.stderr)  # fmt: skip
        return 1
    return print_below(Path(rest[0] if rest else "multirun"), OPEN_STATES, {})


def is_folder(argument: str) -> bool:
    """Whether a command-line argument names a folder: a Hydra override has a `=` (a key's
    deletion starts with `~`)."""
    return "=" not in argument and not argument.startswith(("~", "-"))


def started_jobs(jobs: list[JobStatus]) -> dict[str, dict[str, np.ndarray]]:
    """{job's name and state: its metrics.csv's columns} of the jobs with an evaluation."""
    started = {}
    for job in jobs:
        metrics = job.folder / run_folder.METRICS
        if metrics.exists():
            columns = read_metrics(metrics)
            if len(columns["step"]):
                started[f"{job.folder.name}, {job.shown_state}"] = columns
    return started


def plot(flag: str, folder: Path, jobs: list[JobStatus], out: Path) -> str:
    """The figure of `flag` (PLOTS) of the started jobs drawn to `out`: `--plot` each one's
    normalized return (`ail.report.figures.draw_progress`), `--signals` its training signals
    (`draw_signals`). The line that says what was written; a ValueError says why nothing was."""
    from ail.report.figures import draw_progress, draw_signals  # matplotlib: only for a plot

    started = started_jobs(jobs)
    if not started:
        raise ValueError(f"nothing to plot: no job in {folder} has an evaluation yet")
    budget = max((job.total_steps for job in jobs if job.total_steps), default=None)
    if flag == "--plot":
        curves = {name: (columns["step"], columns["normalized_return"])
                  for name, columns in started.items()}  # fmt: skip
        figure = draw_progress(curves, budget, f"sweep {folder}")
    else:
        figure = draw_signals(started, budget, f"sweep {folder}: training signals")
    try:
        figure.savefig(out, dpi=120)
    except (OSError, ValueError) as err:  # a missing folder, an unknown image format
        raise ValueError(f"cannot write the plot {out}: {one_line(err)}") from None
    return f"wrote {out}: {len(started)} of {counted_jobs(len(jobs))}"


# The figures a sweep's status can also draw: each flag, and a file it could write.
PLOTS = {"--plot": "progress.png", "--signals": "signals.png"}


def plot_options(argv: list[str]) -> tuple[list[str], dict[str, Path]]:
    """`argv` without the PLOTS flags and their paths (`--plot PATH` or `--plot=PATH`), and
    {flag: path} of those given."""
    rest, outs = [], {}
    items = iter(argv)
    for item in items:
        flag = item.split("=", 1)[0]
        if flag in PLOTS:
            out = next(items, "") if item == flag else item.split("=", 1)[1]
            if not out or out.startswith("-"):
                raise ValueError(f"{flag} needs a file to write, e.g. {flag} {PLOTS[flag]}")
            outs[flag] = Path(out)
        else:
            rest.append(item)
    return rest, outs


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__.strip())
        return 0
    if UNFINISHED in argv:
        return print_unfinished(argv)
    try:
        argv, plots = plot_options(argv)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    given = without_multirun_flags(argv)
    if not given and plots:  # a figure is of one sweep, which the defaults' is not meant as
        flag = next(iter(plots))
        print(f"error: {flag} draws one sweep: name it, e.g. python -m ail.status "
              f"+experiment=headline {flag} {PLOTS[flag]}", file=sys.stderr)  # fmt: skip
        return 1
    if not given:  # no sweep named: where every open job stands
        return print_unfinished([UNFINISHED])
    if folders := [a for a in given if is_folder(a)]:
        if len(given) > 1:
            print(f"error: a folder ({folders[0]}) stands alone, without overrides: e.g. "
                  f"python -m ail.status {folders[0]}", file=sys.stderr)  # fmt: skip
            return 1
        return print_below(Path(folders[0]), None, plots)
    try:
        named = [a for a in named_sweep_dir(["-m", *given]) if a != "-m"]
        cfg = sweep_config(named)
        folder, jobs = Path(cfg.hydra.sweep.dir), jobs_of(cfg.hydra.sweeper.params, named)
    except (HydraException, OmegaConfBaseException, ValueError) as err:
        print(f"error: {one_line(err)}", file=sys.stderr)
        return 1
    now = time.time()
    statuses = [job_status(folder / job_folder_name(job), now) for job in jobs]
    print(f"sweep {folder}:")
    for line in lines(statuses):
        print(line)
    return print_plots(plots, folder, statuses)


def print_plots(plots: dict[str, Path], folder: Path, jobs: list[JobStatus]) -> int:
    """Each figure of `plots` ({flag: path}) of `jobs` drawn (`plot`), its line printed; 1 on
    the first that cannot be, with its error line."""
    for flag, out in plots.items():
        try:
            print(plot(flag, folder, jobs, out))
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    exit_with(lambda: main(sys.argv[1:]))

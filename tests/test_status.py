import csv
import json
import math
import os
import time

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg

from ail import formats, run_folder
from ail.metrics import COLUMNS
from ail.report.figures import SIGNAL_PANELS, draw_progress, draw_signals
from ail.status import OPEN_STATES, job_status, lines, main, plot, sweeps_below
from tests.commands import run_commands


def make_run(folder, total_steps, rows, finished=False, signals=None):
    """A run folder as training leaves it: `rows` of (step, cumulative running time in s,
    normalized return); `signals`: {metrics.csv column: its value in each row}."""
    folder.mkdir(parents=True)
    (folder / run_folder.CONFIG).write_text(f"total_steps: {total_steps}\nseed: 0\n")
    with open(folder / run_folder.METRICS, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, restval="")
        writer.writeheader()
        for index, (step, seconds, norm) in enumerate(rows):
            logged = {name: values[index] for name, values in (signals or {}).items()}
            writer.writerow({"step": step, "time": seconds, "normalized_return": norm, **logged})
    if finished:
        (folder / run_folder.SUMMARY).write_text(json.dumps({"steps": total_steps}))
    return folder


def test_an_unfinished_run_reads_as_its_step_its_recent_rate_and_the_time_left(tmp_path):
    # 2000 steps every 100 s of running time at first, then every 20 s: the rate is the last
    # 10 evaluations' (a slow start, as TD3's warm-up is fast, does not count: its 12 intervals
    # outnumber the 10 fast ones, so the median of all would be the slow rate)
    rows = [(2000 * i, 100.0 * i, 0.01 * i) for i in range(1, 13)]
    rows += [(24_000 + 2000 * i, 1200.0 + 20.0 * i, 0.5) for i in range(1, 11)]
    folder = make_run(tmp_path / "seed=0", 100_000, rows)
    status = job_status(folder)
    assert (status.state, status.step, status.total_steps) == ("unfinished", 44_000, 100_000)
    assert status.normalized_return == 0.5
    assert status.steps_per_s == pytest.approx(100.0)  # 20k steps in 200 s
    assert status.eta_s == pytest.approx(560.0)  # 56k steps left
    assert 0 <= status.updated_s_ago < 60


def test_td3s_warm_up_gives_a_rate_but_no_time_left_until_an_interval_learned(tmp_path):
    """TD3's uniform warm-up (its first rl.start_steps) runs ~20x as fast as its learning: an
    interval that began in it counts for the rate only while no other is there, and then no
    time left is given, in the job's row or the totals."""

    def td3_run(name, rows):
        folder = make_run(tmp_path / name, 100_000, rows)
        config = folder / run_folder.CONFIG
        config.write_text(config.read_text() + "rl:\n  start_steps: 6000\n")
        return job_status(folder)

    warm_up = [(2000 * i, 1.0 * i, 0.0) for i in range(1, 4)]  # 2000 steps/s to step 6000
    status = td3_run("seed=0", warm_up)
    assert status.warming_up and status.steps_per_s == pytest.approx(2000.0)
    assert status.eta_s is None
    assert "after warm-up" in lines([status])[1]
    assert "steps left; time left once the 1 in TD3's uniform warm-up learn;" in lines([status])[-1]
    # the intervals from step 6000 on learn: 2000 steps in 20 s, the warm-up's left out
    learned = td3_run("seed=1", [*warm_up, (8000, 23.0, 0.1), (10_000, 43.0, 0.2)])
    assert not learned.warming_up and learned.steps_per_s == pytest.approx(100.0)
    assert learned.eta_s == pytest.approx(900.0)  # 90k steps left
    assert "the slowest ends in 15 min at its rate" in lines([learned])[-1]
    both = lines([status, learned])[-1]  # the learning job's time left is no one's for both
    assert both == (
        "2 jobs: 2 unfinished; 184000 steps left; time left once the 1 in TD3's uniform "
        "warm-up learn; 2 without a checkpoint start again from step 0"
    )


def test_the_last_5_column_is_the_mean_of_the_last_five_evaluations(tmp_path):
    rows = [
        (2000 * i, 10.0 * i, value) for i, value in enumerate([0.9, 0.1, 0.2, 0.3, 0.4, 1.0], 1)
    ]
    status = job_status(make_run(tmp_path / "seed=0", 100_000, rows))
    assert status.normalized_return == 1.0 and status.last5_normalized == pytest.approx(0.4)
    assert lines([status])[1].split()[4:6] == ["1.000", "0.400"]


def test_a_job_without_a_normalized_return_reads_as_a_dash_and_its_rate(tmp_path):
    """A task without the expert's anchors writes nan as its normalized return (the table said
    `nan`); a blank or a half-written last row reads as unknown too (they raised ValueError)."""
    rows = [(2000 * i, 20.0 * i, math.nan) for i in range(1, 7)]
    status = job_status(make_run(tmp_path / "seed=0", 100_000, rows))
    assert status.step == 12_000 and status.steps_per_s == pytest.approx(100.0)
    assert lines([status])[1].split()[2:7] == ["12000", "100000", "-", "-", "100.0"]
    rows = [(2000 * i, 20.0 * i, 0.5) for i in range(1, 7)] + [(14_000, "", "")]
    status = job_status(make_run(tmp_path / "seed=1", 100_000, rows))
    assert status.step == 14_000 and status.steps_per_s == pytest.approx(100.0)
    assert lines([status])[1].split()[2:7] == ["14000", "100000", "-", "-", "100.0"]


@pytest.mark.parametrize("text", ["", "step\n", "step,time\n2000,20\n"])
def test_an_empty_or_foreign_metrics_csv_reads_as_a_job_without_its_values(tmp_path, text):
    folder = make_run(tmp_path / "seed=0", 100_000, [])
    (folder / run_folder.METRICS).write_text(text)
    status = job_status(folder)
    assert status.normalized_return is None or math.isnan(status.normalized_return)
    assert lines([status])[1].split()[4:6] == ["-", "-"]


def test_a_pause_inside_one_interval_does_not_set_the_rate(tmp_path):
    # 2000 steps every 20 s, but a SIGSTOP held the process for 30 min within one interval:
    # the running time counts it, the median of the intervals' rates does not
    rows = [(2000 * i, 20.0 * i, 0.5) for i in range(1, 12)]
    rows = [(step, seconds + (1800.0 if step >= 12_000 else 0.0), n) for step, seconds, n in rows]
    status = job_status(make_run(tmp_path / "seed=0", 100_000, rows))
    assert status.steps_per_s == pytest.approx(100.0)
    assert status.eta_s == pytest.approx(780.0)  # 78k steps left


def test_a_finished_run_has_nothing_left_and_a_folder_without_metrics_no_step(tmp_path):
    done = job_status(make_run(tmp_path / "a", 4000, [(2000, 10.0, 0.3), (4000, 20.0, 0.9)], True))
    assert (done.state, done.step, done.steps_left, done.eta_s) == ("finished", 4000, 0, None)
    assert done.steps_per_s == pytest.approx(200.0)
    (tmp_path / "b").mkdir()
    started = job_status(tmp_path / "b")  # killed before its first evaluation
    assert (started.state, started.step, started.eta_s) == ("unfinished", None, None)
    assert job_status(tmp_path / "c").state == "not started"


def test_a_job_finished_after_a_resume_reads_as_finished_in_the_table_and_the_legend(
    tmp_path, monkeypatch
):
    done = make_run(tmp_path / "seed=0", 4000, [(2000, 10.0, 0.3), (4000, 20.0, 0.9)], True)
    (done / run_folder.SUMMARY).write_text(json.dumps({"steps": 4000, "resumed_from_step": 2048}))
    status = job_status(done)
    assert status.state == "resumed" and status.steps_left == 0
    assert lines([status])[1].split()[:4] == ["seed=0", "finished", "(resumed)", "4000"]
    drawn = {}
    monkeypatch.setattr("ail.report.figures.draw_progress",
                        lambda curves, *_: drawn.update(curves) or plt.figure())  # fmt: skip
    plot("--plot", tmp_path, [status], tmp_path / "now.png")
    assert list(drawn) == ["seed=0, finished (resumed)"]


def test_a_finished_runs_budget_comes_from_its_summary_and_unfinished_skips_it(tmp_path):
    """A finished job's config.yaml is not read (at ~50 ms a file, the record's hundreds of
    folders made `--unfinished` take half a minute): its summary holds the budget."""
    done = make_run(tmp_path / "sweep" / "seed=0", 4000, [(4000, 20.0, 0.9)], finished=True)
    (done / run_folder.CONFIG).write_text("total_steps: [unclosed\n")  # would fail to parse
    assert (job_status(done).state, job_status(done).total_steps) == ("finished", 4000)
    make_run(tmp_path / "sweep" / "seed=1", 4000, [(2000, 10.0, 0.5)])
    (unfinished,) = sweeps_below(tmp_path, states=OPEN_STATES)[tmp_path / "sweep"]
    assert (unfinished.folder.name, unfinished.total_steps) == ("seed=1", 4000)


def test_the_totals_line_counts_the_states_and_the_steps_left(tmp_path):
    runs = [
        make_run(tmp_path / "seed=0", 10_000, [(2000, 10.0, 0.2), (4000, 20.0, 0.4)]),
        make_run(tmp_path / "seed=1", 10_000, [(2000, 10.0, 0.2), (4000, 50.0, 0.1)]),
        make_run(tmp_path / "seed=2", 4000, [(4000, 20.0, 1.0)], finished=True),
        tmp_path / "seed=3",
    ]
    torch.save(formats.stamped({"counters": {"steps": 3072}}), runs[0] / run_folder.CHECKPOINT)
    table = lines([job_status(run) for run in runs])
    header = ["job", "state", "step", "of", "normalized", "last", "5", "steps/s", "time", "left",
              "resumes", "from", "updated"]  # fmt: skip
    assert table[0].split() == header
    # fewer than 5 evaluations: no mean of the last 5
    first = ["seed=0", "unfinished", "4000", "10000", "0.400", "-", "200.0"]
    assert table[1].split()[:7] == first
    assert table[1].split()[9] == "3072"  # its checkpoint's step, not its last evaluation's
    assert table[2].split()[6:10] == ["50.0", "2", "min", "none"]  # 6000 steps at 2000 / 40 s
    assert table[3].split()[:3] == ["seed=2", "finished", "4000"]
    assert table[3].split()[7:9] == ["-", "-"]  # no time left, and nothing to resume from
    assert table[4].split()[:3] == ["seed=3", "not", "started"]
    assert table[-1] == (
        "4 jobs: 1 finished, 2 unfinished, 1 not started; 12000 steps left of the started "
        "jobs; the slowest ends in 2 min at its rate, all of them in 48 s at their summed "
        "rates (250 steps/s) if a finished job's share goes to the rest; 1 without a "
        "checkpoint start again from step 0"
    )


def test_the_summed_rate_leaves_out_a_job_that_stopped_writing_evaluations(tmp_path):
    """A stopped job's last rate is no share of what the machine does now: at 200 steps/s its
    2000-step intervals are 10 s, so an hour without a row is a stop."""
    runs = [
        make_run(tmp_path / f"seed={seed}", 10_000, [(2000, 10.0, 0.2), (4000, 20.0, 0.4)])
        for seed in range(3)
    ]
    now = time.time()
    os.utime(runs[2] / run_folder.METRICS, (now - 3600, now - 3600))
    statuses = [job_status(run, now) for run in runs]
    assert [status.looks_running for status in statuses] == [True, True, False]
    assert statuses[0].evaluation_interval_s == pytest.approx(10.0)
    assert lines(statuses)[-1] == (
        "3 jobs: 3 unfinished; 18000 steps left; the slowest ends in 30 s at its rate, all of "
        "them in 45 s at the summed rates of the 2 still writing evaluations (400 steps/s) if "
        "a finished job's share goes to the rest; 3 without a checkpoint start again from step 0"
    )
    os.utime(runs[1] / run_folder.METRICS, (now - 250, now - 250))  # within RUNNING_WITHIN_MIN_S
    assert job_status(runs[1], now).looks_running
    for run in runs[:2]:
        os.utime(run / run_folder.METRICS, (now - 3600, now - 3600))
    assert "summed" not in lines([job_status(run, now) for run in runs])[-1]  # none running


def test_a_job_without_its_own_checkpoint_resumes_from_its_portable_copy(tmp_path):
    folder = make_run(tmp_path / "seed=0", 10_000, [(2000, 10.0, 0.2)])
    portable = tmp_path / "portable"
    portable.mkdir()
    torch.save(formats.stamped({"counters": {"steps": 1536}}), portable / run_folder.CHECKPOINT)
    config = folder / run_folder.CONFIG
    config.write_text(config.read_text() + f"checkpoint:\n  portable_dir: {portable}\n")
    assert job_status(folder).resumes_from == 1536


def test_a_checkpoint_that_cannot_be_read_is_said_to_be_so(tmp_path):
    folder = make_run(tmp_path / "seed=0", 10_000, [(2000, 10.0, 0.2)])
    (folder / run_folder.CHECKPOINT).write_bytes(b"not a checkpoint")
    status = job_status(folder)
    assert status.resumes_from == "unreadable"
    assert lines([status])[-1].endswith("at its rate")  # not counted as starting again


def test_the_command_reads_a_presets_folders(tmp_path, capsys):
    make_run(tmp_path / "seed=1", 1_000_000, [(2000, 100.0, 0.1), (4000, 200.0, 0.2)])
    assert main(["+experiment=headline", f"hydra.sweep.dir={tmp_path}"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"sweep {tmp_path}:"
    assert [line.split()[:2] for line in out[2:7]] == [
        ["seed=0", "not"], ["seed=1", "unfinished"], ["seed=2", "not"], ["seed=3", "not"],
        ["seed=4", "not"],
    ]  # fmt: skip
    assert out[-1].startswith("5 jobs: 1 unfinished, 4 not started; 996000 steps left")


def test_an_ad_hoc_sweep_reads_its_named_folder_in_a_process_of_its_own(tmp_path):
    """As the README's command runs it: a new process, where nothing registered the config
    schemas before `ail.status` composes the sweep's folder name."""
    args = ["reward=sqrt", "algo=wgail_td3", "-m", "seed=0,1"]
    (result,) = run_commands([("ail.status", args, tmp_path)])
    assert result.returncode == 0, result.stderr[-1500:]
    assert result.stdout.splitlines()[0] == "sweep multirun/sweeps/algo=wgail_td3,reward=sqrt:"


def test_plot_draws_each_started_jobs_curve_over_the_budget(tmp_path, capsys):
    rows = [(2000 * i, 10.0 * i, 0.1 * i) for i in range(1, 8)]
    make_run(tmp_path / "seed=1", 1_000_000, rows)
    make_run(tmp_path / "seed=3", 1_000_000, rows[:2])
    (tmp_path / "seed=4").mkdir()  # started, killed before its first evaluation
    out = tmp_path / "now.png"
    assert main(["+experiment=headline", f"hydra.sweep.dir={tmp_path}", "--plot", str(out)]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"wrote {out}: 2 of 5 jobs"
    assert out.read_bytes().startswith(b"\x89PNG")

    steps = np.array([row[0] for row in rows])
    normalized = np.array([row[2] for row in rows])
    ax = draw_progress({"seed=1": (steps, normalized)}, 1_000_000, "sweep").axes[0]
    raw, running = ax.get_lines()[:2]
    assert np.array_equal(raw.get_ydata(), normalized)
    # the mean of the last 5 evaluations, from the 5th on: 0.3 at step 10000 ... 0.5 at 14000
    assert np.allclose(running.get_xdata(), steps[4:])
    assert np.allclose(running.get_ydata(), [0.3, 0.4, 0.5])
    assert ax.get_xlim() == (0, 1_000_000)


def test_a_plot_of_many_long_named_jobs_keeps_its_legend_inside_and_each_colour_apart():
    names = [f"algo={a},reward={r},seed={s}, unfinished" for a in ("gail_td3", "wgail_td3")
             for r in ("positive_log", "negative_log") for s in range(3)]  # fmt: skip
    steps = np.arange(1, 8) * 2000
    fig = draw_progress({n: (steps, steps / 1e4) for n in names}, 1_000_000, "sweep fig3")
    canvas = FigureCanvasAgg(fig)
    canvas.draw()  # the layout places the legend
    (legend,), renderer = fig.legends, canvas.get_renderer()
    box, page = legend.get_window_extent(renderer), fig.bbox
    assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0
    means = fig.axes[0].get_lines()[1::2]
    assert len({line.get_color() for line in means}) == 12


@pytest.mark.parametrize(
    "plot, message",
    [
        (["--plot"], "--plot needs a file to write"),
        (["--plot="], "--plot needs a file to write"),
        (["--plot={tmp}/nowhere/now.png"], "cannot write the plot {tmp}/nowhere/now.png"),
        (["--plot", "{tmp}/now.xyz"], "cannot write the plot {tmp}/now.xyz: Format 'xyz'"),
        (["--signals"], "--signals needs a file to write, e.g. --signals signals.png"),
        (["--signals", "{tmp}/sig.xyz"], "cannot write the plot {tmp}/sig.xyz: Format 'xyz'"),
    ],
)
def test_a_plot_that_cannot_be_written_is_one_error_line(tmp_path, capsys, plot, message):
    make_run(tmp_path / "seed=0", 1_000_000, [(2000, 10.0, 0.1)])
    args = [a.format(tmp=tmp_path) for a in plot]
    assert main(["+experiment=headline", f"hydra.sweep.dir={tmp_path}", *args]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {message.format(tmp=tmp_path)}"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed=0"]


def test_signals_draw_a_panel_per_logged_signal_in_one_colour_per_job(tmp_path, capsys):
    """A TD3 job logs no approx KL and, without absorbing states, no absorbing reward: those
    panels are left out; a job that logs fewer signals is in the panels of those it logs."""
    signals = {"eval_length": [900.0, 1000.0], "train_length": [800.0, 700.0],
               "discriminator/d_expert": [0.7, 0.8], "discriminator/d_policy": [0.3, 0.6],
               "rl/critic_loss": [2.0, 0.5]}  # fmt: skip
    rows = [(2000, 20.0, 0.1), (4000, 40.0, 0.2)]
    make_run(tmp_path / "seed=0", 1_000_000, rows, signals=signals)
    make_run(tmp_path / "seed=1", 1_000_000, rows)
    out, drawn = tmp_path / "sig.png", {}
    assert main(["+experiment=headline", f"hydra.sweep.dir={tmp_path}", "--signals", str(out)]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"wrote {out}: 2 of 5 jobs"
    assert out.read_bytes().startswith(b"\x89PNG")
    with pytest.MonkeyPatch.context() as patch:  # what main hands the signals figure
        patch.setattr("ail.report.figures.draw_signals",
                      lambda jobs, *_: drawn.update(jobs) or plt.figure())  # fmt: skip
        assert (
            main(["+experiment=headline", f"hydra.sweep.dir={tmp_path}", f"--signals={out}"]) == 0
        )
    assert list(drawn) == ["seed=0, unfinished", "seed=1, unfinished"]
    assert np.array_equal(drawn["seed=0, unfinished"]["rl/critic_loss"], [2.0, 0.5])

    fig = draw_signals(drawn, 1_000_000, "sweep")
    axes = [ax for ax in fig.axes if ax.get_visible()]
    titles = {title: names for title, names, _ in SIGNAL_PANELS}
    assert [titles[ax.get_title()] for ax in axes] == [
        ("normalized_return",), ("eval_length", "train_length"),
        ("discriminator/d_expert", "discriminator/d_policy"), ("rl/critic_loss",),
    ]  # fmt: skip
    returns, lengths, discriminator, critic = axes
    legend = fig.legends[0]
    assert [text.get_text() for text in legend.get_texts()] == list(drawn)
    first, second = (handle.get_color() for handle in legend.legend_handles)
    assert first != second
    assert [line.get_color() for line in returns.get_lines()] == [first, second]  # both jobs
    for ax in (lengths, discriminator, critic):  # seed=0's alone, solid then dashed
        assert [line.get_color() for line in ax.get_lines()] == [first] * len(ax.get_lines())
    assert [line.get_linestyle() for line in lengths.get_lines()] == ["-", "--"]
    assert np.array_equal(discriminator.get_lines()[1].get_ydata(), [0.3, 0.6])
    assert critic.get_yscale() == "log" and critic.get_xlim() == (0, 1_000_000)


@pytest.mark.parametrize("flag", ["--plot", "--signals"])
def test_a_plot_without_a_sweep_named_is_one_error_line(tmp_path, capsys, flag):
    """Not the defaults' one-job sweep: `python -m ail.status` alone lists every open job."""
    assert main([flag, str(tmp_path / "x.png")]) == 1
    assert capsys.readouterr().err == (
        f"error: {flag} draws one sweep: name it, e.g. python -m ail.status +experiment=headline "
        f"{flag} {'progress.png' if flag == '--plot' else 'signals.png'}\n"
    )
    assert not (tmp_path / "x.png").exists()


def test_a_plot_of_a_sweep_without_evaluations_says_so(tmp_path, capsys):
    out = tmp_path / "now.png"
    assert main(["+experiment=headline", f"hydra.sweep.dir={tmp_path}", f"--plot={out}"]) == 1
    assert capsys.readouterr().err == (
        f"error: nothing to plot: no job in {tmp_path} has an evaluation yet\n"
    )
    assert not out.exists()


def test_unfinished_lists_every_open_job_below_a_folder_by_sweep(tmp_path, capsys):
    """Finished jobs and Hydra's own .hydra/config.yaml are not listed; a failed job is."""
    make_run(tmp_path / "headline" / "seed=0", 10_000, [(2000, 10.0, 0.2)])
    make_run(tmp_path / "headline" / "seed=1", 10_000, [(10_000, 50.0, 0.9)], finished=True)
    make_run(tmp_path / "headline" / "seed=1" / ".hydra", 10_000, [(2000, 10.0, 0.2)])
    failed = make_run(tmp_path / "sweeps" / "defaults" / "defaults", 4000, [(2000, 10.0, 0.1)])
    (failed / run_folder.ERROR).write_text("Traceback ...")
    assert main(["--unfinished", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"sweep {tmp_path / 'headline'}:"
    assert out[2].split()[:3] == ["seed=0", "unfinished", "2000"]
    assert out[3].startswith("1 job: 1 unfinished; 8000 steps left")
    assert out[4] == f"sweep {tmp_path / 'sweeps' / 'defaults'}:"
    assert out[6].split()[:2] == ["defaults", "failed"]
    assert out[-1].startswith("2 sweep folders, 2 jobs: 1 unfinished, 1 failed; 10000 steps left")
    assert len(out) == 9


@pytest.mark.parametrize(
    "argv, error",
    [
        (["--unfinished", "nowhere"], "error: no such folder: nowhere"),
        (["--unfinished", "a", "b"], "error: --unfinished takes one folder and nothing else"),
        (["--unfinished", "--plot", "x.png"], "error: --unfinished takes one folder"),
        (["--unfinished", "--plot"], "error: --unfinished takes one folder"),  # a flag alone
    ],
)
def test_unfinished_fails_in_one_line_on_a_bad_folder_or_other_arguments(
    argv, error, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith(error) and len(err.strip().splitlines()) == 1


def test_status_alone_lists_every_open_job_below_multirun(tmp_path, capsys, monkeypatch):
    make_run(tmp_path / "multirun" / "fig3" / "seed=0", 10_000, [(2000, 10.0, 0.2)])
    monkeypatch.chdir(tmp_path)
    for argv in ([], ["-m"]):
        assert main(argv) == 0
        out = capsys.readouterr().out.splitlines()
        assert out[0] == "sweep multirun/fig3:" and out[2].split()[:2] == ["seed=0", "unfinished"]


def test_unfinished_says_so_where_every_job_has_finished(tmp_path, capsys):
    make_run(tmp_path / "table1" / "seed=0", 4000, [(4000, 20.0, 1.0)], finished=True)
    assert main(["--unfinished", str(tmp_path)]) == 0
    assert capsys.readouterr().out == f"no unfinished or failed job below {tmp_path}\n"


def test_a_folder_lists_every_job_below_it_by_sweep_finished_ones_too(tmp_path, capsys):
    make_run(tmp_path / "fig3" / "seed=0", 10_000, [(2000, 10.0, 0.2)])
    make_run(tmp_path / "fig3" / "seed=1", 10_000, [(10_000, 50.0, 0.9)], finished=True)
    make_run(tmp_path / "headline" / "seed=0", 4000, [(4000, 20.0, 1.0)], finished=True)
    out_png = tmp_path / "now.png"
    assert main([str(tmp_path), "--plot", str(out_png)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"sweep {tmp_path / 'fig3'}:"
    assert [line.split()[:2] for line in out[2:4]] == [["seed=0", "unfinished"],
                                                       ["seed=1", "finished"]]  # fmt: skip
    assert out[5] == f"sweep {tmp_path / 'headline'}:"
    assert out[7].split()[:2] == ["seed=0", "finished"]
    assert out[9].startswith("2 sweep folders, 3 jobs: 2 finished, 1 unfinished; 8000 steps left")
    assert out[10] == f"wrote {out_png}: 3 of 3 jobs" and out_png.stat().st_size > 0
    assert main([str(tmp_path / "fig3")]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("1 sweep folder, 2 jobs")


@pytest.mark.parametrize(
    "argv, error",
    [
        (["nowhere"], "error: no such folder: nowhere"),
        (["multirun/fig3", "seed=0"], "error: a folder (multirun/fig3) stands alone, without "
                                      "overrides: e.g. python -m ail.status multirun/fig3"),
    ],
)  # fmt: skip
def test_a_folder_that_is_not_there_or_with_overrides_is_one_error_line(
    argv, error, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "multirun" / "fig3").mkdir(parents=True)
    assert main(argv) == 1
    assert capsys.readouterr().err == error + "\n"


def test_a_folder_without_job_folders_says_so(tmp_path, capsys):
    assert main([str(tmp_path)]) == 0
    assert capsys.readouterr().out == f"no job folder below {tmp_path}\n"

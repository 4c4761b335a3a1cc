"""Checkpoints: a run killed with SIGKILL and re-run ends with the metrics of an uninterrupted
run; a finished run is not re-run; a checkpoint of another config is refused."""

import csv
import functools
import itertools
import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

import ail.checkpoints
import ail.train
from ail import run_folder
from ail.config import job_folder_name
from ail.metrics import WALL_CLOCK_COLUMNS, run_segments, wandb_group, wandb_id
from ail.preflight import check_job_folders
from ail.provenance import provenance
from ail.train import ConfigError, train, train_population
from tests.conftest import checkpointed_overrides, fake_demonstrations, make_cfg, small_td3


def metrics_without_wall_clock(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return [
            {k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in csv.DictReader(f)
        ]


def last_logged_step(run_dir) -> int:
    lines = (run_dir / "metrics.csv").read_text().strip().splitlines()
    return int(lines[-1].split(",")[0]) if len(lines) > 1 else 0


def kill_after_first_checkpoint(args, run_dir, timeout=300, sig=signal.SIGKILL, past=0):
    """Start a run, send `sig` once its first checkpoint exists (and its metrics.csv has
    logged a step beyond `past`); returns its stderr."""
    # As from a shell: not attached to a wandb service an earlier test started in this process,
    # and with Ctrl-C's default action even where this process ignores SIGINT (a suite started
    # in the background: its children would inherit the ignored SIGINT, as any program does).
    env = {k: v for k, v in os.environ.items() if k != "WANDB_SERVICE"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "ail.train", *args, f"hydra.run.dir={run_dir}"],
        cwd=run_dir.parent, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    deadline = time.time() + timeout
    while not (run_dir / "checkpoint.pt").exists() or last_logged_step(run_dir) <= past:
        assert proc.poll() is None, "the run ended before its first checkpoint"
        assert time.time() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, sig)
    _, stderr = proc.communicate(timeout=timeout)
    assert proc.returncode != 0
    return stderr


PPO_ARGS = ["rl.rollout_steps=256", "rl.minibatches=4", "total_steps=3072"]


@pytest.fixture(scope="module")
def uninterrupted(expert_root, tmp_path_factory):
    """The overrides of the stopped-and-resumed PPO runs below, and the folder and summary of
    that run trained once without a stop: what each of them must end equal to."""
    args = checkpointed_overrides(expert_root, *PPO_ARGS)
    folder = tmp_path_factory.mktemp("uninterrupted")
    return args, folder, train(make_cfg(args, output_dir=folder))


@pytest.mark.parametrize(
    "algo_args",
    [
        PPO_ARGS,
        [*small_td3(), "total_steps=3072", "checkpoint.interval=3000"],
        # Box2D keeps state across an env's resets: resumed segments need envs of their own
        ["env=bipedalwalker", "reward=env", "rl.rollout_steps=256", "total_steps=3072"],
    ],
    ids=["gail_ppo", "gail_td3", "bipedalwalker"],
)
def test_killed_run_resumes_to_identical_metrics(tmp_path, expert_root, algo_args, request):
    args = checkpointed_overrides(expert_root, *algo_args)
    if algo_args == PPO_ARGS:  # the config of the module's uninterrupted run
        _, whole_dir, whole = request.getfixturevalue("uninterrupted")
    else:
        whole_dir = tmp_path / "whole"
        whole = train(make_cfg(args, output_dir=whole_dir))
    kill_after_first_checkpoint(args, tmp_path / "killed")
    assert not (tmp_path / "killed" / "summary.json").exists()
    # only the filled rows of TD3's 1M-row replay buffer are saved
    assert (tmp_path / "killed" / "checkpoint.pt").stat().st_size < 5e6

    resumed = train(make_cfg(args, output_dir=tmp_path / "killed"))
    assert resumed["steps"] == whole["steps"]
    assert metrics_without_wall_clock(tmp_path / "killed") == metrics_without_wall_clock(whole_dir)


def test_a_resumed_run_records_what_computed_each_stretch_of_its_steps(
    tmp_path, expert_root, monkeypatch
):
    """summary.json's segments: one a process that ran the run, from the step it started at,
    with that process's provenance; a checkpoint saved before segments were kept leaves its
    steps' provenance unrecorded (None) instead of claiming this process's for them."""
    args = checkpointed_overrides(expert_root, *PPO_ARGS)
    save_checkpoint = ail.checkpoints.save_checkpoint

    def stopped_after_saving(*args):
        save_checkpoint(*args)
        raise KeyboardInterrupt

    for folder, saved_before_segments in ((tmp_path / "now", False), (tmp_path / "older", True)):
        with monkeypatch.context() as patch:
            patch.setattr(ail.checkpoints, "save_checkpoint", stopped_after_saving)
            with pytest.raises(KeyboardInterrupt):
                train(make_cfg(args, output_dir=folder))
        checkpoint = folder / "checkpoint.pt"
        state = torch.load(checkpoint, weights_only=False)
        step = state["counters"]["steps"]
        assert 0 < step < 3072
        assert state["segments"] == [{"from_step": 0, "provenance": provenance()}]
        if saved_before_segments:
            del state["segments"]
            torch.save(state, checkpoint)
        summary = train(make_cfg(args, output_dir=folder))
        first = None if saved_before_segments else provenance()
        assert summary["segments"] == [
            {"from_step": 0, "provenance": first},
            {"from_step": step, "provenance": provenance(), "refilled_replay_buffer": False},
        ]
        assert json.loads((folder / "summary.json").read_text())["segments"] == summary["segments"]
    # killed between its last checkpoint and its summary: the start that writes the summary
    # computes no step, and adds no segment
    (folder / "summary.json").unlink()
    assert train(make_cfg(args, output_dir=folder))["segments"] == summary["segments"]


def test_a_start_that_computed_no_step_leaves_no_segment():
    """A process stopped at the step it resumed from (its checkpoint then holds its segment)
    is replaced by the next start there."""
    earlier, idle = {"from_step": 0, "provenance": {"commit": "a"}}, {"from_step": 512}
    assert run_segments(512, [earlier, idle | {"provenance": {"commit": "b"}}]) == [
        earlier,
        {"from_step": 512, "provenance": provenance(), "refilled_replay_buffer": False},
    ]
    assert run_segments(None, [earlier]) == [{"from_step": 0, "provenance": provenance()}]


def test_finished_run_is_not_run_again(tmp_path, expert_root):
    args = checkpointed_overrides(expert_root, "rl.rollout_steps=256", "total_steps=512")
    first = train(make_cfg(args, output_dir=tmp_path))
    mtime = (tmp_path / "metrics.csv").stat().st_mtime
    assert train(make_cfg(args, output_dir=tmp_path)) == first
    assert (tmp_path / "metrics.csv").stat().st_mtime == mtime


def test_a_finished_td3_run_runs_on_to_a_larger_budget_as_if_run_whole(
    tmp_path, expert_root, monkeypatch
):
    args = checkpointed_overrides(expert_root, *small_td3())
    whole = train(make_cfg([*args, "total_steps=3072"], output_dir=tmp_path / "whole"))
    run_dir = tmp_path / "lengthened"
    assert train(make_cfg([*args, "total_steps=1024"], output_dir=run_dir))["steps"] == 1024

    save_checkpoint = ail.checkpoints.save_checkpoint

    def stopped_after_saving(*args):
        save_checkpoint(*args)
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:  # stopped at its first checkpoint past the old budget
        patch.setattr(ail.checkpoints, "save_checkpoint", stopped_after_saving)
        with pytest.raises(KeyboardInterrupt):
            train(make_cfg([*args, "total_steps=3072"], output_dir=run_dir))
    assert not (run_dir / "summary.json").exists()  # it answers for neither budget now
    with pytest.raises(ConfigError, match=r"differs in total_steps"):
        train(make_cfg([*args, "total_steps=1024"], output_dir=run_dir))
    lengthened = train(make_cfg([*args, "total_steps=3072"], output_dir=run_dir))
    assert lengthened["steps"] == whole["steps"] == 3072
    assert metrics_without_wall_clock(run_dir) == metrics_without_wall_clock(tmp_path / "whole")
    assert OmegaConf.load(run_dir / "config.yaml").total_steps == 3072

    (run_dir / "checkpoint.pt").unlink()
    with pytest.raises(ConfigError, match=r"holds no checkpoint.pt to run on from"):
        train(make_cfg([*args, "total_steps=4096"], output_dir=run_dir))


def test_checkpoint_of_another_config_is_refused(tmp_path, expert_root):
    args = checkpointed_overrides(expert_root, "rl.rollout_steps=256", "total_steps=1024")
    train(make_cfg(args, output_dir=tmp_path))
    (tmp_path / "summary.json").unlink()  # as if it had been killed after its last checkpoint
    with pytest.raises(
        ConfigError, match=r"differs in reward.formula, reward.name, .*: use a new output folder"
    ):
        train(make_cfg([*args, "reward=sqrt"], output_dir=tmp_path))


def test_a_checkpoint_of_other_expert_data_is_refused_in_one_line(tmp_path):
    """A run resumed after its task's expert was re-recorded would imitate other data from its
    checkpoint on: refused, by the resume and by the sweep's check before it (which stops that
    job alone); a checkpoint saved before it recorded its data resumes as before."""
    from ail.population import job_key

    root = tmp_path / "experts"
    fake_demonstrations(root)
    args = checkpointed_overrides(root, *small_td3())
    run_dir = tmp_path / "run"
    train(make_cfg([*args, "total_steps=512"], output_dir=run_dir))
    (run_dir / run_folder.SUMMARY).unlink()  # as if it had been killed after its last checkpoint
    state = torch.load(run_dir / run_folder.CHECKPOINT, weights_only=False)
    recorded = json.loads((root / "hopper" / "metadata.json").read_text())["sha256"]
    assert state["demonstrations_sha256"] == recorded
    fake_demonstrations(root, seed=1)  # re-recorded: other trajectories, another sha256
    now = json.loads((root / "hopper" / "metadata.json").read_text())["sha256"]
    said = (
        rf"checkpoint.pt was made with expert data of sha256 {recorded[:12]}…, but the task's "
        rf"expert folder now holds sha256 {now[:12]}…: resume with the data it was made with"
    )
    cfg = make_cfg([*args, "total_steps=1024"], output_dir=run_dir)  # lengthened
    files = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    command_line = functools.partial(  # the check before Hydra writes into the folder
        check_job_folders, run_dir, [[*args, "total_steps=1024"]], multirun=False
    )
    for check in (command_line, lambda: job_key(cfg), lambda: train(cfg)):
        with pytest.raises(ConfigError, match=said) as refused:
            check()
        assert "\n" not in str(refused.value)
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == files  # untouched
    del state["demonstrations_sha256"]  # as the checkpoints saved before this check
    torch.save(state, run_dir / run_folder.CHECKPOINT)
    summary = train(cfg)
    assert summary["steps"] == 1024 and summary["demonstrations_sha256"] == now


def test_a_run_resumed_after_its_anchors_were_re_evaluated_normalizes_every_row_by_the_new(
    tmp_path, caplog
):
    """`ail.experts anchors` rewrites a task's expert and random returns, not its data: a run
    resumed after that normalizes the rows it kept again, so that its metrics.csv (which the
    report reads) never mixes two normalizations; with unchanged anchors its rows stay as
    they were, byte for byte."""
    from ail import demonstrations
    from ail.metrics import normalized

    root = tmp_path / "experts"
    fake_demonstrations(root)
    args = checkpointed_overrides(root, *small_td3())
    run_dir = tmp_path / "run"
    train(make_cfg([*args, "total_steps=512"], output_dir=run_dir))
    kept = (run_dir / "metrics.csv").read_text()
    (run_dir / run_folder.SUMMARY).unlink()
    metadata = demonstrations.read_metadata(root / "hopper")
    anchors = {**metadata, "expert_return_mean": 2000.0, "random_return_mean": -10.0}
    demonstrations.write_metadata(root / "hopper", anchors)
    with caplog.at_level("WARNING", logger="ail.train"):
        train(make_cfg([*args, "total_steps=1024"], output_dir=run_dir))
    (said,) = [r.getMessage() for r in caplog.records if "anchors" in r.getMessage()]
    assert said.endswith("(expert return 2000.0, random return -10.0; re-evaluated since): "
                         "all its rows are normalized by these")  # fmt: skip
    with open(run_dir / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and int(rows[0]["step"]) <= 512 < int(rows[-1]["step"])
    for row in rows:
        assert float(row["normalized_return"]) == normalized(float(row["eval_return"]), anchors)
    assert kept != (run_dir / "metrics.csv").read_text()[: len(kept)]
    (run_dir / run_folder.SUMMARY).unlink()  # the same anchors again: nothing is rewritten
    now = (run_dir / "metrics.csv").read_text()
    train(make_cfg([*args, "total_steps=1024"], output_dir=run_dir))
    assert (run_dir / "metrics.csv").read_text() == now


def test_a_run_on_the_environments_reward_resumes_after_its_task_is_re_recorded(tmp_path):
    """An expert's own training (the environment's reward) imitates nothing: it records into
    its task's folder as it goes, and runs on after each recording."""
    root = tmp_path / "experts"
    fake_demonstrations(root)
    args = checkpointed_overrides(root, *small_td3(), "reward=env")
    run_dir = tmp_path / "run"
    assert train(make_cfg([*args, "total_steps=512"], output_dir=run_dir))[
        "demonstrations_sha256"
    ] is None  # fmt: skip
    (run_dir / run_folder.SUMMARY).unlink()
    fake_demonstrations(root, seed=1)  # recorded from it
    check_job_folders(run_dir, [[*args, "total_steps=1024"]], multirun=False)
    assert train(make_cfg([*args, "total_steps=1024"], output_dir=run_dir))["steps"] == 1024


@pytest.mark.parametrize(
    "sig, said", [(signal.SIGINT, "interrupted"), (signal.SIGTERM, "terminated (SIGTERM)")]
)
def test_ctrl_c_or_sigterm_prints_the_command_that_resumes_the_run(
    tmp_path, uninterrupted, sig, said
):
    """Ctrl-C, or SIGTERM as a scheduler sends it: the resume line on stderr and in train.log,
    exit code 1, and the printed command resumes to an uninterrupted run's metrics."""
    args, whole_dir, whole = uninterrupted
    stderr = kill_after_first_checkpoint(args, tmp_path / "stopped", sig=sig)
    errors = [line for line in stderr.splitlines() if line.startswith(f"error: {said};")]
    assert len(errors) == 1 and "Traceback" not in stderr, stderr[-2000:]
    assert errors[0][len("error: ") :] in (tmp_path / "stopped" / "train.log").read_text()
    command = shlex.split(errors[0].split("Resume: ", 1)[1])
    assert command[:3] == ["python", "-m", "ail.train"]
    resumed = subprocess.run(
        [sys.executable, *command[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "resuming from step" in resumed.stdout
    assert (
        json.loads((tmp_path / "stopped" / "summary.json").read_text())["steps"] == whole["steps"]
    )
    assert metrics_without_wall_clock(tmp_path / "stopped") == metrics_without_wall_clock(whole_dir)


def test_sigterm_checkpoints_the_current_step_and_resumes_to_an_uninterrupted_runs_metrics(
    tmp_path, uninterrupted
):
    """SIGTERM inside a checkpoint segment: the run saves that step, its envs mid-episode
    included, and resuming from there gives the metrics of a run never stopped."""
    args, whole_dir, whole = uninterrupted
    stderr = kill_after_first_checkpoint(args, tmp_path / "stopped", sig=signal.SIGTERM, past=1024)
    state = torch.load(tmp_path / "stopped" / "checkpoint.pt", weights_only=False)
    step = state["counters"]["steps"]
    assert step > 1024 and step % 1024 != 0  # not the segment's checkpoint: the current step
    assert state["envs"] is not None and state["counters"]["batch_in_segment"] > 0
    assert f"keeps its checkpoint of step {step}" in stderr
    resumed = train(make_cfg(args, output_dir=tmp_path / "stopped"))
    assert resumed["steps"] == whole["steps"]
    assert metrics_without_wall_clock(tmp_path / "stopped") == metrics_without_wall_clock(whole_dir)


def test_a_timed_checkpoint_bounds_what_a_hard_kill_loses_and_changes_no_result(
    tmp_path, uninterrupted
):
    """`checkpoint.every_minutes` also checkpoints the current step inside a segment (here at
    every iteration): SIGKILL then loses less than a segment, and the run resumed from that
    step ends with the metrics of a run that neither stopped nor took timed checkpoints."""
    args, whole_dir, whole = uninterrupted
    run_dir = tmp_path / "killed"
    kill_after_first_checkpoint([*args, "checkpoint.every_minutes=1e-9"], run_dir, past=1280)
    state = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert state["counters"]["steps"] > 1024 and state["counters"]["batch_in_segment"] > 0
    resumed = train(make_cfg([*args, "checkpoint.every_minutes=1e-9"], output_dir=run_dir))
    assert resumed["steps"] == whole["steps"]
    assert metrics_without_wall_clock(run_dir) == metrics_without_wall_clock(whole_dir)


def test_a_bipedalwalker_td3_run_stopped_mid_episode_resumes_to_an_uninterrupted_runs_metrics(
    tmp_path, expert_root
):
    """Box2D's state cannot be saved: SIGTERM inside a segment saves each env's log (its
    resets and actions since the segment made it, evaluations included), and the resumed run
    re-plays it and goes on as a run never stopped."""
    args = checkpointed_overrides(
        expert_root, "env=bipedalwalker", "reward=env", *small_td3(), "checkpoint.interval=2048",
        "total_steps=4096",
    )  # fmt: skip
    whole = train(make_cfg(args, output_dir=tmp_path / "whole"))
    kill_after_first_checkpoint(args, tmp_path / "stopped", sig=signal.SIGTERM, past=2560)
    state = torch.load(tmp_path / "stopped" / "checkpoint.pt", weights_only=False)
    step = state["counters"]["steps"]
    assert 2560 < step < 4096 and state["counters"]["batch_in_segment"] > 0
    envs = state["envs"]
    training_log, evaluation_log = envs["collector"]["env"]["replay"], envs["eval_env"]["replay"]
    assert len(training_log["actions"]) == step - 2048  # the second segment's steps
    assert len(evaluation_log["actions"]) > 0  # its evaluation at 2560
    assert envs["collector"]["episode_length"] > 0  # mid-episode
    resumed = train(make_cfg(args, output_dir=tmp_path / "stopped"))
    assert resumed["steps"] == whole["steps"]
    assert metrics_without_wall_clock(tmp_path / "stopped") == metrics_without_wall_clock(
        tmp_path / "whole"
    )


def test_slurms_requeue_signal_runs_submitits_handler_after_a_checkpoint_of_the_step(
    tmp_path, expert_root, monkeypatch
):
    """Under submitit, SLURM's USR2 (before a timeout or preemption) requeues the job: the
    run first checkpoints the step it is at, then submitit's handler requeues."""
    requeued_at = []

    def submitit_requeue(signum, frame):  # what submitit installs: checkpoint_and_try_requeue
        state = torch.load(run_dir / "checkpoint.pt", weights_only=False)
        requeued_at.append(state["counters"]["steps"])

    run_dir = tmp_path / "run"
    args = checkpointed_overrides(
        expert_root, "rl.rollout_steps=256", "rl.minibatches=4", "total_steps=3072"
    )
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGUSR2)}
    signal.signal(signal.SIGUSR2, submitit_requeue)
    try:
        ail.checkpoints.install_stop_handlers()

        def signal_mid_segment():
            while not (run_dir / "metrics.csv").exists() or last_logged_step(run_dir) <= 1024:
                time.sleep(0.01)
            os.kill(os.getpid(), signal.SIGUSR2)

        threading.Thread(target=signal_mid_segment, daemon=True).start()
        with pytest.raises(ail.checkpoints.Terminated):
            train(make_cfg(args, output_dir=run_dir))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    assert len(requeued_at) == 1 and requeued_at[0] > 1024 and requeued_at[0] % 1024 != 0


def start_sweep_until_checkpointed(tmp_path, args, seeds, running, stderr):
    """Start `python -m ail.train -m` of `args` over `seeds` into tmp_path/sweep and wait until
    the jobs of the `running` seeds have a checkpoint and logged a step past 1024; returns the
    process, the command, its env and every seed's job folder."""
    sweep = [f"seed={','.join(map(str, seeds))}", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    command = [sys.executable, "-m", "ail.train", "-m", *args, *sweep]
    jobs = [tmp_path / "sweep" / job_folder_name([*args, f"seed={seed}"]) for seed in seeds]
    env = {k: v for k, v in os.environ.items() if k != "WANDB_SERVICE"}
    proc = subprocess.Popen(command, cwd=tmp_path, stderr=stderr, text=True, env=env)
    deadline = time.time() + 300
    while not all((job / "checkpoint.pt").exists() and last_logged_step(job) > 1024
                  for job in jobs[:running]):  # fmt: skip
        assert proc.poll() is None and time.time() < deadline
        time.sleep(0.05)
    return proc, command, env, jobs


def test_sigterm_to_a_population_sweep_checkpoints_every_job_where_it_is(tmp_path, expert_root):
    """A sweep on the population launcher (two processes, three populations of one) stops on
    SIGTERM with every running job checkpointed at its current step and the waiting one never
    started; the same command then finishes them all as if never stopped."""
    args = [
        *checkpointed_overrides(
            expert_root, "rl.rollout_steps=256", "rl.minibatches=4", "total_steps=4096"
        ),
        "hydra.launcher.processes=2",
        "hydra.launcher.size=1",
    ]
    proc, command, env, (*jobs, waiting) = start_sweep_until_checkpointed(
        tmp_path, args, (0, 1, 2), running=2, stderr=subprocess.PIPE
    )
    logged = [last_logged_step(job) for job in jobs]
    os.kill(proc.pid, signal.SIGTERM)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 1 and "Traceback" not in stderr, stderr[-3000:]
    errors = [line for line in stderr.splitlines() if line.startswith("error: ")]
    assert errors == [
        "error: sweep terminated (SIGTERM); its running jobs kept their checkpoints. Resume: "
        + shlex.join(["python", "-m", "ail.train", *command[3:]])
    ]
    for job, logged_before in zip(jobs, logged, strict=True):
        assert not (job / "summary.json").exists()
        steps = torch.load(job / "checkpoint.pt", weights_only=False)["counters"]["steps"]
        # the step the signal came at (a segment's end or inside one), not an earlier segment's
        assert logged_before <= steps < 4096
    assert not (waiting / "metrics.csv").exists() and not (waiting / "checkpoint.pt").exists()
    finished = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert finished.returncode == 0, finished.stderr[-2000:]
    assert "3 jobs, 3 finished (2 after a resume), 0 failed, 0 unfinished" in finished.stdout
    for seed, job in zip((0, 1, 2), [*jobs, waiting], strict=True):
        whole = tmp_path / f"whole{seed}"
        train(make_cfg([*args[:-2], f"seed={seed}"], output_dir=whole))
        assert metrics_without_wall_clock(job) == metrics_without_wall_clock(whole)


def _alive(pid: int) -> bool:
    """Whether process `pid` runs (a zombie has exited)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads processes from /proc")
def test_workers_of_a_killed_sweep_checkpoint_and_stop(tmp_path, expert_root):
    """SIGKILL to the sweep process (nothing passes the stop on): each worker notices it is
    orphaned, checkpoints its current step and exits instead of training on unseen."""
    args = [
        *checkpointed_overrides(
            expert_root, "rl.rollout_steps=256", "rl.minibatches=4", "total_steps=20480"
        ),
        "hydra.launcher.processes=2",
        "hydra.launcher.size=1",
    ]
    proc, _, _, jobs = start_sweep_until_checkpointed(
        tmp_path, args, (0, 1), running=2, stderr=subprocess.DEVNULL
    )
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    workers = [
        int(pid) for pid in children if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text()
    ]
    assert len(workers) == 2
    logged = [last_logged_step(job) for job in jobs]
    proc.kill()
    proc.wait()
    deadline = time.time() + 120
    while any(_alive(pid) for pid in workers):
        assert time.time() < deadline, "orphaned workers still train"
        time.sleep(0.2)
    for job, logged_before in zip(jobs, logged, strict=True):
        assert not (job / "summary.json").exists()
        steps = torch.load(job / "checkpoint.pt", weights_only=False)["counters"]["steps"]
        assert logged_before <= steps < 20480  # the stop's own, not an earlier segment's


def test_finished_run_asked_for_with_another_config_fails_and_is_left_as_it_was(
    tmp_path, expert_root
):
    args = checkpointed_overrides(
        expert_root, "rl.rollout_steps=256", "rl.minibatches=4", "total_steps=512"
    )
    run_dir = tmp_path / "run"

    def cli(*extra):
        return subprocess.run(
            [sys.executable, "-m", "ail.train", *args, *extra, f"hydra.run.dir={run_dir}"],
            cwd=tmp_path, capture_output=True, text=True, timeout=300,
        )  # fmt: skip

    assert cli().returncode == 0
    files = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    other = cli("reward=logit", "total_steps=1024")
    assert other.returncode == 1
    errors = [line for line in other.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in other.stderr
    assert "differs in reward.formula, reward.name, reward.paper_id, reward.shape._target_, " \
        "total_steps" in errors[0] and str(run_dir) in errors[0]  # fmt: skip
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == files
    same = cli()
    assert same.returncode == 0
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == files


def test_a_killed_and_resumed_run_continues_one_wandb_run(tmp_path, expert_root, monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    args = checkpointed_overrides(
        expert_root, "rl.rollout_steps=256", "rl.minibatches=4", "total_steps=3072",
        "logger=wandb", "experts=3",
    )  # fmt: skip
    run_dir = tmp_path / "run"
    kill_after_first_checkpoint(args, run_dir)
    train(make_cfg(args, output_dir=run_dir))
    runs = sorted((run_dir / "wandb").glob("offline-run-*"))
    assert len(runs) == 2  # the first attempt and the resume
    assert {folder.name.rsplit("-", 1)[1] for folder in runs} == {wandb_id(run_dir)}
    cfg = make_cfg(args, output_dir=run_dir)
    group = wandb_group(cfg, run_dir)
    assert group.startswith(f"{tmp_path.name}/hopper-gail_ppo-positive_log-experts3-")
    assert wandb_group(make_cfg([*args, "seed=4"], output_dir=run_dir), run_dir) == group
    assert wandb_group(make_cfg([*args, "experts=5"], output_dir=run_dir), run_dir) != group


def test_a_wandb_group_stays_when_a_key_is_added_at_its_old_value(tmp_path):
    """A run from before `precision` existed and its fp32 rerun are seeds of one group."""
    cfg = make_cfg(["precision=fp32"], output_dir=tmp_path / "run")
    before = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    del before["precision"]
    group = wandb_group(cfg, tmp_path / "run")
    assert wandb_group(before, tmp_path / "run") == group
    other = make_cfg(["precision=bf16"], output_dir=tmp_path / "run")
    assert wandb_group(other, tmp_path / "run") != group


def test_the_command_line_check_lets_a_td3_run_lengthen_and_refuses_a_ppo_one(
    tmp_path, expert_root
):
    td3 = checkpointed_overrides(expert_root, *small_td3())
    train(make_cfg([*td3, "total_steps=512"], output_dir=tmp_path / "td3"))
    check_job_folders(tmp_path / "td3", [[*td3, "total_steps=1024"]], multirun=False)
    with pytest.raises(ConfigError, match=r"differs in total_steps"):  # shorter: refused
        check_job_folders(tmp_path / "td3", [[*td3, "total_steps=256"]], multirun=False)
    ppo = checkpointed_overrides(expert_root, "rl.rollout_steps=256")
    train(make_cfg([*ppo, "total_steps=512"], output_dir=tmp_path / "ppo"))
    with pytest.raises(ConfigError, match=r"differs in total_steps"):  # PPO anneals over it
        check_job_folders(tmp_path / "ppo", [[*ppo, "total_steps=1024"]], multirun=False)


def test_the_command_line_check_refuses_resuming_a_checkpoint_of_another_config(
    tmp_path, expert_root
):
    """An interrupted run (checkpoint.pt, no summary) resumes with its own config or one that
    lengthens it; another reward is refused before Hydra writes anything into its folder."""
    td3 = checkpointed_overrides(expert_root, *small_td3())
    run_dir = tmp_path / "td3"
    train(make_cfg([*td3, "total_steps=512"], output_dir=run_dir))
    (run_dir / run_folder.SUMMARY).unlink()
    for budget in (512, 1024):
        check_job_folders(run_dir, [[*td3, f"total_steps={budget}"]], multirun=False)
    with pytest.raises(ConfigError, match=r"checkpoint.pt was made with another config "
                       r"\(differs in reward.formula, reward.name"):  # fmt: skip
        check_job_folders(run_dir, [[*td3, "total_steps=512", "reward=sqrt"]], multirun=False)


@pytest.mark.parametrize(
    "old_budget, resumed_step, warned",
    [(3072, 3072, False), (2048, 2048, True), (1536, 1536, True), (1000, 1024, True),
     (1000, 960, False)],
    ids=["both", "segment-only", "evaluation-only", "neither", "stopped-before-it"],
)  # fmt: skip
def test_a_run_lengthened_from_a_budget_off_its_segments_says_how_it_differs(
    old_budget, resumed_step, warned, caplog, request
):
    """Lengthened from a budget that ends a checkpoint segment (64-step batches: 1000 steps
    round up to 1024-step segments) and falls on an evaluation (every 768), a TD3 run equals
    a whole run; from any other, the log says it does not, unless the run stopped before it
    reached that budget."""
    from types import SimpleNamespace

    cfg = make_cfg(["algo=gail_td3", "checkpoint.interval=1000", "eval.interval=768",
                    "total_steps=4096"], output_dir="run")  # fmt: skip
    with caplog.at_level("WARNING", logger="ail.train"):
        ail.train.warn_if_lengthened_apart(
            cfg, old_budget, resumed_step, SimpleNamespace(frames_per_batch=64)
        )
    said = [r.getMessage() for r in caplog.records]
    assert bool(said) == warned
    off_segment = "its checkpoint segment (1024 steps): it starts a new episode there"
    off_evaluation = "eval.interval (768): it keeps that step's final evaluation"
    apart = {"segment-only": off_evaluation, "evaluation-only": off_segment,
             "neither": f"{off_segment}; nor of {off_evaluation}"}  # fmt: skip
    if warned:
        (line,) = said
        assert line.endswith(
            f"runs on from its old budget of {old_budget} steps, which is not a multiple of "
            f"{apart[request.node.callspec.id]}; so its metrics are not those of a 4096-step "
            "run from the start"
        )


def test_a_folder_that_a_running_process_trains_into_is_left_as_it_was(tmp_path, expert_root):
    """A second `ail.train` on a folder another process holds (a resume launched before the
    stopped run has exited) stops with one error line and writes nothing into it; once the
    holder is gone, the folder is free."""
    from ail.config import FolderBusy

    folder = tmp_path / "run"
    args = checkpointed_overrides(expert_root, *PPO_ARGS)
    with run_folder.training_lock([folder]):  # what a training process holds
        second = subprocess.run(
            [sys.executable, "-m", "ail.train", *args, f"hydra.run.dir={folder}"],
            cwd=tmp_path, capture_output=True, text=True,
        )  # fmt: skip
        with pytest.raises(FolderBusy, match="another process is training into it"):
            train(make_cfg(args, output_dir=folder))
    assert second.returncode == 1
    assert second.stderr.strip().splitlines()[-1] == (
        f"error: {folder}: another process is training into it; wait for it to exit (a "
        "stopped run saves its checkpoint first), then run the same command again"
    )
    # Hydra opens the job's log before the job starts: it stays as it was, here empty
    assert {p.name: p.read_text() for p in folder.iterdir()} == {"train.log": ""}
    with run_folder.training_lock([folder]):  # released by the refused run
        pass


def test_a_sweep_leaves_a_busy_job_alone_and_groups_the_others(tmp_path, expert_root):
    from ail.config import FolderBusy
    from ail.population import checked_keys, group

    cfgs = [
        make_cfg(
            checkpointed_overrides(expert_root, *PPO_ARGS, f"seed={seed}"),
            output_dir=tmp_path / f"seed={seed}",
        )  # fmt: skip
        for seed in range(3)
    ]
    with run_folder.training_lock([tmp_path / "seed=1"]):
        keys, failures = checked_keys(cfgs)
    assert list(failures) == [1] and isinstance(failures[1], FolderBusy)
    assert group(keys, cfgs, size=5) == [[0, 2]]
    assert list((tmp_path / "seed=1").iterdir()) == []  # no error.txt: it is not its failure


def stopped_td3_runs(tmp_path, expert_root, monkeypatch, *extra):
    """The configs of two small TD3 runs (seeds 0, 1; 1536 steps) and their folders, both
    stopped by a SIGTERM at step 768, mid-segment."""

    def cfg(seed):
        args = checkpointed_overrides(expert_root, *small_td3(), "total_steps=1536", *extra)
        args = [a.replace("{seed}", str(seed)) for a in args]
        return make_cfg([*args, f"seed={seed}"], output_dir=tmp_path / f"seed={seed}")

    calls = itertools.count(1)  # a SIGTERM at each run's 12th batch of 64 steps
    monkeypatch.setattr(ail.train, "stop_requested", lambda: next(calls) % 12 == 0)
    for seed in (0, 1):
        with pytest.raises(KeyboardInterrupt):
            train(cfg(seed))
    monkeypatch.setattr(ail.train, "stop_requested", lambda: False)
    return cfg


def test_a_td3_run_resumes_from_its_portable_copy_saying_so_and_apart_from_exact_resumes(
    tmp_path, expert_root, monkeypatch, caplog
):
    """A TD3 run whose folder lost its checkpoint.pt resumes from the portable copy (no replay
    buffer), with a warning that it goes on unlike an uninterrupted run; it never joins a
    population with runs that resume exactly from their own folders' checkpoints."""
    from ail.population import checked_keys, group

    portable = f"checkpoint.portable_dir={tmp_path}/portable{{seed}}"
    cfg = stopped_td3_runs(tmp_path, expert_root, monkeypatch, portable)
    (tmp_path / "seed=1" / "checkpoint.pt").unlink()  # its folder's copy lost; the portable kept

    keys, failures = checked_keys([cfg(0), cfg(1)])
    assert failures == {} and [dict(key[1][0])["steps"] for key in keys.values()] == [768, 768]
    assert group(keys, [cfg(0), cfg(1)], size=5) == [[0], [1]]
    with pytest.raises(ConfigError, match="hold their replay buffers and some do not"):
        train_population([cfg(0), cfg(1)], [[], []])
    other = cfg(1)
    other.rl.tau = 0.01
    with pytest.raises(ConfigError) as refused:  # the refusal names the file it read
        train(other)
    assert str(refused.value).startswith(
        f"{tmp_path / 'portable1' / 'checkpoint.pt'} was made with another config (differs in "
        "rl.tau)"
    )

    def buffer_warnings():
        return [r.getMessage() for r in caplog.records if "replay buffer" in r.getMessage()]

    with caplog.at_level("WARNING", logger="ail.train"):
        exact = train(cfg(0))
        assert buffer_warnings() == []
        portable = train(cfg(1))
    (said,) = buffer_warnings()
    assert said.endswith(
        f"{tmp_path / 'portable1' / 'checkpoint.pt'} holds no replay buffer: TD3 refills it "
        "from the current policy, so the run goes on unlike an uninterrupted one"
    )
    assert exact["steps"] == portable["steps"] == 1536 == last_logged_step(tmp_path / "seed=1")
    assert [s.get("refilled_replay_buffer") for s in portable["segments"]] == [None, True]
    assert [s.get("refilled_replay_buffer") for s in exact["segments"]] == [None, False]


def test_a_td3_run_stopped_before_its_budget_and_lengthened_equals_a_whole_run(
    tmp_path, expert_root, monkeypatch
):
    """Stopped before its old budget (1000 steps: off its segments and evaluations), a TD3 run
    resumed with a longer one computes what a run of the longer budget from the start does:
    nothing before the stop read the budget."""
    args = checkpointed_overrides(expert_root, *small_td3())
    whole = train(make_cfg([*args, "total_steps=1536"], output_dir=tmp_path / "whole"))
    calls = itertools.count(1)  # a SIGTERM at the 8th batch of 64 steps: step 512
    monkeypatch.setattr(ail.train, "stop_requested", lambda: next(calls) == 8)
    with pytest.raises(KeyboardInterrupt):
        train(make_cfg([*args, "total_steps=1000"], output_dir=tmp_path / "lengthened"))
    assert last_logged_step(tmp_path / "lengthened") == 512
    lengthened = train(make_cfg([*args, "total_steps=1536"], output_dir=tmp_path / "lengthened"))
    assert lengthened["steps"] == whole["steps"]
    assert metrics_without_wall_clock(tmp_path / "lengthened") == metrics_without_wall_clock(
        tmp_path / "whole"
    )


def test_members_at_one_step_but_elsewhere_in_their_loops_never_resume_as_one_population(
    tmp_path, expert_root, monkeypatch
):
    """Two runs stopped at one step whose other counters differ (as a lengthened run's
    segments can differ from a whole run's) are grouped apart, and stacking them is refused
    in one line rather than resuming one of them with the other's counters."""
    from ail.population import checked_keys, group

    cfg = stopped_td3_runs(tmp_path, expert_root, monkeypatch)
    path = tmp_path / "seed=1" / "checkpoint.pt"
    state = torch.load(path, weights_only=False)
    state["counters"]["segment"] += 1
    torch.save(state, path)
    keys, failures = checked_keys([cfg(0), cfg(1)])
    assert failures == {} and group(keys, [cfg(0), cfg(1)], size=5) == [[0], [1]]
    with pytest.raises(ConfigError, match="of step 768 stand at different places in their loops"):
        train_population([cfg(0), cfg(1)], [[], []])

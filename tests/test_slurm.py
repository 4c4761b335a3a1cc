"""The SLURM launcher on a real one-node SLURM cluster (`tests.slurm_cluster`): a sweep's jobs
stopped by SLURM while they run are requeued, resume from the checkpoint of the step they were
stopped at, and end with the results of the same sweep run locally."""

import importlib.util
import json
import subprocess
import sys
import time

import pytest

from ail.config import job_folder_name
from tests.conftest import checkpointed_overrides
from tests.slurm_cluster import PARTITION, ClusterError, SlurmCluster, why_not_here
from tests.test_resume import last_logged_step, metrics_without_wall_clock

# The numbers of a summary.json that decide results (the rest: wall time, provenance, ...).
RESULTS = ("steps", "evaluations", "final_return", "final_normalized_return",
           "best_normalized_return")  # fmt: skip


@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    """A running one-node cluster, stopped (its jobs cancelled) after the module's tests."""
    reason = why_not_here()
    if reason is None and importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None:
        reason = "needs the slurm extra: pip install -e '.[slurm]'"
    if reason is not None:
        pytest.skip(reason)
    cluster = SlurmCluster(tmp_path_factory.mktemp("slurm"))
    try:
        cluster.start()
    except ClusterError as err:
        cluster.stop()
        pytest.skip(f"no SLURM cluster here: {err}")
    yield cluster
    cluster.stop()


def array_job_id(cluster: SlurmCluster, sweep: subprocess.Popen, timeout: float = 120) -> str:
    """The id of the one array job in the queue: the sweep's (submitit submits one array)."""
    deadline = time.monotonic() + timeout
    while not (ids := set(cluster.client("squeue", "--noheader", "--format=%F").split())):
        assert sweep.poll() is None and time.monotonic() < deadline, "the sweep submitted no job"
        time.sleep(0.2)
    (array,) = ids
    return array


# How each job of the sweep is stopped while it runs, by its array task: job 0 gets USR2, what
# SLURM sends `signal_delay_s` before the time limit (submitit's handler requeues it once the
# run has checkpointed); job 1 is requeued by SLURM itself, as a preemption with
# PreemptMode=REQUEUE does (SIGTERM: the run checkpoints and exits, SLURM starts it again).
STOPS = (["scancel", "--signal=USR2"], ["scontrol", "requeue"])


@pytest.mark.slow
def test_jobs_stopped_by_slurm_resume_to_the_results_of_a_local_sweep(tmp_path, expert_root, slurm):
    """Each job, stopped inside its second checkpoint segment, resumes from the step it was
    stopped at, and the sweep ends with the metrics of the same sweep on Hydra's basic
    launcher."""
    total_steps = 4096  # 1024-step segments; stopped past 1024, it has steps left to resume
    args = checkpointed_overrides(
        expert_root, "rl.rollout_steps=256", "rl.minibatches=4", f"total_steps={total_steps}"
    )
    seeds = (0, 1)

    def sweep(name, *launcher):
        command = [
            sys.executable, "-m", "ail.train", "-m", *args, f"seed={','.join(map(str, seeds))}",
            f"hydra.sweep.dir={tmp_path / name}", *launcher,
        ]  # fmt: skip
        # into files: a pipe nobody reads while the sweep runs would fill and block it
        with open(tmp_path / f"{name}.out", "w") as out, open(tmp_path / f"{name}.err", "w") as err:
            return subprocess.Popen(command, cwd=tmp_path, env=slurm.env, stdout=out, stderr=err)

    on_slurm = sweep("slurm", "hydra/launcher=slurm", f"hydra.launcher.partition={PARTITION}")
    local = sweep("local", "hydra/launcher=basic")
    jobs = [tmp_path / "slurm" / job_folder_name([*args, f"seed={seed}"]) for seed in seeds]
    stopped_past = {}  # job index: the last step it had logged when it was stopped
    try:
        array = array_job_id(slurm, on_slurm)
        deadline = time.monotonic() + 300
        while len(stopped_past) < len(jobs):
            for index, job in enumerate(jobs):
                if index in stopped_past or not (job / "checkpoint.pt").exists():
                    continue
                if (logged := last_logged_step(job)) > 1024:
                    slurm.client(*STOPS[index], f"{array}_{index}")  # array task i: job i
                    stopped_past[index] = logged
            assert on_slurm.poll() is None, (tmp_path / "slurm.err").read_text()[-3000:]
            assert time.monotonic() < deadline, "the jobs did not reach their second segment"
            time.sleep(0.05)
        on_slurm.wait(timeout=600)
        local.wait(timeout=600)
    finally:
        for proc in (on_slurm, local):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    out, err = ((tmp_path / f"slurm.{stream}").read_text() for stream in ("out", "err"))
    assert on_slurm.returncode == 0, err[-3000:]
    assert local.returncode == 0, (tmp_path / "local.err").read_text()[-3000:]
    assert "2 jobs, 2 finished (2 after a resume), 0 failed, 0 unfinished" in out, out[-2000:]

    for index, job in enumerate(jobs):
        summary = json.loads((job / "summary.json").read_text())
        step = summary["resumed_from_step"]
        # from the step it was stopped at, not from its last segment's checkpoint (1024)
        assert stopped_past[index] <= step < total_steps, (index, step)
        assert f"resuming from step {step}" in (job / "train.log").read_text()
        local_job = tmp_path / "local" / job.name
        local_summary = json.loads((local_job / "summary.json").read_text())
        assert {key: summary[key] for key in RESULTS} == {
            key: local_summary[key] for key in RESULTS
        }, index
        assert metrics_without_wall_clock(job) == metrics_without_wall_clock(local_job)
    # submitit's handler requeued job 0; job 1 was requeued by SLURM
    requeued = [
        "Requeued job" in log.read_text()
        for log in sorted((tmp_path / "slurm" / ".submitit").glob(f"{array}_*/*_log.out"))
    ]
    assert requeued == [True, False]

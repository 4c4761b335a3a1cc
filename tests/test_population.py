"""Populations: seeds trained as one stacked computation, each member writing its own run
folder as a separate job would."""

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from omegaconf import OmegaConf
from scipy import stats

from ail import checkpoints, ppo, run_folder
from ail.config import differing_keys
from ail.members import clip_grad_norm_per_member_
from ail.metrics import WALL_CLOCK_COLUMNS
from ail.population import checked_keys, describe, group, identity, train_members
from ail.report.runs import read_evaluations
from ail.train import ConfigError, FolderConflict, check_members, train, train_population
from tests.conftest import checkpointed_overrides, committed_jobs, make_cfg, small_td3

SMALL_PPO = ["rl.rollout_steps=256", "rl.minibatches=4", "rl.epochs=2"]
# TD3 learning from step 256, its discriminator from the start
SMALL = {
    "gail_ppo": ["algo=gail_ppo", *SMALL_PPO],
    "gail_td3": [*small_td3(), "discriminator.start_steps=0"],
}  # fmt: skip
ALGOS = pytest.mark.parametrize("algo", list(SMALL))
# The kill/resume checks of both learners (TD3's take about a minute together, in CI too)
BOTH_LEARNERS = pytest.mark.parametrize("algo", ["gail_ppo", "gail_td3"])


def rows(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return [
            {k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS} for r in csv.DictReader(f)
        ]


def member_cfgs(expert_root, folder, seeds, *extra, algo="gail_ppo"):
    args = checkpointed_overrides(expert_root, *SMALL[algo], *extra)
    return [make_cfg([*args, f"seed={s}"], output_dir=folder / f"seed={s}") for s in seeds]


@ALGOS
def test_a_population_is_deterministic_and_its_members_differ(tmp_path, expert_root, algo):
    runs = []
    for attempt in ("a", "b"):
        cfgs = member_cfgs(expert_root, tmp_path / attempt, [0, 1], "total_steps=1024", algo=algo)
        summaries = train_population(cfgs, [[], []])
        assert [s["seed"] for s in summaries] == [0, 1]
        runs.append([rows(tmp_path / attempt / f"seed={s}") for s in (0, 1)])
    assert runs[0] == runs[1]
    assert runs[0][0] != runs[0][1]
    assert len(runs[0][0]) == 2  # evaluations at 512 and 1024


@pytest.mark.parametrize(
    "algo, extra",
    [("gail_ppo", []), ("gail_td3", []), ("gail_td3", ["absorbing=true"])],
    ids=["gail_ppo", "gail_td3", "gail_td3-absorbing"],
)
def test_a_member_learns_what_a_separate_run_of_its_seed_and_shape_learns(
    tmp_path, expert_root, algo, extra
):
    # Each member draws from its own generator, owns its rows of every tensor (with absorbing
    # states, its own count of s_a -> s_a rows) and reads its own reward shape: the same
    # computation as alone, up to the rounding of batched kernels. TD3's updates on relabelled
    # rewards (one per step) amplify that rounding within a few hundred more steps, so its
    # members are compared at their first evaluation (256 updates).
    args = ["total_steps=1024" if algo == "gail_ppo" else "total_steps=512", *extra]
    (first,) = member_cfgs(expert_root, tmp_path / "pop", [0], *args, "reward=prob", algo=algo)
    (second,) = member_cfgs(expert_root, tmp_path / "pop", [1], *args, "reward=sqrt", algo=algo)
    train_population([first, second], [[], []])
    for seed, reward in ((0, "prob"), (1, "sqrt")):  # each member, not only the last
        (alone,) = member_cfgs(
            expert_root, tmp_path / "alone", [seed], *args, f"reward={reward}", algo=algo
        )
        train(alone)
        member = rows(tmp_path / "pop" / f"seed={seed}")
        separate = rows(tmp_path / "alone" / f"seed={seed}")
        assert [r["step"] for r in member] == [r["step"] for r in separate]
        for a, b in zip(member, separate, strict=True):
            for key in ("eval_return", "discriminator/loss", "rl/critic_loss"):
                assert float(a[key]) == pytest.approx(float(b[key]), rel=1e-3, abs=1e-4), key


def test_each_member_gradient_is_clipped_by_its_own_norm():
    weight = torch.nn.Parameter(torch.zeros(2, 3, 4))  # 2 members, one stacked layer
    log_std = torch.nn.Parameter(torch.zeros(2, 1, 4))
    weight.grad = torch.stack([torch.full((3, 4), 10.0), torch.full((3, 4), 0.01)])
    log_std.grad = torch.stack([torch.full((1, 4), 10.0), torch.full((1, 4), 0.01)])
    expected = []
    for m in range(2):  # what torch's clipping does to each member alone
        alone = [torch.nn.Parameter(p[m].detach().clone()) for p in (weight, log_std)]
        for own, p in zip(alone, (weight, log_std), strict=True):
            own.grad = p.grad[m].clone()
        torch.nn.utils.clip_grad_norm_(alone, 0.5)
        expected.append([own.grad for own in alone])
    norms = clip_grad_norm_per_member_([weight, log_std], 0.5, members=2)
    assert norms.tolist() == pytest.approx([10.0 * 4, 0.01 * 4])  # sqrt(16 entries) = 4
    for m in range(2):
        assert torch.allclose(weight.grad[m], expected[m][0])
        assert torch.allclose(log_std.grad[m], expected[m][1])
    assert torch.equal(weight.grad[1], torch.full((3, 4), 0.01)), "a small norm is untouched"
    total = math.sqrt(weight.grad[0].square().sum() + log_std.grad[0].square().sum())
    assert total == pytest.approx(0.5, rel=1e-4)


def test_populations_fill_to_their_size_and_never_hold_two_members_of_one_label():
    cfgs = [make_cfg([f"seed={seed}"]) for seed in range(5)]
    same_key = dict.fromkeys(range(5), ("one config",))
    assert group(same_key, cfgs, size=2) == [[0, 1], [2, 3], [4]]
    assert group({**same_key, 3: None}, cfgs, size=5) == [[0, 1, 2, 4]]  # 3 is finished
    td3 = [make_cfg(["algo=gail_td3", f"seed={seed}"]) for seed in range(2)]
    assert group(dict.fromkeys(range(2), ("td3",)), td3, size=5) == [[0, 1]]
    # Seed 0's R2 twice, with another formula: both log as hopper/gail_ppo/prob/s0.
    twins = [make_cfg(["reward=prob", "seed=0"]), make_cfg(["reward=prob", "seed=0",
             "reward.formula=D again"]), make_cfg(["reward=prob", "seed=1"])]  # fmt: skip
    assert group(dict.fromkeys(range(3), ("prob",)), twins, size=5) == [[0, 2], [1]]


def test_a_group_is_split_so_that_every_process_gets_members():
    cfgs = [make_cfg([f"seed={seed}"]) for seed in range(5)]
    same_key = dict.fromkeys(range(5), ("one config",))
    assert group(same_key, cfgs, size=5, processes=2) == [[0, 1, 2], [3, 4]]
    assert group(same_key, cfgs, size=2, processes=2) == [[0, 1], [2, 3], [4]]  # size caps
    assert group(same_key, cfgs, size=5, processes=8) == [[i] for i in range(5)]
    assert group(same_key, cfgs, size=5, processes=1) == [[0, 1, 2, 3, 4]]


def test_jobs_of_different_keys_never_share_a_population_and_the_cap_counts_them_all():
    """Keys differ where configs (but for seed and shape) or checkpoint steps do: each key is
    its own populations, while the cap spreads all 5 jobs over the 2 processes (at most 3)."""
    cfgs = [make_cfg([f"seed={seed}"]) for seed in range(5)]
    keys = {0: ("a",), 1: ("b",), 2: ("a",), 3: ("b",), 4: ("a",)}
    assert group(keys, cfgs, size=5, processes=2) == [[0, 2, 4], [1, 3]]
    assert group(keys, cfgs, size=2) == [[0, 2], [4], [1, 3]]


def test_a_sweep_runs_as_populations_by_default_and_basic_runs_jobs_one_by_one(
    tmp_path, expert_root
):
    """Both launchers write the same job folders; a population of one computes exactly what
    a separate job does."""
    args = [*checkpointed_overrides(expert_root, *SMALL_PPO, "total_steps=1024"), "seed=0,1,2"]
    outputs = {}
    for launcher in ("default", "basic"):
        folder = tmp_path / launcher
        command = [sys.executable, "-m", "ail.train", "-m", *args, f"hydra.sweep.dir={folder}",
                   "hydra.launcher.processes=2"]  # fmt: skip
        if launcher == "basic":  # its config has no `processes`
            command = [*command[:-1], "hydra/launcher=basic"]
        result = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path)
        assert result.returncode == 0, result.stderr[-2000:]
        assert "3 jobs, 3 finished" in result.stdout
        outputs[launcher] = result.stdout + result.stderr
    assert "Launching 3 jobs as 2 populations on 2 processes" in outputs["default"]
    assert "populations" not in outputs["basic"]  # Hydra's own: "Launching 3 jobs locally"
    names = {launcher: sorted(p.name for p in (tmp_path / launcher).iterdir() if p.is_dir())
             for launcher in ("default", "basic")}  # fmt: skip
    assert names["default"] == names["basic"] and len(names["basic"]) == 3
    for name in names["basic"]:
        files = {
            launcher: {p.name for p in (tmp_path / launcher / name).iterdir()}
            for launcher in ("default", "basic")
        }
        assert files["default"] == files["basic"]
    alone = job(tmp_path / "default", 2)  # the population of one
    assert rows(alone) == rows(tmp_path / "basic" / alone.name)


def test_a_population_is_described_by_its_shared_overrides_and_seeds_per_shape():
    table1 = [
        ["env=walker2d", f"reward={r}", f"seed={s}"] for r in ("logit", "prob") for s in (0, 1)
    ]
    assert describe(table1, [0, 1, 0, 1]) == (
        "env=walker2d | reward=logit seeds 0, 1 | reward=prob seeds 0, 1"
    )
    assert describe([["seed=3"], ["seed=4"]], [3, 4]) == "seeds 3, 4"
    assert describe([["reward=sqrt"]], [0]) == "reward=sqrt | seeds 0"  # the config's seed


def test_members_must_differ_only_in_seed_and_shape(tmp_path, expert_root):
    cfgs = member_cfgs(expert_root, tmp_path, [0], "total_steps=512")
    cfgs += member_cfgs(expert_root, tmp_path / "other", [1], "total_steps=512", "rl.lr=1e-3")
    with pytest.raises(ConfigError, match="rl.lr"):
        train_population(cfgs, [[], []])
    cfgs[1] = member_cfgs(expert_root, tmp_path / "env", [1], "total_steps=512", "reward=env")[0]
    with pytest.raises(ConfigError, match="reward.shape"):
        train_population(cfgs, [[], []])


@pytest.mark.parametrize(
    "algo, first, second, together",
    [
        ("gail_ppo", ["reward=sqrt"], ["reward=logit"], True),  # seed and shape: one population
        ("gail_ppo", ["reward=sqrt"], ["reward=sqrt", "rl.lr=1e-3"], False),
        ("gail_ppo", ["reward=sqrt"], ["reward=env"], False),  # a discriminator's or the env's
        ("gail_ppo", ["reward=env"], ["reward=env", "discriminator.lr=1e-3"], True),  # unread
        ("gail_ppo", ["reward=env"], ["reward=env", "experts=3"], True),  # no demonstrations
        ("gail_ppo", ["reward=sqrt"], ["reward=sqrt", "experts=3"], False),
        ("gail_ppo", ["reward=env"], ["reward=env", "obs_norm_steps=null"], False),  # PPO reads it
        ("gail_td3", ["reward=env"], ["reward=env", "obs_norm_steps=4096"], True),  # raw obs
    ],
)  # fmt: skip
def test_the_launcher_groups_exactly_the_jobs_a_population_accepts(
    tmp_path, expert_root, algo, first, second, together
):
    cfgs = member_cfgs(expert_root, tmp_path / "a", [0], *first, algo=algo)
    cfgs += member_cfgs(expert_root, tmp_path / "b", [1], *second, algo=algo)
    assert (identity(cfgs[0]) == identity(cfgs[1])) == together
    if together:
        check_members(cfgs)
    else:
        with pytest.raises(ConfigError, match="population members differ in"):
            check_members(cfgs)


def sweep(folder, expert_root, *extra, launcher="population", algo="gail_ppo"):
    """Seeds 0 and 1 as one population (one process: however many cores there are)."""
    args = checkpointed_overrides(expert_root, *SMALL[algo], "total_steps=2048", *extra)
    if launcher == "population":
        args.append("hydra.launcher.processes=1")
    return [
        sys.executable, "-m", "ail.train", "-m", *args, f"hydra.sweep.dir={folder}",
        f"hydra/launcher={launcher}", "seed=0,1",
    ]  # fmt: skip


def job(folder, seed):
    """The sweep job folder of `seed` (named by the job's overrides, here ending in a hash)."""
    configs = folder.glob("*/config.yaml")
    return next(c.parent for c in configs if yaml.safe_load(c.read_text())["seed"] == seed)


@BOTH_LEARNERS
def test_a_killed_population_resumes_every_member_to_identical_metrics(tmp_path, expert_root, algo):
    whole = tmp_path / "whole"
    command = sweep(whole, expert_root, algo=algo)
    subprocess.run(command, check=True, capture_output=True, cwd=tmp_path)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        sweep(killed, expert_root, algo=algo), cwd=tmp_path, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.time() + 300
    while len(list(killed.glob("*/checkpoint.pt"))) < 2:
        assert proc.poll() is None and time.time() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not list(killed.glob("*/summary.json"))
    done = subprocess.run(
        sweep(killed, expert_root, algo=algo), capture_output=True, text=True, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    for seed in (0, 1):
        assert rows(job(killed, seed)) == rows(job(whole, seed))
        summary = json.loads((job(killed, seed) / "summary.json").read_text())
        assert summary["resumed_from_step"] == 1024


def test_member_folders_pass_the_checks_and_report_of_separate_jobs(tmp_path, expert_root):
    folder = tmp_path / "sweep"
    subprocess.run(sweep(folder, expert_root), check=True, capture_output=True, cwd=tmp_path)
    for seed in (0, 1):
        run = job(folder, seed)
        assert {"config.yaml", "metrics.csv", "summary.json", "checkpoint.pt"} <= {
            p.name for p in run.iterdir()
        }
        assert f"[hopper/gail_ppo/positive_log/s{seed}]" in (run / "train.log").read_text()
    # the basic launcher finds both jobs finished for their configs: nothing trains again
    again = subprocess.run(
        sweep(folder, expert_root, launcher="basic"), capture_output=True, text=True, cwd=tmp_path
    )
    assert again.returncode == 0, again.stderr
    assert "2 jobs, 2 finished" in again.stdout
    # a member's folder answers only for its own config
    (other,) = member_cfgs(expert_root, tmp_path, [0], "total_steps=2048", "reward=sqrt")
    other.output_dir = str(job(folder, 0))
    with pytest.raises(FolderConflict, match="reward"):
        train(other)
    report = subprocess.run(
        [sys.executable, "-m", "ail.report", str(folder), "--out", str(tmp_path / "report")],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert report.returncode == 0, report.stderr
    with open(tmp_path / "report" / "table1.csv") as f:
        (cell,) = [r for r in csv.DictReader(f) if r["reward"] == "positive_log"]
    assert cell["n_seeds"] == "2", "both members land in one cell, as two separate seeds would"


def mean_normalized_return(run_dir: Path, steps: range) -> float:
    """The mean normalized return of a run's evaluations at `steps`."""
    at, normalized = read_evaluations(run_dir / "metrics.csv")
    values = [value for step, value in zip(at, normalized, strict=True) if int(step) in steps]
    assert values, run_dir
    return float(np.mean(values))


@pytest.mark.slow  # three members for 200k PPO steps: 3 to 10 minutes of a core
def test_members_learn_hopper_as_the_recorded_separate_runs_of_their_config_did(tmp_path):
    """Table I's hopper R3 jobs of seeds 0-2, their first 200k steps (the learning rate on the
    record's 1M-step schedule) trained as one population: the members' mean of their mean
    normalized returns over the evaluations from 180k on lies within the 99% prediction interval
    that the record's five separate runs of that config give for the mean of three more such
    runs (normal scores). Each member alone is no fixed target: a run's trajectory depends on
    the kernels' rounding, and by 200k a run may still fall within ~300 steps (~0.3: seed 0 did
    on an AMD family 26 with MKL's AVX-512 kernels, `ail.mkl`, alone 0.30 and as a member 0.23,
    and hopped with its AVX2 ones), so the three are read together. The interval lies above
    such runs and far above members that learned nothing (~0.05)."""
    budget = 200_000
    late = range(180_000, budget + 2048)  # to the end of the last 2048-step rollout
    job = ["+experiment=table1", "env=hopper", "reward=positive_log"]
    short = [f"total_steps={budget}", "rl.lr_horizon=1000000", "eval.interval=10000"]
    recorded = [  # on record, not whatever else a local multirun/ holds
        job
        for job in committed_jobs("table1")
        if job.name.startswith("env=hopper,reward=positive_log,seed=")
    ]
    assert len(recorded) == 5
    cfgs = [
        make_cfg([*job, *short, f"seed={s}"], output_dir=tmp_path / f"seed={s}") for s in (0, 1, 2)
    ]
    for seed, folder in enumerate(recorded):  # every recorded run is of this config
        assert folder.name.endswith(f"seed={seed}")
        cfg = make_cfg([*job, *short, f"seed={seed}"], output_dir=tmp_path / "composed")
        current = OmegaConf.to_container(cfg, resolve=True)
        assert differing_keys(run_folder.saved_config(folder), current) == [
            "eval.interval",
            "rl.lr_horizon",
            "total_steps",
        ]

    train_population(cfgs, [[]] * 3)
    members = [mean_normalized_return(tmp_path / f"seed={s}", late) for s in (0, 1, 2)]
    separate = [mean_normalized_return(folder, late) for folder in recorded]
    t = stats.t.ppf(0.995, len(separate) - 1)
    half = t * np.std(separate, ddof=1) * math.sqrt(1 / len(members) + 1 / len(separate))
    low, high = np.mean(separate) - half, np.mean(separate) + half
    assert low > 0.3, separate  # it tells members that hop through episodes from ones that fall
    assert low <= np.mean(members) <= high, (members, separate)


def stop_at_first_checkpoint(monkeypatch, members: int = 1) -> None:
    """The next run stops (KeyboardInterrupt) once its `members` saved their first checkpoint."""
    save = checkpoints.save_checkpoint

    def save_then_stop(member, index, *rest):
        save(member, index, *rest)
        if index == members - 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(checkpoints, "save_checkpoint", save_then_stop)


@BOTH_LEARNERS
def test_a_member_checkpoint_resumes_as_a_population_of_one(
    tmp_path, expert_root, monkeypatch, algo
):
    whole = member_cfgs(expert_root, tmp_path / "whole", [0, 1], "total_steps=2048", algo=algo)
    train_population(whole, [[], []])
    stop_at_first_checkpoint(monkeypatch, members=2)  # step 1024
    with pytest.raises(KeyboardInterrupt):
        split = member_cfgs(expert_root, tmp_path / "split", [0, 1], "total_steps=2048", algo=algo)
        train_population(split, [[], []])
    monkeypatch.undo()
    (alone,) = member_cfgs(expert_root, tmp_path / "split", [1], "total_steps=2048", algo=algo)
    summary = train(alone)
    assert summary["resumed_from_step"] == 1024
    resumed, uninterrupted = (
        rows(tmp_path / "split" / "seed=1"),
        rows(tmp_path / "whole" / "seed=1"),
    )
    assert [r["step"] for r in resumed] == [r["step"] for r in uninterrupted]
    for a, b in zip(resumed, uninterrupted, strict=True):
        assert float(a["eval_return"]) == pytest.approx(float(b["eval_return"]), rel=1e-3)


def test_members_whose_checkpoints_are_at_different_steps_are_refused(
    tmp_path, expert_root, monkeypatch
):
    """Members step in lockstep: checkpoints at 1024 and 2048 resume as separate runs, not as
    one population, and the refusal leaves both as they were."""
    ahead, behind = member_cfgs(expert_root, tmp_path, [0, 1], "total_steps=2048")
    train(ahead)
    folders = [Path(cfg.output_dir) for cfg in (ahead, behind)]
    (folders[0] / "summary.json").unlink()  # unfinished, at its last checkpoint (2048)
    stop_at_first_checkpoint(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        train(behind)  # stopped at its first checkpoint (1024)
    monkeypatch.undo()
    before = [rows(folder) for folder in folders]
    with pytest.raises(ConfigError, match=r"checkpoints are at different steps \[1024, 2048\]"):
        train_population([ahead, behind], [[], []])
    assert [rows(folder) for folder in folders] == before
    assert [run_folder.checkpoint_step(f / "checkpoint.pt") for f in folders] == [2048, 1024]


def test_a_member_that_hits_a_nan_fails_alone_and_the_others_finish(
    tmp_path, expert_root, monkeypatch
):
    update = ppo.PPO.update

    def nan_for_seed_1(self, reward_fn, steps_done):
        metrics = update(self, reward_fn, steps_done)
        if steps_done > 1024 and len(metrics) == 2:  # while seed 1 is a member
            metrics[1] = metrics[1] | {"rl/critic_loss": math.nan}
        return metrics

    monkeypatch.setattr(ppo.PPO, "update", nan_for_seed_1)
    cfgs = member_cfgs(expert_root, tmp_path, [0, 1], "total_steps=2048")
    outcomes = train_members(cfgs, [[], []])
    assert outcomes[0]["steps"] >= 2048 and outcomes[0]["resumed_from_step"] == 1024
    assert isinstance(outcomes[1], FloatingPointError)
    assert "non-finite rl/critic_loss" in (tmp_path / "seed=1" / "error.txt").read_text()
    assert not (tmp_path / "seed=1" / "summary.json").exists()
    assert "non-finite" in (tmp_path / "seed=1" / "train.log").read_text()


def test_the_launcher_leaves_a_folder_of_another_config_as_it_was(tmp_path, expert_root):
    (cfg,) = member_cfgs(expert_root, tmp_path, [0], "total_steps=512")
    train(cfg)
    before = {p.name: p.read_bytes() for p in (tmp_path / "seed=0").iterdir()}
    (other,) = member_cfgs(expert_root, tmp_path, [0], "total_steps=1024")
    (same,) = member_cfgs(expert_root, tmp_path, [0], "total_steps=512")
    keys, failures = checked_keys([other, same])
    assert isinstance(failures[0], FolderConflict) and "total_steps" in str(failures[0])
    assert keys == {1: None}, "the same config's finished job is skipped"
    assert {p.name: p.read_bytes() for p in (tmp_path / "seed=0").iterdir()} == before


def test_each_member_logs_its_own_wandb_run(tmp_path, expert_root, monkeypatch):
    from ail.metrics import wandb_id

    monkeypatch.delenv("WANDB_MODE", raising=False)  # offline, the logger's default
    cfgs = member_cfgs(expert_root, tmp_path, [0, 1], "total_steps=512", "logger=wandb")
    train_population(cfgs, [[], []])
    for seed in (0, 1):
        run_dir = tmp_path / f"seed={seed}"
        (run,) = (run_dir / "wandb").glob("offline-run-*")
        assert run.name.rsplit("-", 1)[1] == wandb_id(run_dir)
        assert (run / f"run-{wandb_id(run_dir)}.wandb").stat().st_size > 0


def test_a_td3_runs_wandb_group_names_its_sweep_and_what_ran(tmp_path):
    """TD3 configs have no rl.lr_horizon (a PPO key added later): the group still forms; a
    PPO config saved before the key is in its default's group, another horizon is not."""
    from ail.metrics import wandb_group

    job = tmp_path / "sweep" / "job"
    group = wandb_group(make_cfg(["algo=gail_td3"], output_dir=job), job)
    assert group.startswith("sweep/hopper-gail_td3-positive_log-experts5-")
    ppo = make_cfg([], output_dir=job)
    saved_before_the_key = OmegaConf.create(OmegaConf.to_container(ppo, resolve=True))
    del saved_before_the_key.rl["lr_horizon"]
    assert wandb_group(saved_before_the_key, job) == wandb_group(ppo, job)
    longer = make_cfg(["rl.lr_horizon=10000000"], output_dir=job)
    assert wandb_group(longer, job) != wandb_group(ppo, job)


LAUNCHED = [  # (command, whether Hydra composes each job)
    (["+experiment=smoke"], False),  # the four algorithms: group choices only
    (["+experiment=fig2", "env=reacher", "reward=sqrt,logit", "seed=0,1"], False),  # experts=
    (["reward=sqrt", "algo=wgail_td3", "seed=0,1,2", "hydra.launcher.processes=1"], False),
    # read Hydra's per-job node: composed by Hydra, job by job
    (["seed=0,1", "logger.group=${hydra:job.num}"], True),
    (["seed=0,1", "hydra.sweep.subdir=${hydra.job.num}"], True),
]


@pytest.mark.parametrize(
    "command, by_hydra", LAUNCHED, ids=lambda v: " ".join(v) if isinstance(v, list) else str(v)
)
def test_the_launcher_composes_each_job_as_hydras_own_sweep_does(
    command, by_hydra, tmp_path, monkeypatch
):
    """`job_configs_of` shares the composition of jobs that differ in plain values; every job's
    config is still the one Hydra's `load_sweep_config` gives it, folder included."""
    from types import SimpleNamespace

    from hydra import initialize_config_dir
    from hydra._internal.config_loader_impl import ConfigLoaderImpl
    from hydra._internal.utils import create_config_search_path
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from ail import CONF_DIR, population
    from ail.population import job_config, job_configs_of
    from ail.sweep import list_jobs

    one_by_one = []
    monkeypatch.setattr(
        population, "job_config", lambda *args: one_by_one.append(args) or job_config(*args)
    )

    command = [*command, f"hydra.sweep.dir={tmp_path}"]
    fixed = [o for o in command if "," not in o]
    jobs = [[o for o in job if not o.startswith("hydra.")] for job in list_jobs(command)]
    loader = ConfigLoaderImpl(config_search_path=create_config_search_path(str(CONF_DIR)))
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        master = loader.load_configuration("config", fixed, RunMode.MULTIRUN)
        HydraConfig.instance().set_config(master)
        context = SimpleNamespace(config_loader=loader)
        shared = job_configs_of(context, master, jobs, 0)
        alone = [job_config(context, master, job, i) for i, job in enumerate(jobs)]
    assert len(jobs) > 1
    for job, cfg, expected in zip(jobs, shared, alone, strict=True):
        assert OmegaConf.to_yaml(cfg) == OmegaConf.to_yaml(expected), job
    assert len({cfg.output_dir for cfg in shared}) == len(jobs)
    assert len(one_by_one) == (len(jobs) if by_hydra else 0)

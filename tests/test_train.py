import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from ail import checkpoints, mkl, run_folder
from ail.config import DiscriminatorConfig
from ail.demonstrations import expert_samples
from ail.discriminator import Discriminator
from ail.metrics import COLUMNS
from ail.provenance import cpu_flags, cpu_generation
from ail.schedule import discriminator_schedule
from ail.train import ConfigError, run, train
from tests.conftest import small_td3


def read_metrics(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("algo", ["gail_ppo", "wgail_ppo"])
def test_ppo_smoke_run_writes_metrics(small_run, tmp_path, algo):
    summary = train(small_run(f"algo={algo}", "rl.rollout_steps=512"))
    rows = read_metrics(tmp_path / "run")
    assert list(rows[0]) == list(COLUMNS)
    assert [int(r["step"]) for r in rows] == [1024, 2048]
    for row in rows:
        assert math.isfinite(float(row["eval_return"]))
        # normalized with the demonstrations' anchors: random 20, expert 3000
        expected = (float(row["eval_return"]) - 20.0) / (3000.0 - 20.0)
        assert float(row["normalized_return"]) == pytest.approx(expected)
        assert 0 < float(row["discriminator/d_expert"]) < 1
    assert summary["algo"] == algo and summary["steps"] == 2048
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["evaluations"] == 2
    assert (tmp_path / "run" / "config.yaml").exists()


def test_summary_reads_the_last_five_the_best_and_the_last_five_raw_evaluations(
    small_run, tmp_path
):
    """summary.json's numbers, read back from the run's own metrics.csv over 8 evaluations,
    where a window other than the last 5 would give another mean."""
    train(small_run("rl.rollout_steps=256", "eval.interval=256"))
    rows = read_metrics(tmp_path / "run")
    normalized = [float(r["normalized_return"]) for r in rows]
    raw = [float(r["eval_return"]) for r in rows]
    assert len(rows) == 8
    assert np.mean(normalized[-5:]) != pytest.approx(np.mean(normalized), abs=1e-6)  # premise
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["evaluations"] == 8
    assert summary["final_normalized_return"] == pytest.approx(np.mean(normalized[-5:]))
    assert summary["best_normalized_return"] == pytest.approx(max(normalized))
    assert summary["final_return"] == pytest.approx(np.mean(raw[-5:]))


@pytest.mark.parametrize("keep_policies", [False, True])
def test_best_pt_is_replaced_only_by_a_better_evaluation(tmp_path, monkeypatch, keep_policies):
    """best.pt holds the best-evaluated policy so far (a tie keeps the earlier one); with
    eval.keep_policies every evaluated policy is kept besides, under its step."""
    monkeypatch.setattr(
        checkpoints, "policy_snapshot",
        lambda member, index, parts, counters, stats: stats | {"step": counters.steps},
    )  # fmt: skip
    cfg = OmegaConf.create({"eval": {"keep_policies": keep_policies}})
    member = checkpoints.Member(cfg, [], tmp_path)
    best = []
    for step, value in zip(range(1, 7), [1.0, 3.0, 2.0, 3.0, -1.0, 5.0], strict=True):
        counters = checkpoints.Counters(steps=step)
        checkpoints.save_evaluated_policy(member, 0, None, counters, {"eval_return": value})
        best.append(torch.load(tmp_path / run_folder.BEST)["step"])
    assert best == [1, 2, 2, 2, 2, 6] and member.best_return == 5.0
    kept = sorted(path.name for path in (tmp_path / run_folder.POLICIES).glob("*.pt"))
    assert kept == ([f"{step:09d}.pt" for step in range(1, 7)] if keep_policies else [])


@pytest.mark.parametrize(
    "algo, reward, sign",
    [("gail_td3", "sqrt", -1), ("wgail_td3", "sqrt", -1), ("gail_td3", "negative_log", 1)],
)
def test_td3_smoke_run_writes_metrics_and_its_critic_follows_the_rewards_sign(
    small_run, tmp_path, algo, reward, sign
):
    """A short TD3 run writes its rows; its actor's loss, -Q(s, pi(s)), has the sign opposite
    to the shape's rewards (R8 > 0, R4 < 0): the critic learns from the relabelled reward."""
    summary = train(small_run(*small_td3(algo), "rl.start_steps=512", f"reward={reward}"))
    rows = read_metrics(tmp_path / "run")
    assert [int(r["step"]) for r in rows] == [1024, 2048]
    for row in rows:
        expected = (float(row["eval_return"]) - 20.0) / (3000.0 - 20.0)
        assert float(row["normalized_return"]) == pytest.approx(expected)
    for key in ("rl/critic_loss", "rl/actor_loss", "discriminator/loss"):
        assert math.isfinite(float(rows[-1][key])), key
    assert float(rows[-1]["rl/actor_loss"]) * sign > 0
    shaped = float(rows[-1]["reward/shaped_mean"])  # the premise, as logged: the relabelled
    assert shaped * -sign > 0  # rewards' sign (a logging of another tensor would show here)
    assert summary["algo"] == algo and summary["steps"] == 2048


@pytest.mark.parametrize(
    "algo",
    # TD3's bf16 update is also checked on its own (test_learners): its whole run is slow
    [pytest.param("gail_td3", marks=pytest.mark.slow), "wgail_ppo"],
)
def test_bf16_run_trains_records_its_precision_and_differs_from_fp32(small_run, tmp_path, algo):
    extra = ["rl.start_steps=512"] if algo.endswith("td3") else ["rl.rollout_steps=512"]
    runs = {}
    for precision in ("fp32", "bf16"):
        cfg = small_run(f"algo={algo}", f"precision={precision}", *extra)
        cfg.output_dir = str(tmp_path / precision)
        train(cfg)
        runs[precision] = read_metrics(tmp_path / precision)
        saved = OmegaConf.load(tmp_path / precision / "config.yaml")
        assert saved.precision == precision
    low, exact = runs["bf16"], runs["fp32"]
    assert [int(r["step"]) for r in low] == [1024, 2048]
    assert all(math.isfinite(float(r["eval_return"])) for r in low)
    loss = "discriminator/loss"
    assert float(low[-1][loss]) != float(exact[-1][loss])  # the updates ran in bf16
    # close at the first discriminator update: its mean sigmoid output on the expert data over
    # that update's steps (not its loss: WGAN's is a small difference of two means, which
    # hardware bf16's rounding moved by half of itself), 1e-4 apart against 14% for a second
    # seed (measured, wgail_ppo); later the runs' policies, and so their data, drift apart as
    # two seeds' would
    expert_output = "discriminator/d_expert"
    assert float(low[0][expert_output]) == pytest.approx(float(exact[0][expert_output]), rel=0.01)


def test_env_reward_trains_without_demonstrations(small_run, tmp_path):
    cfg = small_run("reward=env", "rl.rollout_steps=512", "demonstrations.root=/nonexistent")
    summary = train(cfg)
    assert summary["algo"] == "ppo"
    rows = read_metrics(tmp_path / "run")
    assert rows[0]["discriminator/loss"] == "" and math.isnan(float(rows[0]["normalized_return"]))


def test_same_seed_same_metrics_other_seed_differs(small_run, tmp_path):
    def run(seed, name):
        cfg = small_run("rl.rollout_steps=512", "total_steps=1024", f"seed={seed}")
        cfg.output_dir = str(tmp_path / name)
        train(cfg)
        return [
            {k: v for k, v in r.items() if k not in ("time", "steps_per_s")}
            for r in read_metrics(tmp_path / name)
        ]

    assert run(0, "a") == run(0, "b")
    assert run(0, "a") != run(1, "c")


@pytest.mark.parametrize("algo", [["algo=gail_ppo", "rl.rollout_steps=512"], small_td3()])
def test_a_run_draws_nothing_from_torchs_or_numpys_global_generators(small_run, algo):
    """Every draw comes from the members' own generators and the envs' segment seeds, so a
    run's results cannot depend on what else its process drew (a population's other members,
    a notebook's earlier cells); checkpoints need not save the global states."""
    torch.manual_seed(7)
    np.random.seed(7)
    torch_state, numpy_state = torch.get_rng_state(), np.random.get_state()[1].copy()
    train(small_run(*algo, "checkpoint.interval=1024"))
    assert torch.equal(torch.get_rng_state(), torch_state)
    assert np.array_equal(np.random.get_state()[1], numpy_state)


def test_bad_budget_fails_before_training(small_run, tmp_path):
    with pytest.raises(ConfigError, match="total_steps must be a positive integer"):
        train(small_run("total_steps=0"))
    assert not (tmp_path / "run").exists()


def test_a_rollout_smaller_than_a_discriminator_batch_is_a_clear_error(small_run):
    """Found only at the first discriminator update (the batch is capped by the expert samples,
    known once they are loaded), and then as a setting's error."""
    cfg = small_run("rl.rollout_steps=8", "rl.minibatches=2", "discriminator.update_every=8")
    batch = min(cfg.discriminator.batch_size, expert_samples(cfg))
    assert batch > 8
    with pytest.raises(ConfigError, match=f"batch is {batch} samples of the policy's rollout of "
                       "rl.rollout_steps=8: raise rl.rollout_steps"):  # fmt: skip
        train(cfg)


def test_extra_rl_key_is_rejected(small_run):
    with pytest.raises(ConfigError, match="lrr"):
        train(small_run("+rl.lrr=3"))


def test_cuda_without_gpu_is_a_clear_error(small_run, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # also on a GPU machine
    with pytest.raises(ConfigError, match="no CUDA GPU"):
        train(small_run("device=cuda"))


def test_bf16_on_a_gpu_without_bf16_is_a_clear_error(small_run, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda: False)
    with pytest.raises(ConfigError, match="no bf16 matmuls: use precision=fp32"):
        train(small_run("device=cuda", "precision=bf16"))


def test_wandb_logger_writes_an_offline_run(small_run, tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    train(small_run("logger=wandb", "logger.mode=offline", "rl.rollout_steps=512",
                    "total_steps=1024"))  # fmt: skip
    runs = list((tmp_path / "run" / "wandb").glob("offline-run-*"))
    assert len(runs) == 1
    assert any(runs[0].glob("*.wandb")), "the offline run holds its logged data"


@pytest.mark.parametrize(
    "algo, extra",
    [
        ("gail_ppo", ["rl.rollout_steps=1024", "rl.minibatches=4"]),
        ("gail_td3", ["rl.start_steps=1024", "rl.batch_size=32"]),
    ],
)
def test_discriminator_takes_the_documented_gradient_steps(small_run, monkeypatch, algo, extra):
    """20 trajectories of 40 = 800 expert samples: 6 batches of 128. Kostrikov's epoch (ppo)
    pairs them with the 8 policy batches of 1024 steps, DOIL's (td3) passes over them: 6 per
    epoch either way; 3 warm-up epochs for the first update, then 2."""
    steps = []
    update = Discriminator.update

    def counting(self, policy_batches, expert_batches):
        pairs = list(zip(policy_batches, expert_batches, strict=True))
        steps.append((len(pairs), {p[0].shape[1] for pair in pairs for p in pair}))
        return update(self, iter(p for p, _ in pairs), iter(e for _, e in pairs))

    monkeypatch.setattr(Discriminator, "update", counting)
    train(
        small_run(
            f"algo={algo}",
            *extra,
            "experts=20",
            "demonstrations.subsample=1",
            "total_steps=3072",
            "discriminator.update_every=1024",
            "discriminator.warmup_updates=1",
            "discriminator.warmup_epochs=3",
            "discriminator.epochs=2",
        )  # fmt: skip
    )
    assert steps == [(18, {128}), (12, {128}), (12, {128})]


@pytest.mark.parametrize(
    "epoch_over, experts, subsample, update_every, expected",
    [
        ("min", 5, 20, 2048, (50, 1 * 5)),  # Kostrikov, 5 trajectories of 200 every 20th: 50
        ("min", 20, 1, 2048, (128, 6 * 5)),  # 800 samples: 6 expert batches, 16 policy batches
        ("min", 20, 1, 512, (128, 4 * 5)),  # the policy's 4 batches end the epoch first
        ("expert", 20, 1, 512, (128, 6 * 5)),
        ("policy", 20, 1, 2048, (128, 16 * 5)),  # 2048 policy samples
    ],
)
def test_discriminator_schedule(epoch_over, experts, subsample, update_every, expected):
    d_cfg = OmegaConf.structured(
        DiscriminatorConfig(name="gan", epoch_over=epoch_over, update_every=update_every)
    )
    samples = experts * (200 if subsample == 20 else 40) // subsample
    assert discriminator_schedule(d_cfg, updates_done=10, expert_samples=samples) == expected
    assert discriminator_schedule(d_cfg, 9, samples)[1] == expected[1] // 5 * 100  # warm-up


def test_python_entry_point_composes_and_returns_the_summary(tmp_path, expert_root):
    summary = run(
        f"demonstrations.root={expert_root}", "reward=sqrt", "total_steps=512",
        "rl.rollout_steps=256", "rl.minibatches=2", "eval.interval=256", "eval.episodes=1",
        output_dir=tmp_path / "run",
    )  # fmt: skip
    assert summary["reward"] == "sqrt" and summary["steps"] == 512
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == summary


def test_the_run_log_says_what_runs_and_holds_the_progress_lines(tmp_path, expert_root):
    result = subprocess.run(
        [
            sys.executable, "-m", "ail.train", f"demonstrations.root={expert_root}",
            "total_steps=1024", "rl.rollout_steps=512", "rl.minibatches=2", "eval.episodes=1",
            "logger.log_every=512", f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    lines = (tmp_path / "run" / "train.log").read_text().splitlines()
    assert "1024 steps of gail_ppo (gan + ppo) with R3 positive_log on Hopper-v5" in lines[0]
    assert str(tmp_path / "run") in lines[0]
    progress = [line for line in lines if "step 1024/1024" in line]
    assert len(progress) == 1 and "(normalized " in progress[0]
    assert not any("\x1b[" in line for line in lines)  # no terminal colours in the file


def test_the_summary_records_the_commit_the_libraries_and_the_machine(tmp_path, expert_root):
    import platform

    import mujoco
    import numpy as np

    summary = run(
        f"demonstrations.root={expert_root}", "total_steps=256", "rl.rollout_steps=256",
        "rl.minibatches=2", "eval.interval=256", "eval.episodes=1",
        output_dir=tmp_path / "run",
    )  # fmt: skip
    written = json.loads((tmp_path / "run" / "summary.json").read_text())["provenance"]
    assert written == summary["provenance"]
    assert len(written["commit"]) == 40 and isinstance(written["dirty"], bool)  # a checkout
    versions = written["versions"]
    assert versions["python"] == platform.python_version()
    assert (versions["torch"], versions["mujoco"], versions["numpy"]) == (
        torch.__version__, mujoco.__version__, np.__version__,
    )  # fmt: skip
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    assert written["cpu"] and written["gpu"] == gpu
    assert written["cpu_flags"] == cpu_flags()  # the features that decide bf16's speed
    assert written["cpu_generation"] == cpu_generation()  # Zen 1 or Zen 3 under "AMD EPYC"
    # whether MKL ran its Intel kernels on an AMD CPU (test_mkl: a process with the library)
    assert written["mkl_vendor_check_bypassed"] == mkl.vendor_check_bypassed()
    # one process ran it all: one segment
    segments = json.loads((tmp_path / "run" / "summary.json").read_text())["segments"]
    assert segments == [{"from_step": 0, "provenance": written}]


def test_the_cpu_features_are_the_kernels_flags_of_interest(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nflags\t\t: fpu amx_tile sse avx2 avx512fx\n"
                       "processor\t: 1\nflags\t\t: fpu avx512f\n")  # fmt: skip
    assert cpu_flags(str(cpuinfo)) == ["avx2", "amx_tile"]  # CPU_FLAGS' order, the first CPU's
    assert cpu_flags(str(tmp_path / "absent")) == []


def test_the_cpu_generation_is_the_first_cpus_family_and_model_numbers(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\ncpu family\t: 23\nmodel\t\t: 1\nmodel name\t: AMD EPYC\n"
                       "\nprocessor\t: 1\ncpu family\t: 25\nmodel\t\t: 17\n")  # fmt: skip
    assert cpu_generation(str(cpuinfo)) == "family 23 model 1"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: a CPU without family numbers\n")
    assert cpu_generation(str(cpuinfo)) is None
    assert cpu_generation(str(tmp_path / "absent")) is None


def test_a_td3_runs_redirected_output_holds_no_terminal_colours(tmp_path, expert_root):
    """TorchRL colours its INFO lines (its replay buffer's allocation); a log file that a
    redirected run writes must read as text."""
    result = subprocess.run(
        [
            sys.executable, "-m", "ail.train", "algo=gail_td3",
            f"demonstrations.root={expert_root}", "total_steps=512", "rl.start_steps=256",
            "rl.batch_size=32", "eval.episodes=1", "eval.interval=512",
            "discriminator.start_steps=0", "discriminator.warmup_updates=0",
            "discriminator.epochs=1", f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    assert "step 512/512" in result.stdout
    for text in (result.stdout, result.stderr, (tmp_path / "run" / "train.log").read_text()):
        assert "\x1b[" not in text


def test_a_progress_line_gives_no_eta_from_an_interval_of_the_warm_up(monkeypatch, caplog):
    """TD3's uniform warm-up runs far faster than its learning: a progress line whose interval
    began before the learner learned gives no ETA; the next one's is at the learning rate."""
    from ail import metrics

    now = [0.0]
    monkeypatch.setattr(metrics.time, "time", lambda: now[0])
    progress = metrics.Progress(100_000, 10_000, "x", None, learning=False)
    with caplog.at_level("INFO", logger="ail.train"):
        for seconds, steps, learning in ((10, 10_000, False), (20, 20_000, True),
                                         (120, 30_000, True)):  # fmt: skip
            now[0] = seconds
            progress.update(steps, learning=learning)
    lines = [r.getMessage() for r in caplog.records]
    assert [line.split(" | ")[1] for line in lines] == [
        "1000 steps/s",
        "1000 steps/s",
        "100 steps/s",
    ]
    assert [line.split(" | ")[-1] for line in lines] == [
        "eta after the warm-up", "eta after the warm-up", "eta 11.7 min",  # 70k steps at 100/s
    ]  # fmt: skip

import csv
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from omegaconf import OmegaConf

from ail import PROJECT_ROOT
from ail.metrics import COLUMNS
from ail.report import (
    ReportError,
    build_report,
    iqm,
    main,
    mean_ci,
    pooled_iqm,
    probability_of_improvement,
    read_paper_results,
    stratified_bootstrap_ci,
)
from ail.rewards import PAPER_IDS
from tests.conftest import fake_demonstrations

EVAL_STEPS = [2000, 4000, 6000, 8000, 10000, 12000]


def final_value(env, algo, reward, experts, seed):
    """The known final normalized return of each synthetic run."""
    return (
        {"hopper": 0.5, "bipedalwalker": 0.2}[env]
        + {"prob": 0.3, "sqrt": 0.1}[reward]
        + {"gail_ppo": 0.0, "wgail_td3": -0.1}[algo]
        + 0.01 * experts
        + 0.05 * seed
    )


def write_run(folder, env, algo, reward, experts, seed, final=None, steps=EVAL_STEPS):
    """A run folder as ail.train leaves it; unfinished (no summary.json) when final is None."""
    folder.mkdir(parents=True)
    discriminator, rl = ("wgan" if algo.startswith("wgail") else "gan"), algo.split("_")[1]
    config = {
        "env": {"name": env, "id": f"{env.capitalize()}-v5"},
        "reward": {
            "name": reward,
            "paper_id": PAPER_IDS[reward],
            "shape": {"_target_": f"ail.rewards.{reward}", "_partial_": True},
        },
        "discriminator": {"name": discriminator},
        "rl": {"name": rl},
        "experts": experts,
        "seed": seed,
        "total_steps": EVAL_STEPS[-1],
    }
    OmegaConf.save(OmegaConf.create(config), folder / "config.yaml")
    end = math.nan if final is None else final
    with open(folder / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, restval="")
        writer.writeheader()
        for i, step in enumerate(steps):  # a ramp up to the final value
            writer.writerow({"step": step, "normalized_return": end * (i + 1) / len(steps)})
    if final is not None:
        summary = {"env": env, "algo": algo, "reward": reward, "experts": experts, "seed": seed}
        summary["final_normalized_return"] = final
        (folder / "summary.json").write_text(json.dumps(summary))


@pytest.fixture(scope="module")
def grid_report(tmp_path_factory):
    """2 tasks x 2 shapes x experts 1, 5 x 2 algorithms x 2 seeds, in numbered job folders
    as a Hydra sweep leaves them: grouping has to come from the configs."""
    root = tmp_path_factory.mktemp("grid")
    job = 0
    for env in ("hopper", "bipedalwalker"):
        for reward in ("prob", "sqrt"):
            for experts in (1, 5):
                for algo in ("gail_ppo", "wgail_td3"):
                    for seed in (0, 1):
                        final = final_value(env, algo, reward, experts, seed)
                        folder = root / "multirun" / "2025-01-01" / "10-00-00" / str(job)
                        write_run(folder, env, algo, reward, experts, seed, final)
                        job += 1
    out = root / "report"
    return build_report([root / "multirun"], out), out


def read_table(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_table1_holds_the_mean_over_seeds_of_gail_ppo_with_5_experts(grid_report):
    report, out = grid_report
    assert report["setting"] == ("gail_ppo", 5)
    rows = read_table(out / "table1.csv")
    assert {(r["env"], r["reward"]) for r in rows} == {
        (env, reward) for env in ("hopper", "bipedalwalker") for reward in ("prob", "sqrt")
    }
    for row in rows:
        expected = np.mean(
            [final_value(row["env"], "gail_ppo", row["reward"], 5, seed) for seed in (0, 1)]
        )
        assert float(row["mean"]) == pytest.approx(expected, abs=1e-6)
        assert float(row["ci_low"]) <= float(row["mean"]) <= float(row["ci_high"])
        assert float(row["ci_low"]) < float(row["ci_high"])  # two different seeds
        assert (row["algo"], row["experts"], row["n_seeds"]) == ("gail_ppo", "5", "2")
        assert row["paper_id"] == PAPER_IDS[row["reward"]]


def test_table1_md_says_what_it_covers_and_sets_the_paper_beside_it(grid_report):
    text = (grid_report[1] / "table1.md").read_text()
    assert "GAIL-PPO, 5 expert trajectories" in text
    hopper_prob = np.mean([final_value("hopper", "gail_ppo", "prob", 5, s) for s in (0, 1)])
    prob_row = next(line for line in text.splitlines() if line.startswith("| R2 prob |"))
    assert f"{hopper_prob:.3f}" in prob_row
    side_by_side = [line for line in text.splitlines() if line.startswith("| R2 prob |")][-1]
    assert "0.895" in side_by_side and "1.007" in side_by_side  # bipedalwalker, hopper
    assert "| R5 exp | — |" in text  # a shape without runs keeps its row


def test_the_figures_are_written(grid_report):
    report, out = grid_report
    for name in ("fig2.png", "fig2.pdf", "fig3.png", "fig3.pdf", "curves.png"):
        assert (out / name).stat().st_size > 1000, name
        assert name in report["files"]
    assert report["notes"] == []


def test_summary_counts_runs_and_compares_shapes_with_positive_log(grid_report):
    text = (grid_report[1] / "summary.md").read_text()
    assert "Runs found: 32 (32 finished, 0 unfinished)" in text
    assert "R2 prob | 4 | 2 |" in text  # 4 runs on 2 tasks in GAIL-PPO, 5 experts
    assert "no task has runs of both" in text  # there is no positive_log run to compare with


def test_unfinished_and_unnormalized_runs_are_listed_not_dropped(tmp_path, capsys):
    for seed in (0, 1):
        write_run(tmp_path / "runs" / f"a{seed}", "hopper", "gail_ppo", "prob", 5, seed, 0.8)
    write_run(tmp_path / "runs" / "running", "hopper", "gail_ppo", "prob", 5, 2, steps=[2000])
    write_run(tmp_path / "runs" / "no_anchors", "hopper", "gail_ppo", "sqrt", 5, 0, math.nan)
    hydra_copy = tmp_path / "runs" / "a0" / ".hydra"  # Hydra's own files are not a run
    shutil.copytree(tmp_path / "runs" / "a0", hydra_copy)

    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "fig3.png").write_bytes(b"an earlier report's figure")
    assert main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "found 4 runs: 3 finished, 1 unfinished" in printed
    assert "unfinished:" in printed and "running" in printed
    assert "fig3 skipped: no finished bipedalwalker run" in printed

    summary = (tmp_path / "out" / "summary.md").read_text()
    unfinished = summary.split("## Unfinished runs")[1].split("##")[0]
    assert "running: hopper gail_ppo R2 prob experts=5 seed=2: step 2000 of 12000" in unfinished
    assert "no_anchors" in summary.split("without a normalized return")[1].split("##")[0]
    assert "fig3 skipped" in summary
    rows = read_table(tmp_path / "out" / "table1.csv")
    assert [(r["reward"], r["n_seeds"], float(r["mean"])) for r in rows] == [("prob", "2", 0.8)]
    assert not (tmp_path / "out" / "fig3.png").exists()  # skipped, and not left stale


def test_a_seed_counted_twice_and_unequal_budgets_are_warned_about(tmp_path):
    write_run(tmp_path / "a", "hopper", "gail_ppo", "prob", 5, 0, 0.5)
    write_run(tmp_path / "rerun_of_a", "hopper", "gail_ppo", "prob", 5, 0, 0.7)
    write_run(tmp_path / "short", "hopper", "gail_ppo", "prob", 5, 1, 0.3, steps=[2000, 4000])
    config = OmegaConf.load(tmp_path / "short" / "config.yaml")
    config.total_steps = 4000
    OmegaConf.save(config, tmp_path / "short" / "config.yaml")
    build_report([tmp_path], tmp_path / "out")
    warnings = (tmp_path / "out" / "summary.md").read_text().split("## Warnings")[1]
    assert "seed 0 is in 2 finished runs, all counted" in warnings
    assert "total_steps [4000, 12000] are averaged together" in warnings
    assert read_table(tmp_path / "out" / "table1.csv")[0]["n_seeds"] == "3"


def test_without_the_papers_setting_the_table_says_which_it_shows(tmp_path):
    for seed in (0, 1):
        write_run(tmp_path / f"s{seed}", "hopper", "wgail_td3", "sqrt", 1, seed, 0.1 * seed)
    report = build_report([tmp_path], tmp_path / "out")
    assert report["setting"] == ("wgail_td3", 1)
    text = (tmp_path / "out" / "table1.md").read_text()
    assert "WGAIL-TD3, 1 expert trajectory" in text and "not directly comparable" in text


def test_no_runs_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match="no runs found under"):
        build_report([tmp_path / "empty"], tmp_path / "out")
    assert main([str(tmp_path / "empty"), "--out", str(tmp_path / "out")]) == 1
    error = capsys.readouterr().err
    assert error == f"error: no runs found under {tmp_path / 'empty'}\n"


def test_iqm_cuts_the_lowest_and_highest_quarter():
    assert iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm(np.array([0.0, 1.0, 1.0, 100.0])) == pytest.approx(1.0)
    assert pooled_iqm([np.array([1.0, 2.0]), np.array([3.0, 4.0, 5.0, 6.0, 7.0, 8.0])]) == 4.5


def test_probability_of_improvement_counts_ties_as_half():
    # task a: x beats y in 4 of 9 pairs and ties once -> 4.5 / 9; task b: always -> 1
    x = [np.array([1.0, 2.0, 3.0]), np.array([1.0])]
    y = [np.array([0.0, 2.0, 4.0]), np.array([0.0])]
    assert probability_of_improvement(x, y) == pytest.approx(0.75)
    assert probability_of_improvement(y, x) == pytest.approx(0.25)
    low, high = stratified_bootstrap_ci(probability_of_improvement, x, y)
    assert 0.5 <= low <= 0.75 <= high <= 1.0
    assert stratified_bootstrap_ci(probability_of_improvement, x, y) == (low, high)


def test_mean_interval_is_deterministic_and_brackets_the_mean():
    values = np.array([0.1, 0.4, 0.5, 0.9, 1.0])
    low, high = mean_ci(values)
    assert low < values.mean() < high and (low, high) == mean_ci(values)
    assert mean_ci(np.array([0.3])) == (0.3, 0.3)


def test_paper_results_hold_table_one():
    paper = read_paper_results()
    assert len(paper) == 8 * 6
    assert {env for _, env in paper} == {
        "ant",
        "bipedalwalker",
        "halfcheetah",
        "hopper",
        "reacher",
        "walker2d",
    }
    assert paper[("logit", "bipedalwalker")] == "0.324"
    assert paper[("negative_log", "bipedalwalker")] == "0.020"
    assert paper[("sqrt", "walker2d")] == "1.017"


@pytest.mark.slow
def test_report_of_a_real_multirun(tmp_path):
    fake_demonstrations(tmp_path / "experts")
    command = [
        sys.executable,
        "-m",
        "ail.train",
        "-m",
        "reward=prob,sqrt",
        "seed=0,1",
        "total_steps=1024",
        "rl.rollout_steps=512",
        "eval.interval=512",
        "eval.episodes=1",
        "discriminator.warmup_updates=0",
        "discriminator.epochs=1",
        "discriminator.update_every=512",
        f"demonstrations.root={tmp_path / 'experts'}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    ]
    subprocess.run(command, cwd=PROJECT_ROOT, check=True, capture_output=True, timeout=600)

    report = build_report([tmp_path / "sweep"], tmp_path / "report", fig3_env="hopper")
    assert len(report["runs"]) == 4 and report["unfinished"] == []
    for name in report["files"]:
        assert (tmp_path / "report" / name).stat().st_size > 0, name
    assert len(report["files"]) == 8  # the two tables, five figure files, summary.md
    rows = read_table(tmp_path / "report" / "table1.csv")
    assert [(r["reward"], r["env"], r["n_seeds"]) for r in rows] == [
        ("prob", "hopper", "2"),
        ("sqrt", "hopper", "2"),
    ]

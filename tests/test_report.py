import csv
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from ail import PROJECT_ROOT
from ail.demonstrations import write_metadata
from ail.files import sha256_of
from ail.metrics import COLUMNS, FINAL_WINDOW
from ail.report import build_report, main, readme_markers
from ail.report.figures import draw_fig2, draw_fig3, draw_fig3_curves
from ail.report.references import read_paper_results
from ail.report.runs import (
    FINALS,
    CellKey,
    ReportError,
    find_run_folders,
    group_cells,
    input_listing,
    load_runs,
)
from ail.rewards import PAPER_IDS
from tests.conftest import fake_demonstrations, make_cfg

EVAL_STEPS = [2000, 4000, 6000, 8000, 10000, 12000]


def final_value(env, algo, reward, experts, seed):
    """The known final normalized return of each synthetic run."""
    return (
        {"hopper": 0.5, "bipedalwalker": 0.2}[env]
        + {"prob": 0.3, "sqrt": 0.1}[reward]
        + {"gail_ppo": 0.0, "wgail_td3": -0.1}[algo]
        + 0.01 * experts
        + 0.01 * seed  # seeds close enough for two of them to give a narrow t-interval
    )


def write_run(
    folder,
    env,
    algo,
    reward,
    experts,
    seed,
    final=None,
    steps=EVAL_STEPS,
    values=None,
    overrides=(),
    versions=None,
):
    """A run folder as ail.train leaves it. `values`: the normalized return of each evaluation
    (`final` at every one by default); summary.json as RunRecorder writes it, unless both are
    None (an unfinished run). `overrides`: dotted config overrides, e.g. "total_steps=2000"."""
    folder.mkdir(parents=True)
    discriminator, rl = ("wgan" if algo.startswith("wgail") else "gan"), algo.split("_")[1]
    config = {
        "env": {"name": env, "id": f"{env.capitalize()}-v5"},
        "reward": {  # "env": the environment's own reward, no shape
            "name": reward,
            "paper_id": PAPER_IDS.get(reward, ""),
            "shape": None
            if reward == "env"
            else {"_target_": f"ail.rewards.{reward}", "_partial_": True},
        },
        "discriminator": {"name": discriminator, "lr": 0.0003},
        "rl": {"name": rl},
        "experts": experts,
        "seed": seed,
        "total_steps": steps[-1],
    }
    config = OmegaConf.merge(config, OmegaConf.from_dotlist(list(overrides)))
    OmegaConf.save(config, folder / "config.yaml")
    finished = values is not None or final is not None
    if values is None:
        values = [math.nan if final is None else final] * len(steps)
    with open(folder / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, restval="")
        writer.writeheader()
        for step, value in zip(steps, values, strict=True):
            writer.writerow({"step": step, "normalized_return": value})
    if finished:
        tail = values[-FINAL_WINDOW:]
        summary = {"env": env, "algo": algo, "reward": reward, "experts": experts, "seed": seed}
        summary["final_normalized_return"] = sum(tail) / len(tail)
        if versions is not None:
            summary["provenance"] = {"commit": "abc", "dirty": False, "versions": versions}
        (folder / "summary.json").write_text(json.dumps(summary))


def read_table(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def section(text, heading):
    """The lines of a summary.md section, without the leading `- `."""
    body = text.split(f"## {heading}")[1].split("\n## ")[0]
    return [line[2:] for line in body.splitlines() if line.startswith("- ")]


@pytest.fixture(autouse=True, scope="module")
def few_bootstrap_replications():
    """rliable's 2000 bootstrap replications cost seconds a report; what these tests check of
    the intervals (where they lie, how they are written and drawn) 200 show as well."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("ail.report.aggregate.REPS", 200)
        yield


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


# ------------------------------------------------------------------------------ Table I


def test_table1_holds_the_mean_over_seeds_of_gail_ppo_with_5_experts(grid_report):
    report, out = grid_report
    assert report["setting"] == ("gail_ppo", 5)
    rows = [row for row in read_table(out / "table1.csv") if row["reward"] != "zero_action"]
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
        assert (row["statistic"], row["total_steps"], row["variant"]) == ("last5", "12000", "")
        assert row["paper_id"] == PAPER_IDS[row["reward"]]
        assert float(row["paper"]) == read_paper_results()[(row["reward"], row["env"])]
        assert row["paper_in_ci"] == "false"  # the synthetic numbers are far from the paper's


def test_table1_md_says_what_it_covers_and_sets_the_paper_beside_it(grid_report):
    text = (grid_report[1] / "table1.md").read_text()
    assert text.startswith(
        "# Table I: final normalized return (mean of the last 5 evaluations) by reward shape, "
        "12000 steps"
    )
    assert "GAIL-PPO, 5 expert trajectories" in text
    assert "| budget (total_steps) | 12000 | 12000 |" in text  # bipedalwalker, hopper
    hopper_prob = np.mean([final_value("hopper", "gail_ppo", "prob", 5, s) for s in (0, 1)])
    prob_row = next(line for line in text.splitlines() if line.startswith("| R2 prob |"))
    assert f"{hopper_prob:.3f}" in prob_row and "(n=2)" in prob_row
    assert "paper 0.895 outside" in prob_row and "paper 1.007 outside" in prob_row
    assert "| R5 exp | — | — |" in text  # a shape without runs keeps its row
    assert "| zero-action policy |" in text
    # the reacher sentence gives the paper's range, and ours only where reacher has runs
    assert "On reacher it scores" in text and "the paper's 0.887 to 0.924." in text
    assert "our shapes' means" not in text


def test_paper_in_ci_and_the_zero_action_row(tmp_path):
    experts = tmp_path / "experts"
    write_metadata(experts / "hopper", {"zero_action_normalized_return": 0.123})
    root = f"demonstrations.root={experts}"
    for seed, (prob, sqrt) in enumerate([(0.95, 0.2), (1.05, 0.3)]):
        write_run(tmp_path / "runs" / f"p{seed}", "hopper", "gail_ppo", "prob", 5, seed, prob,
                  overrides=[root])  # fmt: skip
        write_run(tmp_path / "runs" / f"s{seed}", "hopper", "gail_ppo", "sqrt", 5, seed, sqrt,
                  overrides=[root])  # fmt: skip
        # a task the paper did not run, and without expert metadata
        write_run(tmp_path / "runs" / f"o{seed}", "pendulum", "gail_ppo", "prob", 5, seed, 0.5,
                  overrides=[f"demonstrations.root={tmp_path / 'nowhere'}"])  # fmt: skip
    build_report([tmp_path / "runs"], tmp_path / "out")

    rows = {(r["reward"], r["env"]): r for r in read_table(tmp_path / "out" / "table1.csv")}
    assert (rows[("prob", "hopper")]["paper"], rows[("prob", "hopper")]["paper_in_ci"]) == (
        "1.007",
        "true",  # inside the t-interval of 0.95 and 1.05, [0.365, 1.635]
    )
    assert (rows[("sqrt", "hopper")]["paper"], rows[("sqrt", "hopper")]["paper_in_ci"]) == (
        "1.005",
        "false",  # far above that of 0.2 and 0.3, [-0.385, 0.885]
    )
    assert (rows[("prob", "pendulum")]["paper"], rows[("prob", "pendulum")]["paper_in_ci"]) == (
        "",
        "",
    )
    assert float(rows[("zero_action", "hopper")]["mean"]) == pytest.approx(0.123)
    assert rows[("zero_action", "pendulum")]["mean"] == ""
    text = (tmp_path / "out" / "table1.md").read_text()
    assert "| R2 prob | 1.000 [0.365, 1.635] (n=2); paper 1.007 inside | 0.500" in text
    assert "paper 1.005 outside" in text
    assert "| zero-action policy | 0.123 | — |" in text
    brief = (tmp_path / "out" / "table1_brief.md").read_text()
    assert "| reward | hopper | pendulum |" in brief
    assert "| R2 prob | 1.000 (2) / 1.007 ✓ | 0.500 (2) |" in brief
    assert "| R8 sqrt | 0.250 (2) / 1.005 ✗ | — |" in brief
    assert "| paper inside our 95% t-interval | 1 of 2 | — |" in brief  # the paper ran no pendulum
    assert "| zero-action policy | 0.123 | — |" in brief


def test_the_reference_row_is_read_from_the_backends_true_reward_runs_only(tmp_path):
    """PPO on the environment's reward at Table I's budget; never an imitation run, TD3 on
    the true reward, or a run of another budget."""
    for seed, final in enumerate([0.8, 0.9, 1.0]):
        write_run(tmp_path / "runs" / f"env{seed}", "hopper", "gail_ppo", "env", 5, seed, final)
        write_run(tmp_path / "runs" / f"p{seed}", "hopper", "gail_ppo", "prob", 5, seed, 0.1)
        write_run(tmp_path / "runs" / f"td3{seed}", "hopper", "gail_td3", "env", 5, seed, 0.0)
        write_run(tmp_path / "runs" / f"short{seed}", "hopper", "gail_ppo", "env", 5, seed, 0.0,
                  steps=[2000, 4000])  # fmt: skip
    write_run(tmp_path / "runs" / "walker", "walker2d", "gail_ppo", "prob", 5, 0, 0.5)
    # a task with no imitation cell yet: its reference row, at the budget it ran, has a column
    write_run(tmp_path / "runs" / "ant", "ant", "gail_ppo", "env", 5, 0, 0.1, steps=[2000, 4000],
              overrides=["env.kwargs.include_cfrc_ext_in_observation=false"])  # fmt: skip
    build_report([tmp_path / "runs"], tmp_path / "out")
    rows = {(r["reward"], r["env"]): r for r in read_table(tmp_path / "out" / "table1.csv")}
    reference = rows[("env", "hopper")]
    assert (reference["algo"], reference["n_seeds"], reference["total_steps"]) == (
        "ppo",
        "3",
        "12000",
    )
    assert float(reference["mean"]) == pytest.approx(0.9)
    assert ("env", "walker2d") not in rows  # no true-reward run there
    table = (tmp_path / "out" / "table1.md").read_text()
    assert "| PPO on the true reward | 0.100 (n=1) | 0.900 [" in table
    # the tasks as the runs made them, the reference-only one with its gym.make kwargs
    assert "tasks ant Ant-v5 (include_cfrc_ext_in_observation=False), hopper Hopper-v5" in table
    brief = (tmp_path / "out" / "table1_brief.md").read_text()
    assert "| reward | ant | hopper | walker2d |" in brief
    assert "| budget (steps) | 4k | 12k | 12k |" in brief
    assert "| — | 0.100 (3) / 1.007 ✗ | 0.500 (1) / 1.080 · |" in brief  # R2: no ant cell
    assert "| PPO on the true reward | 0.100 (1) | 0.900 (3) | — |" in brief


def test_env_settings_that_differ_make_another_task_column_not_other_rows(tmp_path):
    """Ant imitated without its contact forces beside PPO on both observations: the env key
    names a second ant task, a column of its own with its own reference row, while every
    task's shapes stay one row; the paper's and the zero-action values are ant's for both.
    Which configs are which task does not depend on what else is read."""
    for env, score in (("ant", 0.25), ("hopper", 0.05)):
        (tmp_path / "experts" / env).mkdir(parents=True)
        write_metadata(tmp_path / "experts" / env, {"zero_action_normalized_return": score})
    root = [f"demonstrations.root={tmp_path / 'experts'}"]
    cut = [*root, "env.kwargs.include_cfrc_ext_in_observation=false"]
    for seed in range(2):
        for env in ("ant", "hopper"):
            write_run(tmp_path / "runs" / f"{env}{seed}", env, "gail_ppo", "prob", 5, seed, 0.4,
                      overrides=cut if env == "ant" else root)  # fmt: skip
        write_run(tmp_path / "cut_reference" / f"{seed}", "ant", "gail_ppo", "env", 5, seed, 0.6,
                  overrides=cut)  # fmt: skip
        write_run(tmp_path / "runs" / f"whole{seed}", "ant", "gail_ppo", "env", 5, seed, 0.1,
                  overrides=root)  # fmt: skip
    cut_ant = "ant (include_cfrc_ext_in_observation=false)"
    paper = read_paper_results()
    report = build_report([tmp_path / "runs", tmp_path / "cut_reference"], tmp_path / "out")
    assert not report["warnings"]  # two tasks, not one task's configs kept apart
    brief = (tmp_path / "out" / "table1_brief.md").read_text()
    assert f"| reward | ant | {cut_ant} | hopper |" in brief
    assert f"| R2 prob | — | 0.400 (2) / {paper['prob', 'ant']:.3f} ✗ | 0.400 (2) /" in brief
    assert "| PPO on the true reward | 0.100 (2) | 0.600 (2) | — |" in brief
    assert "| zero-action policy | 0.250 | 0.250 | 0.050 |" in brief
    table = (tmp_path / "out" / "table1.md").read_text()
    assert f"ant Ant-v5, {cut_ant} Ant-v5 (include_cfrc_ext_in_observation=False)" in table
    # table1.csv: `env` is the task, `env_name` its environment, on every kind of row
    rows = read_table(tmp_path / "out" / "table1.csv")
    tasks = {(r["reward"], r["env"]): r["env_name"] for r in rows}
    assert tasks[("prob", cut_ant)] == tasks[("env", cut_ant)] == "ant"
    assert tasks[("env", "ant")] == tasks[("zero_action", cut_ant)] == "ant"
    assert tasks[("prob", "hopper")] == tasks[("zero_action", "hopper")] == "hopper"
    # without the cut observation's reference, no cell holds both configs: still two tasks
    build_report([tmp_path / "runs"], tmp_path / "imitated")
    brief = (tmp_path / "imitated" / "table1_brief.md").read_text()
    assert f"| reward | ant | {cut_ant} | hopper |" in brief
    assert "| PPO on the true reward | 0.100 (2) | — | — |" in brief
    # Fig. 3 of plain ant, which has only PPO runs: the note names the task that imitated it
    report = build_report([tmp_path / "runs"], tmp_path / "fig3", fig3_env="ant")
    missing = f"no finished ant run with 5 expert trajectories; its tasks here: {cut_ant}"
    assert f"fig3.md skipped: {missing}" in report["notes"]
    assert f"fig3 skipped: {missing}" in report["notes"]


def test_the_absorbing_ablation_sets_each_shape_beside_its_table1_cell_and_stays_out_of_it(
    tmp_path,
):
    """Runs with absorbing=true are in absorbing.md (beside the same config's runs without,
    with the difference) and in no Table I cell or label."""
    for seed in range(3):
        for reward, without, with_absorbing in (("negative_log", 0.1, 0.7), ("prob", 0.8, 0.8)):
            write_run(tmp_path / "runs" / f"t{reward}{seed}", "hopper", "gail_ppo", reward, 5,
                      seed, without + 0.01 * seed)  # fmt: skip
            write_run(tmp_path / "runs" / f"a{reward}{seed}", "hopper", "gail_ppo", reward, 5,
                      seed, with_absorbing + 0.01 * seed, overrides=["absorbing=true"])  # fmt: skip
    report = build_report([tmp_path / "runs"], tmp_path / "out")
    assert "absorbing.md" in report["files"] and "absorbing.png" in report["files"]
    assert not report["warnings"]  # absorbing runs are no variant of Table I's cells
    table = {r["reward"]: r for r in read_table(tmp_path / "out" / "table1.csv")}
    assert float(table["negative_log"]["mean"]) == pytest.approx(0.11)  # without only
    assert table["negative_log"]["variant"] == "" and table["negative_log"]["n_seeds"] == "3"
    text = (tmp_path / "out" / "absorbing.md").read_text()
    assert "## hopper, GAIL-PPO, 5 expert trajectories, 12000 steps" in text
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in text.splitlines()
            if line.startswith("| R")}  # fmt: skip
    assert rows["R4 negative_log"][1].startswith("0.110 [0.085, 0.135] (n=3)")
    assert rows["R4 negative_log"][2].startswith("0.710 [0.685, 0.735] (n=3)")
    assert rows["R4 negative_log"][3].startswith("+0.600 [")
    assert rows["R2 prob"][3].startswith("+0.000 [")
    assert list(rows) == ["R2 prob", "R4 negative_log"]  # paper order

    for folder in (tmp_path / "runs").glob("a*"):
        shutil.rmtree(folder)
    report = build_report([tmp_path / "runs"], tmp_path / "out")
    assert not (tmp_path / "out" / "absorbing.md").exists()
    assert not (tmp_path / "out" / "absorbing.png").exists()
    assert "absorbing.md" not in report["files"]


@pytest.mark.parametrize(
    "table_budget, total, expected",
    [
        (1_000_000, 10_000_000, [1_000_000, 3_000_000, 10_000_000]),
        (2_000_000, 10_000_000, [2_000_000, 6_000_000, 10_000_000]),
        (1_000_000, 100_000_000, [1_000_000, 3_000_000, 10_000_000, 30_000_000, 100_000_000]),
        (1_000_000, 1_500_000, [1_000_000, 1_500_000]),
    ],
)
def test_a_run_past_its_budget_is_read_at_that_budget_3x_10x_and_its_own(
    table_budget, total, expected
):
    from ail.report.tables import budget_milestones

    assert budget_milestones(table_budget, total) == expected


def test_runs_past_their_tasks_budget_are_read_at_milestones_and_stay_out_of_table1(tmp_path):
    """Runs whose total_steps exceed env.budget are in budget.md (read at the milestones,
    beside their Table I cell and the paper's value) and in no Table I cell or label."""
    # evaluations overshoot the budgets, as PPO's last rollout does (4096 > 4000, 12288 > 12000)
    table_steps, long_steps = list(range(512, 4097, 512)), list(range(1024, 12289, 1024))
    for seed in range(3):
        write_run(tmp_path / "runs" / f"t{seed}", "hopper", "gail_ppo", "prob", 5, seed,
                  0.5, steps=table_steps, overrides=["env.budget=4000",
                  "total_steps=4000"])  # fmt: skip
    for seed in range(2):  # each evaluation's value: its step / 12000, and 0.1 a seed
        values = [step / 12000 + 0.1 * seed for step in long_steps]
        write_run(tmp_path / "runs" / f"b{seed}", "hopper", "gail_ppo", "prob", 5, seed,
                  values=values, steps=long_steps, overrides=["env.budget=4000",
                  "total_steps=12000", "rl.anneal_lr=true", "rl.lr_horizon=12000"])  # fmt: skip
    for seed in range(2):  # a constant learning rate; seed 1 without a normalized return
        values = [0.4 if seed == 0 else math.nan] * len(long_steps)
        write_run(tmp_path / "runs" / f"c{seed}", "hopper", "gail_ppo", "sqrt", 5, seed,
                  values=values, steps=long_steps, overrides=["env.budget=4000",
                  "total_steps=12000", "rl.anneal_lr=false"])  # fmt: skip
    report = build_report([tmp_path / "runs"], tmp_path / "out")
    assert "budget.md" in report["files"] and "budget.png" in report["files"]
    assert not report["warnings"]  # the longer runs are no variant of Table I's cells
    (row,) = [r for r in read_table(tmp_path / "out" / "table1.csv") if r["reward"] == "prob"]
    assert (float(row["mean"]), row["n_seeds"], row["variant"], row["total_steps"]) == (
        0.5, "3", "", "4000",
    )  # fmt: skip
    text = (tmp_path / "out" / "budget.md").read_text()
    assert "## hopper, GAIL-PPO, 5 expert trajectories, 12000 steps, learning rate decayed " \
        "over 12000" in text  # fmt: skip
    assert "| reward | at 4k | at 12k | Table I (4k) | paper |" in text
    paper = read_paper_results()[("prob", "hopper")]
    # at 4000: the mean of the evaluations at 1024-4096, the first past 4000 included, as a
    # run of 4000 steps ends (2560 / 12000 = 0.213, seed 1 +0.1); at 12000: the last 5, at
    # 8192-12288 (10240 / 12000), the runs' own final normalized return
    assert f"| R2 prob | 0.263 (0.213, 0.313) | 0.903 (0.853, 0.953) | 0.500 [0.500, 0.500] " \
        f"(n=3) | {paper:.3f} |" in text  # fmt: skip
    finals = sorted(json.loads((tmp_path / "runs" / f"b{seed}" / "summary.json").read_text())
                    ["final_normalized_return"] for seed in range(2))  # fmt: skip
    assert [round(value, 3) for value in finals] == [0.853, 0.953]
    assert "## hopper, GAIL-PPO, 5 expert trajectories, 12000 steps, constant learning rate" \
        in text  # fmt: skip
    assert "| R8 sqrt | 0.400 (n=1) (0.400, —) | 0.400 (n=1) (0.400, —) |" in text
    # --final best reads the milestones as it reads Table I: the best evaluation up to each
    build_report([tmp_path / "runs"], tmp_path / "out", final="best")
    text = (tmp_path / "out" / "budget.md").read_text()
    assert "a run's best normalized return (the highest evaluation) had it stopped" in text
    assert f"| R2 prob | 0.391 (0.341, 0.441) | 1.074 (1.024, 1.124) | 0.500 [0.500, 0.500] " \
        f"(n=3) | {paper:.3f} |" in text  # fmt: skip

    for folder in [*(tmp_path / "runs").glob("b*"), *(tmp_path / "runs").glob("c*")]:
        shutil.rmtree(folder)
    report = build_report([tmp_path / "runs"], tmp_path / "out")
    assert not (tmp_path / "out" / "budget.md").exists()
    assert not (tmp_path / "out" / "budget.png").exists()


def test_a_long_figure_title_is_wrapped_inside_a_one_panel_figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from ail.report.figures import _panels

    fig, _ = _panels(1, "Fig. 2: final normalized return (mean of the last 5 evaluations) by "
                        "the number of expert trajectories, GAIL-PPO, mean over seeds")  # fmt: skip
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    title = fig._suptitle.get_window_extent(canvas.get_renderer())
    assert 0 <= title.x0 and title.x1 <= fig.bbox.width


def test_a_figure_titles_lines_stay_lines_when_wrapped():
    from ail.report.figures import _panels

    fig, _ = _panels(
        2, "Learning curves, GAIL-PPO, 3000 steps\nnormalized return at each evaluation"
    )
    assert fig.get_suptitle().splitlines() == [
        "Learning curves, GAIL-PPO, 3000 steps", "normalized return at each evaluation",
    ]  # fmt: skip


def test_a_cell_pooling_runs_of_different_library_versions_is_warned_of(tmp_path):
    same = {"torch": "2.13.0", "mujoco": "4.1.0"}
    for seed, mujoco in enumerate(["4.0.1", "4.1.0"]):
        write_run(tmp_path / "runs" / f"p{seed}", "hopper", "gail_ppo", "prob", 5, seed, 0.5,
                  versions={**same, "mujoco": mujoco})  # fmt: skip
        write_run(tmp_path / "runs" / f"s{seed}", "hopper", "gail_ppo", "sqrt", 5, seed, 0.5,
                  versions=same)  # fmt: skip
    write_run(tmp_path / "runs" / "s2", "hopper", "gail_ppo", "sqrt", 5, 2, 0.5)  # none recorded
    warnings = build_report([tmp_path / "runs"], tmp_path / "out")["warnings"]
    assert warnings == [
        "hopper gail_ppo R2 prob experts=5: its runs (or a resumed run's segments) ran with "
        "different libraries (mujoco 4.0.1 / 4.1.0); seeds of different installs agree "
        "statistically, not bitwise"
    ]


def rewrite_summary(folder, **fields):
    """A run's summary.json with `fields` set, as another version of ail.train writes it."""
    summary = json.loads((folder / "summary.json").read_text())
    (folder / "summary.json").write_text(json.dumps(summary | fields))


def test_a_run_resumed_on_other_libraries_is_warned_of(tmp_path):
    """Each of a run's segments counts: one resumed on another torch mixes installs as two
    runs would; a segment whose provenance was not recorded adds nothing."""
    same = {"torch": "2.13.0", "mujoco": "4.1.0"}
    folder = tmp_path / "runs" / "p0"
    write_run(folder, "hopper", "gail_ppo", "prob", 5, 0, 0.5, versions=same)
    write_run(tmp_path / "runs" / "p1", "hopper", "gail_ppo", "prob", 5, 1, 0.5, versions=same)
    provenance = json.loads((folder / "summary.json").read_text())["provenance"]
    rewrite_summary(folder, segments=[
        {"from_step": 0, "provenance": None},
        {"from_step": 1000, "provenance": {"versions": {**same, "torch": "2.14.0"}}},
        {"from_step": 2000, "provenance": provenance},
    ])  # fmt: skip
    warnings = build_report([tmp_path / "runs"], tmp_path / "out")["warnings"]
    assert warnings == [
        "hopper gail_ppo R2 prob experts=5: its runs (or a resumed run's segments) ran with "
        "different libraries (torch 2.13.0 / 2.14.0); seeds of different installs agree "
        "statistically, not bitwise"
    ]


def test_a_cell_pooling_runs_of_other_expert_data_is_warned_of(tmp_path):
    """Seeds that imitated differently recorded data (the task re-recorded between them) are
    not seeds of one result; runs that recorded none (made before summaries held it) add
    nothing."""
    for seed, data in enumerate(["a" * 64, "b" * 64, "a" * 64, None]):
        folder = tmp_path / "runs" / f"p{seed}"
        write_run(folder, "hopper", "gail_ppo", "prob", 5, seed, 0.5)
        write_run(tmp_path / "runs" / f"s{seed}", "hopper", "gail_ppo", "sqrt", 5, seed, 0.5)
        rewrite_summary(folder, demonstrations_sha256=data)
    warnings = build_report([tmp_path / "runs"], tmp_path / "out")["warnings"]
    assert warnings == [
        "hopper gail_ppo R2 prob experts=5: its runs imitated different expert data (sha256 "
        "aaaaaaaaaaaa… / bbbbbbbbbbbb…): its task was re-recorded between them, so they are not "
        "seeds of one result"
    ]


def test_short_runs_single_expert_counts_and_many_folders_are_said_not_hidden(tmp_path):
    """A run with fewer than 5 evaluations is warned of; Fig. 2 is skipped with a line when
    the runs hold one expert count; summary.md summarizes a long list of folders."""
    folders = []
    for seed in range(6):
        folders.append(tmp_path / "runs" / f"p{seed}")
        write_run(folders[-1], "hopper", "gail_ppo", "prob", 5, seed, 0.5,
                  steps=[6000, 12000] if seed == 0 else EVAL_STEPS)  # fmt: skip
    report = build_report(folders, tmp_path / "out")
    assert report["warnings"] == [
        f"{folders[0]}: 2 evaluation(s), fewer than 5: its final normalized return is the "
        "mean of those"
    ]
    notes = " ".join(report["notes"])
    assert "fig2 skipped: no task's GAIL-PPO runs hold more than one expert count (5)" in notes
    assert "fig2.md skipped: no task's GAIL-PPO runs hold more than one expert count (5)" in notes
    assert not (tmp_path / "out" / "fig2.png").exists()
    assert not (tmp_path / "out" / "fig2.md").exists()
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert f"Folders read: 6 folders in {tmp_path / 'runs'} (every run folder" in summary


def test_the_brief_table_goes_between_the_readme_markers_and_nowhere_else(tmp_path):
    for seed in (0, 1):
        write_run(tmp_path / "runs" / f"p{seed}", "hopper", "gail_ppo", "prob", 5, seed, 0.9)
    (table1, end1), (headline, end2) = readme_markers("table1"), readme_markers("headline")
    readme = tmp_path / "README.md"
    readme.write_text(
        f"# Title\n\n{headline}\nold\n{end2}\nbefore\n{table1}\nan old table\n{end1}\nafter\n"
    )
    out = tmp_path / "out"
    assert main([str(tmp_path / "runs"), "--out", str(out), "--readme", str(readme)]) == 0
    brief, first = (out / "table1_brief.md").read_text(), (out / "headline_brief.md").read_text()
    assert readme.read_text() == (
        f"# Title\n\n{headline}\n{first}{end2}\nbefore\n{table1}\n{brief}{end1}\nafter\n"
    )
    assert "| WGAIL-TD3 R8 sqrt (this sweep) | — | — |" in first  # no run of it
    assert main([str(tmp_path / "runs"), "--out", str(out), "--readme", str(readme)]) == 0
    assert readme.read_text().count("| R2 prob | 0.900 (2) / 1.007 ✗ |") == 1  # replaced, not added

    readme.write_text(f"{table1}\n{end1}\n")  # a README with one of the blocks gets that one
    assert main([str(tmp_path / "runs"), "--out", str(out), "--readme", str(readme)]) == 0
    assert readme.read_text() == f"{table1}\n{brief}{end1}\n"
    for broken in ("# A README without the markers\n", f"{table1}\n{end1}\n{headline}\n"):
        readme.write_text(broken)
        assert main([str(tmp_path / "runs"), "--out", str(out), "--readme", str(readme)]) == 1
        assert readme.read_text() == broken


def test_without_the_papers_setting_the_table_says_which_it_shows(tmp_path):
    for seed in (0, 1):
        write_run(tmp_path / f"s{seed}", "hopper", "wgail_td3", "sqrt", 1, seed, 0.1 * seed)
    report = build_report([tmp_path], tmp_path / "out")
    assert report["setting"] == ("wgail_td3", 1)
    text = (tmp_path / "out" / "table1.md").read_text()
    assert "WGAIL-TD3, 1 expert trajectory" in text and "not directly comparable" in text
    (row,) = [r for r in read_table(tmp_path / "out" / "table1.csv") if r["reward"] == "sqrt"]
    assert (row["paper"], row["paper_in_ci"]) == ("", "")


# ------------------------------------------------------------------------------ --final


@pytest.mark.parametrize(
    "final, expected",
    [
        # seed 0: the last 5 of 0.1, 0.9, 0.3, 0.4, 0.5, 0.6, 0.2 average 0.4, the best is 0.9;
        # seed 1: 0.5 at every evaluation.
        ("last5", (0.4 + 0.5) / 2),
        ("best", (0.9 + 0.5) / 2),
    ],
)
def test_final_is_the_mean_of_the_last_5_evaluations_or_the_best(tmp_path, final, expected):
    steps = [1000 * i for i in range(1, 8)]
    write_run(tmp_path / "runs" / "a", "hopper", "gail_ppo", "prob", 5, 0, steps=steps,
              values=[0.1, 0.9, 0.3, 0.4, 0.5, 0.6, 0.2])  # fmt: skip
    write_run(tmp_path / "runs" / "b", "hopper", "gail_ppo", "prob", 5, 1, 0.5, steps=steps)
    out = tmp_path / "out"
    assert main([str(tmp_path / "runs"), "--out", str(out), "--final", final]) == 0

    (row,) = [r for r in read_table(out / "table1.csv") if r["reward"] == "prob"]
    assert float(row["mean"]) == pytest.approx(expected, abs=1e-6)
    assert (row["statistic"], row["total_steps"]) == (final, "7000")
    assert (
        (out / "table1.md")
        .read_text()
        .startswith(f"# Table I: {FINALS[final]} by reward shape, 7000 steps")
    )
    summary = (out / "summary.md").read_text()
    assert f"Statistic: each run's {FINALS[final]}" in summary
    aggregate = (out / "aggregate.md").read_text()
    assert (
        f"1 task (hopper) x seeds 0, 1 (those every cell holds), each run's {FINALS[final]}."
        in (" ".join(aggregate.split()))
    )
    assert json.loads((out / "inputs.json").read_text())["final"] == final


def test_last5_from_metrics_csv_is_summary_jsons_final_normalized_return(tmp_path):
    steps = [1000 * i for i in range(1, 8)]
    write_run(tmp_path / "a", "hopper", "gail_ppo", "prob", 5, 0, steps=steps,
              values=[0.1, 0.9, 0.3, 0.4, 0.5, 0.6, 0.2])  # fmt: skip
    report = build_report([tmp_path], tmp_path / "out")
    (run,) = report["runs"]
    assert run.final("last5") == pytest.approx(run.recorded_final) and report["warnings"] == []
    with pytest.raises(ValueError, match="unknown statistic 'median'"):
        run.final("median")


# ------------------------------------------------------------------------------ grouping


def test_runs_share_a_cell_only_when_their_whole_config_does(tmp_path, capsys):
    short = [1000, 2000]
    runs = tmp_path / "runs"
    for seed in (0, 1):
        write_run(runs / f"long{seed}", "hopper", "gail_ppo", "prob", 5, seed, 0.5)
        write_run(runs / f"short{seed}", "hopper", "gail_ppo", "prob", 5, seed, 0.1, steps=short)
    write_run(runs / "rerun_of_long0", "hopper", "gail_ppo", "prob", 5, 0, 0.7)
    write_run(
        runs / "lr", "hopper", "gail_ppo", "prob", 5, 2, 0.9, overrides=["discriminator.lr=0.001"]
    )
    ignored = ["logger.name=wandb", "logger.project=x", f"output_dir={tmp_path}/x",
               "device=cuda", "threads=4", f"demonstrations.root={tmp_path}/e",
               "checkpoint.portable_dir=p"]  # fmt: skip
    write_run(runs / "elsewhere", "hopper", "gail_ppo", "prob", 5, 3, 0.6, overrides=ignored)
    # A summary.json that does not agree with its metrics.csv.
    write_run(runs / "edited", "hopper", "gail_ppo", "prob", 5, 4, 0.6)
    summary = json.loads((runs / "edited" / "summary.json").read_text())
    summary["final_normalized_return"] = 0.8
    (runs / "edited" / "summary.json").write_text(json.dumps(summary))

    assert main([str(runs), "--out", str(tmp_path / "out")]) == 0
    rows = [r for r in read_table(tmp_path / "out" / "table1.csv") if r["reward"] == "prob"]
    cells = {r["variant"]: (r["total_steps"], r["n_seeds"], float(r["mean"])) for r in rows}
    assert cells == {
        "discriminator.lr=0.0003, total_steps=2000": ("2000", "2", pytest.approx(0.1)),
        # long0, long1, its rerun, the run differing only in ignored keys, the edited one
        "discriminator.lr=0.0003, total_steps=12000": ("12000", "5", pytest.approx(0.58)),
        "discriminator.lr=0.001, total_steps=12000": ("12000", "1", pytest.approx(0.9)),
    }
    for row in rows:  # never two budgets in one cell
        assert f"total_steps={row['total_steps']}" in row["variant"]

    table = (tmp_path / "out" / "table1.md").read_text()
    assert "| R2 prob (discriminator.lr=0.0003, total_steps=2000) | 0.100" in table
    assert "| budget (total_steps) | 2000, 12000 |" in table
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "| hopper | gail_ppo | R2 prob | 5 | discriminator.lr=0.001, total_steps=12000 |" in text
    warnings = section(text, "Warnings")
    assert any("configs differ in discriminator.lr, total_steps, so the runs are 3 cells" in w
               for w in warnings)  # fmt: skip
    assert any("seed 0 is in 2 finished runs, all counted" in w for w in warnings)
    assert any("edited: summary.json's final_normalized_return 0.8 is not" in w for w in warnings)
    printed = capsys.readouterr().err.splitlines()
    assert printed == [f"warning: {warning}" for warning in warnings]


def test_composed_configs_are_one_cell_but_for_a_key_that_changes_results(tmp_path):
    """Whole configs as Hydra composes them and ail.train saves them."""
    runs = {
        "seed0": ["seed=0"],
        "seed1": ["seed=1", "logger=wandb", "device=cuda", "threads=2"],
        "seed2": ["seed=2", f"demonstrations.root={tmp_path}", "checkpoint.portable_dir=p"],
        "seed3_saved_before_precision_existed": ["seed=3"],
        "subsample": ["seed=0", "demonstrations.subsample=1"],
    }
    for name, overrides in runs.items():
        folder = tmp_path / "runs" / name
        folder.mkdir(parents=True)
        cfg = OmegaConf.to_container(
            make_cfg(["total_steps=4000", *overrides], output_dir=folder), resolve=True
        )
        if "before_precision" in name:
            del cfg["precision"]
        (folder / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
        with open(folder / "metrics.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS, restval="")
            writer.writeheader()
            writer.writerows([{"step": 2000, "normalized_return": 0.5}] * 2)
        (folder / "summary.json").write_text(json.dumps({"final_normalized_return": 0.5}))
    build_report([tmp_path / "runs"], tmp_path / "out")
    rows = [r for r in read_table(tmp_path / "out" / "table1.csv") if r["reward"] != "zero_action"]
    assert {r["variant"]: r["n_seeds"] for r in rows} == {
        "demonstrations.subsample=20": "4",
        "demonstrations.subsample=1": "1",
    }


# ------------------------------------------------------------------------------ figures


def test_fig3_md_holds_every_algorithm_and_shape_on_the_fig3_task(grid_report):
    report, out = grid_report
    lines = (out / "fig3.md").read_text().splitlines()
    header = next(line for line in lines if line.startswith("| reward"))
    # the paper's four algorithms side by side, those without runs yet as dashes
    assert header == "| reward | GAIL-PPO | WGAIL-PPO | GAIL-TD3 | WGAIL-TD3 |"
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in lines if line[:2] == "| "}
    assert rows["budget"] == ["12000 steps", "—", "—", "12000 steps |"]
    for reward in ("prob", "sqrt"):
        gail, wgail_ppo, gail_td3, wgail = rows[f"{PAPER_IDS[reward]} {reward}"]
        mean = np.mean([final_value("bipedalwalker", "wgail_td3", reward, 5, s) for s in (0, 1)])
        assert wgail.startswith(f"{mean:.3f} [") and wgail.endswith("(n=2) |")
        assert "; paper " in gail and "paper" not in wgail  # Table I is GAIL-PPO's
        assert wgail_ppo == gail_td3 == "—"
    assert "fig3.md" in report["files"]


def test_the_figures_are_written(grid_report):
    report, out = grid_report
    names = ("fig2.png", "fig2.pdf", "fig3.png", "fig3.pdf", "fig3_curves.png", "curves.png")
    for name in names:
        assert (out / name).stat().st_size > 1000, name
        assert name in report["files"]


def test_headline_md_reads_the_first_sweep_beside_table1s_cell_and_the_backends(tmp_path):
    """The README's first sweep (WGAIL-TD3 R8 on hopper, 1M steps): each seed's last-5 mean
    and best evaluation, the mean and the seeds' range, beside Table I's GAIL-PPO R8 cell and
    the TD3 backend on the true reward (the PPO backend has no run here: a dash)."""
    steps = [500_000, 600_000, 700_000, 800_000, 900_000, 1_000_000]
    root = tmp_path / "runs"
    sweep = {seed: [0.9, 0.2, 0.3, 0.4, 0.5, 0.6 + 0.1 * seed] for seed in range(5)}
    for seed, values in sweep.items():
        write_run(root / f"sweep{seed}", "hopper", "wgail_td3", "sqrt", 5, seed, steps=steps,
                  values=values)  # fmt: skip
    for seed in range(3):
        write_run(root / f"table1_{seed}", "hopper", "gail_ppo", "sqrt", 5, seed, 0.8 + 0.1 * seed,
                  steps=steps)  # fmt: skip
        write_run(root / f"td3_{seed}", "hopper", "gail_td3", "env", 5, seed, 0.5, steps=steps)
    write_run(root / "short", "hopper", "wgail_td3", "sqrt", 5, 0, 0.1)  # 12k steps: not it
    report = build_report([root], tmp_path / "out")
    text = (tmp_path / "out" / "headline.md").read_text()
    lines = text.splitlines()
    finals = [np.mean(values[-FINAL_WINDOW:]) for values in sweep.values()]
    for seed, final in enumerate(finals):
        assert f"| {seed} | {final:.3f} | {max(sweep[seed]):.3f} |" in lines
    sweep_row = next(line for line in lines if line.startswith("| WGAIL-TD3 R8 sqrt (this sweep)"))
    # finals 0.40-0.48 by 0.02: sd 0.0316, t(4) 2.776 -> half-width 0.039
    assert "0.440 [0.401, 0.479] (n=5); seeds " in sweep_row
    assert " / ".join(f"{final:.3f}" for final in finals) in sweep_row
    assert sweep_row.endswith(" | — |")  # no difference from itself
    table1_row = next(line for line in lines if "(Table I's cell)" in line)
    assert "0.900 [0.652, 1.148] (n=3); seeds 0.800 / 0.900 / 1.000" in table1_row
    assert " | -0.460 [" in table1_row  # the sweep minus it
    td3_row = next(line for line in lines if line.startswith("| TD3 on the true reward"))
    assert "0.500 [0.500, 0.500] (n=3); seeds 0.500 / 0.500 / 0.500" in td3_row
    # Welch with one side constant: the sweep's own t(4) half-width 0.039 around -0.060
    assert td3_row.endswith(" | -0.060 [-0.099, -0.021] |")
    assert "| PPO on the true reward (Table I's reference row) | — | — |" in lines
    paper = read_paper_results()[("sqrt", "hopper")]
    paper_row = f"| the paper's Table I, GAIL-PPO R8 sqrt | {paper:.3f} | {0.44 - paper:+.3f} ["
    assert any(line.startswith(paper_row) for line in lines)
    assert (tmp_path / "out" / "headline.png").stat().st_size > 1000
    assert {"headline.md", "headline.png"} <= set(report["files"])


def test_headline_md_reads_the_sweeps_own_task_where_hopper_runs_are_several_tasks(tmp_path):
    """Hopper-v4 runs read beside the sweep's make hopper two tasks (by env.id): headline.md
    finds the sweep on its own and sets beside it only its task's cells, never v4's."""
    steps = [500_000, 1_000_000]
    for seed in range(2):
        write_run(tmp_path / f"sweep{seed}", "hopper", "wgail_td3", "sqrt", 5, seed, 0.7,
                  steps=steps)  # fmt: skip
        write_run(tmp_path / f"v5_{seed}", "hopper", "gail_ppo", "sqrt", 5, seed, 0.9, steps=steps)
        write_run(tmp_path / f"v4_{seed}", "hopper", "gail_ppo", "sqrt", 5, seed, 0.2, steps=steps,
                  overrides=["env.id=Hopper-v4"])  # fmt: skip
        write_run(tmp_path / f"v4_ppo{seed}", "hopper", "gail_ppo", "env", 5, seed, 0.3,
                  steps=steps, overrides=["env.id=Hopper-v4"])  # fmt: skip
    build_report([tmp_path], tmp_path / "out")
    brief = (tmp_path / "out" / "table1_brief.md").read_text()
    assert "| hopper (id=Hopper-v4) | hopper (id=Hopper-v5) |" in brief
    lines = (tmp_path / "out" / "headline.md").read_text().splitlines()
    assert "| 0 | 0.700 | 0.700 |" in lines
    table1_row = next(line for line in lines if "(Table I's cell)" in line)
    assert "0.900 [0.900, 0.900] (n=2)" in table1_row  # v5's, not v4's 0.2
    assert "| PPO on the true reward (Table I's reference row) | — | — |" in lines  # v4's only


def test_headline_md_names_the_tasks_where_several_hold_the_sweep_and_none_is_plain(tmp_path):
    """The sweep's config run on Hopper-v4 and on Hopper-v5: two tasks, neither plain hopper,
    so headline.md cannot tell which the README's command ran and says so, reading neither."""
    for seed in range(2):
        for env_id, value in (("Hopper-v4", 0.2), ("Hopper-v5", 0.7)):
            write_run(tmp_path / f"{env_id}_{seed}", "hopper", "wgail_td3", "sqrt", 5, seed, value,
                      steps=[500_000, 1_000_000], overrides=[f"env.id={env_id}"])  # fmt: skip
    build_report([tmp_path], tmp_path / "out")
    text = (tmp_path / "out" / "headline.md").read_text()
    tasks = "hopper (id=Hopper-v4), hopper (id=Hopper-v5)"
    assert f"No row of this sweep: several hopper tasks hold its config ({tasks})" in text
    assert "| WGAIL-TD3 R8 sqrt (this sweep) | — | — |" in text
    assert "0.700" not in text and "0.200" not in text


def test_headline_md_says_when_no_run_of_the_sweep_has_finished(grid_report):
    report, out = grid_report
    text = (out / "headline.md").read_text()
    assert "No run of this sweep has finished yet." in text
    assert "| WGAIL-TD3 R8 sqrt (this sweep) | — | — |" in text  # its 12k-step runs are not it
    assert report["notes"] == [
        "headline skipped: no finished run of the README's first sweep or of what it is read beside"
    ]


def test_aggregate_md_holds_rliables_iqm_and_probability_of_improvement(tmp_path):
    """Two tasks x three shapes x three seeds of known scores: the IQM of each shape's six
    scores (the middle four), P(R3 > shape) averaged over the tasks, each inside its interval,
    and the performance profiles drawn."""
    scores = {  # shape -> task -> the three seeds' final normalized returns
        "positive_log": {"hopper": [0.9, 1.0, 0.8], "walker2d": [0.7, 0.95, 0.85]},
        "prob": {"hopper": [0.9, 0.6, 0.7], "walker2d": [0.5, 0.9, 0.4]},
        "negative_log": {"hopper": [0.0, 0.1, 0.05], "walker2d": [0.0, -0.02, 0.02]},
    }
    for shape, by_task in scores.items():
        for env, values in by_task.items():
            for seed, value in enumerate(values):
                write_run(tmp_path / "runs" / f"{shape}{env}{seed}", env, "gail_ppo", shape, 5,
                          seed, value)  # fmt: skip
    report = build_report([tmp_path / "runs"], tmp_path / "out")
    assert {"aggregate.md", "aggregate.png"} <= set(report["files"])
    text = (tmp_path / "out" / "aggregate.md").read_text()
    assert "2 tasks (hopper, walker2d) x seeds 0, 1, 2 (those every cell holds)" in text
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in text.splitlines()
            if line.startswith("| R")}  # fmt: skip

    def interval(text):  # "0.850 [0.700, 0.950]" -> (0.85, 0.7, 0.95)
        value, rest = text.split(" [")
        low, high = rest.rstrip("] |").split(", ")
        return float(value), float(low), float(high)

    for shape, by_task in scores.items():
        pooled = sorted(v for values in by_task.values() for v in values)
        iqm, low, high = interval(rows[f"{PAPER_IDS[shape]} {shape}"][0])
        assert iqm == pytest.approx(np.mean(pooled[1:5]), abs=5e-4) and low <= iqm <= high
        if shape == "positive_log":
            assert rows["R3 positive_log"][1] == "(the baseline) |"
            continue
        per_task = [
            np.mean([(x > y) + 0.5 * (x == y) for x in scores["positive_log"][env] for y in ys])
            for env, ys in by_task.items()
        ]
        p, low, high = interval(rows[f"{PAPER_IDS[shape]} {shape}"][1])
        assert p == pytest.approx(np.mean(per_task), abs=5e-4) and low <= p <= high
    assert interval(rows["R4 negative_log"][1])[0] == 1.0  # R3 beats every R4 run
    assert (tmp_path / "out" / "aggregate.png").stat().st_size > 1000


def test_aggregate_intervals_do_not_depend_on_numpys_global_generator():
    """rliable draws its bootstrap from numpy's global generator: seeded for the call, the
    intervals are the same whatever state it was in, and that state is given back."""
    from ail.report.aggregate import interval_estimates

    rng = np.random.default_rng(1)
    scores = {"prob": rng.random((3, 6)), "positive_log": rng.random((3, 6))}
    estimates = []
    for seed in (1, 2):
        np.random.seed(seed)
        estimates.append(interval_estimates(scores))
        assert np.random.rand() == np.random.RandomState(seed).rand()  # its state given back
    assert estimates[0] == estimates[1]


@pytest.mark.parametrize("scores", ["ties", "continuous", "equal columns and NaN"])
def test_the_probability_of_improvement_is_rliables_to_the_bit(scores):
    from rliable import metrics

    from ail.report.aggregate import probability_of_improvement

    rng = np.random.default_rng(0)
    for _ in range(300):
        runs_x, runs_y, tasks = rng.integers(1, 8, size=3)
        if scores == "ties":  # few distinct values: many ties within and across the two
            x, y = (rng.integers(0, 4, (n, tasks)) / 3 for n in (runs_x, runs_y))
        else:
            x, y = rng.normal(size=(runs_x, tasks)), rng.normal(size=(runs_y, tasks))
        if scores == "equal columns and NaN":  # the NaN first, so a copy keeps its columns equal
            x[rng.integers(runs_x), rng.integers(tasks)] = np.nan if rng.random() < 0.3 else 0.0
            y[: min(runs_x, runs_y), 0] = x[: min(runs_x, runs_y), 0]
            y = x.copy() if runs_x == runs_y and rng.random() < 0.5 else y
        theirs, ours = metrics.probability_of_improvement(x, y), probability_of_improvement(x, y)
        assert type(ours) is type(theirs)
        assert ours == theirs or (math.isnan(ours) and math.isnan(theirs)), (x, y)


def test_a_report_of_the_same_runs_writes_the_same_bytes(grid_report, tmp_path):
    # a committed docs/results must not change when nothing it reads did
    report, out = grid_report
    again = tmp_path / "again"
    build_report([out.parent / "multirun"], again)
    for name in report["files"]:
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


def test_fig2_md_holds_each_tasks_shapes_by_expert_count_with_every_seed(grid_report):
    report, out = grid_report
    text = (out / "fig2.md").read_text()
    assert "fig2.md" in report["files"]
    for env in ("bipedalwalker", "hopper"):
        section = text.split(f"## {env}, 12000 steps")[1].split("\n## ")[0]
        rows = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in section.splitlines()
                if line.startswith("| R")}  # fmt: skip
        assert "| reward | 1 trajectories | 5 trajectories |" in section
        for reward in ("prob", "sqrt"):
            one, five = rows[f"{PAPER_IDS[reward]} {reward}"]
            for cell, experts in ((one, 1), (five, 5)):
                seeds = [final_value(env, "gail_ppo", reward, experts, s) for s in (0, 1)]
                values = ", ".join(f"{v:.3f}" for v in seeds)
                assert cell.startswith(f"{np.mean(seeds):.3f} ({values}; n=2)")
            paper = read_paper_results()[(reward, env)]
            assert five.endswith(f"; paper {paper:.3f} |") and "paper" not in one


def test_fig2_draws_every_seed_beside_each_mean():
    finals = {
        CellKey("reacher", "gail_ppo", "prob", experts, (), 500_000): np.array([0.2, 0.5, 0.8])
        for experts in (1, 10, 20)
    }
    finals[CellKey("hopper", "gail_ppo", "prob", 5, (), 1_000_000)] = np.array([0.9])
    fig2 = draw_fig2(finals, "gail_ppo", "last5")
    assert len(fig2.axes) == 1  # hopper has one expert count: no panel of its own
    (ax,) = fig2.axes
    dots = [c for c in ax.collections if c.get_gid() == "seed"]
    assert len(dots) == 3 and all(sorted(d.get_offsets()[:, 1]) == [0.2, 0.5, 0.8] for d in dots)
    (mean_line,) = [line for line in ax.lines if line.get_gid() != "paper"]
    assert list(mean_line.get_ydata()) == pytest.approx([0.5, 0.5, 0.5])


def test_the_figures_mark_the_papers_values():
    def key(algo, reward, experts):
        return CellKey("hopper", algo, reward, experts, (), 12000)

    finals = {
        key(algo, reward, experts): np.array([0.4, 0.6])
        for algo in ("gail_ppo", "wgail_ppo")
        for reward in ("prob", "sqrt")
        for experts in (1, 5)
    }
    paper = read_paper_results()
    fig2 = draw_fig2(finals, "gail_ppo", "last5")
    marks = [line for line in fig2.axes[0].lines if line.get_gid() == "paper"]
    assert sorted(float(line.get_ydata()[0]) for line in marks) == [
        paper[("sqrt", "hopper")],  # 1.005
        paper[("prob", "hopper")],  # 1.007
    ]
    assert all(abs(line.get_xdata()[0] - 5) < 1 for line in marks)  # at 5 trajectories
    assert "final normalized return (mean of the last 5" in " ".join(fig2.get_suptitle().split())

    fig3 = draw_fig3(finals, "hopper", "best")
    (ax,) = fig3.axes
    segments = [s for c in ax.collections if c.get_gid() == "paper" for s in c.get_segments()]
    heights = sorted(float(segment[0][1]) for segment in segments)
    assert heights == [paper[("sqrt", "hopper")], paper[("prob", "hopper")]]  # GAIL-PPO only
    assert all(-0.5 < segment[0][0] < segment[1][0] < 0.5 for segment in segments)
    assert "best normalized return" in ax.get_title() and "12000 steps" in ax.get_title()


def test_fig3_names_each_algorithms_budget_where_they_differ_and_shows_every_slot_whole():
    """TD3's 1M-step columns beside PPO's 2M: each tick names its budget, and an algorithm
    without runs keeps its slot inside the axes."""
    finals = {
        CellKey("bipedalwalker", algo, reward, 5, (), budget): np.array([0.4, 0.6])
        for algo, budget in (
            ("gail_ppo", 2_000_000),
            ("wgail_ppo", 2_000_000),
            ("gail_td3", 1_000_000),
        )
        for reward in ("positive_log", "negative_log")
    }
    (ax,) = draw_fig3(finals, "bipedalwalker", "last5").axes
    labels = [tick.get_text() for tick in ax.get_xticklabels()]
    assert labels == ["GAIL-PPO\n2000000 steps", "WGAIL-PPO\n2000000 steps",
                      "GAIL-TD3\n1000000 steps", "WGAIL-TD3"]  # fmt: skip
    assert "each algorithm's budget below it" in ax.get_title()
    assert ax.get_xlim() == (-0.5, 3.5)  # WGAIL-TD3's empty slot too
    bars = [patch for patch in ax.patches if patch.get_height() != 0]
    assert len(bars) == 6 and all(-0.5 < bar.get_x() < bar.get_x() + bar.get_width() < 2.5
                                  for bar in bars)  # fmt: skip

    one_budget = {key: values for key, values in finals.items() if key.algo != "gail_td3"}
    (ax,) = draw_fig3(one_budget, "bipedalwalker", "last5").axes
    assert "2000000 steps" in ax.get_title()
    assert [tick.get_text() for tick in ax.get_xticklabels()][:2] == ["GAIL-PPO", "WGAIL-PPO"]


def test_fig3_curves_keep_the_bars_order_of_algorithms_two_by_two(tmp_path):
    """Its panels in fig3.png's and fig3.md's order (the paper's: GAIL-PPO, WGAIL-PPO,
    GAIL-TD3, WGAIL-TD3), not alphabetical; four panels in two rows of two."""
    for algo in ("wgail_td3", "gail_td3", "wgail_ppo", "gail_ppo"):
        for seed in (0, 1):
            write_run(tmp_path / f"{algo}{seed}", "hopper", algo, "prob", 5, seed, 0.5)
    runs, _ = load_runs(find_run_folders([tmp_path]))
    figure = draw_fig3_curves(group_cells(runs), "hopper")
    axes = [ax for ax in figure.axes if ax.get_visible() and ax.get_title()]
    assert [ax.get_title().split(",")[0] for ax in axes] == [
        "GAIL-PPO", "WGAIL-PPO", "GAIL-TD3", "WGAIL-TD3"
    ]  # fmt: skip
    assert {ax.get_subplotspec().get_geometry()[:2] for ax in axes} == {(2, 2)}


# ------------------------------------------------------------------------------ summary.md


def test_summary_counts_runs_names_the_keys_seeds_may_differ_in_and_says_no_r3_run_is_there(
    grid_report,
):
    text = (grid_report[1] / "summary.md").read_text()
    assert "Runs found: 32 (32 finished, 0 unfinished)" in text
    (statistic,) = [line for line in text.splitlines() if line.startswith("Statistic: ")]
    assert statistic.endswith(
        "equal but for checkpoint.every_minutes, checkpoint.portable_dir, demonstrations.root, "
        "device, eval.keep_policies, logger.group, logger.log_every, logger.mode, logger.name, "
        "logger.project, output_dir, seed and threads."
    )
    assert "aggregate.md: per shape the IQM and P(R3 > it)" in text
    aggregate = (grid_report[1] / "aggregate.md").read_text()
    assert "2 tasks (bipedalwalker, hopper) x seeds 0, 1" in aggregate  # GAIL-PPO, 5 experts
    prob = next(line for line in aggregate.splitlines() if line.startswith("| R2 prob |"))
    assert prob.endswith("| — |")  # there is no positive_log run to compare with
    assert "## Warnings" not in text and grid_report[0]["warnings"] == []


def test_unfinished_and_unnormalized_runs_are_listed_not_dropped(tmp_path, capsys):
    for seed in (0, 1):
        write_run(tmp_path / "runs" / f"a{seed}", "hopper", "gail_ppo", "prob", 5, seed, 0.8)
    write_run(tmp_path / "runs" / "running", "hopper", "gail_ppo", "prob", 5, 2, steps=[2000],
              overrides=["total_steps=12000"])  # fmt: skip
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
    rows = [r for r in read_table(tmp_path / "out" / "table1.csv") if r["reward"] != "zero_action"]
    assert [(r["reward"], r["n_seeds"], float(r["mean"])) for r in rows] == [("prob", "2", 0.8)]
    assert not (tmp_path / "out" / "fig3.png").exists()  # skipped, and not left stale


def test_every_cell_gets_its_final_in_the_runs_by_config_table(tmp_path):
    """Cells outside Table I (here the environment's reward, in two precisions) are compared
    there too."""
    env_reward = ["reward.name=env", "reward.shape=null"]
    for seed, value in enumerate([0.5, 0.7]):
        write_run(tmp_path / "runs" / f"fp32_{seed}", "hopper", "gail_ppo", "prob", 5, seed,
                  value, overrides=[*env_reward, "precision=fp32"])  # fmt: skip
    write_run(tmp_path / "runs" / "bf16_0", "hopper", "gail_ppo", "prob", 5, 0, 0.4,
              overrides=[*env_reward, "precision=bf16"])  # fmt: skip
    build_report([tmp_path / "runs"], tmp_path / "out")
    table = (tmp_path / "out" / "summary.md").read_text().split("## Runs by config")[1]
    rows = {line.split(" | ")[4]: line for line in table.splitlines() if "precision=" in line}
    assert rows["precision=fp32"].endswith("| 0, 1 | — | 0.600 [-0.671, 1.871] (n=2) |")
    assert rows["precision=bf16"].endswith("| 0 | — | 0.400 (n=1) |")


# ------------------------------------------------------------------------------ inputs.json


def test_inputs_json_lists_every_run_folder_with_checksums(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_run(tmp_path / "jobs" / "0", "hopper", "gail_ppo", "prob", 5, 0, 0.8)
    write_run(tmp_path / "jobs" / "1", "hopper", "gail_ppo", "prob", 5, 1, steps=[2000])
    report = build_report([Path("jobs")], Path("out"))
    assert "inputs.json" in report["files"]

    inputs = json.loads((tmp_path / "out" / "inputs.json").read_text())
    assert (inputs["paths"], inputs["final"]) == (["jobs"], "last5")
    assert [entry["folder"] for entry in inputs["runs"]] == ["jobs/0", "jobs/1"]
    first, unfinished = inputs["runs"]
    for name in ("config.yaml", "metrics.csv", "summary.json"):
        assert first[name] == sha256_of(tmp_path / "jobs" / "0" / name)
    assert unfinished["summary.json"] is None
    # Recomputed from the job folders themselves, or from the folder above them: the same.
    assert inputs["runs"] == input_listing([Path("jobs/0"), Path("jobs/1")])
    assert inputs["runs"] == input_listing([Path("jobs")])
    with open(tmp_path / "jobs" / "1" / "metrics.csv", "a") as f:
        f.write("4000" + "," * (len(COLUMNS) - 1) + "\n")  # the run went on
    assert inputs["runs"] != input_listing([Path("jobs")])


# ------------------------------------------------------------------------------ bad input


def test_only_unreadable_runs_is_an_error_that_writes_nothing(tmp_path):
    write_run(tmp_path / "runs" / "a", "hopper", "gail_ppo", "prob", 5, 0, 0.5)
    (tmp_path / "runs" / "a" / "config.yaml").write_text("env: [unclosed")  # broken YAML
    with pytest.raises(ReportError, match=r"none of the 1 run folders could be read, e.g. .*a \("):
        build_report([tmp_path / "runs"], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_no_runs_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match="no runs found under"):
        build_report([tmp_path / "empty"], tmp_path / "out")
    assert main([str(tmp_path / "empty"), "--out", str(tmp_path / "out")]) == 1
    error = capsys.readouterr().err
    assert error == f"error: no runs found under {tmp_path / 'empty'}\n"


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
    assert paper[("logit", "bipedalwalker")] == 0.324
    assert paper[("negative_log", "bipedalwalker")] == 0.020
    assert paper[("sqrt", "walker2d")] == 1.017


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
        "total_steps=1280",  # 5 evaluations: the final statistic's window
        "rl.rollout_steps=256",
        "rl.minibatches=4",
        "eval.interval=256",
        "eval.episodes=1",
        "discriminator.warmup_updates=0",
        "discriminator.epochs=1",
        "discriminator.update_every=512",
        f"demonstrations.root={tmp_path / 'experts'}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    ]
    subprocess.run(command, cwd=PROJECT_ROOT, capture_output=True, timeout=600, check=True)

    report = build_report([tmp_path / "sweep"], tmp_path / "report", fig3_env="hopper")
    assert len(report["runs"]) == 4 and report["unfinished"] == []
    assert report["warnings"] == []  # seeds of one config: one cell per shape
    for name in report["files"]:
        assert (tmp_path / "report" / name).stat().st_size > 0, name
    # one expert count: no fig2; no 1M-step run: no headline.png
    assert sorted(report["files"]) == [
        "aggregate.md", "aggregate.png", "curves.png", "fig3.md", "fig3.pdf", "fig3.png",
        "fig3_curves.png", "headline.md", "headline_brief.md", "inputs.json", "levels.md",
        "summary.md", "table1.csv", "table1.md", "table1_brief.md", "table1_statistics.md",
    ]  # fmt: skip
    rows = read_table(tmp_path / "report" / "table1.csv")
    assert [(r["reward"], r["env"], r["n_seeds"], r["total_steps"]) for r in rows] == [
        ("prob", "hopper", "2", "1280"),
        ("sqrt", "hopper", "2", "1280"),
        ("zero_action", "hopper", "", ""),  # fake_demonstrations records no zero-action score
    ]


def test_a_short_look_is_not_compared_with_the_papers_value(tmp_path):
    """The paper's value ends a whole budget's learning: a run short of its task's Table I
    budget is shown beside it, not marked against it."""
    for seed in range(2):
        write_run(tmp_path / "runs" / f"short{seed}", "hopper", "gail_ppo", "prob", 5, seed,
                  0.1 + 0.01 * seed, overrides=["env.budget=1000000"])  # fmt: skip
    build_report([tmp_path / "runs"], tmp_path / "out")
    row = next(r for r in read_table(tmp_path / "out" / "table1.csv") if r["reward"] == "prob")
    assert (row["paper"], row["paper_in_ci"]) == ("1.007", "")
    brief = (tmp_path / "out" / "table1_brief.md").read_text()
    assert "| R2 prob | 0.105 (2) / 1.007 · |" in brief
    assert "| paper inside our 95% t-interval | — |" in brief
    assert "paper 1.007 not compared" in (tmp_path / "out" / "table1.md").read_text()


def test_table1_md_lists_each_seeds_value(tmp_path):
    for seed, value in enumerate([0.9, 0.7, 0.8]):
        write_run(tmp_path / "runs" / f"p{seed}", "hopper", "gail_ppo", "prob", 5, seed, value)
    build_report([tmp_path / "runs"], tmp_path / "out")
    seeds = (
        (tmp_path / "out" / "table1.md").read_text().split("Each seed's value, lowest first:")[1]
    )
    assert "| R2 prob | 0.700, 0.800, 0.900 |" in seeds


def test_the_statistics_table_reads_each_cell_under_last5_last30_and_best(tmp_path):
    values = [0.0] * 30 + [1.0] * 5  # the last 5 at 1, the 30 before at 0
    for seed in range(2):
        write_run(tmp_path / "runs" / f"p{seed}", "hopper", "gail_ppo", "prob", 5, seed,
                  values=values, steps=[2000 * (i + 1) for i in range(35)])  # fmt: skip
    report = build_report([tmp_path / "runs"], tmp_path / "out")
    assert "table1_statistics.md" in report["files"]
    text = (tmp_path / "out" / "table1_statistics.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| hopper | R2 prob |"))
    last5, last30, best = row.split(" | ")[2:5]
    assert last5.startswith("1.000 [1.000, 1.000] (n=2)")  # the paper's 1.007 rounds outside
    assert last30.startswith(f"{5 / 30:.3f} ")  # DOIL's window: 25 zeros and 5 ones
    assert best.startswith("1.000 ")
    assert "| hopper | 0 of 1 | 0 of 1 | 0 of 1 |" in text


@pytest.fixture
def user_shape(tmp_path, monkeypatch):
    """A shape added as the README says, conf/reward/tanh.yaml, in a conf folder of its own."""
    from ail.report import runs

    conf = tmp_path / "conf_reward"
    conf.mkdir()
    (conf / "tanh.yaml").write_text('name: tanh\npaper_id: ""\nformula: "tanh(x)"\n')
    monkeypatch.setattr(runs, "REWARD_CONF", conf)
    runs.shape_formula.cache_clear()
    runs.user_shapes.cache_clear()
    yield
    runs.shape_formula.cache_clear()
    runs.user_shapes.cache_clear()


def test_a_users_own_shape_is_in_every_table_and_figure_after_the_papers(tmp_path, user_shape):
    from ail.report.figures import draw_curves, shape_style

    for env in ("hopper", "bipedalwalker"):
        for reward in ("prob", "tanh"):
            for seed in range(2):
                write_run(tmp_path / "runs" / f"{env}{reward}{seed}", env, "gail_ppo", reward,
                          5, seed, 0.4 + 0.01 * seed)  # fmt: skip
    report = build_report([tmp_path / "runs"], tmp_path / "out")
    out = tmp_path / "out"
    brief = (out / "table1_brief.md").read_text().splitlines()
    labels = [line.split(" | ")[0].lstrip("| ") for line in brief if line.startswith("| R")]
    assert labels[-1] == "R8 sqrt"
    assert "| tanh: tanh(x) | 0.405 (2) | 0.405 (2) |" in brief  # after R8, no paper value
    assert "| tanh: tanh(x) | 0.405 [" in (out / "table1.md").read_text()
    rows = {r["reward"]: r for r in read_table(out / "table1.csv")}
    assert (rows["tanh"]["paper_id"], rows["tanh"]["paper"]) == ("", "")
    assert "tanh: tanh(x)" in (out / "aggregate.md").read_text()
    assert "| hopper | tanh: tanh(x) |" in (out / "table1_statistics.md").read_text()
    assert "tanh: tanh(x)" in (out / "fig3.md").read_text()
    assert {"curves.png", "fig3.png", "aggregate.png"} <= set(report["files"])
    cells = group_cells(load_runs(find_run_folders([tmp_path / "runs"]))[0])
    legend = [text.get_text() for text in draw_curves(cells, ("gail_ppo", 5)).legends[0].texts]
    assert legend == ["R2 prob", "tanh: tanh(x)"]
    assert shape_style("tanh") != shape_style("prob") and shape_style("tanh")["linestyle"] == "--"


def test_fig2_marks_what_a_zero_action_policy_scores_on_the_task(tmp_path):
    root = f"demonstrations.root={tmp_path / 'experts'}"
    write_metadata(tmp_path / "experts" / "hopper", {"zero_action_normalized_return": 0.123})
    for experts in (1, 5):
        write_run(tmp_path / "runs" / f"e{experts}", "hopper", "gail_ppo", "prob", experts, 0,
                  0.5, overrides=[root])  # fmt: skip
    build_report([tmp_path / "runs"], tmp_path / "out")
    assert (
        "A zero-action policy scores 0.123 on hopper." in (tmp_path / "out" / "fig2.md").read_text()
    )
    finals = {CellKey("hopper", "gail_ppo", "prob", n, (), 12000): np.array([0.5]) for n in (1, 5)}
    fig = draw_fig2(finals, "gail_ppo", "last5", {"hopper": [0.123]})
    (line,) = [line for line in fig.axes[0].lines if line.get_gid() == "zero_action"]
    assert line.get_ydata()[0] == pytest.approx(0.123)
    assert "zero-action policy" in [text.get_text() for text in fig.legends[0].texts]


def test_table1s_reacher_sentence_gives_the_range_of_our_reacher_means(tmp_path):
    for reward, value in (("prob", 0.85), ("negative_log", 0.61)):
        for seed in (0, 1):
            write_run(tmp_path / "runs" / f"{reward}{seed}", "reacher", "gail_ppo", reward, 5,
                      seed, value)  # fmt: skip
    build_report([tmp_path / "runs"], tmp_path / "out")
    text = (tmp_path / "out" / "table1.md").read_text()
    assert "our shapes' means there span 0.610 to 0.850, the paper's 0.887 to 0.924." in text


# ------------------------------------------------------------------------------ steps to a level


def test_steps_to_a_level_reads_the_number_a_run_would_have_ended_with(tmp_path):
    steps = [2000 * i for i in range(1, 9)]
    write_run(tmp_path / "a", "hopper", "gail_ppo", "prob", 5, 0, steps=steps,
              values=[0.2, 0.6, 0.2, 0.95, 0.95, 0.95, 0.95, 0.95])  # fmt: skip
    (run,), _ = load_runs([tmp_path / "a"])
    # one evaluation of 0.6 is a best of 0.6 at 4000, but the mean of the last 5 passes 0.5 only
    # at 10000 ((0.2 + 0.6 + 0.2 + 0.95 + 0.95) / 5 = 0.58; at 8000 the mean of 4 is 0.4875)
    assert (run.steps_to(0.5, "best"), run.steps_to(0.5, "last5")) == (4000, 10000)
    assert run.steps_to(0.9, "last5") == 16000  # at 14000 (0.2 + 4 x 0.95) / 5 = 0.8
    assert run.steps_to(1.0, "best") is None
    assert run.final_at(16000, "last5") >= 0.9 > run.final_at(14000, "last5")


def test_levels_md_gives_each_cells_median_steps_how_many_got_there_and_each_seed(tmp_path):
    experts = tmp_path / "experts"
    write_metadata(experts / "hopper", {"zero_action_normalized_return": 0.123})
    root = [f"demonstrations.root={experts}"]
    steps = [2000 * i for i in range(1, 11)]
    starts = {0: 1, 1: 3, 2: 10, 3: 10}  # seed: its first evaluation at 1.0, the ones before at 0
    ramps = {seed: [0.0] * start + [1.0] * (10 - start) for seed, start in starts.items()}
    # folders named against the order of rewards and of seeds: the page sorts both
    for seed in (0, 1, 2):
        sqrt = ramps[0] if seed == 0 else [0.0] * 10
        write_run(tmp_path / "runs" / f"a-sqrt{9 - seed}", "hopper", "gail_ppo", "sqrt", 5, seed,
                  steps=steps, values=sqrt, overrides=root)  # fmt: skip
        write_run(tmp_path / "runs" / f"b-prob{9 - seed}", "hopper", "gail_ppo", "prob", 5, seed,
                  steps=steps, values=ramps[seed], overrides=root)  # fmt: skip
    for seed in (0, 1, 2, 3):  # an even count: half never get there
        write_run(tmp_path / "runs" / f"c-square{seed}", "hopper", "gail_ppo", "square", 5, seed,
                  steps=steps, values=ramps[seed], overrides=root)  # fmt: skip
    write_run(tmp_path / "runs" / "unfinished", "hopper", "gail_ppo", "prob", 5, 3, steps=steps,
              overrides=root)  # fmt: skip
    write_run(tmp_path / "runs" / "unnormalized", "hopper", "gail_ppo", "prob", 5, 4, steps=steps,
              values=[math.nan] * 10, overrides=root)  # fmt: skip
    report = build_report([tmp_path / "runs"], tmp_path / "out")
    assert "levels.md" in report["files"]
    text = (tmp_path / "out" / "levels.md").read_text()
    rows = markdown_rows(text)
    assert [row[2] for row in rows] == ["R2 prob", "R7 square", "R8 sqrt"]
    prob, square, sqrt = rows
    assert prob[:4] == ["GAIL-PPO", "5", "R2 prob", "20k"]
    # the mean of the last 5 (of fewer at first): seed 0's is 0.5 at its 2nd evaluation, 1 at
    # its 6th; seed 1's 0.6 at its 6th, 1 at its 8th; seeds 2 and 3 never get there; R2's seed
    # 3, unfinished, and 4, without a normalized return, are not counted (as in every table)
    assert prob[4:] == ["12k (2 of 3): 4k / 12k / never", "16k (2 of 3): 12k / 16k / never"]
    assert sqrt[4:] == ["never (1 of 3): 4k / never / never", "never (1 of 3): 12k / never / never"]
    assert square[4:] == [
        "never (2 of 4): 4k / 12k / never / never",
        "never (2 of 4): 12k / 16k / never / never",
    ]
    # the last row, then what doing nothing scores
    assert text.endswith(
        ": 12k / never / never |\n\nA zero-action policy scores 0.123 on hopper.\n"
    )


def markdown_rows(text: str) -> list[list[str]]:
    """The body rows of every markdown table in `text`, as lists of cells."""
    rows = [line.strip("|").split(" | ") for line in text.splitlines() if line.startswith("| ")]
    rows = [[cell.strip() for cell in row] for row in rows]
    return [row for row in rows if row[0] not in ("algorithm", "---")]


def test_levels_md_is_skipped_and_removed_without_a_finished_run(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "levels.md").write_text("an earlier report's\n")
    write_run(tmp_path / "runs" / "a", "hopper", "gail_ppo", "prob", 5, 0)  # unfinished
    report = build_report([tmp_path / "runs"], out)
    assert "levels.md skipped: no finished run" in report["notes"]
    assert not (out / "levels.md").exists()

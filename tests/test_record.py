"""The committed record: Table I (`multirun/table1/`), its reference row (`multirun/reference/`,
PPO on the true reward), Fig. 3's slice (`multirun/fig3/`, its GAIL-PPO jobs being Table I's
bipedalwalker ones), the absorbing-state ablation (`multirun/absorbing/`), the budget
question's longer runs (`multirun/budget/`), the README's first sweep (`multirun/headline/`),
Fig. 2's expert counts (`multirun/fig2/`), Ant's reference row with the contact forces
observed (`multirun/contact_forces/`), and the bf16 learning check (`multirun/bf16_check/`,
no input of docs/results). Every job folder
is what its preset runs, ran to its budget, holds only the three files, and docs/results was
generated from exactly these jobs."""

import copy
import functools
import json
import subprocess

import pytest
from omegaconf import OmegaConf, open_dict

from ail import PROJECT_ROOT
from ail.config import differing_keys
from ail.report.runs import input_listing
from tests.conftest import committed_jobs, make_cfg

# Each writes multirun/<preset>/; docs/results is made from RECORD's (Makefile: `make results`).
RECORD = ("table1", "reference", "fig3", "absorbing", "budget", "headline", "fig2",
          "contact_forces")  # fmt: skip
RESULTS = PROJECT_ROOT / "docs" / "results"


# bf16_check's jobs (fp32 against bf16 TD3, docs/performance.md) are checked as the record's
# are, but are no input of docs/results.
CHECKED = (*RECORD, "bf16_check")
JOBS = {preset: committed_jobs(preset) for preset in CHECKED}
ALL_JOBS = [(preset, job) for preset in CHECKED for job in JOBS[preset]]
RESULTS_JOBS = [(preset, job) for preset in RECORD for job in JOBS[preset]]


def preset_budget(preset: str, cfg) -> int:
    """The task's Table I budget, but for Fig. 3's TD3 algorithms (1M steps), the budget
    question's runs (10M steps, the learning rate decaying over them) and the bf16 check
    (300k steps), as their presets say."""
    if preset == "fig3" and cfg.rl.name == "td3":
        return 1_000_000
    if preset == "bf16_check":
        return 300_000
    if preset == "budget":
        assert cfg.rl.lr_horizon == 10_000_000
        return 10_000_000
    return cfg.env.budget


@functools.cache
def composed_without_seed(overrides: tuple[str, ...]):
    return make_cfg(overrides)


def job_config(preset: str, job):
    """The config `+experiment=<preset>` composes with the job's overrides, composed once for
    the jobs that differ only in the seed: a plain value, which nothing interpolates (the test
    below checks), set afterwards."""
    overrides = job.name.split(",")
    seeds = [int(o.removeprefix("seed=")) for o in overrides if o.startswith("seed=")]
    rest = tuple(o for o in overrides if not o.startswith("seed="))
    cfg = copy.deepcopy(composed_without_seed((f"+experiment={preset}", *rest)))
    with open_dict(cfg):
        cfg.output_dir = str(job)
        if seeds:
            cfg.seed = seeds[0]
    return cfg


def test_a_job_config_set_to_its_seed_is_the_config_composed_with_it():
    preset, job = next((p, j) for p, j in ALL_JOBS if "seed=2" in j.name)
    composed = make_cfg([f"+experiment={preset}", *job.name.split(",")], output_dir=job)
    assert OmegaConf.to_container(job_config(preset, job), resolve=True) == OmegaConf.to_container(
        composed, resolve=True
    )


@pytest.mark.parametrize(
    "preset, job", ALL_JOBS, ids=[f"{preset}/{job.name}" for preset, job in ALL_JOBS]
)
def test_committed_job_is_what_the_preset_runs_and_ran_to_its_budget(preset, job):
    cfg = job_config(preset, job)
    saved = OmegaConf.to_container(OmegaConf.load(job / "config.yaml"))
    assert differing_keys(saved, OmegaConf.to_container(cfg, resolve=True)) == []
    summary = json.loads((job / "summary.json").read_text())
    assert summary["steps"] >= cfg.total_steps == preset_budget(preset, cfg)
    last_step = int((job / "metrics.csv").read_text().strip().splitlines()[-1].split(",")[0])
    assert last_step == summary["steps"]


# The commits whose summaries said of a resume that it refilled TD3's replay buffer only when
# it did (72866a9 on, before every resume said so either way): from them, a resume without
# the key was exact.
REFILLS_SAID_ONLY_WHEN_TRUE = {
    "72866a94896925d0b275a737885794ffb867662a", "94d2061ffbcbabd90e08d0404fa5795d14c10f58",
    "d69f4c0d4d3867249e83ca4670a067340acaff99", "85a5adcadc84b9dabe06f359173bd9625441e408",
    "060ab07c677b7f2de018314bffefb0ac1f399fc9", "521697a5ada754f5aa51d280c663ea42a6f5a45e",
    "d40f1e27bd0f461bcf5a6cf7469a84eb828a1f19",
}  # fmt: skip
# TD3 jobs resumed before 72866a9, whose summaries cannot say how: each resumed on the machine
# that ran it from its own checkpoint.pt (the notes of those sessions), and its config holds
# the replay buffer with no portable copy to resume from (checked below).
RESUMED_BEFORE_SUMMARIES_SAID_HOW = {
    *(f"headline/seed={seed}" for seed in range(5)),
    *(f"reference/algo=gail_td3,env=hopper,seed={seed}" for seed in range(3)),
    "bf16_check/precision=fp32,seed=0",
}


def test_every_resume_of_a_committed_td3_job_was_exact():
    """No start of a committed TD3 job resumed without its replay buffer (from a portable
    copy), which would make it unlike an uninterrupted run of its config: every resume says
    so, or was made where a summary said only the opposite, or is one of the few listed jobs
    resumed before, whose configs could not resume from a portable copy."""
    refilled, unsaid = [], set()
    for preset, job in ALL_JOBS:
        config = OmegaConf.load(job / "config.yaml")
        if config.rl.name != "td3":  # PPO keeps no data between its updates
            continue
        name, summary = f"{preset}/{job.name}", json.loads((job / "summary.json").read_text())
        resumes = [s for s in summary.get("segments", []) if s["from_step"] > 0]
        if summary["resumed_from_step"] is not None and not resumes:  # before segments
            unsaid.add(name)
        for segment in resumes:
            if segment.get("refilled_replay_buffer"):
                refilled.append(name)
            commit = (segment["provenance"] or {}).get("commit")
            if (
                "refilled_replay_buffer" not in segment
                and commit not in REFILLS_SAID_ONLY_WHEN_TRUE
            ):
                unsaid.add(name)
    assert refilled == []
    assert unsaid == RESUMED_BEFORE_SUMMARIES_SAID_HOW
    for name in sorted(unsaid):
        checkpoint = OmegaConf.load(PROJECT_ROOT / "multirun" / name / "config.yaml").checkpoint
        assert checkpoint.replay_buffer and checkpoint.portable_dir is None, name


README_SWEEP = "python -m ail.train reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4"


def test_the_headline_preset_runs_the_configs_of_the_readmes_first_sweep():
    """multirun/headline/ holds the README's first sweep: the preset's five jobs are the
    configs the README's command composes, seed by seed."""
    from ail.sweep import list_jobs

    assert README_SWEEP in (PROJECT_ROOT / "README.md").read_text()
    jobs = list_jobs(["+experiment=headline"])
    assert sorted(jobs) == [[f"seed={seed}", "+experiment=headline"] for seed in range(5)]
    for seed in range(5):
        plain = make_cfg(["reward=sqrt", "algo=wgail_td3", f"seed={seed}"], output_dir="run")
        preset = make_cfg(["+experiment=headline", f"seed={seed}"], output_dir="run")
        plain, preset = (OmegaConf.to_container(c, resolve=True) for c in (plain, preset))
        assert differing_keys(plain, preset) == [] and preset["env"]["name"] == "hopper"
        assert (preset["rl"]["name"], preset["discriminator"]["name"]) == ("td3", "wgan")
        assert (preset["reward"]["name"], preset["experts"], preset["total_steps"]) == (
            "sqrt", 5, 1_000_000,
        )  # fmt: skip


@pytest.mark.parametrize(
    "preset, job", ALL_JOBS, ids=[f"{preset}/{job.name}" for preset, job in ALL_JOBS]
)
def test_committed_config_records_its_own_folder_relative_to_the_repository(preset, job):
    saved = OmegaConf.load(job / "config.yaml")
    assert saved.output_dir == job.relative_to(PROJECT_ROOT).as_posix()


def test_a_run_records_its_folder_relative_to_the_repository_where_it_lies_inside(tmp_path):
    from ail.metrics import recorded

    assert recorded(PROJECT_ROOT / "multirun" / "table1" / "x") == "multirun/table1/x"
    assert recorded(tmp_path / "run") == str((tmp_path / "run").resolve())


def test_fig3_runs_no_job_of_table1s_config():
    """GAIL-PPO's Fig. 3 jobs are Table I's: the fig3 preset never names a folder of its own
    for a config that Table I's record already holds."""
    from ail.sweep import list_jobs

    assert not any("algo=gail_ppo" in job for job in list_jobs(["+experiment=fig3"]))
    assert all(json.loads((j / "summary.json").read_text())["algo"] != "gail_ppo"
               for j in JOBS["fig3"])  # fmt: skip


def test_the_results_were_generated_from_exactly_the_committed_jobs(monkeypatch):
    monkeypatch.chdir(PROJECT_ROOT)  # `make results` runs there: folders are shown relative to it
    written = json.loads((RESULTS / "inputs.json").read_text())
    jobs = [job for _, job in RESULTS_JOBS]
    assert written["runs"] == input_listing([job.relative_to(PROJECT_ROOT) for job in jobs])
    assert len(written["runs"]) == len(jobs) > 0


@pytest.mark.slow  # the whole report: about two minutes of a core (`make test-results`)
def test_docs_results_are_what_make_results_writes_from_the_committed_jobs(monkeypatch, tmp_path):
    """No generated file was edited by hand or left behind by a change of the report: every
    text is byte for byte what the report writes from the record now, and every PNG figure
    pixel for pixel but for at most 0.1% of its pixels (another CPU's last bits may move a
    line's antialiasing by a level); the PDFs, the same figures drawn as vectors, are only
    checked to be there (their PNGs check what they draw)."""
    import imageio.v2 as imageio

    from ail.report import build_report

    monkeypatch.chdir(PROJECT_ROOT)
    # as `make results` lists them: git's order, the folders' paths sorted
    jobs = sorted(job.relative_to(PROJECT_ROOT) for _, job in RESULTS_JOBS)
    report = build_report(jobs, tmp_path)
    assert set(report["files"]) == {path.name for path in RESULTS.iterdir()}
    for name in report["files"]:
        written, committed = tmp_path / name, RESULTS / name
        if name.endswith(".png"):
            new, old = imageio.imread(written), imageio.imread(committed)
            assert new.shape == old.shape, name
            assert (new != old).any(-1).mean() <= 1e-3, name
        elif not name.endswith(".pdf"):
            assert written.read_bytes() == committed.read_bytes(), name


def test_the_readme_shows_the_brief_tables_of_exactly_these_results():
    from ail.report import README_BLOCKS, readme_markers

    readme = (PROJECT_ROOT / "README.md").read_text()
    for name, file in README_BLOCKS.items():
        begin, end = readme_markers(name)
        block = readme.split(begin)[1].split(end)[0]
        assert block == "\n" + (RESULTS / file).read_text(), name


@pytest.mark.parametrize("preset", CHECKED)
def test_the_record_holds_only_finished_jobs_files(preset):
    listed = subprocess.run(
        ["git", "ls-files", f"multirun/{preset}"], cwd=PROJECT_ROOT, capture_output=True,
        text=True,
    ).stdout.split()  # fmt: skip
    assert listed, f"no {preset} job on record"  # every checked preset has some
    folders = {(PROJECT_ROOT / path).parent for path in listed}
    assert folders == set(JOBS[preset])
    assert {(PROJECT_ROOT / path).name for path in listed} <= {
        "config.yaml", "metrics.csv", "summary.json",
    }  # fmt: skip

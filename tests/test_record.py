"""The committed Table I record: every job folder is what the preset runs, ran to its budget,
and docs/results was generated from exactly these jobs."""

import json
import subprocess

import pytest
from omegaconf import OmegaConf

from ail import PROJECT_ROOT
from ail.config import differing_keys
from ail.report_runs import input_listing
from tests.conftest import make_cfg

RECORD = PROJECT_ROOT / "multirun" / "table1"
RESULTS = PROJECT_ROOT / "docs" / "results"


def committed_jobs() -> list:
    listed = subprocess.run(
        ["git", "ls-files", "multirun/table1/*/summary.json"],
        cwd=PROJECT_ROOT, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return sorted((PROJECT_ROOT / line).parent for line in listed.stdout.split())


JOBS = committed_jobs()


@pytest.mark.parametrize("job", JOBS, ids=[job.name for job in JOBS])
def test_committed_job_is_what_the_preset_runs_and_ran_to_its_budget(job):
    overrides = ["+experiment=table1", *job.name.split(",")]
    cfg = make_cfg(overrides, output_dir=job)
    saved = OmegaConf.to_container(OmegaConf.load(job / "config.yaml"))
    assert differing_keys(saved, OmegaConf.to_container(cfg, resolve=True)) == []
    summary = json.loads((job / "summary.json").read_text())
    assert summary["steps"] >= cfg.total_steps == cfg.env.budget
    last_step = int((job / "metrics.csv").read_text().strip().splitlines()[-1].split(",")[0])
    assert last_step == summary["steps"]
    assert not (job / "checkpoint.pt").exists() or not _tracked(job / "checkpoint.pt")


def _tracked(path) -> bool:
    return subprocess.run(
        ["git", "ls-files", "--error-unmatch", str(path)], cwd=PROJECT_ROOT, capture_output=True
    ).returncode == 0  # fmt: skip


def test_the_results_were_generated_from_exactly_the_committed_jobs(monkeypatch):
    monkeypatch.chdir(PROJECT_ROOT)  # `make results` runs there: folders are shown relative to it
    written = json.loads((RESULTS / "inputs.json").read_text())
    relative = [job.relative_to(PROJECT_ROOT) for job in JOBS]
    assert written["runs"] == input_listing(relative)
    assert len(written["runs"]) == len(JOBS) > 0


def test_the_readme_shows_the_brief_table_of_exactly_these_results():
    from ail.report import README_BEGIN, README_END

    readme = (PROJECT_ROOT / "README.md").read_text()
    block = readme.split(README_BEGIN)[1].split(README_END)[0]
    assert block == "\n" + (RESULTS / "table1_brief.md").read_text()


def test_the_record_holds_only_finished_jobs_files():
    listed = subprocess.run(
        ["git", "ls-files", "multirun/table1"], cwd=PROJECT_ROOT, capture_output=True, text=True
    ).stdout.split()
    folders = {(PROJECT_ROOT / path).parent for path in listed}
    assert folders == set(JOBS)
    assert {(PROJECT_ROOT / path).name for path in listed} == {
        "config.yaml", "metrics.csv", "summary.json",
    }  # fmt: skip

"""The README's and docs/*.md's links and pictures point at committed files (and their anchors at
headings that exist), the README stays a page a newcomer reads in minutes, and every training
command in them composes."""

import re
import shlex
import subprocess
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from ail import CONF_DIR, PROJECT_ROOT
from ail.preflight import check_choices
from ail.status import main as status_main
from ail.sweep import MULTIRUN_FLAGS, list_jobs, multirun_flag_first, named_sweep_dir
from ail.validation import validate

README = PROJECT_ROOT / "README.md"
PAGES = [README, *sorted((PROJECT_ROOT / "docs").glob("*.md"))]
README_LINES = 250  # what a newcomer reads in about ten minutes; the rest lives in docs/
LINK = re.compile(r"\]\(([^)\s]+)\)")


def links() -> list[tuple[str, str]]:
    """(page, target) of every relative link, the target relative to the repository."""
    found = set()
    for page in PAGES:
        for target in LINK.findall(page.read_text()):
            if target.startswith(("http://", "https://")):
                continue
            path, _, anchor = target.partition("#")
            resolved = (page.parent / path).resolve() if path else page.resolve()
            relative = resolved.relative_to(PROJECT_ROOT.resolve()).as_posix()
            found.add((page.relative_to(PROJECT_ROOT).as_posix(), f"{relative}#{anchor}"))
    return sorted(found)


def committed(path: str) -> bool:
    listed = subprocess.run(
        ["git", "ls-files", "--error-unmatch", path], cwd=PROJECT_ROOT, capture_output=True
    )
    return listed.returncode == 0


def slug(heading: str) -> str:
    """A heading's anchor as GitHub makes it: lower case, punctuation dropped, spaces to '-'."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)  # no headings in code
    return {slug(line.lstrip("#")) for line in text.splitlines() if line.startswith("#")}


@pytest.mark.parametrize("page, target", links())
def test_every_link_resolves_to_a_committed_file_and_heading(page, target):
    path, _, anchor = target.partition("#")
    assert (PROJECT_ROOT / path).exists(), f"{page}: {path}"
    assert committed(path), f"{page}: {path} exists but is not committed"
    if anchor and path.endswith(".md"):
        assert anchor in anchors(PROJECT_ROOT / path), f"{page}: no heading for #{anchor}"


def test_the_pages_have_links_to_check():
    targets = {target.split("#")[0] for _, target in links()}
    assert {"docs/provenance.md", "docs/readings.md", "docs/results/table1.md"} <= targets
    assert {page.name for page in PAGES} >= {"README.md", "readings.md", "sweeps.md"}


def test_the_readme_is_short_and_links_every_docs_page():
    text = README.read_text()
    assert len(text.splitlines()) < README_LINES
    for page in PAGES[1:]:
        assert f"](docs/{page.name})" in text, f"the README does not link docs/{page.name}"


def commands(prefix: str) -> list[str]:
    """The pages' command lines starting with `prefix`, from their code blocks, without their
    trailing comments."""
    blocks = [block for page in PAGES for block in re.findall(r"```[a-z]*\n(.*?)```",
                                                              page.read_text(), re.S)]  # fmt: skip
    joined = [re.sub(r"\\\n\s*", "", block) for block in blocks]  # continued lines as one
    lines = [line.split("  #")[0].strip() for block in joined for line in block.splitlines()]
    return sorted({line for line in lines if line.startswith(prefix)})


TRAIN_COMMANDS = commands("python -m ail.train")


def check_command(line: str) -> None:
    """A command's argv as `python -m ail.train` rewrites it (`-m` anywhere, an ad-hoc
    sweep's folder named): every swept choice composed and validated as the preflight does
    (the launcher's settings too; a failure is the preflight's `sys.exit`), and its first job."""
    argv = named_sweep_dir(multirun_flag_first(shlex.split(line)[3:]))
    given = [a for a in argv if a not in MULTIRUN_FLAGS]
    multirun = len(given) < len(argv)
    check_choices(given, multirun)
    jobs = list_jobs(given) if multirun else [given]
    assert jobs, line
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=jobs[0], return_hydra_config=True)
    validate(cfg)
    assert cfg.total_steps > 0 and cfg.reward.name and cfg.env.id


@pytest.mark.parametrize("line", TRAIN_COMMANDS)
def test_every_training_command_composes_as_written(line):
    check_command(line)  # a command of the pages that would fail fails here


@pytest.mark.parametrize(
    "line",
    [
        "python -m ail.train env=hopper,walker2dd -m",
        "python -m ail.train -m seed=0,1 hydra.launcher.processes=0",
    ],
)
def test_a_command_that_would_fail_fails_the_check(line):
    with pytest.raises(SystemExit, match="^error: "):
        check_command(line)


def test_the_docs_commands_are_checked_too():
    readme_only = re.findall(r"```[a-z]*\n(.*?)```", README.read_text(), re.S)
    in_readme = {line.split("  #")[0].strip() for b in readme_only for line in b.splitlines()}
    assert set(TRAIN_COMMANDS) - in_readme, "no docs page's training command is collected"


def test_the_headline_sweep_is_five_seeds_in_a_folder_named_after_it():
    (line,) = [c for c in TRAIN_COMMANDS if "algo=wgail_td3 -m" in c]
    argv = named_sweep_dir(multirun_flag_first(shlex.split(line)[3:]))
    assert argv[0] == "-m"  # quoted: the folder's name holds a comma
    assert "hydra.sweep.dir='multirun/sweeps/algo=wgail_td3,reward=sqrt'" in argv
    jobs = list_jobs(argv[1:])
    assert sorted(next(a for a in job if a.startswith("seed=")) for job in jobs) == [
        f"seed={seed}" for seed in range(5)
    ]


STATUS_COMMANDS = commands("python -m ail.status")


@pytest.mark.parametrize("line", STATUS_COMMANDS)
def test_every_status_command_runs_as_written(line, capsys):
    assert status_main(shlex.split(line)[3:]) == 0, capsys.readouterr().err
    last = capsys.readouterr().out.splitlines()[-1]
    if "--unfinished" in line:  # what this checkout has running, if anything
        assert re.match(r"(\d+ sweep folders?, \d+ jobs?: |no unfinished or failed job)", last)
    elif "multirun/" in line:  # a folder's jobs: the record's
        assert re.match(r"1 sweep folder, \d+ jobs: \d+ finished", last)
    else:
        assert re.match(r"\d+ jobs: ", last)

"""The README's links and pictures point at committed files."""

import re
import subprocess

import pytest

from ail import PROJECT_ROOT

README = (PROJECT_ROOT / "README.md").read_text()
TARGETS = sorted(
    {
        target.split("#")[0]
        for target in re.findall(r"\]\(([^)\s]+)\)", README)
        if not target.startswith(("http://", "https://", "#"))
    }
)


def committed(path: str) -> bool:
    listed = subprocess.run(
        ["git", "ls-files", "--error-unmatch", path], cwd=PROJECT_ROOT, capture_output=True
    )
    return listed.returncode == 0


@pytest.mark.parametrize("target", TARGETS)
def test_every_readme_link_resolves_to_a_committed_file(target):
    assert (PROJECT_ROOT / target).exists(), target
    assert committed(target), f"{target} exists but is not committed"


def test_the_readme_has_links_to_check():
    assert "docs/provenance.md" in TARGETS

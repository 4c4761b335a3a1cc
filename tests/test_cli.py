import subprocess
import sys

import pytest

from ail import PROJECT_ROOT
from ail.cli import exit_with


def test_a_command_exits_with_its_status():
    with pytest.raises(SystemExit) as exited:
        exit_with(lambda: 3)
    assert exited.value.code == 3


def test_a_listing_read_only_in_part_ends_quietly_with_0():
    """`python -m ail.sweep +experiment=fig2 seed=0,...,9 | head -1`: the reader closes the pipe
    after the first of its 1441 lines (more than a pipe's 64 KiB buffer holds, so the command is
    still writing); the command ends without a traceback."""
    seeds = ",".join(map(str, range(10)))
    command = subprocess.Popen(
        [sys.executable, "-m", "ail.sweep", "+experiment=fig2", f"seed={seeds}"],
        cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert command.stdout.readline().startswith("env=")
    command.stdout.close()  # as `head` does once it has its line
    assert command.wait(timeout=120) == 0
    assert command.stderr.read() == ""

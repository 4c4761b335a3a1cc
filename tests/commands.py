"""Command lines run as `python -m <module> <args>` runs them, many in one child process.

Every `python -m ail.train ...` starts by importing torch and TorchRL, seconds of a test that
then fails at its first line of config. `run_commands` pays that once for a whole table of
commands: a single child process runs each module as `__main__` (`runpy`, as `-m` does) with
its own argv, working folder, exit code and file-level stdout/stderr, and reports them back.

    python -m tests.commands '[["ail.train", ["reward=nosuch"], "/tmp/x"]]' outcomes.json
"""

import json
import logging
import os
import runpy
import subprocess
import sys
import tempfile
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Outcome:
    """What a command's process would have left: its exit status and its two streams."""

    returncode: int
    stdout: str
    stderr: str


def run_commands(commands: list[tuple[str, list[str], Path]], timeout: int = 600) -> list[Outcome]:
    """Each (module, args, cwd)'s outcome, in order, all run in one child process."""
    rows = [[module, [str(a) for a in args], str(cwd)] for module, args, cwd in commands]
    with tempfile.TemporaryDirectory() as folder:
        # A file of its own: what a command's exit handlers (`ail.sweep`'s closing line) print
        # when the child ends comes after the last command's streams.
        results = Path(folder) / "outcomes.json"
        child = subprocess.run(
            [sys.executable, "-m", "tests.commands", json.dumps(rows), str(results)],
            cwd=ROOT, capture_output=True, text=True, timeout=timeout,
        )  # fmt: skip
        if child.returncode != 0 or not results.exists():
            raise RuntimeError(f"the command runner failed:\n{child.stderr[-3000:]}")
        return [Outcome(**row) for row in json.loads(results.read_text())]


def _fresh_root_logger() -> None:
    """The root logger as a new process has it: an earlier command's Hydra handlers at INFO
    would print a later one's library lines (matplotlib building its font cache) to stdout."""
    root = logging.getLogger()
    for handler in list(root.handlers):
        root.removeHandler(handler)
    root.setLevel(logging.WARNING)


def _run_one(module: str, args: list[str], cwd: str) -> dict:
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()  # each entry point initializes Hydra once, as a process would
    _fresh_root_logger()
    streams = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    saved = os.dup(1), os.dup(2)
    sys.stdout.flush(), sys.stderr.flush()
    for stream, fd in zip(streams, (1, 2), strict=True):
        os.dup2(stream.fileno(), fd)  # file-level: logging handlers and C code land there too
    argv, folder = sys.argv, os.getcwd()
    os.chdir(cwd)
    sys.argv = [module, *args]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as exit:  # as the interpreter ends a process on SystemExit
        code = exit.code
        if isinstance(code, str):
            print(code, file=sys.stderr)
            code = 1
        code = code or 0
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        sys.stdout.flush(), sys.stderr.flush()
        sys.argv = argv
        os.chdir(folder)
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
    out, err = (_read(stream) for stream in streams)
    return {"returncode": code, "stdout": out, "stderr": err}


def _read(stream) -> str:
    stream.seek(0)
    text = stream.read().decode(errors="replace")
    stream.close()
    return text


if __name__ == "__main__":
    # runpy's note that an earlier command already imported the module: a process of its own
    # would not have, and the note is not the command's output.
    warnings.filterwarnings("ignore", "'.*' found in sys.modules after import", RuntimeWarning)
    outcomes = [_run_one(*row) for row in json.loads(sys.argv[1])]
    Path(sys.argv[2]).write_text(json.dumps(outcomes))

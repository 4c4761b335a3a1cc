"""What a run folder holds, by name, and what its files say of the run: every module that
writes or reads a run folder takes the names and the states from here.

A run folder holds `config.yaml` (the resolved config, written at the start), `metrics.csv`
(one row per evaluation), `summary.json` (written at the end: the run finished), `train.log`,
`checkpoint.pt` and `best.pt`; `error.txt` where its last attempt failed, `policies/<step>.pt`
with `eval.keep_policies`, and `videos/` once evaluated with `video=true`. A
`checkpoint.portable_dir` holds a checkpoint.pt without the replay buffer, with copies of the
run's best.pt and metrics.csv. A process training into a folder holds a lock on it
(`training_lock`), which adds no file.

Whether a finished run answers for a requested config is `ail.validation.finished`'s to say.
"""

import contextlib
import errno
import fcntl
import json
import logging
import os
import traceback
from pathlib import Path

from ail import compat, formats
from ail.config import FolderBusy

log = logging.getLogger(__name__)

CONFIG = "config.yaml"
METRICS = "metrics.csv"
SUMMARY = "summary.json"
CHECKPOINT = "checkpoint.pt"
BEST = "best.pt"  # the best-evaluated policy
# Hydra names a job's log after the task's module (ail.train); a population writes each
# member's own under the same name.
LOG = "train.log"
ERROR = "error.txt"  # the traceback of the last attempt that failed
POLICIES = "policies"  # with eval.keep_policies: each evaluated policy, <step>.pt
VIDEOS = "videos"
PORTABLE_COPIES = (BEST, METRICS)  # beside a portable checkpoint.pt


def job_folders(root: Path) -> list[Path]:
    """Every job folder in or under `root`, each one holding config.yaml, in path order; not
    Hydra's .hydra/, whose config.yaml is the unresolved config of the job folder above it."""
    configs = sorted(Path(root).rglob(CONFIG))
    return [config.parent for config in configs if ".hydra" not in config.parent.parts]


@contextlib.contextmanager
def training_lock(folders: list[Path]):
    """Hold an exclusive lock on each folder (created where missing) while a process trains
    into it: a second process started on one (a resume launched before the stopped run has
    exited) raises FolderBusy, writing nothing, instead of interleaving its metrics rows and
    checkpoints with the first's. The kernel drops the lock when its holder exits, however it
    exits. The lock is on the folder itself, so nothing is added to it; where its filesystem
    takes no such locks, training goes on unlocked, with a warning."""
    with contextlib.ExitStack() as held:
        for folder in folders:
            Path(folder).mkdir(parents=True, exist_ok=True)
            held.callback(os.close, _locked(folder))
        yield


def check_not_busy(folder: Path) -> None:
    """FolderBusy where another process holds `folder`'s training lock (`training_lock`)."""
    if Path(folder).is_dir():
        os.close(_locked(folder))


def _locked(folder: Path) -> int:
    """A descriptor of `folder` holding its lock (released when it is closed)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise FolderBusy(
            f"{folder}: another process is training into it; wait for it to exit (a stopped "
            "run saves its checkpoint first), then run the same command again"
        ) from None
    except OSError as err:
        if err.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EBADF, errno.ENOSYS):
            os.close(fd)
            raise
        log.warning("cannot lock %s (%s): nothing keeps a second process out of it",
                    folder, os.strerror(err.errno))  # fmt: skip
    return fd


def is_finished(folder: Path) -> bool:
    """Whether the run in `folder` finished (for the config in its config.yaml)."""
    return (Path(folder) / SUMMARY).exists()


def read_summary(folder: Path) -> dict:
    return json.loads((Path(folder) / SUMMARY).read_text())


def saved_config(folder: Path) -> dict | None:
    """The config that made the run in `folder`, as its config.yaml records it; None without one."""
    path = Path(folder) / CONFIG
    if not path.exists():
        return None
    return compat.load_yaml_config(path)


def checkpoint_step(path: Path) -> int:
    """The step a checkpoint was saved at, read lazily (a TD3 replay buffer stays on disk)."""
    return formats.load(path, mmap=True)["counters"]["steps"]


def find_checkpoint(folder: Path, portable_dir: str | Path | None) -> Path | None:
    """The checkpoint a run resumes from: its folder's checkpoint.pt (an exact resume), else
    the portable copy's (TD3's replay buffer then refills from the policy), else None."""
    for candidate in (Path(folder), Path(portable_dir or folder)):
        if (candidate / CHECKPOINT).exists():
            return candidate / CHECKPOINT
    return None


def job_status(folder: Path) -> str:
    """finished, resumed (finished after a resume), failed (its last attempt left error.txt),
    unfinished (stopped with a checkpoint or still running) or not started."""
    summary, error = Path(folder) / SUMMARY, Path(folder) / ERROR
    if error.exists() and (not summary.exists() or error.stat().st_mtime > summary.stat().st_mtime):
        return "failed"
    if summary.exists():
        return "resumed" if read_summary(folder).get("resumed_from_step") else "finished"
    return "unfinished" if Path(folder).exists() else "not started"


def record_error(folder: Path) -> None:
    """The exception being handled, its traceback, as the folder's error.txt: a sweep's line
    points at it."""
    Path(folder).mkdir(parents=True, exist_ok=True)
    (Path(folder) / ERROR).write_text(traceback.format_exc())


def video_path(folder: Path, policy: str) -> Path:
    """Where `python -m ail.evaluate <folder> policy=<policy> video=true` writes its video."""
    return Path(folder) / VIDEOS / f"{policy}.mp4"

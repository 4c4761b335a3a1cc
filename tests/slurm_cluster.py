"""A real one-node SLURM cluster on this machine, for tests of the SLURM launcher.

munged, slurmctld and slurmd run as root in the foreground from one folder holding their
config, key, sockets, state, spool and logs; clients reach this cluster, not any other, through
`env` (SLURM_CONF). The node is this machine by its hostname with two CPUs, in one partition.
Nothing here needs cgroups: processes are tracked by their parents (proctrack/linuxproc), tasks
are not bound (task/none), and nothing is accounted (sacct has no data: submitit then watches
its result files only).

    cluster = SlurmCluster(folder); cluster.start(); ...; cluster.stop()
"""

import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

INSTALL = "make slurm (or: apt-get install slurm-wlm munge)"
PROGRAMS = ("munged", "slurmctld", "slurmd", "sinfo", "sbatch", "squeue", "scontrol", "scancel")
PARTITION = "test"


class ClusterError(RuntimeError):
    """The cluster did not come up: one line on which daemon and what it said last."""


def why_not_here() -> str | None:
    """Why no cluster can start on this machine, with what to do about it; None where one can."""
    if os.geteuid() != 0:
        return "needs root to run munged, slurmctld and slurmd"
    missing = [program for program in PROGRAMS if shutil.which(program) is None]
    if missing:
        return f"needs SLURM and munge ({', '.join(missing)} not found): {INSTALL}"
    return None


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def slurm_conf(folder: Path, host: str) -> str:
    ports = f"SlurmctldPort={free_port()}\nSlurmdPort={free_port()}"
    return f"""\
ClusterName=ailtest
SlurmctldHost={host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
{ports}
AuthType=auth/munge
CredType=cred/munge
# A requeued job may start again only once its last credential expired (default 120 s).
AuthInfo=socket={folder / "munge.socket"},cred_expire=5
StateSaveLocation={folder / "state"}
SlurmdSpoolDir={folder / "spool"}
SlurmctldPidFile={folder / "slurmctld.pid"}
SlurmdPidFile={folder / "slurmd.pid"}
SlurmctldLogFile={folder / "slurmctld.log"}
SlurmdLogFile={folder / "slurmd.log"}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
# Pending jobs (a requeued one among them) are scheduled every second, not every minute.
SchedulerType=sched/builtin
SchedulerParameters=sched_interval=1
ReturnToService=2
KillWait=5
MailProg=/bin/true
# The node is as configured here, whatever this machine has: two CPUs, memory enough for the
# launcher's mem_gb=4 (nothing enforces it: CR_CPU schedules CPUs only).
SlurmdParameters=config_overrides
NodeName={host} NodeAddr=127.0.0.1 CPUs=2 RealMemory=8192 State=UNKNOWN
PartitionName={PARTITION} Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


class SlurmCluster:
    def __init__(self, folder: Path):
        self.folder = folder
        self.env = {**os.environ, "SLURM_CONF": str(folder / "slurm.conf")}
        self.daemons: dict[str, subprocess.Popen] = {}
        self.logs = []

    def start(self, timeout: float = 60) -> None:
        """Start the daemons and wait until the node is idle; ClusterError if it is not."""
        for name in ("state", "spool"):
            (self.folder / name).mkdir(parents=True, exist_ok=True)
        key = self.folder / "munge.key"
        key.write_bytes(os.urandom(128))
        key.chmod(0o600)
        host = socket.gethostname()
        (self.folder / "slurm.conf").write_text(slurm_conf(self.folder, host))
        conf = self.env["SLURM_CONF"]
        self.daemon(
            "munged", "--foreground", "--force", f"--key-file={key}",
            f"--socket={self.folder / 'munge.socket'}", f"--pid-file={self.folder / 'munged.pid'}",
            f"--seed-file={self.folder / 'munged.seed'}",
        )  # fmt: skip
        self.wait_for(lambda: (self.folder / "munge.socket").exists(), "munged", timeout)
        self.daemon("slurmctld", "-D", "-f", conf)
        self.daemon("slurmd", "-D", "-f", conf, "-N", host)
        self.wait_for(lambda: self.node_state() == "idle", "slurmd", timeout)

    def daemon(self, program: str, *args: str) -> None:
        log = open(self.folder / f"{program}.out", "w")
        self.logs.append(log)
        self.daemons[program] = subprocess.Popen(
            [program, *args], stdout=log, stderr=subprocess.STDOUT, env=self.env
        )

    def wait_for(self, ready, program: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not ready():
            exited = [name for name, proc in self.daemons.items() if proc.poll() is not None]
            if exited or time.monotonic() > deadline:
                name = exited[0] if exited else program
                raise ClusterError(f"{name} did not start: {self.last_words(name)}")
            time.sleep(0.2)

    def last_words(self, program: str) -> str:
        """The last error (else the last line) a daemon wrote, for the one line of a skip."""
        lines = []
        for log in (self.folder / f"{program}.out", self.folder / f"{program}.log"):
            if log.exists():
                lines += [line for line in log.read_text().splitlines() if line.strip()]
        errors = [line for line in lines if "error" in line.lower() and "pmix" not in line]
        return (errors or lines or ["no output"])[-1].strip()

    def node_state(self) -> str:
        return self.client("sinfo", "--noheader", "--Node", "--format=%t", check=False).strip()

    def client(self, program: str, *args: str, check: bool = True) -> str:
        """A SLURM command's stdout, run against this cluster; where it fails, CalledProcessError
        (`check`) or ''."""
        result = subprocess.run(
            [program, *args], env=self.env, capture_output=True, text=True, timeout=30
        )
        if check:
            result.check_returncode()
        return result.stdout if result.returncode == 0 else ""

    def stop(self) -> None:
        """Cancel every job (their processes end with them), then stop the daemons."""
        if "slurmctld" in self.daemons:
            self.client("scancel", "--full", "--user=root", check=False)
            deadline = time.monotonic() + 30
            while self.client("squeue", "--noheader", check=False) and time.monotonic() < deadline:
                time.sleep(0.5)
        for proc in reversed(self.daemons.values()):
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.daemons.clear()
        for log in self.logs:
            log.close()
        self.logs.clear()

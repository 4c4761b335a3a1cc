"""What made a result: the project's commit, the libraries' versions and the machine, recorded
in every run's summary.json and wandb config, so a result can be traced and a report can tell
when one cell pools runs of different installs (which reproduce statistically, not bitwise).
"""

import functools
import platform
import subprocess
from importlib import metadata

import torch

from ail import PROJECT_ROOT, mkl

LIBRARIES = ("torch", "torchrl", "tensordict", "gymnasium", "mujoco", "box2d", "numpy")


def cpuinfo_fields(cpuinfo: str = "/proc/cpuinfo") -> dict[str, str]:
    """Each key of /proc/cpuinfo with its first value, the first CPU's (empty where the kernel
    does not say)."""
    fields = {}
    try:
        with open(cpuinfo) as f:
            for line in f:
                key, colon, value = line.partition(":")
                if colon:
                    fields.setdefault(key.strip(), value.strip())
    except OSError:
        return {}
    return fields


def cpu_model() -> str:
    """The CPU's model name, as the kernel reports it ('unknown' where it does not)."""
    return cpuinfo_fields().get("model name") or platform.processor() or "unknown"


# The CPU features that decide what a run's matmuls cost: AVX-512 at all, bf16 arithmetic in
# hardware (AVX512-BF16, AMX), as /proc/cpuinfo names them. Two "AMD EPYC" machines can differ
# threefold in bf16 speed by these alone.
CPU_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")


def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> list[str]:
    """Which of CPU_FLAGS this CPU has (empty where the kernel does not say)."""
    flags = cpuinfo_fields(cpuinfo).get("flags", "").split()
    return [flag for flag in CPU_FLAGS if flag in flags]


def cpu_generation(cpuinfo: str = "/proc/cpuinfo") -> str | None:
    """The x86 CPU's family and model numbers, 'family 23 model 1' (None where the kernel does
    not say): what tells one "AMD EPYC" from another, e.g. Zen 1 (family 23, 128-bit FMA
    units) from Zen 3 (family 25), about threefold apart in fp32 matmul speed."""
    fields = cpuinfo_fields(cpuinfo)
    if "cpu family" not in fields or "model" not in fields:
        return None
    return f"family {fields['cpu family']} model {fields['model']}"


def torch_uses_mkl() -> bool:
    """Whether this torch does its CPU matmuls in MKL (`ail.mkl`)."""
    return torch.backends.mkl.is_available()


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def library_versions() -> dict[str, str | None]:
    """python and each of LIBRARIES, None where one is not installed."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@functools.cache
def provenance() -> dict:
    """The commit (None outside a git checkout) and whether tracked files differed from it,
    the library versions, and the CPU (its model, the CPU_FLAGS it has, its family and model
    numbers, whether MKL's vendor check was bypassed: `ail.mkl`) and GPU."""
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {
        "commit": commit,
        "dirty": None if status is None else bool(status),
        "versions": library_versions(),
        "cpu": cpu_model(),
        "cpu_flags": cpu_flags(),
        "cpu_generation": cpu_generation(),
        "mkl_vendor_check_bypassed": mkl.vendor_check_bypassed(),
        "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }

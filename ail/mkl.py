"""MKL's fp32 matmuls on AMD CPUs.

torch's x86 wheels do their fp32 matmuls in Intel's MKL, which chooses its kernels by the CPU's
vendor as well as its features: on an AMD CPU it runs its AVX2 kernels even where the CPU has
AVX-512. On an AMD EPYC of family 26 (one core) a 5x256x256x256 `bmm` ran at 86.5 GFLOP/s,
against 191.6 with MKL's AVX-512 kernels, and a population of 5's TD3 update (mostly such
matmuls) 1.6x as fast (docs/performance.md). MKL asks its own `mkl_serv_intel_cpu_true` whether
the CPU is Intel's; a one-function library that answers yes, loaded first, leaves MKL to choose
by the CPU's features alone:

    export LD_PRELOAD=$(python -m ail.mkl)

builds that library (with the system's C compiler, once, into ~/.cache/ail/) and prints
LD_PRELOAD with it added (or, where it cannot be built, unchanged, with the reason on stderr);
processes started afterwards from that shell load it, a population's workers too. It changes
which kernels compute a matmul, not what they compute: their rounding differs as between two
CPUs, so every run records whether its process loaded the library
(`provenance.mkl_vendor_check_bypassed`). On an Intel CPU MKL runs those kernels already.
On an AMD CPU without AVX-512 (family 25, Zen 3) the library changes the kernels too (other
bits), for a smaller gain: the bmm peak 1.11x, a population of 5's TD3 update 1.24x and a
whole gail_td3 run on hopper 1.36x (measured with the training jobs paused): `make bench`
measures it and a run advises it on every non-Intel CPU.
"""

import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

SYMBOL = "mkl_serv_intel_cpu_true"
SOURCE = f"int {SYMBOL}(void) {{ return 1; }}\n"
# The file's name says what it was built from and for: a cache shared between machines, or a
# later SOURCE, never reuses another's.
_BUILD = hashlib.sha256(f"{SOURCE}{platform.machine()}".encode()).hexdigest()[:12]
LIBRARY_PREFIX = "libail_mkl_vendor-"
LIBRARY = f"{LIBRARY_PREFIX}{_BUILD}.so"


class BuildError(RuntimeError):
    pass


def cache_dir() -> Path:
    """$XDG_CACHE_HOME/ail (an absolute one: the XDG spec ignores a relative one), else
    ~/.cache/ail."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    return (Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache") / "ail"


def compiler() -> list[str] | None:
    """The C compiler's command ($CC, which may carry arguments, e.g. "ccache gcc"; else cc or
    gcc), None where there is none."""
    command = shlex.split(os.environ.get("CC", "")) or [shutil.which("cc") or "gcc"]
    return command if shutil.which(command[0]) else None


def _works(library: Path) -> bool:
    """Whether `library` loads and answers yes: asked in a process of its own, so this one
    never maps it (`vendor_check_bypassed` reads the maps)."""
    ask = f"import ctypes, sys; sys.exit(ctypes.CDLL(sys.argv[1]).{SYMBOL}() != 1)"
    env = os.environ | {"LD_PRELOAD": ""}
    return subprocess.run([sys.executable, "-c", ask, str(library)], env=env,
                          capture_output=True).returncode == 0  # fmt: skip


def build(cache: Path | None = None) -> Path:
    """The library's absolute path in `cache` (default `cache_dir()`), compiled there unless a
    working one is there already."""
    library = (Path(cache) if cache is not None else cache_dir()).absolute() / LIBRARY
    if any(c.isspace() or c == ":" for c in str(library)):  # LD_PRELOAD's separators
        raise BuildError(f"the library's path {library} holds a space or ':', which LD_PRELOAD "
                         "splits: set XDG_CACHE_HOME to a path without")  # fmt: skip
    if library.exists() and _works(library):
        return library
    command = compiler()
    if command is None:
        raise BuildError(
            f"no C compiler ({os.environ.get('CC') or 'cc or gcc'}) to build {LIBRARY}"
        )
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        source, built = Path(tmp) / "vendor.c", Path(tmp) / LIBRARY
        source.write_text(SOURCE)
        done = subprocess.run(
            [*command, "-shared", "-fPIC", "-O2", "-o", str(built), str(source)],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0 or not _works(built):
            reason = " ".join(done.stderr.split()) or "it does not answer"
            raise BuildError(f"{shlex.join(command)} could not build {LIBRARY}: {reason}")
        built.replace(library)  # atomic: a concurrent build leaves one whole library
    return library


def vendor_check_bypassed(maps: str = "/proc/self/maps") -> bool:
    """Whether this process loaded the library (False where /proc does not say)."""
    try:
        with open(maps) as f:
            names = (line.split("/")[-1].removesuffix(" (deleted)\n").strip() for line in f)
            return any(name.startswith(LIBRARY_PREFIX) for name in names)
    except OSError:
        return False


def vendor_check_applies(fields: dict[str, str], torch_uses_mkl: bool) -> bool:
    """Whether the library changes MKL's kernels on this CPU (`fields`: /proc/cpuinfo's, as
    `ail.provenance.cpuinfo_fields` reads them): a CPU from a vendor other than Intel (AMD,
    Hygon: MKL's dispatch asks for Intel's; measured on AMD's), where torch does its matmuls in
    MKL (`torch.backends.mkl.is_available()`)."""
    vendor = fields.get("vendor_id")
    return torch_uses_mkl and vendor not in (None, "GenuineIntel")


def would_help(fields: dict[str, str], torch_uses_mkl: bool) -> bool:
    """Whether MKL leaves AVX-512 kernels unused on this CPU: such a CPU with AVX-512 (without
    it the library changes the kernels too, for a smaller gain: the module's docstring)."""
    flags = fields.get("flags", "").split()
    return vendor_check_applies(fields, torch_uses_mkl) and "avx512f" in flags


def advice(fields: dict[str, str], torch_uses_mkl: bool) -> str | None:
    """What to do where the library would change MKL's kernels in this process, else None."""
    if not vendor_check_applies(fields, torch_uses_mkl) or vendor_check_bypassed():
        return None
    command = "`export LD_PRELOAD=$(python -m ail.mkl)` before starting lets it use them"
    if would_help(fields, torch_uses_mkl):
        return (
            "MKL runs its AVX2 kernels on this non-Intel CPU with AVX-512, about half the fp32 "
            f"matmul rate of its AVX-512 ones: {command} (docs/performance.md)"
        )
    return (
        "MKL runs other kernels on this non-Intel CPU than on Intel's; its kernels for Intel's "
        f"ran a gail_td3 run 1.36x as fast on an AMD CPU without AVX-512: {command} "
        "(docs/performance.md)"
    )


def without_library(preload: str) -> str:
    """LD_PRELOAD `preload` without any build of the library (ld.so splits it at spaces and
    colons)."""
    kept = preload.replace(":", " ").split()
    return " ".join(p for p in kept if not Path(p).name.startswith(LIBRARY_PREFIX))


def with_library(preload: str, library: Path) -> str:
    """LD_PRELOAD `preload` with `library` first (and no other build of it)."""
    return " ".join([str(library), *without_library(preload).split()])


def main() -> None:
    preload = os.environ.get("LD_PRELOAD", "")
    try:
        print(with_library(preload, build()))
    except (BuildError, OSError, RuntimeError) as err:  # RuntimeError: no home directory
        print(preload)  # `export LD_PRELOAD=$(...)` then leaves it as it was
        sys.exit(f"error: {err}")


if __name__ == "__main__":
    main()

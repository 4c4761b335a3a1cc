"""MKL's fp32 matmuls on AMD CPUs with AVX-512.

torch's x86 wheels do their fp32 matmuls in Intel's MKL, which chooses its kernels by the CPU's
vendor as well as its features: on an AMD CPU it runs its AVX2 kernels even where the CPU has
AVX-512. On an AMD EPYC of family 26 (`make bench`, one core) a 256x256x256 sgemm ran at about
75 GFLOP/s so, against 167 with MKL's AVX-512 kernels, and a population's TD3 update (mostly
such matmuls) about 1.5x as fast. MKL asks its own `mkl_serv_intel_cpu_true` whether the CPU is
Intel's; a one-function library that answers yes, loaded first, leaves MKL to choose by the
CPU's features alone:

    export LD_PRELOAD=$(python -m ail.mkl)

builds that library (with the system's C compiler, once, into ~/.cache/ail/) and prints its
path; processes started afterwards from that shell load it (a population's workers too). It
changes which kernels compute a matmul, not what they compute: a kernel's rounding differs as
between two CPUs, so a run's `provenance` records whether the library was loaded
(`vendor_check_bypassed`). Where MKL would choose the same kernels anyway (an Intel CPU, an AMD
CPU without AVX-512) it changes nothing.
"""

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

LIBRARY = "libail_mkl_vendor.so"
SOURCE = "int mkl_serv_intel_cpu_true(void) { return 1; }\n"
CACHE = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ail"


class BuildError(RuntimeError):
    pass


def build(cache: Path = CACHE) -> Path:
    """The library's path, compiled into `cache` unless it is there already."""
    library = Path(cache) / LIBRARY
    if library.exists():
        return library
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None or shutil.which(compiler) is None:
        raise BuildError(f"no C compiler ({compiler or 'cc, gcc or $CC'}) to build {LIBRARY}")
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        source, built = Path(tmp) / "vendor.c", Path(tmp) / LIBRARY
        source.write_text(SOURCE)
        done = subprocess.run(
            [compiler, "-shared", "-fPIC", "-O2", "-o", str(built), str(source)],
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            raise BuildError(f"{compiler} could not build {LIBRARY}: {done.stderr.strip()}")
        built.replace(library)  # atomic: a concurrent build leaves one whole library
    return library


def vendor_check_bypassed(maps: str = "/proc/self/maps") -> bool:
    """Whether this process loaded the library (False where /proc does not say)."""
    try:
        with open(maps) as f:
            return any(line.rstrip().endswith("/" + LIBRARY) for line in f)
    except OSError:
        return False


def would_help(fields: dict[str, str]) -> bool:
    """Whether MKL leaves AVX-512 kernels unused on this CPU (`fields`: /proc/cpuinfo's, as
    `ail.provenance.cpuinfo_fields` reads them): an AMD CPU with AVX-512."""
    flags = fields.get("flags", "").split()
    return fields.get("vendor_id") == "AuthenticAMD" and "avx512f" in flags


def advice(fields: dict[str, str]) -> str | None:
    """What to do where MKL leaves AVX-512 kernels unused in this process, else None."""
    if not would_help(fields) or vendor_check_bypassed():
        return None
    return (
        "MKL runs its AVX2 kernels on this AMD CPU with AVX-512, about half the fp32 matmul "
        "rate of its AVX-512 ones: `export LD_PRELOAD=$(python -m ail.mkl)` before starting "
        "lets it use them (docs/performance.md)"
    )


def main() -> None:
    try:
        print(build())
    except (BuildError, OSError) as err:
        sys.exit(f"error: {err}")


if __name__ == "__main__":
    main()

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ail import mkl
from ail.bench.suite import mkl_vendor_lines
from ail.provenance import cpuinfo_fields, torch_uses_mkl

AMD_AVX512 = {"vendor_id": "AuthenticAMD", "flags": "fpu avx2 avx512f avx512_bf16"}
HERE_IT_CHANGES_KERNELS = mkl.vendor_check_applies(cpuinfo_fields(), torch_uses_mkl())
needs_compiler = pytest.mark.skipif(mkl.compiler() is None, reason="no C compiler")
needs_proc = pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="no /proc")


def run_python(code: str, preload: str = "", **env) -> subprocess.CompletedProcess:
    env = os.environ | {"LD_PRELOAD": preload} | env
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done


def last_line(done: subprocess.CompletedProcess) -> str:
    return done.stdout.splitlines()[-1]


def test_only_a_non_intel_cpu_with_avx512_and_a_torch_on_mkl_has_kernels_left_unused():
    assert mkl.would_help(AMD_AVX512, torch_uses_mkl=True)
    assert not mkl.would_help(AMD_AVX512, torch_uses_mkl=False)  # a torch built without MKL
    assert not mkl.would_help({**AMD_AVX512, "flags": "fpu avx2"}, True)  # AVX2 is its best
    assert not mkl.would_help({**AMD_AVX512, "vendor_id": "GenuineIntel"}, True)  # used there
    assert mkl.would_help({**AMD_AVX512, "vendor_id": "HygonGenuine"}, True)  # not Intel either
    assert not mkl.would_help({}, True)  # the kernel does not say


def test_the_library_changes_the_kernels_on_any_non_intel_cpu_with_a_torch_on_mkl():
    avx2 = {**AMD_AVX512, "flags": "fpu avx2"}
    assert mkl.vendor_check_applies(avx2, True) and mkl.vendor_check_applies(AMD_AVX512, True)
    assert not mkl.vendor_check_applies(avx2, torch_uses_mkl=False)
    assert not mkl.vendor_check_applies({**avx2, "vendor_id": "GenuineIntel"}, True)
    assert not mkl.vendor_check_applies({}, True)


def test_the_advice_names_the_command_only_where_the_library_would_change_the_kernels(
    monkeypatch,
):
    monkeypatch.setattr(mkl, "vendor_check_bypassed", lambda: False)
    avx2 = {**AMD_AVX512, "flags": "fpu avx2"}
    for fields in (AMD_AVX512, avx2):
        assert "export LD_PRELOAD=$(python -m ail.mkl)" in mkl.advice(fields, True)
    assert "AVX-512" in mkl.advice(AMD_AVX512, True)
    assert "without AVX-512" in mkl.advice(avx2, True)
    assert mkl.advice({**AMD_AVX512, "vendor_id": "GenuineIntel"}, True) is None
    assert mkl.advice(avx2, torch_uses_mkl=False) is None
    monkeypatch.setattr(mkl, "vendor_check_bypassed", lambda: True)  # already loaded
    assert mkl.advice(AMD_AVX512, True) is None and mkl.advice(avx2, True) is None


@needs_compiler
def test_the_library_is_built_once_and_rebuilt_where_the_cached_one_does_not_work(tmp_path):
    library = mkl.build(tmp_path)
    assert library == tmp_path.absolute() / mkl.LIBRARY
    built = library.stat().st_mtime_ns
    assert mkl.build(tmp_path) == library and library.stat().st_mtime_ns == built
    library.write_bytes(b"truncated")  # a build killed midway, another machine's
    assert mkl.build(tmp_path) == library and library.stat().st_size > len(b"truncated")
    assert run_python("print(1)", str(library)).stderr == ""  # ld.so loads it: no complaint


@needs_compiler
def test_a_compiler_command_may_carry_arguments(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", f"{mkl.compiler()[0]} -O0")
    assert mkl.build(tmp_path).exists()


def test_a_path_that_ld_preload_would_split_fails_in_one_line(tmp_path):
    with pytest.raises(mkl.BuildError, match="holds a space or ':'"):
        mkl.build(tmp_path / "my cache")


@needs_compiler
@needs_proc
def test_mkl_asks_the_library_and_the_process_records_that_it_loaded_it(tmp_path):
    library = mkl.build(tmp_path)
    probe = (
        "import torch; torch.mm(torch.ones(64, 64), torch.ones(64, 64)); "
        "from ail.provenance import provenance; print(provenance()['mkl_vendor_check_bypassed'])"
    )
    loaded = run_python(probe, str(library), LD_DEBUG="bindings")
    assert last_line(loaded) == "True"
    # the dynamic linker bound MKL's vendor check (inside libtorch_cpu) to the library's answer
    bound = [line for line in loaded.stderr.splitlines() if f"symbol `{mkl.SYMBOL}'" in line]
    assert any("libtorch_cpu" in line and mkl.LIBRARY in line for line in bound), bound[:3]
    assert last_line(run_python(probe)) == "False"


def test_a_library_mapped_and_then_replaced_on_disk_still_counts_as_loaded(tmp_path):
    maps = tmp_path / "maps"
    line = f"7f00-7f01 r-xp 00000000 00:2a 12 /root/.cache/ail/{mkl.LIBRARY} (deleted)\n"
    maps.write_text("7e00-7e01 r--p 00000000 00:2a 11 /usr/lib/libc.so.6\n" + line)
    assert mkl.vendor_check_bypassed(str(maps))
    maps.write_text("7e00-7e01 r--p 00000000 00:2a 11 /usr/lib/libc.so.6\n")
    assert not mkl.vendor_check_bypassed(str(maps))
    assert not mkl.vendor_check_bypassed(str(tmp_path / "absent"))


@needs_compiler
def test_the_bypassed_kernels_compute_the_same_matmuls_with_another_rounding(tmp_path):
    """Within fp32's rounding of the exact product; where MKL's kernels change (an AMD
    or Hygon one, with AVX-512 or without), not bit for bit the same."""
    library = mkl.build(tmp_path)
    code = (
        "import hashlib, torch; g = torch.Generator().manual_seed(0); "
        "a, b = torch.randn(5, 256, 300, generator=g), torch.randn(5, 300, 200, generator=g); "
        "c = torch.randn(5, 1, 200, generator=g); exact = c.double() + a.double() @ b.double(); "
        "out = torch.baddbmm(c, a, b); "
        "one = a[0] @ b[0] + c[0]; "
        "err = max((out - exact).abs().max().item(), (one - exact[0]).abs().max().item()); "
        "print(err / exact.abs().max().item(), hashlib.sha256(out.numpy().tobytes()).hexdigest())"
    )  # fmt: skip
    plain, bypassed = (last_line(run_python(code, p)).split() for p in ("", str(library)))
    assert float(plain[0]) < 1e-5 and float(bypassed[0]) < 1e-5
    if HERE_IT_CHANGES_KERNELS:
        assert plain[1] != bypassed[1], "the same bits: MKL ran the same kernels"


@needs_compiler
def test_the_command_prints_ld_preload_with_the_library_first(tmp_path):
    env = os.environ | {"XDG_CACHE_HOME": str(tmp_path), "LD_PRELOAD": "libm.so.6"}
    done = subprocess.run(
        [sys.executable, "-m", "ail.mkl"], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [str(tmp_path / "ail" / mkl.LIBRARY), "libm.so.6"]
    # again, with the library already there: once
    env["LD_PRELOAD"] = done.stdout.strip()
    again = subprocess.run(
        [sys.executable, "-m", "ail.mkl"], env=env, capture_output=True, text=True
    )
    assert again.stdout == done.stdout


def test_a_missing_compiler_fails_in_one_line_and_leaves_ld_preload_as_it_was(tmp_path):
    env = os.environ | {
        "CC": str(tmp_path / "no-such-cc"), "XDG_CACHE_HOME": str(tmp_path), "LD_PRELOAD": "",
    }  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-m", "ail.mkl"], env=env, capture_output=True, text=True
    )
    assert done.returncode == 1 and done.stdout.strip() == ""  # export LD_PRELOAD= keeps ""
    assert done.stderr.strip().splitlines() == [
        f"error: no C compiler ({tmp_path / 'no-such-cc'}) to build {mkl.LIBRARY}"
    ]


def test_ld_preload_gains_the_library_once_and_keeps_the_others():
    library = Path("/cache/ail") / mkl.LIBRARY
    old = f"/old/{mkl.LIBRARY_PREFIX}0123456789ab.so"  # another build's
    assert mkl.with_library(f"libjemalloc.so:{old} libm.so.6", library) == (
        f"{library} libjemalloc.so libm.so.6"
    )
    assert mkl.without_library(f"{library}:libm.so.6") == "libm.so.6"


def test_the_bench_reports_the_gain_only_where_it_was_measured():
    assert mkl_vendor_lines(None) == []  # an Intel CPU, or a torch without MKL
    gain = {
        "fp32_bmm_peak_gflops": {"plain": 80.0, "bypassed": 170.0},
        "bmm_peak_speedup": 2.125,
        "td3_population_speedup": 1.5,
        "avx512": True,
    }
    (line,) = mkl_vendor_lines(gain)
    assert "170.0 against 80.0 GFLOP/s (2.12x)" in line and "TD3 update 1.50x" in line
    assert line.startswith("MKL's AVX-512 kernels on this non-Intel CPU")
    (line,) = mkl_vendor_lines({**gain, "avx512": False})
    assert line.startswith("MKL's kernels for Intel's CPUs on this non-Intel CPU")
    (line,) = mkl_vendor_lines({"error": "no C compiler (cc) to build it"})
    assert line.endswith("not measured: no C compiler (cc) to build it")


@pytest.mark.parametrize("bypassed", [False, True])
def test_a_run_on_such_a_cpu_says_how_to_use_the_kernels_until_they_are(
    small_run, monkeypatch, caplog, bypassed
):
    from ail import train

    monkeypatch.setattr(train, "cpuinfo_fields", lambda: AMD_AVX512)
    monkeypatch.setattr(train, "torch_uses_mkl", lambda: True)
    monkeypatch.setattr(mkl, "vendor_check_bypassed", lambda: bypassed)
    with caplog.at_level("WARNING", logger="ail.train"):
        train.train(small_run("total_steps=256", "rl.rollout_steps=256", "eval.interval=256"))
    said = [r.getMessage() for r in caplog.records if "python -m ail.mkl" in r.getMessage()]
    assert len(said) == (0 if bypassed else 1)

import os
import shutil
import subprocess
import sys

import pytest

from ail import mkl
from ail.bench.suite import mkl_vendor_lines

AMD_AVX512 = {"vendor_id": "AuthenticAMD", "flags": "fpu avx2 avx512f avx512_bf16"}
needs_compiler = pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler"
)


def run_python(code: str, preload: str = "") -> str:
    env = os.environ | {"LD_PRELOAD": preload}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()[-1]


def test_only_an_amd_cpu_with_avx512_has_kernels_mkl_leaves_unused():
    assert mkl.would_help(AMD_AVX512)
    assert not mkl.would_help({**AMD_AVX512, "flags": "fpu avx2"})  # Zen 1-3: AVX2 is its best
    assert not mkl.would_help({**AMD_AVX512, "vendor_id": "GenuineIntel"})  # MKL uses AVX-512
    assert not mkl.would_help({})  # the kernel does not say


def test_the_advice_names_the_command_only_where_the_library_would_change_the_kernels(
    monkeypatch,
):
    monkeypatch.setattr(mkl, "vendor_check_bypassed", lambda: False)
    assert "export LD_PRELOAD=$(python -m ail.mkl)" in mkl.advice(AMD_AVX512)
    assert mkl.advice({**AMD_AVX512, "vendor_id": "GenuineIntel"}) is None
    monkeypatch.setattr(mkl, "vendor_check_bypassed", lambda: True)  # already loaded
    assert mkl.advice(AMD_AVX512) is None


@needs_compiler
def test_a_process_started_with_the_library_records_it_and_one_without_does_not(tmp_path):
    library = mkl.build(tmp_path)
    assert library == tmp_path / mkl.LIBRARY and library.exists()
    assert mkl.build(tmp_path) == library  # built once
    probe = "from ail.provenance import provenance as p; print(p()['mkl_vendor_check_bypassed'])"
    assert run_python(probe, str(library)) == "True"
    assert run_python(probe) == "False"


@needs_compiler
def test_the_bypassed_kernels_compute_the_same_matmuls(tmp_path):
    """Another kernel rounds differently, within fp32's precision of the exact product."""
    library = mkl.build(tmp_path)
    code = (
        "import torch; g = torch.Generator().manual_seed(0); "
        "a, b = torch.randn(5, 256, 300, generator=g), torch.randn(5, 300, 200, generator=g); "
        "c = torch.randn(5, 1, 200, generator=g); exact = (c.double() + a.double() @ b.double()); "
        "err = max((torch.bmm(a, b) + c - exact).abs().max().item(), "
        "(torch.baddbmm(c, a, b) - exact).abs().max().item(), "
        "(a[0] @ b[0] - exact[0] + c[0]).abs().max().item()); "
        "print(err / exact.abs().max().item())"
    )
    for preload in (str(library), ""):
        assert float(run_python(code, preload)) < 1e-5


def test_a_missing_compiler_fails_in_one_line(tmp_path):
    env = os.environ | {"CC": str(tmp_path / "no-such-cc"), "XDG_CACHE_HOME": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-m", "ail.mkl"], env=env, capture_output=True, text=True
    )
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.strip().splitlines() == [
        f"error: no C compiler ({tmp_path / 'no-such-cc'}) to build {mkl.LIBRARY}"
    ]


def test_the_bench_reports_the_gain_only_where_it_was_measured():
    assert mkl_vendor_lines(None) == []  # not an AMD CPU with AVX-512
    gain = {
        "fp32_bmm_peak_gflops": {"plain": 80.0, "bypassed": 170.0},
        "bmm_peak_speedup": 2.125,
        "td3_population_speedup": 1.5,
    }
    (line,) = mkl_vendor_lines(gain)
    assert "170.0 against 80.0 GFLOP/s (2.12x)" in line and "TD3 update 1.50x" in line
    (line,) = mkl_vendor_lines({"error": "no C compiler (cc) to build it"})
    assert line.endswith("not measured: no C compiler (cc) to build it")


@pytest.mark.parametrize("bypassed", [False, True])
def test_a_run_on_such_a_cpu_says_how_to_use_the_kernels_until_they_are(
    small_run, monkeypatch, caplog, bypassed
):
    from ail import train

    monkeypatch.setattr(train, "cpuinfo_fields", lambda: AMD_AVX512)
    monkeypatch.setattr(mkl, "vendor_check_bypassed", lambda: bypassed)
    with caplog.at_level("WARNING", logger="ail.train"):
        train.train(small_run("total_steps=256", "rl.rollout_steps=256", "eval.interval=256"))
    said = [r.getMessage() for r in caplog.records if "python -m ail.mkl" in r.getMessage()]
    assert len(said) == (0 if bypassed else 1)

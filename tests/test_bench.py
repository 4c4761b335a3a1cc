import json

import pytest

from ail import mkl
from ail.bench.suite import ALGOS, SIZES, main, torchrl_comparison
from ail.provenance import cpuinfo_fields, torch_uses_mkl


@pytest.mark.slow  # a minute and a half of every part of the bench: CI runs it (`make test-bench`)
def test_quick_bench_writes_well_formed_json(tmp_path):
    out = tmp_path / "bench.json"
    main(["--quick", "--out", str(out)])
    result = json.loads(out.read_text())
    assert result["raw_env_steps_per_s"] > 0 and result["torch_td3_updates_per_s"] > 0
    assert set(result["algorithms"]) == set(ALGOS)
    stacking = result["td3_stacking"]
    assert stacking["members"] == 5 and stacking["single_fp32_updates_per_s"] > 0
    assert stacking["fp32_per_member_speedup"] > 0 and stacking["bf16_per_member_speedup"] > 0
    precision = result["td3_update_precision"]
    assert precision["bf16_speedup"] == pytest.approx(
        precision["bf16_updates_per_s"] / precision["fp32_updates_per_s"]
    )
    for algo, entry in result["algorithms"].items():
        if algo.endswith("td3"):  # one update per env step: against the bare PyTorch update
            baseline = result["torch_td3_updates_per_s"]
            assert entry["ratio_to_torch_td3"] == pytest.approx(entry["steps_per_s"] / baseline)
        else:
            baseline = result["raw_env_steps_per_s"]
            assert entry["ratio_to_raw"] == pytest.approx(entry["steps_per_s"] / baseline)
        assert abs(sum(entry["phases"].values()) - 1.0) < 0.02, entry["phases"]
    parallel = result["parallel_gail_ppo"]
    assert parallel["speedup"] == pytest.approx(
        parallel["two_jobs_steps_per_s"] / parallel["one_job_steps_per_s"]
    )
    assert parallel["raw_env_speedup"] > 0
    assert result["gail_td3_ant_memory"]["projected_full_buffer_mb"] > 0
    assert set(result["torchrl"]) == {"collector", "ppo_minibatch_update", "td3_update"}
    for algo in ("gail_ppo", "wgail_td3"):
        population = result["population"][algo]
        assert population["five"]["members"] == 5 and population["single"]["members"] == 1
        assert population["per_member_speedup"] == pytest.approx(
            population["five"]["member_steps_per_s"] / population["single"]["member_steps_per_s"]
        )
        five = population["five"]
        # a ratio of two timings: its value is the bench's to report, not a test's to bound
        assert five["wall_over_physics"] == pytest.approx(five["wall_s"] / five["physics_s"], 0.01)
    td3 = result["population"]["wgail_td3"]
    assert td3["five"]["precision"] == "fp32"
    assert td3["two"]["members"] == 2 and "two" not in result["population"]["gail_ppo"]
    assert td3["per_member_speedup_two"] == pytest.approx(
        td3["two"]["member_steps_per_s"] / td3["single"]["member_steps_per_s"]
    )
    # the whole-run bf16 population only where bf16 is arithmetic, not emulation
    assert ("five_bf16" in td3) == result["cpu"]["native_bf16"] == precision["native_bf16"]
    hours = result["projected_hours"]
    assert hours["table1"] >= hours["table1_simulator_alone"] > 0
    peaks = stacking["bmm_peak_gflops"]
    gflop = stacking["gflop_per_member_update"]
    assert stacking["fp32_fraction_of_bmm_peak"] == pytest.approx(
        stacking["single_fp32_updates_per_s"] * gflop / peaks["fp32"]
    )
    bf16_rate = stacking["bf16_per_member_speedup"] * stacking["single_fp32_updates_per_s"]
    if precision["native_bf16"]:
        assert stacking["bf16_fraction_of_bmm_peak"] == pytest.approx(
            bf16_rate * gflop / peaks["bf16"]
        )
    else:  # a fraction of an emulated peak says nothing
        assert stacking["bf16_fraction_of_bmm_peak"] is None
    assert stacking["fp32_population_fraction_of_bmm_peak"] > 0
    assert set(result["td3_profile"]) == {"fp32_1", "bf16_1", "fp32_5", "bf16_5"}
    for profiled in result["td3_profile"].values():
        assert sum(profiled["shares"].values()) == pytest.approx(1, abs=1e-3)
        assert profiled["shares"]["matmul"] > 0, "the update's matmuls are in the profile"
    assert set(result["discriminator_profile"]) == {"1", "5"}
    for members in result["discriminator_profile"].values():
        for part in ("update", "relabel"):
            shares = members[part]["shares"]
            assert sum(shares.values()) == pytest.approx(1, abs=1e-3)
            assert shares["matmul"] > 0 and shares["activations"] > 0, (part, shares)
        assert members["update"]["shares"]["optimizer"] > 0
        assert members["relabel"]["shares"]["optimizer"] == 0  # no gradient step in relabelling
    vendor = result["mkl_vendor"]  # measured only where the library changes MKL's kernels
    assert (vendor is None) == (not mkl.vendor_check_applies(cpuinfo_fields(), torch_uses_mkl()))
    if vendor is not None and "error" not in vendor:
        peaks = vendor["fp32_bmm_peak_gflops"]
        assert vendor["bmm_peak_speedup"] == pytest.approx(peaks["bypassed"] / peaks["plain"])
        assert vendor["avx512"] == mkl.would_help(cpuinfo_fields(), torch_uses_mkl())
    assert result["cpu"]["mkl_vendor_check_bypassed"] == mkl.vendor_check_bypassed()
    headline = result["headline"]
    assert sum(headline["populations"]) == 5 and len(headline["populations"]) <= headline["cores"]
    assert headline["projected_hours"] == pytest.approx(
        headline["measured_wall_s"] * 1_000_000 / headline["measured_steps_per_member"] / 3600,
        rel=0.01,
    )


def test_the_td3_flop_count_is_what_the_update_computes():
    """ail.bench.td3.update_gflop against torch's own count of two updates' matmuls (one with
    the actor step), on the stacked networks of a population of 2."""
    from torch.utils.flop_counter import FlopCounterMode

    from ail.bench.suite import env_spaces, random_td3
    from ail.bench.td3 import update_gflop

    td3 = random_td3(2)
    td3.updates_owed = 2
    with FlopCounterMode(display=False) as counter:
        td3.update(lambda sample: sample["next", "reward"], 2)
    obs_dim, space = env_spaces()
    expected = 2 * 2 * update_gflop(obs_dim, space.shape[0], [256, 256], td3.cfg.batch_size)
    assert counter.get_total_flops() / 1e9 == pytest.approx(expected, rel=1e-3)


def test_torchrl_comparison_measures_both_sides_of_each_path():
    """The project's collector and updates against TorchRL's, at the smallest sizes."""
    sizes = {**SIZES[True], "collect": 8, "ppo_rollout": 128, "loss_td3_updates": 2}
    result = torchrl_comparison(sizes, raw=1e4, td3_bare=1e3)
    for name, unit in (("collector", "steps"), ("ppo_minibatch_update", "updates"),
                       ("td3_update", "updates")):  # fmt: skip
        ours, theirs = result[name][f"ail_{unit}_per_s"], result[name][f"torchrl_{unit}_per_s"]
        assert ours > 0 and theirs > 0
        assert result[name]["ail_over_torchrl"] == pytest.approx(ours / theirs)
    for side in ("ail", "torchrl"):
        rate = result["collector"][f"{side}_steps_per_s"]
        beyond = result["collector"][f"{side}_ms_per_step_beyond_raw_env"]
        assert beyond == pytest.approx(1000 / rate - 1000 / 1e4)
    td3 = result["td3_update"]
    assert td3["torchrl_ratio_to_torch_td3"] == pytest.approx(td3["torchrl_updates_per_s"] / 1e3)

import json

import pytest

from ail.bench import ALGOS, SIZES, main, torchrl_comparison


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
        ratio = "ratio_to_torch_td3" if algo.endswith("td3") else "ratio_to_raw"
        assert entry[ratio] > 0 and entry["steps_per_s"] > 0
        assert abs(sum(entry["phases"].values()) - 1.0) < 0.02, entry["phases"]
    assert result["parallel_gail_ppo"]["speedup"] > 0
    assert result["parallel_gail_ppo"]["raw_env_speedup"] > 0
    assert result["gail_td3_ant_memory"]["projected_full_buffer_mb"] > 0
    assert set(result["torchrl"]) == {"collector", "ppo_minibatch_update", "td3_update"}
    for algo in ("gail_ppo", "gail_td3"):
        population = result["population"][algo]
        assert population["five"]["members"] == 5 and population["single"]["members"] == 1
        assert population["per_member_speedup"] == pytest.approx(
            population["five"]["member_steps_per_s"] / population["single"]["member_steps_per_s"]
        )
        assert population["five"]["wall_over_physics"] > 1, "nothing runs faster than physics"
    td3 = result["population"]["gail_td3"]
    assert td3["five_bf16"]["precision"] == "bf16" and td3["five"]["precision"] == "fp32"
    assert td3["per_member_speedup_bf16"] == pytest.approx(
        td3["five_bf16"]["member_steps_per_s"] / td3["single"]["member_steps_per_s"]
    )
    hours = result["projected_hours"]
    assert hours["table1"] >= hours["table1_simulator_alone"] > 0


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
    assert result["td3_update"]["torchrl_ratio_to_torch_td3"] > 0

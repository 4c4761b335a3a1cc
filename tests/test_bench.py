import json

from ail.bench import ALGOS, main


def test_quick_bench_writes_well_formed_json(tmp_path):
    out = tmp_path / "bench.json"
    main(["--quick", "--out", str(out)])
    result = json.loads(out.read_text())
    assert result["raw_env_steps_per_s"] > 0 and result["torch_td3_updates_per_s"] > 0
    assert set(result["algorithms"]) == set(ALGOS)
    for algo, entry in result["algorithms"].items():
        ratio = "ratio_to_torch_td3" if algo.endswith("td3") else "ratio_to_raw"
        assert entry[ratio] > 0 and entry["steps_per_s"] > 0
        assert abs(sum(entry["phases"].values()) - 1.0) < 0.02, entry["phases"]
    assert result["parallel_gail_ppo"]["speedup"] > 0
    assert result["parallel_gail_ppo"]["raw_env_speedup"] > 0
    assert result["gail_td3_ant_memory"]["projected_full_buffer_mb"] > 0

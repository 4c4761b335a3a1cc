"""Throughput benchmark (`make bench`): every figure is a ratio to a baseline measured in the
same process, because the machines are noisy.

    python -m ail.bench [--quick] [--out bench.json]

On Hopper-v5 with one torch thread it measures the raw environment step rate (the ceiling),
a bare PyTorch TD3 update loop at the paper's sizes (the compute bound), end-to-end training of
the four algorithms with a breakdown of wall time by phase, two gail_ppo jobs in parallel
against one (beside the same for raw stepping: the machine's own scaling), and the memory a
1M-transition TD3 replay buffer on Ant takes.

Other tenants slow a shared machine in bursts, so the short measurements (raw steps, the PPO
runs, the parallel pair) are repeated, alternating, and each keeps its best rate: the one least
disturbed, as `timeit` keeps its fastest loop.
"""

import argparse
import copy
import csv
import json
import multiprocessing as mp
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import torch
from torch import nn
from torchrl import timeit

from ail import EXPERTS_DIR, PROJECT_ROOT

ENV_ID = "Hopper-v5"
ALGOS = ("gail_ppo", "wgail_ppo", "gail_td3", "wgail_td3")
# Full-size and --quick budgets.
SIZES = {
    False: {"raw": 10_000, "td3_updates": 1_000, "ppo_steps": 8192, "td3_start": 1000,
            "td3_steps": 3000, "ant_steps": 1000, "repeats": 2, "extra": []},
    True: {"raw": 500, "td3_updates": 20, "ppo_steps": 768, "td3_start": 128, "td3_steps": 384,
           "ant_steps": 200, "repeats": 1, "extra": ["eval.interval=256", "eval.episodes=1"]},
}  # fmt: skip


def raw_env_steps_per_s(steps: int) -> float:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def torch_td3_updates_per_s(updates: int, obs_dim: int = 11, act_dim: int = 3) -> float:
    """The TD3 update written directly in PyTorch: twin critics, delayed actor and targets."""

    def mlp(i, o):
        return nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(),
                             nn.Linear(256, o))  # fmt: skip

    actor, q1, q2 = mlp(obs_dim, act_dim), mlp(obs_dim + act_dim, 1), mlp(obs_dim + act_dim, 1)
    targets = [copy.deepcopy(n) for n in (actor, q1, q2)]
    actor_opt = torch.optim.Adam(actor.parameters(), 3e-4)
    critic_opt = torch.optim.Adam([*q1.parameters(), *q2.parameters()], 3e-4)
    n = 100_000
    obs, act = torch.randn(n, obs_dim), torch.rand(n, act_dim) * 2 - 1
    rew, next_obs, done = torch.randn(n, 1), torch.randn(n, obs_dim), torch.zeros(n, 1)
    start = time.perf_counter()
    for i in range(updates):
        idx = torch.randint(n, (256,))
        o, a, r, o2, d = obs[idx], act[idx], rew[idx], next_obs[idx], done[idx]
        with torch.no_grad():
            noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
            a2 = (torch.tanh(targets[0](o2)) + noise).clamp(-1, 1)
            x2 = torch.cat([o2, a2], 1)
            y = r + 0.99 * (1 - d) * torch.min(targets[1](x2), targets[2](x2))
        x = torch.cat([o, a], 1)
        critic_loss = (q1(x) - y).square().mean() + (q2(x) - y).square().mean()
        critic_opt.zero_grad()
        critic_loss.backward()
        critic_opt.step()
        if i % 2 == 0:
            actor_loss = -q1(torch.cat([o, torch.tanh(actor(o))], 1)).mean()
            actor_opt.zero_grad()
            actor_loss.backward()
            actor_opt.step()
            with torch.no_grad():
                for net, target in zip((actor, q1, q2), targets, strict=True):
                    for p, tp in zip(net.parameters(), target.parameters(), strict=True):
                        tp.lerp_(p, 0.005)
    return updates / (time.perf_counter() - start)


def expert_root(tmp: Path) -> Path:
    """The shipped hopper demonstrations, or synthetic ones (speed does not depend on them)."""
    if (EXPERTS_DIR / "hopper" / "metadata.json").exists():
        return EXPERTS_DIR
    import numpy as np

    from ail import demonstrations

    rng = np.random.default_rng(0)
    n = 20 * 50
    arrays = {
        "observations": rng.normal(size=(n, 11)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, 3)).astype(np.float32),
        "next_observations": rng.normal(size=(n, 11)).astype(np.float32),
        "rewards": np.ones(n, np.float32),
        "terminated": np.zeros(n, bool),
        "truncated": np.zeros(n, bool),
        "episode_lengths": np.full(20, 50, np.int64),
    }
    meta = {"env_id": ENV_ID, "obs_dim": 11, "action_dim": 3, "expert_return_mean": 1.0,
            "random_return_mean": 0.0}  # fmt: skip
    demonstrations.save(tmp / "hopper", arrays, meta)
    return tmp


def training_rate(algo: str, sizes: dict, root: Path, out_dir: Path) -> dict:
    """Env steps/s of one run between its first and last evaluation (past TD3's random
    start), with the share of wall time each phase took over the whole run."""
    from hydra import compose, initialize_config_dir

    from ail import CONF_DIR
    from ail.config import register_configs
    from ail.train import train

    td3 = algo.endswith("td3")
    overrides = [
        f"algo={algo}",
        "env=hopper",
        f"demonstrations.root={root}",
        f"total_steps={sizes['td3_start'] + sizes['td3_steps'] if td3 else sizes['ppo_steps']}",
        "logger.log_every=100000000",
        # Steady state: Kostrikov's warm-up (100 discriminator epochs for the first 10 updates)
        # is 2% of a 1M-step PPO run but would dominate a few-iteration measurement.
        "discriminator.warmup_updates=0",
    ]
    if td3:
        overrides.append(f"rl.start_steps={sizes['td3_start']}")
    elif sizes["extra"]:
        overrides += ["rl.rollout_steps=256", "rl.minibatches=4"]
    overrides += sizes["extra"]
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=overrides)
    cfg.output_dir = str(out_dir)

    timeit.erase()
    from ail import train as train_module

    original_build = train_module.build
    built = []  # the run's parts, for the collector's policy timer

    def build_and_keep(cfg, device):
        built.append(original_build(cfg, device))
        return built[-1]

    train_module.build = build_and_keep
    wall = time.perf_counter()
    try:
        train(cfg)
    finally:
        train_module.build = original_build
    wall = time.perf_counter() - wall
    policy_seconds = built[0].collector.policy_seconds

    with open(out_dir / "metrics.csv") as f:
        rows = [r for r in csv.DictReader(f)]
    start_step = sizes["td3_start"] if td3 else 0
    measured = [r for r in rows if int(r["step"]) > start_step]
    first, last = measured[0], measured[-1]
    steps_per_s = (int(last["step"]) - int(first["step"])) / (
        float(last["time"]) - float(first["time"])
    )
    totals = timeit.todict(percall=False)
    in_update = totals.get("relabel_in_update", 0.0)
    seconds = {
        "env_stepping": totals.get("collect", 0.0) - policy_seconds,
        "policy_inference": policy_seconds,
        "discriminator_update": totals.get("discriminator", 0.0),
        "reward_relabelling": totals.get("relabel", 0.0) + in_update,
        "rl_update": totals.get("rl_update", 0.0) - in_update,
        "evaluation": totals.get("evaluation", 0.0),
        "logging": totals.get("logging", 0.0),
    }
    seconds["other"] = max(wall - sum(seconds.values()), 0.0)
    return {
        "steps_per_s": steps_per_s,
        "phases": {k: round(v / wall, 4) for k, v in seconds.items()},
    }


def _parallel_worker(args):
    what, sizes, root, out_dir, queue = args
    torch.set_num_threads(1)
    if what == "raw":
        queue.put(raw_env_steps_per_s(sizes["raw"]))
    else:
        queue.put(training_rate(what, sizes, Path(root), Path(out_dir))["steps_per_s"])


def parallel_rate(what: str, jobs: int, sizes: dict, root: Path, tmp: Path) -> float:
    """Summed steps/s of `jobs` processes at once, each a training run of algorithm `what`
    or ("raw") random-action stepping."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [
        ctx.Process(
            target=_parallel_worker,
            args=((what, sizes, str(root), str(tmp / f"{what}{jobs}_{i}"), queue),),
        )
        for i in range(jobs)
    ]
    for p in procs:
        p.start()
    rates = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def td3_replay_memory_ant(sizes: dict, tmp: Path) -> dict:
    """Peak RSS of a TD3 run on Ant with a 1M replay buffer, and that RSS projected to a full
    buffer (the storage is filled lazily: each stored transition's bytes are known)."""
    code = (
        "import resource, sys\n"
        "from ail.experts import expert_config\n"
        "from ail.train import train\n"
        f"cfg = expert_config(['env=ant', 'total_steps={sizes['ant_steps']}', "
        f"'rl.start_steps={sizes['ant_steps'] // 2}', 'eval.interval=100000000', "
        f"'output_dir={tmp / 'ant'}'])\n"
        "train(cfg)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True
    )
    peak_mb = int(out.stdout.strip().splitlines()[-1]) / 1024
    obs, act = 105, 8
    bytes_per_transition = 4 * (2 * obs + act + 1) + 2  # float32 obs, next obs, action, reward
    full_mb = peak_mb + bytes_per_transition * (1_000_000 - sizes["ant_steps"]) / 2**20
    return {"peak_rss_mb": round(peak_mb, 1), "projected_full_buffer_mb": round(full_mb, 1)}


def run(quick: bool) -> dict:
    sizes = SIZES[quick]
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        root = expert_root(tmp)
        raw_rates, ppo_runs = [], {algo: [] for algo in ALGOS if algo.endswith("ppo")}
        for repeat in range(sizes["repeats"]):
            raw_rates.append(raw_env_steps_per_s(sizes["raw"]))
            for algo, runs in ppo_runs.items():
                runs.append(training_rate(algo, sizes, root, tmp / f"{algo}{repeat}"))
        raw = max(raw_rates)
        td3_bare = torch_td3_updates_per_s(sizes["td3_updates"])
        algos = {}
        for algo in ALGOS:
            if algo in ppo_runs:
                result = max(ppo_runs[algo], key=lambda r: r["steps_per_s"])
                result["ratio_to_raw"] = result["steps_per_s"] / raw
            else:  # one update per env step: steps/s are updates/s
                result = training_rate(algo, sizes, root, tmp / algo)
                result["ratio_to_torch_td3"] = result["steps_per_s"] / td3_bare
            algos[algo] = result
        # Two jobs against one, for gail_ppo and, as the machine's own reference, for the
        # simulator alone (shared caches, memory and clocks cost both).
        best = {(what, jobs): 0.0 for what in ("gail_ppo", "raw") for jobs in (1, 2)}
        for repeat in range(sizes["repeats"]):
            for what, jobs in best:
                rate = parallel_rate(what, jobs, sizes, root, tmp / f"parallel{repeat}")
                best[what, jobs] = max(best[what, jobs], rate)
        memory = td3_replay_memory_ant(sizes, tmp)
    return {
        "env": ENV_ID,
        "quick": quick,
        "raw_env_steps_per_s": raw,
        "torch_td3_updates_per_s": td3_bare,
        "algorithms": algos,
        "parallel_gail_ppo": {
            "one_job_steps_per_s": best["gail_ppo", 1],
            "two_jobs_steps_per_s": best["gail_ppo", 2],
            "speedup": best["gail_ppo", 2] / best["gail_ppo", 1],
            "raw_env_speedup": best["raw", 2] / best["raw", 1],
        },
        "gail_td3_ant_memory": memory,
    }


def table(result: dict) -> str:
    lines = [
        f"raw env steps/s ({result['env']}, random actions): {result['raw_env_steps_per_s']:.0f}",
        f"bare PyTorch TD3 updates/s: {result['torch_td3_updates_per_s']:.0f}",
        "",
        "| algorithm | steps/s | ratio | " + " | ".join(PHASE_COLUMNS) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in PHASE_COLUMNS) + " |",
    ]
    for algo, r in result["algorithms"].items():
        ratio = r.get("ratio_to_raw", r.get("ratio_to_torch_td3"))
        kind = "of raw" if "ratio_to_raw" in r else "of TD3"
        shares = " | ".join(f"{100 * r['phases'][p]:.0f}%" for p in PHASE_COLUMNS)
        lines.append(f"| {algo} | {r['steps_per_s']:.0f} | {ratio:.2f} {kind} | {shares} |")
    par = result["parallel_gail_ppo"]
    mem = result["gail_td3_ant_memory"]
    lines += [
        "",
        f"gail_ppo, two jobs in parallel: {par['speedup']:.2f}x the throughput of one "
        f"(raw env stepping, two processes: {par['raw_env_speedup']:.2f}x)",
        f"TD3 on Ant, 1M replay buffer: peak RSS {mem['peak_rss_mb']:.0f} MB now, "
        f"{mem['projected_full_buffer_mb']:.0f} MB projected when full",
    ]
    return "\n".join(lines)


PHASE_COLUMNS = ("env_stepping", "policy_inference", "discriminator_update",
                "reward_relabelling", "rl_update", "evaluation", "logging", "other")  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes (for tests)")
    parser.add_argument("--out", default="bench.json")
    args = parser.parse_args(argv)
    result = run(args.quick)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(table(result))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

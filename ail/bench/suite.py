"""Throughput benchmark (`make bench`): every figure is a ratio to a baseline measured in the
same process, because the machines are noisy.

    python -m ail.bench [--quick] [--out bench.json]

On Hopper-v5 with one torch thread it measures the raw environment step rate (the ceiling),
a bare PyTorch TD3 update loop at the paper's sizes (the compute bound), `TD3.update` for one
member and for a population of 5 in fp32 and bf16, end-to-end training of the four
algorithms with a breakdown of wall time by phase, two gail_ppo jobs in parallel against one
(beside the same for raw stepping: the machine's own scaling), the memory a 1M-transition TD3
replay buffer on Ant takes, and (under "torchrl") the project's per-step paths
against TorchRL's own pieces doing the same work: `ail.envs.Collector` against `GymEnv` +
`Collector`, `PPO.update`'s minibatch step against `ClipPPOLoss`'s, `TD3.update` against
`TD3Loss`'s, the README's reasons for writing those paths on plain arrays and tensors;
(`ail.bench.population`) whole runs late in a run as populations of 1 and 5; and, on an AMD CPU,
the fp32 matmul peak and a population's TD3 update with MKL's kernels for Intel's CPUs
(`ail.mkl`; its AVX-512 ones where the CPU has AVX-512) against without.

Other tenants slow a shared machine in bursts, so the short measurements (raw steps, the PPO
runs, the TD3 updates, the parallel pair, the TorchRL pairs) are repeated, alternating, and
each keeps its best rate: the one least disturbed, as `timeit` keeps its fastest loop.
"""

import argparse
import copy
import csv
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import torch
from tensordict import TensorDict
from torch import nn
from torchrl import timeit

from ail import EXPERTS_DIR, PROJECT_ROOT, mkl, run_folder
from ail.bench import population as bench_population
from ail.bench import td3 as bench_td3
from ail.provenance import cpuinfo_fields, torch_uses_mkl

ENV_ID = "Hopper-v5"
ALGOS = ("gail_ppo", "wgail_ppo", "gail_td3", "wgail_td3")
# Full-size and --quick budgets.
SIZES = {
    False: {"raw": 10_000, "td3_updates": 1_000, "ppo_steps": 8192, "td3_start": 1000,
            "td3_steps": 3000, "ant_steps": 1000, "repeats": 2, "extra": [],
            "collect": 4000, "ppo_rollout": 2048, "ppo_epochs": 10, "loss_td3_updates": 400,
            "pop_ppo_steps": 8192, "pop_td3_steps": 2048, "pop_eval_episodes": 5,
            "profile_updates": 200},
    True: {"raw": 500, "td3_updates": 20, "ppo_steps": 768, "td3_start": 128, "td3_steps": 384,
           "ant_steps": 200, "repeats": 1, "extra": ["eval.interval=256", "eval.episodes=1"],
           "collect": 100, "ppo_rollout": 256, "ppo_epochs": 1, "loss_td3_updates": 10,
           "pop_ppo_steps": 2048, "pop_td3_steps": 300, "pop_eval_episodes": 1,
           "profile_updates": 10},
}  # fmt: skip
# PPO's minibatch (2048-step rollouts in 32 minibatches) and TD3's batch.
PPO_MINIBATCH, TD3_BATCH = 64, 256


def raw_env_steps_per_s(steps: int) -> float:
    return bench_population.raw_rate(ENV_ID, steps)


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


# Member updates of each bf16 variant where the CPU has no bf16 arithmetic (see ail.bench.td3).
EMULATED_BF16_UPDATES = 4


def td3_update_rates(updates: int, repeats: int, members: int = 5) -> dict:
    """Member updates/s of `TD3.update` for one member and for a population of `members`, in
    fp32 and bf16, each the best of `repeats` alternating runs of `updates` member updates:
    the one baseline of both the precision and the stacking ratios; and each rate's GFLOP/s
    as a fraction of the batched-matmul peak of its precision, measured in the same run."""
    native = bench_td3.native_bf16()
    variants = [(1, "fp32"), (1, "bf16"), (members, "fp32"), (members, "bf16")]
    best = dict.fromkeys(variants, 0.0)
    for _ in range(repeats):
        for n, precision in variants:
            count = updates if native or precision == "fp32" else EMULATED_BF16_UPDATES
            rate = ail_td3_updates_per_s(max(count // n, 2), precision, n)
            best[n, precision] = max(best[n, precision], rate)
    peaks = {"fp32": bench_td3.bmm_peak_gflops(torch.float32),
             "bf16": bench_td3.bmm_peak_gflops(torch.bfloat16)}  # fmt: skip
    obs_dim, space = env_spaces()
    gflop = bench_td3.update_gflop(obs_dim, space.shape[0], [256, 256], TD3_BATCH)

    def fraction(n, precision):
        return best[n, precision] * gflop / peaks[precision]

    single = best[1, "fp32"]
    return {
        "td3_update_precision": {
            "fp32_updates_per_s": single,
            "bf16_updates_per_s": best[1, "bf16"],
            "bf16_speedup": best[1, "bf16"] / single,
            "native_bf16": native,
        },
        "td3_stacking": {
            "members": members,
            "single_fp32_updates_per_s": single,
            "fp32_per_member_speedup": best[members, "fp32"] / single,
            "bf16_per_member_speedup": best[members, "bf16"] / single,
            "gflop_per_member_update": gflop,
            "bmm_peak_gflops": peaks,
            "fp32_fraction_of_bmm_peak": fraction(1, "fp32"),
            "fp32_population_fraction_of_bmm_peak": fraction(members, "fp32"),
            # against an emulated peak the fraction says nothing (it exceeds 1 on an AVX2 core:
            # the fallback's speed depends on the shape): None there
            "bf16_fraction_of_bmm_peak": fraction(members, "bf16") if native else None,
        },
    }


def td3_profile(updates: int, members: int = 5) -> dict:
    """Where a stacked `TD3.update`'s time goes (`bench_td3.profile_update`) for one member
    and for `members`, in fp32 and bf16."""
    native = bench_td3.native_bf16()
    result = {}
    for n in (1, members):
        for precision in ("fp32", "bf16"):
            count = updates if native or precision == "fp32" else EMULATED_BF16_UPDATES
            profiled = bench_td3.profile_update(random_td3(n), max(count // n, 2), precision)
            result[f"{precision}_{n}"] = profiled
    return result


# --- The project's per-step paths against TorchRL's own pieces doing the same work: the
# README's reasons for writing them on plain arrays and tensors, re-measured. ---------------

COLLECT_BATCHES = 4  # both collectors hand over their steps in this many batches
TD3_BUFFER = 10_000  # transitions in both replay buffers
CPU = torch.device("cpu")


def env_spaces() -> tuple[int, gym.spaces.Box]:
    """ENV_ID's observation size and action space."""
    env = gym.make(ENV_ID)
    spaces = env.observation_space.shape[0], env.action_space
    env.close()
    return spaces


def random_transitions(frames: int, seed: int = 0) -> TensorDict:
    """Random ENV_ID-shaped transitions in time order, with the keys both sides read (the
    speed of an update does not depend on the values)."""
    obs_dim, space = env_spaces()
    generator = torch.Generator().manual_seed(seed)
    terminated = torch.rand(frames, 1, generator=generator) < 0.01
    return TensorDict(
        {
            "observation": torch.randn(frames, obs_dim, generator=generator),
            "action": torch.rand(frames, space.shape[0], generator=generator) * 2 - 1,
            "next": {
                "observation": torch.randn(frames, obs_dim, generator=generator),
                "reward": torch.randn(frames, 1, generator=generator),
                "terminated": terminated,
                "truncated": torch.zeros(frames, 1, dtype=torch.bool),
                "done": terminated,
            },
        },
        [frames],
    )


def ail_collector_steps_per_s(steps: int) -> float:
    """Random-action steps/s of `ail.envs.Collector`: numpy stepping, one TensorDict a batch."""
    from ail.envs import Collector, random_policy

    env = gym.make(ENV_ID)
    collector = Collector([env], CPU)
    collector.reset([0])
    policy = random_policy(env.action_space)
    batch = steps // COLLECT_BATCHES
    start = time.perf_counter()
    for _ in range(COLLECT_BATCHES):
        collector.collect(batch, policy)
    rate = COLLECT_BATCHES * batch / (time.perf_counter() - start)
    collector.close()
    return rate


def torchrl_collector_steps_per_s(steps: int) -> float:
    """The same with TorchRL's `GymEnv` and `Collector` (TensorDicts at every step) and its
    `RandomPolicy`."""
    from torchrl.collectors import Collector
    from torchrl.envs import GymEnv
    from torchrl.modules import RandomPolicy

    env = GymEnv(ENV_ID)
    env.set_seed(0)
    batch = steps // COLLECT_BATCHES
    collector = Collector(
        env,
        RandomPolicy(env.action_spec),
        frames_per_batch=batch,
        total_frames=COLLECT_BATCHES * batch,
    )
    start = time.perf_counter()
    frames = sum(data.numel() for data in collector)
    rate = frames / (time.perf_counter() - start)
    collector.shutdown()
    return rate


def ail_ppo_minibatches_per_s(sizes: dict) -> float:
    """Minibatch steps/s of `PPO.update` on one random rollout: GAE, then epochs of
    64-sample minibatches (loss, backward, gradient clipping, Adam step)."""
    from ail.config import PPOConfig
    from ail.normalization import ObservationNormalizer
    from ail.ppo import PPO

    obs_dim, space = env_spaces()
    frames = sizes["ppo_rollout"]
    cfg = PPOConfig(
        rollout_steps=frames, minibatches=frames // PPO_MINIBATCH, epochs=sizes["ppo_epochs"]
    )
    ppo = PPO(cfg, obs_dim, space, ObservationNormalizer(obs_dim), frames, CPU)
    rollout = random_transitions(frames).unsqueeze(0)  # a population of one
    rollout["preactivation"] = torch.randn(1, frames, space.shape[0])
    ppo.add(rollout)
    start = time.perf_counter()
    ppo.update(lambda batch: batch["next", "reward"], frames)
    return cfg.epochs * cfg.minibatches / (time.perf_counter() - start)


def torchrl_ppo_minibatches_per_s(sizes: dict) -> float:
    """The same update as TorchRL's PPO recipe writes it: a `ProbabilisticActor` with a
    `TanhNormal` and a state-independent scale, a value MLP, `GAE` over the rollout (the
    advantage standardized once, as ours), then `ClipPPOLoss` (clipped value loss, no
    entropy) on each minibatch, with the same gradient clipping and Adam."""
    from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from ail.config import PPOConfig
    from ail.ppo import clip_ppo_loss_kwargs

    obs_dim, space = env_spaces()
    action_dim, cfg = space.shape[0], PPOConfig()
    policy = nn.Sequential(
        MLP(obs_dim, action_dim, num_cells=cfg.hidden_sizes, activation_class=nn.Tanh),
        AddStateIndependentNormalScale(action_dim),
    )
    actor = ProbabilisticActor(
        TensorDictModule(policy, ["observation"], ["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={
            "low": torch.from_numpy(space.low),
            "high": torch.from_numpy(space.high),
        },
        return_log_prob=True,
    )
    critic = ValueOperator(
        MLP(obs_dim, 1, num_cells=cfg.hidden_sizes, activation_class=nn.Tanh), ["observation"]
    )
    loss = ClipPPOLoss(actor, critic, **clip_ppo_loss_kwargs(cfg))
    gae = GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=critic)
    params = list(loss.parameters())
    optimizer = torch.optim.Adam(params, lr=cfg.lr, eps=1e-5, fused=True)
    rollout = random_transitions(sizes["ppo_rollout"])
    with torch.no_grad():  # the behaviour policy's actions and their log-probabilities
        rollout.update(actor(rollout.select("observation")))
    minibatches = len(rollout) // PPO_MINIBATCH
    start = time.perf_counter()
    with torch.no_grad():
        gae(rollout)
        advantage = rollout["advantage"]
        rollout["advantage"] = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
    for _ in range(sizes["ppo_epochs"]):
        for idx in torch.randperm(len(rollout)).chunk(minibatches):
            out = loss(rollout[idx])
            optimizer.zero_grad(set_to_none=True)
            (out["loss_objective"] + out["loss_critic"]).backward()
            nn.utils.clip_grad_norm_(params, cfg.max_grad_norm, foreach=True)
            optimizer.step()
    return sizes["ppo_epochs"] * minibatches / (time.perf_counter() - start)


def random_td3(members: int):
    """A `TD3` population of `members` (batch 256) whose replay buffers hold random
    transitions, ready to update."""
    from ail import members as members_
    from ail.config import TD3Config
    from ail.td3 import TD3

    obs_dim, space = env_spaces()
    cfg = TD3Config(batch_size=TD3_BATCH, buffer_size=TD3_BUFFER, start_steps=0)
    td3 = TD3(cfg, obs_dim, space, CPU, members_.generators(range(members)))
    td3.add(torch.stack([random_transitions(TD3_BUFFER, seed) for seed in range(members)]))
    return td3


def ail_td3_updates_per_s(updates: int, precision: str = "fp32", members: int = 1) -> float:
    """Member updates/s of `TD3.update` (batch 256; actor and targets every second step) for
    a population of `members` on replay buffers of random transitions, its matmuls in
    `precision`."""
    from ail.networks import matmul_precision

    td3 = random_td3(members)
    td3.updates_owed = updates
    start = time.perf_counter()
    with matmul_precision(precision):
        td3.update(lambda sample: sample["next", "reward"], updates)
    return updates * members / (time.perf_counter() - start)


# One process's fp32 bmm peak (GFLOP/s) and a population of 5's TD3 member updates/s,
# and whether its process loaded the vendor library.
MKL_PROBE = (
    "import sys, torch; torch.set_num_threads(1); from ail import mkl; "
    "from ail.bench import suite, td3; "
    "print(td3.bmm_peak_gflops(torch.float32), suite.ail_td3_updates_per_s(int(sys.argv[1]), "
    "members=5), mkl.vendor_check_bypassed())"
)


def mkl_vendor_gain(updates: int, repeats: int) -> dict | None:
    """Where the vendor library changes MKL's kernels (`ail.mkl.vendor_check_applies`): the
    fp32 bmm peak and a population of 5's TD3 update rate with it loaded, against without, each
    in a process of its own, alternating, best of `repeats`, and whether the CPU has AVX-512;
    None on other CPUs, {"error": ...} where the library cannot be built or a side's process
    fails."""
    fields = cpuinfo_fields()
    if not mkl.vendor_check_applies(fields, torch_uses_mkl()):
        return None
    try:
        library = mkl.build()
    except (mkl.BuildError, OSError) as err:
        return {"error": str(err)}
    plain = mkl.without_library(os.environ.get("LD_PRELOAD", ""))
    sides = {"plain": plain, "bypassed": mkl.with_library(plain, library)}
    best = {side: [0.0, 0.0] for side in sides}
    for _ in range(repeats):
        for side, preload in sides.items():
            done = subprocess.run(
                [sys.executable, "-c", MKL_PROBE, str(updates)], cwd=PROJECT_ROOT,
                env=os.environ | {"LD_PRELOAD": preload}, capture_output=True, text=True,
            )  # fmt: skip
            if done.returncode != 0:
                return {"error": f"the {side} side failed: {' '.join(done.stderr.split()[-30:])}"}
            *rates, bypassed = done.stdout.splitlines()[-1].split()  # TorchRL logs before it
            if bypassed != str(side == "bypassed"):
                loaded = "loaded" if side == "plain" else "did not load"
                return {"error": f"the {side} side's process {loaded} the library"}
            best[side] = [max(b, float(v)) for b, v in zip(best[side], rates, strict=True)]
    (peak, rate), (peak_b, rate_b) = best["plain"], best["bypassed"]
    return {
        "fp32_bmm_peak_gflops": {"plain": peak, "bypassed": peak_b},
        "td3_population_member_updates_per_s": {"plain": rate, "bypassed": rate_b},
        "bmm_peak_speedup": peak_b / peak,
        "td3_population_speedup": rate_b / rate,
        "avx512": mkl.would_help(fields, True),
    }


def torchrl_td3_updates_per_s(updates: int) -> float:
    """The same as TorchRL's TD3 recipe writes it: an MLP actor with a `TanhModule`, a
    `ValueOperator` on (observation, action), `TD3Loss`'s value loss each step and its actor
    loss and a `SoftUpdate` every second, with the same replay buffer and fused Adam."""
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.modules import MLP, TanhModule, ValueOperator
    from torchrl.objectives import SoftUpdate, TD3Loss

    from ail.config import TD3Config
    from ail.td3 import STORED_KEYS

    obs_dim, space = env_spaces()
    action_dim, cfg = space.shape[0], TD3Config()
    spec = Bounded(torch.from_numpy(space.low), torch.from_numpy(space.high), space.shape)
    hidden = {"num_cells": cfg.hidden_sizes, "activation_class": nn.ReLU}
    actor = TensorDictSequential(
        TensorDictModule(MLP(obs_dim, action_dim, **hidden), ["observation"], ["param"]),
        TanhModule(["param"], ["action"], spec=spec),
    )
    qvalue = ValueOperator(MLP(obs_dim + action_dim, 1, **hidden), ["observation", "action"])
    half_range = float(((space.high - space.low) / 2).max())  # noise in action units, as ours
    loss = TD3Loss(
        actor,
        qvalue,
        action_spec=spec,
        num_qvalue_nets=2,
        policy_noise=cfg.policy_noise * half_range,
        noise_clip=cfg.noise_clip * half_range,
        loss_function="l2",
    )
    loss.make_value_estimator(gamma=cfg.gamma)
    target_update = SoftUpdate(loss, tau=cfg.tau)
    actor_params = list(loss.actor_network_params.values(True, True))
    critic_params = list(loss.qvalue_network_params.values(True, True))
    actor_optimizer = torch.optim.Adam(actor_params, lr=cfg.lr, fused=True)
    critic_optimizer = torch.optim.Adam(critic_params, lr=cfg.lr, fused=True)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(TD3_BUFFER))
    buffer.extend(random_transitions(TD3_BUFFER).select(*STORED_KEYS))
    start = time.perf_counter()
    for i in range(updates):
        sample = buffer.sample(TD3_BATCH)
        critic_loss, _ = loss.value_loss(sample)
        critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        critic_optimizer.step()
        if (i + 1) % cfg.actor_delay == 0:
            actor_loss, _ = loss.actor_loss(sample)
            actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            actor_optimizer.step()
            target_update.step()
    return updates / (time.perf_counter() - start)


def torchrl_comparison(sizes: dict, raw: float, td3_bare: float) -> dict:
    """Each of the project's per-step paths (collection, a PPO minibatch update, a TD3
    update) against TorchRL's pieces doing the same, alternated `repeats` times, each side
    keeping its best rate; with the collectors' cost per step beyond the raw env step, and
    TorchRL's TD3 against the bare PyTorch loop."""
    pairs = {  # name -> (unit, ours, TorchRL's)
        "collector": (
            "steps",
            lambda: ail_collector_steps_per_s(sizes["collect"]),
            lambda: torchrl_collector_steps_per_s(sizes["collect"]),
        ),
        "ppo_minibatch_update": (
            "updates",
            lambda: ail_ppo_minibatches_per_s(sizes),
            lambda: torchrl_ppo_minibatches_per_s(sizes),
        ),
        "td3_update": (
            "updates",
            lambda: ail_td3_updates_per_s(sizes["loss_td3_updates"]),
            lambda: torchrl_td3_updates_per_s(sizes["loss_td3_updates"]),
        ),
    }
    best = {(name, side): 0.0 for name in pairs for side in ("ail", "torchrl")}
    for _ in range(sizes["repeats"]):
        for name, (_, ours, theirs) in pairs.items():
            best[name, "ail"] = max(best[name, "ail"], ours())
            best[name, "torchrl"] = max(best[name, "torchrl"], theirs())
    result = {}
    for name, (unit, _, _) in pairs.items():
        ours, theirs = best[name, "ail"], best[name, "torchrl"]
        result[name] = {
            f"ail_{unit}_per_s": ours,
            f"torchrl_{unit}_per_s": theirs,
            "ail_over_torchrl": ours / theirs,
        }
    for side in ("ail", "torchrl"):
        rate = best["collector", side]
        result["collector"][f"{side}_ms_per_step_beyond_raw_env"] = 1000 * (1 / rate - 1 / raw)
    result["td3_update"]["torchrl_ratio_to_torch_td3"] = best["td3_update", "torchrl"] / td3_bare
    return result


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

    with open(out_dir / run_folder.METRICS) as f:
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
        # Not the committed expert's state folder, which `expert_config` would resume from.
        f"'output_dir={tmp / 'ant'}', 'checkpoint.portable_dir=null'])\n"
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
        td3_rates = td3_update_rates(sizes["td3_updates"], sizes["repeats"])
        vendor = mkl_vendor_gain(sizes["td3_updates"] // 5, sizes["repeats"])
        profile = td3_profile(sizes["profile_updates"])
        obs_dim, space = env_spaces()
        discriminator = {
            str(n): bench_td3.profile_discriminator(
                obs_dim, space.shape[0], n, sizes["profile_updates"]
            )
            for n in (1, 5)
        }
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
        torchrl = torchrl_comparison(sizes, raw, td3_bare)
        whole_run = bench_population.measure(sizes, root, tmp)
    return {
        "env": ENV_ID,
        "quick": quick,
        "cpu": bench_td3.cpu(),
        "mkl_vendor": vendor,
        "raw_env_steps_per_s": raw,
        "torch_td3_updates_per_s": td3_bare,
        **td3_rates,  # "td3_update_precision", "td3_stacking"
        "td3_profile": profile,
        "discriminator_profile": discriminator,
        "algorithms": algos,
        "parallel_gail_ppo": {
            "one_job_steps_per_s": best["gail_ppo", 1],
            "two_jobs_steps_per_s": best["gail_ppo", 2],
            "speedup": best["gail_ppo", 2] / best["gail_ppo", 1],
            "raw_env_speedup": best["raw", 2] / best["raw", 1],
        },
        "gail_td3_ant_memory": memory,
        "torchrl": torchrl,
        **whole_run,  # "population", "projected_hours", "raw_full_length_steps_per_s"
    }


def mkl_vendor_lines(vendor: dict | None) -> list[str]:
    if vendor is None:
        return []
    if "error" in vendor:
        return [f"MKL's Intel kernels on this CPU (ail.mkl): not measured: {vendor['error']}"]
    peak = vendor["fp32_bmm_peak_gflops"]
    kernels = "AVX-512 kernels" if vendor["avx512"] else "kernels for Intel's CPUs"
    return [
        f"MKL's {kernels} on this non-Intel CPU (ail.mkl), against the ones it chooses here: "
        f"fp32 bmm peak {peak['bypassed']:.1f} against {peak['plain']:.1f} GFLOP/s "
        f"({vendor['bmm_peak_speedup']:.2f}x), a population of 5's TD3 update "
        f"{vendor['td3_population_speedup']:.2f}x"
    ]


def profile_table(profile: dict) -> list[str]:
    """The TD3 update's profile: one row per variant, one column per kind of op."""
    return _op_table("TD3 update", {
        f"{variant.split('_')[1]} member(s), {variant.split('_')[0]}": r
        for variant, r in profile.items()
    })  # fmt: skip


def discriminator_profile_table(profile: dict) -> list[str]:
    """The TD3 path's discriminator step and relabelling call, by members."""
    return _op_table("TD3 path's discriminator", {
        f"{part}, {members} member(s)": r[part]
        for members, r in profile.items() for part in ("update", "relabel")
    })  # fmt: skip


def _op_table(title: str, rows: dict) -> list[str]:
    kinds = bench_td3.KINDS
    lines = [
        f"| {title} | ms / call | " + " | ".join(kinds) + " |",
        "| --- | --- | " + " | ".join("---" for _ in kinds) + " |",
    ]
    for name, r in rows.items():
        shares = " | ".join(f"{100 * r['shares'][k]:.0f}%" for k in kinds)
        lines.append(f"| {name} | {r['profiled_ms_per_call']:.2f} | {shares} |")
    return lines


def table(result: dict) -> str:
    stacking, cpu = result["td3_stacking"], result["cpu"]
    peaks = stacking["bmm_peak_gflops"]
    lines = [
        f"CPU: {cpu['model']} ({cpu['generation'] or 'family unknown'}; "
        f"{cpu['torch_capability']}, native bf16: {cpu['native_bf16']})",
        f"raw env steps/s ({result['env']}, random actions): {result['raw_env_steps_per_s']:.0f}",
        f"bare PyTorch TD3 updates/s: {result['torch_td3_updates_per_s']:.0f}",
        f"TD3.update with precision=bf16: {result['td3_update_precision']['bf16_speedup']:.2f}x "
        "its fp32 rate",
        f"TD3 update stacked for {stacking['members']} members, per member: "
        f"{stacking['fp32_per_member_speedup']:.2f}x one fp32 member in fp32, "
        f"{stacking['bf16_per_member_speedup']:.2f}x in bf16",
        f"bmm peak {bench_td3.PEAK_SHAPE}: {peaks['fp32']:.1f} GFLOP/s fp32, "
        f"{peaks['bf16']:.1f} bf16; a member update is {stacking['gflop_per_member_update']:.3f}"
        f" GFLOP: fractions of the peak: one fp32 member "
        f"{stacking['fp32_fraction_of_bmm_peak']:.2f}, {stacking['members']} fp32 members "
        f"{stacking['fp32_population_fraction_of_bmm_peak']:.2f}, {stacking['members']} bf16 "
        "members "
        + (
            f"{stacking['bf16_fraction_of_bmm_peak']:.2f}"
            if cpu["native_bf16"]
            else "- (bf16 is emulated on this CPU)"
        ),
        *mkl_vendor_lines(result.get("mkl_vendor")),
        "",
        *profile_table(result["td3_profile"]),
        "",
        *discriminator_profile_table(result["discriminator_profile"]),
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
        "",
        "| against TorchRL | ours /s | TorchRL /s | ours / TorchRL |",
        "| --- | --- | --- | --- |",
    ]
    for name, r in result["torchrl"].items():
        ours, theirs = (
            next(v for k, v in r.items() if k.startswith(side) and k.endswith("_per_s"))
            for side in ("ail_", "torchrl_")
        )
        lines.append(f"| {name} | {ours:.0f} | {theirs:.0f} | {r['ail_over_torchrl']:.2f} |")
    lines += [
        "",
        "late in a run (every episode 1000 steps, 5 evaluation episodes every 2000 steps):",
        "| algorithm | members | member steps/s | wall / physics time | per-member speedup |",
        "| --- | --- | --- | --- | --- |",
    ]
    speedups = {
        "single": None,
        "two": "per_member_speedup_two",
        "five": "per_member_speedup",
        "five_bf16": "per_member_speedup_bf16",
    }
    for algo, pop in result["population"].items():
        for key, speedup in speedups.items():
            if key not in pop:
                continue
            r = pop[key]
            ratio = f"{pop[speedup]:.2f}x" if speedup else "1 (baseline)"
            lines.append(
                f"| {algo} | {r['members']} ({r['precision']}) | {r['member_steps_per_s']:.0f} | "
                f"{r['wall_over_physics']:.2f} | {ratio} |"
            )
    head = result["headline"]
    lines.append(
        f"{head['command']}: projected {head['projected_hours']:.1f} h on {head['cores']} "
        f"cores as populations of {head['populations']}"
    )
    hours = result["projected_hours"]
    lines.append(
        f"Table I (240 gail_ppo runs) projected on this machine as populations of 5: "
        f"{hours['table1']:.1f} h (its simulator steps alone: "
        f"{hours['table1_simulator_alone']:.1f} h)"
    )
    col, td3 = result["torchrl"]["collector"], result["torchrl"]["td3_update"]
    lines += [
        f"collection cost per step beyond the raw env step: ours "
        f"{col['ail_ms_per_step_beyond_raw_env']:.2f} ms, TorchRL's "
        f"{col['torchrl_ms_per_step_beyond_raw_env']:.2f} ms; TorchRL's TD3Loss update runs at "
        f"{td3['torchrl_ratio_to_torch_td3']:.2f} of the bare PyTorch loop",
    ]
    return "\n".join(lines)


PHASE_COLUMNS = ("env_stepping", "policy_inference", "discriminator_update",
                "reward_relabelling", "rl_update", "evaluation", "logging", "other")  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m ail.bench", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes (for tests)")
    parser.add_argument("--out", default="bench.json")
    args = parser.parse_args(argv)
    result = run(args.quick)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(table(result))
    print(f"wrote {args.out}")

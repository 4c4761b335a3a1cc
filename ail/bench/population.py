"""The whole-run part of `make bench`: populations against a single job, late in a run, and the
Table I grid's projected wall time on this machine.

Late in a run a good policy's episodes last the full 1000 steps, so the paper's evaluation
(5 episodes every 2000 steps) steps the simulator 2.5x as often as training does. The late-run
regime is measured on Hopper-v5 registered without its unhealthy termination: every episode,
training and evaluation, runs to the time limit.

Every rate is in member steps per second of wall time: a population of 5 that takes one
second for 1000 steps has advanced 5000 member steps.
"""

import math
import multiprocessing as mp
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ail import CONF_DIR, demonstrations, run_folder
from ail.networks import native_bf16

FULL_LENGTH_ID = "ail-bench/HopperFullLength-v5"
ALGOS = ("gail_ppo", "wgail_td3")
# The README's first sweep: python -m ail.train reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4
HEADLINE = {"algo": "wgail_td3", "seeds": 5, "steps": 1_000_000}
# Table I: gail_ppo, 8 shapes x 5 seeds on each task of the table1 preset at its budget.
TABLE1_RUNS_PER_TASK = 8 * 5
CORES = 2  # populations run side by side, one per core
EVAL_EPISODES, EVAL_INTERVAL = 5, 2000


def register_full_length() -> None:
    if FULL_LENGTH_ID not in gym.registry:
        gym.register(
            FULL_LENGTH_ID,
            entry_point=gym.spec("Hopper-v5").entry_point,
            max_episode_steps=1000,
            kwargs={"terminate_when_unhealthy": False},
        )


def full_length_demonstrations(root: Path, tmp: Path) -> Path:
    """The hopper demonstrations under the full-length task's id (the run checks it)."""
    folder = demonstrations.folder_for("hopper", root)
    metadata = demonstrations.read_metadata(folder)
    arrays = demonstrations.load_arrays(folder, metadata)
    demonstrations.save(tmp / "hopper", arrays, {**metadata, "env_id": FULL_LENGTH_ID})
    return tmp


def raw_rate(env_id: str, steps: int) -> float:
    """Random-action steps/s of the bare gymnasium env (the simulator's ceiling)."""
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    env.close()
    return steps / (time.perf_counter() - start)


def population_rate(
    algo: str, members: int, sizes: dict, root: Path, out: Path, precision: str = "fp32"
) -> dict:
    """Member steps/s of a population of `members` as the launcher groups it, late-run
    regime, with the paper's evaluation protocol, its updates' matmuls in `precision`."""
    from hydra import compose, initialize_config_dir

    from ail import CONF_DIR
    from ail.config import register_configs
    from ail.population import checked_keys, group
    from ail.train import train_population

    td3 = algo.endswith("td3")
    steps = sizes["pop_td3_steps"] if td3 else sizes["pop_ppo_steps"]
    overrides = [
        f"algo={algo}", "env=hopper", f"env.id={FULL_LENGTH_ID}", f"demonstrations.root={root}",
        f"total_steps={steps}", "logger.log_every=100000000", "discriminator.warmup_updates=0",
        f"eval.interval={EVAL_INTERVAL}", f"eval.episodes={sizes['pop_eval_episodes']}",
        f"precision={precision}",
    ]  # fmt: skip
    if td3:  # past the uniform start, the discriminator learning from the start
        overrides += ["rl.start_steps=256", "discriminator.start_steps=0"]
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfgs = [compose("config", overrides=[*overrides, f"seed={s}"]) for s in range(members)]
    for seed, cfg in enumerate(cfgs):
        cfg.output_dir = str(out / f"seed={seed}")
    start = time.perf_counter()
    keys, failures = checked_keys(cfgs)
    assert not failures, failures
    for population in group(keys, cfgs, members):
        train_population([cfgs[i] for i in population], [[] for _ in population])
    wall = time.perf_counter() - start
    evaluations = len((out / "seed=0" / run_folder.METRICS).read_text().splitlines()) - 1
    eval_steps = evaluations * sizes["pop_eval_episodes"] * 1000  # every episode at the limit
    return {
        "members": members,
        "precision": precision,
        "steps_per_member": steps,
        "wall_s": round(wall, 2),
        "member_steps_per_s": members * steps / wall,
        "env_steps_per_member": steps + eval_steps,
    }


def measure(sizes: dict, root: Path, tmp: Path) -> dict:
    """Populations of 1 and 5 per algorithm (TD3's also of 2, as a 5-seed sweep's split over two
    cores runs, and of 5 in bf16), their physics time, and the Table I projection. Every speedup
    is against the single fp32 job."""
    register_full_length()
    root = full_length_demonstrations(root, tmp / "full_length_experts")
    raw = max(raw_rate(FULL_LENGTH_ID, sizes["raw"]) for _ in range(sizes["repeats"]))
    result: dict = {"raw_full_length_steps_per_s": raw, "population": {}}
    for algo in ALGOS:
        variants = {"single": (1, "fp32"), "five": (5, "fp32")}
        if algo.endswith("td3"):
            variants["two"] = (2, "fp32")
            if native_bf16():  # compute-bound: bf16's matmuls may pay
                variants["five_bf16"] = (5, "bf16")
        runs = {
            name: population_rate(algo, n, sizes, root, tmp / f"{algo}-{name}", precision)
            for name, (n, precision) in variants.items()
        }
        for run in runs.values():
            physics = run["members"] * run["env_steps_per_member"] / raw
            run["physics_s"] = round(physics, 2)
            run["wall_over_physics"] = run["wall_s"] / physics
        single = runs["single"]["member_steps_per_s"]
        entry = {**runs, "per_member_speedup": runs["five"]["member_steps_per_s"] / single}
        if "two" in runs:
            entry["per_member_speedup_two"] = runs["two"]["member_steps_per_s"] / single
        if "five_bf16" in runs:
            entry["per_member_speedup_bf16"] = runs["five_bf16"]["member_steps_per_s"] / single
        result["population"][algo] = entry
    table1, floor = project_table1(result, sizes)
    result["projected_hours"] = {"table1": table1, "table1_simulator_alone": floor}
    result["headline"] = headline(sizes, root, tmp / "headline")
    return result


def _headline_worker(args):
    members, sizes, root, out, queue = args
    import torch

    torch.set_num_threads(1)
    register_full_length()
    queue.put(population_rate(HEADLINE["algo"], members, sizes, Path(root), Path(out)))


def headline(sizes: dict, root: Path, out: Path) -> dict:
    """The README's first sweep as a plain `-m` runs it: its seeds split into populations
    over this machine's cores (`ail.population.group`), one process each, all at once, late
    in a run; its wall time projected from that run's to the sweep's full budget."""
    from ail.population import available_cores

    cores = available_cores()
    per_process = math.ceil(HEADLINE["seeds"] / cores)
    splits = [min(per_process, HEADLINE["seeds"] - start)
              for start in range(0, HEADLINE["seeds"], per_process)]  # fmt: skip
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [
        ctx.Process(
            target=_headline_worker, args=((n, sizes, str(root), str(out / str(i)), queue),)
        )
        for i, n in enumerate(splits)
    ]
    start = time.perf_counter()
    for proc in procs:
        proc.start()
    runs = [queue.get(timeout=3600) for _ in procs]  # a crashed worker fails the bench
    for proc in procs:
        proc.join()
    wall = time.perf_counter() - start
    steps = runs[0]["steps_per_member"]
    return {
        "command": "python -m ail.train reward=sqrt algo=wgail_td3 -m seed=0,1,2,3,4",
        "cores": cores,
        "populations": splits,
        "measured_steps_per_member": steps,
        "measured_wall_s": round(wall, 2),
        "projected_hours": round(wall * HEADLINE["steps"] / steps / 3600, 2),
    }


def table1_tasks() -> list:
    """The env config of each task the table1 preset sweeps."""
    from ail.config import register_configs

    register_configs()
    preset = OmegaConf.load(CONF_DIR / "experiment" / "table1.yaml")
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        return [
            compose("config", overrides=[f"env={option}"]).env
            for option in str(preset.hydra.sweeper.params.env).split(",")
        ]


def project_table1(result: dict, sizes: dict) -> tuple[float, float]:
    """Hours for Table I's 240 gail_ppo runs as populations of 5 on this machine's cores, and
    the hours its simulator steps alone take (no run can be faster).

    Per member step: the population's cost beyond the simulator (measured on Hopper, late in
    a run) plus the task's own simulator time for that step and its share of evaluation,
    every evaluation episode at the task's time limit (an upper bound: failing policies'
    episodes end early)."""
    five = result["population"]["gail_ppo"]["five"]
    per_step = 1 / five["member_steps_per_s"]
    measured_env_steps = five["env_steps_per_member"] / five["steps_per_member"]
    overhead = max(per_step - measured_env_steps / result["raw_full_length_steps_per_s"], 0.0)
    seconds = physics_seconds = 0.0
    for env in table1_tasks():
        steps = TABLE1_RUNS_PER_TASK * env.budget
        eval_per_step = EVAL_EPISODES * env.max_episode_steps / EVAL_INTERVAL
        physics = steps * (1 + eval_per_step) / raw_rate(env.id, sizes["raw"] // 5)
        physics_seconds += physics
        seconds += physics + steps * overhead
    hours = [float(np.round(x / CORES / 3600, 2)) for x in (seconds, physics_seconds)]
    return hours[0], hours[1]

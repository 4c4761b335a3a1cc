"""TD3 experts: train on the true reward, record demonstrations, re-evaluate the shipped actor.

    python -m ail.experts train env=hopper      # TD3 on the env reward -> experts/hopper/training/
    python -m ail.experts record env=hopper     # 20 expert, random, zero-action episodes
                                                # (replace=true: may ship another policy)
    python -m ail.experts anchors env=hopper    # re-measure the random and zero-action anchors
    python -m ail.experts evaluate env=hopper episodes=5   # last line: mean_return=<value>

Training keeps a copy of its state without the replay buffer in experts/<env>/training_state/
(small enough to commit): a training continues from it on any clone, its buffer refilled from
the current policy. The full checkpoint in training/ (gitignored) resumes exactly.

Any other `key=value` is a config override of the training run (e.g. total_steps=300000).
"""

import sys
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ail import CONF_DIR, demonstrations, formats, run_folder
from ail.cli import exit_with
from ail.config import differing_keys, env_kwargs, one_line, register_configs
from ail.envs import Collector, Policy, make_env, random_policy, zero_policy
from ail.files import atomic_torch_save
from ail.metrics import normalized
from ail.provenance import library_versions
from ail.td3 import TD3
from ail.train import train
from ail.validation import validate

EPISODES = 20  # recorded expert trajectories per task
RANDOM_EPISODES = 20  # random-policy episodes for the normalization anchor
ZERO_EPISODES = 20  # zero-action episodes: what doing nothing scores, a sanity bound
STATE_DIR = "training_state"  # the committed, buffer-less training state
ACTOR_FILE = "actor.pt"
EXPERT_SNAPSHOT = "expert.pt"  # in training_state/: the training policy `record` chose last
RECORD_SEED = 20_000  # recording episodes use seeds never used in training or evaluation
# The expert is chosen among the training's best-evaluated policies by their mean return over
# episodes of seeds of their own, apart from the recording's: a training evaluation of 5
# episodes favours policies that were lucky in it, and the recorded return stays unbiased.
SELECT_CANDIDATES = 10
SELECT_EPISODES = 20
SELECT_SEED = 30_000
# Mean return over the recorded episodes an expert must reach: ordinary TD3 results at ~1M
# steps (Fujimoto et al. 2018; RL Baselines3 Zoo for BipedalWalker, which walks to the end).
TARGETS = {
    "hopper": 3000,
    "halfcheetah": 7000,
    "walker2d": 3500,
    "ant": 3500,
    "reacher": -5,
    "bipedalwalker": 250,
}
# Doing nothing must score far below the expert for a normalized return to mean imitation.
# Reacher is the exception the task makes: random actions pay a large control cost, which
# lowers the random anchor below a still arm.
ZERO_ACTION_BOUND = 0.3
ZERO_ACTION_EXEMPT = {"reacher"}
# Per-task TD3 settings; everything else is the rl=td3 defaults. All start learning after
# Fujimoto et al.'s 10000 uniform steps (the official code's default is now 25000). The four
# larger tasks use their minibatch of 100 (not 256): on two CPU cores the update is
# FLOP-bound, so this trains ~2x the env steps in the same hours.
START = {"rl.start_steps": 10_000}
TRAINING = {
    "hopper": {"total_steps": 1_000_000, **START},
    "reacher": {"total_steps": 200_000, **START},
    "halfcheetah": {"total_steps": 1_000_000, "rl.batch_size": 100, **START},
    "walker2d": {"total_steps": 1_000_000, "rl.batch_size": 100, **START},
    "ant": {"total_steps": 1_000_000, "rl.batch_size": 100, **START},
    # RL Baselines3 Zoo's TD3 settings for this task (they walk to the end of the course): the
    # defaults stood still at 290k steps. Minibatch 100 as above. At 1M steps the best policy
    # still fell in 3 of 20 episodes (246.8), so it trains on to 1.5M.
    "bipedalwalker": {
        "total_steps": 1_500_000,
        "rl.batch_size": 100,
        **START,
        "rl.gamma": 0.98,
        "rl.lr": 1e-3,
        "rl.buffer_size": 200_000,
        "rl.hidden_sizes": [400, 300],
    },  # fmt: skip
}


def expert_config(overrides: list[str]) -> DictConfig:
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=["reward=env", "rl=td3", *overrides])
    if env_kwargs(cfg.env):  # demonstrations hold the task's own observation (recorded_features)
        raise ValueError(
            f"experts train and record on {cfg.env.id} as gymnasium makes it, but this env "
            f"option sets env.kwargs {env_kwargs(cfg.env)}: use the task's own option"
        )
    folder = demonstrations.folder_for(cfg.env.name, cfg.demonstrations.root)
    defaults = {
        "total_steps": 1_000_000,
        **TRAINING.get(cfg.env.name, {}),
        "eval.interval": 10_000,
        "output_dir": str(folder / "training"),
        "eval.keep_policies": True,  # the candidates `record` chooses the expert from
        "checkpoint.portable_dir": str(folder / STATE_DIR),
    }
    given = {o.split("=", 1)[0].lstrip("+") for o in overrides}
    for key, value in defaults.items():
        if key not in given:
            OmegaConf.update(cfg, key, value)
    return cfg


def build_actor(cfg: DictConfig, env) -> TD3:
    return TD3(cfg.rl, env.observation_space.shape[0], env.action_space, torch.device("cpu"))


def rollout_episodes(cfg: DictConfig, policy: Policy, episodes: int, seed: int) -> list:
    """`episodes` full episodes as TensorDicts, episode i from env seed `seed + i`, in an env
    of their own: Box2D keeps state across resets (BipedalWalker's world), so in a shared env
    each result would depend on what ran in it before."""
    env = make_env(cfg.env)
    collector = Collector([env], torch.device("cpu"))
    out = []
    for i in range(episodes):
        collector.reset([seed + i])
        out.append(collector.collect(cfg.env.max_episode_steps, policy, until_done=True)[0])
    env.close()
    return out


def episode_return(episode) -> float:
    return episode["next", "reward"].sum().item()


def measure_anchors(cfg: DictConfig, action_space, expert_return: float) -> dict:
    """Random and zero-action returns over their own episode seeds, and the zero-action
    policy's normalized score against the random and expert returns."""
    torch.manual_seed(RECORD_SEED)  # as when the anchors were first recorded after the expert
    random = rollout_episodes(
        cfg, random_policy(action_space), RANDOM_EPISODES, RECORD_SEED + EPISODES
    )
    zero = rollout_episodes(
        cfg, zero_policy(action_space), ZERO_EPISODES, RECORD_SEED + EPISODES + RANDOM_EPISODES
    )
    random_returns = [episode_return(e) for e in random]
    zero_returns = [episode_return(e) for e in zero]
    anchors = {
        "random_return_mean": float(np.mean(random_returns)),
        "expert_return_mean": expert_return,
    }
    return {
        "random_return_mean": anchors["random_return_mean"],
        "random_return_std": float(np.std(random_returns)),
        "random_episodes": RANDOM_EPISODES,
        "zero_action_return_mean": float(np.mean(zero_returns)),
        "zero_action_return_std": float(np.std(zero_returns)),
        "zero_action_episodes": ZERO_EPISODES,
        "zero_action_normalized_return": normalized(float(np.mean(zero_returns)), anchors),
    }


def best_checkpoint(cfg: DictConfig) -> Path:
    """The best-evaluated training policy: the committed copy, else the training folder's."""
    for folder in (cfg.checkpoint.portable_dir, cfg.output_dir):
        if folder and (Path(folder) / run_folder.BEST).exists():
            return Path(folder) / run_folder.BEST
    raise FileNotFoundError(
        f"no trained expert in {cfg.checkpoint.portable_dir} or {cfg.output_dir}: "
        f"run `python -m ail.experts train env={cfg.env.name}`"
    )


def candidate_policies(cfg: DictConfig) -> list[dict]:
    """best.pt, the last recorded expert (committed with the training state, so a fresh clone
    still has it) and the policies the training kept (`eval.keep_policies`), those of best.pt's
    training (lengthened or not): the SELECT_CANDIDATES of them with the highest training
    evaluations, best first."""
    recorded = Path(cfg.checkpoint.portable_dir) / EXPERT_SNAPSHOT
    kept = sorted((Path(cfg.output_dir) / run_folder.POLICIES).glob("*.pt"))
    paths = [best_checkpoint(cfg), *([recorded] if recorded.exists() else []), *kept]
    states = [(path, formats.load(path)) for path in paths]
    training = states[0][1]["config"]  # best.pt's: policies of other trainings are not its
    by_step = {}
    for path, state in states:
        if set(differing_keys(state["config"], training)) <= {"total_steps"}:
            by_step.setdefault(state["counters"]["steps"], state)
        else:
            print(f"not a candidate: {path} comes from another training", flush=True)
    ranked = sorted(by_step.values(), key=lambda state: state["eval_return"], reverse=True)
    return ranked[:SELECT_CANDIDATES]


def check_shipped_is_a_candidate(folder: Path, candidates: list[dict]) -> None:
    """Recording again must be able to choose the expert the folder ships: where that policy's
    training step is not among the candidates (a clone without the training's kept policies,
    recorded before `expert.pt` was committed), a recording would ship another policy."""
    if not (folder / demonstrations.METADATA_FILE).exists():
        return
    shipped = demonstrations.read_metadata(folder)["training_steps"]
    steps = sorted(int(state["counters"]["steps"]) for state in candidates)
    if shipped not in steps:
        raise ValueError(
            f"{folder} ships the expert of training step {shipped}, which is not among the "
            f"candidates (steps {', '.join(map(str, steps))}): recording now would ship another "
            f"policy; add replace=true to do that"
        )


def select_expert(cfg: DictConfig, env, candidates: list[dict]) -> tuple[TD3, dict, list[dict]]:
    """An actor holding the candidate policy with the highest mean return over
    SELECT_EPISODES episodes from seed SELECT_SEED; that candidate; and each candidate's step,
    training evaluation and selection return (none where there is only one candidate)."""
    learner = build_actor(cfg, env)
    if len(candidates) == 1:
        learner.load_policy_state_dict(candidates[0]["policy"])
        return learner, candidates[0], []
    scored = []
    for state in candidates:
        learner.load_policy_state_dict(state["policy"])
        episodes = rollout_episodes(
            cfg, learner.acting_policy(explore=False), SELECT_EPISODES, SELECT_SEED
        )
        mean = float(np.mean([episode_return(e) for e in episodes]))
        step = int(state["counters"]["steps"])
        print(f"candidate at step {step}: evaluated {state['eval_return']:.1f} in training, "
              f"{mean:.1f} over {SELECT_EPISODES} selection episodes", flush=True)  # fmt: skip
        scored.append({"step": step, "eval_return": float(state["eval_return"]),
                       "selection_return": mean})  # fmt: skip
    chosen = max(range(len(candidates)), key=lambda i: scored[i]["selection_return"])
    learner.load_policy_state_dict(candidates[chosen]["policy"])
    return learner, candidates[chosen], scored


def record(cfg: DictConfig, replace: bool = False) -> dict:
    """Roll out the chosen training policy (`select_expert`) for 20 episodes; write the
    demonstrations and the normalization anchors. Without `replace`, only where the expert the
    folder ships is among the candidates."""
    folder = demonstrations.folder_for(cfg.env.name, cfg.demonstrations.root)
    candidates = candidate_policies(cfg)
    if not replace:
        check_shipped_is_a_candidate(folder, candidates)
    env = make_env(cfg.env)
    learner, state, selection = select_expert(cfg, env, candidates)
    expert = rollout_episodes(cfg, learner.acting_policy(explore=False), EPISODES, RECORD_SEED)

    def cat(key):
        return torch.cat([e[key] for e in expert]).numpy()

    arrays = {
        "observations": cat("observation").astype(np.float32),
        "actions": cat("action").astype(np.float32),
        "next_observations": cat(("next", "observation")).astype(np.float32),
        "rewards": cat(("next", "reward")).reshape(-1).astype(np.float32),
        "terminated": cat(("next", "terminated")).reshape(-1).astype(bool),
        "truncated": cat(("next", "truncated")).reshape(-1).astype(bool),
        "episode_lengths": np.array([e.shape[0] for e in expert], dtype=np.int64),
    }
    returns = [episode_return(e) for e in expert]
    metadata = {
        "env_id": cfg.env.id,
        "env_name": cfg.env.name,
        "obs_dim": int(arrays["observations"].shape[1]),
        "action_dim": int(arrays["actions"].shape[1]),
        "episodes": EPISODES,
        "expert_return_mean": float(np.mean(returns)),
        "expert_return_std": float(np.std(returns)),
        "expert_length_mean": float(arrays["episode_lengths"].mean()),
        "episode_returns": returns,
        **measure_anchors(cfg, env.action_space, float(np.mean(returns))),
        "training_steps": int(state["counters"]["steps"]),
        "checkpoint_eval_return": float(state["eval_return"]),
        "seed": int(cfg.seed),
        "record_seed": RECORD_SEED,
        "selection": {"episodes": SELECT_EPISODES, "seed": SELECT_SEED, "candidates": selection},
        "algorithm": "td3",
        "rl": OmegaConf.to_container(cfg.rl),
        "versions": library_versions(),
    }
    metadata = demonstrations.save(folder, arrays, metadata)
    actor = {"actor": learner.actor.state_dict(), "rl": metadata["rl"], "env_id": cfg.env.id}
    atomic_torch_save(formats.stamped(actor), folder / ACTOR_FILE)
    atomic_torch_save(state, Path(cfg.checkpoint.portable_dir) / EXPERT_SNAPSHOT)
    env.close()
    return metadata


def update_anchors(cfg: DictConfig) -> dict:
    """Re-measure the anchors of shipped demonstrations (the recording is kept as it is)."""
    folder = demonstrations.folder_for(cfg.env.name, cfg.demonstrations.root)
    metadata = demonstrations.read_metadata(folder)
    env = make_env(cfg.env)
    metadata |= measure_anchors(cfg, env.action_space, metadata["expert_return_mean"])
    env.close()
    demonstrations.write_metadata(folder, metadata)
    return metadata


def evaluate(cfg: DictConfig, episodes: int) -> float:
    """Mean return of the shipped actor over `episodes` deterministic episodes."""
    folder = demonstrations.folder_for(cfg.env.name, cfg.demonstrations.root)
    path = folder / ACTOR_FILE
    if not path.exists():
        raise FileNotFoundError(f"no shipped actor at {path}: record it first")
    state = formats.load(path)
    OmegaConf.update(cfg, "rl", state["rl"], merge=True)
    env = make_env(cfg.env)
    learner = build_actor(cfg, env)
    learner.load_policy_state_dict(state)
    episodes_run = rollout_episodes(
        cfg, learner.acting_policy(explore=False), episodes, RECORD_SEED
    )
    returns = [episode_return(e) for e in episodes_run]
    env.close()
    return float(np.mean(returns))


def main(argv: list[str]) -> int:
    """The command line; bad input ends in one `error:` line and exit code 1."""
    commands = ("train", "record", "anchors", "evaluate")
    if not argv or argv[0] not in commands:
        given = f" (got {argv[0]!r})" if argv else ""
        usage = "python -m ail.experts <command> env=<name> [key=value ...]"
        print(
            f"error: the first argument is one of {', '.join(commands)}{given}; usage: {usage}",
            file=sys.stderr,
        )
        return 1
    try:
        run_command(argv[0], argv[1:])
    except (FileNotFoundError, ValueError, HydraException, OmegaConfBaseException) as err:
        print(f"error: {one_line(err)}", file=sys.stderr)
        return 1
    return 0


def command_options(overrides: list[str], name: str) -> list[str]:
    """The values of the `name=...` items, taken out of `overrides`: options of the command,
    not of the config."""
    items = [o for o in overrides if o.startswith(f"{name}=")]
    for item in items:
        overrides.remove(item)
    return [item.split("=", 1)[1] for item in items]


def run_command(command: str, overrides: list[str]) -> None:
    episodes = 5
    for value in command_options(overrides, "episodes"):
        if not value.isdigit() or int(value) < 1:
            raise ValueError(f"episodes must be a positive integer, got {value!r}")
        episodes = int(value)
    replace = False
    for value in command_options(overrides, "replace"):
        if value not in ("true", "false"):
            raise ValueError(f"replace must be true or false, got {value!r}")
        replace = value == "true"
    cfg = expert_config(overrides)
    if command == "train":
        validate(cfg)
        summary = train(cfg, overrides)
        print(f"final_return={summary['final_return']:.1f}")
    elif command == "record":
        metadata = record(cfg, replace)
        folder = demonstrations.folder_for(cfg.env.name, cfg.demonstrations.root)
        print(
            f"recorded {EPISODES} episodes to {folder}: "
            f"expert {metadata['expert_return_mean']:.1f} +- {metadata['expert_return_std']:.1f}, "
            f"random {metadata['random_return_mean']:.1f}, zero-action "
            f"{metadata['zero_action_return_mean']:.1f} "
            f"(normalized {metadata['zero_action_normalized_return']:.3f})"
        )
    elif command == "anchors":
        metadata = update_anchors(cfg)
        print(
            f"{cfg.env.name}: random {metadata['random_return_mean']:.1f}, zero-action "
            f"{metadata['zero_action_return_mean']:.1f} "
            f"(normalized {metadata['zero_action_normalized_return']:.3f})"
        )
    else:
        print(f"mean_return={evaluate(cfg, episodes):.2f}")


if __name__ == "__main__":
    exit_with(lambda: main(sys.argv[1:]))

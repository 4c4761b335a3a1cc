"""Watch what a run learned: its best (or last) policy's returns, and a video of an episode.

    python -m ail.evaluate runs/hopper/positive_log/2026-12-14_21-00-00 episodes=5
    python -m ail.evaluate multirun/table1/env=hopper,reward=sqrt,seed=0 policy=last video=true
    python -m ail.evaluate experts/walker2d episodes=20       # a shipped expert

Prints each episode's return and length (with the reward terms the task reports, e.g. MuJoCo's
reward_forward and reward_ctrl: what the return is made of), the mean, and the normalized
return against the task's expert and random anchors. `video=true` writes the first episode
as an mp4 (MuJoCo renders offscreen through EGL: MUJOCO_GL=egl is set unless another backend
is chosen).
"""

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from ail import CONF_DIR, compat, demonstrations, formats, run_folder
from ail.cli import exit_with
from ail.config import ConfigError, load_saved, register_configs
from ail.envs import Policy, make_env, run_episodes
from ail.learners import make_learner
from ail.metrics import normalized
from ail.normalization import ObservationNormalizer

# Episodes of seeds that neither recorded an expert nor chose it (ail.experts: 20000-20059 and
# 30000-30019): on those an expert's mean would be the best of its candidates', biased up.
EVAL_SEED = 40_000


class EvaluateError(ValueError):
    """The folder holds no policy to evaluate, or an option is wrong."""


@dataclass
class Loaded:
    cfg: DictConfig  # the run's config (for an expert: its task with the expert's TD3)
    policy_state: dict  # what `load_policy_state_dict` takes
    obs_normalizer: dict | None
    what: str  # which policy, in words


def load(folder: Path, which: str) -> Loaded:
    """The policy of a run folder (best.pt, or checkpoint.pt for `last` and where a run has
    no best.pt yet) or of a shipped expert folder (actor.pt, its one policy)."""
    folder = Path(folder)
    if (folder / "actor.pt").exists() and (folder / demonstrations.METADATA_FILE).exists():
        if which != "best":
            raise EvaluateError(
                f"{folder} is an expert's folder, whose one policy is actor.pt: policy={which} "
                "is for run folders"
            )
        state = formats.load(folder / "actor.pt")
        meta = demonstrations.read_metadata(folder)
        register_configs()
        with initialize_config_dir(str(CONF_DIR), version_base=None):
            cfg = compose("config", overrides=[f"env={meta['env_name']}", "rl=td3", "reward=env"])
        OmegaConf.update(cfg, "rl", state["rl"], merge=True)
        return Loaded(cfg, {"actor": state["actor"]}, None, f"the shipped {folder.name} expert")
    if not (folder / run_folder.CONFIG).exists():
        raise EvaluateError(
            f"{folder} is neither a run folder ({run_folder.CONFIG}) nor an expert's"
        )
    cfg = load_saved(folder / run_folder.CONFIG)
    if which == "best" and (folder / run_folder.BEST).exists():
        state = formats.load(folder / run_folder.BEST)
        step = state["counters"]["steps"]
        return Loaded(
            cfg, state["policy"], state["obs_normalizer"], f"the best policy (step {step})"
        )
    if not (folder / run_folder.CHECKPOINT).exists():
        raise EvaluateError(
            f"{folder} has no {run_folder.BEST} or {run_folder.CHECKPOINT} to evaluate"
        )
    state = formats.load(folder / run_folder.CHECKPOINT, mmap=True)
    step = state["counters"]["steps"]
    return Loaded(
        cfg, state["learner"], state["obs_normalizer"], f"the last checkpoint (step {step})"
    )


def acting_policy(loaded: Loaded, env) -> Policy:
    obs_dim = env.observation_space.shape[0]
    absorbing = bool(loaded.cfg.absorbing)
    normalizer = ObservationNormalizer(obs_dim - absorbing, absorbing=absorbing)
    if loaded.obs_normalizer is not None:
        normalizer.load_state_dict(loaded.obs_normalizer)
    learner = make_learner(loaded.cfg, obs_dim, env.action_space, normalizer, torch.device("cpu"))
    learner.load_policy_state_dict(loaded.policy_state)
    return learner.acting_policy(explore=False)


def lighten_rendering(env) -> None:
    """MuJoCo's offscreen renderer without multisampling, shadows, reflections or skybox:
    8x the frames per second on a software renderer (EGL through Mesa, 480x480: measured
    9.8 -> 79 fps on hopper) at the same frame size; call before the first `render`."""
    import mujoco

    base = env.unwrapped
    if not isinstance(getattr(base, "model", None), mujoco.MjModel):
        return  # Box2D renders with pygame
    base.model.vis.quality.offsamples = 0  # read when the render context is made
    base.model.vis.quality.shadowsize = 0
    scene = compat.offscreen_scene(base.mujoco_renderer)  # made here, with the context
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                 mujoco.mjtRndFlag.mjRND_SKYBOX):  # fmt: skip
        scene.flags[flag] = 0


class RewardTerms(gym.Wrapper):
    """Sums, per episode, the reward terms the task reports in `info` (`reward_*`: MuJoCo's
    reward_forward, reward_ctrl, reward_contact, reward_survive...), which add up to its return."""

    PREFIX = "reward_"

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.episodes: list[dict[str, float]] = []
        self._sums: dict[str, float] = {}

    def reset(self, **kwargs):
        self._sums = {}
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        for name, value in info.items():
            if name.startswith(self.PREFIX):
                self._sums[name] = self._sums.get(name, 0.0) + float(value)
        if terminated or truncated:
            self.episodes.append(self._sums)
            self._sums = {}
        return obs, reward, terminated, truncated, info


class FrameLog(list):
    """The frames of a video, with a progress line every `every` frames on stderr."""

    def __init__(self, every: int = 200):
        super().__init__()
        self.every = every
        self.start = time.perf_counter()

    def append(self, frame) -> None:
        super().append(frame)
        if len(self) % self.every == 0:
            rate = len(self) / (time.perf_counter() - self.start)
            print(f"rendering: {len(self)} frames ({rate:.0f} frames/s)", file=sys.stderr)


def evaluate(
    folder: Path, episodes: int = 5, which: str = "best", video: Path | None = None
) -> dict:
    """Run the policy for `episodes` deterministic episodes; returns the per-episode returns
    and lengths, each episode's reward terms (`RewardTerms`) and their means over episodes, the
    mean return, the normalized mean, and where the video went."""
    loaded = load(folder, which)
    cfg = loaded.cfg
    render = {}
    if video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        render = {"render_mode": "rgb_array"}
        if "mujoco" in str(gym.spec(cfg.env.id).entry_point):
            render["camera_name"] = "track"  # follows the body; the default camera stays put
    env = RewardTerms(make_env(cfg.env, bool(cfg.absorbing), **render))
    frames = None
    if video is not None:
        lighten_rendering(env)
        frames = FrameLog()
    (returns,), (lengths,) = run_episodes(
        [env], acting_policy(loaded, env), episodes, EVAL_SEED, frames
    )
    if video is not None:
        import imageio.v2 as imageio

        video.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(video, frames, fps=env.metadata.get("render_fps", 30), macro_block_size=1)
    env.close()
    mean = float(np.mean(returns))
    anchors = demonstrations.anchors(cfg.env.name, OmegaConf.select(cfg, "demonstrations.root"))
    return {
        "what": loaded.what,
        "env": cfg.env.id,
        "returns": returns,
        "lengths": lengths,
        "terms": env.episodes,
        "mean_terms": {
            name: float(np.mean([terms[name] for terms in env.episodes if name in terms]))
            for name in dict.fromkeys(name for terms in env.episodes for name in terms)
        },
        "mean_return": mean,
        "normalized_return": normalized(mean, anchors),
        "video": video,
    }


def terms_text(terms: dict[str, float]) -> str:
    """' | reward_forward 4150.2, reward_ctrl -900.1' ('' for a task that reports none)."""
    return (
        " | " + ", ".join(f"{name} {value:.1f}" for name, value in terms.items()) if terms else ""
    )


OPTIONS = {"episodes": "5", "policy": "best", "video": "false"}


def main(argv: list[str]) -> int:
    # A sweep's job folders hold `=` in their names (env=hopper,seed=0): only an option's
    # name before the `=` makes the first argument an option.
    if not argv or argv[0].startswith("-") or argv[0].partition("=")[0] in OPTIONS:
        print(f"usage: python -m ail.evaluate <run or expert folder> "
              f"[{' '.join(f'{k}={v}' for k, v in OPTIONS.items())}]", file=sys.stderr)  # fmt: skip
        return 1
    folder, options = Path(argv[0]), dict(OPTIONS)
    try:
        for item in argv[1:]:
            key, sep, value = item.partition("=")
            if key not in OPTIONS or not sep:
                raise EvaluateError(f"unknown option {item!r} (options: {', '.join(OPTIONS)})")
            options[key] = value
        if not options["episodes"].isdigit() or int(options["episodes"]) < 1:
            raise EvaluateError(f"episodes must be a positive integer, got {options['episodes']!r}")
        if options["policy"] not in ("best", "last"):
            raise EvaluateError(f"policy must be best or last, got {options['policy']!r}")
        if options["video"] not in ("true", "false"):
            raise EvaluateError(f"video must be true or false, got {options['video']!r}")
        if not folder.is_dir():
            raise EvaluateError(f"{folder} is not a folder")
        video = None
        if options["video"] == "true":  # beside the run; an expert's outside experts/
            is_run = (folder / run_folder.CONFIG).exists()
            video = (
                run_folder.video_path(folder, options["policy"])
                if is_run
                else Path("runs") / run_folder.VIDEOS / f"{folder.name}-expert.mp4"
            )
        result = evaluate(folder, int(options["episodes"]), options["policy"], video)
    except (EvaluateError, ConfigError, demonstrations.DemonstrationError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"{result['env']}: {result['what']} of {folder}")
    episodes = zip(result["returns"], result["lengths"], result["terms"], strict=True)
    for i, (ret, length, terms) in enumerate(episodes):
        print(f"episode {i}: return {ret:.1f}, length {length}{terms_text(terms)}")
    if result["mean_terms"]:
        print(f"reward terms, mean over episodes{terms_text(result['mean_terms'])}")
    print(f"mean_return={result['mean_return']:.2f} normalized={result['normalized_return']:.3f}")
    if result["video"] is not None:
        print(f"video: {result['video']}")
    return 0


if __name__ == "__main__":
    exit_with(lambda: main(sys.argv[1:]))

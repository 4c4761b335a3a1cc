"""Environments: the gymnasium factory and the collection loop that steps an env with a policy.

Collection steps a plain gymnasium env and builds one TensorDict per batch. TorchRL's `GymEnv`
with its `Collector` spends about 0.7 ms of TensorDict work on each step (measured), five times
a Hopper step itself; everything after collection (buffers, GAE, losses) stays in TensorDicts.
"""

import functools
import logging
import time
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np
import torch
from tensordict import TensorDict

from ail import compat
from ail.absorbing import IndicatorObservation
from ail.config import EnvConfig, env_kwargs

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION  # everything that integration reads

log = logging.getLogger("ail.envs")


@functools.cache  # once a process: MuJoCo warns at every model it compiles
def log_mujoco_warning(message: str) -> None:
    """MuJoCo's warnings (gymnasium's HalfCheetah model uses a deprecated attribute) go to the
    log; MuJoCo's own handler would also append each to MUJOCO_LOG.TXT in the working folder,
    a file that a command refused by its checks must not leave behind."""
    log.warning("MuJoCo: %s", message)


mujoco.set_mju_user_warning(log_mujoco_warning)

# What to install when a simulator is missing, by the module gymnasium fails to import.
SIMULATOR_EXTRAS = {"Box2D": "'gymnasium[box2d]'", "mujoco": "'gymnasium[mujoco]' mujoco"}

# One observation per member [members, obs_dim] -> (actions [members, action_dim], extra
# per-step arrays to keep, each [members, ...]), in numpy: the envs speak numpy, and at one
# observation a member numpy is cheaper than torch.
Policy = Callable[[np.ndarray], tuple[np.ndarray, dict[str, np.ndarray]]]


def check_env(cfg: EnvConfig) -> None:
    """Fail in one line if gymnasium does not know `cfg.id`, its simulator is not installed,
    or it takes none of `cfg.kwargs`."""
    try:
        gym.spec(cfg.id)
    except gym.error.Error as err:
        raise ValueError(f"unknown gymnasium environment {cfg.id!r}: {err}") from None
    try:
        make_env(cfg).close()
    except (gym.error.DependencyNotInstalled, ImportError) as err:
        extra = next((p for m, p in SIMULATOR_EXTRAS.items() if m.lower() in str(err).lower()), "")
        hint = f": pip install {extra}" if extra else ""
        raise ValueError(
            f"{cfg.id} needs a simulator that is not installed{hint} ({err})"
        ) from None
    except TypeError as err:  # a keyword the env's constructor does not take
        raise ValueError(f"env.kwargs do not fit {cfg.id}: {err}") from None


def make_env(cfg: EnvConfig, absorbing: bool = False, **kwargs) -> gym.Env:
    """`cfg.id` made with `cfg.kwargs`, with its time limit (reached = truncated, not
    terminated); with `absorbing`, its observations end in the absorbing indicator (see
    `ail.absorbing`). `kwargs` go to `gym.make` too (e.g. a render mode)."""
    env = gym.make(cfg.id, max_episode_steps=cfg.max_episode_steps, **env_kwargs(cfg), **kwargs)
    return IndicatorObservation(env) if absorbing else env


def recorded_features(cfg: EnvConfig) -> tuple[int, list[int] | None]:
    """The size of the task's own observation (`gym.make(cfg.id)`, what demonstrations
    record) and its columns that `cfg`'s env observes, in order (None: all). The parts
    come from MuJoCo's `observation_structure` (e.g. Ant-v5's cfrc_ext, 0 numbers with
    `include_cfrc_ext_in_observation: false`) and are checked on a few steps of both envs:
    kwargs that change more than which parts are observed fail here, in one line."""
    if not env_kwargs(cfg):  # gymnasium's own env: what was recorded
        with gym.make(cfg.id) as own:
            return own.observation_space.shape[0], None
    with gym.make(cfg.id) as own, make_env(cfg) as run:
        recorded, observed = own.observation_space.shape[0], run.observation_space.shape[0]
        if recorded == observed:
            return recorded, None
        parts = [getattr(env.unwrapped, "observation_structure", None) for env in (own, run)]
        features, start = [], 0
        if parts[0] is not None and parts[1] is not None and parts[0].keys() == parts[1].keys():
            for part, size in parts[0].items():
                if part.startswith("skipped_"):  # positions left out of both observations
                    continue
                if parts[1][part] == size:
                    features += range(start, start + size)
                elif parts[1][part] != 0:
                    break  # a part resized: not a selection of recorded columns
                start += size
        if len(features) != observed or start != recorded or not observes(own, run, features):
            raise ValueError(
                f"env.kwargs {env_kwargs(cfg)} change {cfg.id}'s observation ({recorded} -> "
                f"{observed} numbers) in a way its recorded demonstrations cannot follow: they "
                "may only leave out parts of it"
            )
        return recorded, features


def observes(own: gym.Env, run: gym.Env, features: list[int], steps: int = 20) -> bool:
    """Whether `run` observes `own`'s `features` on a few random steps from one seed."""
    own_obs, _ = own.reset(seed=0)
    run_obs, _ = run.reset(seed=0)
    own.action_space.seed(0)
    for _ in range(steps):
        if not np.array_equal(own_obs[features], run_obs):
            return False
        action = own.action_space.sample()
        own_obs, *_ = own.step(action)
        run_obs, *_ = run.step(action)
    return True


class ActionBounds:
    """The action box, and the tanh map from unbounded preactivations onto it."""

    def __init__(self, space: gym.spaces.Box, device: torch.device):
        self.low = torch.as_tensor(space.low, dtype=torch.float32, device=device)
        self.high = torch.as_tensor(space.high, dtype=torch.float32, device=device)
        self.center = (self.high + self.low) / 2
        self.half_range = (self.high - self.low) / 2

    def squash(self, preactivation: torch.Tensor) -> torch.Tensor:
        return torch.addcmul(self.center, self.half_range, preactivation.tanh())

    def numpy_squash(self):
        """`squash` as a numpy function, for acting (the bounds never change)."""
        center, half_range = self.center.cpu().numpy(), self.half_range.cpu().numpy()
        return lambda preactivation: center + half_range * np.tanh(preactivation)

    def uniform(self, count: int) -> torch.Tensor:
        """`count` uniform actions from torch's global generator (`ail.experts` seeds it for the
        random-policy anchor); training draws nothing from it."""
        noise = torch.rand(count, *self.low.shape, device=self.low.device)
        return torch.addcmul(self.low, self.high - self.low, noise)


def random_policy(action_space: gym.spaces.Box) -> Policy:
    bounds = ActionBounds(action_space, torch.device("cpu"))
    return lambda obs: (bounds.uniform(len(obs)).numpy(), {})


def zero_policy(action_space: gym.spaces.Box) -> Policy:
    """Always the zero action: what doing nothing scores."""
    return lambda obs: (np.zeros((len(obs), *action_space.shape), dtype=np.float32), {})


def run_episodes(
    envs: list[gym.Env],
    policy: Policy,
    episodes: int,
    seed: int | None = None,
    frames: list | None = None,
) -> tuple[list[list[float]], list[list[int]]]:
    """Each member's returns and lengths of `episodes` full episodes in its own env, all
    members stepped together (one policy call per step): a plain gymnasium loop, no
    TensorDicts. Episode i starts from env seed `seed + i`, or where the env's generator is
    when `seed` is None. With `frames`, member 0's first episode's frames are appended."""
    members = len(envs)
    returns: list[list[float]] = [[] for _ in envs]
    lengths: list[list[int]] = [[] for _ in envs]
    first_obs = [env.reset(seed=None if seed is None else seed)[0] for env in envs]
    obs = np.asarray(first_obs, dtype=np.float32)
    totals, steps = np.zeros(members), np.zeros(members, dtype=np.int64)
    running = list(range(members))
    while running:
        if frames is not None and 0 in running and not returns[0]:
            frames.append(envs[0].render())
        actions, _ = policy(obs)
        for m in list(running):
            next_obs, reward, terminated, truncated, _ = envs[m].step(actions[m])
            totals[m] += float(reward)
            steps[m] += 1
            if terminated or truncated:
                returns[m].append(float(totals[m]))
                lengths[m].append(int(steps[m]))
                totals[m], steps[m] = 0.0, 0
                if len(returns[m]) == episodes:
                    running.remove(m)
                    continue
                episode = len(returns[m])
                next_obs, _ = envs[m].reset(seed=None if seed is None else seed + episode)
            obs[m] = next_obs
    return returns, lengths


def _time_limit(env: gym.Env) -> gym.wrappers.TimeLimit | None:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return env
        env = env.env
    return None


class ReplayMismatch(RuntimeError):
    """Re-playing an env's log did not lead to the observation it had when saved."""


class ActionLog(gym.Wrapper):
    """An env that keeps what it was given since it was made, its resets' seeds and every
    action, so that a fresh env given the same again ends where this one is: how a simulator
    whose state cannot be saved (Box2D) continues mid-episode after a resume. Box2D's world
    carries state across an env's resets, so the log runs from the env's making, not from its
    episode's start; the loop makes fresh envs at every checkpoint segment (`renew_envs`), so a
    training env's log holds at most a segment's steps, and an evaluation env's the segment's
    evaluation episodes (bipedalwalker's defaults: up to 25 evaluations of 5 episodes of 1600
    steps), all stepped again on a resume mid-segment."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.actions: np.ndarray | None = None  # of the first action's dtype, as it was given
        self.steps = 0
        self.resets: list[tuple[int, int | None]] = []  # (steps before it, seed)
        self.last_obs: np.ndarray | None = None

    def reset(self, *, seed=None, options=None):
        if options is not None:
            raise ValueError("ActionLog does not log reset options")
        self.resets.append((self.steps, seed))
        self.last_obs, info = self.env.reset(seed=seed)
        return self.last_obs, info

    def step(self, action):
        if self.actions is None:
            action = np.asarray(action)
            self.actions = np.empty((1024, *action.shape), action.dtype)
        elif self.steps == len(self.actions):
            self.actions = np.concatenate([self.actions, np.empty_like(self.actions)])
        self.actions[self.steps] = action
        self.steps += 1
        self.last_obs, *rest = self.env.step(action)
        return self.last_obs, *rest

    def state_dict(self) -> dict:
        return {
            "actions": None if self.actions is None else self.actions[: self.steps].copy(),
            "resets": list(self.resets),
            "obs": None if self.last_obs is None else np.array(self.last_obs, copy=True),
        }

    def replay(self, state: dict) -> None:
        """Give this env, fresh, what the saved one was given; fails (ReplayMismatch) unless
        it then observes what the saved one did."""
        if self.steps or self.resets:
            raise ValueError("an env replays its log only fresh, before any reset or step")
        actions = [] if state["actions"] is None else list(state["actions"])
        resets = iter(state["resets"])
        reset = next(resets, None)
        for step, action in enumerate([*actions, None]):
            while reset is not None and reset[0] == step:
                self.reset(seed=reset[1])
                reset = next(resets, None)
            if action is not None:
                self.step(action)
        saved = state["obs"]
        if saved is not None and not np.array_equal(self.last_obs, saved):
            error = float(np.max(np.abs(np.asarray(self.last_obs, np.float64) - saved)))
            raise ReplayMismatch(
                f"re-playing {self.spec.id if self.spec else 'the env'}'s "
                f"{len(actions)} logged steps ends {error:.3g} away from the saved "
                "observation: this simulator build does not repeat the one that saved the "
                "checkpoint"
            )


def is_mujoco(env: gym.Env) -> bool:
    """Whether `env` simulates with MuJoCo, whose state `env_state` saves as it is."""
    return isinstance(getattr(env.unwrapped, "model", None), mujoco.MjModel)


def make_resumable_env(cfg: EnvConfig, absorbing: bool = False) -> gym.Env:
    """`make_env`, as the training loop makes its envs: one whose state `env_state` can save
    mid-episode, MuJoCo's directly and any other simulator's through its `ActionLog`."""
    env = make_env(cfg, absorbing)
    return env if is_mujoco(env) else ActionLog(env)


def env_state(env: gym.Env) -> dict | None:
    """What continues an env exactly where it is: MuJoCo's integration state (positions,
    velocities, actuators, the solver's warm start, time), the time limit's step count and the
    env's generator; an `ActionLog`'s log; None for any other env whose state cannot be saved,
    and for a MuJoCo env where gymnasium's time limit hides its count (`compat.elapsed_steps`)."""
    if isinstance(env, ActionLog):
        return {"replay": env.state_dict()}
    if not is_mujoco(env):
        return None
    limit = _time_limit(env)
    try:
        elapsed = None if limit is None else compat.elapsed_steps(limit)
    except compat.MissingPrivateAPI:
        return None
    base = env.unwrapped
    physics = np.empty(mujoco.mj_stateSize(base.model, STATE_SPEC))
    mujoco.mj_getState(base.model, base.data, physics, STATE_SPEC)
    return {
        "physics": physics,
        "elapsed_steps": elapsed,
        "rng": base.np_random.bit_generator.state,
    }


def load_env_state(env: gym.Env, state: dict) -> None:
    """Put an env (made by `make_resumable_env`, fresh for a log) where `env_state` saw it."""
    if "replay" in state:
        env.replay(state["replay"])
        return
    env.reset()  # the wrappers' bookkeeping of a started episode
    base = env.unwrapped
    mujoco.mj_setState(base.model, base.data, state["physics"], STATE_SPEC)
    limit = _time_limit(env)
    if limit is not None:
        compat.set_elapsed_steps(limit, state["elapsed_steps"])
    base.np_random.bit_generator.state = state["rng"]


class Collector:
    """Transitions of each member's env in time order, carried across calls (episodes span
    batches); all envs step together, one policy call per step.

    A batch [members, frames] holds "observation", "action", the policy's extras, and under
    "next": "observation", "reward", "terminated", "truncated", "done", "episode_reward" (the
    true return so far) and "step_count"; per-step scalars have a trailing dim of 1.
    """

    def __init__(self, envs: list[gym.Env], device: torch.device):
        self.envs = envs
        self.device = device
        self.policy_seconds = 0.0  # time inside the policy, for the benchmark's breakdown
        self.obs: np.ndarray | None = None

    def reset(self, seeds: list[int | None] | None = None) -> None:
        """Start a new episode in every env (seeding member m's generator with `seeds[m]`)."""
        seeds = seeds or [None] * len(self.envs)
        first = [env.reset(seed=s)[0] for env, s in zip(self.envs, seeds, strict=True)]
        self.obs = np.asarray(first, dtype=np.float32)
        self.episode_return = np.zeros(len(self.envs))
        self.episode_length = np.zeros(len(self.envs), dtype=np.int64)

    def collect(self, frames: int, policy: Policy, until_done: bool = False) -> TensorDict:
        """The next `frames` transitions of every member; with `until_done` (a population of
        one), fewer if the episode ends first."""
        if until_done and len(self.envs) != 1:
            raise ValueError("until_done stops one member's episode, not a population's")
        if self.obs is None:
            self.reset()
        members, obs_dim = self.obs.shape
        action_dim = self.envs[0].action_space.shape[0]
        obs = np.empty((members, frames, obs_dim), np.float32)
        next_obs = np.empty((members, frames, obs_dim), np.float32)
        actions = np.empty((members, frames, action_dim), np.float32)
        rewards = np.empty((members, frames), np.float32)
        returns = np.empty((members, frames), np.float32)
        lengths = np.empty((members, frames), np.int64)
        terminated = np.zeros((members, frames), bool)
        truncated = np.zeros((members, frames), bool)
        extras: dict[str, list[np.ndarray]] = {}
        for t in range(frames):
            start = time.perf_counter()
            actions[:, t], extra = policy(self.obs)
            self.policy_seconds += time.perf_counter() - start
            for key, value in extra.items():
                extras.setdefault(key, []).append(value)
            obs[:, t] = self.obs
            for m, env in enumerate(self.envs):
                step_obs, reward, terminated[m, t], truncated[m, t], _ = env.step(actions[m, t])
                next_obs[m, t] = step_obs
                self.episode_return[m] += float(reward)
                self.episode_length[m] += 1
                rewards[m, t] = reward
                returns[m, t], lengths[m, t] = self.episode_return[m], self.episode_length[m]
                if terminated[m, t] or truncated[m, t]:
                    self.obs[m] = env.reset()[0]
                    self.episode_return[m], self.episode_length[m] = 0.0, 0
                else:
                    self.obs[m] = step_obs
            if until_done and (terminated[0, t] or truncated[0, t]):
                frames = t + 1
                break

        def column(array):  # [members, frames, 1] scalars, as TorchRL writes them
            return torch.from_numpy(array[:, :frames]).unsqueeze(-1)

        return TensorDict(
            {
                "observation": torch.from_numpy(obs[:, :frames]),
                "action": torch.from_numpy(actions[:, :frames]),
                "next": {
                    "observation": torch.from_numpy(next_obs[:, :frames]),
                    "reward": column(rewards),
                    "terminated": column(terminated),
                    "truncated": column(truncated),
                    "done": column(terminated | truncated),
                    "episode_reward": column(returns),
                    "step_count": column(lengths),
                },
                **{key: torch.from_numpy(np.stack(values, 1)) for key, values in extras.items()},
            },
            batch_size=[members, frames],
        ).to(self.device)

    def state_dict(self, member: int) -> dict | None:
        """Member `member`'s env and episode where they are (`env_state`), so a run resumes
        mid-episode; None where the env cannot be saved."""
        env = env_state(self.envs[member])
        if env is None or self.obs is None:
            return None
        return {
            "env": env,
            "obs": self.obs[member].copy(),
            "episode_return": float(self.episode_return[member]),
            "episode_length": int(self.episode_length[member]),
        }

    def load_state_dict(self, states: list[dict]) -> None:
        """Every member's env and episode from its `state_dict`."""
        for env, state in zip(self.envs, states, strict=True):
            load_env_state(env, state["env"])
        self.obs = np.stack([state["obs"] for state in states]).astype(np.float32)
        self.episode_return = np.array([state["episode_return"] for state in states])
        self.episode_length = np.array([state["episode_length"] for state in states], np.int64)

    def close(self) -> None:
        for env in self.envs:
            env.close()

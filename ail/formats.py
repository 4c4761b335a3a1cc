"""The format of what the framework saves with torch: a run's checkpoint.pt, its evaluated
policies (best.pt, policies/<step>.pt, an expert's expert.pt) and a shipped expert's actor.pt.

Each file holds `format` (FORMAT when saved by this code, `stamped`). `load` reads any file of
an older format and upgrades it, one format at a time, to the current one, so the rest of the
code only ever sees the current layout; a file of a newer format than this code's, or one
whose upgrade would have to guess (a checkpoint without its member's generator state), fails
in one line.

Formats:
- 1, every file saved before formats were numbered: a TD3 actor in TorchRL's `MLP` layout
  (`<layer>.weight` [out, in]) in files saved before populations, statistics without a
  member dimension, a reward scaler's running return as a numpy array, counters without
  `discriminator_interval` or `batch_in_segment`, no `envs`;
- 2: the stacked layout of populations throughout (`ail.members`), every field present; a
  checkpoint's `segments` (what made each stretch of its steps, `ail.metrics.run_segments`)
  only in those saved since it was added: its absence reads as "not recorded" (a resume then
  records its earlier steps' provenance as None), not as an older format.
"""

from pathlib import Path

import torch

from ail.config import ConfigError

FORMAT = 2


class FormatError(ConfigError):
    """A saved file this code cannot read as it was meant."""


def stamped(state: dict) -> dict:
    """`state` as saved by this code: in the current format."""
    return state | {"format": FORMAT}


def load(path: Path, mmap: bool = False) -> dict:
    """The file at `path` in the current format (upgraded if older)."""
    return upgraded(torch.load(path, weights_only=False, mmap=mmap), path)


def upgraded(state: dict, where: Path | str) -> dict:
    """`state` (read from `where`) in the current format."""
    version = state.get("format", 1)
    if not isinstance(version, int) or version > FORMAT:
        raise FormatError(
            f"{where} is of format {version!r}, newer than this code's ({FORMAT}): update ail"
        )
    for step in range(version, FORMAT):
        state = UPGRADES[step](state, where)
    return state


# ------------------------------------------------------------------------------ 1 -> 2


def stacked_actor_state(state: dict) -> dict:
    """A TD3 actor's state dict in `StackedMLP`'s layout; one in TorchRL's `MLP` layout
    (`<layer>.weight` [out, in]) is converted."""
    if "weights.0" in state:
        return state
    linear = sorted({int(key.split(".")[0]) for key in state})
    converted = {f"weights.{i}": state[f"{n}.weight"].T[None] for i, n in enumerate(linear)}
    converted |= {f"biases.{i}": state[f"{n}.bias"][None, None] for i, n in enumerate(linear)}
    return converted


def stacked_actor_optimizer_state(state: dict) -> dict:
    """A TD3 actor's Adam state in `StackedMLP`'s parameter order (weights, then biases) and
    layout; one of TorchRL's `MLP` (weight, bias per layer, [out, in]) is converted."""
    moments = state["state"]
    if not moments or moments[0]["exp_avg"].dim() == 3:
        return state
    layers = len(moments) // 2
    order = [2 * i for i in range(layers)] + [2 * i + 1 for i in range(layers)]

    def stacked(tensor):  # contiguous: fused Adam misreads strided moments (measured)
        return (tensor.T[None] if tensor.dim() == 2 else tensor[None, None]).contiguous()

    converted = {
        new: {k: v if v.dim() == 0 else stacked(v) for k, v in moments[old].items()}
        for new, old in enumerate(order)
    }
    return {"state": converted, "param_groups": state["param_groups"]}


def member_statistics(state: dict) -> dict:
    """Running statistics (`RunningMeanStd` buffers, under any prefix) with a member
    dimension; ones saved without it are one member's."""
    state = dict(state)
    for key in [key for key in state if key.endswith("count") and state[key].dim() == 0]:
        prefix = key[: -len("count")]
        for name in ("mean", "var", "count"):
            state[prefix + name] = state[prefix + name].unsqueeze(0)
    return state


def stacked_learner_state(learner: dict) -> dict:
    """A learner's (or an evaluated policy's) state with its TD3 actor, target actor and the
    actor's optimizer in the stacked layout (PPO's has not changed)."""
    learner = dict(learner)
    for name in ("actor", "target_actor"):
        if name in learner:
            learner[name] = stacked_actor_state(learner[name])
    if "actor_optimizer" in learner:
        learner["actor_optimizer"] = stacked_actor_optimizer_state(learner["actor_optimizer"])
    return learner


def _from_1(state: dict, where) -> dict:
    state = dict(state)
    if "rl" in state and "actor" in state:  # a shipped expert's actor.pt
        state["actor"] = stacked_actor_state(state["actor"])
        return state | {"format": 2}
    if "obs_normalizer" in state:
        state["obs_normalizer"] = member_statistics(state["obs_normalizer"])
    if "policy" in state:  # an evaluated policy (best.pt, policies/, expert.pt)
        state["policy"] = stacked_learner_state(state["policy"])
        return state | {"format": 2}
    if "member" not in state["rng"]:
        raise FormatError(
            f"{where} holds no generator state of its member: a resume of it could not be "
            "reproduced (migrate it with ail.formats.with_member_generator)"
        )
    state["learner"] = stacked_learner_state(state["learner"])
    if state.get("discriminator") is not None:
        disc = dict(state["discriminator"])
        disc["net"] = member_statistics(disc["net"])
        state["discriminator"] = disc
    if state.get("reward_scaler") is not None:
        scaler = dict(state["reward_scaler"])
        scaler["stats"] = member_statistics(scaler["stats"])
        running = scaler["running_return"]
        running = torch.as_tensor(running, dtype=torch.float64)  # a numpy value before
        scaler["running_return"] = torch.atleast_1d(running)
        state["reward_scaler"] = scaler
    state["counters"] = {"discriminator_interval": 0, "batch_in_segment": 0} | state["counters"]
    state.setdefault("envs", None)
    return state | {"format": 2}


UPGRADES = {1: _from_1}


def with_member_generator(state: dict, generator_state: torch.Tensor) -> dict:
    """A format-1 checkpoint saved before populations, which holds no generator state of its
    member, given one: the state its resumes used (a generator seeded from the run's seed and
    left where building the networks put it). The one-off migration of such files."""
    if "member" in state["rng"]:
        raise FormatError("the checkpoint holds its member's generator state already")
    return state | {"rng": state["rng"] | {"member": generator_state}}

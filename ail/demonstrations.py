"""Expert demonstrations on disk: `experts/<env>/demonstrations.npz` plus `metadata.json`.

The npz holds flat float32/bool arrays, one row per transition, episodes back to back:
  observations [N, obs_dim], actions [N, act_dim], next_observations [N, obs_dim],
  rewards [N], terminated [N], truncated [N], episode_lengths [E] (int64, sum = N).
Load it with plain numpy: `np.load(path)`. `metadata.json` records the task, library versions,
the expert's and a random policy's returns (the normalization anchors) and the file's sha256.
"""

import json
import zipfile
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ail import EXPERTS_DIR
from ail import members as members_
from ail.files import atomic_write_bytes, sha256_of

DATA_FILE = "demonstrations.npz"
METADATA_FILE = "metadata.json"
ARRAYS = (
    "observations",
    "actions",
    "next_observations",
    "rewards",
    "terminated",
    "truncated",
    "episode_lengths",
)


class DemonstrationError(ValueError):
    """Expert data missing, corrupt, or not matching the run's task."""


SELECTIONS = ("random", "first")
SELECTION_STREAM = 7  # the seed stream of trajectory selection and subsampling offsets


@dataclass
class Demonstrations:
    observations: torch.Tensor
    actions: torch.Tensor
    metadata: dict
    trajectories: list[int]  # which recorded episodes, in the order drawn
    returns: list[float]  # their recorded returns, in the same order

    def describe(self) -> str:
        """Which recorded episodes a run imitates and what they scored: a drawn set can hold an
        expert's failed episode, which its mean over all recorded ones (the anchor) hides."""
        anchor = self.metadata.get("expert_return_mean")
        of_all = f"; the anchor, over all recorded: {anchor:.1f}" if anchor is not None else ""
        returns = ", ".join(f"{r:.1f}" for r in self.returns)
        return (
            f"recorded trajectories {self.trajectories}, returns {returns} "
            f"(mean {np.mean(self.returns):.1f}{of_all})"
        )

    def __len__(self) -> int:
        return self.observations.shape[0]

    def to(self, device: torch.device) -> "Demonstrations":
        return replace(
            self, observations=self.observations.to(device), actions=self.actions.to(device)
        )


def member_batches(
    datasets: list[Demonstrations], batch_size: int, count: int, gens: list[torch.Generator]
):
    """`count` batches of (obs, action) [members, batch, ...], member m's from shuffled passes
    over its own data (`datasets[m]`) drawn with gens[m] (`ail.members.shuffled_batches`)."""
    sizes = [len(data) for data in datasets]
    if min(sizes) < batch_size and count > 0:
        raise DemonstrationError(
            f"{min(sizes)} demonstration samples make no batch of {batch_size}"
        )
    device = datasets[0].observations.device  # every member's data is on the run's device
    for idx in members_.shuffled_batches(gens, sizes, batch_size, count):
        rows = list(zip(datasets, idx.to(device), strict=True))  # one transfer per batch
        yield (
            torch.stack([data.observations[i] for data, i in rows]),
            torch.stack([data.actions[i] for data, i in rows]),
        )


def save(folder: Path, arrays: dict[str, np.ndarray], metadata: dict) -> dict:
    """Write the npz and its metadata (with the npz's sha256); returns the metadata written."""
    folder = Path(folder)
    missing = set(ARRAYS) - set(arrays)
    if missing:
        raise DemonstrationError(f"cannot save demonstrations: arrays missing {sorted(missing)}")
    atomic_write_bytes(folder / DATA_FILE, lambda f: np.savez_compressed(f, **arrays))
    metadata = {**metadata, "data_file": DATA_FILE, "sha256": sha256_of(folder / DATA_FILE)}
    write_metadata(folder, metadata)
    return metadata


def write_metadata(folder: Path, metadata: dict) -> None:
    text = json.dumps(metadata, indent=2, sort_keys=True).encode()
    atomic_write_bytes(Path(folder) / METADATA_FILE, lambda f: f.write(text))


def folder_for(env_name: str, root: str | Path | None = None) -> Path:
    """experts/<env_name>, or <root>/<env_name> when a root is given."""
    return Path(root or EXPERTS_DIR) / env_name


def recorded_trajectories(folder: Path) -> int | None:
    """How many trajectories the folder's data holds (its `episode_lengths`, read alone and
    unverified: a cheap check of a run's `experts` before anything starts); None without
    readable data, which `load` then names."""
    try:
        with np.load(Path(folder) / DATA_FILE) as data:
            return len(data["episode_lengths"])
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error):
        return None  # unreadable (a truncated file): `load`'s checksum says so


def read_metadata(folder: Path) -> dict:
    path = Path(folder) / METADATA_FILE
    if not path.exists():
        raise DemonstrationError(
            f"no expert data at {path}: record it with "
            f"`python -m ail.experts record env={Path(folder).name}`"
        )
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DemonstrationError(f"{path} is not valid JSON ({err})") from None


def imitated_sha256(cfg, metadata: dict | None = None) -> str | None:
    """The sha256 of the expert data a run of `cfg` imitates: its task folder's, from
    `metadata` (what the run read) or read now. None on the environment's reward, which reads
    only the folder's anchors: an expert's own training records into that folder as it goes."""
    if cfg.reward.shape is None:
        return None
    if metadata is None:
        metadata = read_metadata(folder_for(cfg.env.name, cfg.demonstrations.root))
    return metadata.get("sha256")


def anchors(env_name: str, root: str | Path | None) -> dict | None:
    """The metadata of a task's expert folder, whose returns normalize a run's (see
    `ail.metrics.normalized`); None where the folder has none (a run on the true reward needs
    no demonstrations, and then reports raw returns only)."""
    try:
        return read_metadata(folder_for(env_name, root))
    except DemonstrationError:
        return None


def load_arrays(folder: Path, metadata: dict | None = None) -> dict[str, np.ndarray]:
    """All arrays of the npz, after checking the file against the metadata's checksum."""
    folder = Path(folder)
    metadata = metadata or read_metadata(folder)
    path = folder / metadata.get("data_file", DATA_FILE)
    if not path.exists():
        raise DemonstrationError(f"{path} is missing (its metadata.json is there)")
    found = sha256_of(path)
    if found != metadata.get("sha256"):
        raise DemonstrationError(
            f"{path} is corrupt: sha256 {found[:12]}… does not match the "
            f"{str(metadata.get('sha256'))[:12]}… in {METADATA_FILE}"
        )
    with np.load(path) as data:
        return {name: data[name] for name in ARRAYS}


def load(
    env_name: str,
    env_id: str,
    obs_dim: int,
    action_dim: int,
    num_trajectories: int,
    subsample: int = 1,
    root: str | Path | None = None,
    selection: str = "first",
    seed: int = 0,
    absorbing: bool = False,
    features: list[int] | None = None,
) -> Demonstrations:
    """`num_trajectories` recorded episodes (the first ones, or drawn at random), every
    `subsample`-th transition of each from an offset in [0, subsample), validated against the
    run's task (`obs_dim`: the recorded observation's size). The draws come from `seed` alone,
    so a resumed run gets the same data. `features`: the recorded observation's columns the
    run's env observes (`ail.envs.recorded_features`); None: all of them.

    With `absorbing` (see `ail.absorbing`), observations gain the indicator feature and each
    episode that terminated gains its absorbing sample (s_a, zero action) as one more
    transition after its last, subsampled like the others."""
    folder = folder_for(env_name, root)
    metadata = read_metadata(folder)
    where = folder / METADATA_FILE
    if metadata.get("env_id") != env_id:
        raise DemonstrationError(
            f"{where} is for {metadata.get('env_id')!r}, but the run's task is {env_id!r}"
        )
    for key, expected in (("obs_dim", obs_dim), ("action_dim", action_dim)):
        if metadata.get(key) != expected:
            raise DemonstrationError(
                f"{where}: {key} is {metadata.get(key)}, but {env_id} has {expected}"
            )
    if selection not in SELECTIONS:
        raise DemonstrationError(
            f"demonstrations.selection must be one of {SELECTIONS}, got {selection!r}"
        )
    if subsample < 1:
        raise DemonstrationError(f"demonstrations.subsample must be >= 1, got {subsample}")
    arrays = load_arrays(folder, metadata)
    lengths = arrays["episode_lengths"]
    available = len(lengths)
    if not 1 <= num_trajectories <= available:
        raise DemonstrationError(
            f"experts={num_trajectories}, but {folder / DATA_FILE} holds {available} trajectories"
        )
    rng = np.random.default_rng(np.random.SeedSequence([seed, SELECTION_STREAM]))
    chosen = (
        rng.permutation(available)[:num_trajectories]
        if selection == "random"
        else np.arange(num_trajectories)
    )
    offsets = rng.integers(0, subsample, size=num_trajectories)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    obs, act = arrays["observations"], arrays["actions"]
    if obs.shape[1] != obs_dim or act.shape[1] != action_dim:
        raise DemonstrationError(
            f"{folder / DATA_FILE}: arrays have obs/action sizes {obs.shape[1]}/{act.shape[1]}, "
            f"expected {obs_dim}/{action_dim}"
        )
    if features is not None:
        obs, obs_dim = obs[:, features], len(features)
    # Trajectory i's transitions are rows starts[i] + 0..L-1; with absorbing states, one that
    # terminated has one more, its absorbing sample: a row appended after all others.
    absorbing_row = len(obs)
    terminated = absorbing & arrays["terminated"][starts + lengths - 1].astype(bool)
    picked = []
    for i, offset in zip(chosen, offsets, strict=True):
        steps = np.arange(offset, lengths[i] + terminated[i], subsample)
        picked.append(np.where(steps < lengths[i], starts[i] + steps, absorbing_row))
    idx = np.concatenate(picked)
    if len(idx) == 0:
        raise DemonstrationError(
            f"demonstrations.subsample={subsample} keeps no transition of the trajectories "
            f"chosen (experts={num_trajectories}, at most {lengths[chosen].max()} steps each, "
            f"each from an offset drawn in [0, {subsample})): use a smaller subsample"
        )
    if absorbing:
        obs = np.concatenate([np.pad(obs, ((0, 0), (0, 1))), np.eye(1, obs_dim + 1, obs_dim)])
        act = np.concatenate([act, np.zeros((1, action_dim), act.dtype)])
    obs, act = obs[idx].astype(np.float32), act[idx]
    returns = np.add.reduceat(arrays["rewards"].astype(np.float64), starts)[chosen]
    return Demonstrations(
        torch.from_numpy(obs), torch.from_numpy(act), metadata, [int(i) for i in chosen],
        [float(r) for r in returns],
    )  # fmt: skip


def load_for_run(
    cfg, obs_dim: int, action_dim: int, features: list[int] | None = None
) -> Demonstrations:
    """The expert data the run `cfg` (a composed config) learns from: `load` with its env,
    `experts`, `demonstrations.*`, seed and `absorbing`."""
    return load(
        cfg.env.name, cfg.env.id, obs_dim, action_dim, cfg.experts, cfg.demonstrations.subsample,
        cfg.demonstrations.root, cfg.demonstrations.selection, cfg.seed, cfg.absorbing, features,
    )  # fmt: skip


def expert_samples(cfg) -> int | None:
    """How many expert samples the run `cfg`'s discriminator learns from (which sets its
    schedule, `ail.schedule`), read from the files alone; None without experts."""
    if cfg.reward.shape is None:
        return None
    metadata = read_metadata(folder_for(cfg.env.name, cfg.demonstrations.root))
    return len(load_for_run(cfg, metadata.get("obs_dim"), metadata.get("action_dim")))

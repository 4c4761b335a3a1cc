"""Expert demonstrations on disk: `experts/<env>/demonstrations.npz` plus `metadata.json`.

The npz holds flat float32/bool arrays, one row per transition, episodes back to back:
  observations [N, obs_dim], actions [N, act_dim], next_observations [N, obs_dim],
  rewards [N], terminated [N], truncated [N], episode_lengths [E] (int64, sum = N).
Load it with plain numpy: `np.load(path)`. `metadata.json` records the task, library versions,
the expert's and a random policy's returns (the normalization anchors) and the file's sha256.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ail import EXPERTS_DIR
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


@dataclass
class Demonstrations:
    observations: torch.Tensor
    actions: torch.Tensor
    metadata: dict

    def __len__(self) -> int:
        return self.observations.shape[0]

    def to(self, device: torch.device) -> "Demonstrations":
        return Demonstrations(self.observations.to(device), self.actions.to(device), self.metadata)

    def batches(self, batch_size: int, count: int, generator: torch.Generator | None = None):
        """`count` batches of (obs, action) drawn uniformly with replacement."""
        for _ in range(count):
            idx = torch.randint(len(self), (batch_size,), generator=generator)
            idx = idx.to(self.observations.device)
            yield self.observations[idx], self.actions[idx]


def save(folder: Path, arrays: dict[str, np.ndarray], metadata: dict) -> dict:
    """Write the npz and its metadata (with the npz's sha256); returns the metadata written."""
    folder = Path(folder)
    missing = set(ARRAYS) - set(arrays)
    if missing:
        raise DemonstrationError(f"cannot save demonstrations: arrays missing {sorted(missing)}")
    atomic_write_bytes(folder / DATA_FILE, lambda f: np.savez_compressed(f, **arrays))
    metadata = {**metadata, "data_file": DATA_FILE, "sha256": sha256_of(folder / DATA_FILE)}
    text = json.dumps(metadata, indent=2, sort_keys=True).encode()
    atomic_write_bytes(folder / METADATA_FILE, lambda f: f.write(text))
    return metadata


def folder_for(env_name: str, root: str | Path | None = None) -> Path:
    """experts/<env_name>, or <root>/<env_name> when a root is given."""
    return Path(root or EXPERTS_DIR) / env_name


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
) -> Demonstrations:
    """The first `num_trajectories` recorded episodes, every `subsample`-th transition of each,
    validated against the run's task."""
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
    arrays = load_arrays(folder, metadata)
    lengths = arrays["episode_lengths"]
    available = len(lengths)
    if not 1 <= num_trajectories <= available:
        raise DemonstrationError(
            f"experts={num_trajectories}, but {folder / DATA_FILE} holds {available} trajectories"
        )
    if subsample < 1:
        raise DemonstrationError(f"demonstrations.subsample must be >= 1, got {subsample}")
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    idx = np.concatenate(
        [np.arange(s, s + n)[::subsample] for s, n in zip(starts, lengths, strict=True)][
            :num_trajectories
        ]
    )
    obs, act = arrays["observations"][idx], arrays["actions"][idx]
    if obs.shape[1] != obs_dim or act.shape[1] != action_dim:
        raise DemonstrationError(
            f"{folder / DATA_FILE}: arrays have obs/action sizes {obs.shape[1]}/{act.shape[1]}, "
            f"expected {obs_dim}/{action_dim}"
        )
    return Demonstrations(torch.from_numpy(obs), torch.from_numpy(act), metadata)

"""Small file helpers: checksums and writes that never leave a half-written file."""

import hashlib
import os
import tempfile
from pathlib import Path

import torch


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def atomic_write_bytes(path: Path, write) -> None:
    """Write through `write(file)` into a temp file beside `path`, then rename over it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_torch_save(obj, path: Path) -> None:
    atomic_write_bytes(Path(path), lambda f: torch.save(obj, f))


def atomic_copy(source: Path, destination: Path) -> None:
    data = Path(source).read_bytes()
    atomic_write_bytes(Path(destination), lambda f: f.write(data))

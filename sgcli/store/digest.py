"""Digests of model weights, for the configurations hashed into the cache.

A backend that loads weights names them in its ``config()``, so that a cache
made with other weights is refused: a checkpoint file by its name, size and
the first hex digits of its SHA-256 (:func:`checkpoint_digest`), a model
given in memory by the SHA-256 of its tensors (:func:`state_sha256`).

These values are part of existing caches' config hashes: changing what they
hash, or how many digits they keep, makes every cache made with those weights
stale.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Mapping
from pathlib import Path

import torch

#: bytes read per ``update`` of a file's hash (memory only, not the digest)
_BLOCK = 1 << 22


@functools.lru_cache(maxsize=8)
def _file_sha256(path: str, size: int, mtime_ns: int, ctime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_BLOCK), b""):
            digest.update(block)
    return digest.hexdigest()


def file_sha256(path: Path | str) -> str:
    """Hex SHA-256 of a file's bytes (remembered per path, size, modification and change time:
    a file replaced with its modification time kept has another change time)."""
    stat = Path(path).stat()
    return _file_sha256(str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns)


def checkpoint_digest(path: Path | str, digits: int) -> dict:
    """What names a checkpoint file in a config.

    Args:
        path: the checkpoint file.
        digits: hex digits of the SHA-256 kept (SAM keeps 12, the ViT embedders 16).

    Returns:
        ``{"checkpoint": file name, "checkpoint_bytes": size in bytes,
        "checkpoint_sha256": the first ``digits`` hex digits of its SHA-256}``.
    """
    path = Path(path)
    return {
        "checkpoint": path.name,
        "checkpoint_bytes": path.stat().st_size,
        "checkpoint_sha256": file_sha256(path)[:digits],
    }


def state_sha256(state: Mapping[str, torch.Tensor], *, typed: bool) -> str:
    """Hex SHA-256 of a state dict's tensors, in key order (for models given in memory).

    Args:
        state: tensor name -> tensor (any device and dtype).
        typed: True hashes each name with its dtype and shape, then its raw
            bytes (SAM's digest); False hashes each name, then its values cast
            to float32 (the ViT embedders' digest: an fp16 copy of fp16-exact
            values hashes the same as the float32 model).
    """
    digest = hashlib.sha256()
    for key in sorted(state):
        tensor = state[key].detach().cpu().contiguous()
        if typed:
            digest.update(f"{key}:{tensor.dtype}:{tuple(tensor.shape)};".encode())
            digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
        else:
            digest.update(key.encode())
            digest.update(tensor.float().contiguous().numpy().tobytes())
    return digest.hexdigest()

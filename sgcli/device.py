"""``--device``: the one place that turns a device name into a torch device."""

from __future__ import annotations

import torch

from sgcli.errors import ConfigError


def resolve_device(device: str) -> torch.device:
    """``cpu``, ``cuda``, ``cuda:N`` or ``mps`` -> a torch device that exists here, else ConfigError."""
    try:
        torch_device = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ConfigError(f"unknown --device {device!r}; pass cpu, cuda or cuda:N") from None
    if torch_device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(
                f"--device {device}, but torch {torch.__version__} finds no CUDA device; "
                "pass --device cpu (or install a CUDA build of torch)"
            )
        if torch_device.index is not None and torch_device.index >= torch.cuda.device_count():
            raise ConfigError(
                f"--device {device}, but there are {torch.cuda.device_count()} CUDA devices; pass --device cuda:0"
            )
    elif torch_device.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"--device {device}, but MPS is not available; pass --device cpu")
    elif torch_device.type not in ("cpu", "cuda", "mps"):
        raise ConfigError(f"unsupported --device {device!r}; pass cpu, cuda or cuda:N")
    return torch_device

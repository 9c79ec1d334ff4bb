"""Warp initialisation and the torch <-> Warp device and buffer bridge used by the host modules."""

from __future__ import annotations

import torch
import warp as wp

from gj_warp.errors import ConfigError

# Set before anything touches Warp (importing the kernels does), so its banner stays out of scripts and tests.
wp.config.log_level = wp.LOG_WARNING
_initialised = False


def init_warp() -> None:
    """Initialise Warp once, quietly (its banner is noise in scripts and tests)."""
    global _initialised
    if not _initialised:
        wp.init()
        _initialised = True


def resolve_device(device: str | torch.device) -> torch.device:
    """A torch device that Warp can run on, with a clear error otherwise."""
    init_warp()
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ConfigError(f"device must be 'cpu', 'cuda' or 'cuda:N'; got {device!r}") from exc
    if dev.type == "cuda":
        if not torch.cuda.is_available() or not wp.is_cuda_available():
            raise ConfigError(f"device {str(device)!r} asked for CUDA, but no CUDA device is available (use device='cpu')")
        if dev.index is None:
            dev = torch.device("cuda", torch.cuda.current_device())
        if dev.index >= torch.cuda.device_count():
            raise ConfigError(f"device {str(device)!r}: only {torch.cuda.device_count()} CUDA device(s) present")
    elif dev.type != "cpu":
        raise ConfigError(f"device must be 'cpu', 'cuda' or 'cuda:N'; got {device!r}")
    return dev


def view(tensor: torch.Tensor, dtype=None) -> wp.array:
    """A zero-copy Warp view of a contiguous torch tensor (vec2 views fold the trailing 2)."""
    assert tensor.is_contiguous()
    return wp.from_torch(tensor, dtype=dtype)

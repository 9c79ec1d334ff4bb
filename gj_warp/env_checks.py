"""Validation of what callers hand the environment: actions, masks, env ids and states.

Every check raises the error of gj_warp.errors naming what was expected, before any kernel runs.
"""

from __future__ import annotations

import numpy as np
import torch

from gj_warp.errors import ActionError, StateError


def check_actions(actions, num_envs: int, device: torch.device) -> None:
    """Shape, dtype and device; finiteness is counted by a kernel inside env.step (no torch pass here)."""
    expected = f"a torch.Tensor of shape ({num_envs}, 2), dtype torch.float32, on {device}"
    if not isinstance(actions, torch.Tensor):
        raise ActionError(f"actions must be {expected}; got {type(actions).__name__}")
    if tuple(actions.shape) != (num_envs, 2):
        raise ActionError(f"actions must have shape ({num_envs}, 2); got {tuple(actions.shape)}")
    if actions.dtype != torch.float32:
        raise ActionError(f"actions must have dtype torch.float32; got {actions.dtype}")
    if actions.device != device:
        raise ActionError(f"actions must be on device {device}; got {actions.device}")


def to_mask(mask, num_envs: int, device: torch.device) -> torch.Tensor:
    """A bool (N,) mask on the device; None means every env."""
    if mask is None:
        return torch.ones(num_envs, dtype=torch.bool, device=device)
    m = torch.as_tensor(mask, device=device)
    if m.dtype != torch.bool or tuple(m.shape) != (num_envs,):
        raise StateError(f"mask must be a bool array of shape ({num_envs},); got dtype {m.dtype}, shape {tuple(m.shape)}")
    return m


def to_env_ids(env_ids, num_envs: int, device: torch.device) -> torch.Tensor:
    """Distinct env indices in [0, N) as an int64 tensor on the device; None means every env."""
    if env_ids is None:
        return torch.arange(num_envs, device=device)
    ids = torch.as_tensor(env_ids, device=device)
    if ids.dim() == 0:
        ids = ids.reshape(1)
    if ids.dim() != 1 or ids.dtype in (torch.bool,) or ids.is_floating_point() or ids.is_complex():
        raise StateError(f"env_ids must be a 1-D sequence of ints in [0, {num_envs}); got dtype {ids.dtype}, shape {tuple(ids.shape)}")
    ids = ids.long()
    if ids.numel() == 0:
        raise StateError("env_ids must name at least one env; got an empty sequence")
    if int(ids.min()) < 0 or int(ids.max()) >= num_envs:
        raise StateError(f"env_ids must lie in [0, {num_envs}); got values from {int(ids.min())} to {int(ids.max())}")
    if torch.unique(ids).numel() != ids.numel():
        raise StateError("env_ids must be distinct; got repeated indices")
    return ids


def to_state_values(given: dict, shapes: dict, device: torch.device) -> dict:
    """The non-None entries of ``given`` as finite float32 tensors of the expected shapes."""
    values = {}
    for name, value in given.items():
        if value is None:
            continue
        try:
            t = torch.as_tensor(np.asarray(value.detach().cpu() if isinstance(value, torch.Tensor) else value, dtype=np.float32))
        except (TypeError, ValueError) as exc:
            raise StateError(f"{name} must be a float array of shape {shapes[name]}; got {type(value).__name__}") from exc
        if tuple(t.shape) != shapes[name]:
            raise StateError(f"{name} must have shape {shapes[name]}; got {tuple(t.shape)}")
        if not bool(torch.isfinite(t).all()):
            raise StateError(f"{name} must be finite; got NaN or inf")
        values[name] = t.to(device)
    return values

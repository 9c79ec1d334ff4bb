"""Validation of what callers hand the environment (actions, masks, env ids and states), and the report of non-finite
actions counted on CUDA.

Every check raises the error of gj_warp.errors naming what was expected, before any kernel runs.
"""

from __future__ import annotations

import os

import numpy as np
import torch

from gj_warp.errors import ActionError, ConfigError, StateError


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


class DeferredActionErrors:
    """Non-finite actions on CUDA, counted on the device and reported without a host sync per step: after each step
    the count is copied to pinned host memory behind an event, and the next step (or check_errors) raises once the
    copy has landed. ``counter`` is the (1,) int32 device count of the env's ``num_envs`` that its action check kernel
    writes."""

    def __init__(self, counter: torch.Tensor, num_envs: int):
        self.counter = counter
        self.num_envs = num_envs
        cuda = counter.device.type == "cuda"
        self._host = torch.zeros(1, dtype=torch.int32, pin_memory=cuda)
        self._event = torch.cuda.Event() if cuda else None
        self._pending = False

    def watch(self) -> None:
        """After a step on CUDA: start the count's copy to the host."""
        self._host.copy_(self.counter, non_blocking=True)
        self._event.record(torch.cuda.current_stream(self.counter.device))
        self._pending = True

    def forget(self) -> None:
        """After a reset: nothing is left to report."""
        self._pending = False

    def raise_reported(self, wait: bool = False) -> None:
        """Raise the ActionError of the last watched step if it counted non-finite actions, once its copy has landed
        (``wait``: wait for it)."""
        if not self._pending or not (wait or self._event.query()):
            return
        self._event.synchronize()
        bad = int(self._host[0])
        if bad != 0:
            raise ActionError(
                f"actions must be finite; a step received NaN or inf in {bad} of {self.num_envs} envs, so that step "
                "and every later one was refused on the device (nothing was stepped); call reset() to continue"
            )


MAX_SPEED = 100.0
"""set_state refuses speeds above this (m/s): far beyond any agent's, yet small enough that one step stays in float32 range."""


def _as_tensor(value, name: str, expected: str, device: torch.device) -> torch.Tensor:
    """``value`` as a tensor on ``device``, or a StateError naming ``expected`` (strings and meta tensors hold no data)."""
    if isinstance(value, (str, bytes)) or (isinstance(value, torch.Tensor) and value.device.type == "meta"):
        got = "a meta-device tensor" if isinstance(value, torch.Tensor) else f"{type(value).__name__} {value!r}"
        raise StateError(f"{name} must be {expected}; got {got}")
    try:
        return torch.as_tensor(value, device=device)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise StateError(f"{name} must be {expected}; got {type(value).__name__}") from exc


def to_mask(mask, num_envs: int, device: torch.device) -> torch.Tensor:
    """A bool (N,) mask on the device; None means every env."""
    if mask is None:
        return torch.ones(num_envs, dtype=torch.bool, device=device)
    m = _as_tensor(mask, "mask", f"a bool array of shape ({num_envs},)", device)
    if m.dtype != torch.bool or tuple(m.shape) != (num_envs,):
        raise StateError(f"mask must be a bool array of shape ({num_envs},); got dtype {m.dtype}, shape {tuple(m.shape)}")
    return m


def to_env_ids(env_ids, num_envs: int, device: torch.device) -> torch.Tensor:
    """Distinct env indices in [0, N) as an int64 tensor on the device; None means every env."""
    if env_ids is None:
        return torch.arange(num_envs, device=device)
    ids = _as_tensor(env_ids, "env_ids", f"a 1-D sequence of ints in [0, {num_envs})", device)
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


def _real_array(value, name: str, shape: tuple) -> np.ndarray:
    """``value`` as a real (int or float) NumPy array; complex, bool, string and meta inputs are refused."""
    expected = f"a real float array of shape {shape}"
    if isinstance(value, torch.Tensor):
        if value.device.type == "meta":
            raise StateError(f"{name} must be {expected}; got a meta-device tensor")
        value = value.detach().cpu()
    if isinstance(value, (str, bytes)):
        raise StateError(f"{name} must be {expected}; got {type(value).__name__} {value!r}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, RuntimeError) as exc:
        raise StateError(f"{name} must be {expected}; got {type(value).__name__}") from exc
    if arr.dtype.kind not in "iuf":
        raise StateError(f"{name} must be {expected}; got dtype {arr.dtype}")
    return arr


def to_state_values(given: dict, shapes: dict, device: torch.device, position_limits: dict | None = None) -> dict:
    """The non-None entries of ``given`` as finite float32 tensors of the expected shapes.

    ``position_limits`` maps a name to the largest |x|, |y| it may take (inside the walls); names ending in
    ``_vel`` are speeds, at most MAX_SPEED.
    """
    position_limits = position_limits or {}
    values = {}
    for name, value in given.items():
        if value is None:
            continue
        arr = _real_array(value, name, shapes[name])
        if tuple(arr.shape) != shapes[name]:
            raise StateError(f"{name} must have shape {shapes[name]}; got {tuple(arr.shape)}")
        with np.errstate(over="ignore", invalid="ignore"):
            t = torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32))
        if not bool(torch.isfinite(t).all()):
            raise StateError(f"{name} must be finite; got NaN or inf")
        if name in position_limits:
            limit = position_limits[name]
            worst = float(t.abs().max()) if t.numel() else 0.0
            if worst > limit + 1e-4:  # the slack lets float32 wall positions the physics produced back in
                raise StateError(f"{name} must lie inside the walls, |x|, |y| <= {limit:g} m; got a coordinate of {worst:g}")
        if name.endswith("_vel") and t.numel():
            speed = float(t.double().norm(dim=-1).max())
            if speed > MAX_SPEED:
                raise StateError(f"{name} must be a speed of at most {MAX_SPEED:g} m/s; got {speed:g} m/s")
        values[name] = t.to(device)
    return values


def buffer_bytes(config) -> int:
    """About how many bytes an env of ``config`` allocates: its float32 state, observation and step buffers (about
    64 + 16·K + 2·obs_dim words an env) and, for the camera modes, two uint8 frame buffers of H·W·3 (the rendered
    frames and the final ones)."""
    words = 64 + 16 * config.num_humans + 2 * config.obs_dim
    frames = 2 * config.camera_height * config.camera_width * 3 if config.obs_mode.startswith("camera") else 0
    return config.num_envs * (4 * words + frames)


def device_memory(device: torch.device) -> int:
    """The memory of ``device`` in bytes: the GPU's, or the host's physical memory."""
    if device.type == "cuda":
        return torch.cuda.get_device_properties(device).total_memory
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def check_memory(config, device: torch.device) -> None:
    """ConfigError before any allocation when an env of ``config`` would need more than ``device`` has (before, a
    camera config needing 300 GB ended in the allocator's traceback)."""
    need, have = buffer_bytes(config), device_memory(device)
    if need > have:
        camera = (f", camera {config.camera_width}x{config.camera_height}" if config.obs_mode.startswith("camera")
                  else "")
        raise ConfigError(f"EnvConfig(num_envs={config.num_envs}{camera}) needs about {need / 2**30:.1f} GiB for its "
                          f"buffers; {device} has {have / 2**30:.1f} GiB: fewer envs"
                          f"{' or a smaller camera' if camera else ''}")

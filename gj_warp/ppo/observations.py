"""From what the env returns to the network input: a (N, D) float32 tensor on the env's device.

Vector mode passes the observation through (copied: the env overwrites its buffers every step). The
camera modes run the frozen, pre-trained encoder (gj_warp.sae, SPEC §7) on the env's obs dict; with
camera_speed its output ends with the two speeds, which the networks route through their own branch.

Feature stacking (NetConfig.feature_stack = k > 1, camera modes): the networks see the encoder features of
the current frame and of the frames ``stride``, 2·``stride``, ... steps before it, as the thesis' ML-Agents
could stack observations. A camera-only policy has no other way to see its own motion. The past features
live in a per-env history tensor that the caller owns (the trainer's rollout carry, so a checkpoint keeps it;
a LearnedPolicy's own), and where an episode starts the history is filled with its first frame.
"""

from __future__ import annotations

import torch

from gj_warp.errors import ConfigError
from gj_warp.ppo.config import NetConfig


class ObservationTransform:
    """obs → network input (N, input_dim); the last ``speed_dim`` entries are the camera_speed speeds."""

    def __init__(self, input_dim: int, speed_dim: int, encode=None, description: str = "vector", stack: int = 1,
                 stride: int = 1):
        self.feature_dim = input_dim - speed_dim  # of one frame
        self.stack, self.stride = stack, stride
        self.input_dim, self.speed_dim, self.description = self.feature_dim * stack + speed_dim, speed_dim, description
        self._encode = encode

    @property
    def history_length(self) -> int:
        """Frames a stacked transform keeps per env: the current one and (stack − 1)·stride before it."""
        return (self.stack - 1) * self.stride + 1

    def initial_history(self, num_envs: int, device) -> torch.Tensor | None:
        """A history tensor (N, history_length, feature_dim) for ``__call__``, or None when nothing is stacked."""
        if self.stack == 1:
            return None
        return torch.zeros(num_envs, self.history_length, self.feature_dim, device=device)

    def __call__(self, obs, history: torch.Tensor | None = None, reset: torch.Tensor | None = None) -> torch.Tensor:
        """The network input of ``obs``. When stacking, ``history`` (from initial_history) takes the new frame's
        features in place, and envs where ``reset`` (N,) is nonzero start over from this frame."""
        if self._encode is None:
            return obs.clone()
        with torch.no_grad():
            features = self._encode(obs)
            if self.stack == 1:
                return features
            if history is None or reset is None:
                raise ConfigError(f"NetConfig.feature_stack = {self.stack}: the transform needs the envs' feature "
                                  "history and the mask of envs whose episode starts")
            return self._push(features, history, reset)

    def _push(self, features: torch.Tensor, history: torch.Tensor, reset: torch.Tensor) -> torch.Tensor:
        frame = features[:, : self.feature_dim]
        # newest first; a new tensor then one copy back, so a captured CUDA graph replays it in place
        shifted = torch.cat([frame.unsqueeze(1), history[:, :-1]], dim=1)
        fresh = (reset > 0).view(-1, 1, 1)
        history.copy_(torch.where(fresh, frame.unsqueeze(1).expand_as(history), shifted))
        stacked = history[:, :: self.stride].reshape(history.shape[0], -1)
        return torch.cat([stacked, features[:, self.feature_dim:]], dim=1) if self.speed_dim else stacked


def make_observation_transform(env, net: NetConfig) -> ObservationTransform:
    """The transform for ``env``'s observation mode (env.config.obs_mode; envs without a config are vector)."""
    config = getattr(env, "config", None)
    mode = getattr(config, "obs_mode", "vector")
    if mode == "vector":
        if net.feature_stack != 1:
            raise ConfigError(f"NetConfig.feature_stack = {net.feature_stack} stacks camera features; the vector "
                              "observation mode has none (use 1)")
        return ObservationTransform(int(env.single_observation_space.shape[0]), 0)
    try:
        from gj_warp.sae import load_encoder
        from gj_warp.sae.transform import FrozenEncoder
    except ImportError as err:
        raise ConfigError(f"obs_mode = {mode!r} needs the frozen encoder of gj_warp.sae, which failed to import: {err}") from err
    model = load_encoder(net.encoder, env.device)  # a shipped checkpoint's name, or a path to one
    scale = net.encoder_temperature_scale
    encoder = FrozenEncoder.for_env(model, env, settings=net.encoder_settings)
    how = [name for name, on in (("bf16", net.encoder_bf16), ("compiled", net.encoder_compile),
                                 ("fused epilogue", encoder.fused_epilogue),
                                 ("space-to-depth", net.encoder_layout == "space_to_depth"),
                                 (f"temperature x{scale:g}", scale != 1.0),
                                 (f"{net.feature_stack} frames every {net.feature_stack_stride} steps",
                                  net.feature_stack > 1)) if on]
    return ObservationTransform(encoder.output_dim, encoder.speed_dim, encoder,
                                f"{mode} via frozen encoder {net.encoder!r}" + (f" ({', '.join(how)})" if how else ""),
                                stack=net.feature_stack, stride=net.feature_stack_stride)

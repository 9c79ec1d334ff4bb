"""From what the env returns to the network input: a (N, D) float32 tensor on the env's device.

Vector mode passes the observation through (copied: the env overwrites its buffers every step). The
camera modes run the frozen, pre-trained encoder (gj_warp.sae, SPEC §7) on the env's obs dict; with
camera_speed its output ends with the two speeds, which the networks route through their own branch.
"""

from __future__ import annotations

import torch

from gj_warp.errors import ConfigError
from gj_warp.ppo.config import NetConfig


class ObservationTransform:
    """obs → network input (N, input_dim); the last ``speed_dim`` entries are the camera_speed speeds."""

    def __init__(self, input_dim: int, speed_dim: int, encode=None, description: str = "vector"):
        self.input_dim, self.speed_dim, self.description = input_dim, speed_dim, description
        self._encode = encode

    def __call__(self, obs) -> torch.Tensor:
        if self._encode is None:
            return obs.clone()
        with torch.no_grad():
            return self._encode(obs)


def make_observation_transform(env, net: NetConfig) -> ObservationTransform:
    """The transform for ``env``'s observation mode (env.config.obs_mode; envs without a config are vector)."""
    config = getattr(env, "config", None)
    mode = getattr(config, "obs_mode", "vector")
    if mode == "vector":
        return ObservationTransform(int(env.single_observation_space.shape[0]), 0)
    try:
        from gj_warp.sae import load_encoder
        from gj_warp.sae.transform import FrozenEncoder
    except ImportError as err:
        raise ConfigError(f"obs_mode = {mode!r} needs the frozen encoder of gj_warp.sae, which failed to import: {err}") from err
    model = load_encoder(net.encoder, env.device)  # a shipped checkpoint's name, or a path to one
    scale = net.encoder_temperature_scale
    encoder = FrozenEncoder.for_env(model, env, bf16=net.encoder_bf16, compile=net.encoder_compile, temperature_scale=scale,
                                    layout=net.encoder_layout, fused_epilogue=net.encoder_fused_epilogue)
    how = [name for name, on in (("bf16", net.encoder_bf16), ("compiled", net.encoder_compile),
                                 ("fused epilogue", encoder.fused_epilogue),
                                 ("space-to-depth", net.encoder_layout == "space_to_depth"),
                                 (f"temperature x{scale:g}", scale != 1.0)) if on]
    return ObservationTransform(encoder.output_dim, encoder.speed_dim, encoder,
                                f"{mode} via frozen encoder {net.encoder!r}" + (f" ({', '.join(how)})" if how else ""))

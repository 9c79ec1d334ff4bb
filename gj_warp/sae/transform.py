"""The frozen encoder as an observation transform: camera observations -> feature vectors for PPO.

    encoder = FrozenEncoder.for_env(load_pretrained("saev-small", env.device), env)
    features = encoder(obs)          # obs = {"image": uint8 [N, H, W, 3], "speed": float32 [N, 2]}

``camera`` observations give [N, F] features, ``camera_speed`` ones [N, F + 2]: the features with the
forward and sideways speeds appended unchanged (SPEC §6: unnormalised m/s).

Devices. The encoder runs where it was put (``device``; by default where the model's weights are).
When that is the env's device, the whole transform stays there: the uint8 images become float
network input on the device and never visit the host. When the encoder sits elsewhere (the CPU
while the env is on CUDA, say), the transform copies explicitly: the uint8 images go to the encoder
(27,648 bytes per 96×96 image, 7 MB for 256 envs: well under a millisecond over PCIe) and the float
features come back (192 bytes per env for SAEV). Each call then synchronises the two devices, and on
the project's 2-core CPU the encoder itself (8 ms per image in bf16, 20-40 ms in float32, measured
under load by gj_warp/benchmarks/sae.py) costs far more than the copies.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import os
import shutil

import gymnasium as gym
import numpy as np
import torch

from gj_warp.camera_geometry import to_network
from gj_warp.errors import ConfigError
from gj_warp.sae import epilogue
from gj_warp.sae.fold import InferenceEncoder
from gj_warp.sae.models import ConvAE, Finn, SAEV

SPEED_DIM = 2
OBS_MODES = ("camera", "camera_speed")


def images_to_network(images: torch.Tensor) -> torch.Tensor:
    """uint8 [N, H, W, 3] -> float32 [N, 3, H, W] in [0, 1]: the camera's canonical network form.

    gj_warp.camera_geometry.to_network is a permute (so the result is channels-last in memory, what the folded
    encoder wants) and one uint8 -> float conversion.
    """
    return to_network(images)


def images_to_bf16_network(images: torch.Tensor) -> torch.Tensor:
    """uint8 [N, H, W, 3] -> bf16 [N, 3, H, W] channels-last in [0, 1]: ``images_to_network(images)`` as bf16 autocast
    casts it, bit for bit, in two bf16 passes instead of three float32 ones.

    The same values: a uint8 is exact in bf16, and on CUDA both ways compute v · (1/255) in float32 (ATen divides by
    a scalar through its reciprocal, in float32 for either dtype) and round that float32 to bf16.
    tests/test_encoder_epilogue.py checks all 256 values on each device.
    """
    return images.permute(0, 3, 1, 2).to(torch.bfloat16).div_(255.0)


def check_compile_backend(device: torch.device) -> None:
    """ConfigError unless torch.compile can build code for ``device``: a C++ compiler on the CPU, Triton on CUDA
    (asked before the first call, which would otherwise fail deep inside the compiler)."""
    if device.type == "cuda":
        found, needs = epilogue.has_triton(), "Triton (the triton package)"
    else:
        found, needs = _has_cpp_compiler(), "a C++ compiler (g++ or clang++ on the PATH, or CXX)"
    if not found:
        raise ConfigError(f"NetConfig.encoder_compile needs {needs} for torch.compile on {device}, and none was found; "
                          "install it or pass --net.no-encoder-compile")


# torch answers with a private helper, the one its compiler asks. pyproject lets users keep their own torch, so where
# a release has moved it the public approximation answers instead of an ImportError.
def _has_cpp_compiler() -> bool:
    try:
        from torch._inductor.cpp_builder import get_cpp_compiler
    except ImportError:
        return any(name and shutil.which(name) for name in (os.environ.get("CXX"), "g++", "clang++", "c++"))
    try:
        get_cpp_compiler()
    except Exception:  # torch raises its own InvalidCxxCompiler, whose home moves between releases
        return False
    return True


@dataclass(frozen=True)
class EncoderSettings:
    """How the frozen encoder runs, passed whole from a run's NetConfig (NetConfig.encoder_settings) to the encoder."""

    bf16: bool = False
    """The convolutions under bf16 autocast (the soft-argmax stays float32)."""
    compile: bool = False
    """Through torch.compile."""
    temperature_scale: float = 1.0
    """Soft-argmax temperature multiplied by this (SAEV and Finn)."""
    layout: str = "direct"
    """'direct' or 'space_to_depth'."""
    fused_epilogue: bool = True
    """Each convolution's bias and ELU as one Triton kernel where it can (eager bf16 on CUDA)."""


class FrozenEncoder:
    """Callable obs dict -> features [N, feature_dim + speed_dim], frozen, no gradients.

    ``fused_epilogue`` lets an eager bf16 encoder on CUDA run each convolution's bias and ELU as one Triton kernel
    where Triton is installed and its kernels give ATen's bits there (gj_warp/sae/epilogue.py): the same features in
    fewer passes (NetConfig.encoder_fused_epilogue says what was measured); ``fused_epilogue=False`` keeps ATen's ops.
    It changes nothing on the CPU, in float32 or compiled.
    """

    def __init__(
        self,
        model: SAEV | ConvAE | Finn | InferenceEncoder,
        device: str | torch.device | None = None,
        *,
        obs_mode: str = "camera",
        bf16: bool = False,
        compile: bool = False,
        temperature_scale: float = 1.0,
        layout: str = "direct",
        fused_epilogue: bool = True,
    ):
        if obs_mode not in OBS_MODES:
            raise ConfigError(f"FrozenEncoder obs_mode = {obs_mode!r} is not allowed; choose one of 'camera', 'camera_speed'")
        if isinstance(model, InferenceEncoder):
            if temperature_scale != model.temperature_scale:
                raise ConfigError(f"FrozenEncoder temperature_scale = {temperature_scale!r} cannot change an InferenceEncoder "
                                  f"folded with {model.temperature_scale!r}; pass the model itself")
            if layout != model.layout:
                raise ConfigError(f"FrozenEncoder layout = {layout!r} cannot change an InferenceEncoder built with "
                                  f"{model.layout!r}; pass the model itself")
            encoder = model
        elif isinstance(model, (SAEV, ConvAE, Finn)):
            encoder = InferenceEncoder(model, bf16=bf16, temperature_scale=temperature_scale, layout=layout)
        else:
            raise ConfigError(f"FrozenEncoder needs a SAEV, ConvAE, Finn or InferenceEncoder; got {type(model).__name__}")
        if device is not None:
            encoder = encoder.to(torch.device(device))
        self.encoder = encoder
        if compile:
            check_compile_backend(encoder.device)
        # torch.compile can fuse the pointwise work around the convolutions (ELUs, the soft-argmax). The first call
        # compiles for its batch size; the first with another size compiles once more, with a dynamic batch.
        # In bf16 it takes the uint8 frames, so that their conversion fuses into its first kernel (two passes over
        # float32 frames fewer, 2 % of a 4,096-env training step on an H100): the same features bit for bit, since
        # every v/255 for v in 0..255 rounds to the same bf16 whether divided exactly, by the reciprocal or within 2 ulp.
        # Eager in bf16 on CUDA, each convolution's bias and ELU run as one Triton kernel (gj_warp/sae/epilogue.py), on
        # frames converted straight to bf16: the same features bit for bit, in fewer passes over the maps.
        # can_fuse checks here, once per device, that the kernels give ATen's bits: now, not inside a graph's capture.
        self.fused_epilogue = bool(fused_epilogue) and not compile and encoder.can_fuse(encoder.device)
        self.takes_frames = (bool(compile) and encoder.bf16) or self.fused_epilogue
        if self.fused_epilogue:
            self._forward = lambda frames: encoder.forward_fused(images_to_bf16_network(frames))
        elif self.takes_frames:
            self._forward = torch.compile(lambda frames: encoder(to_network(frames)))
        else:
            self._forward = torch.compile(encoder) if compile else encoder
        self.compiled = bool(compile)
        self.obs_mode = obs_mode
        self.image_size = encoder.image_size
        self.feature_dim = encoder.feature_dim
        self.speed_dim = SPEED_DIM if obs_mode == "camera_speed" else 0

    @classmethod
    def for_env(cls, model, env, device: str | torch.device | None = None,
                settings: EncoderSettings = EncoderSettings()) -> "FrozenEncoder":
        """The transform for env's obs_mode, run as ``settings`` say; the encoder goes to device, or else to env.device."""
        obs_mode = env.config.obs_mode
        if obs_mode not in OBS_MODES:
            raise ConfigError(f"FrozenEncoder needs a camera env; env.config.obs_mode = {obs_mode!r}")
        return cls(model, device if device is not None else env.device, obs_mode=obs_mode, **dataclasses.asdict(settings))

    @property
    def device(self) -> torch.device:
        """Where the encoder runs."""
        return self.encoder.device

    @property
    def output_dim(self) -> int:
        """Length of one transformed observation: feature_dim + speed_dim."""
        return self.feature_dim + self.speed_dim

    @property
    def single_observation_space(self) -> gym.spaces.Box:
        """The space of one transformed observation, for a policy built on it."""
        return gym.spaces.Box(-np.inf, np.inf, (self.output_dim,), np.float32)

    def _check(self, obs) -> tuple[torch.Tensor, torch.Tensor | None]:
        if not isinstance(obs, dict) or "image" not in obs:
            raise ConfigError(f"FrozenEncoder expects an obs dict with key 'image'; got {type(obs).__name__}")
        images = obs["image"]
        size = self.image_size
        if (
            not isinstance(images, torch.Tensor)
            or images.dtype != torch.uint8
            or images.ndim != 4
            or tuple(images.shape[1:]) != (size, size, 3)
        ):
            got = f"{tuple(images.shape)} {images.dtype}" if isinstance(images, torch.Tensor) else type(images).__name__
            raise ConfigError(f"FrozenEncoder expects obs['image'] as uint8 (N, {size}, {size}, 3); got {got}")
        if self.speed_dim == 0:
            return images, None
        speed = obs.get("speed")
        if not isinstance(speed, torch.Tensor) or tuple(speed.shape) != (images.shape[0], SPEED_DIM):
            got = tuple(speed.shape) if isinstance(speed, torch.Tensor) else type(speed).__name__
            raise ConfigError(f"FrozenEncoder (obs_mode='camera_speed') expects obs['speed'] of shape (N, 2); got {got}")
        return images, speed

    def __call__(self, obs: dict) -> torch.Tensor:
        """Features [N, output_dim] float32 on the device of obs['image']."""
        images, speed = self._check(obs)
        source = images.device
        with torch.no_grad():
            frames = images.to(self.device)
            features = self._forward(frames if self.takes_frames else images_to_network(frames))
        features = features.to(source)
        if speed is not None:
            features = torch.cat((features, speed.to(device=source, dtype=features.dtype)), dim=1)
        return features

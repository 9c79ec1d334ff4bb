"""Named training configurations: the thesis' eight (SPEC §8) in a GPU shape and in the thesis' own shape, and two
small CPU runs, ``quick`` (vector) and ``quick-camera`` (camera_speed).

Every preset trains on the *default task* (gj_warp.config.EnvConfig): the thesis' networks, γ, λ, epochs, horizon
and schedules, with the changes listed in docs/presets.md, each with the measurement behind it.

On CUDA the name of a thesis camera configuration takes its GPU shape (``gpu_shape``): 4,096 envs and 30M steps,
the shape in which camera_speed-saev-ff joined politely on every seed; the CPU keeps the thesis' shape, which
``<name>-n256`` names on every device. Vector configurations have one shape everywhere.
"""

from __future__ import annotations

import dataclasses

import torch

from gj_warp.config import EnvConfig
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig
from gj_warp.sae.fold import cpu_bf16_is_fast

THESIS_VECTOR_HIDDEN = (512, 512, 512)
THESIS_CAMERA_HIDDEN = (2048, 2048, 2048)
THESIS_SPEED_HIDDEN = (512, 512, 512)
THESIS_LSTM = 64
VECTOR_LEARNING_RATE = 3e-4
CAMERA_LEARNING_RATE = 1e-4


_DEVICE_TYPE: list[str] = []
"""The device type preset() was asked to build for (empty: this machine's accelerator)."""


def _accelerator() -> str:
    if _DEVICE_TYPE:
        return _DEVICE_TYPE[-1]
    return "cuda" if torch.cuda.is_available() else "cpu"


LEARNING_EPISODE_STEPS = EnvConfig.episode_steps
"""Episode limit of the learning presets: the default task's 20 s (SPEC §1 says 5 s; the module docstring says why not)."""


VECTOR_TOTAL_STEPS = 6_000_000
"""Budget of the vector presets: 6M steps instead of the thesis' 3M (the module docstring says why)."""


def _thesis(name: str, obs_mode: str, net: NetConfig, learning_rate: float, total_steps: int,
            gamma: float = PPOConfig.gamma) -> TrainConfig:
    lstm = net.lstm_size > 0
    # 256 envs x 64 steps: 8 minibatches of 2048 samples, or 2 of 128 sequences of 64 steps when recurrent
    return TrainConfig(
        env=EnvConfig(num_envs=256, obs_mode=obs_mode, episode_steps=LEARNING_EPISODE_STEPS),
        ppo=PPOConfig(num_steps=64, num_minibatches=2 if lstm else 8, update_epochs=3, learning_rate=learning_rate,
                      seq_len=64, gamma=gamma),
        net=net, preset=name, total_steps=total_steps, device=_accelerator(),
        checkpoint_every=20,
    )


def vector_ff() -> TrainConfig:
    """Vector observations, 3×512 tanh, lr 3e-4, 6M steps (the thesis' vector configuration, feed-forward)."""
    return _thesis("vector-ff", "vector", NetConfig(hidden=THESIS_VECTOR_HIDDEN), VECTOR_LEARNING_RATE,
                   VECTOR_TOTAL_STEPS)


def vector_lstm() -> TrainConfig:
    """Vector+LSTM, the thesis' upper baseline: 3×512 tanh then an LSTM of 64 per stream."""
    return _thesis("vector-lstm", "vector", NetConfig(hidden=THESIS_VECTOR_HIDDEN, lstm_size=THESIS_LSTM),
                   VECTOR_LEARNING_RATE, VECTOR_TOTAL_STEPS)


def _camera(name: str, obs_mode: str, encoder: str, lstm: bool) -> TrainConfig:
    """The thesis' shape: 256 envs, 3M steps; its frozen encoder in bf16 on CUDA."""
    net = NetConfig(hidden=THESIS_CAMERA_HIDDEN, bias=False, speed_hidden=THESIS_SPEED_HIDDEN,
                    lstm_size=THESIS_LSTM if lstm else 0, encoder=encoder, encoder_bf16=_accelerator() == "cuda")
    return _thesis(name, obs_mode, net, CAMERA_LEARNING_RATE, 3_000_000)


CAMERA_GPU_ENVS = 4096
"""Envs of the camera configurations' GPU shape (camera training reaches 80 % of its encoder's images/s there)."""


CAMERA_GPU_STEPS = 30_000_000
"""Budget of the GPU shape: 10x the thesis' 3M (at 3M how politely camera_speed-saev-ff joins is a draw)."""


CAMERA_ONLY_STACK = 3
"""Camera-only feed-forward configurations see the features of 3 frames in their GPU shape..."""


CAMERA_ONLY_STRIDE = 4
"""... 4 steps apart (the current one, 67 ms and 133 ms before): without the two speeds, its own motion."""


def gpu_shape(thesis: TrainConfig) -> TrainConfig:
    """A thesis camera configuration in the GPU shape: 4,096 envs × 64 steps in 32 minibatches (of 8,192 samples or
    128 sequences), 30M steps, the frozen encoder compiled in space-to-depth layout, the networks' hidden layers in
    bf16 on CUDA, the column renderer; camera-only feed-forward networks see 3 frames 4 steps apart (bootstrapping
    truncations from the current value, since a stacked final observation would mix two episodes)."""
    cuda = thesis.device == "cuda"
    camera_only_ff = thesis.env.obs_mode == "camera" and not thesis.net.recurrent
    stack = dict(feature_stack=CAMERA_ONLY_STACK, feature_stack_stride=CAMERA_ONLY_STRIDE) if camera_only_ff else {}
    bootstrap = "current_value" if camera_only_ff else thesis.ppo.truncation_bootstrap
    return dataclasses.replace(
        thesis, total_steps=CAMERA_GPU_STEPS,
        env=thesis.env.replace(num_envs=CAMERA_GPU_ENVS, camera_layout="column"),
        ppo=dataclasses.replace(thesis.ppo, num_minibatches=32, truncation_bootstrap=bootstrap),
        net=dataclasses.replace(thesis.net, encoder_layout="space_to_depth", encoder_compile=True, networks_bf16=cuda,
                                **stack),
    )


def _device_shape(thesis: TrainConfig) -> TrainConfig:
    """The GPU shape on CUDA, the thesis' shape elsewhere."""
    return gpu_shape(thesis) if thesis.device == "cuda" else thesis


def camera_saev_ff_n256() -> TrainConfig:
    """CameraOnly with frozen SAEV features (48), 3×2048 tanh without bias. The thesis' shape on every device."""
    return _camera("camera-saev-ff-n256", "camera", "saev-small", lstm=False)


def camera_saev_ff() -> TrainConfig:
    """CameraOnly with frozen SAEV features (48), 3×2048 tanh without bias. The GPU shape on CUDA, the thesis' elsewhere."""
    return _device_shape(_camera("camera-saev-ff", "camera", "saev-small", lstm=False))


def camera_saev_lstm_n256() -> TrainConfig:
    """CameraOnly+SAEV+LSTM. The thesis' shape on every device."""
    return _camera("camera-saev-lstm-n256", "camera", "saev-small", lstm=True)


def camera_saev_lstm() -> TrainConfig:
    """CameraOnly+SAEV+LSTM. The GPU shape on CUDA, the thesis' elsewhere."""
    return _device_shape(_camera("camera-saev-lstm", "camera", "saev-small", lstm=True))


def camera_convae_ff_n256() -> TrainConfig:
    """CameraOnly with frozen ConvAE features (512). The thesis' shape on every device."""
    return _camera("camera-convae-ff-n256", "camera", "convae-small", lstm=False)


def camera_convae_ff() -> TrainConfig:
    """CameraOnly with frozen ConvAE features (512). The GPU shape on CUDA, the thesis' elsewhere."""
    return _device_shape(_camera("camera-convae-ff", "camera", "convae-small", lstm=False))


def camera_convae_lstm_n256() -> TrainConfig:
    """CameraOnly+ConvAE+LSTM. The thesis' shape on every device."""
    return _camera("camera-convae-lstm-n256", "camera", "convae-small", lstm=True)


def camera_convae_lstm() -> TrainConfig:
    """CameraOnly+ConvAE+LSTM. The GPU shape on CUDA, the thesis' elsewhere."""
    return _device_shape(_camera("camera-convae-lstm", "camera", "convae-small", lstm=True))


def camera_speed_saev_ff_n256() -> TrainConfig:
    """CameraSpeed: SAEV features through 3×2048 beside the two speeds through 3×512. The thesis' shape on every device."""
    return _camera("camera_speed-saev-ff-n256", "camera_speed", "saev-small", lstm=False)


def camera_speed_saev_ff() -> TrainConfig:
    """CameraSpeed: SAEV features through 3×2048 beside the two speeds through 3×512. The GPU shape on CUDA, the thesis' elsewhere."""
    return _device_shape(_camera("camera_speed-saev-ff", "camera_speed", "saev-small", lstm=False))


def camera_speed_saev_lstm_n256() -> TrainConfig:
    """CameraSpeed+SAEV+LSTM. The thesis' shape on every device."""
    return _camera("camera_speed-saev-lstm-n256", "camera_speed", "saev-small", lstm=True)


def camera_speed_saev_lstm() -> TrainConfig:
    """CameraSpeed+SAEV+LSTM. The GPU shape on CUDA, the thesis' elsewhere."""
    return _device_shape(_camera("camera_speed-saev-lstm", "camera_speed", "saev-small", lstm=True))


def camera_speed_saev_ff_n4096() -> TrainConfig:
    """camera_speed-saev-ff in the GPU shape on every device (on a CPU it builds, float32, but 4,096 96×96 cameras are
    not meant to run there); the name its seeds trained under (RESULTS.md seeds-gpu-camera-4096*)."""
    return dataclasses.replace(gpu_shape(_camera("camera_speed-saev-ff", "camera_speed", "saev-small", lstm=False)),
                               preset="camera_speed-saev-ff-n4096")


def quick() -> TrainConfig:
    """A small vector run for a 2-core CPU: 64×64 networks, 128 envs × 32 steps, 6M steps (about 2.5 minutes)."""
    return TrainConfig(
        env=EnvConfig(num_envs=128, obs_mode="vector", episode_steps=LEARNING_EPISODE_STEPS),
        ppo=PPOConfig(num_steps=32, num_minibatches=4, update_epochs=4, learning_rate=1e-3),
        net=NetConfig(hidden=(64, 64)),
        preset="quick", total_steps=6_000_000, device="cpu",
        best_every=150,  # ~10 evaluations for best.pt in its 1,464 short iterations, as the thesis presets' 20 in 183
    )


QUICK_CAMERA_IMAGE = 24
"""Image side of quick-camera: 24×24 frames, whose encoder does 1/37 of the multiply-adds of the thesis' 96×96."""


QUICK_CAMERA_TEMPERATURE_SCALE = 8.0
"""quick-camera spreads saev-24's soft-argmax maps by running its temperature at 8x the trained 0.18 (the docstring says why)."""


QUICK_CAMERA_LSTM = THESIS_LSTM
"""quick-camera's policy and value networks end in an LSTM of 64, the thesis' recurrent size (the docstring says why)."""


QUICK_CAMERA_SEQUENCE = 32
"""Its sequences are one 32-step rollout long."""


QUICK_CAMERA_FOV_DEG = 53.0
"""quick-camera sees 53° ahead, twice SPEC §6's 26.5° (our extension; the docstring says why)."""


def quick_camera() -> TrainConfig:
    """A small camera_speed run for a 2-core CPU (1M steps, about 10 minutes): 24×24 frames of a 53° view through the
    frozen saev-24 (its soft-argmax temperature at 8x, compiled, bf16 where the CPU has bf16 convolutions), 64×64
    networks beside a 32×32 speed branch, each ending in an LSTM of 64 on 32-step sequences, 64 envs × 32 steps."""
    return TrainConfig(
        env=EnvConfig(num_envs=64, obs_mode="camera_speed", episode_steps=LEARNING_EPISODE_STEPS,
                      camera_width=QUICK_CAMERA_IMAGE, camera_height=QUICK_CAMERA_IMAGE,
                      camera_fov_deg=QUICK_CAMERA_FOV_DEG),
        ppo=PPOConfig(num_steps=32, num_minibatches=4, update_epochs=4, learning_rate=1e-3,
                      truncation_bootstrap="current_value", seq_len=QUICK_CAMERA_SEQUENCE),
        net=NetConfig(hidden=(64, 64), speed_hidden=(32, 32), lstm_size=QUICK_CAMERA_LSTM, encoder="saev-24",
                      encoder_bf16=cpu_bf16_is_fast(), encoder_compile=True,
                      encoder_temperature_scale=QUICK_CAMERA_TEMPERATURE_SCALE),
        preset="quick-camera", total_steps=1_000_000, device="cpu",
        best_every=122,  # 4 evaluations for best.pt in its 488 iterations (each renders and encodes up to 154k frames)
    )


THESIS_NAMES = ("vector-ff", "vector-lstm", "camera-saev-ff", "camera-saev-lstm", "camera-convae-ff", "camera-convae-lstm",
                "camera_speed-saev-ff", "camera_speed-saev-lstm")
"""SPEC §8's eight configurations, by preset name."""


PRESETS = {
    "vector-ff": vector_ff,
    "vector-lstm": vector_lstm,
    "camera-saev-ff": camera_saev_ff,
    "camera-saev-lstm": camera_saev_lstm,
    "camera-convae-ff": camera_convae_ff,
    "camera-convae-lstm": camera_convae_lstm,
    "camera_speed-saev-ff": camera_speed_saev_ff,
    "camera_speed-saev-lstm": camera_speed_saev_lstm,
    "camera-saev-ff-n256": camera_saev_ff_n256,
    "camera-saev-lstm-n256": camera_saev_lstm_n256,
    "camera-convae-ff-n256": camera_convae_ff_n256,
    "camera-convae-lstm-n256": camera_convae_lstm_n256,
    "camera_speed-saev-ff-n256": camera_speed_saev_ff_n256,
    "camera_speed-saev-lstm-n256": camera_speed_saev_lstm_n256,
    "camera_speed-saev-ff-n4096": camera_speed_saev_ff_n4096,
    "quick": quick,
    "quick-camera": quick_camera,
}


def preset(name: str, device: str = "") -> TrainConfig:
    """The config of a named preset, for ``device`` ('cpu', 'cuda[:i]'; '' = this machine's accelerator), which picks
    the shape (module docstring); ConfigError listing the names when unknown."""
    from gj_warp.errors import ConfigError

    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    if not device:
        return PRESETS[name]()
    _DEVICE_TYPE.append("cuda" if device.startswith("cuda") else "cpu")
    try:
        return dataclasses.replace(PRESETS[name](), device=device)
    finally:
        _DEVICE_TYPE.pop()

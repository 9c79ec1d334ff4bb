"""Named training configurations: the thesis' (SPEC §8) and ``quick``, a small vector run for this CPU.

The thesis presets keep its architectures (vector 3×512 tanh; camera 3×2048 tanh without bias on frozen
encoder features; camera_speed adds a 3×512 tanh branch; LSTM 64 per stream, sequences of 64), its
γ, λ, 3 epochs, time horizon 64, value weight 0.5 and the linear decay of lr, ε (0.2 → 0.1) and β
(1e-3 → 1e-5) over the run. The batch shape is batched-GPU instead of one Unity instance: 1024 envs × 64
steps per iteration in minibatches of 2048 (the original's vector batch size). The camera runs' learning
rate is ours (the original's 1e-7 barely learns); issue 7's ablation runs the original's.
"""

from __future__ import annotations

import torch

from gj_warp.config import EnvConfig
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig

THESIS_VECTOR_HIDDEN = (512, 512, 512)
THESIS_CAMERA_HIDDEN = (2048, 2048, 2048)
THESIS_SPEED_HIDDEN = (512, 512, 512)
THESIS_LSTM = 64


def _accelerator() -> str:
    return "cuda" if torch.cuda.is_available() else "cpu"


def _thesis(name: str, obs_mode: str, net: NetConfig, learning_rate: float, total_steps: int) -> TrainConfig:
    num_envs = 1024
    lstm = net.lstm_size > 0
    # minibatches of 2048 samples: 32 of the 65,536 samples, or of the 1024 sequences of 64 steps
    return TrainConfig(
        env=EnvConfig(num_envs=num_envs, obs_mode=obs_mode),
        ppo=PPOConfig(num_steps=64, num_minibatches=32, update_epochs=3, learning_rate=learning_rate, seq_len=64),
        net=net, preset=name, total_steps=total_steps, device=_accelerator(),
        checkpoint_every=10 if not lstm else 5,
    )


def vector_ff() -> TrainConfig:
    """Vector observations, 3×512 tanh, lr 1e-4, 3M steps (the thesis' vector configuration, feed-forward)."""
    return _thesis("vector-ff", "vector", NetConfig(hidden=THESIS_VECTOR_HIDDEN), 1e-4, 3_000_000)


def vector_lstm() -> TrainConfig:
    """Vector+LSTM, the thesis' upper baseline: 3×512 tanh then an LSTM of 64 per stream."""
    return _thesis("vector-lstm", "vector", NetConfig(hidden=THESIS_VECTOR_HIDDEN, lstm_size=THESIS_LSTM),
                   1e-4, 3_000_000)


def _camera(name: str, obs_mode: str, encoder: str, lstm: bool) -> TrainConfig:
    net = NetConfig(hidden=THESIS_CAMERA_HIDDEN, bias=False, speed_hidden=THESIS_SPEED_HIDDEN,
                    lstm_size=THESIS_LSTM if lstm else 0, encoder=encoder)
    return _thesis(name, obs_mode, net, 3e-5, 3_000_000)


def camera_saev_ff() -> TrainConfig:
    """CameraOnly with frozen SAEV features (48), 3×2048 tanh without bias."""
    return _camera("camera-saev-ff", "camera", "saev-small", lstm=False)


def camera_saev_lstm() -> TrainConfig:
    """CameraOnly+SAEV+LSTM."""
    return _camera("camera-saev-lstm", "camera", "saev-small", lstm=True)


def camera_convae_ff() -> TrainConfig:
    """CameraOnly with frozen ConvAE features (512)."""
    return _camera("camera-convae-ff", "camera", "convae-small", lstm=False)


def camera_convae_lstm() -> TrainConfig:
    """CameraOnly+ConvAE+LSTM."""
    return _camera("camera-convae-lstm", "camera", "convae-small", lstm=True)


def camera_speed_saev_ff() -> TrainConfig:
    """CameraSpeed: SAEV features through 3×2048 beside the two speeds through 3×512."""
    return _camera("camera_speed-saev-ff", "camera_speed", "saev-small", lstm=False)


def camera_speed_saev_lstm() -> TrainConfig:
    """CameraSpeed+SAEV+LSTM."""
    return _camera("camera_speed-saev-lstm", "camera_speed", "saev-small", lstm=True)


def quick() -> TrainConfig:
    """A small vector run for a 2-core CPU (6M steps, minutes), with 20 s episodes instead of SPEC's 5 s.

    Why 20 s: under the v0.2a reward the pace that maximises return is slow (a member-like approach along
    F_robot earns the ego bonus), and from most starts it does not reach the group within 300 steps;
    RESULTS.md's eval-pace section measures the trade-off with straight@V baselines. With 5 s episodes this
    preset learns to approach slowly and rarely joins in time; with 1200 steps it learns to join.
    """
    return TrainConfig(
        env=EnvConfig(num_envs=128, obs_mode="vector", episode_steps=1200),
        ppo=PPOConfig(num_steps=32, num_minibatches=4, update_epochs=4, learning_rate=1e-3),
        net=NetConfig(hidden=(64, 64)),
        preset="quick", total_steps=6_000_000, device="cpu",
    )


PRESETS = {
    "vector-ff": vector_ff,
    "vector-lstm": vector_lstm,
    "camera-saev-ff": camera_saev_ff,
    "camera-saev-lstm": camera_saev_lstm,
    "camera-convae-ff": camera_convae_ff,
    "camera-convae-lstm": camera_convae_lstm,
    "camera_speed-saev-ff": camera_speed_saev_ff,
    "camera_speed-saev-lstm": camera_speed_saev_lstm,
    "quick": quick,
}


def preset(name: str) -> TrainConfig:
    """The config of a named preset; ConfigError listing the names when unknown."""
    from gj_warp.errors import ConfigError

    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]()

"""Named training configurations: the thesis' (SPEC §8) and ``quick``, a small vector run for this CPU.

The thesis presets keep its architectures (vector 3×512 tanh; camera 3×2048 tanh without bias on frozen
encoder features; camera_speed adds a 3×512 tanh branch; LSTM 64 per stream, sequences of 64), its
γ (except vector-ff's), λ, 3 epochs, time horizon 64, value weight 0.5 and the linear decay of lr, ε (0.2 → 0.1) and β
(1e-3 → 1e-5) over the run. Ours, and said where they differ from SPEC:

- Episodes of 20 s (1200 steps) instead of SPEC §1's 5 s. Under the v0.2a reward the ego bonus of a
  member-like approach (+0.0096 a step) exceeds the step cost (0.008), so the return-maximising pace is
  slow and from most starts does not reach the group within 300 steps: RESULTS.md's eval-pace section
  measures it (straight@1.5 m/s, 43.5 % success, has about the best return; the quick preset trained on 5 s
  episodes joins in 2.5 % of them). With 1200 steps the same learner joins in 96.5 %. Evaluation runs on the
  checkpoint's own config, so baselines are compared on the same 20 s episodes. Known problem: over 1200
  steps lingering on the approach can outearn a join (up to 1200 × 0.0016 ≈ 1.9 against +1), and some
  vector-ff seeds drift into it late in training (at γ 0.99, H100 seed 0: 39.7 % success; RESULTS.md eval-gpu and
  eval-cpu-vector-ff-*); vector-lstm and camera_speed-saev-ff did not.
- Besides the final checkpoint every run keeps best.pt (gj_warp/ppo/best.py): the policy is run
  deterministically on 128 fixed episodes every 20 iterations (9 times in 3M steps) and the checkpoint that
  joined most often is kept, because of the lingering drift above. On the CPU it turned two drifted
  vector-ff runs (final 89.3 % and, at γ 0.998, 33.2 %) into 97.5 % and 96.4 % on 1000 evaluation episodes
  (RESULTS.md eval-cpu-vector-ff-best). It cannot rescue a run that never joined reliably: seed 2 peaked at
  80 % in its evaluations and its best.pt joins in 80.6 % (seed 0: 99.0 %; eval-cpu-vector-ff-best-seeds02).
- vector-ff discounts with γ 0.998 instead of 0.99: at 60 steps a second, 0.99 looks about 100 steps
  (1.7 s) ahead, less than most approaches take, and 0.998 (500 steps, 8 s) fits the 20 s episodes.
  Measured on the CPU, 3 seeds each, best.pt on 1000 evaluation episodes: γ 0.99 joins in 99.0 / 97.5 /
  80.6 %, γ 0.998 in 99.8 / 96.4 / 99.4 %, and sooner (3.4-5.0 s against 6.9-9.2 s to join; RESULTS.md
  eval-cpu-vector-ff-best*, eval-cpu-vector-ff-gamma0.998-best). vector-lstm keeps 0.99: it joined in 100 %
  with it on the H100 and on the CPU, and 0.998 has not been measured for it.
- The batch shape is batched-GPU instead of one Unity instance: 256 envs × 64 steps per iteration in
  minibatches of 2048 samples (the original's vector batch size), 8 per epoch, so 3M steps are 183 PPO
  iterations of 24 gradient steps (the original's buffer of 10,240 with 3 epochs made ~4,400 gradient
  steps in 3M, as these do). Recurrent runs use 2 minibatches of 128 sequences (8,192 samples): each
  minibatch replays its sequences through the LSTM one step at a time, so fewer, larger ones train faster.
- Learning rates are ours. Vector 3e-4 instead of the thesis' 1e-4: vector-ff trained for 3M steps in this
  shape on the CPU (seed 0) joins in 98.3 % of 1000 evaluation episodes with 3e-4 and 94.6 % with 1e-4
  (mean return +0.58 vs −1.51; RESULTS.md eval-vector-lr-cpu). Camera 1e-4 (the original's
  1e-7 barely learns; issue 7's ablation runs it): the hidden-to-hidden layers of the 3×2048 networks have 4x
  the fan-in of the vector ones, so under Adam the same step moves their pre-activations about 4x more,
  and 1e-4 there is about vector 3e-4 by that measure. On CUDA the camera runs' frozen encoder runs in bf16.
"""

from __future__ import annotations

import torch

from gj_warp.config import EnvConfig
from gj_warp.ppo.config import NetConfig, PPOConfig, TrainConfig

THESIS_VECTOR_HIDDEN = (512, 512, 512)
THESIS_CAMERA_HIDDEN = (2048, 2048, 2048)
THESIS_SPEED_HIDDEN = (512, 512, 512)
THESIS_LSTM = 64
VECTOR_LEARNING_RATE = 3e-4
CAMERA_LEARNING_RATE = 1e-4


def _accelerator() -> str:
    return "cuda" if torch.cuda.is_available() else "cpu"


LEARNING_EPISODE_STEPS = 1200
"""Episode limit of the learning presets: 20 s (SPEC §1 says 5 s; the module docstring says why not)."""


VECTOR_FF_GAMMA = 0.998
"""γ of vector-ff (the thesis' 0.99 elsewhere; the module docstring says why)."""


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
    """Vector observations, 3×512 tanh, lr 3e-4, γ 0.998, 3M steps (the thesis' vector configuration, feed-forward)."""
    return _thesis("vector-ff", "vector", NetConfig(hidden=THESIS_VECTOR_HIDDEN), VECTOR_LEARNING_RATE, 3_000_000,
                   gamma=VECTOR_FF_GAMMA)


def vector_lstm() -> TrainConfig:
    """Vector+LSTM, the thesis' upper baseline: 3×512 tanh then an LSTM of 64 per stream."""
    return _thesis("vector-lstm", "vector", NetConfig(hidden=THESIS_VECTOR_HIDDEN, lstm_size=THESIS_LSTM),
                   VECTOR_LEARNING_RATE, 3_000_000)


def _camera(name: str, obs_mode: str, encoder: str, lstm: bool) -> TrainConfig:
    net = NetConfig(hidden=THESIS_CAMERA_HIDDEN, bias=False, speed_hidden=THESIS_SPEED_HIDDEN,
                    lstm_size=THESIS_LSTM if lstm else 0, encoder=encoder, encoder_bf16=_accelerator() == "cuda")
    return _thesis(name, obs_mode, net, CAMERA_LEARNING_RATE, 3_000_000)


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
        best_every=150,  # ~10 evaluations for best.pt in its 1,464 short iterations, as the thesis presets' 20 in 183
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

"""Named training configurations: the thesis' (SPEC §8), ``quick``, a small vector run for this CPU, and
``quick-camera``, a small camera_speed run for it.

The thesis presets keep its architectures (vector 3×512 tanh; camera 3×2048 tanh without bias on frozen
encoder features; camera_speed adds a 3×512 tanh branch; LSTM 64 per stream, sequences of 64), its γ 0.99,
λ 0.95, 3 epochs, time horizon 64, value weight 0.5 and the linear decay of lr, ε (0.2 → 0.1) and β
(1e-3 → 1e-5) over the run. Every preset trains on the *default task* (gj_warp.config.EnvConfig), our
extension of the thesis'. What differs from SPEC, and the measurement behind each change:

- The task. Under the thesis' v0.2a reward the ego bonus of a member-like step (+0.0096) exceeds the step
  cost (0.008), so a slow approach that never joins pays best (RESULTS.md eval-pace), learners drifted into
  lingering on some seeds and were ruder than the baselines (25 intrusion steps against straight's 10.9).
  The default task's 'polite' reward drops that bonus, points the way with a progress potential (0.5 per
  metre, potential-based, so no loop earns it) and charges 0.1 for every step inside a personal space; a
  constructed polite join beats the direct path through a personal space, a slow join and lingering
  (tests/test_reward_design.py; RESULTS.md reward-polite for the baselines on 1000 episodes).
- Vector observations in the robot's frame (EnvConfig.obs_frame = 'robot'): the robot's velocity and the
  humans' offsets and velocities are given along the forward and right axes its action thrusts along.
  In the world frame (SPEC §6) PPO under the polite reward learnt a straight approach through the personal
  spaces (quick, H100: 11.8 intrusion steps); in the robot frame it rounds the humans on every seed
  (quick: 1.3-3.0 over 7 runs). The camera modes were egocentric all along.
- Episodes of 20 s (1200 steps) instead of SPEC §1's 5 s: from the far starts even a straight run at full
  speed needs more than 5 s.
- vector-ff and vector-lstm train for 6M steps instead of 3M: in 3M they settle on the straight approach on
  3 of 5 seeds (vector-ff) and 4 of 4 (vector-lstm), 9-10 intrusion steps; in 6M every seed learns to round
  the humans (1.1-1.7 and 1.7-6.1 intrusion steps; RESULTS.md learning-ablation and seeds-gpu-*).
  The camera presets keep 3M: in 3M camera_speed-saev-ff joins on every seed (one H200, seeds 0-4: 100 %,
  8.3-10.3 intrusion steps against straight's 10.9 and sfm's 15.7; RESULTS.md seeds-gpu-camera, and the same
  on an H100, seeds-gpu-camera-h100, both under warp 1.19.0), but how politely is a draw that any change of the
  numerics retakes: under warp 1.20.1, whose renderer rounds a few pixels in 100,000 otherwise, the same seeds end at
  9.3-23.4, only seed 0 below straight (seeds-gpu-camera-warp120); 6M is not measured. Their encoder stays direct and
  eager on the GPU: compiled in space-to-depth layout (NetConfig.encoder_layout) it trains twice as fast and joins on
  every seed, but seeds 1 and 4 came out ruder (21.1 and 13.5 intrusion steps; seeds-gpu-camera-s2d). On CUDA a feed-forward preset's
  update runs as CUDA graphs (TrainConfig.update_graph, on by default): the same weights bit for bit
  (tests/test_ppo_cuda_graph.py, on an H100 and, with camera_speed-saev-ff's own networks, on an H200), 1.46x as
  fast at 256 envs (BENCHMARKS.md train-cuda-camera), and so does each rollout step (TrainConfig.rollout_graph): the
  same weights bit for bit again (tests/test_rollout_graph.py; seeds 0-4 at 3M on an H100 evaluate to the eager
  rollout's floats, RESULTS.md seeds-gpu-camera-rollout-graph), 1.10x for camera_speed-saev-ff and 2.9x for vector-ff
  at 256 envs (train-cuda-rollout, train-cuda-vector-rollout). At 4,096 envs and 30M steps (seeds-gpu-camera-4096, seeds 0-2)
  camera_speed-saev-ff joined on every seed with 6.1-10.2 intrusion steps, and with its networks in bf16
  (NetConfig.networks_bf16) and the column renderer (EnvConfig.camera_layout), at 1.13x the rate, with 5.8-8.3
  (seeds-gpu-camera-4096-bf16), under warp 1.20.1 with 4.8-7.4 (seeds-gpu-camera-4096-warp120, seeds 0-3): that
  shape is the preset camera_speed-saev-ff-n4096, the one to learn from pixels with on a GPU.
- Besides the final checkpoint every run keeps best.pt (gj_warp/ppo/best.py): the policy run
  deterministically on 128 fixed episodes every 20 iterations, the checkpoint that joined most often kept.
  It rescued runs that drifted under v0.2a; every result quoted above is of the final checkpoint.
- The batch shape is batched-GPU instead of one Unity instance: 256 envs × 64 steps per iteration in
  minibatches of 2048 samples (the original's vector batch size), 8 per epoch. Recurrent runs use 2
  minibatches of 128 sequences (8,192 samples): each minibatch replays its sequences through the LSTM one
  step at a time, so fewer, larger ones train faster.
- Learning rates are ours. Vector 3e-4 instead of the thesis' 1e-4: vector-ff on v0.2a in this shape on the
  CPU (seed 0) joined in 98.3 % with 3e-4 and 94.6 % with 1e-4 (RESULTS.md eval-vector-lr-cpu). Camera 1e-4
  (the original's 1e-7 barely learns; issue 7's ablation runs it): the hidden-to-hidden layers of the 3×2048
  networks have 4x the fan-in of the vector ones, so under Adam the same step moves their pre-activations
  about 4x more, and 1e-4 there is about vector 3e-4 by that measure. On CUDA the camera runs' frozen
  encoder runs in bf16.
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


def _accelerator() -> str:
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


CAMERA_THROUGHPUT_ENVS = 4096
"""Envs of camera_speed-saev-ff-n4096, the shape at which camera training reaches 80 % of its encoder's images/s."""


CAMERA_THROUGHPUT_STEPS = 30_000_000
"""Budget of camera_speed-saev-ff-n4096: 10x the thesis' 3M (its docstring says why)."""


def camera_speed_saev_ff_n4096() -> TrainConfig:
    """camera_speed-saev-ff in the GPU's throughput shape: 4,096 envs × 64 steps in 32 minibatches of 8,192, 30M
    steps (114 iterations), the frozen encoder compiled in space-to-depth layout, the networks' hidden layers under
    bf16 autocast on CUDA and the column renderer; the thesis' networks, learning rate and schedules otherwise.
    On one H100 it trains at 153.9k env-steps/s, 81.6 % of its encoder's 188.7k images/s (BENCHMARKS.md
    train-cuda-precision; the preset at 256 envs: 57.4k, train-cuda-epilogue-h100), so at that rate its 30M steps
    take 195 s (with float32 networks and the per-pixel renderer, one run at a time, they took 249-271 s).

    Why a preset: at the preset's 3M steps how politely the policy joins is a draw that any change of the numerics
    retakes (12 of 20 runs over four numerics pass wider than straight, RESULTS.md seeds-gpu-camera-warp120 and
    the sections it names); in this shape 14 of 14 runs did, over three: float32 networks and the per-pixel
    renderer under warp 1.19.0 (seeds-gpu-camera-4096, seeds 0-4, 6.1-10.2 intrusion steps), this command under
    1.19.0 (seeds-gpu-camera-4096-bf16, 5.8-8.3) and under 1.20.1 (seeds-gpu-camera-4096-warp120, seeds 0-3,
    4.8-7.4), against straight's 10.9, every run joining in 100 % of 1000 episodes. Its policy's log σ falls to
    -0.15 over its 10,944 Adam steps, where the preset's 4,392 leave it at -0.03 to -0.05: the preset ends still
    exploring. On a CPU it builds (float32 networks, as the encoder) but is not meant to run: 4,096 96×96 cameras.
    """
    base = camera_speed_saev_ff()
    cuda = base.device == "cuda"
    return dataclasses.replace(
        base, preset="camera_speed-saev-ff-n4096", total_steps=CAMERA_THROUGHPUT_STEPS,
        env=base.env.replace(num_envs=CAMERA_THROUGHPUT_ENVS, camera_layout="column"),
        ppo=dataclasses.replace(base.ppo, num_minibatches=32),
        net=dataclasses.replace(base.net, encoder_layout="space_to_depth", encoder_compile=True, networks_bf16=cuda),
    )


def quick() -> TrainConfig:
    """A small vector run for a 2-core CPU on the default task (6M steps, about 2.5 minutes): 64×64 networks,
    lr 1e-3, 128 envs × 32 steps. On this CPU it joins politely on every seed measured (RESULTS.md
    seeds-cpu-quick)."""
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
    """A small camera_speed run for a 2-core CPU on the default task (1M steps, about 10 minutes on 2 AVX2 cores): 24×24
    frames of a 53° view (twice SPEC §6's 26.5°, our extension; below) through the frozen SAEV ``saev-24`` (the
    thesis' encoder trained on 24×24 frames for 8 CPU minutes, RESULTS.md sae-saev-24) with its soft-argmax
    temperature at 8x the trained one (below), under torch.compile, in bf16 where oneDNN has bf16 convolutions for
    the CPU and in float32 elsewhere (below), 64×64 networks beside a 32×32 branch for the two speeds, each ending in
    an LSTM of 64 trained on sequences of one 32-step rollout (below), lr 1e-3, 64 envs × 32 steps. On an AVX2 EPYC
    it joins in 100 % of 1000 episodes on each of seeds 0-4 and passes wider than straight on each (4.0-6.9
    intrusion steps, mean 4.8, against straight's 10.9; return 1.53-1.90, mean 1.79; displacement 0.11-0.19 m
    against sfm's 0.54), training in 593-605 s two runs at a time (RESULTS.md learning-quick-camera-fov53; at
    26.5°, 7.2-8.0, 1.30-1.49 in 542-589 s: seeds-cpu-quick-camera-fused). Before the LSTM, on the project's AVX512
    Xeon the feed-forward preset at 26.5° joined in 100 % on each seed in 128-148 s (seeds-cpu-quick-camera). A
    machine without a C++ compiler gets a ConfigError naming --net.no-encoder-compile.

    Why this shape, measured on this CPU (2 shared cores, 1 torch thread, tree of a72f49b; a Xeon with AVX512-BF16):
    - Rendering and encoding, env.step + the frozen encoder per env-step: 24×24 with the bf16 encoder 5.7k /
      10.0k / 11.2k env-steps/s at 16 / 64 / 256 envs, in float32 3.1-3.2k; 32×32 in bf16 4.0k / 4.8k / 3.6k.
      So 24×24 and bf16; the humans stay visible there (several pixels wide within a few metres).
    - Training at 64 envs: 3.6k env-steps/s with the default final_obs bootstrap (a72f49b's trainer encodes
      every env's final observation on every step), 5.8k with 'current_value' (no second encoding; a
      truncation is rare once the policy joins), 1.4k with the encoder in float32; 128 envs gave 3.8k against
      3.6k, so 64.
    - The compiled encoder (NetConfig.encoder_compile): training at 8.9k env-steps/s against 6.6k eager
      (BENCHMARKS.md train-cpu, bench.py train --encoder-forms eager compiled; two earlier pairs of 25
      iterations: 8.7k against 5.6-6.0k); the first calls of each process compile it (~20 s with an empty
      inductor cache). The 96×96 fp32 encoder gains nothing from it on this CPU (62 env-steps/s either way). Seeds 0-4 compiled: 100 %
      success each, return 0.66-0.86, 10.4-11.1 intrusion steps (2 seeds a little above straight's 10.9),
      128-148 s; eager (a72f49b, under more load): 99.8-100 %, 0.76-0.85, 10.6-10.8, 209-279 s (RESULTS.md
      seeds-cpu-quick-camera-eager). Neither rounds the humans (below).
    - The encoder's precision follows the CPU (gj_warp.sae.fold.cpu_bf16_is_fast). On 2026-12-18 the project's
      2 cores were an AVX2-only AMD EPYC, where torch runs bf16 convolutions through a generic fallback: training
      at 230 env-steps/s in bf16 (compiled; 248 eager) against 2,063 in float32 (compiled; 1,728 eager; BENCHMARKS.md
      train-cpu-avx2, measured again by bench.py: 249-251 against 1,846-2,111), so a
      1M-step run would have taken 72 minutes. There the preset runs float32: seeds 0-4 joined in 100 % of 1000
      episodes each, return 0.74-0.93, 10.2-11.5 intrusion steps (seeds 1 and 3 at or above straight's 10.87),
      training in 485-537 s two runs at a time (RESULTS.md seeds-cpu-quick-camera-avx2).
    - Budget: 2M steps (seeds 0 and 1, 9.4 minutes side by side under load) joined as often, their training
      return flat after ~300k steps, so 1M (RESULTS.md learning-quick-camera). What 1M steps do not learn is to
      round the humans: the policies pass about as close as straight (10.6-10.8 intrusion steps against its
      10.9), as the vector quick does at 1M steps (11.5; it rounds them with its 6M).
    - The encoder: an untrained SAEV of the same shape did better on 3 seeds (return 1.15-1.17 against
      saev-24's 0.76-0.85, 9.1-9.3 intrusion steps): its near-uniform maps barely move its points, which the
      observation normaliser turns into smooth image features, while saev-24's peaked maps make its points jump
      across the image: SPEC §7's presence term 0.1·(ρ − 1)² pulls ρ to 1, which a 10×10 map reaches by going
      one-hot (held-out ρ 0.81; the 96×96 encoders' 82×82 maps stay near 0.002).
    - So the preset spreads saev-24's maps (NetConfig.encoder_temperature_scale = 8: softmax(h / 8α), α = 0.18
      as trained), keeping its pretrained convolutions. Before training, scripts/probe_encoder.py measures the
      features on sfm and random episodes (RESULTS.md probe-saev-24): as trained, a jump ratio of 0.015 and
      probe R² 0.80 / 0.79 for the centre's and the nearest human's distance ahead; at 8x 0.003 and 0.93 / 0.92,
      mean presence 0.30 (16x: 0.002, 0.95 / 0.95, presence 0.03). Trained (AVX2 EPYC, float32, seeds 0 and 1,
      RESULTS.md learning-quick-camera-temperature): return 1.05-1.21 at 8x and 1.09-1.10 at 16x against
      0.82-0.85 as trained, 9.1-9.6 intrusion steps against 10.6-10.9; on seeds 0-4 at 8x return 0.94-1.21
      (mean 1.11, as trained 0.74-0.93, mean 0.83) and 9.0-10.1 intrusion steps (as trained 10.2-11.5, two seeds
      at or above straight's 10.87), displacement 0.21-0.23 m (sfm 0.54; seeds-cpu-quick-camera-t8 against
      seeds-cpu-quick-camera-avx2). It still did not round the humans as the vector quick does (1.1-2.6).
    - Memory (NetConfig.lstm_size = 64, PPOConfig.seq_len = 32): the camera saw 26.5° ahead, so a human the robot
      is passing is out of view, and a feed-forward policy cannot steer round what it no longer sees. Tried on
      seeds 0 and 1 (AVX2 EPYC, float32, two at a time, RESULTS.md learning-quick-camera-memory): 3M steps
      instead of 1M gave return 1.18 / 0.86 and 9.2 / 10.1 intrusion steps (1M: 1.21 / 1.05, 9.1 / 9.6); 4x
      wider networks (256×256 beside 64×64) 1.17 / 0.90 and 8.4 / 10.3; the LSTM 1.44 / 1.73 and 7.6 / 5.0, in
      812-816 s of training against 584-598 s (the recurrent update replays each minibatch's sequences step by
      step). On seeds 0-4: return 1.24-1.73 (mean 1.51) against the feed-forward preset's 0.94-1.21 (mean 1.11),
      5.0-8.9 intrusion steps (mean 7.0) against 9.0-10.1 (mean 9.4), displacement 0.13-0.21 m against 0.21-0.23,
      better on every seed (seeds-cpu-quick-camera-lstm against seeds-cpu-quick-camera-t8); 740-899 s of
      training (seed 4 alone; 2 and 3 partly beside a test run), within the 15 minutes it is meant for. Still
      not the vector quick's 1.1-2.6: seed 4 (8.9) passes barely wider than its feed-forward run (9.05).
    - The recurrent update replays a minibatch's sequences in one fused LSTM call (networks.replay_lstm), not
      one LSTMCell call per step: 2,028 against 1,494 env-steps/s (BENCHMARKS.md train-cpu-avx2-lstm-fused),
      542-589 s of training. The same recurrence up to summation order, but each seed takes another path: on
      seeds 0-4 return 1.30-1.49 (mean 1.38), 7.2-8.0 intrusion steps (mean 7.6), displacement 0.18-0.22 m,
      a narrower spread with a better worst seed than before (RESULTS.md seeds-cpu-quick-camera-fused).
      Its training return still rose at 1M, but 1.4M (seeds 0 and 1, 828-836 s) gave 1.14 / 1.68 and 8.6 / 5.8
      against 1M's 1.31 / 1.32 and 8.0 / 8.0 (RESULTS.md learning-quick-camera-budget-lstm), so 1M stays.
    - The view (EnvConfig.camera_fov_deg = 53): where the 26.5° LSTM preset still intruded (seed 0, 256 episodes of
      its own config), the nearest human was outside the view on 83 % of its intrusion steps (straight: 53 %),
      mostly in the last 2 m before the join: it intrudes on the human beside it, whom it cannot see. With the
      view doubled (saev-24, trained on 26.5° frames, unchanged) seeds 0-4 joined in 100 % each, return
      1.90 / 1.53 / 1.90 / 1.78 / 1.86 against 1.31 / 1.32 / 1.31 / 1.49 / 1.49 at 26.5°, 4.0 / 6.9 / 4.2 / 4.8 / 4.1
      intrusion steps against 8.0 / 8.0 / 7.3 / 7.2 / 7.6, displacement 0.11-0.19 m against 0.18-0.22: better on
      every seed (RESULTS.md learning-quick-camera-fov53 against seeds-cpu-quick-camera-fused). At 53° a human is
      half as wide in pixels, and the 8x temperature still serves: the probe on 53° frames (RESULTS.md
      probe-saev-24-fov53) gives a jump ratio of 0.005 and R² 0.90 / 0.90 for the centre's and the nearest human's
      distance ahead at 8x, 4x and 16x alike, against 0.032 and 0.86 / 0.86 as trained.
    """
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


PRESETS = {
    "vector-ff": vector_ff,
    "vector-lstm": vector_lstm,
    "camera-saev-ff": camera_saev_ff,
    "camera-saev-lstm": camera_saev_lstm,
    "camera-convae-ff": camera_convae_ff,
    "camera-convae-lstm": camera_convae_lstm,
    "camera_speed-saev-ff": camera_speed_saev_ff,
    "camera_speed-saev-lstm": camera_speed_saev_lstm,
    "camera_speed-saev-ff-n4096": camera_speed_saev_ff_n4096,
    "quick": quick,
    "quick-camera": quick_camera,
}


def preset(name: str) -> TrainConfig:
    """The config of a named preset; ConfigError listing the names when unknown."""
    from gj_warp.errors import ConfigError

    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]()

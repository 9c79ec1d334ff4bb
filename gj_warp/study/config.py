"""The study's configuration: every budget is a field, and the three sizes are plain functions.

``full_size()`` is the thesis study on one GPU, ``quick_size()`` the same study shrunk to finish in about
half an hour on a 2-core CPU, ``tiny_size()`` (with --quick) the end-to-end test size. Presets of
gj_warp.ppo.presets give each configuration its architecture and PPO shape; the study overrides only
what its fields name (a 0 or an empty tuple keeps the preset's value).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Annotated, Literal

import tyro

from gj_warp.config import REWARD_PRESETS, EnvConfig, ObsFrame, RewardPreset, checks_are_deferred
from gj_warp.errors import ConfigError

THESIS_CONFIGS = ("vector-ff", "vector-lstm", "camera-saev-ff", "camera-saev-lstm", "camera-convae-ff",
                  "camera-convae-lstm", "camera_speed-saev-ff", "camera_speed-saev-lstm")
"""The configurations of SPEC §8, by the names of their presets in scripts/train.py."""

Size = Literal["full", "quick", "tiny"]

THESIS_TASK_STEPS = 300
"""The thesis' episode limit: 5 s (SPEC §1)."""


@dataclass(frozen=True)
class StudyConfig:
    """One study: what to train and evaluate, with which budgets, and where the results go."""

    size: Annotated[Size, tyro.conf.Suppress] = "full"
    """Name of the size (labels the RESULTS.md sections: study-<size>-...); set by --quick / --tiny only."""
    out: str = "runs/study"
    """Folder of every step's outputs and its done.json marker (the study resumes from it)."""
    device: str = "cpu"
    """Device of envs, networks and autoencoders ('cpu', 'cuda', 'cuda:0')."""
    results_path: str = "RESULTS.md"
    """The markdown file whose study-<size>-* sections the report rewrites."""
    figures_dir: str = ""
    """Where the figures and the MP4 go ('' = <out>/figures); docs/study keeps them beside RESULTS.md in git."""
    max_minutes: float = 0.0
    """Wall-clock budget of this invocation (0 = none): training stops with a checkpoint when it is used, no
    new step starts, and the next invocation resumes where this one stopped."""
    report_only: bool = False
    """Run nothing: regenerate the figures and the RESULTS.md sections from what <out> holds."""
    whole_steps: bool = False
    """With max_minutes: start a training step only when the time its configuration took before (else the longest
    training step done) fits in what is left, for the last call of a GPU lease, whose unfinished runs are lost with
    the machine."""
    workers: int = 1
    """Steps run at once, each in its own process sharing the device (1 = one after another, in this process).
    Most steps leave a GPU idle between small kernel launches, so 3 make better use of one GPU; on a CPU, 1."""

    configs: tuple[str, ...] = THESIS_CONFIGS
    """Configurations of the main study (K = 2 humans)."""
    thesis_task_configs: tuple[str, ...] = THESIS_CONFIGS
    """Configurations trained again on the thesis' own task (v0.2a reward, world-frame vectors, 5 s episodes; the
    group 'thesis-task'); empty = none."""
    seeds: int = 3
    """Training seeds per configuration (seeds 0..seeds-1); at least 3 (2 at the tiny size)."""
    num_envs: int = 0
    """Training envs per run (0 = the preset's: 256)."""
    num_steps: int = 0
    """Rollout length T per iteration (0 = the preset's: 64); LSTM runs need a multiple of lstm_seq_len."""
    num_minibatches: int = 0
    """Minibatches per epoch (0 = the preset's: 8, or 2 for recurrent runs)."""
    lstm_num_minibatches: int = 0
    """Minibatches per epoch of recurrent runs (0 = the preset's, or num_minibatches when that is set). Each
    minibatch replays its sequences step by step through the LSTM (64 cell steps, forward and backward, per
    minibatch), which bounds recurrent training on a GPU; fewer, larger minibatches cut that replay count
    (the presets' 2 give vector-lstm 37.6k env-steps/s on an H100, BENCHMARKS.md train-cuda)."""
    lstm_seq_len: int = 0
    """Sequence length of recurrent training (0 = the preset's: 64)."""
    vector_steps: int = 1_500_000
    """Env steps of a feed-forward vector run (0 = the preset's)."""
    vector_lstm_steps: int = 1_000_000
    """Env steps of a vector+LSTM run (0 = the preset's)."""
    camera_steps: int = 400_000
    """Env steps of a feed-forward camera or camera_speed run (0 = the preset's)."""
    camera_lstm_steps: int = 262_144
    """Env steps of a camera or camera_speed run with an LSTM (0 = the preset's)."""
    vector_hidden: tuple[int, ...] = ()
    """Hidden widths of vector networks (() = the preset's 3×512)."""
    camera_hidden: tuple[int, ...] = ()
    """Hidden widths of camera networks on the encoder features (() = the preset's 3×2048)."""
    speed_hidden: tuple[int, ...] = ()
    """Hidden widths of the camera_speed branch for the two speeds (() = the preset's 3×512)."""
    lstm_size: int = 0
    """LSTM units per stream in the recurrent configurations (0 = the preset's: 64)."""
    vector_learning_rate: float = 0.0
    """Adam learning rate of vector runs (0 = the preset's: 3e-4)."""
    camera_learning_rate: float = 0.0
    """Adam learning rate of camera runs (0 = the preset's: 1e-4)."""
    gamma: float = 0.0
    """Discount factor of every run (0 = the preset's: SPEC §8's 0.99)."""
    camera_truncation_bootstrap: Literal["", "final_obs", "current_value"] = ""
    """How camera runs bootstrap truncated episodes ('' = the preset's: 'final_obs', or 'current_value' where the preset
    stacks features; see PPOConfig.truncation_bootstrap)."""
    image_size: int = 96
    """Side of the camera images and of the autoencoders' input (SPEC §6: 96; smaller only on the CPU)."""
    episode_steps: int = EnvConfig.episode_steps
    """Episode limit in steps (the default task's 1200; SPEC §1's thesis: 300)."""
    reward_preset: RewardPreset = EnvConfig.reward_preset
    """Reward weights: the default task's 'polite' or one of SPEC §5's thesis presets."""
    obs_frame: ObsFrame = EnvConfig.obs_frame
    """Frame of the vector observations: the default task's 'robot' or the thesis' 'world' (EnvConfig.obs_frame);
    the thesis' task is --reward-preset v0.2a --obs-frame world --episode-steps 300."""

    sae_steps: int = 1500
    """Most optimiser steps of each autoencoder (SAEV, ConvAE); held-out patience may stop it earlier."""
    sae_batch_size: int = 64
    """Triplets per autoencoder step."""
    sae_num_envs: int = 64
    """Envs rendering autoencoder training frames."""
    sae_heldout_triplets: int = 256
    """Held-out triplets of each autoencoder (early stopping, tracking error)."""
    sae_eval_every: int = 100
    """Autoencoder steps between held-out evaluations."""
    sae_patience: int = 10
    """Held-out evaluations without improvement before an autoencoder stops."""
    sae_max_minutes: float = 1.0
    """Wall-clock limit of each autoencoder's training (a step starts only with this much budget left)."""

    eval_episodes: int = 1000
    """Random episodes per evaluated policy (and the 8 demo starts)."""
    eval_num_envs: int = 1000
    """Envs stepped together for the random episodes."""
    eval_seed: int = 12345
    """Seed of the evaluation starts, the same for every policy."""
    evaluate_checkpoint: Literal["best", "final"] = "best"
    """Which checkpoint of a trained run is evaluated: 'best' (its best.pt, the checkpoint whose deterministic
    policy joined most often in the trainer's evaluations, gj_warp/ppo/best.py; the final one when a run kept
    none) or 'final'."""
    best_every: int = 0
    """Iterations between the evaluations that choose each run's best.pt (0 = the preset's: 20, so 4 in a
    1M-step camera run, each rendering and encoding 128 envs until their episodes end). With
    evaluate_checkpoint = 'final' no run keeps a best.pt, so none of them evaluates."""
    log_eval_envs: int = 8
    """Envs of the random episodes whose episodes go to MCAP (the 8 demo envs are always logged)."""
    eval_reserve_s: float = 45.0
    """With max_minutes: an evaluation starts only with this much budget left."""
    report_reserve_s: float = 60.0
    """With max_minutes: budget kept for the figures and the report at the end."""

    reference_config: str = "vector-lstm"
    """The configuration whose mean return is 100 % relative performance (SPEC §9: Vector+LSTM); groups
    that did not train it fall back to vector-ff."""
    humans: tuple[int, ...] = (3, 4)
    """Beyond the thesis: the group sizes K of the extra studies (empty = none)."""
    humans_configs: tuple[str, ...] = ("vector-lstm", "camera_speed-saev-ff")
    """Configurations trained again with K humans: issue 15 asks for at least these two, and vector-lstm is SPEC
    §9's reference, so each group's relative performance is against its own Vector+LSTM runs."""
    ablation_config: str = "camera_speed-saev-ff"
    """Beyond the thesis: the configuration trained again with the original's camera learning rate and batch
    ('' = no ablation); it is compared with the same configuration of the main study."""
    ablation_learning_rate: float = 1e-7
    """The original's camera learning rate (SPEC §8)."""
    ablation_minibatch_size: int = 256
    """The original's camera batch size (samples per minibatch, ML-Agents' batch_size)."""

    video_every: int = 3
    """Steps between two frames of the side-by-side MP4 (3 = 20 frames per simulated second, real time)."""

    def __post_init__(self) -> None:
        if checks_are_deferred():
            return
        _choice("size", self.size, ("full", "quick", "tiny"))
        if not isinstance(self.out, str) or not self.out:
            raise ConfigError(f"StudyConfig.out = {self.out!r} is not allowed; expected a folder path")
        if not isinstance(self.device, str) or not (self.device == "cpu" or self.device.startswith("cuda")):
            raise ConfigError(f"StudyConfig.device = {self.device!r} is not allowed; expected 'cpu' or 'cuda[:i]'")
        if not self.configs:
            raise ConfigError("StudyConfig.configs = () is not allowed; expected at least one configuration")
        for name in ("configs", "humans_configs", "thesis_task_configs"):
            for config in getattr(self, name):
                _choice(name, config, THESIS_CONFIGS)
        if self.ablation_config:
            _choice("ablation_config", self.ablation_config, THESIS_CONFIGS)
        _choice("reference_config", self.reference_config, ("vector-ff", "vector-lstm"))
        least = 2 if self.size == "tiny" else 3
        _number("seeds", self.seeds, least, 1000, integer=True,
                note=" (2 only at the tiny size)" if self.size != "tiny" else "")
        _number("workers", self.workers, 1, 64, integer=True)
        for name in ("num_envs", "num_steps", "num_minibatches", "lstm_num_minibatches", "lstm_seq_len", "lstm_size",
                     "best_every"):
            _number(name, getattr(self, name), 0, 1 << 24, integer=True)
        for name in ("vector_steps", "vector_lstm_steps", "camera_steps", "camera_lstm_steps"):
            _number(name, getattr(self, name), 0, 1 << 40, integer=True)
        for name in ("sae_steps",
                     "sae_batch_size", "sae_num_envs", "sae_heldout_triplets", "sae_eval_every", "sae_patience",
                     "eval_episodes", "eval_num_envs", "episode_steps", "ablation_minibatch_size", "video_every"):
            _number(name, getattr(self, name), 1, 1 << 40, integer=True)
        _number("log_eval_envs", self.log_eval_envs, 0, self.eval_num_envs, integer=True)
        _number("eval_seed", self.eval_seed, 0, (1 << 31) - 1, integer=True)
        _number("image_size", self.image_size, 16, 1024, integer=True)
        for name in ("vector_learning_rate", "camera_learning_rate", "gamma"):
            _number(name, getattr(self, name), 0.0, 1.0)
        _number("ablation_learning_rate", self.ablation_learning_rate, 1e-12, 1.0)
        if not isinstance(self.whole_steps, bool):
            raise ConfigError(f"StudyConfig.whole_steps must be a bool, got {self.whole_steps!r}")
        for name in ("max_minutes", "sae_max_minutes", "eval_reserve_s", "report_reserve_s"):
            _number(name, getattr(self, name), 0.0, 1e7)
        for name in ("vector_hidden", "camera_hidden", "speed_hidden"):
            value = getattr(self, name)
            if not isinstance(value, tuple) or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1
                                                       for v in value):
                raise ConfigError(f"StudyConfig.{name} = {value!r} is not allowed; expected a tuple of positive "
                                  "layer widths (empty = the preset's)")
        for k in self.humans:
            _number("humans", k, 2, 8, integer=True)
        _choice("camera_truncation_bootstrap", self.camera_truncation_bootstrap, ("", "final_obs", "current_value"))
        _choice("reward_preset", self.reward_preset, tuple(REWARD_PRESETS))
        _choice("obs_frame", self.obs_frame, ("world", "robot"))
        _choice("evaluate_checkpoint", self.evaluate_checkpoint, ("best", "final"))

    def replace(self, **changes) -> "StudyConfig":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def steps_of(self, config: str) -> int:
        """The env-step budget of a configuration (its preset's where the study's field is 0)."""
        lstm = config.endswith("-lstm")
        if config.startswith("vector"):
            steps = self.vector_lstm_steps if lstm else self.vector_steps
        else:
            steps = self.camera_lstm_steps if lstm else self.camera_steps
        if steps:
            return steps
        from gj_warp.ppo.presets import preset

        return preset(config, self.device).total_steps

    def task_env(self, task: str) -> dict:
        """EnvConfig fields of a group's task: the study's own, or the thesis' (SPEC §1, §5, §6)."""
        if task == "thesis":
            return {"episode_steps": THESIS_TASK_STEPS, "reward_preset": "v0.2a", "obs_frame": "world"}
        return {"episode_steps": self.episode_steps, "reward_preset": self.reward_preset, "obs_frame": self.obs_frame}


def _choice(name: str, value, choices) -> None:
    if value not in choices:
        allowed = ", ".join(map(repr, choices))
        raise ConfigError(f"StudyConfig.{name}: {value!r} is not allowed; choose one of {allowed}")


def _number(name: str, value, low, high, integer: bool = False, note: str = "") -> None:
    if integer and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(f"StudyConfig.{name} must be an integer, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"StudyConfig.{name} must be a finite number, got {value!r}")
    if not low <= value <= high:
        raise ConfigError(f"StudyConfig.{name} = {value!r} is out of range; allowed: [{low:g}, {high:g}]{note}")


FULL_STATE = "docs/study/state"
"""Where the full study keeps its state in the repository: markers, metrics, evaluation rows and demo logs, small
enough to commit, so that each GPU lease continues from the committed state on a fresh machine."""


def full_size(device: str = "cuda") -> StudyConfig:
    """The study on one GPU with each configuration's preset as a user gets it there (gj_warp.ppo.presets): vector
    256 envs × 6M steps, camera 4,096 envs × 30M steps; 20 s episodes on the default task, 5 s on the thesis'.

    Each autoencoder trains at most 2 minutes. Every policy's final checkpoint is scored on 1000 random
    episodes (the standard of a learning claim) and the 8 demo starts. Three workers share the GPU. The state
    lives in docs/study/state (committed after each lease; checkpoints stay behind), the report in docs/study.md.
    """
    from gj_warp.ppo.presets import LEARNING_EPISODE_STEPS

    return StudyConfig(size="full", device=device, workers=3, episode_steps=LEARNING_EPISODE_STEPS,
                       vector_steps=0, vector_lstm_steps=0, camera_steps=0, camera_lstm_steps=0,
                       sae_steps=4000, sae_max_minutes=2.0, sae_patience=8, eval_episodes=1000, eval_num_envs=1000,
                       evaluate_checkpoint="final", out=FULL_STATE, figures_dir="docs/study",
                       results_path="docs/study.md")


def quick_size() -> StudyConfig:
    """The study shrunk for this 2-core CPU: about 25-30 minutes with the machine shared (measured in RESULTS.md).

    32×32 images (the SAEV encoder costs ~27 ms per 96×96 frame here, ~1 ms at 32×32), small networks,
    and step budgets of tens of thousands: a check that every part of the study runs and reports, not a
    measurement of what the configurations can learn.
    """
    return StudyConfig(
        size="quick", device="cpu", num_envs=32, num_steps=32, num_minibatches=2, lstm_num_minibatches=0,
        lstm_seq_len=16,
        vector_steps=98_304, vector_lstm_steps=49_152, camera_steps=6_144, camera_lstm_steps=4_096,
        vector_hidden=(64, 64), camera_hidden=(128, 128), speed_hidden=(32, 32), lstm_size=32,
        vector_learning_rate=1e-3, camera_learning_rate=3e-4, image_size=32,
        sae_steps=120, sae_batch_size=8, sae_num_envs=8, sae_heldout_triplets=64, sae_eval_every=40,
        sae_patience=100, sae_max_minutes=2.0,
        eval_episodes=16, eval_num_envs=16, log_eval_envs=4, eval_reserve_s=20.0, report_reserve_s=45.0,
        thesis_task_configs=("vector-ff", "camera_speed-saev-ff"),
    )


def tiny_size() -> StudyConfig:
    """The end-to-end test size (with --quick): seconds to a couple of minutes on a CPU, 2 seeds."""
    return StudyConfig(
        size="tiny", device="cpu", seeds=2, num_envs=4, num_steps=16, num_minibatches=2, lstm_num_minibatches=0,
        lstm_seq_len=8,
        vector_steps=128, vector_lstm_steps=64, camera_steps=64, camera_lstm_steps=64,
        vector_hidden=(16,), camera_hidden=(16,), speed_hidden=(8,), lstm_size=8,
        vector_learning_rate=1e-3, camera_learning_rate=1e-3, image_size=24, episode_steps=40,
        sae_steps=3, sae_batch_size=4, sae_num_envs=4, sae_heldout_triplets=8, sae_eval_every=2, sae_patience=5,
        sae_max_minutes=1.0, eval_episodes=4, eval_num_envs=4, log_eval_envs=2, eval_reserve_s=0.0,
        report_reserve_s=0.0, ablation_minibatch_size=16, video_every=4, thesis_task_configs=("vector-ff",),
    )


def study_size(quick: bool = False, tiny: bool = False, device: str = "") -> StudyConfig:
    """The size the flags name: full (default), --quick, or --quick --tiny."""
    if tiny and not quick:
        raise ConfigError("--tiny is a variant of the quick size; pass --quick --tiny")
    cfg = tiny_size() if tiny else quick_size() if quick else full_size()
    return cfg.replace(device=device) if device else cfg

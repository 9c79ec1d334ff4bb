"""Training an autoencoder on frames streamed from the simulator, with held-out early stopping.

``train(cfg, source, heldout)`` reads top to bottom in the order of the method: build the model,
start its output bias at the mean frame, then repeat: sample a batch of triplets, take an Adam step
on the SPEC §7 loss; every ``eval_every`` steps score the fixed held-out set, keep (and checkpoint,
atomically) the best model, and stop after ``patience`` evaluations without a better held-out loss.

Defaults, and why (the original's Adam lr 1e-5 with batch 32 needs ~400k frames and hours):
- Adam lr 1e-3 after a 100-step linear warm-up, batch 64: the models are small (SAEV has 125k
  weights) and BatchNorm keeps the activations scaled, so the usual Adam rate is stable once the
  first steps are tamed; batch 64 keeps a GPU busy while still giving many updates per minute.
  5000 steps see 320k triplets, about the original's frame count.
- The output bias starts at the mean frame t of the first batch: the decoder then only has to
  learn what differs from the average view (humans, walls), which removes the first, slow phase
  of learning the background.
- Held-out evaluation every 100 steps with patience 10 (1000 steps) mirrors the original's
  30-epoch patience at this data rate.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal

import torch

from gj_warp.config import checks_are_deferred
from gj_warp.errors import ConfigError, TrainingError
from gj_warp.sae.checkpoint import save_checkpoint
from gj_warp.sae.data import TripletBatch
from gj_warp.sae.models import SAEV, build_model, min_image_size


@dataclass(frozen=True)
class SAETrainConfig:
    """Everything that defines one autoencoder training run."""

    model: Literal["saev", "convae", "finn"] = "saev"
    """Which autoencoder of SPEC §7 to train."""
    steps: int = 5000
    """Most optimiser steps (training may stop earlier on the held-out patience)."""
    batch_size: int = 64
    """Triplets per step."""
    learning_rate: float = 1e-3
    """Adam learning rate (reached after the warm-up)."""
    warmup_steps: int = 100
    """Steps of linear learning-rate warm-up from 0 (Adam's first, sign-like steps otherwise kick the
    decoder's wide 7×7 output convolution into tanh saturation and the MSE jumps tenfold)."""
    patience: int = 10
    """Held-out evaluations without a better held-out loss before training stops."""
    eval_every: int = 100
    """Steps between two held-out evaluations."""
    image_size: int = 96
    """Side of the square camera images (SPEC §6: 96); smaller only for quick tests."""
    fov_deg: float = 26.5
    """The data envs' camera field of view in degrees (EnvConfig.camera_fov_deg, SPEC §6: 26.5)."""
    heldout_triplets: int = 256
    """Size of the fixed held-out set."""
    num_envs: int = 64
    """Envs rendering training frames together."""
    stride: int = 16
    """Env steps between two harvests of triplets from the same envs (decorrelates batches)."""
    episode_steps: int = 300
    """Episode length of the data envs (SPEC §1: 300)."""
    source: Literal["simulator", "synthetic"] = "simulator"
    """'simulator': the camera env under random actions; 'synthetic': moving blobs (for tests)."""
    seed: int = 0
    """Seed of the model initialisation, the training envs and the random policy."""
    heldout_seed: int = 1_000_003
    """Seed of the held-out envs: a different stream from the training one."""
    device: str = "auto"
    """Torch device for the model and the envs; 'auto' picks cuda when available, else cpu."""
    max_minutes: float = 0.0
    """Wall-clock budget for the training loop in minutes (0: none); the run stops cleanly at it."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip (0: off); a guard against the rare huge step, not a tuning knob."""
    output_dir: str = "runs/sae"
    """Folder for the checkpoint, figures and the exported held-out set."""
    checkpoint_path: str = ""
    """Where the best model is saved (atomically, at every improvement); '' means output_dir/<model>.pt."""
    overwrite: bool = False
    """Replace a checkpoint already at that path (without it a run onto one is refused before it trains)."""
    export_heldout: bool = False
    """Also write the held-out triplets to output_dir/heldout.npz, for reproducibility."""
    record: bool = False
    """Write the run's section of RESULTS.md (results_section). Off by default: a trial run never replaces a recorded
    result (before, every run rewrote sae-<model> unasked)."""
    results_section: str = ""
    """Section of RESULTS.md the run writes with --record; '' means sae-<model>."""
    num_threads: int = 0
    """CPU threads for torch (0: torch's default). On a busy 2-core machine 1 thread can be faster."""

    def __post_init__(self) -> None:
        if checks_are_deferred():
            return
        if self.model not in ("saev", "convae", "finn"):
            raise ConfigError(f"SAETrainConfig.model = {self.model!r} is not allowed; choose one of 'saev', 'convae', 'finn'")
        if self.source not in ("simulator", "synthetic"):
            raise ConfigError(f"SAETrainConfig.source = {self.source!r} is not allowed; choose one of 'simulator', 'synthetic'")
        for name in ("num_threads", "warmup_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"SAETrainConfig.{name} = {value!r} is out of range; allowed: integers >= 0")
        low = min_image_size(self.model)  # 17 for the soft-argmax models: their presence is NaN on 2x2 maps
        if isinstance(self.image_size, bool) or not isinstance(self.image_size, int) or not low <= self.image_size <= 1024:
            raise ConfigError(f"SAETrainConfig.image_size = {self.image_size!r} is out of range; allowed: integers in "
                              f"[{low}, 1024] for model {self.model!r}")
        for name, high in (("steps", 10**8), ("batch_size", 65536), ("patience", 10**6), ("eval_every", 10**8),
                           ("heldout_triplets", 10**6), ("num_envs", 65536), ("stride", 10**4), ("episode_steps", 10**6)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
                raise ConfigError(f"SAETrainConfig.{name} = {value!r} is out of range; allowed: integers in [1, {high:,}]")
        # the held-out set and one batch are held at once: uint8 triplets of three RGB frames
        held = (self.heldout_triplets + self.batch_size) * 3 * self.image_size**2 * 3
        if held > MAX_HELD_BYTES:
            raise ConfigError(f"SAETrainConfig: {self.heldout_triplets} held-out and {self.batch_size} batch triplets of "
                              f"{self.image_size}x{self.image_size} frames need {held / 2**30:.1f} GiB at once; allowed: "
                              f"{MAX_HELD_BYTES / 2**30:g} GiB (fewer triplets or smaller frames)")
        for name, low, high in (("learning_rate", 0.0, 1.0), ("max_minutes", 0.0, 1e6), ("max_grad_norm", 0.0, 1e6)):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or not low <= value <= high:
                raise ConfigError(f"SAETrainConfig.{name} = {value!r} is out of range; allowed: [{low:g}, {high:g}]")
        if self.learning_rate == 0.0:
            raise ConfigError("SAETrainConfig.learning_rate = 0.0 is out of range; allowed: (0, 1]")

    @property
    def torch_device(self) -> torch.device:
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        return torch.device(self.device)


MAX_HELD_BYTES = 16 * 2**30
"""The held-out set and a batch of frames (uint8) at most: 16 GiB."""


@dataclass
class TrainResult:
    """What a run produced: the best model (loaded), its score, and the history of the run."""

    model: torch.nn.Module
    best_step: int
    best_heldout: dict
    history: list[dict] = field(default_factory=list)
    checkpoint: Path | None = None
    steps_done: int = 0
    train_seconds: float = 0.0
    stop_reason: str = ""

    @property
    def train_triplets_per_second(self) -> float:
        """Training throughput in triplets per second of wall time (each triplet is 3 images)."""
        return 0.0 if self.train_seconds == 0 else sum(h.get("triplets", 0) for h in self.history) / self.train_seconds


@torch.no_grad()
def evaluate(model: torch.nn.Module, heldout: TripletBatch, batch_size: int = 64) -> dict:
    """Mean loss terms of the model in eval mode over a held-out triplet set."""
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    totals: dict[str, float] = {}
    for start in range(0, heldout.batch_size, batch_size):
        part = heldout[start:start + batch_size].to(device)
        _, metrics = model.loss(part.network_images())
        for key, value in metrics.items():
            totals[key] = totals.get(key, 0.0) + float(value) * part.batch_size
    model.train(was_training)
    return {key: value / heldout.batch_size for key, value in totals.items()}


def mean_image_mse(frames: TripletBatch) -> float:
    """MSE of predicting every frame t by the set's mean frame: the error a model that ignores its input reaches."""
    x = frames.network_images()[1].float()
    return float((x - x.mean(0, keepdim=True)).pow(2).mean())


def _check_finite(step: int, metrics: dict) -> None:
    bad = {k: float(v) for k, v in metrics.items() if not math.isfinite(float(v))}
    if bad:
        raise TrainingError(f"non-finite training loss at step {step}: {bad}; lower learning_rate or check the frames")


class _BestKeeper:
    """Keeps the weights (and the checkpoint file) of the best held-out loss seen so far."""

    def __init__(self, model: torch.nn.Module, checkpoint: Path | None, metadata: dict | None):
        self.model, self.checkpoint, self.metadata = model, checkpoint, dict(metadata or {})
        self.scores, self.step, self.state = {"loss": math.inf}, 0, None

    def offer(self, step: int, scores: dict) -> bool:
        if not scores["loss"] < self.scores["loss"]:
            return False
        self.scores, self.step = scores, step
        self.state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        if self.checkpoint is not None:
            save_checkpoint(self.checkpoint, self.model, {**self.metadata, "step": step, "heldout": scores})
        return True


def train(
    cfg: SAETrainConfig,
    source,
    heldout: TripletBatch,
    checkpoint_path: str | Path | None = None,
    metadata: dict | None = None,
    on_step: Callable[[int, dict], None] | None = None,
) -> TrainResult:
    """Train cfg.model on batches from source, early-stopping on heldout; returns the best model.

    on_step(step, metrics) is called after every step (with the held-out scores on evaluation steps).
    """
    device = cfg.torch_device
    torch.manual_seed(cfg.seed)
    model = build_model(cfg.model, image_size=source.image_size).to(device).to(memory_format=torch.channels_last)
    batch = source.sample()
    if isinstance(model, SAEV):
        with torch.no_grad():
            model.output_bias.copy_(batch.to(device).network_images()[1].mean(0))
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    warmup = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda done: min(1.0, (done + 1) / (cfg.warmup_steps + 1)))
    keeper = _BestKeeper(model, Path(checkpoint_path) if checkpoint_path is not None else None, metadata)

    history, window, stale, stop_reason, step = [], [], 0, "steps", 0
    started = time.perf_counter()
    for step in range(1, cfg.steps + 1):
        model.train()
        loss, metrics = model.loss(batch.to(device).network_images())
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
        optimizer.step()
        warmup.step()
        window.append(metrics)
        if step % 10 == 0 or step == cfg.steps:
            _check_finite(step, metrics)  # reading the loss syncs a GPU, so not every step
        out_of_time = cfg.max_minutes > 0 and time.perf_counter() - started > 60.0 * cfg.max_minutes
        record = None
        if step % cfg.eval_every == 0 or step == cfg.steps or out_of_time:
            _check_finite(step, metrics)
            scores = evaluate(model, heldout)
            train_means = {k: float(torch.stack([m[k] for m in window]).mean()) for k in window[0]}
            record = {"step": step, "triplets": len(window) * cfg.batch_size, "seconds": time.perf_counter() - started,
                      **{f"train_{k}": v for k, v in train_means.items()}, **{f"heldout_{k}": v for k, v in scores.items()}}
            history.append(record)
            window = []
            stale = 0 if keeper.offer(step, scores) else stale + 1
        if on_step is not None:
            on_step(step, record or {k: float(v) for k, v in metrics.items()})
        if record is not None and stale >= cfg.patience:
            stop_reason = "patience"
            break
        if out_of_time:
            stop_reason = "time"
            break
        batch = source.sample()
    seconds = time.perf_counter() - started
    model.load_state_dict(keeper.state)
    return TrainResult(model.eval(), keeper.step, keeper.scores, history, keeper.checkpoint, step, seconds, stop_reason)

"""One complete autoencoder experiment: data, training, figures, tracking, and its RESULTS.md section.

``run_training(cfg)`` is what scripts/train_sae.py calls. It builds the training stream and a
held-out set from a different seed (more envs, a longer stride, so its frames are spread over many
episodes), trains with early stopping, measures the held-out reconstruction error and, for SAEV and
Finn, whether feature points follow the humans (gj_warp.sae.tracking), draws the figures, and
with SAETrainConfig.record rewrites the run's section of RESULTS.md with the numbers it measured.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
from pathlib import Path

import torch
from tqdm import tqdm

from gj_warp.errors import ConfigError
from gj_warp.atomic import storing
from gj_warp.results import REPO_ROOT, device_name, git_commit, markdown_table, update_section
from gj_warp.sae.data import SimulatorTriplets, SyntheticBlobs, TripletBatch, collect_frames, save_frames
from gj_warp.sae.figures import plot_loss_curves, plot_reconstructions
from gj_warp.sae.models import ConvAE
from gj_warp.sae.spatial import points_to_pixels, split_features
from gj_warp.sae.tracking import tracking_errors
from gj_warp.sae.train import SAETrainConfig, TrainResult, mean_image_mse, train

HELDOUT_STRIDE = 30
"""Env steps between held-out harvests (0.5 s), so the held-out frames of one env differ clearly."""
HELDOUT_PER_ENV = 4
"""Triplets each held-out env contributes."""
HUMAN_NAMES = ("blue", "green", "red", "orange", "purple", "cyan", "magenta", "brown")


def make_sources(cfg: SAETrainConfig) -> tuple[object, TripletBatch]:
    """The training stream and the fixed held-out set of a config."""
    device = cfg.torch_device
    if cfg.source == "synthetic":
        train_source = SyntheticBlobs(cfg.batch_size, cfg.image_size, seed=cfg.seed, device=device)
        heldout_source = SyntheticBlobs(min(cfg.heldout_triplets, 256), cfg.image_size, seed=cfg.heldout_seed, device=device)
        heldout = collect_frames(heldout_source, cfg.heldout_triplets)
        return train_source, heldout
    train_source = SimulatorTriplets(cfg.batch_size, num_envs=cfg.num_envs, seed=cfg.seed, device=device,
                                     stride=cfg.stride, episode_steps=cfg.episode_steps, image_size=cfg.image_size,
                                     fov_deg=cfg.fov_deg)
    heldout_envs = math.ceil(cfg.heldout_triplets / HELDOUT_PER_ENV)
    heldout_source = SimulatorTriplets(heldout_envs, num_envs=heldout_envs, seed=cfg.heldout_seed, device=device,
                                       stride=HELDOUT_STRIDE, episode_steps=cfg.episode_steps,
                                       image_size=cfg.image_size, fov_deg=cfg.fov_deg)
    heldout = collect_frames(heldout_source, cfg.heldout_triplets)
    heldout_source.env.close()
    return train_source, heldout


@torch.no_grad()
def measure_tracking(model: torch.nn.Module, heldout: TripletBatch, batch_size: int = 64) -> list[dict]:
    """Per human: the feature point nearest its projected torso on held-out frames t, and its pixel error."""
    if isinstance(model, ConvAE):
        return []
    device = next(model.parameters()).device
    size = heldout.images.shape[-2]
    pixels = []
    for start in range(0, heldout.batch_size, batch_size):
        part = heldout[start:start + batch_size].to(device)
        points, _ = split_features(model.encode(part.network_images()[1]))
        pixels.append(points_to_pixels(points, size, size).cpu())
    return tracking_errors(torch.cat(pixels), heldout.torso_pixels.cpu())


def results_markdown(cfg: SAETrainConfig, result: TrainResult, heldout: TripletBatch, tracking: list[dict],
                     figures: dict[str, Path], command: str, baseline_mse: float) -> str:
    """The RESULTS.md section of a run: how it was made, held-out errors, the tracking table."""
    device = cfg.torch_device
    where = device_name(device)
    best = result.best_heldout
    lines = [
        f"### Autoencoder `{cfg.model}` trained on {cfg.source} frames",
        "",
        f"`{command}`  ",
        f"commit {git_commit()}, {datetime.date.today().isoformat()}, {where}, torch {torch.__version__}.  ",
        f"{result.steps_done} steps of {cfg.batch_size} triplets (stopped by: {result.stop_reason}), "
        f"{result.train_seconds / 60:.1f} min, {result.train_triplets_per_second:.1f} triplets/s "
        f"({3 * result.train_triplets_per_second:.1f} images/s encoded, rendering and evaluation included); "
        f"best held-out loss at step {result.best_step}.",
        "",
        markdown_table([
            {"metric": "held-out reconstruction MSE", "value": best.get("mse", math.nan)},
            {"metric": "held-out MSE of the mean frame (a model that ignores its input)", "value": baseline_mse},
            {"metric": "held-out loss (SPEC §7)", "value": best.get("loss", math.nan)},
            *([{"metric": "held-out mean presence ρ", "value": best["presence_mean"]}] if "presence_mean" in best else []),
            {"metric": "held-out triplets", "value": heldout.batch_size},
        ]),
    ]
    if tracking:
        rows = [{"human": f"{r['human']} ({HUMAN_NAMES[r['human']]})", "frames in view": r["frames"],
                 "nearest point": r["best_point"], "mean error px": r["mean_error_px"],
                 "median error px": r["median_error_px"], "constant guess px": r["constant_guess_error_px"]}
                for r in tracking]
        lines += ["", "Do feature points track the humans? For each human, the feature point nearest its projected "
                  "torso (mid-height of the body) over the held-out frames t where the torso is in view, in pixels "
                  f"of the {heldout.images.shape[-2]}×{heldout.images.shape[-3]} image; 'constant guess' is the error of always answering the torso's mean position.",
                  "", markdown_table(rows)]
    lines += ["", "Figures: " + ", ".join(f"`{p.relative_to(REPO_ROOT) if p.is_relative_to(REPO_ROOT) else p}`"
                                          for p in figures.values())]
    return "\n".join(lines)


def run_training(cfg: SAETrainConfig, command: str = "", results_path: str | Path | None = None,
                 progress: bool = True) -> dict:
    """Train, evaluate and report one autoencoder; returns a summary of what was measured."""
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    output = Path(cfg.output_dir)
    checkpoint = Path(cfg.checkpoint_path) if cfg.checkpoint_path else output / f"{cfg.model}.pt"
    if checkpoint.exists() and not cfg.overwrite:  # the first improvement would replace it
        raise ConfigError(f"{checkpoint} already holds a checkpoint; pass --overwrite to replace it "
                          "(SAETrainConfig.overwrite), or another --checkpoint-path or --output-dir")
    with storing(output):  # a folder that cannot be made: one StorageError line naming it
        output.mkdir(parents=True, exist_ok=True)
    train_source, heldout = make_sources(cfg)
    if cfg.export_heldout:
        save_frames(output / "heldout.npz", heldout)
    metadata = {"config": dataclasses.asdict(cfg), "command": command, "commit": git_commit()}
    bar = tqdm(total=cfg.steps, desc=f"train {cfg.model}", disable=not progress, dynamic_ncols=True)

    def on_step(step: int, record: dict) -> None:
        bar.update(1)
        shown = {k: f"{record[k]:.4g}" for k in ("loss", "mse", "heldout_mse") if k in record}
        if shown:
            bar.set_postfix(shown, refresh=False)

    try:
        result = train(cfg, train_source, heldout, checkpoint, metadata, on_step)
    finally:
        bar.close()
    tracking = measure_tracking(result.model, heldout)
    figures = {
        "loss_curve": plot_loss_curves(result.history, output / f"{cfg.model}_loss.png", f"{cfg.model} on {cfg.source} frames"),
        "reconstructions": plot_reconstructions(result.model, heldout, output / f"{cfg.model}_reconstructions.png"),
    }
    baseline = mean_image_mse(heldout)
    if results_path is not None and cfg.record:  # only when asked: RESULTS.md holds recorded results
        markdown = results_markdown(cfg, result, heldout, tracking, figures, command, baseline)
        update_section(results_path, cfg.results_section or f"sae-{cfg.model}", markdown, title="Results")
    return {
        "checkpoint": str(checkpoint),
        "best_step": result.best_step,
        "steps_done": result.steps_done,
        "stop_reason": result.stop_reason,
        "heldout": result.best_heldout,
        "heldout_mean_frame_mse": baseline,
        "train_triplets_per_second": result.train_triplets_per_second,
        "train_minutes": result.train_seconds / 60.0,
        "tracking": tracking,
        "figures": {k: str(v) for k, v in figures.items()},
    }

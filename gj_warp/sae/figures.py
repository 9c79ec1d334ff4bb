"""Figures of an autoencoder run: the loss curves, and inputs / reconstructions with the feature points."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on the training machines
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from gj_warp.atomic import save_figure  # noqa: E402
from gj_warp.sae.data import TripletBatch  # noqa: E402
from gj_warp.sae.models import ConvAE  # noqa: E402
from gj_warp.sae.spatial import points_to_pixels, split_features  # noqa: E402


def plot_loss_curves(history: list[dict], path: str | Path, title: str = "") -> Path:
    """Training and held-out loss and reconstruction MSE against the step, log scale."""
    steps = [h["step"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    for key, style in (("train_loss", "C0-"), ("heldout_loss", "C0--"), ("train_mse", "C1-"), ("heldout_mse", "C1--")):
        values = [h.get(key) for h in history]
        if any(v is not None for v in values):
            ax.plot([s for s, v in zip(steps, values) if v is not None], [v for v in values if v is not None],
                    style, marker=".", label=key.replace("_", " "))
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_title(title or "autoencoder training")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


@torch.no_grad()
def plot_reconstructions(model: torch.nn.Module, frames: TripletBatch, path: str | Path, count: int = 6) -> Path:
    """Top row: input frames t with the 16 feature points (numbered, sized by presence); bottom: reconstructions."""
    model.eval()
    device = next(model.parameters()).device
    part = frames[:count].to(device)
    images = part.network_images()[1]
    features = model.encode(images)
    reconstructions = model.decode(features).clamp(0.0, 1.0)
    count = images.shape[0]
    size = images.shape[-1]
    fig, axes = plt.subplots(2, count, figsize=(1.9 * count, 4.0), dpi=110, squeeze=False)
    colours = plt.get_cmap("tab20")
    for i in range(count):
        top, bottom = axes[0, i], axes[1, i]
        top.imshow(images[i].permute(1, 2, 0).cpu().numpy(), extent=(0, size, size, 0))
        bottom.imshow(reconstructions[i].permute(1, 2, 0).cpu().numpy(), extent=(0, size, size, 0))
        if not isinstance(model, ConvAE):
            points, presence = split_features(features[i:i + 1])
            pixels = points_to_pixels(points, size, size)[0].cpu()
            weight = (presence[0] / presence[0].max().clamp_min(1e-12)).cpu()
            for c in range(pixels.shape[0]):
                top.scatter(pixels[c, 0], pixels[c, 1], s=8 + 40 * float(weight[c]), color=colours(c),
                            edgecolors="black", linewidths=0.4)
                top.annotate(str(c), (float(pixels[c, 0]), float(pixels[c, 1])), fontsize=5, color="black",
                             xytext=(2, 2), textcoords="offset points")
        for ax in (top, bottom):
            ax.set_xlim(0, size)
            ax.set_ylim(size, 0)
            ax.axis("off")
    axes[0, 0].set_title("input + points", fontsize=8, loc="left")
    axes[1, 0].set_title("reconstruction", fontsize=8, loc="left")
    fig.tight_layout()
    return save_figure(fig, path)

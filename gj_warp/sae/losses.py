"""The autoencoder losses of SPEC §7 as pure functions returning (loss, metrics).

Triplets are consecutive frames (t−1, t, t+1). The smoothness term is the squared norm of the
second difference of the features, ``|(p_t − p_{t−1}) − (p_{t+1} − p_t)|²``, summed over every
coordinate of a sample (16 points × 2 for SAEV, 512 code units for ConvAE) and averaged over the
batch; it asks the representation to move with constant velocity over three frames at 60 Hz.
Metrics are detached tensors so a training loop can read them without forcing a device sync.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

SMOOTH_WEIGHT = 0.001
PRESENCE_WEIGHT = 0.1


def second_difference_penalty(previous: torch.Tensor, current: torch.Tensor, following: torch.Tensor) -> torch.Tensor:
    """mean over the batch of |(p_t − p_{t−1}) − (p_{t+1} − p_t)|², each input [B, ...]."""
    acceleration = following - 2.0 * current + previous
    return acceleration.pow(2).flatten(1).sum(dim=1).mean()


def saev_loss(
    reconstruction: torch.Tensor,
    target: torch.Tensor,
    points: torch.Tensor,
    presence: torch.Tensor,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """SAEV: MSE(x̂_t, x_t) + 0.001·smooth(points) + 0.1·mean(ρ_t − 1)².

    reconstruction, target: [B, 3, H, W] frame t; points: [3, B, C, 2] at t−1, t, t+1;
    presence: [B, C] at t.
    """
    mse = F.mse_loss(reconstruction, target)
    smooth = second_difference_penalty(points[0], points[1], points[2])
    presence_penalty = (presence - 1.0).pow(2).mean()
    loss = mse + SMOOTH_WEIGHT * smooth + PRESENCE_WEIGHT * presence_penalty
    metrics = {
        "loss": loss.detach(),
        "mse": mse.detach(),
        "smooth": smooth.detach(),
        "presence_penalty": presence_penalty.detach(),
        "presence_mean": presence.detach().mean(),
    }
    return loss, metrics


def code_loss(
    reconstruction: torch.Tensor,
    target: torch.Tensor,
    codes: torch.Tensor,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """ConvAE (and Finn): MSE(x̂_t, x_t) + 0.001·smooth(code).

    reconstruction, target: [B, 3, H, W] frame t; codes: [3, B, D] at t−1, t, t+1.
    """
    mse = F.mse_loss(reconstruction, target)
    smooth = second_difference_penalty(codes[0], codes[1], codes[2])
    loss = mse + SMOOTH_WEIGHT * smooth
    metrics = {"loss": loss.detach(), "mse": mse.detach(), "smooth": smooth.detach()}
    return loss, metrics

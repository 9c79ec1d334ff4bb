"""The spatial soft-argmax with presence, and the distance-map decoding of SAEV (SPEC §7).

Coordinates live on a grid ``linspace(-1, 1, n)`` over the rows and over the columns of a map
(the first and the last pixel centres sit at -1 and +1). For channel c of a feature map h:

    S_c = softmax(h_c / α)                       over the H·W pixels, α the learnable temperature
    x_c = Σ S_c · row,   y_c = Σ S_c · col        (x is the row coordinate, y the column coordinate)
    ρ_c = Σ S_c · G_c / Σ G_c,   G_c = exp(-(8 d)²),  d = |(row, col) − (x_c, y_c)|

ρ is the mean of S under a small Gaussian window at the point, so it lies in [0, max S] ⊂ [0, 1]
and grows as the softmax concentrates. Because G factorises, ``exp(-64 d²) = g_row(x) ⊗ g_col(y)``,
ρ costs two small matrix-vector products instead of a full H·W window per channel.

Features are laid out point by point: ``(x_0, y_0, ρ_0, x_1, y_1, ρ_1, ...)``, 3 per channel.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

PRESENCE_WINDOW_SCALE = 8.0
"""G = exp(-(8 d)²): d in grid units of [-1, 1], so the window's σ is 1/(8√2) ≈ 0.09 of the half-width."""


def coordinate_grid(n: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """The n pixel-centre coordinates of one image axis, from -1 to +1."""
    return torch.linspace(-1.0, 1.0, n, device=device, dtype=dtype)


def spatial_keypoints(feature_maps: torch.Tensor, temperature: torch.Tensor | float) -> torch.Tensor:
    """Soft-argmax points and presences of feature maps [B, C, H, W] -> [B, C, 3] as (x, y, ρ).

    The softmax, the expectations and ρ run in float32 whatever the input dtype (a bf16 softmax over
    thousands of pixels would lose the small probabilities that make up the mean).
    """
    batch, channels, height, width = feature_maps.shape
    # a temperature of 1 (the folded encoder's, which divides its last convolution instead) skips a pass over the
    # maps that would leave every value as it is
    unit = isinstance(temperature, float) and temperature == 1.0
    logits = feature_maps.float() if unit else feature_maps.float() / temperature
    softmax = F.softmax(logits.reshape(batch, channels, height * width), dim=-1).reshape(batch, channels, height, width)
    rows = coordinate_grid(height, feature_maps.device)
    cols = coordinate_grid(width, feature_maps.device)
    row_marginal = softmax.sum(dim=3)  # [B, C, H]
    col_marginal = softmax.sum(dim=2)  # [B, C, W]
    x = row_marginal @ rows  # [B, C]
    y = col_marginal @ cols
    window = PRESENCE_WINDOW_SCALE**2
    g_row = torch.exp(-window * (rows.view(1, 1, height) - x.unsqueeze(-1)) ** 2)  # [B, C, H]
    g_col = torch.exp(-window * (cols.view(1, 1, width) - y.unsqueeze(-1)) ** 2)  # [B, C, W]
    weighted = torch.einsum("bch,bchw,bcw->bc", g_row, softmax, g_col)
    presence = weighted / (g_row.sum(-1) * g_col.sum(-1))
    return torch.stack((x, y, presence), dim=-1)


def flatten_keypoints(keypoints: torch.Tensor) -> torch.Tensor:
    """[B, C, 3] -> [B, 3C] features, point by point."""
    return keypoints.reshape(keypoints.shape[0], -1)


def split_features(features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """[B, 3C] features -> (points [B, C, 2] as (x, y), presence [B, C])."""
    keypoints = features.reshape(features.shape[0], -1, 3)
    return keypoints[..., :2], keypoints[..., 2]


def distance_maps(features: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """The decoder's input: [B, 3C] features -> [B, C, H, W] maps ELU(ρ_c − |(u, v) − (x_c, y_c)|).

    A tiny constant under the square root keeps the gradient finite when a point sits exactly on a
    pixel centre (the distance's derivative is undefined at 0).
    """
    points, presence = split_features(features)
    u = coordinate_grid(height, features.device, features.dtype).view(1, 1, height, 1)
    v = coordinate_grid(width, features.device, features.dtype).view(1, 1, 1, width)
    du = u - points[..., 0, None, None]
    dv = v - points[..., 1, None, None]
    distance = torch.sqrt(du * du + dv * dv + 1e-12)
    return F.elu(presence[..., None, None] - distance)


def points_to_pixels(points: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(x, y) in [-1, 1] -> (column, row) in continuous pixel coordinates of an H×W image.

    x is the row coordinate and y the column one (SPEC §7); the result is ordered (column, row) like
    gj_warp.camera_geometry.project_points. Pixel i spans [i, i + 1), so its centre is i + 0.5; the decoder's
    grid puts -1 on the centre of pixel 0 and +1 on the centre of pixel n − 1. This is the convention
    of the figures and of the tracking measurement.
    """
    rows = (points[..., 0] + 1.0) * 0.5 * (height - 1) + 0.5
    cols = (points[..., 1] + 1.0) * 0.5 * (width - 1) + 0.5
    return torch.stack((cols, rows), dim=-1)

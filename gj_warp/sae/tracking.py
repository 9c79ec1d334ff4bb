"""Do the feature points track the humans? Projected torsos and the per-human tracking error.

A human's torso is the mid-height of its body cone (the renderer's Pepper-like figure: a truncated
cone from the floor to 0.93 m, a head above it), projected with the renderer's own pinhole geometry
(``gj_warp.camera_geometry.project_points``: camera 1.0 m high, 0.1 m ahead of the robot, looking along its
forward vector, square pixels). Pixel coordinates are (column, row), pixel (i, j) covering
[j, j+1) × [i, i+1), as in gj_warp.camera_geometry.

For each human the measurement picks the feature point whose mean distance to the projected torso,
over the held-out frames where the torso is in view, is smallest, and reports that distance. As a
yardstick it also reports the error of the best constant guess (the torso's mean position), which a
point that ignores the image would at best achieve.
"""

from __future__ import annotations

import math

import torch

from gj_warp.camera_geometry import BODY_TOP, project_points

TORSO_HEIGHT = 0.5 * BODY_TOP
"""Height of the torso point that is tracked: the body cone's mid-height."""


def project_torsos(robot_pos: torch.Tensor, robot_forward: torch.Tensor, human_pos: torch.Tensor, env_config) -> torch.Tensor:
    """Torso pixels (N, K, 2) as (column, row) of humans at human_pos (N, K, 2); NaN where not in view."""
    points = torch.cat([human_pos, torch.full_like(human_pos[..., :1], TORSO_HEIGHT)], dim=-1)
    projected = project_points(points, robot_pos, robot_forward, width=env_config.camera_width,
                               height=env_config.camera_height, fov_deg=float(env_config.camera_fov_deg))
    return torch.where(projected.in_view.unsqueeze(-1), projected.pixels, torch.full_like(projected.pixels, math.nan))


def tracking_errors(point_pixels: torch.Tensor, torso_pixels: torch.Tensor) -> list[dict]:
    """Per human: the feature point nearest its torso on average, and that mean pixel error.

    point_pixels: (M, C, 2) feature points of M frames; torso_pixels: (M, K, 2), NaN where out of view.
    Returns one dict per human: human, frames (in view), best_point, mean_error_px, median_error_px,
    constant_guess_error_px. A human never in view gets best_point -1 and NaN errors.
    """
    rows = []
    for human in range(torso_pixels.shape[1]):
        target = torso_pixels[:, human]
        visible = ~torch.isnan(target).any(-1)
        count = int(visible.sum())
        if count == 0:
            rows.append({"human": human, "frames": 0, "best_point": -1, "mean_error_px": math.nan,
                         "median_error_px": math.nan, "constant_guess_error_px": math.nan})
            continue
        target = target[visible]
        distance = (point_pixels[visible] - target[:, None, :]).norm(dim=-1)  # [M', C]
        mean = distance.mean(0)
        best = int(mean.argmin())
        constant = (target - target.mean(0)).norm(dim=-1).mean()
        rows.append({
            "human": human,
            "frames": count,
            "best_point": best,
            "mean_error_px": float(mean[best]),
            "median_error_px": float(distance[:, best].median()),
            "constant_guess_error_px": float(constant),
        })
    return rows

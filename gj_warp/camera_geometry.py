"""The first-person camera's geometry, in torch alone (no Warp): its configuration, colours and pinhole projection.

What the renderer (gj_warp.camera, Warp) draws and what its readers need without it: the SAE's input transform and
feature tracking, the top-down view, the Foxglove scene and the study's figures import this module, so none of them
initialises Warp. ``to_network`` turns frames into the canonical network input, and ``project_points`` maps world
points to the pixels the renderer draws them at.

Image convention: row 0 is the top of the image, column 0 its left; pixel (i, j) samples the ray through
the centre of the pixel, ``u = (2 (j + 0.5) / W - 1) tan(fov_w / 2)`` to the right and
``v = (1 - 2 (i + 0.5) / H) tan(fov / 2)`` up, per metre of depth along the robot's forward vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from gj_warp.config import Traversal
from gj_warp.errors import ConfigError, StateError

CAMERA_HEIGHT = 1.0
"""Height of the camera above the floor, metres (SPEC §1)."""
CAMERA_AHEAD = 0.1
"""Distance of the camera ahead of the robot centre along its forward vector, metres (SPEC §6)."""
HEAD_HEIGHT = 1.10
"""Height of a human's head centre, metres: a natural feature point to track."""
BODY_TOP = 0.93
"""Height of the top of a human's body cone, metres."""

HUMAN_COLOURS = (
    (40, 90, 220),  # human 0: blue
    (40, 165, 70),  # human 1: green
    (215, 50, 45),  # red
    (240, 160, 25),  # orange
    (140, 70, 200),  # purple
    (25, 180, 190),  # cyan
    (225, 80, 170),  # magenta
    (130, 90, 45),  # brown
)
"""Base RGB colour of each human, by index (SPEC §6: blue, green, then other distinct colours)."""

SKY_RGB = (200, 222, 242)
FLOOR_RGB = (214, 206, 190)
WALL_RGB = (165, 165, 165)
LIGHT_DIRECTION = (0.35, 0.25, 0.9)
"""Direction towards the (directional) light, world frame; normalised before use."""


@dataclass(frozen=True)
class CameraConfig:
    """The first-person camera's image and traversal settings."""

    width: int = 96
    """Image width in pixels."""
    height: int = 96
    """Image height in pixels."""
    fov_deg: float = 26.5
    """Vertical field of view in degrees; the horizontal one follows from square pixels."""
    traversal: Traversal = "analytic"
    """'analytic' (closed-form ray intersection, the default) or 'sphere' (sphere tracing of the SDF)."""
    room_half_size: float = 24.5
    """Half-size L of the square room, metres: the walls stand at |x| = L and |y| = L."""
    max_steps: int = 256
    """Sphere tracing: most steps per ray (a ray that runs out shades the surface it is nearest to)."""
    hit_fraction: float = 0.05
    """Sphere tracing: a ray stops within this fraction of its pixel's footprint of a surface."""
    relaxation: float = 1.6
    """Sphere tracing: over-relaxation factor omega in [1, 2) (1 = plain sphere tracing)."""

    def __post_init__(self):
        for name, low, high in (("width", 1, 4096), ("height", 1, 4096), ("max_steps", 1, 100_000)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ConfigError(f"CameraConfig.{name} must be an integer in [{low}, {high}]; got {value!r}")
        for name, low, high in (("fov_deg", 1.0, 170.0), ("room_half_size", 1.0, 1.0e4),
                                ("hit_fraction", 1.0e-3, 1.0), ("relaxation", 1.0, 1.99)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                raise ConfigError(f"CameraConfig.{name} must be a number in [{low}, {high}]; got {value!r}")
        if self.traversal not in ("analytic", "sphere"):
            raise ConfigError(f"CameraConfig.traversal must be 'analytic' or 'sphere'; got {self.traversal!r}")

    @classmethod
    def from_env_config(cls, env_config) -> CameraConfig:
        """The camera settings of an EnvConfig (its camera_* fields and room_half_size)."""
        return cls(width=env_config.camera_width, height=env_config.camera_height,
                   fov_deg=float(env_config.camera_fov_deg), traversal=env_config.camera_traversal,
                   room_half_size=float(getattr(env_config, "room_half_size", 24.5)))

    @property
    def tan_half_height(self) -> float:
        """tan of half the vertical field of view: the ray slope at the top edge of the image."""
        return math.tan(math.radians(self.fov_deg) / 2.0)

    @property
    def tan_half_width(self) -> float:
        """tan of half the horizontal field of view (square pixels)."""
        return self.tan_half_height * self.width / self.height


def describe(x) -> str:
    """A short description of an array-like for error messages: dtype, shape, device."""
    if isinstance(x, torch.Tensor):
        kind = "" if x.is_contiguous() else "non-contiguous "
        return f"{kind}{x.dtype} tensor of shape {tuple(x.shape)} on {x.device}"
    if isinstance(x, np.ndarray):
        return f"numpy {x.dtype} array of shape {x.shape}"
    return type(x).__name__


def to_network(images: torch.Tensor) -> torch.Tensor:
    """Canonical network input: uint8 (N, H, W, 3) frames -> float32 (N, 3, H, W) in [0, 1].

    A permute, so the result is channels-last in memory (torch.channels_last), which convolutions accept
    without a copy; call .contiguous() where a plain NCHW layout is needed.
    """
    if not isinstance(images, torch.Tensor) or images.dtype != torch.uint8 or images.dim() != 4 \
            or images.shape[-1] != 3:
        raise StateError(f"images must be a uint8 tensor of shape (N, H, W, 3); got {describe(images)}")
    return images.permute(0, 3, 1, 2).float().div_(255.0)


class ProjectedPoints(NamedTuple):
    """World points seen by the first-person camera."""

    pixels: torch.Tensor
    """(..., 2) float (column, row) in pixel units: pixel (i, j) covers [j, j+1) x [i, i+1)."""
    depth: torch.Tensor
    """(...,) distance in front of the camera along the robot's forward vector, metres."""
    in_view: torch.Tensor
    """(...,) bool: in front of the camera and inside the image."""


def project_points(points, robot_pos, robot_forward, width: int = 96, height: int = 96,
                   fov_deg: float = 26.5) -> ProjectedPoints:
    """Pinhole projection with the renderer's geometry: world points (N, M, 3) -> pixel coordinates (N, M, 2).

    robot_pos and robot_forward are (N, 2); numpy arrays or torch tensors (results follow the points' type
    and device). Points behind the camera get depth <= 0 and in_view False (their pixels are meaningless).
    """
    config = CameraConfig(width=width, height=height, fov_deg=fov_deg)
    as_numpy = isinstance(points, np.ndarray)
    pts = torch.as_tensor(points, dtype=torch.float64)
    pos = torch.as_tensor(robot_pos, dtype=torch.float64, device=pts.device)
    fwd = torch.as_tensor(robot_forward, dtype=torch.float64, device=pts.device)
    if pts.dim() != 3 or pts.shape[-1] != 3 or tuple(pos.shape) != (pts.shape[0], 2) or pos.shape != fwd.shape:
        raise StateError(f"project_points needs points (N, M, 3), robot_pos (N, 2) and robot_forward (N, 2); got "
                         f"{tuple(pts.shape)}, {tuple(pos.shape)} and {tuple(fwd.shape)}")
    fwd = fwd / fwd.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    eye = pos + CAMERA_AHEAD * fwd
    rel = pts[..., :2] - eye[:, None, :]
    depth = (rel * fwd[:, None, :]).sum(-1)
    side = rel[..., 0] * fwd[:, None, 1] - rel[..., 1] * fwd[:, None, 0]
    up = pts[..., 2] - CAMERA_HEIGHT
    safe = torch.where(depth.abs() > 1e-12, depth, torch.full_like(depth, 1e-12))
    col = (side / safe / config.tan_half_width + 1.0) * (width / 2.0)
    row = (1.0 - up / safe / config.tan_half_height) * (height / 2.0)
    pixels = torch.stack([col, row], dim=-1)
    in_view = (depth > 0) & (col >= 0) & (col < width) & (row >= 0) & (row < height)
    if as_numpy:
        return ProjectedPoints(pixels.numpy().astype(np.float32), depth.numpy().astype(np.float32), in_view.numpy())
    return ProjectedPoints(pixels.float(), depth.float(), in_view)


def head_centres(human_pos) -> torch.Tensor | np.ndarray:
    """World 3-D head centres (N, K, 3) of humans at floor positions (N, K, 2): feature points to track."""
    if isinstance(human_pos, np.ndarray):
        return np.concatenate([human_pos, np.full(human_pos.shape[:-1] + (1,), HEAD_HEIGHT, human_pos.dtype)], -1)
    return torch.cat([human_pos, torch.full_like(human_pos[..., :1], HEAD_HEIGHT)], dim=-1)

"""Top-down pictures of envs for people (plain NumPy + OpenCV, from state arrays or logged data).

``draw_topdown`` draws one env: the humans in their colours with their heading, their personal spaces
(1.2 m), the o-space (r_o around the group centre), the robot with its heading and the camera's field of
view, and optional trails of past positions. ``topdown_views`` draws several envs from a state mapping
(``env.state`` or numpy arrays read from a log); ``compose_snapshot`` puts each env's first-person view
beside its top-down view. Images are RGB uint8; world x points right and y up.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from gj_warp.atomic import atomic_path
from gj_warp.camera_geometry import HUMAN_COLOURS
from gj_warp.errors import ConfigError

HUMAN_RADIUS = 0.28
ROBOT_RADIUS = 0.25
PERSONAL_SPACE = 1.2
"""Radius of a human's personal space, metres (SPEC §3, δ_p)."""

BACKGROUND = (246, 245, 240)
GRID = (225, 225, 220)
WALL = (90, 90, 90)
ROBOT = (60, 60, 60)
OSPACE = (150, 150, 150)
_SHIFT = 4  # OpenCV sub-pixel bits: coordinates are drawn to 1/16 pixel
_AA = cv2.LINE_AA


def _numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def auto_frame(*points, margin: float = 1.6) -> tuple[np.ndarray, float]:
    """(view centre, half-extent) that frame all the given (..., 2) points with ``margin`` metres to spare."""
    pts = np.vstack([np.reshape(p, (-1, 2)) for p in points if p is not None])
    low, high = pts.min(0), pts.max(0)
    return (low + high) / 2.0, max(float((high - low).max()) / 2.0 + margin, 2.5)


def draw_topdown(robot_pos, robot_forward, human_pos, human_heading, center, *, robot_trail=None,
                 human_trails=None, size: int = 256, view_center=None, half_extent: float | None = None,
                 ospace_radius: float = 1.0, fov_deg: float | None = 26.5, room_half_size: float = 24.5,
                 label: str | None = None) -> np.ndarray:
    """One env seen from above as an RGB uint8 (size, size, 3) image.

    robot_pos, robot_forward, center: (2,); human_pos: (K, 2); human_heading: (K,) radians; robot_trail:
    (T, 2) and human_trails: (T, K, 2) past positions, oldest first. The view frames the group and the
    robot unless view_center / half_extent say otherwise. fov_deg=None hides the camera's field of view.
    """
    robot_pos, robot_forward, center = _numpy(robot_pos), _numpy(robot_forward), _numpy(center)
    human_pos, human_heading = _numpy(human_pos).reshape(-1, 2), _numpy(human_heading).reshape(-1)
    robot_trail = None if robot_trail is None else _numpy(robot_trail).reshape(-1, 2)
    human_trails = None if human_trails is None else _numpy(human_trails).reshape(-1, len(human_pos), 2)
    auto_centre, auto_half = auto_frame(robot_pos, human_pos, center, robot_trail, human_trails)
    view_center = auto_centre if view_center is None else _numpy(view_center)
    half = auto_half if half_extent is None else float(half_extent)
    px_per_m = size / (2.0 * half)

    def px(p):  # world (x, y) -> fixed-point image (col, row)
        p = np.asarray(p, dtype=np.float64)
        col = (p[..., 0] - view_center[0]) * px_per_m + size / 2.0
        row = size / 2.0 - (p[..., 1] - view_center[1]) * px_per_m
        return np.round(np.stack([col, row], -1) * (1 << _SHIFT)).astype(np.int64)

    def radius(m):
        return max(int(round(m * px_per_m * (1 << _SHIFT))), 1)

    def pt(p):
        return tuple(int(c) for c in px(p))

    img = np.full((size, size, 3), BACKGROUND, np.uint8)
    for g in range(math.floor(view_center[0] - half), math.ceil(view_center[0] + half) + 1):
        cv2.line(img, pt((g, view_center[1] - half)), pt((g, view_center[1] + half)), GRID, 1, _AA, _SHIFT)
    for g in range(math.floor(view_center[1] - half), math.ceil(view_center[1] + half) + 1):
        cv2.line(img, pt((view_center[0] - half, g)), pt((view_center[0] + half, g)), GRID, 1, _AA, _SHIFT)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64) * room_half_size
    cv2.polylines(img, [px(corners).astype(np.int32)], True, WALL, 3, _AA, _SHIFT)

    # Personal spaces as translucent discs, blended once so overlaps stay readable.
    spaces = img.copy()
    for k, pos in enumerate(human_pos):
        cv2.circle(spaces, pt(pos), radius(PERSONAL_SPACE), _colour(k), -1, _AA, _SHIFT)
    img = cv2.addWeighted(spaces, 0.18, img, 0.82, 0.0)
    for k, pos in enumerate(human_pos):
        cv2.circle(img, pt(pos), radius(PERSONAL_SPACE), _colour(k), 1, _AA, _SHIFT)
    cv2.circle(img, pt(center), radius(ospace_radius), OSPACE, 2, _AA, _SHIFT)
    cv2.drawMarker(img, tuple(int(c) for c in px(center) >> _SHIFT), OSPACE, cv2.MARKER_CROSS, 8, 1, _AA)

    if human_trails is not None:
        for k in range(len(human_pos)):
            cv2.polylines(img, [px(human_trails[:, k]).astype(np.int32)], False, _light(_colour(k)), 2, _AA, _SHIFT)
    if robot_trail is not None:
        cv2.polylines(img, [px(robot_trail).astype(np.int32)], False, (150, 150, 150), 2, _AA, _SHIFT)

    f = robot_forward / max(np.linalg.norm(robot_forward), 1e-9)
    if fov_deg is not None:  # the camera's horizontal field of view (square pixels, square image)
        eye = robot_pos + 0.1 * f
        for sign in (-1.0, 1.0):
            a = sign * math.radians(fov_deg) / 2.0
            ray = np.array([f[0] * math.cos(a) - f[1] * math.sin(a), f[0] * math.sin(a) + f[1] * math.cos(a)])
            cv2.line(img, pt(eye), pt(eye + 4.0 * ray / math.cos(a)), (185, 185, 185), 1, _AA, _SHIFT)
    for k, (pos, h) in enumerate(zip(human_pos, human_heading)):
        heading = np.array([math.cos(h), math.sin(h)])
        cv2.circle(img, pt(pos), radius(HUMAN_RADIUS), _colour(k), -1, _AA, _SHIFT)
        cv2.circle(img, pt(pos), radius(HUMAN_RADIUS), (30, 30, 30), 1, _AA, _SHIFT)
        cv2.line(img, pt(pos), pt(pos + 0.55 * heading), (30, 30, 30), 2, _AA, _SHIFT)  # where the face points
    cv2.circle(img, pt(robot_pos), radius(ROBOT_RADIUS), ROBOT, -1, _AA, _SHIFT)
    cv2.arrowedLine(img, pt(robot_pos), pt(robot_pos + 0.8 * f), ROBOT, 2, _AA, _SHIFT, 0.35)

    bar = px_per_m  # a 1 m scale bar, bottom left
    cv2.line(img, (8, size - 10), (8 + int(bar), size - 10), (40, 40, 40), 2, _AA)
    cv2.putText(img, "1 m", (10 + int(bar), size - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (40, 40, 40), 1, _AA)
    if label:
        cv2.putText(img, label, (6, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (20, 20, 20), 1, _AA)
    return img


def _colour(k: int) -> tuple[int, int, int]:
    return tuple(int(c) for c in HUMAN_COLOURS[k % len(HUMAN_COLOURS)])


def _light(rgb) -> tuple[int, int, int]:
    return tuple(int(c + (255 - c) * 0.5) for c in rgb)


def topdown_views(state: Mapping, env_ids: Sequence[int], robot_trails=None, human_trails=None,
                  **kwargs) -> list[np.ndarray]:
    """Top-down images of ``env_ids`` from a state mapping (robot_pos (N, 2), robot_forward (N, 2),
    human_pos (N, K, 2), human_heading (N, K), center (N, 2); torch or numpy). Trails are (T, N, 2) and
    (T, N, K, 2) arrays of past positions. Keyword arguments go to draw_topdown."""
    s = {name: _numpy(state[name]) for name in ("robot_pos", "robot_forward", "human_pos", "human_heading", "center")}
    rt = None if robot_trails is None else _numpy(robot_trails)
    ht = None if human_trails is None else _numpy(human_trails)
    return [draw_topdown(s["robot_pos"][n], s["robot_forward"][n], s["human_pos"][n], s["human_heading"][n],
                         s["center"][n], robot_trail=None if rt is None else rt[:, n],
                         human_trails=None if ht is None else ht[:, n], **kwargs) for n in env_ids]


def compose_snapshot(env, env_ids: Sequence[int], size: int = 240, columns: int = 2,
                     labels: Sequence[str] | None = None, robot_trails=None, human_trails=None) -> np.ndarray:
    """A grid of (first-person view | top-down view) pairs for ``env_ids`` of a GroupJoinEnv, RGB uint8.

    Trails, if given, are (T, N, 2) robot and (T, N, K, 2) human positions over past steps."""
    env_ids = list(env_ids)
    frames = env.render_camera(env_ids).cpu().numpy()
    c = env.config
    tops = topdown_views(env.state, env_ids, robot_trails, human_trails, size=size, ospace_radius=c.ospace_radius,
                         fov_deg=c.camera_fov_deg, room_half_size=c.room_half_size)
    tiles = []
    for i, (frame, top) in enumerate(zip(frames, tops)):
        width = max(int(round(size * frame.shape[1] / frame.shape[0])), 1)
        first = cv2.resize(frame, (width, size), interpolation=cv2.INTER_NEAREST)
        text = labels[i] if labels is not None else f"env {env_ids[i]}"
        cv2.putText(first, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1, _AA)
        tile = np.concatenate([first, np.full((size, 4, 3), 255, np.uint8), top], axis=1)
        tiles.append(np.pad(tile, ((3, 3), (3, 3), (0, 0)), constant_values=255))
    while len(tiles) % columns:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate(tiles[r:r + columns], axis=1) for r in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)


@dataclass(frozen=True)
class SnapshotConfig:
    """What scripts/snapshot.py pictures."""

    out: str = "snapshot.png"
    """PNG file to write."""
    overwrite: bool = False
    """Replace the PNG already at ``out`` (refused otherwise)."""
    demo: bool = False
    """Picture the 8 demo starts of SPEC §1 (EnvConfig(spawn='demo')) instead of random starts."""
    num_envs: int = 4
    """Envs to picture (with --demo: 8 unless set otherwise)."""
    seed: int = 0
    """Seed of the env's reset."""
    steps: int = 0
    """Steps to run a policy before the picture, drawing the trails it leaves."""
    policy: str = "sfm"
    """Policy for those steps: 'random', 'sfm' or 'straight'."""
    num_humans: int = 2
    """Humans per group."""
    size: int = 240
    """Height in pixels of each first-person and top-down view."""
    columns: int = 2
    """(first-person | top-down) pairs per row."""
    traversal: str = "analytic"
    """Camera traversal: 'analytic' or 'sphere'."""
    device: str = "cpu"
    """'cpu' or 'cuda[:N]'."""

    def __post_init__(self) -> None:
        from gj_warp.config import checks_are_deferred

        if checks_are_deferred():
            return
        for name, low, high in (("size", 16, 4096), ("columns", 1, 64), ("steps", 0, 100_000)):  # num_envs: EnvConfig
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ConfigError(f"--{name.replace('_', '-')} = {value!r} is out of range; allowed: an int in "
                                  f"[{low}, {high:,}]")
        # each env's tile is a first-person view (up to 2:1) beside a square top-down one, size pixels high
        image_bytes = self.num_envs * self.size * (3 * self.size + 4) * 3
        if image_bytes > MAX_SNAPSHOT_BYTES:
            raise ConfigError(f"--num-envs {self.num_envs} views of --size {self.size} make a picture of about "
                              f"{image_bytes / 2**30:.1f} GiB; allowed: {MAX_SNAPSHOT_BYTES / 2**30:g} GiB")


MAX_SNAPSHOT_BYTES = 2**30
"""The composed snapshot's RGB bytes at most (--size 100000 tried to allocate 27.9 GiB)."""


def take_snapshot(cfg: SnapshotConfig) -> np.ndarray:
    """Reset an env batch as ``cfg`` says, optionally run a policy, and compose its snapshot (RGB uint8)."""
    from gj_warp import EnvConfig, GroupJoinEnv
    from gj_warp.policies import make_policy

    num_envs = 8 if cfg.demo and cfg.num_envs == SnapshotConfig.num_envs else cfg.num_envs
    env = GroupJoinEnv(EnvConfig(num_envs=num_envs, num_humans=cfg.num_humans, spawn="demo" if cfg.demo else "random",
                                 episode_steps=max(300, cfg.steps + 1), camera_traversal=cfg.traversal),
                       device=cfg.device)
    obs, _ = env.reset(seed=cfg.seed)
    robot_trails, human_trails = [env.state.robot_pos.cpu().clone()], [env.state.human_pos.cpu().clone()]
    policy = make_policy(cfg.policy, env) if cfg.steps else None
    for _ in range(cfg.steps):
        obs, *_ = env.step(policy(obs))
        robot_trails.append(env.state.robot_pos.cpu().clone())
        human_trails.append(env.state.human_pos.cpu().clone())
    trails = (np.stack(robot_trails), np.stack(human_trails)) if cfg.steps else (None, None)
    labels = [f"demo start {n % 8}" if cfg.demo else f"env {n}" for n in range(num_envs)]
    return compose_snapshot(env, range(num_envs), size=cfg.size, columns=cfg.columns, labels=labels,
                            robot_trails=trails[0], human_trails=trails[1])


def write_png(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write an RGB uint8 image as PNG through a temporary file and a rename."""
    ok, data = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise ValueError(f"OpenCV could not encode an image of shape {rgb.shape} as PNG")
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data.tobytes())

"""Pictures of a logged episode: a top-down view with trails, side by side with the first-person frames.

``write_video`` renders every step to an MP4 (OpenCV, mp4v); ``write_strip`` renders a few evenly spaced
steps into one PNG (top-down above, first-person below). The top-down view is drawn here with OpenCV from
the logged arrays alone, so it needs neither Warp nor the environment.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from gj_warp.episodes.episode import Episode
from gj_warp.episodes.foxglove import HUMAN_COLORS, HUMAN_RADIUS, ROBOT_RADIUS
from gj_warp.episodes.metrics import PERSONAL_RADIUS
from gj_warp.errors import EpisodeLogError

BACKGROUND = (235, 232, 224)  # RGB: the light floor
ROBOT_RGB, TRAIL_RGB, RING_RGB = (90, 90, 100), (60, 60, 60), (255, 150, 0)


class TopDownView:
    """Maps the episode's area (its trajectory's bounding square plus a margin) to a square image."""

    def __init__(self, episode: Episode, size: int = 384, margin: float = 1.5, ospace_radius: float = 1.0):
        traj = episode.trajectory
        points = np.concatenate([traj["robot_pos"], traj["human_pos"].reshape(-1, 2), traj["center"]], axis=0)
        low, high = points.min(axis=0) - margin, points.max(axis=0) + margin
        self.middle = 0.5 * (low + high)
        self.half = 0.5 * float(max(high - low))
        self.size = size
        self.scale = size / (2.0 * self.half)
        self.traj = traj
        self.ospace_radius = ospace_radius

    def pixel(self, xy) -> tuple[int, int]:
        """World (x, y) → image (column, row), y up."""
        col = (float(xy[0]) - self.middle[0]) * self.scale + 0.5 * self.size
        row = 0.5 * self.size - (float(xy[1]) - self.middle[1]) * self.scale
        return int(round(col)), int(round(row))

    def draw(self, t: int) -> np.ndarray:
        """RGB image of state t (0 = initial) with the trails of steps 0..t."""
        img = np.empty((self.size, self.size, 3), dtype=np.uint8)
        img[:] = BACKGROUND
        traj, r = self.traj, lambda metres: max(1, int(round(metres * self.scale)))
        center = traj["center"][t]
        cv2.circle(img, self.pixel(center), r(self.ospace_radius), RING_RGB, 1, cv2.LINE_AA)
        num_humans = traj["human_pos"].shape[1]
        for k in range(num_humans):
            color = tuple(int(255 * c) for c in HUMAN_COLORS[k % len(HUMAN_COLORS)])
            path = np.array([self.pixel(p) for p in traj["human_pos"][: t + 1, k]], dtype=np.int32)
            cv2.polylines(img, [path], False, tuple(int(0.5 * c + 127) for c in color), 1, cv2.LINE_AA)
            pos = traj["human_pos"][t, k]
            cv2.circle(img, self.pixel(pos), r(PERSONAL_RADIUS), tuple(int(0.3 * c + 178) for c in color), 1, cv2.LINE_AA)
            cv2.circle(img, self.pixel(pos), r(HUMAN_RADIUS), color, -1, cv2.LINE_AA)
            heading = float(traj["human_heading"][t, k])
            tip = pos + 0.5 * np.array([np.cos(heading), np.sin(heading)])
            cv2.line(img, self.pixel(pos), self.pixel(tip), (30, 30, 30), 2, cv2.LINE_AA)
        path = np.array([self.pixel(p) for p in traj["robot_pos"][: t + 1]], dtype=np.int32)
        cv2.polylines(img, [path], False, TRAIL_RGB, 2, cv2.LINE_AA)
        cv2.circle(img, self.pixel(traj["robot_pos"][t]), r(ROBOT_RADIUS), ROBOT_RGB, -1, cv2.LINE_AA)
        return img


def _label(img: np.ndarray, text: str) -> np.ndarray:
    cv2.putText(img, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1, cv2.LINE_AA)
    return img


def _first_person(episode: Episode, t: int, size: int) -> np.ndarray | None:
    """The logged frame that saw state t, scaled to size × size (the last state has none: the previous one)."""
    if episode.frames is None:
        return None
    frame = episode.frames[min(t, episode.length - 1)]
    return cv2.resize(frame, (size, size), interpolation=cv2.INTER_NEAREST)


def compose_frame(view: TopDownView, episode: Episode, t: int, dt: float) -> np.ndarray:
    """Top-down view of state t, with the first-person frame beside it when frames were logged."""
    top = _label(view.draw(t), f"env {episode.env_id} ep {episode.episode}  t = {t * dt:.2f} s")
    fp = _first_person(episode, t, view.size)
    return top if fp is None else np.concatenate([top, fp], axis=1)


def write_video(episode: Episode, path: str | Path, dt: float, size: int = 384, every: int = 1) -> Path:
    """Every ``every``-th state of the episode to an MP4 at real-time speed (OpenCV, mp4v)."""
    if episode.length == 0:
        raise EpisodeLogError("the episode has no steps to render")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    view = TopDownView(episode, size=size)
    first = compose_frame(view, episode, 0, dt)
    height, width = first.shape[:2]
    fps = max(1.0, 1.0 / (dt * every))
    video = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    if not video.isOpened():
        raise EpisodeLogError(f"OpenCV cannot write an MP4 (mp4v) to {path}")
    try:
        for t in range(0, episode.length + 1, every):
            frame = first if t == 0 else compose_frame(view, episode, t, dt)
            video.write(np.ascontiguousarray(frame[..., ::-1]))
    finally:
        video.release()
    return path


def write_strip(episode: Episode, path: str | Path, dt: float, columns: int = 6, size: int = 192) -> Path:
    """``columns`` evenly spaced states in one PNG: top-down with trails above, first-person below."""
    if episode.length == 0:
        raise EpisodeLogError("the episode has no steps to render")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    view = TopDownView(episode, size=size)
    times = np.unique(np.linspace(0, episode.length, columns).round().astype(int))
    tiles = []
    for t in times:
        top = _label(view.draw(int(t)), f"t = {t * dt:.2f} s")
        fp = _first_person(episode, int(t), size)
        tiles.append(top if fp is None else np.concatenate([top, fp], axis=0))
    strip = np.concatenate(tiles, axis=1)
    if not cv2.imwrite(str(path), np.ascontiguousarray(strip[..., ::-1])):
        raise EpisodeLogError(f"OpenCV cannot write a PNG to {path}")
    return path

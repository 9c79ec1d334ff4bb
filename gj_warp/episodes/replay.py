"""Pictures of a logged episode: a top-down view with trails, side by side with the first-person frames.

``write_video`` renders every step to an MP4 (OpenCV, mp4v); ``write_strip`` renders a few evenly spaced
steps into one PNG (top-down above, first-person below). The top-down view is gj_warp.topdown's, drawn
from the logged arrays alone (no environment, no simulation).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from gj_warp.atomic import atomic_path
from gj_warp.episodes.episode import Episode
from gj_warp.errors import ConfigError, EpisodeLogError
from gj_warp.topdown import auto_frame, draw_topdown, write_png


def robot_forward(robot_pos: np.ndarray, center: np.ndarray) -> np.ndarray:
    """f = unit(C − robot) of SPEC §2 for each state (T, 2); (1, 0) where the robot sits on C."""
    offset = center - robot_pos
    norm = np.linalg.norm(offset, axis=-1, keepdims=True)
    return np.where(norm > 1e-9, offset / np.maximum(norm, 1e-9), np.array([1.0, 0.0]))


class TopDownView:
    """gj_warp.topdown's picture of the episode's states, framed once for the whole trajectory."""

    def __init__(self, episode: Episode, size: int = 384, ospace_radius: float = 1.0, fov_deg: float = 26.5,
                 room_half_size: float = 24.5):
        self.traj = episode.trajectory
        self.forward = robot_forward(self.traj["robot_pos"], self.traj["center"])
        self.size = size
        self.view_center, self.half_extent = auto_frame(self.traj["robot_pos"], self.traj["human_pos"],
                                                        self.traj["center"])
        self.style = dict(ospace_radius=ospace_radius, fov_deg=fov_deg, room_half_size=room_half_size)

    def draw(self, t: int, label: str | None = None) -> np.ndarray:
        """RGB image of state t (0 = initial) with the trails of states 0..t."""
        traj = self.traj
        return draw_topdown(traj["robot_pos"][t], self.forward[t], traj["human_pos"][t], traj["human_heading"][t],
                            traj["center"][t], robot_trail=traj["robot_pos"][: t + 1],
                            human_trails=traj["human_pos"][: t + 1], size=self.size, view_center=self.view_center,
                            half_extent=self.half_extent, label=label, **self.style)


def _first_person(episode: Episode, t: int, size: int) -> np.ndarray | None:
    """The logged frame that saw state t, scaled to size × size (the last state: its own frame, or in a log of
    format 1, which has none, the previous one)."""
    if episode.frames is None:
        return None
    if t >= episode.length and episode.final_frame is not None:
        frame = episode.final_frame
    else:
        frame = episode.frames[min(t, episode.length - 1)]
    return cv2.resize(frame, (size, size), interpolation=cv2.INTER_NEAREST)


def compose_frame(view: TopDownView, episode: Episode, t: int, dt: float) -> np.ndarray:
    """Top-down view of state t, with the first-person frame beside it when frames were logged."""
    top = view.draw(t, f"env {episode.env_id} episode {episode.episode}  t = {t * dt:.2f} s")
    fp = _first_person(episode, t, view.size)
    return top if fp is None else np.concatenate([top, fp], axis=1)


def write_video(episode: Episode, path: str | Path, dt: float, size: int = 384, every: int = 1, **style) -> Path:
    """Every ``every``-th state of the episode to an MP4 at real-time speed (OpenCV, mp4v).

    ``style``: ospace_radius, fov_deg, room_half_size of the log's config (for the top-down view)."""
    if episode.length == 0:
        raise EpisodeLogError("the episode has no steps to render")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    view = TopDownView(episode, size=size, **style)
    first = compose_frame(view, episode, 0, dt)
    height, width = first.shape[:2]
    fps = max(1.0, 1.0 / (dt * every))
    # OpenCV picks the container from the suffix, so the temporary keeps .mp4; a crash then leaves the old
    # video (or none), never half of one.
    with atomic_path(path, suffix=".tmp.mp4") as tmp:
        video = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
        if not video.isOpened():
            raise EpisodeLogError(f"OpenCV cannot write an MP4 (mp4v) to {path}")
        try:
            for t in range(0, episode.length + 1, every):
                frame = first if t == 0 else compose_frame(view, episode, t, dt)
                video.write(np.ascontiguousarray(frame[..., ::-1]))
        finally:
            video.release()
    return path


def write_strip(episode: Episode, path: str | Path, dt: float, columns: int = 6, size: int = 192,
                **style) -> Path:
    """``columns`` evenly spaced states in one PNG: top-down with trails above, first-person below."""
    if isinstance(columns, bool) or not isinstance(columns, int) or columns < 1:
        raise ConfigError(f"columns = {columns!r} is out of range; allowed: an int >= 1 (states in the strip)")
    if episode.length == 0:
        raise EpisodeLogError("the episode has no steps to render")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    view = TopDownView(episode, size=size, **style)
    times = np.unique(np.linspace(0, episode.length, columns).round().astype(int))
    tiles = []
    for t in times:
        top = view.draw(int(t), f"t = {t * dt:.2f} s")
        fp = _first_person(episode, int(t), size)
        tiles.append(top if fp is None else np.concatenate([top, fp], axis=0))
    write_png(path, np.concatenate(tiles, axis=1))
    return path

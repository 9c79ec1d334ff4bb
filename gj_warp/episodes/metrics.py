"""Social metrics of SPEC §9 for one logged episode, computed from its arrays alone."""

from __future__ import annotations

import math

import numpy as np

from gj_warp.episodes.episode import Episode

PERSONAL_RADIUS = 1.2
"""δ_p of SPEC §3: the robot is 'inside someone's personal space' closer than this to a human's centre."""


def gap_balance(robot_pos: np.ndarray, human_pos: np.ndarray, center: np.ndarray) -> float:
    """Where the robot sits in the angular gap between its two neighbouring humans around C.

    1.0 is the middle of the gap (a good join ends between them), 0.0 is on top of a human; the angles are
    taken around the group centre C.
    """
    angles = np.sort(np.arctan2(human_pos[:, 1] - center[1], human_pos[:, 0] - center[0]))
    robot = math.atan2(robot_pos[1] - center[1], robot_pos[0] - center[0])
    # The gap that holds the robot: after the last human angle below it (wrapping around).
    below = angles[angles <= robot]
    start = below[-1] if below.size else angles[-1] - 2 * math.pi
    above = angles[angles > robot]
    end = above[0] if above.size else angles[0] + 2 * math.pi
    width = end - start
    if width <= 0:
        return 0.0
    fraction = (robot - start) / width
    return float(1.0 - abs(2.0 * fraction - 1.0))


def episode_metrics(episode: Episode, dt: float) -> dict[str, float | int | bool | None]:
    """Success, time to join, path length, personal-space steps, human displacement, final gap balance."""
    traj = episode.trajectory
    robot = traj["robot_pos"].astype(np.float64)
    humans = episode.states["human_pos"].astype(np.float64)
    steps = episode.length
    success = bool(episode.summary.success)
    distance_to_humans = np.linalg.norm(humans - episode.states["robot_pos"][:, None, :], axis=-1)
    human_speed = np.linalg.norm(episode.states["human_vel"].astype(np.float64), axis=-1)
    last = {name: episode.states[name][-1] for name in ("robot_pos", "human_pos", "center")} if steps else None
    return {
        "length": steps,
        "return": episode.summary.episode_return,
        "success": success,
        "time_to_join_s": steps * dt if success else None,
        "path_length_m": float(np.linalg.norm(np.diff(robot, axis=0), axis=1).sum()),
        "personal_space_steps": int((distance_to_humans < PERSONAL_RADIUS).any(axis=1).sum()) if steps else 0,
        "human_displacement_m": float(human_speed.sum() * dt),
        "final_gap_balance": gap_balance(last["robot_pos"], last["human_pos"], last["center"]) if steps else None,
    }

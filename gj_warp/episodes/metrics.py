"""Social metrics of SPEC §9 for one logged episode, with the definitions of gj_warp.evaluation."""

from __future__ import annotations

import numpy as np
import torch

from gj_warp.episodes.episode import Episode
from gj_warp.evaluation import gap_balance, human_displacement, personal_space_intrusion


def episode_metrics(episode: Episode, dt: float) -> dict[str, float | int | bool | None]:
    """Success, return, time to join, path length, personal-space steps, human displacement, final gap balance.

    States are those after each step (the true terminal state on the last one), as in evaluate(); time to
    join and the final gap balance are given for successful episodes only, as there.
    """
    states = {name: torch.from_numpy(np.ascontiguousarray(v)) for name, v in episode.states.items()}
    robot = episode.trajectory["robot_pos"].astype(np.float64)
    success = bool(episode.summary.success)
    steps = episode.length
    balance = None
    if success and steps:
        balance = float(gap_balance(states["robot_pos"][-1:], states["human_pos"][-1:], states["center"][-1:])[0])
    return {
        "length": steps,
        "return": episode.summary.episode_return,
        "success": success,
        "finished": episode.summary.finished,
        "time_to_join_s": steps * dt if success else None,
        "path_length_m": float(np.linalg.norm(np.diff(robot, axis=0), axis=1).sum()),
        "personal_space_steps": int(personal_space_intrusion(states["robot_pos"], states["human_pos"]).sum()),
        "human_displacement_m": float(human_displacement(states["human_vel"].double(), dt).sum()),
        "final_gap_balance": balance,
        "term_returns": dict(episode.summary.term_returns),
    }

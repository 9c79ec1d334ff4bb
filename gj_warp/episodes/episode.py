"""The in-memory form of one logged episode, as the reader returns it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class EpisodeSummary:
    """What the environment reported when the episode ended (or what was logged, if it did not end)."""

    length: int
    """Number of steps."""
    episode_return: float
    """The env's float32 return of the episode (info["episode_return"]); the sum of the logged rewards
    if the recording stopped before the episode ended."""
    success: bool
    """The robot reached the o-space (terminated)."""
    finished: bool
    """False if the recorder was closed (or restarted) before the episode ended."""
    term_returns: dict[str, float]
    """Sum over the episode of each reward term (float64 sums of the logged float32 terms)."""


@dataclass(frozen=True, eq=False)
class Episode:
    """One episode of one env: the initial state, then one row per step (arrays indexed by step)."""

    env_id: int
    """Index of the env in the batch it was logged from."""
    episode: int
    """The env's episode counter (env.state["episode"]): with the seed it determines the spawn."""
    seed: int
    """The per-env seed of the reset that began this run of episodes (env.state["seed"])."""
    first_step: int
    """The env's step counter at the initial state: 0, unless the recording began mid-episode."""
    initial_return: float
    """The env's running return at the initial state: 0.0 unless the recording began mid-episode."""
    start_time_ns: int
    """Log time of the initial state in ns: (recorder step + ½) × dt, half a step after the previous episode's
    last state (logs of format 1: recorder step × dt). Step i (0-based) is logged at (recorder step + i + 1)·dt."""
    initial_state: dict[str, np.ndarray]
    """robot_pos (2,), robot_vel (2,), human_pos (K, 2), human_vel (K, 2), human_heading (K,), center (2,)."""
    states: dict[str, np.ndarray]
    """The same fields with a leading step axis (T, ...): the state after each step. On the last step of a
    finished episode it is the true terminal state (info["final_state"]), not the auto-reset one."""
    actions: np.ndarray
    """(T, 2) float32, as passed to env.step (the env clips them to [-1, 1])."""
    rewards: np.ndarray
    """(T,) float32."""
    reward_terms: dict[str, np.ndarray]
    """Each term of the reward, (T,) float32 (their sum is the reward up to float rounding)."""
    terminated: np.ndarray
    """(T,) bool."""
    truncated: np.ndarray
    """(T,) bool."""
    summary: EpisodeSummary
    frames: np.ndarray | None = field(default=None)
    """(T, H, W, 3) uint8 RGB decoded from the logged JPEGs: frame i is what the camera saw *before*
    action i (the observation the action answered); None when frames were not logged."""
    final_frame: np.ndarray | None = field(default=None)
    """(H, W, 3) uint8 RGB: what the camera saw after the last step (of a finished episode, the true terminal
    state, not the auto-reset one); None when frames were not logged or the log is of format 1."""

    @property
    def length(self) -> int:
        """Number of logged steps."""
        return int(self.actions.shape[0])

    @property
    def trajectory(self) -> dict[str, np.ndarray]:
        """Every state from the initial one on: each field (T + 1, ...)."""
        return {
            name: np.concatenate([self.initial_state[name][None], self.states[name]], axis=0)
            for name in self.initial_state
        }

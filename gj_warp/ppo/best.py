"""The best checkpoint so far: the policy whose recent training episodes joined the group most often.

Why: under the v0.2a reward a slow member-like approach earns more than it costs (+0.0016 a step), so from
far starts the return-maximising pace is a crawl, and a policy that has learned to join can drift towards
lingering late in training while its return keeps rising (RESULTS.md eval-gpu, eval-cpu-vector-ff-*). The
last checkpoint is then not the best one at the task. ``best.pt`` keeps the checkpoint whose most recent
``window`` finished training episodes (whole iterations, at least ``window`` episodes) had the highest
success rate, ties going to the higher mean return. Training itself is unchanged by it.
"""

from __future__ import annotations

import math
from collections import deque

BEST_NAME = "best.pt"


class BestTracker:
    """Success rate and mean return over a sliding window of training episodes, and the best seen."""

    def __init__(self, window: int):
        self.window = window
        self.recent: deque = deque()  # per iteration: (episodes, successes, return sum)
        self.episodes = 0
        self.success_rate = -math.inf
        self.return_mean = -math.inf
        self.iteration = 0
        self.global_step = 0

    def update(self, iteration: int, global_step: int, episodes: float, successes: float, return_sum: float) -> bool:
        """Add one iteration's finished episodes; True when the window is full and beats the best so far."""
        if episodes:
            self.recent.append((int(episodes), float(successes), float(return_sum)))
        # drop the oldest iterations while the rest still hold a full window
        while self.recent and sum(e for e, _, _ in self.recent) - self.recent[0][0] >= self.window:
            self.recent.popleft()
        count = sum(e for e, _, _ in self.recent)
        if not episodes or count < self.window:
            return False
        success = sum(s for _, s, _ in self.recent) / count
        mean_return = sum(r for _, _, r in self.recent) / count
        if (success, mean_return) <= (self.success_rate, self.return_mean):
            return False
        self.episodes, self.success_rate, self.return_mean = count, success, mean_return
        self.iteration, self.global_step = iteration, global_step
        return True

    def summary(self) -> dict:
        """What best.pt holds: where it was taken and its window's numbers."""
        return {"iteration": self.iteration, "global_step": self.global_step, "episodes": self.episodes,
                "success_rate": self.success_rate, "return_mean": self.return_mean}

    def state_dict(self) -> dict:
        """Everything needed to continue tracking exactly after a resume."""
        return {"window": self.window, "recent": list(self.recent), **self.summary()}

    def load_state_dict(self, state: dict) -> None:
        self.recent = deque(tuple(item) for item in state["recent"])
        self.episodes, self.success_rate, self.return_mean = state["episodes"], state["success_rate"], state["return_mean"]
        self.iteration, self.global_step = state["iteration"], state["global_step"]

"""What train() hands back: a TrainResult when it returns, a TrainingInterrupted when Ctrl-C stops it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from gj_warp.ppo.checkpoint import CHECKPOINT_NAME

@dataclass
class TrainResult:
    """What train() did: where, how far, and the last iteration's metrics."""

    run_dir: Path
    iteration: int
    global_step: int
    finished: bool
    wall_s: float
    last_metrics: dict = field(default_factory=dict)
    episode_window: dict = field(default_factory=dict)
    start_iteration: int = 0
    """Where this process began: the resumed checkpoint's iteration (0 for a fresh run)."""

    def summary_line(self, preset: str) -> str:
        """One line on how the run went (what scripts/train.py prints at the end)."""
        if self.finished and self.iteration == self.start_iteration:
            return (f"{preset}: already complete ({self.iteration} iterations, {self.global_step:,} env steps); "
                    f"nothing to train (a larger --total-steps extends it); files in {self.run_dir}")
        state = "finished" if self.finished else "stopped (resume with --resume)"
        window = self.episode_window
        recent = (f"success {window['success_rate']:.3f}, return {window['return_mean']:.3f}"
                  if window.get("episodes") else "no episode ended")
        return (f"{preset}: {state} after {self.iteration} iterations, {self.global_step:,} env steps in "
                f"{self.wall_s:.1f} s ({self.global_step / max(self.wall_s, 1e-9):,.0f} env-steps/s); last iterations: "
                f"{recent}; files in {self.run_dir}")


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped train(): the partial iteration is dropped and (one process) the checkpoint of the last completed
    iteration written; the message says where it stopped and how to resume (scripts/train.py exits 130 with it)."""

    def __init__(self, message: str, run_dir: Path, iteration: int | None):
        super().__init__(message)
        self.run_dir, self.iteration = run_dir, iteration

    def __str__(self) -> str:
        return self.args[0]


def interrupted(run_dir: Path, saved_iteration: int | None, single_process: bool) -> TrainingInterrupted:
    """The one line for a Ctrl-C: where the run stopped and how to resume it."""
    if saved_iteration is None:
        where = "before its first periodic checkpoint; nothing to resume (start over with --overwrite)"
    elif single_process:
        where = f"after iteration {saved_iteration}, checkpoint written to {run_dir / CHECKPOINT_NAME}"
    else:
        where = f"(distributed: nothing written at the interrupt) at the last periodic checkpoint, iteration {saved_iteration}"
    resume = f"; continue with --resume {run_dir}" if saved_iteration is not None else ""
    return TrainingInterrupted(f"interrupted (Ctrl-C): stopped {where}{resume}", run_dir, saved_iteration)

"""Where a data-parallel trainer exchanges data between processes: the single-process implementation.

The trainer calls these hooks at the only three points where ranks must agree: after every backward pass
(gradients), when the observation normaliser folds in a rollout (its moments), and when an iteration's
episode statistics are read. In one process they return their input unchanged. A torch.distributed
version (issue 8) all-reduces the same tensors (mean of gradients, sums of moments and statistics), so
the trainer itself does not change.
"""

from __future__ import annotations

import torch


class LocalSync:
    """One process: nothing to exchange."""

    rank = 0
    world_size = 1

    @property
    def is_main(self) -> bool:
        """Whether this process writes checkpoints, metrics and logs."""
        return self.rank == 0

    def gradients(self, params: list[torch.Tensor]) -> None:
        """Average the gradients of ``params`` over ranks (in place)."""

    def moments(self, count: torch.Tensor, total: torch.Tensor, total_sq: torch.Tensor):
        """Sum normaliser moments (count, sum, sum of squares) over ranks."""
        return count, total, total_sq

    def statistics(self, stats: torch.Tensor) -> torch.Tensor:
        """Sum an iteration's episode statistics (counts and sums) over ranks."""
        return stats
